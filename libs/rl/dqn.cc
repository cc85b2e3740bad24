#include "libs/rl/dqn.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"
#include "libs/nn/distributions.h"
#include "libs/nn/init.h"

namespace cosafe::rl {

absl::Status ValidateDqnOptions(const DqnOptions& o) {
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("learning_rate", o.learning_rate));
  COSAFE_RETURN_IF_ERROR(ValidateOffPolicySchedule(
      {o.buffer_size, o.learning_starts, o.batch_size, o.train_freq, o.gradient_steps,
       o.normalize_observations, o.seed}));
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("tau", o.tau, 0.0, 1.0));
  if (o.tau <= 0.0) return absl::InvalidArgumentError("tau must be in (0, 1], got 0");
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("gamma", o.gamma, 0.0, 1.0));
  if (o.target_update_interval < 1) {
    return absl::InvalidArgumentError(absl::StrCat("target_update_interval must be >= 1, got ",
                                                   o.target_update_interval));
  }
  COSAFE_RETURN_IF_ERROR(
      core::RequireInRange("exploration_fraction", o.exploration_fraction, 0.0, 1.0));
  COSAFE_RETURN_IF_ERROR(
      core::RequireInRange("exploration_initial_eps", o.exploration_initial_eps, 0.0, 1.0));
  COSAFE_RETURN_IF_ERROR(
      core::RequireInRange("exploration_final_eps", o.exploration_final_eps, 0.0, 1.0));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("max_grad_norm", o.max_grad_norm));
  COSAFE_RETURN_IF_ERROR(ValidateNetArch("net_arch", o.net_arch));
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("unsafe_loss_weight", o.unsafe_loss_weight));
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("unsafe_value", o.unsafe_value));
  if (o.unsafe_buffer_size < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("unsafe_buffer_size must be >= 1, got ", o.unsafe_buffer_size));
  }
  if (o.unsafe_batch_size < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("unsafe_batch_size must be >= 0, got ", o.unsafe_batch_size));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<Dqn>> Dqn::Create(const sim::Space& obs_space,
                                                 const sim::Space& action_space,
                                                 const DqnOptions& options) {
  COSAFE_RETURN_IF_ERROR(ValidateDqnOptions(options));
  if (obs_space.is_discrete() || obs_space.dim() < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "dqn: observation space must be a non-empty box, got ", obs_space.DebugString()));
  }
  if (!action_space.is_discrete() || action_space.n < 2 || action_space.n > 65536) {
    return absl::InvalidArgumentError(absl::StrCat(
        "dqn: action space must be Discrete(n), 2 <= n <= 65536, got ",
        action_space.DebugString()));
  }
  return std::unique_ptr<Dqn>(new Dqn(obs_space, action_space, options));
}

Dqn::Dqn(const sim::Space& obs_space, const sim::Space& action_space, const DqnOptions& options)
    : OffPolicyAlgorithm(obs_space, action_space,
                         {options.buffer_size, options.learning_starts, options.batch_size,
                          options.train_freq, options.gradient_steps,
                          options.normalize_observations, options.seed},
                         /*store_cost=*/false),
      options_(options),
      obs_dim_(obs_space.dim()),
      n_actions_(static_cast<int>(action_space.n)),
      q_net_(MakeSpec(obs_dim_, options.net_arch, n_actions_, options.activation)),
      q_target_(q_net_.spec()),
      opt_(q_net_.num_params(), [&] {
        nn::AdamOptions a;
        a.lr = options.learning_rate;
        return a;
      }()),
      epsilon_(options.exploration_initial_eps) {
  nn::InitMlp(q_net_, nn::MlpInit::TorchDefault(), init_rng_);
  q_target_ = q_net_;
  if (options.unsafe_loss_weight > 0.0) {
    unsafe_states_ = UnsafeStateBuffer(obs_dim_, options.unsafe_buffer_size,
                                       core::DeriveSeed(options.seed, 5));
  }
}

absl::Status Dqn::AddUnsafeStates(const Eigen::Ref<const Eigen::MatrixXd>& states) {
  return unsafe_states_.Add("dqn", states);
}

