#include "libs/rl/ppo.h"

#include <algorithm>
#include <cmath>
#include <span>

#include "absl/strings/str_cat.h"
#include "libs/core/check.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"
#include "libs/nn/checkpoint.h"
#include "libs/nn/distributions.h"
#include "libs/nn/init.h"

namespace cosafe::rl {
namespace {

absl::Status RequireAtLeast(absl::string_view field, int64_t value, int64_t lo) {
  if (value < lo) {
    return absl::InvalidArgumentError(absl::StrCat(field, " must be >= ", lo, ", got ", value));
  }
  return absl::OkStatus();
}

absl::Status ValidateHidden(absl::string_view field, const std::vector<int>& hidden) {
  for (size_t i = 0; i < hidden.size(); ++i) {
    if (hidden[i] < 1) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, "[", i, "] must be >= 1, got ", hidden[i]));
    }
  }
  return absl::OkStatus();
}

absl::Status ValidateBox(absl::string_view what, const sim::Space& space, bool finite) {
  if (space.is_discrete()) {
    return absl::InvalidArgumentError(
        absl::StrCat("PPO supports only Box ", what, " spaces, got ", space.DebugString()));
  }
  if (space.dim() < 1) return absl::InvalidArgumentError(absl::StrCat(what, " space is empty"));
  if (finite && (!space.low.allFinite() || !space.high.allFinite())) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, " space bounds must be finite, got ", space.DebugString()));
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status ValidatePpoOptions(const PpoOptions& o, int num_envs) {
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("learning_rate", o.learning_rate));
  COSAFE_RETURN_IF_ERROR(RequireAtLeast("n_steps", o.n_steps, 1));
  COSAFE_RETURN_IF_ERROR(RequireAtLeast("batch_size", o.batch_size, 1));
  COSAFE_RETURN_IF_ERROR(RequireAtLeast("n_epochs", o.n_epochs, 1));
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("gamma", o.gamma, 0.0, 1.0));
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("gae_lambda", o.gae_lambda, 0.0, 1.0));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("clip_range", o.clip_range));
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("clip_range_vf", o.clip_range_vf));
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("ent_coef", o.ent_coef));
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("vf_coef", o.vf_coef));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("max_grad_norm", o.max_grad_norm));
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("target_kl", o.target_kl));
  COSAFE_RETURN_IF_ERROR(ValidateHidden("policy_hidden", o.policy_hidden));
  COSAFE_RETURN_IF_ERROR(ValidateHidden("value_hidden", o.value_hidden));
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("log_std_init", o.log_std_init));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("adam_eps", o.adam_eps));
  if (num_envs > 0 && static_cast<int64_t>(o.batch_size) >
                          static_cast<int64_t>(o.n_steps) * num_envs) {
    return absl::InvalidArgumentError(absl::StrCat(
        "batch_size must be <= n_steps * num_envs = ", static_cast<int64_t>(o.n_steps) * num_envs,
        ", got ", o.batch_size));
  }
  return absl::OkStatus();
}

void PpoMinibatch::Resize(int obs_dim, int act_dim, Eigen::Index batch) {
  observations.resize(obs_dim, batch);
  actions.resize(act_dim, batch);
  old_log_probs.resize(batch);
  advantages.resize(batch);
  returns.resize(batch);
  old_values.resize(batch);
}

// ----------------------------------------------------------------------------
// Loss.

