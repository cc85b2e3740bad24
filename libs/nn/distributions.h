// Batched action distributions for the RL algorithms, with the gradients
// the algorithms need so that no autograd is required.
//
// Layout: like mlp.h, a batch of B d-dimensional quantities is a d x B
// matrix (one column per sample); per-sample scalars (log-probs,
// entropies) are 1 x B row vectors. Discrete actions are int32 spans of
// length B. Every function writes into caller-owned outputs that are
// resized only when their shape changes, so steady-state calls allocate
// nothing. Randomness comes from a core::RandomStream; columns are drawn in
// order, rows within a column in order.
//
//   DiagGaussianT     PPO/A2C continuous actions: mean from the network,
//                     log-std a state-independent learned vector.
//   SquashedGaussianT SAC: a = tanh(mu + sigma * eps), reparameterised.
//   CategoricalT      discrete policies (logits -> softmax).
//   EpsilonGreedy     DQN exploration over Q-values.
#pragma once

#include <cstdint>
#include <span>

#include "Eigen/Core"
#include "libs/core/random.h"

namespace cosafe::nn {

template <typename Scalar>
struct DistTypes {
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  using RowVector = Eigen::Matrix<Scalar, 1, Eigen::Dynamic>;
  using MatrixRef = Eigen::Ref<const Matrix>;
  using VectorRef = Eigen::Ref<const Vector>;
  using RowVectorRef = Eigen::Ref<const RowVector>;
};

// Diagonal Gaussian N(mean, diag(exp(log_std))^2) with one log-std vector
// shared by the whole batch (SB3 DiagGaussianDistribution).
template <typename Scalar>
struct DiagGaussianT {
  using T = DistTypes<Scalar>;

  // actions = mean + exp(log_std) * N(0, I). mean: d x B, log_std: d.
  static void Sample(const typename T::MatrixRef& mean, const typename T::VectorRef& log_std,
                     core::RandomStream& rng, typename T::Matrix* actions);
  // Per-sample log-density of `actions` (d x B) -> 1 x B:
  //   sum_i -0.5 ((a_i - mu_i) / sigma_i)^2 - log sigma_i - 0.5 log(2 pi).
  static void LogProb(const typename T::MatrixRef& mean, const typename T::VectorRef& log_std,
                      const typename T::MatrixRef& actions, typename T::RowVector* log_prob);
  // Entropy, identical for every sample: sum_i log sigma_i + 0.5 d (1 + log 2 pi).
  // Its gradient w.r.t. each log_std_i is 1.
  static Scalar Entropy(const typename T::VectorRef& log_std);
  // Backpropagates a loss L that depends on log_prob (dL/dlogp, 1 x B):
  //   dL/dmean    (d x B)  = dL/dlogp * (a - mu) / sigma^2   (overwritten)
  //   dL/dlog_std (d)     += sum_b dL/dlogp_b * (((a - mu) / sigma)^2 - 1)
  // dlog_std is ACCUMULATED (add an entropy bonus's gradient separately);
  // pass nullptr to skip either output.
  static void LogProbBackward(const typename T::MatrixRef& mean,
                              const typename T::VectorRef& log_std,
                              const typename T::MatrixRef& actions,
                              const typename T::RowVectorRef& dlogp, typename T::Matrix* dmean,
                              typename T::Vector* dlog_std);
};

// tanh-squashed Gaussian (SB3 SquashedDiagGaussianDistribution, SAC):
//   u = mu + sigma * eps, eps ~ N(0, I),  a = tanh(u)  in (-1, 1)^d
//   log pi(a) = sum_i log N(u_i; mu_i, sigma_i) - log(1 - tanh(u_i)^2)
// with log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)) (stable for any u).
// log_std is per sample here (d x B, state-dependent); clamping it (SB3:
// [-20, 2]) is the caller's job.
template <typename Scalar>
struct SquashedGaussianT {
  using T = DistTypes<Scalar>;

