// Proximal Policy Optimization (Schulman et al. 2017) with the semantics
// and defaults of Stable-Baselines3's PPO + MlpPolicy (SB3 >= 1.8) for Box
// action spaces:
//
//  * Policy: a diagonal Gaussian. The actor MLP maps obs -> mean
//    (obs_dim -> [64, 64] tanh -> act_dim identity); the log-std is a
//    state-independent learned vector initialised to log_std_init. The
//    critic is a separate MLP (obs_dim -> [64, 64] tanh -> 1). Orthogonal
//    init with SB3's gains: hidden sqrt(2), policy head 0.01, value head 1,
//    biases 0.
//  * Rollout: n_steps vector steps of N envs into a RolloutBuffer. The
//    stored action is the raw Gaussian sample; the env receives it clipped
//    to the action box. On a truncation (truncated and not terminated) the
//    reward gets gamma * V(final observation), then GAE(lambda) (gae.h).
//  * Update: n_epochs passes over the buffer in a fresh random permutation,
//    minibatches of batch_size (the last one may be smaller when
//    batch_size does not divide n_steps * N, as in SB3). Per minibatch:
//      advantages normalised (mean 0, unbiased std, +1e-8) if enabled;
//      ratio = exp(log pi(a|s) - log pi_old(a|s));
//      policy_loss  = -mean(min(A ratio, A clip(ratio, 1 - eps, 1 + eps)))
//      value_loss   = mean((R - V_pred)^2),  V_pred = V (unclipped, SB3
//                     default) or V_old + clip(V - V_old, -c_vf, c_vf)
//      entropy_loss = -mean(entropy)
//      loss = policy_loss + ent_coef entropy_loss + vf_coef value_loss
//      approx_kl = mean((ratio - 1) - log ratio); with target_kl > 0 the
//      epoch loop stops BEFORE the step of the first minibatch whose
//      approx_kl > 1.5 target_kl (SB3);
//      gradients of actor, critic and log-std clipped JOINTLY to
//      max_grad_norm, then one Adam step (eps 1e-5, SB3's policy optimiser)
//      on each (Adam is elementwise, so this equals one Adam over all).
//  * Optional observation normaliser (SB3 VecNormalize's observation path,
//    off by default): statistics are updated with every observation the
//    policy acts on during training, and every network input (training,
//    bootstrapping and Act) is normalised with the current statistics.
//
// Determinism: parameters come from the stream DeriveSeed(seed, 1), action
// sampling from DeriveSeed(seed, 2), minibatch shuffling from
// DeriveSeed(seed, 3); one thread. Memory: after the first Step every
// buffer, workspace and scratch matrix is sized; subsequent Steps (collect +
// update) and TrainMinibatch do not allocate.
//
// Discrete action spaces are not supported (InvalidArgument).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/core/random.h"
#include "libs/nn/mlp.h"
#include "libs/nn/normalizer.h"
#include "libs/nn/optim.h"
#include "libs/rl/algorithm.h"
#include "libs/rl/rollout_buffer.h"
#include "libs/sim/space.h"