template <typename Scalar>
PpoLossStats PpoLossT<Scalar>::Compute(nn::MlpT<Scalar>& actor, nn::MlpT<Scalar>& critic,
                                       const Vector& log_std, const Matrix& observations,
                                       const Matrix& actions, const RowVector& old_log_probs,
                                       const RowVector& advantages, const RowVector& returns,
                                       const RowVector& old_values, const PpoLossOptions& o,
                                       Vector* log_std_grad) {
  using Dist = nn::DiagGaussianT<Scalar>;
  const Eigen::Index b = observations.cols();
  COSAFE_CHECK(b >= 1, "empty minibatch");
  COSAFE_CHECK(actions.cols() == b && old_log_probs.size() == b && advantages.size() == b &&
                   returns.size() == b && old_values.size() == b,
               "minibatch sizes differ");
  const double inv_b = 1.0 / static_cast<double>(b);
  PpoLossStats s;

  // Policy.
  const Matrix& mean = actor.Forward(observations, actor_ws_);
  Dist::LogProb(mean, log_std, actions, &log_prob_);
  adv_ = advantages;
  if (o.normalize_advantage && b > 1) {
    double m = 0.0;
    for (Eigen::Index k = 0; k < b; ++k) m += static_cast<double>(adv_(k));
    m *= inv_b;
    double var = 0.0;
    for (Eigen::Index k = 0; k < b; ++k) {
      const double d = static_cast<double>(adv_(k)) - m;
      var += d * d;
    }
    const double sd = std::sqrt(var / static_cast<double>(b - 1));  // torch.std: unbiased
    const double scale = 1.0 / (sd + 1e-8);
    for (Eigen::Index k = 0; k < b; ++k) {
      adv_(k) = static_cast<Scalar>((static_cast<double>(adv_(k)) - m) * scale);
    }
  }
  dlogp_.resize(b);
  const double lo = 1.0 - o.clip_range;
  const double hi = 1.0 + o.clip_range;
  double policy_loss = 0.0, kl = 0.0, clipped = 0.0;
  for (Eigen::Index k = 0; k < b; ++k) {
    const double log_ratio = static_cast<double>(log_prob_(k)) - static_cast<double>(old_log_probs(k));
    const double ratio = std::exp(log_ratio);
    const double a = static_cast<double>(adv_(k));
    const double s1 = a * ratio;
    const double s2 = a * std::clamp(ratio, lo, hi);
    policy_loss -= std::min(s1, s2);
    // d(-min(s1, s2))/dlogp: the unclipped branch has d s1 / d logp = a * ratio;
    // the clipped branch is constant where it is the minimum.
    dlogp_(k) = static_cast<Scalar>(s1 <= s2 ? -a * ratio * inv_b : 0.0);
    kl += (ratio - 1.0) - log_ratio;
    if (std::abs(ratio - 1.0) > o.clip_range) clipped += 1.0;
  }
  s.policy_loss = policy_loss * inv_b;
  s.approx_kl = kl * inv_b;
  s.clip_fraction = clipped * inv_b;

  log_std_grad->resize(log_std.size());
  log_std_grad->setZero();
  Dist::LogProbBackward(mean, log_std, actions, dlogp_, &dmean_, log_std_grad);
  const double entropy = static_cast<double>(Dist::Entropy(log_std));
  s.entropy_loss = -entropy;
  // d(ent_coef * -entropy)/dlog_std_i = -ent_coef.
  log_std_grad->array() -= static_cast<Scalar>(o.ent_coef);
  actor.Backward(dmean_, actor_ws_, nn::ParamGrad::kOverwrite);

  // Value.
  const Matrix& v = critic.Forward(observations, critic_ws_);
  dvalue_.resize(1, b);
  double value_loss = 0.0;
  for (Eigen::Index k = 0; k < b; ++k) {
    double pred = static_cast<double>(v(0, k));
    bool passes = true;
    if (o.clip_range_vf > 0.0) {
      const double old = static_cast<double>(old_values(k));
      const double diff = pred - old;
      if (diff > o.clip_range_vf) {
        pred = old + o.clip_range_vf;
        passes = false;
      } else if (diff < -o.clip_range_vf) {
        pred = old - o.clip_range_vf;
        passes = false;
      }
    }
    const double e = pred - static_cast<double>(returns(k));
    value_loss += e * e;
    dvalue_(0, k) = static_cast<Scalar>(passes ? o.vf_coef * 2.0 * e * inv_b : 0.0);
  }
  s.value_loss = value_loss * inv_b;
  critic.Backward(dvalue_, critic_ws_, nn::ParamGrad::kOverwrite);

  s.loss = s.policy_loss + o.ent_coef * s.entropy_loss + o.vf_coef * s.value_loss;
  return s;
}

template class PpoLossT<float>;
template class PpoLossT<double>;

// ----------------------------------------------------------------------------
// Ppo.

