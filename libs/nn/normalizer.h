// Running mean / variance observation normaliser with Stable-Baselines3
// semantics (stable_baselines3.common.running_mean_std.RunningMeanStd +
// VecNormalize's observation path):
//   * state: mean (0), var (1), count (epsilon = 1e-4 initially), float64;
//   * Update(batch) merges the batch's population mean/var with the parallel
//     (Chan et al.) formula: delta = mb - m, n = c + nb,
//     m += delta nb / n, var = (var c + vb nb + delta^2 c nb / n) / n;
//   * Normalize(x) = clip((x - mean) / sqrt(var + norm_epsilon), -clip, clip)
//     with norm_epsilon = 1e-8, clip = 10 (SB3 defaults).
// Batches are column-major (dim x B). Allocation-free after construction.
#pragma once

#include <cstdint>

#include "Eigen/Core"
#include "absl/status/status.h"

namespace cosafe::nn {

struct NormalizerOptions {
  double clip = 10.0;          // clip_obs; <= 0 or inf disables clipping
  double norm_epsilon = 1e-8;  // under the square root
  double initial_count = 1e-4; // SB3's RunningMeanStd(epsilon=1e-4)
};

class RunningMeanStd {
 public:
  using Matrix = Eigen::MatrixXf;

  explicit RunningMeanStd(int dim, const NormalizerOptions& options = {});

  int dim() const { return static_cast<int>(mean_.size()); }
  const NormalizerOptions& options() const { return options_; }
  const Eigen::VectorXd& mean() const { return mean_; }
  const Eigen::VectorXd& var() const { return var_; }
  double count() const { return count_; }

  // Merges a batch (dim x B, B >= 1) into the running statistics.
  void Update(const Eigen::Ref<const Matrix>& batch);
  // Merges precomputed batch moments (population variance).
  void UpdateFromMoments(const Eigen::Ref<const Eigen::VectorXd>& batch_mean,
                         const Eigen::Ref<const Eigen::VectorXd>& batch_var, double batch_count);

  // out = normalised `in` (dim x B); `out` may alias `in`. Resized if needed.
  void Normalize(const Eigen::Ref<const Matrix>& in, Matrix* out) const;
  void NormalizeInPlace(Eigen::Ref<Matrix> x) const;
  // Inverse (without clipping): x = y * sqrt(var + eps) + mean.
  void Unnormalize(const Eigen::Ref<const Matrix>& in, Matrix* out) const;

  // Replaces the state (checkpoint load). InvalidArgument on a size mismatch,
  // a non-finite value, a negative variance or count <= 0.
  absl::Status SetState(const Eigen::Ref<const Eigen::VectorXd>& mean,
                        const Eigen::Ref<const Eigen::VectorXd>& var, double count);

 private:
  void RefreshScale();

  NormalizerOptions options_;
  Eigen::VectorXd mean_;
  Eigen::VectorXd var_;
  double count_;
  // Derived, float: 1 / sqrt(var + eps) and mean, so Normalize is one pass.
  Eigen::VectorXf inv_std_f_;
  Eigen::VectorXf mean_f_;
  // Scratch for Update.
  Eigen::VectorXd batch_mean_;
  Eigen::VectorXd batch_var_;
};

}  // namespace cosafe::nn
