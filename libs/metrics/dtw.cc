#include "libs/metrics/dtw.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "absl/strings/str_cat.h"

namespace cosafe::metrics {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

absl::Status CheckTrajectory(const char* name, const Eigen::Ref<const Eigen::Matrix2Xd>& t) {
  if (t.cols() == 0) {
    return absl::InvalidArgumentError(absl::StrCat("DTW trajectory ", name, " is empty"));
  }
  if (!t.allFinite()) {
    return absl::InvalidArgumentError(
        absl::StrCat("DTW trajectory ", name, " holds a non-finite value"));
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<double> Dtw(const Eigen::Ref<const Eigen::Matrix2Xd>& a_in,
                           const Eigen::Ref<const Eigen::Matrix2Xd>& b_in,
                           const DtwOptions& options, DtwScratch* scratch) {
  if (auto s = CheckTrajectory("a", a_in); !s.ok()) return s;
  if (auto s = CheckTrajectory("b", b_in); !s.ok()) return s;
  // DTW is symmetric: index the diagonals by the shorter trajectory.
  const bool swap = a_in.cols() > b_in.cols();
  const auto& a = swap ? b_in : a_in;
  const auto& b = swap ? a_in : b_in;
  const Eigen::Index n = a.cols();
  const Eigen::Index m = b.cols();
  Eigen::Index w = m + n;  // no band
  if (options.window >= 0) w = std::max<Eigen::Index>(options.window, m - n);

  if (w == 0) {
    // n == m and only the main diagonal is allowed.
    return (a - b).colwise().norm().sum();
  }

  // Grow-only scratch: a warm scratch never reallocates.
  DtwScratch& s = *scratch;
  if (s.ax_.size() < n) {
    s.ax_.resize(n);
    s.ay_.resize(n);
  }
  if (s.bx_.size() < m) {
    s.bx_.resize(m);
    s.by_.resize(m);
  }
  for (Eigen::Index i = 0; i < n; ++i) {
    s.ax_[i] = a(0, i);
    s.ay_[i] = a(1, i);
  }
  for (Eigen::Index j = 0; j < m; ++j) {  // reversed, so a diagonal reads b forward
    s.bx_[m - 1 - j] = b(0, j);
    s.by_[m - 1 - j] = b(1, j);
  }
  // Slot i + 1 holds row i; slots 0 and n + 1 are sentinels.
  Eigen::ArrayXd* d2 = &s.diag_[0];  // diagonal k - 2
  Eigen::ArrayXd* d1 = &s.diag_[1];  // diagonal k - 1
  Eigen::ArrayXd* cur = &s.diag_[2];
  for (Eigen::ArrayXd& d : s.diag_) {
    if (d.size() < n + 2) d.resize(n + 2);
    d.head(n + 2).setConstant(kInf);
  }
  (*d2)[0] = 0.0;  // D(-1, -1) = 0 starts the path at (0, 0)

  const Eigen::Index last = n + m - 2;
  for (Eigen::Index k = 0; k <= last; ++k) {
    Eigen::Index lo = std::max<Eigen::Index>(0, k - (m - 1));
    Eigen::Index hi = std::min<Eigen::Index>(n - 1, k);
    if (k - w > 0) lo = std::max<Eigen::Index>(lo, (k - w + 1) / 2);
    hi = std::min<Eigen::Index>(hi, (k + w) / 2);
    // With w >= max(1, m - n) every diagonal meets the band, and lo, hi
    // advance by 0 or 1 per diagonal. Reads of slots below a diagonal's range
    // would see values of an older diagonal, so the slot just below is reset
    // to +inf (required); hi never decreases, so slots above were never
    // written, and the upper mark is only defensive.
    const Eigen::Index jb = m - 1 - k + lo;  // reversed index of b for row lo
    const Eigen::Index len = hi - lo + 1;
    // Plain pointer loop: independent cells, auto-vectorised (dtw.cc is
    // compiled with -fno-math-errno so sqrt vectorises).
    const double* __restrict ax = s.ax_.data() + lo;
    const double* __restrict ay = s.ay_.data() + lo;
    const double* __restrict bx = s.bx_.data() + jb;
    const double* __restrict by = s.by_.data() + jb;
    const double* __restrict up_diag = d1->data() + lo;   // D_{k-1}[i-1] and, +1, D_{k-1}[i]
    const double* __restrict corner = d2->data() + lo;    // D_{k-2}[i-1]
    double* __restrict out = cur->data() + lo + 1;
    for (Eigen::Index t = 0; t < len; ++t) {
      const double dx = ax[t] - bx[t];
      const double dy = ay[t] - by[t];
      const double u = up_diag[t];
      const double l = up_diag[t + 1];
      const double c = corner[t];
      const double m1 = l < u ? l : u;
      const double best = c < m1 ? c : m1;
      out[t] = std::sqrt(dx * dx + dy * dy) + best;
    }
    (*cur)[lo] = kInf;
    (*cur)[hi + 2] = kInf;
    Eigen::ArrayXd* oldest = d2;
    d2 = d1;
    d1 = cur;
    cur = oldest;
  }
  return (*d1)[n];
}

absl::StatusOr<double> Dtw(const Eigen::Ref<const Eigen::Matrix2Xd>& a,
                           const Eigen::Ref<const Eigen::Matrix2Xd>& b,
                           const DtwOptions& options) {
  DtwScratch scratch;
  return Dtw(a, b, options, &scratch);
}

namespace {

// A point list is contiguous pairs of doubles: view it as 2 x n, no copy.
Eigen::Map<const Eigen::Matrix2Xd> View(std::span<const Eigen::Vector2d> points) {
  static_assert(sizeof(Eigen::Vector2d) == 2 * sizeof(double));
  return {points.empty() ? nullptr : points.front().data(), 2,
          static_cast<Eigen::Index>(points.size())};
}

}  // namespace

absl::StatusOr<double> Dtw(std::span<const Eigen::Vector2d> a, std::span<const Eigen::Vector2d> b,
                           const DtwOptions& options, DtwScratch* scratch) {
  return Dtw(View(a), View(b), options, scratch);
}

absl::StatusOr<double> Dtw(std::span<const Eigen::Vector2d> a, std::span<const Eigen::Vector2d> b,
                           const DtwOptions& options) {
  DtwScratch scratch;
  return Dtw(View(a), View(b), options, &scratch);
}

}  // namespace cosafe::metrics