bool Dqn::AccumulateUnsafeGradient() {
  if (!(options_.unsafe_loss_weight > 0.0) || unsafe_states_.size() == 0) return false;
  const int bu = options_.unsafe_batch_size > 0 ? options_.unsafe_batch_size : options_.batch_size;
  unsafe_states_.Sample(bu, &unsafe_batch_raw_);
  PrepareObservations(unsafe_batch_raw_, &unsafe_batch_obs_);
  // V(x) = max_u Q(x, u); d|V - target| / dQ(x, u*) = sign(V - target).
  const nn::Mlp::Matrix& q = q_net_.Forward(unsafe_batch_obs_, ws_q_unsafe_);
  if (unsafe_arg_.size() != static_cast<size_t>(bu)) unsafe_arg_.resize(static_cast<size_t>(bu));
  nn::EpsilonGreedy::Argmax<float>(q, unsafe_arg_);
  if (unsafe_dq_.rows() != n_actions_ || unsafe_dq_.cols() != bu) unsafe_dq_.resize(n_actions_, bu);
  unsafe_dq_.setZero();
  const float scale = static_cast<float>(options_.unsafe_loss_weight / static_cast<double>(bu));
  const float target = static_cast<float>(options_.unsafe_value);
  double abs_sum = 0.0, v_sum = 0.0;
  for (int j = 0; j < bu; ++j) {
    const int a = unsafe_arg_[static_cast<size_t>(j)];
    const float v = q(a, j);
    const float diff = v - target;
    unsafe_dq_(a, j) = diff > 0.0f ? scale : (diff < 0.0f ? -scale : 0.0f);
    abs_sum += std::abs(static_cast<double>(diff));
    v_sum += static_cast<double>(v);
  }
  last_unsafe_loss_ = options_.unsafe_loss_weight * abs_sum / bu;
  last_unsafe_v_ = v_sum / bu;
  q_net_.Backward(unsafe_dq_, ws_q_unsafe_, nn::ParamGrad::kAccumulate);
  return true;
}

void Dqn::SyncTarget() {
  nn::PolyakUpdate<float>(q_net_.params(), q_target_.params(), options_.tau);
}

absl::Status Dqn::Update(const ReplayBatch& batch) {
  const Eigen::Index b = batch.obs.cols();
  if (b < 1 || batch.obs.rows() != obs_dim_ || batch.actions.rows() != 1) {
    return absl::InvalidArgumentError("dqn: batch shape does not match the network");
  }
  const float inv_b = 1.0f / static_cast<float>(b);
  const float gamma = static_cast<float>(options_.gamma);
  if (next_arg_.size() != static_cast<size_t>(b)) next_arg_.resize(static_cast<size_t>(b));
  if (target_.size() != b) target_.resize(b);

  // Target: y = r + gamma (1 - done) Q_targ(s', argmax_a Q(s', a)).
  const nn::Mlp::Matrix& qt = q_target_.Forward(batch.next_obs, ws_next_target_);
  if (options_.double_q) {
    const nn::Mlp::Matrix& qn = q_net_.Forward(batch.next_obs, ws_next_online_);
    nn::EpsilonGreedy::Argmax<float>(qn, next_arg_);
  } else {
    nn::EpsilonGreedy::Argmax<float>(qt, next_arg_);
  }
  for (Eigen::Index j = 0; j < b; ++j) {
    const float next_q = qt(next_arg_[static_cast<size_t>(j)], j);
    target_(j) = batch.rewards(j) + gamma * (1.0f - batch.terminated(j)) * next_q;
  }

  // Huber loss on Q(s, a).
  const nn::Mlp::Matrix& q = q_net_.Forward(batch.obs, ws_q_);
  if (dq_.rows() != n_actions_ || dq_.cols() != b) dq_.resize(n_actions_, b);
  dq_.setZero();
  double loss = 0.0;
  double q_sum = 0.0;
  for (Eigen::Index j = 0; j < b; ++j) {
    const int a = static_cast<int>(batch.actions(0, j));
    const float diff = q(a, j) - target_(j);
    const float ad = std::abs(diff);
    loss += static_cast<double>(ad < 1.0f ? 0.5f * diff * diff : ad - 0.5f);
    dq_(a, j) = std::clamp(diff, -1.0f, 1.0f) * inv_b;
    q_sum += static_cast<double>(q(a, j));
  }
  last_loss_ = loss / static_cast<double>(b);
  last_q_mean_ = q_sum / static_cast<double>(b);
  q_net_.Backward(dq_, ws_q_, nn::ParamGrad::kOverwrite);
  // Eq. 3.6 (when on): + w mean |V(x_u) - unsafe_value| before the clip.
  AccumulateUnsafeGradient();
  last_grad_norm_ = nn::ClipGradNorm<float>(q_net_.grads(), options_.max_grad_norm);
  opt_.Step(q_net_.params(), q_net_.grads());
  return absl::OkStatus();
}

