#include "libs/rl/off_policy_deterministic.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"
#include "libs/nn/init.h"

namespace cosafe::rl {
namespace {

nn::AdamOptions AdamWithLr(double lr) {
  nn::AdamOptions o;
  o.lr = lr;
  return o;
}

}  // namespace

absl::Status ValidateDeterministicActorCriticConfig(const DeterministicActorCriticConfig& c) {
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("learning_rate", c.learning_rate));
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("tau", c.tau, 0.0, 1.0));
  if (c.tau <= 0.0) return absl::InvalidArgumentError("tau must be in (0, 1], got 0");
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("gamma", c.gamma, 0.0, 1.0));
  COSAFE_RETURN_IF_ERROR(ValidateNetArch("net_arch", c.net_arch));
  if (c.n_critics < 1 || c.n_critics > 16) {
    return absl::InvalidArgumentError(
        absl::StrCat("n_critics must be in [1, 16], got ", c.n_critics));
  }
  if (c.policy_delay < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("policy_delay must be >= 1, got ", c.policy_delay));
  }
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("target_policy_noise", c.target_policy_noise));
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("target_noise_clip", c.target_noise_clip));
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("exploration_noise", c.exploration_noise));
  return absl::OkStatus();
}

DeterministicActorCritic::DeterministicActorCritic(const sim::Space& obs_space,
                                                   const sim::Space& action_space,
                                                   const OffPolicySchedule& schedule,
                                                   const DeterministicActorCriticConfig& config)
    : OffPolicyAlgorithm(obs_space, action_space, schedule, /*store_cost=*/false),
      config_(config),
      obs_dim_(obs_space.dim()),
      act_dim_(action_space.dim()),
      actor_(MakeSpec(obs_dim_, config.net_arch, act_dim_, config.activation,
                      nn::Activation::kTanh)),
      actor_target_(actor_.spec()),
      actor_opt_(actor_.num_params(), AdamWithLr(config.learning_rate)) {
  nn::InitMlp(actor_, nn::MlpInit::TorchDefault(), init_rng_);
  actor_target_ = actor_;
  const nn::MlpSpec qspec = MakeSpec(obs_dim_ + act_dim_, config.net_arch, 1, config.activation);
  for (int i = 0; i < config.n_critics; ++i) {
    critics_.emplace_back(qspec);
    nn::InitMlp(critics_.back(), nn::MlpInit::TorchDefault(), init_rng_);
    critic_targets_.push_back(critics_.back());
    critic_opts_.emplace_back(critics_.back().num_params(), AdamWithLr(config.learning_rate));
  }
  ws_q_.resize(critics_.size());
  ws_q_targ_.resize(critics_.size());
  qs_.resize(critics_.size());
}

