#include "libs/safety/qp2.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include "Eigen/Geometry"
#include "absl/strings/str_cat.h"
#include "libs/core/check.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"

namespace cosafe::safety {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kFeasTol = 1e-9;       // violation tolerance, in units of |g|_1
constexpr double kParallelTol = 1e-12;  // |g_j . d| below this (relative) = parallel
constexpr double kDegenerateG = 1e-12;  // |g|_1 below this: the row is a constant
constexpr double kActiveTol = 1e-7;     // tightness tolerance for the reported masks
constexpr size_t kMaxRows = 64;         // scratch capacity of the relaxation

inline double Norm1(double x, double y) { return std::abs(x) + std::abs(y); }

// Updates [tlo, thi] with the 1-D condition c t >= r; false when it can never hold.
inline bool Restrict(double c, double r, double scale, double& tlo, double& thi) {
  if (c > kParallelTol * scale) {
    tlo = std::max(tlo, r / c);
  } else if (c < -kParallelTol * scale) {
    thi = std::min(thi, r / c);
  } else if (r > kFeasTol * scale) {
    return false;
  }
  return true;
}

// Euclidean projection of (tx, ty) onto {rows} ∩ [lo, hi] by Seidel's
// incremental method: the optimum over the first i rows either satisfies row
// i or lies on its line, where it is a clamped 1-D problem over the earlier
// rows. Exact for a strictly convex objective; O(m^2) worst case, O(m) when
// few rows bind. Returns false (with (x, y) left at the last iterate) when
// the set is empty.
bool Project2(double tx, double ty, const HalfPlane* rows, size_t n, double lox, double loy,
              double hix, double hiy, double& x, double& y) {
  x = std::clamp(tx, lox, hix);
  y = std::clamp(ty, loy, hiy);
  for (size_t i = 0; i < n; ++i) {
    const double gx = rows[i].g.x();
    const double gy = rows[i].g.y();
    const double b = rows[i].b;
    const double s = Norm1(gx, gy);
    if (s <= kDegenerateG) {
      if (b > kFeasTol) return false;
      continue;
    }
    if (gx * x + gy * y >= b - kFeasTol * s) continue;
    const double nn = gx * gx + gy * gy;
    const double p0x = gx * b / nn;
    const double p0y = gy * b / nn;
    const double dx = -gy;
    const double dy = gx;
    double t = (dx * (tx - p0x) + dy * (ty - p0y)) / nn;
    double tlo = -kInf;
    double thi = kInf;
    // Box: lo <= p0 + t d <= hi, per axis.
    if (!Restrict(dx, lox - p0x, s, tlo, thi) || !Restrict(-dx, p0x - hix, s, tlo, thi) ||
        !Restrict(dy, loy - p0y, s, tlo, thi) || !Restrict(-dy, p0y - hiy, s, tlo, thi)) {
      return false;
    }
    for (size_t j = 0; j < i; ++j) {
      const double hx = rows[j].g.x();
      const double hy = rows[j].g.y();
      const double sj = Norm1(hx, hy);
      if (sj <= kDegenerateG) continue;  // a satisfied constant row
      if (!Restrict(hx * dx + hy * dy, rows[j].b - (hx * p0x + hy * p0y), sj * s, tlo, thi)) {
        return false;
      }
    }
    if (tlo > thi) {
      const double gap = (tlo - thi) * s;
      if (gap > kFeasTol * (1.0 + Norm1(p0x, p0y))) return false;
      t = 0.5 * (tlo + thi);
    } else {
      t = std::clamp(t, tlo, thi);
    }
    x = p0x + t * dx;
    y = p0y + t * dy;
  }
  return true;
}

struct Row3 {
  Eigen::Vector3d n;
  double c;
};

// The slack relaxation in scaled variables y = (a, z), z = sqrt(w) s, whose
// objective is the isotropic ||y - (a_nom, 0)||^2: Seidel's method in 3-D,
// each violated row solved as a 2-D projection (Project2) in its plane.
Eigen::Vector2d SolveRelaxed(const Qp2Problem& p) {
  const size_t m = p.constraints.size();
  COSAFE_CHECK(m <= kMaxRows, "SolveQp2: {} constraints, at most {}", m, kMaxRows);
  const double q = 1.0 / std::sqrt(p.slack_weight);
  std::array<Row3, kMaxRows + 5> all;
  all[0] = {Eigen::Vector3d(1, 0, 0), p.lo.x()};
  all[1] = {Eigen::Vector3d(-1, 0, 0), -p.hi.x()};
  all[2] = {Eigen::Vector3d(0, 1, 0), p.lo.y()};
  all[3] = {Eigen::Vector3d(0, -1, 0), -p.hi.y()};
  all[4] = {Eigen::Vector3d(0, 0, 1), 0.0};
  for (size_t i = 0; i < m; ++i) {
    all[5 + i] = {Eigen::Vector3d(p.constraints[i].g.x(), p.constraints[i].g.y(), q),
                  p.constraints[i].b};
  }
  const Eigen::Vector3d y0(p.a_nom.x(), p.a_nom.y(), 0.0);
  Eigen::Vector3d y(std::clamp(y0.x(), p.lo.x(), p.hi.x()), std::clamp(y0.y(), p.lo.y(), p.hi.y()),
                    0.0);
  std::array<HalfPlane, kMaxRows + 5> rows2;
  for (size_t i = 5; i < m + 5; ++i) {
    const Eigen::Vector3d& n = all[i].n;
    if (n.dot(y) >= all[i].c - kFeasTol * n.lpNorm<1>()) continue;
    const double norm = n.norm();
    const Eigen::Vector3d u = n / norm;
    const Eigen::Vector3d p0 = u * (all[i].c / norm);
    int axis = 0;
    u.cwiseAbs().minCoeff(&axis);
    const Eigen::Vector3d u1 = u.cross(Eigen::Vector3d::Unit(axis)).normalized();
    const Eigen::Vector3d u2 = u.cross(u1);
    for (size_t j = 0; j < i; ++j) {
      rows2[j].g = Eigen::Vector2d(all[j].n.dot(u1), all[j].n.dot(u2));
      rows2[j].b = all[j].c - all[j].n.dot(p0);
    }
    const Eigen::Vector3d rel = y0 - p0;
    double t1 = 0.0;
    double t2 = 0.0;
    // Non-empty by construction (a large enough slack satisfies every row);
    // a false return is rounding at a tangency and keeps the last iterate.
    Project2(u1.dot(rel), u2.dot(rel), rows2.data(), i, -kInf, -kInf, kInf, kInf, t1, t2);
    y = p0 + t1 * u1 + t2 * u2;
  }
  return Eigen::Vector2d(std::clamp(y.x(), p.lo.x(), p.hi.x()),
                         std::clamp(y.y(), p.lo.y(), p.hi.y()));
}

}  // namespace