absl::StatusOr<std::unique_ptr<Ppo>> Ppo::Create(const sim::Space& observation_space,
                                                 const sim::Space& action_space,
                                                 const PpoOptions& options) {
  COSAFE_RETURN_IF_ERROR(ValidatePpoOptions(options));
  COSAFE_RETURN_IF_ERROR(ValidateBox("observation", observation_space, /*finite=*/false));
  COSAFE_RETURN_IF_ERROR(ValidateBox("action", action_space, /*finite=*/true));
  return std::unique_ptr<Ppo>(new Ppo(observation_space, action_space, options));
}

namespace {
nn::MlpSpec MakeSpec(int in, const std::vector<int>& hidden, int out, nn::Activation act) {
  nn::MlpSpec spec;
  spec.input_dim = in;
  spec.hidden = hidden;
  spec.output_dim = out;
  spec.hidden_activation = act;
  spec.output_activation = nn::Activation::kIdentity;
  return spec;
}
nn::AdamOptions AdamFor(const PpoOptions& o) {
  nn::AdamOptions a;
  a.lr = o.learning_rate;
  a.eps = o.adam_eps;
  return a;
}
}  // namespace

Ppo::Ppo(const sim::Space& observation_space, const sim::Space& action_space,
         const PpoOptions& options)
    : options_(options),
      observation_space_(observation_space),
      action_space_(action_space),
      obs_dim_(observation_space.dim()),
      act_dim_(action_space.dim()),
      actor_(MakeSpec(obs_dim_, options.policy_hidden, act_dim_, options.activation)),
      critic_(MakeSpec(obs_dim_, options.value_hidden, 1, options.activation)),
      log_std_(Eigen::VectorXf::Constant(act_dim_, static_cast<float>(options.log_std_init))),
      log_std_grad_(Eigen::VectorXf::Zero(act_dim_)),
      actor_opt_(actor_.num_params(), AdamFor(options)),
      critic_opt_(critic_.num_params(), AdamFor(options)),
      log_std_opt_(act_dim_, AdamFor(options)),
      action_rng_(core::DeriveSeed(options.seed, 2)),
      shuffle_rng_(core::DeriveSeed(options.seed, 3)) {
  core::RandomStream init_rng(core::DeriveSeed(options.seed, 1));
  if (options.ortho_init) {
    nn::InitMlp(actor_, nn::MlpInit::PpoPolicy(), init_rng);
    nn::InitMlp(critic_, nn::MlpInit::PpoValue(), init_rng);
  } else {
    nn::InitMlp(actor_, nn::MlpInit::TorchDefault(), init_rng);
    nn::InitMlp(critic_, nn::MlpInit::TorchDefault(), init_rng);
  }
  if (options.normalize_observations) rms_ = std::make_unique<nn::RunningMeanStd>(obs_dim_);
}

absl::Status Ppo::BeginTraining(TrainContext& ctx) {
  if (ctx.observation_space().is_discrete() || ctx.observation_dim() != obs_dim_) {
    return absl::InvalidArgumentError(
        absl::StrCat("env observation space ", ctx.observation_space().DebugString(),
                     " does not match the PPO networks (obs_dim ", obs_dim_, ")"));
  }
  if (ctx.action_space().is_discrete() || ctx.action_dim() != act_dim_) {
    return absl::InvalidArgumentError(
        absl::StrCat("env action space ", ctx.action_space().DebugString(),
                     " does not match the PPO networks (act_dim ", act_dim_, ")"));
  }
  COSAFE_RETURN_IF_ERROR(ValidatePpoOptions(options_, ctx.num_envs()));
  EnsureRolloutStorage(ctx.num_envs());
  return absl::OkStatus();
}

