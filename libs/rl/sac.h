// Soft Actor-Critic (Haarnoja et al. 2018) with twin critics, target
// critics and automatic entropy tuning, following Stable-Baselines3's SAC
// (stable_baselines3/sac/sac.py) update for update:
//
//   actor      obs -> net_arch (relu) -> [mean; log_std] (2 d outputs),
//              log_std clamped to [-20, 2] (zero gradient where clamped),
//              a = tanh(mean + exp(log_std) eps): actions in [-1, 1]^d,
//              rescaled affinely to the env box (stored scaled);
//   critics    n_critics x Q(s, a): [obs; a] -> net_arch (relu) -> 1, each
//              with a target copy (Polyak tau every target_update_interval
//              gradient steps);
//   per gradient step on a batch (s, a, r, s', done):
//     a~, log pi = actor(s)                      (reparameterised)
//     alpha = exp(log_alpha)                     (value BEFORE its update)
//     log_alpha -= Adam(-(log pi + target_entropy).mean())
//     a', log pi' = actor(s');  y = r + gamma (1 - done)
//                                  (min_i Q_targ_i(s', a') - alpha log pi')
//     critic loss 0.5 sum_i mean (Q_i(s, a) - y)^2   -> Adam on each critic
//     actor loss mean(alpha log pi - min_i Q_i(s, a~)) with the UPDATED
//     critics, backpropagated through the critics' action input
//     (Mlp::BackwardInputOnly) and the squashed Gaussian -> Adam on actor.
//   Networks use torch.nn.Linear's default init (SB3 does not re-init).
//
// Act(deterministic) = tanh(mean) rescaled; stochastic = a sample drawn from
// the exploration stream. The steady-state Update allocates nothing (every
// scratch matrix is sized for batch_size on first use).
//
// SacLagrangian (sac_lagrangian.h) reuses this class with a cost critic.
//
// Thesis eq. 3.6 (safety agents of ch. 3, off by default): with
// unsafe_loss_weight w > 0 every critic update also minimises
//   L_unsafe = w * mean_j |V(x_j) - unsafe_value|,
//   V(x) = min_i Q_i(x, tanh(mean(x)))   (eq. 3.2 with the actor's mode),
// over unsafe_batch_size states x_j drawn uniformly (with replacement) from
// a separate circular buffer of states in X_unsafe that the caller fills
// with AddUnsafeStates (the early-terminated episodes never show the safety
// agent those states, §3.5.1). The gradient goes into the critics only
// (into the critic attaining the minimum, as for the actor loss); the
// actor's action is held fixed. unsafe_value is eq. 3.6's target
// -(1 - gamma^(T+1)) / (1 - gamma) (safety::UnsafeValue). The unsafe states
// are sampled from their own random stream (DeriveSeed(seed, 5)), so the
// TD batches are the same as without the loss; the loss is skipped while
// the unsafe buffer is empty.
#pragma once

#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/nn/distributions.h"
#include "libs/nn/mlp.h"
#include "libs/nn/optim.h"
#include "libs/rl/off_policy.h"
#include "libs/rl/unsafe_state_buffer.h"