Qp2Solution SolveQp2(const Qp2Problem& problem) {
  Qp2Solution sol;
  const auto rows = problem.constraints;
  double x = 0.0;
  double y = 0.0;
  if (Project2(problem.a_nom.x(), problem.a_nom.y(), rows.data(), rows.size(), problem.lo.x(),
               problem.lo.y(), problem.hi.x(), problem.hi.y(), x, y)) {
    sol.a = Eigen::Vector2d(x, y);
  } else {
    sol.a = SolveRelaxed(problem);
    sol.feasible = false;
    double s = 0.0;
    for (const HalfPlane& r : rows) s = std::max(s, r.b - r.g.dot(sol.a));
    sol.slack = s;
  }
  const Eigen::Vector2d& a = sol.a;
  const double a1 = 1.0 + a.lpNorm<1>();
  for (size_t i = 0; i < rows.size() && i < 64; ++i) {
    const double r = rows[i].g.dot(a) + sol.slack - rows[i].b;
    if (std::abs(r) <= kActiveTol * (1.0 + rows[i].g.lpNorm<1>() * a1 + std::abs(rows[i].b))) {
      sol.active_mask |= uint64_t{1} << i;
    }
  }
  const auto tight = [](double v, double bound) {
    return std::abs(v - bound) <= kActiveTol * (1.0 + std::abs(bound));
  };
  sol.box_active = static_cast<uint8_t>(
      (tight(a.x(), problem.lo.x()) ? 1 : 0) | (tight(a.x(), problem.hi.x()) ? 2 : 0) |
      (tight(a.y(), problem.lo.y()) ? 4 : 0) | (tight(a.y(), problem.hi.y()) ? 8 : 0));
  sol.objective = (a - problem.a_nom).squaredNorm() + problem.slack_weight * sol.slack * sol.slack;
  return sol;
}

absl::StatusOr<Qp2Solution> SolveQp2Checked(const Qp2Problem& problem) {
  for (int k = 0; k < 2; ++k) {
    COSAFE_RETURN_IF_ERROR(core::RequireFinite(absl::StrCat("a_nom[", k, "]"), problem.a_nom[k]));
    COSAFE_RETURN_IF_ERROR(core::RequireFinite(absl::StrCat("lo[", k, "]"), problem.lo[k]));
    COSAFE_RETURN_IF_ERROR(core::RequireFinite(absl::StrCat("hi[", k, "]"), problem.hi[k]));
    if (problem.lo[k] > problem.hi[k]) {
      return absl::InvalidArgumentError(absl::StrCat(
          "lo[", k, "] (", problem.lo[k], ") must be <= hi[", k, "] (", problem.hi[k], ")"));
    }
  }
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("slack_weight", problem.slack_weight));
  if (problem.constraints.size() > 60) {
    return absl::InvalidArgumentError(absl::StrCat("constraints has ", problem.constraints.size(),
                                                   " rows, at most 60 are allowed"));
  }
  for (size_t i = 0; i < problem.constraints.size(); ++i) {
    const HalfPlane& r = problem.constraints[i];
    for (int k = 0; k < 2; ++k) {
      COSAFE_RETURN_IF_ERROR(
          core::RequireFinite(absl::StrCat("constraints[", i, "].g[", k, "]"), r.g[k]));
    }
    COSAFE_RETURN_IF_ERROR(core::RequireFinite(absl::StrCat("constraints[", i, "].b"), r.b));
  }
  return SolveQp2(problem);
}

}  // namespace cosafe::safety
