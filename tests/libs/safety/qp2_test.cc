#include "libs/safety/qp2.h"

#include <cmath>
#include <limits>
#include <optional>
#include <vector>

#include "Eigen/Dense"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/core/random.h"

namespace cosafe::safety {
namespace {

using ::testing::HasSubstr;

// Every row (CBF rows then the four box rows) as g . a >= b.
std::vector<HalfPlane> AllRows(const Qp2Problem& p) {
  std::vector<HalfPlane> rows(p.constraints.begin(), p.constraints.end());
  rows.push_back({Eigen::Vector2d(1, 0), p.lo.x()});
  rows.push_back({Eigen::Vector2d(-1, 0), -p.hi.x()});
  rows.push_back({Eigen::Vector2d(0, 1), p.lo.y()});
  rows.push_back({Eigen::Vector2d(0, -1), -p.hi.y()});
  return rows;
}

bool FeasibleAll(const std::vector<HalfPlane>& rows, const Eigen::Vector2d& a, double tol) {
  for (const HalfPlane& r : rows) {
    if (r.g.dot(a) < r.b - tol * (1.0 + r.g.lpNorm<1>())) return false;
  }
  return true;
}

// Independent brute force: every active set of at most two rows, solved in
// closed form as an equality-constrained projection; the feasible candidate
// of least objective is the optimum (strict convexity). nullopt: infeasible.
std::optional<Eigen::Vector2d> BruteForce2(const Qp2Problem& p) {
  const std::vector<HalfPlane> rows = AllRows(p);
  std::vector<Eigen::Vector2d> cands = {p.a_nom};
  for (size_t i = 0; i < rows.size(); ++i) {
    const HalfPlane& r = rows[i];
    cands.push_back(p.a_nom + (r.b - r.g.dot(p.a_nom)) / r.g.squaredNorm() * r.g);
    for (size_t j = i + 1; j < rows.size(); ++j) {
      Eigen::Matrix2d m;
      m << r.g.transpose(), rows[j].g.transpose();
      if (std::abs(m.determinant()) < 1e-12) continue;
      cands.push_back(m.inverse() * Eigen::Vector2d(r.b, rows[j].b));
    }
  }
  std::optional<Eigen::Vector2d> best;
  for (const Eigen::Vector2d& c : cands) {
    if (!FeasibleAll(rows, c, 1e-9)) continue;
    if (!best || (c - p.a_nom).squaredNorm() < (*best - p.a_nom).squaredNorm()) best = c;
  }
  return best;
}

// Independent brute force of the slack relaxation in y = (a, s): every
// active set of at most three rows among {g . a + s >= b, box, s >= 0},
// solved as an equality-constrained weighted projection.
Eigen::Vector3d BruteForceRelaxed(const Qp2Problem& p) {
  std::vector<Eigen::Vector3d> n;
  std::vector<double> c;
  for (const HalfPlane& r : p.constraints) {
    n.emplace_back(r.g.x(), r.g.y(), 1.0);
    c.push_back(r.b);
  }
  n.emplace_back(1, 0, 0), c.push_back(p.lo.x());
  n.emplace_back(-1, 0, 0), c.push_back(-p.hi.x());
  n.emplace_back(0, 1, 0), c.push_back(p.lo.y());
  n.emplace_back(0, -1, 0), c.push_back(-p.hi.y());
  n.emplace_back(0, 0, 1), c.push_back(0.0);
  const Eigen::Vector3d y0(p.a_nom.x(), p.a_nom.y(), 0.0);
  const Eigen::Vector3d winv(1.0, 1.0, 1.0 / p.slack_weight);
  const auto objective = [&](const Eigen::Vector3d& y) {
    const Eigen::Vector3d d = y - y0;
    return d.x() * d.x() + d.y() * d.y() + p.slack_weight * d.z() * d.z();
  };
  const auto feasible = [&](const Eigen::Vector3d& y) {
    for (size_t i = 0; i < n.size(); ++i) {
      if (n[i].dot(y) < c[i] - 1e-9 * (1.0 + n[i].lpNorm<1>())) return false;
    }
    return true;
  };
  std::optional<Eigen::Vector3d> best;
  const auto consider = [&](const std::vector<size_t>& act) {
    Eigen::Vector3d y = y0;
    if (!act.empty()) {
      // Rows beyond act.size() are zero and padded by identity in k_mat.
      Eigen::Matrix3d nm = Eigen::Matrix3d::Zero();
      Eigen::Vector3d cv = Eigen::Vector3d::Zero();
      for (size_t k = 0; k < act.size(); ++k) {
        nm.row(static_cast<Eigen::Index>(k)) = n[act[k]].transpose();
        cv(static_cast<Eigen::Index>(k)) = c[act[k]];
      }
      const Eigen::Matrix3d nw = nm * winv.asDiagonal();
      Eigen::Matrix3d k_mat = nw * nm.transpose();
      for (size_t k = act.size(); k < 3; ++k) {
        k_mat(static_cast<Eigen::Index>(k), static_cast<Eigen::Index>(k)) = 1.0;
      }
      if (std::abs(k_mat.determinant()) < 1e-12 * (1.0 + k_mat.squaredNorm())) return;
      const Eigen::Vector3d lambda = k_mat.inverse() * (cv - nm * y0);
      y = y0 + nw.transpose() * lambda;
    }
    if (!feasible(y)) return;
    if (!best || objective(y) < objective(*best)) best = y;
  };
  consider({});
  for (size_t i = 0; i < n.size(); ++i) {
    consider({i});
    for (size_t j = i + 1; j < n.size(); ++j) {
      consider({i, j});
      for (size_t k = j + 1; k < n.size(); ++k) consider({i, j, k});
    }
  }
  EXPECT_TRUE(best.has_value());
  return best.value_or(y0);
}

// KKT of the feasible problem: primal feasibility, and 2 (a - a_nom) =
// sum lambda_i g_i with lambda >= 0 over the rows tight at a only
// (complementary slackness); any subset of <= 2 tight rows may carry it.
bool SatisfiesKkt(const Qp2Problem& p, const Eigen::Vector2d& a) {
  const std::vector<HalfPlane> rows = AllRows(p);
  if (!FeasibleAll(rows, a, 1e-8)) return false;
  std::vector<size_t> tight;
  for (size_t i = 0; i < rows.size(); ++i) {
    if (std::abs(rows[i].g.dot(a) - rows[i].b) <= 1e-7 * (1.0 + rows[i].g.lpNorm<1>())) {
      tight.push_back(i);
    }
  }
  const Eigen::Vector2d grad = 2.0 * (a - p.a_nom);
  const double tol = 1e-6 * (1.0 + grad.norm());
  if (grad.norm() <= tol) return true;
  for (size_t i : tight) {
    const Eigen::Vector2d& g = rows[i].g;
    const double lambda = grad.dot(g) / g.squaredNorm();
    if (lambda >= -tol && (grad - lambda * g).norm() <= tol) return true;
    for (size_t j : tight) {
      if (j <= i) continue;
      Eigen::Matrix2d m;
      m << g, rows[j].g;
      if (std::abs(m.determinant()) < 1e-12) continue;
      const Eigen::Vector2d l = m.inverse() * grad;
      if (l.minCoeff() >= -tol) return true;
    }
  }
  return false;
}

struct Instance {
  std::vector<HalfPlane> rows;
  Qp2Problem problem;
};

Instance RandomInstance(core::RandomStream& rng, bool make_feasible) {
  Instance inst;
  const int m = 1 + static_cast<int>(rng.UniformInt(8));
  inst.problem.lo = Eigen::Vector2d(-rng.Uniform(0.2, 3.0), -rng.Uniform(0.2, 3.0));
  inst.problem.hi = Eigen::Vector2d(rng.Uniform(0.2, 3.0), rng.Uniform(0.2, 3.0));
  const Eigen::Vector2d inside(rng.Uniform(inst.problem.lo.x(), inst.problem.hi.x()),
                               rng.Uniform(inst.problem.lo.y(), inst.problem.hi.y()));
  for (int i = 0; i < m; ++i) {
    HalfPlane r;
    r.g = Eigen::Vector2d(rng.Normal(), rng.Normal()) * rng.Uniform(0.1, 3.0);
    r.b = make_feasible ? r.g.dot(inside) - rng.Uniform(0.0, 1.0) : rng.Normal(0.0, 3.0);
    inst.rows.push_back(r);
  }
  inst.problem.a_nom = Eigen::Vector2d(rng.Uniform(-5, 5), rng.Uniform(-5, 5));
  inst.problem.slack_weight = rng.Bernoulli(0.5) ? rng.Uniform(0.5, 10.0) : rng.Uniform(10, 1e3);
  inst.problem.constraints = inst.rows;
  return inst;
}

TEST(Qp2Test, MatchesBruteForceAndKktOnRandomInstances) {
  core::RandomStream rng(20240601);
  int feasible = 0;
  int infeasible = 0;
  for (int trial = 0; trial < 12000; ++trial) {
    const Instance inst = RandomInstance(rng, trial % 2 == 0);
    const Qp2Problem& p = inst.problem;
    const Qp2Solution sol = SolveQp2(p);
    ASSERT_TRUE(sol.a.allFinite()) << trial;
    ASSERT_TRUE(std::isfinite(sol.objective)) << trial;
    EXPECT_TRUE((sol.a.array() >= p.lo.array() - 1e-12).all() &&
                (sol.a.array() <= p.hi.array() + 1e-12).all())
        << trial;
    const std::optional<Eigen::Vector2d> bf = BruteForce2(p);
    if (bf.has_value()) {
      ++feasible;
      ASSERT_TRUE(sol.feasible) << trial;
      EXPECT_EQ(sol.slack, 0.0);
      EXPECT_LE((sol.a - *bf).norm(), 1e-7 * (1.0 + bf->norm())) << trial;
      EXPECT_TRUE(SatisfiesKkt(p, sol.a)) << trial;
      for (size_t i = 0; i < inst.rows.size(); ++i) {
        const double r = inst.rows[i].g.dot(sol.a) - inst.rows[i].b;
        const bool bit = (sol.active_mask >> i) & 1u;
        if (r > 1e-5) {
          EXPECT_FALSE(bit) << trial;
        }
        if (std::abs(r) < 1e-10) {
          EXPECT_TRUE(bit) << trial;
        }
      }
    } else {
      ++infeasible;
      ASSERT_FALSE(sol.feasible) << trial;
      const Eigen::Vector3d y = BruteForceRelaxed(p);
      const double obj = (y.head<2>() - p.a_nom).squaredNorm() + p.slack_weight * y.z() * y.z();
      EXPECT_NEAR(sol.objective, obj, 1e-7 * (1.0 + obj)) << trial;
      EXPECT_LE((sol.a - y.head<2>()).norm(), 1e-5) << trial;
      EXPECT_NEAR(sol.slack, y.z(), 1e-6 * (1.0 + y.z())) << trial;
      EXPECT_GT(sol.slack, 0.0);
      EXPECT_NE(sol.active_mask, 0u) << trial;
      for (const HalfPlane& r : inst.rows) {
        EXPECT_GE(r.g.dot(sol.a) + sol.slack, r.b - 1e-9 * (1.0 + std::abs(r.b)));
      }
    }
  }
  EXPECT_GE(feasible, 6000);
  EXPECT_GE(infeasible, 1000);
}

TEST(Qp2Test, SingleConstraintProjection) {
  const std::vector<HalfPlane> rows = {{Eigen::Vector2d(1, 1), 1.0}};
  Qp2Problem p;
  p.constraints = rows;
  const Qp2Solution s = SolveQp2(p);
  EXPECT_TRUE(s.feasible);
  EXPECT_NEAR(s.a.x(), 0.5, 1e-12);
  EXPECT_NEAR(s.a.y(), 0.5, 1e-12);
  EXPECT_EQ(s.active_mask, 1u);
  EXPECT_EQ(s.box_active, 0u);
  EXPECT_NEAR(s.objective, 0.5, 1e-12);
}

TEST(Qp2Test, Vertex) {
  const std::vector<HalfPlane> rows = {
      {Eigen::Vector2d(1, 0), 0.5}, {Eigen::Vector2d(0, 1), 0.25}, {Eigen::Vector2d(1, 1), -5.0}};
  Qp2Problem p;
  p.constraints = rows;
  const Qp2Solution s = SolveQp2(p);
  EXPECT_NEAR(s.a.x(), 0.5, 1e-12);
  EXPECT_NEAR(s.a.y(), 0.25, 1e-12);
  EXPECT_EQ(s.active_mask, 3u);
}

TEST(Qp2Test, BoxCornerAndInteriorNominal) {
  Qp2Problem p;
  p.a_nom = Eigen::Vector2d(5.0, -7.0);
  Qp2Solution s = SolveQp2(p);
  EXPECT_EQ(s.a, Eigen::Vector2d(1.0, -1.0));
  EXPECT_EQ(s.box_active, 2u | 4u);
  p.a_nom = Eigen::Vector2d(0.3, -0.2);
  s = SolveQp2(p);
  EXPECT_EQ(s.a, p.a_nom);
  EXPECT_EQ(s.box_active, 0u);
  EXPECT_EQ(s.objective, 0.0);
}

TEST(Qp2Test, ConstraintOutsideBoxIsRelaxedWithBoxHard) {
  const std::vector<HalfPlane> rows = {{Eigen::Vector2d(1, 0), 2.0}};
  Qp2Problem p;
  p.constraints = rows;
  p.slack_weight = 1e6;
  const Qp2Solution s = SolveQp2(p);
  EXPECT_FALSE(s.feasible);
  EXPECT_NEAR(s.a.x(), 1.0, 1e-9);
  EXPECT_NEAR(s.a.y(), 0.0, 1e-9);
  EXPECT_NEAR(s.slack, 1.0, 1e-9);
  EXPECT_EQ(s.box_active, 2u);
  EXPECT_EQ(s.active_mask, 1u);
}

TEST(Qp2Test, ContradictoryRowsShareOneSlack) {
  const std::vector<HalfPlane> rows = {{Eigen::Vector2d(1, 0), 0.5}, {Eigen::Vector2d(-1, 0), 0.5}};
  Qp2Problem p;
  p.constraints = rows;
  p.a_nom = Eigen::Vector2d(0.0, 0.7);
  const Qp2Solution s = SolveQp2(p);
  EXPECT_FALSE(s.feasible);
  EXPECT_NEAR(s.a.x(), 0.0, 1e-9);
  EXPECT_NEAR(s.a.y(), 0.7, 1e-9);
  EXPECT_NEAR(s.slack, 0.5, 1e-9);
  EXPECT_EQ(s.active_mask, 3u);
}

TEST(Qp2Test, DegenerateRows) {
  std::vector<HalfPlane> rows = {{Eigen::Vector2d::Zero(), -1.0}};
  Qp2Problem p;
  p.a_nom = Eigen::Vector2d(0.2, 3.0);
  p.constraints = rows;
  Qp2Solution s = SolveQp2(p);
  EXPECT_TRUE(s.feasible);
  EXPECT_EQ(s.a, Eigen::Vector2d(0.2, 1.0));
  rows[0].b = 1.0;
  s = SolveQp2(p);
  EXPECT_FALSE(s.feasible);
  EXPECT_NEAR(s.slack, 1.0, 1e-9);
  EXPECT_NEAR((s.a - Eigen::Vector2d(0.2, 1.0)).norm(), 0.0, 1e-9);
}

TEST(Qp2Test, CheckedNamesTheField) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  std::vector<HalfPlane> rows(5);
  for (auto& r : rows) r.g = Eigen::Vector2d(1, 0);
  rows[3].g.y() = nan;
  Qp2Problem p;
  p.constraints = rows;
  absl::StatusOr<Qp2Solution> s = SolveQp2Checked(p);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.status().message(), HasSubstr("constraints[3].g[1]"));
  rows[3].g.y() = 0.0;
  rows[4].b = std::numeric_limits<double>::infinity();
  EXPECT_THAT(SolveQp2Checked(p).status().message(), HasSubstr("constraints[4].b"));
  rows[4].b = 0.0;
  EXPECT_TRUE(SolveQp2Checked(p).ok());
  p.lo.y() = 2.0;
  EXPECT_THAT(SolveQp2Checked(p).status().message(), HasSubstr("lo[1]"));
  p.lo.y() = -1.0;
  p.slack_weight = 0.0;
  EXPECT_THAT(SolveQp2Checked(p).status().message(), HasSubstr("slack_weight"));
  p.slack_weight = 1.0;
  p.a_nom.x() = nan;
  EXPECT_THAT(SolveQp2Checked(p).status().message(), HasSubstr("a_nom[0]"));
  p.a_nom.x() = 0.0;
  const std::vector<HalfPlane> many(61, HalfPlane{Eigen::Vector2d(1, 0), 0.0});
  p.constraints = many;
  EXPECT_THAT(SolveQp2Checked(p).status().message(), HasSubstr("constraints"));
}

TEST(Qp2Test, SixtyRowsAndHugeSlackWeightStayFinite) {
  core::RandomStream rng(7);
  std::vector<HalfPlane> rows(60);
  for (auto& r : rows) {
    r.g = Eigen::Vector2d(rng.Normal(), rng.Normal());
    r.b = rng.Normal(0.0, 5.0);
  }
  Qp2Problem p;
  p.constraints = rows;
  p.slack_weight = 1e12;
  for (int k = 0; k < 50; ++k) {
    p.a_nom = Eigen::Vector2d(rng.Uniform(-3, 3), rng.Uniform(-3, 3));
    const Qp2Solution s = SolveQp2(p);
    EXPECT_TRUE(s.a.allFinite());
    EXPECT_TRUE(std::isfinite(s.slack));
    EXPECT_LE(s.a.cwiseAbs().maxCoeff(), 1.0);
  }
}

}  // namespace
}  // namespace cosafe::safety