void Ppo::EnsureRolloutStorage(int num_envs) {
  if (buffer_ != nullptr && buffer_->num_envs() == num_envs) return;
  buffer_ = std::make_unique<RolloutBuffer>(options_.n_steps, num_envs, obs_dim_, act_dim_);
  rollout_actor_ws_.Resize(actor_, num_envs);
  rollout_critic_ws_.Resize(critic_, num_envs);
  obs_f_.resize(obs_dim_, num_envs);
  final_obs_f_.resize(obs_dim_, num_envs);
  act_f_.resize(act_dim_, num_envs);
  logp_f_.resize(num_envs);
  env_actions_.resize(act_dim_, num_envs);
  rewards_.resize(num_envs);
  dones_.resize(num_envs);
  values_.resize(num_envs);
  log_probs_.resize(num_envs);
  last_values_.resize(num_envs);
  const int64_t total = buffer_->capacity();
  indices_.resize(static_cast<size_t>(total));
  const int64_t batch = std::min<int64_t>(options_.batch_size, total);
  mb_full_.Resize(obs_dim_, act_dim_, batch);
  const int64_t tail = total % batch;
  if (tail > 0) mb_tail_.Resize(obs_dim_, act_dim_, tail);
}

void Ppo::PrepareObservations(const Eigen::MatrixXd& raw, bool update_stats,
                              Eigen::MatrixXf* out) {
  *out = raw.cast<float>();
  if (rms_ != nullptr) {
    if (update_stats) rms_->Update(*out);
    rms_->NormalizeInPlace(*out);
  }
}

void Ppo::ClipToActionBox(const Eigen::MatrixXf& raw, Eigen::MatrixXd* out) const {
  *out = raw.cast<double>();
  for (Eigen::Index c = 0; c < out->cols(); ++c) {
    out->col(c) = out->col(c).cwiseMax(action_space_.low).cwiseMin(action_space_.high);
  }
}

absl::Status Ppo::Step(TrainContext& ctx) {
  if (buffer_ == nullptr || buffer_->num_envs() != ctx.num_envs()) {
    COSAFE_RETURN_IF_ERROR(BeginTraining(ctx));
  }
  const int n = ctx.num_envs();
  buffer_->Reset();
  for (int t = 0; t < options_.n_steps; ++t) {
    PrepareObservations(ctx.observations(), /*update_stats=*/true, &obs_f_);
    const Eigen::MatrixXf& mean = actor_.Forward(obs_f_, rollout_actor_ws_);
    nn::DiagGaussian::Sample(mean, log_std_, action_rng_, &act_f_);
    nn::DiagGaussian::LogProb(mean, log_std_, act_f_, &logp_f_);
    const Eigen::MatrixXf& v = critic_.Forward(obs_f_, rollout_critic_ws_);
    values_ = v.row(0).transpose().cast<double>();
    log_probs_ = logp_f_.transpose().cast<double>();
    ClipToActionBox(act_f_, &env_actions_);

    const sim::VecStepResult* res = nullptr;
    COSAFE_RETURN_IF_ERROR(ctx.StepEnv(env_actions_, &res));
    rewards_ = res->rewards;
    bool any_truncation = false;
    for (int i = 0; i < n; ++i) {
      const bool term = res->terminated[static_cast<size_t>(i)] != 0;
      const bool trunc = res->truncated[static_cast<size_t>(i)] != 0;
      dones_(i) = (term || trunc) ? 1.0 : 0.0;
      any_truncation = any_truncation || (trunc && !term);
    }
    if (any_truncation) {
      // SB3: reward += gamma * V(terminal_observation) on time-limit ends.
      PrepareObservations(res->final_observations, /*update_stats=*/false, &final_obs_f_);
      const Eigen::MatrixXf& fv = critic_.Forward(final_obs_f_, rollout_critic_ws_);
      for (int i = 0; i < n; ++i) {
        if (res->truncated[static_cast<size_t>(i)] != 0 &&
            res->terminated[static_cast<size_t>(i)] == 0) {
          rewards_(i) += options_.gamma * static_cast<double>(fv(0, i));
        }
      }
    }
    buffer_->Add(obs_f_, act_f_, rewards_, dones_, values_, log_probs_);
  }
  PrepareObservations(ctx.observations(), /*update_stats=*/false, &obs_f_);
  const Eigen::MatrixXf& lv = critic_.Forward(obs_f_, rollout_critic_ws_);
  last_values_ = lv.row(0).transpose().cast<double>();
  buffer_->ComputeReturnsAndAdvantages(last_values_, options_.gamma, options_.gae_lambda);
  Update();
  return absl::OkStatus();
}

