#include "libs/nn/distributions.h"

#include <algorithm>
#include <cmath>

#include "libs/core/check.h"

namespace cosafe::nn {
namespace {

constexpr double kLog2Pi = 1.8378770664093454836;  // log(2 pi)
constexpr double kLog2 = 0.69314718055994530942;

template <typename M>
void EnsureSize(M* m, Eigen::Index rows, Eigen::Index cols) {
  if (m->rows() != rows || m->cols() != cols) m->resize(rows, cols);
}

// log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), elementwise, stable.
template <typename ArrayExpr>
auto LogOneMinusTanhSq(const ArrayExpr& u) {
  using Scalar = typename ArrayExpr::Scalar;
  const auto x = Scalar(-2) * u;
  const auto softplus = x.max(Scalar(0)) + (-x.abs()).exp().log1p();
  return Scalar(2) * (Scalar(kLog2) - u - softplus);
}

}  // namespace

// ------------------------------------------------------------ DiagGaussian

template <typename Scalar>
void DiagGaussianT<Scalar>::Sample(const typename T::MatrixRef& mean,
                                   const typename T::VectorRef& log_std, core::RandomStream& rng,
                                   typename T::Matrix* actions) {
  COSAFE_CHECK(log_std.size() == mean.rows(), "DiagGaussian::Sample: log_std size {} vs dim {}",
               log_std.size(), mean.rows());
  EnsureSize(actions, mean.rows(), mean.cols());
  for (Eigen::Index b = 0; b < mean.cols(); ++b) {
    for (Eigen::Index i = 0; i < mean.rows(); ++i) {
      const Scalar eps = static_cast<Scalar>(rng.Normal());
      (*actions)(i, b) = mean(i, b) + std::exp(log_std(i)) * eps;
    }
  }
}

template <typename Scalar>
void DiagGaussianT<Scalar>::LogProb(const typename T::MatrixRef& mean,
                                    const typename T::VectorRef& log_std,
                                    const typename T::MatrixRef& actions,
                                    typename T::RowVector* log_prob) {
  COSAFE_CHECK(log_std.size() == mean.rows() && actions.rows() == mean.rows() &&
                   actions.cols() == mean.cols(),
               "DiagGaussian::LogProb: shape mismatch");
  const Eigen::Index d = mean.rows();
  const Scalar constant =
      -log_std.sum() - static_cast<Scalar>(0.5 * kLog2Pi * static_cast<double>(d));
  if (log_prob->cols() != mean.cols()) log_prob->resize(mean.cols());
  for (Eigen::Index b = 0; b < mean.cols(); ++b) {
    Scalar quad = 0;
    for (Eigen::Index i = 0; i < d; ++i) {
      const Scalar z = (actions(i, b) - mean(i, b)) * std::exp(-log_std(i));
      quad += z * z;
    }
    (*log_prob)(b) = Scalar(-0.5) * quad + constant;
  }
}

template <typename Scalar>
Scalar DiagGaussianT<Scalar>::Entropy(const typename T::VectorRef& log_std) {
  return log_std.sum() +
         static_cast<Scalar>(0.5 * static_cast<double>(log_std.size()) * (1.0 + kLog2Pi));
}

template <typename Scalar>
void DiagGaussianT<Scalar>::LogProbBackward(const typename T::MatrixRef& mean,
                                            const typename T::VectorRef& log_std,
                                            const typename T::MatrixRef& actions,
                                            const typename T::RowVectorRef& dlogp,
                                            typename T::Matrix* dmean,
                                            typename T::Vector* dlog_std) {
  COSAFE_CHECK(log_std.size() == mean.rows() && actions.rows() == mean.rows() &&
                   actions.cols() == mean.cols() && dlogp.cols() == mean.cols(),
               "DiagGaussian::LogProbBackward: shape mismatch");
  const Eigen::Index d = mean.rows();
  if (dmean != nullptr) EnsureSize(dmean, d, mean.cols());
  if (dlog_std != nullptr) {
    COSAFE_CHECK(dlog_std->size() == d, "DiagGaussian::LogProbBackward: dlog_std size {} vs {}",
                 dlog_std->size(), d);
  }
  for (Eigen::Index b = 0; b < mean.cols(); ++b) {
    const Scalar g = dlogp(b);
    for (Eigen::Index i = 0; i < d; ++i) {
      const Scalar inv_sigma = std::exp(-log_std(i));
      const Scalar z = (actions(i, b) - mean(i, b)) * inv_sigma;
      if (dmean != nullptr) (*dmean)(i, b) = g * z * inv_sigma;
      if (dlog_std != nullptr) (*dlog_std)(i) += g * (z * z - Scalar(1));
    }
  }
}

// -------------------------------------------------------- SquashedGaussian

template <typename Scalar>
void SquashedGaussianT<Scalar>::Sample(const typename T::MatrixRef& mean,
                                       const typename T::MatrixRef& log_std,
                                       core::RandomStream& rng, typename T::Matrix* eps,
                                       typename T::Matrix* u, typename T::Matrix* actions,
                                       typename T::RowVector* log_prob) {
  EnsureSize(eps, mean.rows(), mean.cols());
  for (Eigen::Index b = 0; b < mean.cols(); ++b) {
    for (Eigen::Index i = 0; i < mean.rows(); ++i) {
      (*eps)(i, b) = static_cast<Scalar>(rng.Normal());
    }
  }
  SampleWithNoise(mean, log_std, *eps, u, actions, log_prob);
}

template <typename Scalar>
void SquashedGaussianT<Scalar>::SampleWithNoise(const typename T::MatrixRef& mean,
                                                const typename T::MatrixRef& log_std,
                                                const typename T::MatrixRef& eps,
                                                typename T::Matrix* u, typename T::Matrix* actions,
                                                typename T::RowVector* log_prob) {
  COSAFE_CHECK(log_std.rows() == mean.rows() && log_std.cols() == mean.cols() &&
                   eps.rows() == mean.rows() && eps.cols() == mean.cols(),
               "SquashedGaussian::Sample: shape mismatch");
  const Eigen::Index d = mean.rows();
  EnsureSize(u, d, mean.cols());
  EnsureSize(actions, d, mean.cols());
  u->array() = mean.array() + log_std.array().exp() * eps.array();
  actions->array() = u->array().tanh();
  if (log_prob != nullptr) {
    if (log_prob->cols() != mean.cols()) log_prob->resize(mean.cols());
    const Scalar constant = static_cast<Scalar>(-0.5 * kLog2Pi * static_cast<double>(d));
    log_prob->noalias() = (Scalar(-0.5) * eps.array().square() - log_std.array() -
                           LogOneMinusTanhSq(u->array()))
                              .matrix()
                              .colwise()
                              .sum();
    log_prob->array() += constant;
  }
}

template <typename Scalar>
void SquashedGaussianT<Scalar>::LogProbFromPreTanh(const typename T::MatrixRef& mean,
                                                   const typename T::MatrixRef& log_std,
                                                   const typename T::MatrixRef& u,
                                                   typename T::RowVector* log_prob) {
  COSAFE_CHECK(log_std.rows() == mean.rows() && log_std.cols() == mean.cols() &&
                   u.rows() == mean.rows() && u.cols() == mean.cols(),
               "SquashedGaussian::LogProbFromPreTanh: shape mismatch");
  const Eigen::Index d = mean.rows();
  if (log_prob->cols() != mean.cols()) log_prob->resize(mean.cols());
  const Scalar constant = static_cast<Scalar>(-0.5 * kLog2Pi * static_cast<double>(d));
  log_prob->noalias() =
      (Scalar(-0.5) * ((u.array() - mean.array()) * (-log_std.array()).exp()).square() -
       log_std.array() - LogOneMinusTanhSq(u.array()))
          .matrix()
          .colwise()
          .sum();
  log_prob->array() += constant;
}

template <typename Scalar>
void SquashedGaussianT<Scalar>::LogProb(const typename T::MatrixRef& mean,
                                        const typename T::MatrixRef& log_std,
                                        const typename T::MatrixRef& actions,
                                        typename T::RowVector* log_prob) {
  const Scalar bound = static_cast<Scalar>(1.0 - 1e-6);
  const typename T::Matrix u = actions.array().max(-bound).min(bound).atanh().matrix();
  LogProbFromPreTanh(mean, log_std, u, log_prob);
}

template <typename Scalar>
void SquashedGaussianT<Scalar>::Mode(const typename T::MatrixRef& mean,
                                     typename T::Matrix* actions) {
  EnsureSize(actions, mean.rows(), mean.cols());
  actions->array() = mean.array().tanh();
}

template <typename Scalar>
void SquashedGaussianT<Scalar>::Backward(const typename T::MatrixRef& log_std,
                                         const typename T::MatrixRef& eps,
                                         const typename T::MatrixRef& actions,
                                         const typename T::MatrixRef& dL_da,
                                         const typename T::RowVectorRef& dL_dlogp,
                                         typename T::Matrix* dmean, typename T::Matrix* dlog_std) {
  const Eigen::Index d = actions.rows();
  const Eigen::Index n = actions.cols();
  COSAFE_CHECK(log_std.rows() == d && log_std.cols() == n && eps.rows() == d && eps.cols() == n &&
                   dL_da.rows() == d && dL_da.cols() == n && dL_dlogp.cols() == n,
               "SquashedGaussian::Backward: shape mismatch");
  if (dmean != nullptr) EnsureSize(dmean, d, n);
  if (dlog_std != nullptr) EnsureSize(dlog_std, d, n);
  for (Eigen::Index b = 0; b < n; ++b) {
    const Scalar gl = dL_dlogp(b);
    for (Eigen::Index i = 0; i < d; ++i) {
      const Scalar a = actions(i, b);
      const Scalar du = dL_da(i, b) * (Scalar(1) - a * a) + gl * Scalar(2) * a;
      if (dmean != nullptr) (*dmean)(i, b) = du;
      if (dlog_std != nullptr) {
        (*dlog_std)(i, b) = du * std::exp(log_std(i, b)) * eps(i, b) - gl;
      }
    }
  }
}

// ------------------------------------------------------------- Categorical

template <typename Scalar>
void CategoricalT<Scalar>::LogSoftmax(const typename T::MatrixRef& logits,
                                      typename T::Matrix* log_probs, typename T::Matrix* probs) {
  const Eigen::Index n = logits.rows();
  if (log_probs != nullptr) EnsureSize(log_probs, n, logits.cols());
  if (probs != nullptr) EnsureSize(probs, n, logits.cols());
  for (Eigen::Index b = 0; b < logits.cols(); ++b) {
    const Scalar mx = logits.col(b).maxCoeff();
    const Scalar lse = mx + std::log((logits.col(b).array() - mx).exp().sum());
    if (log_probs != nullptr) log_probs->col(b).array() = logits.col(b).array() - lse;
    if (probs != nullptr) probs->col(b).array() = (logits.col(b).array() - lse).exp();
  }
}

template <typename Scalar>
void CategoricalT<Scalar>::Sample(const typename T::MatrixRef& probs, core::RandomStream& rng,
                                  std::span<int32_t> actions) {
  COSAFE_CHECK(static_cast<Eigen::Index>(actions.size()) == probs.cols(),
               "Categorical::Sample: {} actions for batch {}", actions.size(), probs.cols());
  const Eigen::Index n = probs.rows();
  for (Eigen::Index b = 0; b < probs.cols(); ++b) {
    const double r = rng.Uniform01();
    double cum = 0.0;
    Eigen::Index k = 0;
    for (; k + 1 < n; ++k) {
      cum += static_cast<double>(probs(k, b));
      if (r < cum) break;
    }
    actions[static_cast<size_t>(b)] = static_cast<int32_t>(k);
  }
}

template <typename Scalar>
void CategoricalT<Scalar>::LogProb(const typename T::MatrixRef& log_probs,
                                   std::span<const int32_t> actions,
                                   typename T::RowVector* log_prob) {
  COSAFE_CHECK(static_cast<Eigen::Index>(actions.size()) == log_probs.cols(),
               "Categorical::LogProb: {} actions for batch {}", actions.size(), log_probs.cols());
  if (log_prob->cols() != log_probs.cols()) log_prob->resize(log_probs.cols());
  for (Eigen::Index b = 0; b < log_probs.cols(); ++b) {
    const int32_t a = actions[static_cast<size_t>(b)];
    COSAFE_CHECK(a >= 0 && a < log_probs.rows(), "Categorical::LogProb: action {} out of range",
                 a);
    (*log_prob)(b) = log_probs(a, b);
  }
}

template <typename Scalar>
void CategoricalT<Scalar>::Entropy(const typename T::MatrixRef& log_probs,
                                   typename T::RowVector* entropy) {
  if (entropy->cols() != log_probs.cols()) entropy->resize(log_probs.cols());
  entropy->noalias() = -(log_probs.array().exp() * log_probs.array()).matrix().colwise().sum();
}

template <typename Scalar>
void CategoricalT<Scalar>::Backward(const typename T::MatrixRef& log_probs,
                                    std::span<const int32_t> actions,
                                    const typename T::RowVectorRef& weight_logp,
                                    const typename T::RowVectorRef& weight_entropy,
                                    typename T::Matrix* dlogits) {
  const Eigen::Index n = log_probs.rows();
  const Eigen::Index batch = log_probs.cols();
  COSAFE_CHECK(static_cast<Eigen::Index>(actions.size()) == batch && weight_logp.cols() == batch &&
                   (weight_entropy.cols() == 0 || weight_entropy.cols() == batch),
               "Categorical::Backward: shape mismatch");
  EnsureSize(dlogits, n, batch);
  for (Eigen::Index b = 0; b < batch; ++b) {
    const int32_t a = actions[static_cast<size_t>(b)];
    COSAFE_CHECK(a >= 0 && a < n, "Categorical::Backward: action {} out of range", a);
    const Scalar wl = weight_logp(b);
    dlogits->col(b).array() = -wl * log_probs.col(b).array().exp();
    (*dlogits)(a, b) += wl;
    if (weight_entropy.cols() != 0) {
      const Scalar we = weight_entropy(b);
      const Scalar h = -(log_probs.col(b).array().exp() * log_probs.col(b).array()).sum();
      dlogits->col(b).array() -=
          we * log_probs.col(b).array().exp() * (log_probs.col(b).array() + h);
    }
  }
}

// ----------------------------------------------------------- EpsilonGreedy

template <typename Scalar>
void EpsilonGreedy::Argmax(
    const Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>>& q,
    std::span<int32_t> actions) {
  COSAFE_CHECK(static_cast<Eigen::Index>(actions.size()) == q.cols(),
               "EpsilonGreedy::Argmax: {} actions for batch {}", actions.size(), q.cols());
  for (Eigen::Index b = 0; b < q.cols(); ++b) {
    Eigen::Index best = 0;
    for (Eigen::Index k = 1; k < q.rows(); ++k) {
      if (q(k, b) > q(best, b)) best = k;
    }
    actions[static_cast<size_t>(b)] = static_cast<int32_t>(best);
  }
}

template <typename Scalar>
void EpsilonGreedy::Select(
    const Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>>& q,
    double epsilon, core::RandomStream& rng, std::span<int32_t> actions) {
  Argmax<Scalar>(q, actions);
  for (Eigen::Index b = 0; b < q.cols(); ++b) {
    if (rng.Uniform01() < epsilon) {
      actions[static_cast<size_t>(b)] =
          static_cast<int32_t>(rng.UniformInt(static_cast<uint64_t>(q.rows())));
    }
  }
}

double EpsilonGreedy::LinearSchedule(double start, double end, double fraction, int64_t step,
                                     int64_t total_steps) {
  if (total_steps <= 0 || fraction <= 0.0) return end;
  const double progress = static_cast<double>(step) / static_cast<double>(total_steps);
  if (progress >= fraction) return end;
  return start + progress * (end - start) / fraction;
}

template struct DiagGaussianT<float>;
template struct DiagGaussianT<double>;
template struct SquashedGaussianT<float>;
template struct SquashedGaussianT<double>;
template struct CategoricalT<float>;
template struct CategoricalT<double>;
#define COSAFE_NN_INSTANTIATE_EG(S)                                                               \
  template void EpsilonGreedy::Select<S>(                                                         \
      const Eigen::Ref<const Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic>>&, double,          \
      core::RandomStream&, std::span<int32_t>);                                                   \
  template void EpsilonGreedy::Argmax<S>(                                                         \
      const Eigen::Ref<const Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic>>&, std::span<int32_t>);
COSAFE_NN_INSTANTIATE_EG(float)
COSAFE_NN_INSTANTIATE_EG(double)
#undef COSAFE_NN_INSTANTIATE_EG

}  // namespace cosafe::nn