namespace cosafe::rl {

struct SacOptions {
  double learning_rate = 3e-4;        // Adam lr of actor, critics and log alpha; > 0; SB3 3e-4
  int64_t buffer_size = 1'000'000;    // replay capacity, transitions; >= 1; SB3 1e6
  int64_t learning_starts = 100;      // env steps of uniform random actions before training; >= 0; SB3 100
  int batch_size = 256;               // minibatch, transitions; >= 1; SB3 256
  double tau = 0.005;                 // Polyak coefficient of the target critics; in (0, 1]; SB3 0.005
  double gamma = 0.99;                // discount; in [0, 1]; SB3 0.99
  int train_freq = 1;                 // vector steps collected per Step; >= 1; SB3 1
  int gradient_steps = 1;             // gradient steps per Step; >= 0; SB3 1
  std::vector<int> net_arch = {256, 256};  // hidden widths of actor and critics; SB3 [256, 256]
  nn::Activation activation = nn::Activation::kRelu;  // hidden activation; SB3 relu
  int n_critics = 2;                  // number of Q networks (min over them); >= 1; SB3 2
  bool auto_entropy = true;           // learn log alpha (SB3 ent_coef="auto"); default true
  double initial_alpha = 1.0;         // initial (or fixed) entropy coefficient; > 0; SB3 1.0 ("auto_1.0")
  // Target entropy; NaN (default) means SB3's "auto": -dim(A).
  double target_entropy = std::numeric_limits<double>::quiet_NaN();
  int target_update_interval = 1;     // gradient steps between target updates; >= 1; SB3 1
  double log_std_min = -20.0;         // actor log-std clamp, lower; SB3 -20
  double log_std_max = 2.0;           // actor log-std clamp, upper; > log_std_min; SB3 2
  bool normalize_observations = false;  // running mean/std on observations; SB3: no (VecNormalize)
  uint64_t seed = 0;                  // seed of every random stream (init, sampling, noise); default 0
  // --- Eq. 3.6 unsafe-state loss (see the file comment); not in SB3 ---
  double unsafe_loss_weight = 0.0;    // w; >= 0; 0 (default) = plain SAC
  double unsafe_value = 0.0;          // target V on X_unsafe (safety::UnsafeValue); finite; default 0
  int64_t unsafe_buffer_size = 100'000;  // unsafe-state buffer capacity, states; >= 1; default 1e5
  int unsafe_batch_size = 0;          // unsafe states per update; >= 0; 0 (default) = batch_size
};

// InvalidArgument naming the field.
absl::Status ValidateSacOptions(const SacOptions& options);

class Sac : public OffPolicyAlgorithm {
 public:
  // obs_space: a box; action_space: a finite box (InvalidArgument otherwise).
  static absl::StatusOr<std::unique_ptr<Sac>> Create(const sim::Space& obs_space,
                                                     const sim::Space& action_space,
                                                     const SacOptions& options);

  std::string name() const override { return "sac"; }
  absl::Status Act(const Eigen::MatrixXd& observations, bool deterministic,
                   Eigen::MatrixXd* actions) override;
  void AppendMetrics(std::vector<Metric>* out) const override;
  absl::Status SaveCheckpoint(nn::ckpt_pb::Checkpoint* ckpt) const override;
  absl::Status LoadCheckpoint(const nn::ckpt_pb::Checkpoint& ckpt) override;
  absl::Status Update(const ReplayBatch& batch) override;

  const SacOptions& options() const { return options_; }
  double alpha() const { return static_cast<double>(std::exp(log_alpha_(0))); }
  double target_entropy() const { return target_entropy_; }
  const nn::Mlp& actor() const { return actor_; }
  const nn::Mlp& critic(int i) const { return critics_[static_cast<size_t>(i)]; }
  const nn::Mlp& critic_target(int i) const { return critic_targets_[static_cast<size_t>(i)]; }
  // Q-value min_i Q_i(s, a) for raw observations and env-space actions
  // (tests and diagnostics; allocates).
  Eigen::RowVectorXf QValues(const Eigen::MatrixXd& observations, const Eigen::MatrixXd& actions);

  // Eq. 3.6: stores raw observations (obs_dim x N, one state of X_unsafe per
  // column) in the unsafe-state buffer (circular, unsafe_buffer_size).
  // FailedPrecondition when unsafe_loss_weight == 0; InvalidArgument on a
  // row mismatch or a non-finite value (nothing stored). Allocation-free.
  absl::Status AddUnsafeStates(const Eigen::Ref<const Eigen::MatrixXd>& states) override;
  // Unsafe states currently stored (<= unsafe_buffer_size).
  int64_t unsafe_states_stored() const { return unsafe_states_.size(); }
  // L_unsafe (with its weight) and mean V over the unsafe batch of the
  // latest update (0 when the loss did not run).
  double last_unsafe_loss() const { return last_unsafe_loss_; }
  double last_unsafe_v() const { return last_unsafe_v_; }

 protected:
  // Cost machinery used by SacLagrangian: a cost critic (or twin) and the
  // multiplier lambda; disabled for plain SAC.
  struct CostConfig {
    bool enabled = false;
    int n_cost_critics = 1;
    double cost_gamma = 0.99;
    double cost_limit_q = 0.0;   // budget on E[Q_c(s, pi(s))]
    double lambda_lr = 3e-3;
    double initial_lambda = 0.0;
    double lambda_max = 1e3;
  };
  Sac(const sim::Space& obs_space, const sim::Space& action_space, const SacOptions& options,
      const CostConfig& cost);
  absl::Status CollectActions(TrainContext& ctx, const Eigen::MatrixXd& obs, bool random,
                              Eigen::MatrixXd* env_actions, Eigen::MatrixXd* stored) override;