absl::Status Dqn::Act(const Eigen::MatrixXd& observations, bool deterministic,
                      Eigen::MatrixXd* actions) {
  if (observations.rows() != obs_dim_ || observations.cols() < 1) {
    return absl::InvalidArgumentError(absl::StrCat("dqn: observations are ", observations.rows(),
                                                   " x ", observations.cols(), ", want ",
                                                   obs_dim_, " x B (B >= 1)"));
  }
  const Eigen::Index b = observations.cols();
  PrepareObservations(observations, &act_obs_);
  const nn::Mlp::Matrix& q = q_net_.Forward(act_obs_, ws_act_);
  if (act_idx_.size() != static_cast<size_t>(b)) act_idx_.resize(static_cast<size_t>(b));
  if (deterministic) {
    nn::EpsilonGreedy::Argmax<float>(q, act_idx_);
  } else {
    nn::EpsilonGreedy::Select<float>(q, epsilon_, explore_rng_, act_idx_);
  }
  if (actions->rows() != 1 || actions->cols() != b) actions->resize(1, b);
  for (Eigen::Index j = 0; j < b; ++j) (*actions)(0, j) = act_idx_[static_cast<size_t>(j)];
  return absl::OkStatus();
}

absl::Status Dqn::CollectActions(TrainContext& ctx, const Eigen::MatrixXd& obs, bool random,
                                 Eigen::MatrixXd* env_actions, Eigen::MatrixXd* stored) {
  (void)ctx;
  (void)random;
  COSAFE_RETURN_IF_ERROR(Act(obs, /*deterministic=*/false, env_actions));
  if (stored->rows() != 1 || stored->cols() != env_actions->cols()) {
    stored->resize(1, env_actions->cols());
  }
  *stored = *env_actions;
  return absl::OkStatus();
}

void Dqn::OnVecStep(int64_t steps, int64_t total_steps, int num_envs) {
  ++vec_steps_;
  const int64_t every = std::max<int64_t>(options_.target_update_interval / num_envs, 1);
  if (vec_steps_ % every == 0) SyncTarget();
  epsilon_ = nn::EpsilonGreedy::LinearSchedule(options_.exploration_initial_eps,
                                               options_.exploration_final_eps,
                                               options_.exploration_fraction, steps, total_steps);
}

void Dqn::AppendMetrics(std::vector<Metric>* out) const {
  out->push_back({"loss", last_loss_});
  out->push_back({"grad_norm", last_grad_norm_});
  out->push_back({"q_mean", last_q_mean_});
  out->push_back({"exploration_rate", epsilon_});
  out->push_back({"n_updates", static_cast<double>(num_updates_)});
  if (options_.unsafe_loss_weight > 0.0) {
    out->push_back({"unsafe_loss", last_unsafe_loss_});
    out->push_back({"unsafe_v", last_unsafe_v_});
    out->push_back({"unsafe_states", static_cast<double>(unsafe_states_.size())});
  }
}

absl::Status Dqn::SaveCheckpoint(nn::ckpt_pb::Checkpoint* ckpt) const {
  nn::AddNetwork("q_net", q_net_, ckpt);
  nn::AddNetwork("q_target", q_target_, ckpt);
  SaveNormalizer(ckpt);
  // The exploration rate, so that a policy server acting with these weights
  // explores as the learner's schedule says.
  const float eps = static_cast<float>(epsilon_);
  nn::AddTensor("epsilon", {1}, std::span<const float>(&eps, 1), ckpt);
  return absl::OkStatus();
}

absl::Status Dqn::LoadCheckpoint(const nn::ckpt_pb::Checkpoint& ckpt) {
  COSAFE_RETURN_IF_ERROR(CheckCheckpointAlgorithm(ckpt, name()));
  nn::Mlp q = q_net_, t = q_target_;
  COSAFE_RETURN_IF_ERROR(nn::LoadNetwork(ckpt, "q_net", &q));
  COSAFE_RETURN_IF_ERROR(nn::LoadNetwork(ckpt, "q_target", &t));
  if (normalizer_) {
    nn::RunningMeanStd rms = *normalizer_;
    COSAFE_RETURN_IF_ERROR(nn::LoadNormalizerInto(ckpt, &rms));
    *normalizer_ = rms;
  }
  if (const nn::ckpt_pb::Tensor* eps = nn::FindTensor(ckpt, "epsilon");
      eps != nullptr && eps->values_size() == 1) {
    epsilon_ = static_cast<double>(eps->values(0));
  }
  q_net_ = std::move(q);
  q_target_ = std::move(t);
  return absl::OkStatus();
}

}  // namespace cosafe::rl