void Ppo::Gather(const std::vector<int32_t>& indices, Eigen::Index start, Eigen::Index count,
                 PpoMinibatch* mb) const {
  const RolloutBuffer& buf = *buffer_;
  const double* logp = buf.log_probs().data();
  const double* adv = buf.advantages().data();
  const double* ret = buf.returns().data();
  const double* val = buf.values().data();
  for (Eigen::Index k = 0; k < count; ++k) {
    const int32_t c = indices[static_cast<size_t>(start + k)];
    mb->observations.col(k) = buf.observations().col(c);
    mb->actions.col(k) = buf.actions().col(c);
    mb->old_log_probs(k) = static_cast<float>(logp[c]);
    mb->advantages(k) = static_cast<float>(adv[c]);
    mb->returns(k) = static_cast<float>(ret[c]);
    mb->old_values(k) = static_cast<float>(val[c]);
  }
}

PpoLossStats Ppo::TrainMinibatch(const PpoMinibatch& mb) {
  PpoLossOptions lo;
  lo.clip_range = options_.clip_range;
  lo.clip_range_vf = options_.clip_range_vf;
  lo.ent_coef = options_.ent_coef;
  lo.vf_coef = options_.vf_coef;
  lo.normalize_advantage = options_.normalize_advantage;
  PpoLoss& loss = mb.size() == mb_full_.size() ? loss_ : loss_tail_;
  PpoLossStats s = loss.Compute(actor_, critic_, log_std_, mb.observations, mb.actions,
                                 mb.old_log_probs, mb.advantages, mb.returns, mb.old_values, lo,
                                 &log_std_grad_);
  if (options_.target_kl > 0.0 && s.approx_kl > 1.5 * options_.target_kl) {
    s.grad_norm = -1.0;  // signals "not applied" to Update
    return s;
  }
  s.grad_norm = nn::ClipGradNorm<float>(
      {nn::AsSpan(actor_.grads()), nn::AsSpan(critic_.grads()), nn::AsSpan(log_std_grad_)},
      options_.max_grad_norm);
  actor_opt_.Step(actor_.params(), actor_.grads());
  critic_opt_.Step(critic_.params(), critic_.grads());
  log_std_opt_.Step(log_std_, log_std_grad_);
  ++updates_;
  return s;
}

void Ppo::Update() {
  const int64_t total = buffer_->capacity();
  const int64_t batch = mb_full_.size();
  PpoLossStats sum;
  int64_t count = 0;
  bool stop = false;
  last_epochs_ = 0;
  for (int epoch = 0; epoch < options_.n_epochs && !stop; ++epoch) {
    // Fisher-Yates with the project's RNG (std::shuffle differs between
    // standard libraries).
    for (int64_t k = 0; k < total; ++k) indices_[static_cast<size_t>(k)] = static_cast<int32_t>(k);
    for (int64_t k = total - 1; k > 0; --k) {
      const int64_t j = static_cast<int64_t>(shuffle_rng_.UniformInt(static_cast<uint64_t>(k + 1)));
      std::swap(indices_[static_cast<size_t>(k)], indices_[static_cast<size_t>(j)]);
    }
    for (int64_t start = 0; start < total; start += batch) {
      const int64_t m = std::min(batch, total - start);
      PpoMinibatch& mb = m == batch ? mb_full_ : mb_tail_;
      Gather(indices_, start, m, &mb);
      const PpoLossStats s = TrainMinibatch(mb);
      sum.loss += s.loss;
      sum.policy_loss += s.policy_loss;
      sum.value_loss += s.value_loss;
      sum.entropy_loss += s.entropy_loss;
      sum.approx_kl += s.approx_kl;
      sum.clip_fraction += s.clip_fraction;
      ++count;
      if (s.grad_norm < 0.0) {
        stop = true;
        break;
      }
      sum.grad_norm += s.grad_norm;
    }
    ++last_epochs_;
  }
  if (count > 0) {
    const double c = static_cast<double>(count);
    last_stats_.loss = sum.loss / c;
    last_stats_.policy_loss = sum.policy_loss / c;
    last_stats_.value_loss = sum.value_loss / c;
    last_stats_.entropy_loss = sum.entropy_loss / c;
    last_stats_.approx_kl = sum.approx_kl / c;
    last_stats_.clip_fraction = sum.clip_fraction / c;
    last_stats_.grad_norm = sum.grad_norm / c;
  }
}

