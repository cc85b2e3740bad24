// Deep Q-Network (Mnih et al. 2015) as Double DQN (van Hasselt et al. 2016),
// following Stable-Baselines3's DQN (stable_baselines3/dqn/dqn.py) except
// for the double-Q target (SB3 uses the plain max over the target network):
//
//   q_net        obs -> net_arch (relu) -> n actions, torch default init;
//   q_target     a copy, hard-updated (tau = 1) every target_update_interval
//                ENV steps (SB3 counts vector steps: the copy happens when the
//                vector-step count is a multiple of
//                max(target_update_interval / num_envs, 1));
//   per gradient step on a batch (s, a, r, s', done):
//     a* = argmax_a q_net(s', a)  (online net picks)
//     y  = r + gamma (1 - done) q_target(s', a*)  (target net evaluates)
//     loss = mean Huber_1(q_net(s, a) - y)  (smooth_l1_loss, beta 1)
//     global grad-norm clip max_grad_norm, Adam.
//   exploration: epsilon-greedy with SB3's linear schedule from
//     exploration_initial_eps to exploration_final_eps over the first
//     exploration_fraction of the training budget (ctx.total_steps());
//     uniform random actions during learning_starts.
//
// Act(deterministic) = greedy argmax; stochastic = epsilon-greedy with the
// current exploration rate (SB3 predict(deterministic=False)). The action
// space must be Discrete(n); actions are the index as a double.
//
// Thesis eq. 3.6 (safety agents of ch. 3, off by default), as in rl::Sac:
// with unsafe_loss_weight w > 0 every Update also minimises
//   L_unsafe = w * mean_j |V(x_j) - unsafe_value|,   V(x) = max_u q_net(x, u)
// (eq. 3.2 for a discrete action set) over unsafe_batch_size states x_j
// drawn uniformly (with replacement) from a separate circular buffer of raw
// observations in X_unsafe that the caller fills with AddUnsafeStates (the
// early-terminated episodes never show the safety agent those states,
// §3.5.1). The gradient flows only into the maximising output of each x_j
// (ties to the lowest index, as the greedy policy) and is added to the TD
// loss gradient before the grad-norm clip, so one Adam step sees both.
// unsafe_value is eq. 3.6's target -(1 - gamma^(T+1)) / (1 - gamma)
// (safety::UnsafeValue). The unsafe states are sampled from their own random
// stream (DeriveSeed(seed, 5)), so the TD batches are the same as without
// the loss; the loss is skipped while the unsafe buffer is empty, and w = 0
// is exactly the plain DQN. The steady-state Update allocates nothing.
// Checkpoints hold the networks only (the unsafe buffer is not saved).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/nn/mlp.h"
#include "libs/nn/optim.h"
#include "libs/rl/off_policy.h"
#include "libs/rl/unsafe_state_buffer.h"

namespace cosafe::rl {

struct DqnOptions {
  double learning_rate = 1e-4;        // Adam lr; > 0; SB3 1e-4
  int64_t buffer_size = 1'000'000;    // replay capacity, transitions; >= 1; SB3 1e6
  int64_t learning_starts = 100;      // env steps of uniform random actions; >= 0; SB3 (2.x) 100
  int batch_size = 32;                // minibatch, transitions; >= 1; SB3 32
  double tau = 1.0;                   // target update coefficient (1 = hard copy); in (0, 1]; SB3 1.0
  double gamma = 0.99;                // discount; in [0, 1]; SB3 0.99
  int train_freq = 4;                 // vector steps collected per Step; >= 1; SB3 4
  int gradient_steps = 1;             // gradient steps per Step; >= 0; SB3 1
  int64_t target_update_interval = 10000;  // env steps between target updates; >= 1; SB3 10000
  double exploration_fraction = 0.1;  // fraction of the budget over which epsilon decays; [0, 1]; SB3 0.1
  double exploration_initial_eps = 1.0;  // initial epsilon; [0, 1]; SB3 1.0
  double exploration_final_eps = 0.05;   // final epsilon; [0, 1]; SB3 0.05
  double max_grad_norm = 10.0;        // global gradient-norm clip; > 0; SB3 10
  std::vector<int> net_arch = {64, 64};  // hidden widths; SB3 [64, 64]
  nn::Activation activation = nn::Activation::kRelu;  // hidden activation; SB3 relu
  bool double_q = true;               // Double DQN target (false = SB3's max target); default true
  bool normalize_observations = false;  // running mean/std on observations; SB3: no
  uint64_t seed = 0;                  // seed of every random stream; default 0

