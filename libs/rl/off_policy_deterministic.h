// The deterministic actor-critic shared by TD3 (td3.h) and DDPG (ddpg.h),
// following Stable-Baselines3's TD3.train (SB3's DDPG is TD3 with
// policy_delay 1, target_policy_noise 0 and one critic):
//
//   actor       obs -> net_arch (relu) -> d, tanh output: actions in [-1, 1]^d,
//               rescaled affinely to the env box (the buffer keeps them scaled);
//   critics     n_critics x Q(s, a): [obs; a] -> net_arch (relu) -> 1;
//   targets     copies of actor and critics, Polyak tau after every actor update;
//   per gradient step (n = update count, from 1):
//     a' = clip(actor_targ(s') + clip(N(0, target_policy_noise), +-noise_clip), -1, 1)
//     y  = r + gamma (1 - done) min_i Q_targ_i(s', a')
//     critic loss sum_i mean (Q_i(s, a) - y)^2 -> Adam on each critic
//     if n % policy_delay == 0: actor loss -mean Q_0(s, actor(s)) (through the
//       critic's action input) -> Adam on the actor; Polyak on all targets.
//   exploration: clip(actor(s) + N(0, exploration_noise), -1, 1) in the
//   scaled space (SB3 NormalActionNoise); uniform random during
//   learning_starts. Act(deterministic) = actor(s); Act(stochastic) adds the
//   same exploration noise.
//   Networks use torch.nn.Linear's default init.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "libs/nn/mlp.h"
#include "libs/nn/optim.h"
#include "libs/rl/off_policy.h"

namespace cosafe::rl {

// Everything the shared implementation needs (filled from Td3Options or
// DdpgOptions).
struct DeterministicActorCriticConfig {
  double learning_rate = 1e-3;
  double tau = 0.005;
  double gamma = 0.99;
  std::vector<int> net_arch = {400, 300};
  nn::Activation activation = nn::Activation::kRelu;
  int n_critics = 2;
  int policy_delay = 2;
  double target_policy_noise = 0.2;
  double target_noise_clip = 0.5;
  double exploration_noise = 0.1;
};

// InvalidArgument naming the field.
absl::Status ValidateDeterministicActorCriticConfig(const DeterministicActorCriticConfig& c);

class DeterministicActorCritic : public OffPolicyAlgorithm {
 public:
  absl::Status Act(const Eigen::MatrixXd& observations, bool deterministic,
                   Eigen::MatrixXd* actions) override;
  void AppendMetrics(std::vector<Metric>* out) const override;
  absl::Status SaveCheckpoint(nn::ckpt_pb::Checkpoint* ckpt) const override;
  absl::Status LoadCheckpoint(const nn::ckpt_pb::Checkpoint& ckpt) override;
  absl::Status Update(const ReplayBatch& batch) override;

  const nn::Mlp& actor() const { return actor_; }
  const nn::Mlp& actor_target() const { return actor_target_; }
  const nn::Mlp& critic(int i) const { return critics_[static_cast<size_t>(i)]; }

 protected:
  DeterministicActorCritic(const sim::Space& obs_space, const sim::Space& action_space,
                           const OffPolicySchedule& schedule,
                           const DeterministicActorCriticConfig& config);
  absl::Status CollectActions(TrainContext& ctx, const Eigen::MatrixXd& obs, bool random,
                              Eigen::MatrixXd* env_actions, Eigen::MatrixXd* stored) override;

 private:
  // Actor output (scaled) for `obs` (+ exploration noise when !deterministic)
  // into act_a_, then env actions.
  void ActScaled(const Eigen::MatrixXd& observations, bool deterministic,
                 Eigen::MatrixXd* actions);

  DeterministicActorCriticConfig config_;
  int obs_dim_ = 0;
  int act_dim_ = 0;
  nn::Mlp actor_;
  nn::Mlp actor_target_;
  nn::Adam actor_opt_;
  std::vector<nn::Mlp> critics_;
  std::vector<nn::Mlp> critic_targets_;
  std::vector<nn::Adam> critic_opts_;

  nn::MlpWorkspace ws_actor_, ws_actor_targ_;
  std::vector<nn::MlpWorkspace> ws_q_, ws_q_targ_;
  nn::MlpWorkspace ws_q_pi_;
  Eigen::MatrixXf a_next_, sa_, sa_next_, sa_pi_, a_pi_, dq_, dl_da_;
  Eigen::MatrixXf min_q_, target_;
  std::vector<Eigen::MatrixXf> qs_;
  nn::MlpWorkspace ws_act_;
  Eigen::MatrixXf act_obs_, act_a_;
  double last_actor_loss_ = 0.0;
  double last_critic_loss_ = 0.0;
};

}  // namespace cosafe::rl