namespace cosafe::rl {

struct PpoOptions {
  double learning_rate = 3e-4;  // Adam step size, >= 0 (constant schedule); SB3 3e-4
  int n_steps = 2048;           // vector steps per rollout per env, >= 1; SB3 2048
  int batch_size = 64;          // minibatch size in transitions, >= 1 and
                                // <= n_steps * num_envs; SB3 64
  int n_epochs = 10;            // passes over each rollout, >= 1; SB3 10
  double gamma = 0.99;          // discount, in [0, 1]; SB3 0.99
  double gae_lambda = 0.95;     // GAE lambda, in [0, 1]; SB3 0.95
  double clip_range = 0.2;      // surrogate clip epsilon, > 0; SB3 0.2
  double clip_range_vf = 0.0;   // value clip (in value units); 0 = no value
                                // clipping (SB3 None); else > 0
  bool normalize_advantage = true;  // per-minibatch advantage normalisation; SB3 true
  double ent_coef = 0.0;        // entropy bonus coefficient, >= 0; SB3 0
  double vf_coef = 0.5;         // value-loss coefficient, >= 0; SB3 0.5
  double max_grad_norm = 0.5;   // global gradient-norm clip, > 0; SB3 0.5
  double target_kl = 0.0;       // KL early stop threshold; 0 = none (SB3 None); else > 0
  std::vector<int> policy_hidden = {64, 64};  // actor hidden widths; SB3 [64, 64]
  std::vector<int> value_hidden = {64, 64};   // critic hidden widths; SB3 [64, 64]
  nn::Activation activation = nn::Activation::kTanh;  // hidden activation; SB3 tanh
  double log_std_init = 0.0;    // initial log-std (all dims), finite; SB3 0
  bool ortho_init = true;       // orthogonal init with SB3 gains (else torch default); SB3 true
  double adam_eps = 1e-5;       // Adam epsilon, > 0; SB3 ActorCriticPolicy sets 1e-5
  bool normalize_observations = false;  // running mean/std obs normaliser; default off
  uint64_t seed = 0;            // run seed (streams: see the file comment)
};

// InvalidArgument naming the field. num_envs (> 0) is needed for the
// batch_size bound; pass 0 to skip that check.
absl::Status ValidatePpoOptions(const PpoOptions& options, int num_envs = 0);

// What the loss needs of one minibatch (B columns / entries, float32).
struct PpoMinibatch {
  Eigen::MatrixXf observations;  // obs_dim x B (already normalised if enabled)
  Eigen::MatrixXf actions;       // act_dim x B, raw samples
  Eigen::RowVectorXf old_log_probs;
  Eigen::RowVectorXf advantages;  // raw GAE advantages (normalised inside)
  Eigen::RowVectorXf returns;
  Eigen::RowVectorXf old_values;

  void Resize(int obs_dim, int act_dim, Eigen::Index batch);
  Eigen::Index size() const { return observations.cols(); }
};

struct PpoLossStats {
  double loss = 0.0;          // total loss
  double policy_loss = 0.0;
  double value_loss = 0.0;
  double entropy_loss = 0.0;  // -entropy
  double approx_kl = 0.0;
  double clip_fraction = 0.0; // fraction of samples with |ratio - 1| > clip_range
  double grad_norm = 0.0;     // joint gradient norm before clipping (TrainMinibatch only)
};

struct PpoLossOptions {
  double clip_range = 0.2;
  double clip_range_vf = 0.0;  // 0 = no value clipping
  double ent_coef = 0.0;
  double vf_coef = 0.5;
  bool normalize_advantage = true;
};

// The PPO loss and its exact gradient for one minibatch, without autograd.
// Templated so the gradient can be checked by finite differences in double
// precision; PPO uses float. Holds its own scratch: allocation-free after
// the first call with a given minibatch size.
template <typename Scalar>
class PpoLossT {
 public:
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  using RowVector = Eigen::Matrix<Scalar, 1, Eigen::Dynamic>;

  // Computes the loss of the minibatch (obs, actions, ... as in
  // PpoMinibatch, in Scalar) and OVERWRITES actor.grads(), critic.grads()
  // and *log_std_grad with its gradient.
  PpoLossStats Compute(nn::MlpT<Scalar>& actor, nn::MlpT<Scalar>& critic, const Vector& log_std,
                       const Matrix& observations, const Matrix& actions,
                       const RowVector& old_log_probs, const RowVector& advantages,
                       const RowVector& returns, const RowVector& old_values,
                       const PpoLossOptions& options, Vector* log_std_grad);

 private:
  nn::MlpWorkspaceT<Scalar> actor_ws_;
  nn::MlpWorkspaceT<Scalar> critic_ws_;
  RowVector log_prob_;
  RowVector adv_;
  RowVector dlogp_;
  RowVector dvalue_;
  Matrix dmean_;
};

using PpoLoss = PpoLossT<float>;
extern template class PpoLossT<float>;
extern template class PpoLossT<double>;

class Ppo final : public Algorithm {
 public:
  // Builds the networks for `observation_space` (a Box) and
  // `action_space` (a Box with finite bounds). InvalidArgument for bad
  // options or spaces.
  static absl::StatusOr<std::unique_ptr<Ppo>> Create(const sim::Space& observation_space,
                                                     const sim::Space& action_space,
                                                     const PpoOptions& options);