absl::Status DeterministicActorCritic::Update(const ReplayBatch& batch) {
  const Eigen::Index b = batch.obs.cols();
  if (b < 1 || batch.obs.rows() != obs_dim_ || batch.actions.rows() != act_dim_) {
    return absl::InvalidArgumentError(absl::StrCat(name(), ": batch shape does not match"));
  }
  const float inv_b = 1.0f / static_cast<float>(b);
  const float gamma = static_cast<float>(config_.gamma);
  const size_t nq = critics_.size();
  const int64_t n = num_updates_ + 1;

  // Target policy smoothing.
  const nn::Mlp::Matrix& at = actor_target_.Forward(batch.next_obs, ws_actor_targ_);
  if (a_next_.rows() != act_dim_ || a_next_.cols() != b) a_next_.resize(act_dim_, b);
  const double clip = config_.target_noise_clip;
  for (Eigen::Index j = 0; j < b; ++j) {
    for (int i = 0; i < act_dim_; ++i) {
      double noise = 0.0;
      if (config_.target_policy_noise > 0.0) {
        noise = std::clamp(update_rng_.Normal(0.0, config_.target_policy_noise), -clip, clip);
      }
      a_next_(i, j) = std::clamp(at(i, j) + static_cast<float>(noise), -1.0f, 1.0f);
    }
  }
  StackRows(batch.next_obs, a_next_, &sa_next_);
  for (size_t i = 0; i < nq; ++i) qs_[i] = critic_targets_[i].Forward(sa_next_, ws_q_targ_[i]);
  if (min_q_.rows() != 1 || min_q_.cols() != b) min_q_.resize(1, b);
  for (Eigen::Index j = 0; j < b; ++j) {
    float best = qs_[0](0, j);
    for (size_t i = 1; i < nq; ++i) best = std::min(best, qs_[i](0, j));
    min_q_(0, j) = best;
  }
  if (target_.rows() != 1 || target_.cols() != b) target_.resize(1, b);
  target_.array() =
      batch.rewards.array() + gamma * (1.0f - batch.terminated.array()) * min_q_.array();

  // Critics: sum_i mean (Q_i - y)^2 (SB3 TD3: no 0.5 factor).
  StackRows(batch.obs, batch.actions, &sa_);
  if (dq_.rows() != 1 || dq_.cols() != b) dq_.resize(1, b);
  double closs = 0.0;
  for (size_t i = 0; i < nq; ++i) {
    const nn::Mlp::Matrix& q = critics_[i].Forward(sa_, ws_q_[i]);
    dq_ = (q - target_) * (2.0f * inv_b);
    closs += static_cast<double>((q - target_).squaredNorm() * inv_b);
    critics_[i].Backward(dq_, ws_q_[i], nn::ParamGrad::kOverwrite);
    critic_opts_[i].Step(critics_[i].params(), critics_[i].grads());
  }
  last_critic_loss_ = closs;

  // Delayed actor update and target updates.
  if (n % config_.policy_delay == 0) {
    const nn::Mlp::Matrix& a = actor_.Forward(batch.obs, ws_actor_);
    if (a_pi_.rows() != act_dim_ || a_pi_.cols() != b) a_pi_.resize(act_dim_, b);
    a_pi_ = a;
    StackRows(batch.obs, a_pi_, &sa_pi_);
    const nn::Mlp::Matrix& q = critics_[0].Forward(sa_pi_, ws_q_pi_);
    last_actor_loss_ = -static_cast<double>(q.mean());
    dq_.setConstant(-inv_b);
    critics_[0].BackwardInputOnly(dq_, ws_q_pi_);
    if (dl_da_.rows() != act_dim_ || dl_da_.cols() != b) dl_da_.resize(act_dim_, b);
    dl_da_ = ws_q_pi_.input_grad().bottomRows(act_dim_);
    actor_.Backward(dl_da_, ws_actor_, nn::ParamGrad::kOverwrite);
    actor_opt_.Step(actor_.params(), actor_.grads());
    for (size_t i = 0; i < nq; ++i) {
      nn::PolyakUpdate<float>(critics_[i].params(), critic_targets_[i].params(), config_.tau);
    }
    nn::PolyakUpdate<float>(actor_.params(), actor_target_.params(), config_.tau);
  }
  return absl::OkStatus();
}

void DeterministicActorCritic::ActScaled(const Eigen::MatrixXd& observations, bool deterministic,
                                         Eigen::MatrixXd* actions) {
  PrepareObservations(observations, &act_obs_);
  const nn::Mlp::Matrix& a = actor_.Forward(act_obs_, ws_act_);
  if (act_a_.rows() != a.rows() || act_a_.cols() != a.cols()) act_a_.resize(a.rows(), a.cols());
  act_a_ = a;
  if (!deterministic && config_.exploration_noise > 0.0) {
    for (Eigen::Index j = 0; j < act_a_.cols(); ++j) {
      for (Eigen::Index i = 0; i < act_a_.rows(); ++i) {
        act_a_(i, j) = std::clamp(
            act_a_(i, j) + static_cast<float>(explore_rng_.Normal(0.0, config_.exploration_noise)),
            -1.0f, 1.0f);
      }
    }
  }
  scaler_.ToEnv(act_a_, actions);
  for (Eigen::Index j = 0; j < actions->cols(); ++j) {
    actions->col(j) = actions->col(j).cwiseMax(act_space_.low).cwiseMin(act_space_.high);
  }
}

