// Dynamic Time Warping between two 2-D trajectories: the co-safety metric of
// thesis §2.5.1 (an agent's trajectory among others against its solo
// reference trajectory; lower is more similar).
//
// Convention (the classic one of Sakoe & Chiba / Berndt & Clifford, which the
// thesis cites as [39], and of the common Python packages `dtw`/`fastdtw`
// with a Euclidean metric): the point cost is the Euclidean distance
// ‖a_i - b_j‖; a warping path runs from (0, 0) to (n-1, m-1) with steps
// (1,0), (0,1), (1,1); the score is the minimum over paths of the SUM of the
// point costs along the path, not normalised by the path length:
//   D(i, j) = ‖a_i - b_j‖ + min(D(i-1, j), D(i, j-1), D(i-1, j-1)),
//   D(0, 0) = ‖a_0 - b_0‖,  DTW = D(n-1, m-1).
// It is in metres, and is symmetric in (a, b).
//
// Sakoe-Chiba band: with window w >= 0 only cells with |i - j| <= w are
// allowed. So that a path always exists the effective window is
// max(w, |n - m|) (the convention of the `dtw` and `dtaidistance`
// packages); w < 0 means no band. A band can only raise the score.
//
// Exact O(n m) time. The recurrence is evaluated along anti-diagonals
// (cells i + j = k are independent), which vectorises; memory is three
// diagonals of length min(n, m) + 2, i.e. O(min(n, m)). DtwScratch lets a
// caller reuse that memory: with a warm scratch a call allocates nothing.
#pragma once

#include <span>

#include "Eigen/Core"
#include "absl/status/statusor.h"

namespace cosafe::metrics {

struct DtwOptions {
  int window = -1;  // Sakoe-Chiba half-width in samples; < 0: no band; default -1
};

// Reusable working memory for Dtw(); grows to the largest problem seen.
class DtwScratch {
 public:
  DtwScratch() = default;

 private:
  friend absl::StatusOr<double> Dtw(const Eigen::Ref<const Eigen::Matrix2Xd>& a,
                                    const Eigen::Ref<const Eigen::Matrix2Xd>& b,
                                    const DtwOptions& options, DtwScratch* scratch);
  Eigen::ArrayXd diag_[3];  // D on anti-diagonals k-2, k-1, k (rotating)
  Eigen::ArrayXd ax_, ay_;  // shorter trajectory, structure of arrays
  Eigen::ArrayXd bx_, by_;  // longer trajectory, reversed
};

// DTW score of trajectories a and b, one 2-D point per column (2 x n, 2 x m).
// InvalidArgument if either is empty or holds a non-finite value.
// Allocation-free once `scratch` has seen a problem at least as large.
absl::StatusOr<double> Dtw(const Eigen::Ref<const Eigen::Matrix2Xd>& a,
                           const Eigen::Ref<const Eigen::Matrix2Xd>& b, const DtwOptions& options,
                           DtwScratch* scratch);

// Convenience: allocates its own scratch.
absl::StatusOr<double> Dtw(const Eigen::Ref<const Eigen::Matrix2Xd>& a,
                           const Eigen::Ref<const Eigen::Matrix2Xd>& b,
                           const DtwOptions& options = {});

// Point lists (viewed in place, not copied); allocation-free with a warm scratch.
absl::StatusOr<double> Dtw(std::span<const Eigen::Vector2d> a, std::span<const Eigen::Vector2d> b,
                           const DtwOptions& options, DtwScratch* scratch);
absl::StatusOr<double> Dtw(std::span<const Eigen::Vector2d> a, std::span<const Eigen::Vector2d> b,
                           const DtwOptions& options = {});

}  // namespace cosafe::metrics