  // --- Eq. 3.6 unsafe-state loss (see the file comment); not in SB3 ---
  double unsafe_loss_weight = 0.0;    // w; >= 0; 0 (default) = plain DQN
  double unsafe_value = 0.0;          // target V on X_unsafe (safety::UnsafeValue); finite; default 0
  int64_t unsafe_buffer_size = 100'000;  // unsafe-state buffer capacity, states; >= 1; default 1e5
  int unsafe_batch_size = 0;          // unsafe states per update; >= 0; 0 (default) = batch_size
};

// InvalidArgument naming the field.
absl::Status ValidateDqnOptions(const DqnOptions& options);

class Dqn : public OffPolicyAlgorithm {
 public:
  // obs_space: a box; action_space: Discrete(n >= 2) (InvalidArgument otherwise).
  static absl::StatusOr<std::unique_ptr<Dqn>> Create(const sim::Space& obs_space,
                                                     const sim::Space& action_space,
                                                     const DqnOptions& options);

  std::string name() const override { return "dqn"; }
  absl::Status Act(const Eigen::MatrixXd& observations, bool deterministic,
                   Eigen::MatrixXd* actions) override;
  void AppendMetrics(std::vector<Metric>* out) const override;
  absl::Status SaveCheckpoint(nn::ckpt_pb::Checkpoint* ckpt) const override;
  absl::Status LoadCheckpoint(const nn::ckpt_pb::Checkpoint& ckpt) override;
  absl::Status Update(const ReplayBatch& batch) override;

  const DqnOptions& options() const { return options_; }
  double exploration_rate() const { return epsilon_; }
  const nn::Mlp& q_net() const { return q_net_; }
  const nn::Mlp& q_target() const { return q_target_; }
  // Copies q_net into q_target (what the schedule does every interval).
  void SyncTarget();

  // Eq. 3.6: stores raw observations (obs_dim x N, one state of X_unsafe per
  // column) in the unsafe-state buffer (circular, unsafe_buffer_size).
  // FailedPrecondition when unsafe_loss_weight == 0; InvalidArgument on a
  // row mismatch or a non-finite entry (nothing stored then).
  absl::Status AddUnsafeStates(const Eigen::Ref<const Eigen::MatrixXd>& states) override;
  // Unsafe states currently stored (<= unsafe_buffer_size).
  int64_t unsafe_states_stored() const { return unsafe_states_.size(); }
  // L_unsafe (with its weight) and mean V over the unsafe batch of the
  // last Update (0 while the loss is off or the buffer is empty).
  double last_unsafe_loss() const { return last_unsafe_loss_; }
  double last_unsafe_v() const { return last_unsafe_v_; }

 protected:
  Dqn(const sim::Space& obs_space, const sim::Space& action_space, const DqnOptions& options);
  absl::Status CollectActions(TrainContext& ctx, const Eigen::MatrixXd& obs, bool random,
                              Eigen::MatrixXd* env_actions, Eigen::MatrixXd* stored) override;
  void OnVecStep(int64_t steps, int64_t total_steps, int num_envs) override;

 private:
  DqnOptions options_;
  int obs_dim_ = 0;
  int n_actions_ = 0;
  nn::Mlp q_net_;
  nn::Mlp q_target_;
  nn::Adam opt_;
  double epsilon_ = 1.0;
  int64_t vec_steps_ = 0;

  nn::MlpWorkspace ws_q_, ws_next_online_, ws_next_target_;
  Eigen::MatrixXf dq_;
  Eigen::RowVectorXf target_;
  std::vector<int32_t> next_arg_;
  nn::MlpWorkspace ws_act_;
  Eigen::MatrixXf act_obs_;
  std::vector<int32_t> act_idx_;
  double last_loss_ = 0.0;
  double last_grad_norm_ = 0.0;
  double last_q_mean_ = 0.0;

  // --- eq. 3.6 unsafe-state loss ---
  // Samples an unsafe batch, evaluates V on it and adds
  // d(w * mean |V(x_u) - unsafe_value|) / d params to q_net's gradients.
  // Returns false (and touches nothing) when the loss is off or the buffer
  // is empty.
  bool AccumulateUnsafeGradient();
  UnsafeStateBuffer unsafe_states_;  // eq. 3.6's store (enabled iff w > 0)
  Eigen::MatrixXd unsafe_batch_raw_;
  Eigen::MatrixXf unsafe_batch_obs_, unsafe_dq_;
  std::vector<int32_t> unsafe_arg_;
  nn::MlpWorkspace ws_q_unsafe_;
  double last_unsafe_loss_ = 0.0;
  double last_unsafe_v_ = 0.0;
};

}  // namespace cosafe::rl