  double lambda() const { return static_cast<double>(lambda_(0)); }
  const nn::Mlp& cost_critic(int i) const { return cost_critics_[static_cast<size_t>(i)]; }
  double last_mean_cost_q() const { return last_cost_q_; }

 private:
  void ActorHead(const nn::Mlp::Matrix& out, Eigen::MatrixXf* mean, Eigen::MatrixXf* log_std,
                 Eigen::MatrixXf* clamp_mask) const;

  SacOptions options_;
  CostConfig cost_;
  double target_entropy_ = 0.0;
  int obs_dim_ = 0;
  int act_dim_ = 0;

  nn::Mlp actor_;
  nn::Adam actor_opt_;
  std::vector<nn::Mlp> critics_;
  std::vector<nn::Mlp> critic_targets_;
  std::vector<nn::Adam> critic_opts_;
  Eigen::VectorXf log_alpha_;
  Eigen::VectorXf log_alpha_grad_;
  nn::Adam alpha_opt_;

  // Cost critics (SacLagrangian).
  std::vector<nn::Mlp> cost_critics_;
  std::vector<nn::Mlp> cost_critic_targets_;
  std::vector<nn::Adam> cost_critic_opts_;
  Eigen::VectorXf lambda_;
  Eigen::VectorXf lambda_grad_;
  nn::Adam lambda_opt_;

  // --- update scratch (sized on first Update) ---
  nn::MlpWorkspace ws_actor_;       // actor on s (kept for the actor backward)
  nn::MlpWorkspace ws_actor_next_;  // actor on s'
  std::vector<nn::MlpWorkspace> ws_q_;       // critic i on (s, a)
  std::vector<nn::MlpWorkspace> ws_q_pi_;    // critic i on (s, a~)
  std::vector<nn::MlpWorkspace> ws_q_targ_;  // target i on (s', a')
  std::vector<nn::MlpWorkspace> ws_c_;
  std::vector<nn::MlpWorkspace> ws_c_pi_;
  std::vector<nn::MlpWorkspace> ws_c_targ_;
  Eigen::MatrixXf mean_, log_std_, clamp_mask_, eps_, u_, a_pi_;
  Eigen::MatrixXf mean_n_, log_std_n_, clamp_mask_n_, eps_n_, u_n_, a_n_;
  Eigen::RowVectorXf logp_, logp_n_;
  Eigen::MatrixXf sa_, sa_pi_, sa_next_;
  std::vector<Eigen::MatrixXf> qs_;  // per critic, 1 x B
  Eigen::MatrixXf min_q_, target_, dq_;
  Eigen::MatrixXi arg_;
  Eigen::MatrixXf dl_da_, dmean_, dlogstd_, dout_;
  Eigen::RowVectorXf dl_dlogp_;
  // --- Act scratch ---
  nn::MlpWorkspace ws_act_;
  Eigen::MatrixXf act_obs_, act_mean_, act_log_std_, act_mask_, act_eps_, act_u_, act_a_;
  Eigen::RowVectorXf act_logp_;
  // --- eq. 3.6 unsafe-state loss ---
  // Samples an unsafe batch and runs the actor (mode) and every critic on
  // it with the current parameters; false when the loss is off or the
  // buffer is empty.
  bool PrepareUnsafeLoss();
  // Adds d(w * mean |V(x_u) - unsafe_value|) / d params of critic i to its
  // grads() (after the TD gradient was written; kAccumulate).
  void AccumulateUnsafeGradient(size_t i);
  UnsafeStateBuffer unsafe_states_;  // eq. 3.6's store (enabled iff w > 0)
  Eigen::MatrixXd unsafe_batch_raw_;
  Eigen::MatrixXf unsafe_batch_obs_, unsafe_mean_, unsafe_log_std_, unsafe_mask_, unsafe_a_,
      unsafe_sa_, unsafe_min_q_, unsafe_dq_;
  Eigen::MatrixXi unsafe_arg_;
  nn::MlpWorkspace ws_actor_unsafe_;
  std::vector<nn::MlpWorkspace> ws_q_unsafe_;
  double last_unsafe_loss_ = 0.0;
  double last_unsafe_v_ = 0.0;
  // --- metrics ---
  double last_actor_loss_ = 0.0;
  double last_critic_loss_ = 0.0;
  double last_alpha_loss_ = 0.0;
  double last_cost_q_ = 0.0;
  double last_cost_critic_loss_ = 0.0;
};

}  // namespace cosafe::rl