  std::string name() const override { return "ppo"; }
  absl::Status BeginTraining(TrainContext& ctx) override;
  // One rollout of n_steps vector steps + n_epochs of minibatch updates.
  absl::Status Step(TrainContext& ctx) override;
  absl::Status Act(const Eigen::MatrixXd& observations, bool deterministic,
                   Eigen::MatrixXd* actions) override;
  void AppendMetrics(std::vector<Metric>* out) const override;
  // Networks "actor" and "critic", tensor "log_std" ({act_dim}), the
  // normaliser when enabled.
  absl::Status SaveCheckpoint(nn::ckpt_pb::Checkpoint* ckpt) const override;
  absl::Status LoadCheckpoint(const nn::ckpt_pb::Checkpoint& ckpt) override;

  // One gradient step on `minibatch` (loss, joint grad clip, Adam). Used by
  // Step and by the benchmark. Allocation-free after the first call with a
  // given minibatch size.
  PpoLossStats TrainMinibatch(const PpoMinibatch& minibatch);

  const PpoOptions& options() const { return options_; }
  nn::Mlp& actor() { return actor_; }
  nn::Mlp& critic() { return critic_; }
  Eigen::VectorXf& log_std() { return log_std_; }
  const nn::RunningMeanStd* normalizer() const { return rms_.get(); }
  // Stats averaged over the minibatches of the latest Step's update.
  const PpoLossStats& last_stats() const { return last_stats_; }
  int64_t updates() const { return updates_; }  // Adam steps taken so far
  // Epochs actually run in the latest update (< n_epochs after a KL stop).
  int last_epochs() const { return last_epochs_; }

 private:
  Ppo(const sim::Space& observation_space, const sim::Space& action_space,
      const PpoOptions& options);
  // Casts (and normalises, optionally updating the statistics) raw obs.
  void PrepareObservations(const Eigen::MatrixXd& raw, bool update_stats, Eigen::MatrixXf* out);
  void ClipToActionBox(const Eigen::MatrixXf& raw, Eigen::MatrixXd* out) const;
  void EnsureRolloutStorage(int num_envs);
  void Gather(const std::vector<int32_t>& indices, Eigen::Index start, Eigen::Index count,
              PpoMinibatch* mb) const;
  void Update();

  PpoOptions options_;
  sim::Space observation_space_;
  sim::Space action_space_;
  int obs_dim_;
  int act_dim_;
  nn::Mlp actor_;
  nn::Mlp critic_;
  Eigen::VectorXf log_std_;
  Eigen::VectorXf log_std_grad_;
  nn::Adam actor_opt_;
  nn::Adam critic_opt_;
  nn::Adam log_std_opt_;
  std::unique_ptr<nn::RunningMeanStd> rms_;
  core::RandomStream action_rng_;
  core::RandomStream shuffle_rng_;
  PpoLoss loss_;       // full minibatches (scratch sized per batch size)
  PpoLoss loss_tail_;  // the smaller last minibatch of an epoch, if any

  // Rollout storage and scratch (sized in EnsureRolloutStorage).
  std::unique_ptr<RolloutBuffer> buffer_;
  nn::MlpWorkspace rollout_actor_ws_;
  nn::MlpWorkspace rollout_critic_ws_;
  Eigen::MatrixXf obs_f_;
  Eigen::MatrixXf final_obs_f_;
  Eigen::MatrixXf act_f_;
  Eigen::RowVectorXf logp_f_;
  Eigen::MatrixXd env_actions_;
  Eigen::VectorXd rewards_;
  Eigen::VectorXd dones_;
  Eigen::VectorXd values_;
  Eigen::VectorXd log_probs_;
  Eigen::VectorXd last_values_;
  std::vector<int32_t> indices_;
  PpoMinibatch mb_full_;
  PpoMinibatch mb_tail_;

  // Act scratch.
  nn::MlpWorkspace act_ws_;
  Eigen::MatrixXf act_obs_f_;
  Eigen::MatrixXf act_out_f_;

  PpoLossStats last_stats_;
  int64_t updates_ = 0;
  int last_epochs_ = 0;
};

}  // namespace cosafe::rl