absl::Status Ppo::Act(const Eigen::MatrixXd& observations, bool deterministic,
                      Eigen::MatrixXd* actions) {
  if (actions == nullptr) return absl::InvalidArgumentError("actions is null");
  if (observations.rows() != obs_dim_ || observations.cols() < 1) {
    return absl::InvalidArgumentError(absl::StrCat("observations must be ", obs_dim_,
                                                   " x B (B >= 1), got ", observations.rows(),
                                                   " x ", observations.cols()));
  }
  PrepareObservations(observations, /*update_stats=*/false, &act_obs_f_);
  const Eigen::MatrixXf& mean = actor_.Forward(act_obs_f_, act_ws_);
  if (deterministic) {
    act_out_f_ = mean;
  } else {
    nn::DiagGaussian::Sample(mean, log_std_, action_rng_, &act_out_f_);
  }
  ClipToActionBox(act_out_f_, actions);
  return absl::OkStatus();
}

void Ppo::AppendMetrics(std::vector<Metric>* out) const {
  out->push_back({"loss", last_stats_.loss});
  out->push_back({"policy_loss", last_stats_.policy_loss});
  out->push_back({"value_loss", last_stats_.value_loss});
  out->push_back({"entropy_loss", last_stats_.entropy_loss});
  out->push_back({"approx_kl", last_stats_.approx_kl});
  out->push_back({"clip_fraction", last_stats_.clip_fraction});
  out->push_back({"grad_norm", last_stats_.grad_norm});
  out->push_back({"std", static_cast<double>(log_std_.array().exp().mean())});
  out->push_back({"n_updates", static_cast<double>(updates_)});
}

absl::Status Ppo::SaveCheckpoint(nn::ckpt_pb::Checkpoint* ckpt) const {
  if (ckpt == nullptr) return absl::InvalidArgumentError("checkpoint is null");
  nn::AddNetwork("actor", actor_, ckpt);
  nn::AddNetwork("critic", critic_, ckpt);
  nn::AddTensor("log_std", {act_dim_}, nn::AsSpan(log_std_), ckpt);
  if (rms_ != nullptr) nn::AddNormalizer(*rms_, ckpt);
  ckpt->mutable_metadata()->set_seed(options_.seed);
  return absl::OkStatus();
}

absl::Status Ppo::LoadCheckpoint(const nn::ckpt_pb::Checkpoint& ckpt) {
  COSAFE_RETURN_IF_ERROR(CheckCheckpointAlgorithm(ckpt, name()));
  nn::Mlp actor = actor_;
  nn::Mlp critic = critic_;
  Eigen::VectorXf log_std(act_dim_);
  COSAFE_RETURN_IF_ERROR(nn::LoadNetwork(ckpt, "actor", &actor));
  COSAFE_RETURN_IF_ERROR(nn::LoadNetwork(ckpt, "critic", &critic));
  COSAFE_RETURN_IF_ERROR(nn::LoadTensor(ckpt, "log_std", {act_dim_},
                                        std::span<float>(log_std.data(), log_std.size())));
  std::unique_ptr<nn::RunningMeanStd> rms;
  if (rms_ != nullptr) {
    rms = std::make_unique<nn::RunningMeanStd>(*rms_);
    COSAFE_RETURN_IF_ERROR(nn::LoadNormalizerInto(ckpt, rms.get()));
  } else if (ckpt.has_normalizer()) {
    return absl::FailedPreconditionError(
        "checkpoint has an observation normaliser but this PPO was built without one "
        "(normalize_observations = false)");
  }
  actor_ = std::move(actor);
  critic_ = std::move(critic);
  log_std_ = log_std;
  if (rms != nullptr) rms_ = std::move(rms);
  return absl::OkStatus();
}

}  // namespace cosafe::rl