absl::Status DeterministicActorCritic::Act(const Eigen::MatrixXd& observations,
                                           bool deterministic, Eigen::MatrixXd* actions) {
  if (observations.rows() != obs_dim_ || observations.cols() < 1) {
    return absl::InvalidArgumentError(absl::StrCat(name(), ": observations are ",
                                                   observations.rows(), " x ",
                                                   observations.cols(), ", want ", obs_dim_,
                                                   " x B (B >= 1)"));
  }
  ActScaled(observations, deterministic, actions);
  return absl::OkStatus();
}

absl::Status DeterministicActorCritic::CollectActions(TrainContext& ctx,
                                                      const Eigen::MatrixXd& obs, bool random,
                                                      Eigen::MatrixXd* env_actions,
                                                      Eigen::MatrixXd* stored) {
  (void)ctx;
  (void)random;
  COSAFE_RETURN_IF_ERROR(Act(obs, /*deterministic=*/false, env_actions));
  if (stored->rows() != act_a_.rows() || stored->cols() != act_a_.cols()) {
    stored->resize(act_a_.rows(), act_a_.cols());
  }
  *stored = act_a_.cast<double>();
  return absl::OkStatus();
}

void DeterministicActorCritic::AppendMetrics(std::vector<Metric>* out) const {
  out->push_back({"actor_loss", last_actor_loss_});
  out->push_back({"critic_loss", last_critic_loss_});
  out->push_back({"n_updates", static_cast<double>(num_updates_)});
}

absl::Status DeterministicActorCritic::SaveCheckpoint(nn::ckpt_pb::Checkpoint* ckpt) const {
  nn::AddNetwork("actor", actor_, ckpt);
  nn::AddNetwork("actor_target", actor_target_, ckpt);
  for (size_t i = 0; i < critics_.size(); ++i) {
    nn::AddNetwork(absl::StrCat("critic_", i), critics_[i], ckpt);
    nn::AddNetwork(absl::StrCat("critic_target_", i), critic_targets_[i], ckpt);
  }
  SaveNormalizer(ckpt);
  return absl::OkStatus();
}

absl::Status DeterministicActorCritic::LoadCheckpoint(const nn::ckpt_pb::Checkpoint& ckpt) {
  COSAFE_RETURN_IF_ERROR(CheckCheckpointAlgorithm(ckpt, name()));
  nn::Mlp actor = actor_, actor_t = actor_target_;
  std::vector<nn::Mlp> critics = critics_, targets = critic_targets_;
  COSAFE_RETURN_IF_ERROR(nn::LoadNetwork(ckpt, "actor", &actor));
  COSAFE_RETURN_IF_ERROR(nn::LoadNetwork(ckpt, "actor_target", &actor_t));
  for (size_t i = 0; i < critics.size(); ++i) {
    COSAFE_RETURN_IF_ERROR(nn::LoadNetwork(ckpt, absl::StrCat("critic_", i), &critics[i]));
    COSAFE_RETURN_IF_ERROR(
        nn::LoadNetwork(ckpt, absl::StrCat("critic_target_", i), &targets[i]));
  }
  if (normalizer_) {
    nn::RunningMeanStd rms = *normalizer_;
    COSAFE_RETURN_IF_ERROR(nn::LoadNormalizerInto(ckpt, &rms));
    *normalizer_ = rms;
  }
  actor_ = std::move(actor);
  actor_target_ = std::move(actor_t);
  critics_ = std::move(critics);
  critic_targets_ = std::move(targets);
  return absl::OkStatus();
}

}  // namespace cosafe::rl