  // Draws eps (d x B) and returns the reparameterised sample: u (pre-tanh),
  // actions = tanh(u), and log_prob (1 x B). eps is kept for Backward.
  static void Sample(const typename T::MatrixRef& mean, const typename T::MatrixRef& log_std,
                     core::RandomStream& rng, typename T::Matrix* eps, typename T::Matrix* u,
                     typename T::Matrix* actions, typename T::RowVector* log_prob);
  // Same with eps given (deterministic tests, or eps = 0 for the mode).
  static void SampleWithNoise(const typename T::MatrixRef& mean,
                              const typename T::MatrixRef& log_std,
                              const typename T::MatrixRef& eps, typename T::Matrix* u,
                              typename T::Matrix* actions, typename T::RowVector* log_prob);
  // log pi of a = tanh(u) given the pre-tanh value u (d x B) -> 1 x B.
  static void LogProbFromPreTanh(const typename T::MatrixRef& mean,
                                 const typename T::MatrixRef& log_std,
                                 const typename T::MatrixRef& u, typename T::RowVector* log_prob);
  // log pi of actions in (-1, 1) (clamped to +-(1 - 1e-6), then atanh).
  // Allocates a temporary: for evaluation, not hot loops.
  static void LogProb(const typename T::MatrixRef& mean, const typename T::MatrixRef& log_std,
                      const typename T::MatrixRef& actions, typename T::RowVector* log_prob);
  // The mode used for deterministic evaluation: tanh(mean).
  static void Mode(const typename T::MatrixRef& mean, typename T::Matrix* actions);

  // Backpropagation through the reparameterised sample. For a loss
  // L = sum_b f_b(a_b, log pi_b) (e.g. SAC's actor loss
  // mean_b [alpha log pi_b - Q(s_b, a_b)]) the caller provides
  //   dL_da    (d x B): e.g. -dQ/da / B, from the critic's input gradient,
  //   dL_dlogp (1 x B): e.g. alpha / B,
  // and gets (overwritten, d x B):
  //   dL/du      = dL_da * (1 - a^2) + dL_dlogp * 2 a
  //   dL/dmean   = dL/du
  //   dL/dlogstd = dL/du * sigma * eps - dL_dlogp
  // (eps held fixed; d log pi / d u = 2 tanh u and d log pi / d log sigma =
  // -1 at fixed eps). Either output may be nullptr.
  static void Backward(const typename T::MatrixRef& log_std, const typename T::MatrixRef& eps,
                       const typename T::MatrixRef& actions, const typename T::MatrixRef& dL_da,
                       const typename T::RowVectorRef& dL_dlogp, typename T::Matrix* dmean,
                       typename T::Matrix* dlog_std);
};

// Categorical over n classes from logits (n x B).
template <typename Scalar>
struct CategoricalT {
  using T = DistTypes<Scalar>;

  // Numerically stable log-softmax and softmax (n x B); either may be null.
  static void LogSoftmax(const typename T::MatrixRef& logits, typename T::Matrix* log_probs,
                         typename T::Matrix* probs);
  // One class per column from probs (n x B, columns summing to 1).
  static void Sample(const typename T::MatrixRef& probs, core::RandomStream& rng,
                     std::span<int32_t> actions);
  // Per-sample log-prob of `actions` given log-softmax output -> 1 x B.
  static void LogProb(const typename T::MatrixRef& log_probs, std::span<const int32_t> actions,
                      typename T::RowVector* log_prob);
  // Per-sample entropy -sum p log p -> 1 x B.
  static void Entropy(const typename T::MatrixRef& log_probs, typename T::RowVector* entropy);
  // d/dlogits of sum_b [w_logp_b * log p(a_b) + w_ent_b * H_b] (n x B, overwritten):
  //   w_logp * (onehot(a) - p) - w_ent * p * (log p + H).
  // `weight_entropy` may be empty (no entropy term).
  static void Backward(const typename T::MatrixRef& log_probs, std::span<const int32_t> actions,
                       const typename T::RowVectorRef& weight_logp,
                       const typename T::RowVectorRef& weight_entropy, typename T::Matrix* dlogits);
};

// DQN exploration over Q-values (n x B).
struct EpsilonGreedy {
  // Per column: with probability epsilon a uniform class, else the argmax
  // (ties to the lowest index). One Uniform01 draw per column, plus one
  // UniformInt when exploring.
  template <typename Scalar>
  static void Select(const Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>>& q,
                     double epsilon, core::RandomStream& rng, std::span<int32_t> actions);
  // Argmax per column (greedy evaluation), ties to the lowest index.
  template <typename Scalar>
  static void Argmax(const Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>>& q,
                     std::span<int32_t> actions);
  // Linear schedule (SB3 get_linear_fn): start -> end over the first
  // `fraction` of `total_steps`, then end.
  static double LinearSchedule(double start, double end, double fraction, int64_t step,
                               int64_t total_steps);
};

using DiagGaussian = DiagGaussianT<float>;
using SquashedGaussian = SquashedGaussianT<float>;
using Categorical = CategoricalT<float>;

}  // namespace cosafe::nn
