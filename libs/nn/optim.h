// Optimisation on flat parameter vectors (see mlp.h for the layout): Adam,
// global gradient-norm clipping and Polyak averaging of target networks.
// All are allocation-free after construction.
//
// Adam is elementwise, so one AdamT per tensor (a network's flat vector, a
// PPO log-std vector, SAC's log-alpha) is exactly equivalent to one
// optimiser over their concatenation. Gradient clipping is not elementwise:
// ClipGradNorm takes several gradient spans and clips them jointly, as
// torch.nn.utils.clip_grad_norm_ does over a parameter list.
#pragma once

#include <cstdint>
#include <initializer_list>
#include <span>

#include "Eigen/Core"
#include "absl/status/status.h"

namespace cosafe::nn {

// PyTorch defaults (torch.optim.Adam); SB3 passes its own lr per algorithm.
struct AdamOptions {
  double lr = 1e-3;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
};

// InvalidArgument naming the field: lr >= 0, betas in [0, 1), eps > 0.
absl::Status ValidateAdamOptions(const AdamOptions& options);

// Adam with bias correction, PyTorch semantics:
//   m <- b1 m + (1 - b1) g;  v <- b2 v + (1 - b2) g^2;  t <- t + 1
//   p <- p - lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)
template <typename Scalar>
class AdamT {
 public:
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;

  // `size` parameters; moments start at zero, step count at 0.
  AdamT(Eigen::Index size, const AdamOptions& options);

  // One update of `params` from `grads` (both of size()).
  void Step(Eigen::Ref<Vector> params, const Eigen::Ref<const Vector>& grads);

  Eigen::Index size() const { return m_.size(); }
  const AdamOptions& options() const { return options_; }
  void set_lr(double lr) { options_.lr = lr; }  // schedules
  int64_t step_count() const { return t_; }
  // Moments and step count, for checkpointing optimiser state.
  const Vector& first_moment() const { return m_; }
  const Vector& second_moment() const { return v_; }
  void SetState(const Eigen::Ref<const Vector>& m, const Eigen::Ref<const Vector>& v, int64_t t);
  void Reset();

 private:
  AdamOptions options_;
  Vector m_;
  Vector v_;
  int64_t t_ = 0;
};

using Adam = AdamT<float>;

// Euclidean norm of the concatenation of `grads`, accumulated in double.
template <typename Scalar>
double GlobalNorm(std::initializer_list<std::span<const Scalar>> grads);

// Global gradient-norm clipping (torch.nn.utils.clip_grad_norm_): if the
// joint norm exceeds max_norm, every gradient is scaled by
// max_norm / (norm + 1e-6). Returns the norm before clipping.
template <typename Scalar>
double ClipGradNorm(std::initializer_list<std::span<Scalar>> grads, double max_norm);
template <typename Scalar>
double ClipGradNorm(Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>> grads, double max_norm) {
  return ClipGradNorm<Scalar>({std::span<Scalar>(grads.data(), static_cast<size_t>(grads.size()))},
                              max_norm);
}

// Polyak averaging: target <- tau * online + (1 - tau) * target.
template <typename Scalar>
void PolyakUpdate(const Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>>& online,
                  Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>> target, double tau);

// A span over an Eigen vector (or any contiguous dense object).
template <typename Derived>
auto AsSpan(Eigen::PlainObjectBase<Derived>& v) {
  return std::span<typename Derived::Scalar>(v.data(), static_cast<size_t>(v.size()));
}
template <typename Derived>
auto AsSpan(const Eigen::PlainObjectBase<Derived>& v) {
  return std::span<const typename Derived::Scalar>(v.data(), static_cast<size_t>(v.size()));
}

}  // namespace cosafe::nn
