#include "libs/nn/optim.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "libs/core/check.h"
#include "libs/core/validate.h"
#include "libs/core/status.h"

namespace cosafe::nn {

absl::Status ValidateAdamOptions(const AdamOptions& options) {
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("adam.lr", options.lr));
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("adam.beta1", options.beta1, 0.0, 1.0));
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("adam.beta2", options.beta2, 0.0, 1.0));
  if (options.beta1 >= 1.0 || options.beta2 >= 1.0) {
    return absl::InvalidArgumentError("adam.beta1 and adam.beta2 must be < 1");
  }
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("adam.eps", options.eps));
  return absl::OkStatus();
}

template <typename Scalar>
AdamT<Scalar>::AdamT(Eigen::Index size, const AdamOptions& options)
    : options_(options), m_(Vector::Zero(size)), v_(Vector::Zero(size)) {
  const absl::Status status = ValidateAdamOptions(options);
  COSAFE_CHECK(status.ok(), "{}", status.ToString());
}

template <typename Scalar>
void AdamT<Scalar>::Step(Eigen::Ref<Vector> params, const Eigen::Ref<const Vector>& grads) {
  COSAFE_CHECK(params.size() == m_.size() && grads.size() == m_.size(),
               "Adam::Step: sizes params {} grads {} optimiser {}", params.size(), grads.size(),
               m_.size());
  ++t_;
  const double bc1 = 1.0 - std::pow(options_.beta1, static_cast<double>(t_));
  const double bc2 = 1.0 - std::pow(options_.beta2, static_cast<double>(t_));
  const Scalar b1 = static_cast<Scalar>(options_.beta1);
  const Scalar b2 = static_cast<Scalar>(options_.beta2);
  const Scalar one_minus_b1 = static_cast<Scalar>(1.0 - options_.beta1);
  const Scalar one_minus_b2 = static_cast<Scalar>(1.0 - options_.beta2);
  const Scalar step_size = static_cast<Scalar>(options_.lr / bc1);
  const Scalar inv_sqrt_bc2 = static_cast<Scalar>(1.0 / std::sqrt(bc2));
  const Scalar eps = static_cast<Scalar>(options_.eps);
  m_.array() = b1 * m_.array() + one_minus_b1 * grads.array();
  v_.array() = b2 * v_.array() + one_minus_b2 * grads.array().square();
  params.array() -= step_size * m_.array() / (v_.array().sqrt() * inv_sqrt_bc2 + eps);
}

template <typename Scalar>
void AdamT<Scalar>::SetState(const Eigen::Ref<const Vector>& m, const Eigen::Ref<const Vector>& v,
                             int64_t t) {
  COSAFE_CHECK(m.size() == m_.size() && v.size() == v_.size() && t >= 0,
               "Adam::SetState: bad sizes or step");
  m_ = m;
  v_ = v;
  t_ = t;
}

template <typename Scalar>
void AdamT<Scalar>::Reset() {
  m_.setZero();
  v_.setZero();
  t_ = 0;
}

template <typename Scalar>
double GlobalNorm(std::initializer_list<std::span<const Scalar>> grads) {
  double sum = 0.0;
  for (const auto& g : grads) {
    Eigen::Map<const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>> v(g.data(),
                                                                static_cast<Eigen::Index>(g.size()));
    sum += static_cast<double>(v.squaredNorm());
  }
  return std::sqrt(sum);
}

template <typename Scalar>
double ClipGradNorm(std::initializer_list<std::span<Scalar>> grads, double max_norm) {
  double sum = 0.0;
  for (const auto& g : grads) {
    Eigen::Map<const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>> v(g.data(),
                                                                static_cast<Eigen::Index>(g.size()));
    sum += static_cast<double>(v.squaredNorm());
  }
  const double norm = std::sqrt(sum);
  const double coef = max_norm / (norm + 1e-6);
  if (coef < 1.0) {
    const Scalar c = static_cast<Scalar>(coef);
    for (const auto& g : grads) {
      Eigen::Map<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>> v(g.data(),
                                                            static_cast<Eigen::Index>(g.size()));
      v *= c;
    }
  }
  return norm;
}

template <typename Scalar>
void PolyakUpdate(const Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>>& online,
                  Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>> target, double tau) {
  COSAFE_CHECK(online.size() == target.size(), "PolyakUpdate: sizes {} vs {}", online.size(),
               target.size());
  const Scalar t = static_cast<Scalar>(tau);
  const Scalar keep = static_cast<Scalar>(1.0 - tau);
  target = keep * target + t * online;
}

#define COSAFE_NN_INSTANTIATE_OPTIM(S)                                                         \
  template class AdamT<S>;                                                                     \
  template double GlobalNorm<S>(std::initializer_list<std::span<const S>>);                   \
  template double ClipGradNorm<S>(std::initializer_list<std::span<S>>, double);               \
  template void PolyakUpdate<S>(const Eigen::Ref<const Eigen::Matrix<S, Eigen::Dynamic, 1>>&, \
                                Eigen::Ref<Eigen::Matrix<S, Eigen::Dynamic, 1>>, double);
COSAFE_NN_INSTANTIATE_OPTIM(float)
COSAFE_NN_INSTANTIATE_OPTIM(double)
#undef COSAFE_NN_INSTANTIATE_OPTIM

}  // namespace cosafe::nn
