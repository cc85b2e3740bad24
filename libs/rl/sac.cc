#include "libs/rl/sac.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "libs/core/check.h"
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

std::string Indexed(absl::string_view base, int i) { return absl::StrCat(base, "_", i); }

}  // namespace

absl::Status ValidateSacOptions(const SacOptions& o) {
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("learning_rate", o.learning_rate));
  COSAFE_RETURN_IF_ERROR(ValidateOffPolicySchedule(
      {o.buffer_size, o.learning_starts, o.batch_size, o.train_freq, o.gradient_steps,
       o.normalize_observations, o.seed}));
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("tau", o.tau, 0.0, 1.0));
  if (o.tau <= 0.0) return absl::InvalidArgumentError("tau must be in (0, 1], got 0");
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("gamma", o.gamma, 0.0, 1.0));
  COSAFE_RETURN_IF_ERROR(ValidateNetArch("net_arch", o.net_arch));
  if (o.n_critics < 1 || o.n_critics > 16) {
    return absl::InvalidArgumentError(
        absl::StrCat("n_critics must be in [1, 16], got ", o.n_critics));
  }
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("initial_alpha", o.initial_alpha));
  if (!std::isnan(o.target_entropy)) {
    COSAFE_RETURN_IF_ERROR(core::RequireFinite("target_entropy", o.target_entropy));
  }
  if (o.target_update_interval < 1) {
    return absl::InvalidArgumentError(absl::StrCat("target_update_interval must be >= 1, got ",
                                                   o.target_update_interval));
  }
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("log_std_min", o.log_std_min));
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("log_std_max", o.log_std_max));
  COSAFE_RETURN_IF_ERROR(core::RequireLess("log_std_min", o.log_std_min, "log_std_max",
                                           o.log_std_max));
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

absl::Status ValidateContinuousSpaces(absl::string_view algo, const sim::Space& obs_space,
                                      const sim::Space& action_space) {
  if (obs_space.is_discrete() || obs_space.dim() < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat(algo, ": observation space must be a non-empty box, got ",
                     obs_space.DebugString()));
  }
  if (action_space.is_discrete() || action_space.dim() < 1 || !action_space.low.allFinite() ||
      !action_space.high.allFinite() ||
      !(action_space.high.array() > action_space.low.array()).all()) {
    return absl::InvalidArgumentError(
        absl::StrCat(algo, ": action space must be a finite non-empty box with low < high, got ",
                     action_space.DebugString()));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<Sac>> Sac::Create(const sim::Space& obs_space,
                                                 const sim::Space& action_space,
                                                 const SacOptions& options) {
  COSAFE_RETURN_IF_ERROR(ValidateSacOptions(options));
  COSAFE_RETURN_IF_ERROR(ValidateContinuousSpaces("sac", obs_space, action_space));
  return std::unique_ptr<Sac>(new Sac(obs_space, action_space, options, CostConfig{}));
}

Sac::Sac(const sim::Space& obs_space, const sim::Space& action_space, const SacOptions& options,
         const CostConfig& cost)
    : OffPolicyAlgorithm(obs_space, action_space,
                         {options.buffer_size, options.learning_starts, options.batch_size,
                          options.train_freq, options.gradient_steps,
                          options.normalize_observations, options.seed},
                         cost.enabled),
      options_(options),
      cost_(cost),
      obs_dim_(obs_space.dim()),
      act_dim_(action_space.dim()),
      actor_(MakeSpec(obs_dim_, options.net_arch, 2 * act_dim_, options.activation)),
      actor_opt_(actor_.num_params(), AdamWithLr(options.learning_rate)),
      log_alpha_(1),
      log_alpha_grad_(1),
      alpha_opt_(1, AdamWithLr(options.learning_rate)),
      lambda_(1),
      lambda_grad_(1),
      lambda_opt_(1, AdamWithLr(cost.lambda_lr)) {
  target_entropy_ =
      std::isnan(options.target_entropy) ? -static_cast<double>(act_dim_) : options.target_entropy;
  nn::InitMlp(actor_, nn::MlpInit::TorchDefault(), init_rng_);
  const nn::MlpSpec qspec = MakeSpec(obs_dim_ + act_dim_, options.net_arch, 1, options.activation);
  for (int i = 0; i < options.n_critics; ++i) {
    critics_.emplace_back(qspec);
    nn::InitMlp(critics_.back(), nn::MlpInit::TorchDefault(), init_rng_);
    critic_targets_.push_back(critics_.back());
    critic_opts_.emplace_back(critics_.back().num_params(), AdamWithLr(options.learning_rate));
  }
  if (cost.enabled) {
    for (int i = 0; i < cost.n_cost_critics; ++i) {
      cost_critics_.emplace_back(qspec);
      nn::InitMlp(cost_critics_.back(), nn::MlpInit::TorchDefault(), init_rng_);
      cost_critic_targets_.push_back(cost_critics_.back());
      cost_critic_opts_.emplace_back(cost_critics_.back().num_params(),
                                     AdamWithLr(options.learning_rate));
    }
  }
  log_alpha_(0) = static_cast<float>(std::log(options.initial_alpha));
  lambda_(0) = static_cast<float>(cost.initial_lambda);
  ws_q_.resize(critics_.size());
  ws_q_pi_.resize(critics_.size());
  ws_q_targ_.resize(critics_.size());
  ws_c_.resize(cost_critics_.size());
  ws_c_pi_.resize(cost_critics_.size());
  ws_c_targ_.resize(cost_critics_.size());
  qs_.resize(std::max(critics_.size(), cost_critics_.size()));
  if (options.unsafe_loss_weight > 0.0) {
    unsafe_states_ = UnsafeStateBuffer(obs_dim_, options.unsafe_buffer_size,
                                       core::DeriveSeed(options.seed, 5));
    ws_q_unsafe_.resize(critics_.size());
  }
}

absl::Status Sac::AddUnsafeStates(const Eigen::Ref<const Eigen::MatrixXd>& states) {
  return unsafe_states_.Add("sac", states);
}

bool Sac::PrepareUnsafeLoss() {
  if (!(options_.unsafe_loss_weight > 0.0) || unsafe_states_.size() == 0) return false;
  const int bu = options_.unsafe_batch_size > 0 ? options_.unsafe_batch_size : options_.batch_size;
  unsafe_states_.Sample(bu, &unsafe_batch_raw_);
  PrepareObservations(unsafe_batch_raw_, &unsafe_batch_obs_);
  // V(x) = min_i Q_i(x, tanh(mean(x))) with the current parameters.
  ActorHead(actor_.Forward(unsafe_batch_obs_, ws_actor_unsafe_), &unsafe_mean_, &unsafe_log_std_,
            &unsafe_mask_);
  nn::SquashedGaussian::Mode(unsafe_mean_, &unsafe_a_);
  StackRows(unsafe_batch_obs_, unsafe_a_, &unsafe_sa_);
  const size_t nq = critics_.size();
  for (size_t i = 0; i < nq; ++i) critics_[i].Forward(unsafe_sa_, ws_q_unsafe_[i]);
  if (unsafe_min_q_.rows() != 1 || unsafe_min_q_.cols() != bu) {
    unsafe_min_q_.resize(1, bu);
    unsafe_arg_.resize(1, bu);
    unsafe_dq_.resize(1, bu);
  }
  const float target = static_cast<float>(options_.unsafe_value);
  double abs_sum = 0.0, v_sum = 0.0;
  for (int j = 0; j < bu; ++j) {
    float best = ws_q_unsafe_[0].output()(0, j);
    int arg = 0;
    for (size_t i = 1; i < nq; ++i) {
      const float q = ws_q_unsafe_[i].output()(0, j);
      if (q < best) {
        best = q;
        arg = static_cast<int>(i);
      }
    }
    unsafe_min_q_(0, j) = best;
    unsafe_arg_(0, j) = arg;
    abs_sum += std::abs(static_cast<double>(best - target));
    v_sum += static_cast<double>(best);
  }
  last_unsafe_loss_ = options_.unsafe_loss_weight * abs_sum / bu;
  last_unsafe_v_ = v_sum / bu;
  return true;
}

void Sac::AccumulateUnsafeGradient(size_t i) {
  const Eigen::Index bu = unsafe_min_q_.cols();
  const float scale = static_cast<float>(options_.unsafe_loss_weight / static_cast<double>(bu));
  const float target = static_cast<float>(options_.unsafe_value);
  for (Eigen::Index j = 0; j < bu; ++j) {
    const float diff = unsafe_min_q_(0, j) - target;
    const float sign = diff > 0.0f ? 1.0f : (diff < 0.0f ? -1.0f : 0.0f);
    unsafe_dq_(0, j) = unsafe_arg_(0, j) == static_cast<int>(i) ? scale * sign : 0.0f;
  }
  critics_[i].Backward(unsafe_dq_, ws_q_unsafe_[i], nn::ParamGrad::kAccumulate);
}

void Sac::ActorHead(const nn::Mlp::Matrix& out, Eigen::MatrixXf* mean, Eigen::MatrixXf* log_std,
                    Eigen::MatrixXf* clamp_mask) const {
  const Eigen::Index b = out.cols();
  if (mean->rows() != act_dim_ || mean->cols() != b) {
    mean->resize(act_dim_, b);
    log_std->resize(act_dim_, b);
    clamp_mask->resize(act_dim_, b);
  }
  const float lo = static_cast<float>(options_.log_std_min);
  const float hi = static_cast<float>(options_.log_std_max);
  *mean = out.topRows(act_dim_);
  *log_std = out.bottomRows(act_dim_).cwiseMax(lo).cwiseMin(hi);
  // torch.clamp passes the gradient only strictly inside... and at the
  // bounds (it uses >= / <=); outside it is zero.
  *clamp_mask = ((out.bottomRows(act_dim_).array() >= lo) && (out.bottomRows(act_dim_).array() <= hi))
                    .cast<float>()
                    .matrix();
}

absl::Status Sac::Update(const ReplayBatch& batch) {
  const Eigen::Index b = batch.obs.cols();
  if (b < 1 || batch.obs.rows() != obs_dim_ || batch.actions.rows() != act_dim_) {
    return absl::InvalidArgumentError("sac: batch shape does not match the networks");
  }
  if (cost_.enabled && batch.costs.size() != b) {
    return absl::InvalidArgumentError("sac_lagrangian: batch has no costs");
  }
  const float inv_b = 1.0f / static_cast<float>(b);
  const float gamma = static_cast<float>(options_.gamma);
  const float alpha = std::exp(log_alpha_(0));
  const size_t nq = critics_.size();
  const size_t nc = cost_critics_.size();

  // 1. Reparameterised action on s.
  ActorHead(actor_.Forward(batch.obs, ws_actor_), &mean_, &log_std_, &clamp_mask_);
  nn::SquashedGaussian::Sample(mean_, log_std_, update_rng_, &eps_, &u_, &a_pi_, &logp_);

  // 2. Entropy coefficient (alpha above is the pre-update value, as SB3).
  if (options_.auto_entropy) {
    const float mean_term = logp_.mean() + static_cast<float>(target_entropy_);
    last_alpha_loss_ = -static_cast<double>(log_alpha_(0) * mean_term);
    log_alpha_grad_(0) = -mean_term;
    alpha_opt_.Step(log_alpha_, log_alpha_grad_);
  }

  // 3. TD target from the target critics at (s', a' ~ pi(s')).
  ActorHead(actor_.Forward(batch.next_obs, ws_actor_next_), &mean_n_, &log_std_n_,
            &clamp_mask_n_);
  nn::SquashedGaussian::Sample(mean_n_, log_std_n_, update_rng_, &eps_n_, &u_n_, &a_n_, &logp_n_);
  StackRows(batch.next_obs, a_n_, &sa_next_);
  for (size_t i = 0; i < nq; ++i) qs_[i] = critic_targets_[i].Forward(sa_next_, ws_q_targ_[i]);
  if (min_q_.cols() != b || min_q_.rows() != 1) min_q_.resize(1, b);
  for (Eigen::Index j = 0; j < b; ++j) {
    float best = qs_[0](0, j);
    for (size_t i = 1; i < nq; ++i) best = std::min(best, qs_[i](0, j));
    min_q_(0, j) = best;
  }
  if (target_.cols() != b || target_.rows() != 1) target_.resize(1, b);
  target_.array() = batch.rewards.array() +
                    gamma * (1.0f - batch.terminated.array()) *
                        (min_q_.array() - alpha * logp_n_.array());

  // 4. Critic regression: 0.5 sum_i mean (Q_i - y)^2 [+ eq. 3.6's
  // w mean |min_i Q_i(x_u, pi(x_u)) - unsafe_value|, every critic evaluated
  // before any of them steps].
  const bool unsafe_loss = PrepareUnsafeLoss();
  StackRows(batch.obs, batch.actions, &sa_);
  double critic_loss = 0.0;
  for (size_t i = 0; i < nq; ++i) {
    const nn::Mlp::Matrix& q = critics_[i].Forward(sa_, ws_q_[i]);
    if (dq_.cols() != b || dq_.rows() != 1) dq_.resize(1, b);
    dq_ = (q - target_) * inv_b;
    critic_loss += 0.5 * static_cast<double>((q - target_).squaredNorm() * inv_b);
    critics_[i].Backward(dq_, ws_q_[i], nn::ParamGrad::kOverwrite);
    if (unsafe_loss) AccumulateUnsafeGradient(i);
    critic_opts_[i].Step(critics_[i].params(), critics_[i].grads());
  }
  last_critic_loss_ = critic_loss;

  // 4b. Cost critics: y_c = c + gamma_c (1 - done) max_i Qc_targ(s', a').
  const float lambda = lambda_(0);
  if (cost_.enabled) {
    for (size_t i = 0; i < nc; ++i) {
      qs_[i] = cost_critic_targets_[i].Forward(sa_next_, ws_c_targ_[i]);
    }
    for (Eigen::Index j = 0; j < b; ++j) {
      float best = qs_[0](0, j);
      for (size_t i = 1; i < nc; ++i) best = std::max(best, qs_[i](0, j));
      min_q_(0, j) = best;
    }
    target_.array() = batch.costs.array() + static_cast<float>(cost_.cost_gamma) *
                                                (1.0f - batch.terminated.array()) *
                                                min_q_.array();
    double closs = 0.0;
    for (size_t i = 0; i < nc; ++i) {
      const nn::Mlp::Matrix& q = cost_critics_[i].Forward(sa_, ws_c_[i]);
      dq_ = (q - target_) * inv_b;
      closs += 0.5 * static_cast<double>((q - target_).squaredNorm() * inv_b);
      cost_critics_[i].Backward(dq_, ws_c_[i], nn::ParamGrad::kOverwrite);
      cost_critic_opts_[i].Step(cost_critics_[i].params(), cost_critics_[i].grads());
    }
    last_cost_critic_loss_ = closs;
  }

  // 5. Actor: mean(alpha log pi - min_i Q_i(s, a~) [+ lambda max_i Qc_i(s, a~)]).
  StackRows(batch.obs, a_pi_, &sa_pi_);
  for (size_t i = 0; i < nq; ++i) qs_[i] = critics_[i].Forward(sa_pi_, ws_q_pi_[i]);
  if (arg_.cols() != b || arg_.rows() != 1) arg_.resize(1, b);
  if (min_q_.cols() != b) min_q_.resize(1, b);
  for (Eigen::Index j = 0; j < b; ++j) {
    float best = qs_[0](0, j);
    int arg = 0;
    for (size_t i = 1; i < nq; ++i) {
      if (qs_[i](0, j) < best) {
        best = qs_[i](0, j);
        arg = static_cast<int>(i);
      }
    }
    min_q_(0, j) = best;
    arg_(0, j) = arg;
  }
  last_actor_loss_ =
      static_cast<double>((alpha * logp_.array() - min_q_.array()).mean());
  if (dl_da_.rows() != act_dim_ || dl_da_.cols() != b) dl_da_.resize(act_dim_, b);
  dl_da_.setZero();
  for (size_t i = 0; i < nq; ++i) {
    for (Eigen::Index j = 0; j < b; ++j) dq_(0, j) = arg_(0, j) == static_cast<int>(i) ? -inv_b : 0.0f;
    critics_[i].BackwardInputOnly(dq_, ws_q_pi_[i]);
    dl_da_ += ws_q_pi_[i].input_grad().bottomRows(act_dim_);
  }
  if (cost_.enabled) {
    for (size_t i = 0; i < nc; ++i) qs_[i] = cost_critics_[i].Forward(sa_pi_, ws_c_pi_[i]);
    for (Eigen::Index j = 0; j < b; ++j) {
      float best = qs_[0](0, j);
      int arg = 0;
      for (size_t i = 1; i < nc; ++i) {
        if (qs_[i](0, j) > best) {
          best = qs_[i](0, j);
          arg = static_cast<int>(i);
        }
      }
      min_q_(0, j) = best;
      arg_(0, j) = arg;
    }
    const float mean_qc = min_q_.mean();
    last_cost_q_ = static_cast<double>(mean_qc);
    last_actor_loss_ += static_cast<double>(lambda * mean_qc);
    if (lambda > 0.0f) {
      for (size_t i = 0; i < nc; ++i) {
        for (Eigen::Index j = 0; j < b; ++j) {
          dq_(0, j) = arg_(0, j) == static_cast<int>(i) ? lambda * inv_b : 0.0f;
        }
        cost_critics_[i].BackwardInputOnly(dq_, ws_c_pi_[i]);
        dl_da_ += ws_c_pi_[i].input_grad().bottomRows(act_dim_);
      }
    }
    // Multiplier: minimise -lambda (E[Qc] - limit) over lambda >= 0.
    lambda_grad_(0) = -(mean_qc - static_cast<float>(cost_.cost_limit_q));
    lambda_opt_.Step(lambda_, lambda_grad_);
    lambda_(0) = std::clamp(lambda_(0), 0.0f, static_cast<float>(cost_.lambda_max));
  }
  if (dl_dlogp_.size() != b) dl_dlogp_.resize(b);
  dl_dlogp_.setConstant(alpha * inv_b);
  nn::SquashedGaussian::Backward(log_std_, eps_, a_pi_, dl_da_, dl_dlogp_, &dmean_, &dlogstd_);
  dlogstd_.array() *= clamp_mask_.array();
  StackRows(dmean_, dlogstd_, &dout_);
  actor_.Backward(dout_, ws_actor_, nn::ParamGrad::kOverwrite);
  actor_opt_.Step(actor_.params(), actor_.grads());

  // 6. Target networks.
  if (num_updates_ % options_.target_update_interval == 0) {
    for (size_t i = 0; i < nq; ++i) {
      nn::PolyakUpdate<float>(critics_[i].params(), critic_targets_[i].params(), options_.tau);
    }
    for (size_t i = 0; i < nc; ++i) {
      nn::PolyakUpdate<float>(cost_critics_[i].params(), cost_critic_targets_[i].params(),
                              options_.tau);
    }
  }
  return absl::OkStatus();
}

absl::Status Sac::Act(const Eigen::MatrixXd& observations, bool deterministic,
                      Eigen::MatrixXd* actions) {
  if (observations.rows() != obs_dim_ || observations.cols() < 1) {
    return absl::InvalidArgumentError(absl::StrCat(name(), ": observations are ",
                                                   observations.rows(), " x ",
                                                   observations.cols(), ", want ", obs_dim_,
                                                   " x B (B >= 1)"));
  }
  PrepareObservations(observations, &act_obs_);
  ActorHead(actor_.Forward(act_obs_, ws_act_), &act_mean_, &act_log_std_, &act_mask_);
  if (deterministic) {
    nn::SquashedGaussian::Mode(act_mean_, &act_a_);
  } else {
    nn::SquashedGaussian::Sample(act_mean_, act_log_std_, explore_rng_, &act_eps_, &act_u_,
                                 &act_a_, &act_logp_);
  }
  scaler_.ToEnv(act_a_, actions);
  for (Eigen::Index j = 0; j < actions->cols(); ++j) {
    actions->col(j) = actions->col(j).cwiseMax(act_space_.low).cwiseMin(act_space_.high);
  }
  return absl::OkStatus();
}

absl::Status Sac::CollectActions(TrainContext& ctx, const Eigen::MatrixXd& obs, bool random,
                                 Eigen::MatrixXd* env_actions, Eigen::MatrixXd* stored) {
  (void)ctx;
  (void)random;
  COSAFE_RETURN_IF_ERROR(Act(obs, /*deterministic=*/false, env_actions));
  if (stored->rows() != act_a_.rows() || stored->cols() != act_a_.cols()) {
    stored->resize(act_a_.rows(), act_a_.cols());
  }
  *stored = act_a_.cast<double>();
  return absl::OkStatus();
}

Eigen::RowVectorXf Sac::QValues(const Eigen::MatrixXd& observations,
                                const Eigen::MatrixXd& actions) {
  Eigen::MatrixXf obs;
  PrepareObservations(observations, &obs);
  Eigen::MatrixXd scaled;
  scaler_.ToScaled(actions, &scaled);
  Eigen::MatrixXf sa;
  StackRows(obs, scaled.cast<float>(), &sa);
  Eigen::RowVectorXf out = Eigen::RowVectorXf::Constant(sa.cols(), 0.0f);
  nn::MlpWorkspace ws;
  for (size_t i = 0; i < critics_.size(); ++i) {
    const nn::Mlp::Matrix& q = critics_[i].Forward(sa, ws);
    out = i == 0 ? Eigen::RowVectorXf(q.row(0)) : Eigen::RowVectorXf(out.cwiseMin(q.row(0)));
  }
  return out;
}

void Sac::AppendMetrics(std::vector<Metric>* out) const {
  out->push_back({"actor_loss", last_actor_loss_});
  out->push_back({"critic_loss", last_critic_loss_});
  out->push_back({"ent_coef", alpha()});
  out->push_back({"ent_coef_loss", last_alpha_loss_});
  out->push_back({"n_updates", static_cast<double>(num_updates_)});
  if (options_.unsafe_loss_weight > 0.0) {
    out->push_back({"unsafe_loss", last_unsafe_loss_});
    out->push_back({"unsafe_v", last_unsafe_v_});
    out->push_back({"unsafe_states", static_cast<double>(unsafe_states_.size())});
  }
  if (cost_.enabled) {
    out->push_back({"lambda", lambda()});
    out->push_back({"cost_q", last_cost_q_});
    out->push_back({"cost_critic_loss", last_cost_critic_loss_});
  }
}

absl::Status Sac::SaveCheckpoint(nn::ckpt_pb::Checkpoint* ckpt) const {
  nn::AddNetwork("actor", actor_, ckpt);
  for (size_t i = 0; i < critics_.size(); ++i) {
    nn::AddNetwork(Indexed("critic", static_cast<int>(i)), critics_[i], ckpt);
    nn::AddNetwork(Indexed("critic_target", static_cast<int>(i)), critic_targets_[i], ckpt);
  }
  for (size_t i = 0; i < cost_critics_.size(); ++i) {
    nn::AddNetwork(Indexed("cost_critic", static_cast<int>(i)), cost_critics_[i], ckpt);
    nn::AddNetwork(Indexed("cost_critic_target", static_cast<int>(i)), cost_critic_targets_[i],
                   ckpt);
  }
  nn::AddTensor("log_alpha", {1}, nn::AsSpan(log_alpha_), ckpt);
  if (cost_.enabled) nn::AddTensor("lambda", {1}, nn::AsSpan(lambda_), ckpt);
  SaveNormalizer(ckpt);
  return absl::OkStatus();
}

absl::Status Sac::LoadCheckpoint(const nn::ckpt_pb::Checkpoint& ckpt) {
  COSAFE_RETURN_IF_ERROR(CheckCheckpointAlgorithm(ckpt, name()));
  // Load into copies first so that *this is unchanged on error.
  nn::Mlp actor = actor_;
  std::vector<nn::Mlp> critics = critics_, targets = critic_targets_;
  std::vector<nn::Mlp> ccritics = cost_critics_, ctargets = cost_critic_targets_;
  COSAFE_RETURN_IF_ERROR(nn::LoadNetwork(ckpt, "actor", &actor));
  for (size_t i = 0; i < critics.size(); ++i) {
    COSAFE_RETURN_IF_ERROR(nn::LoadNetwork(ckpt, Indexed("critic", static_cast<int>(i)), &critics[i]));
    COSAFE_RETURN_IF_ERROR(
        nn::LoadNetwork(ckpt, Indexed("critic_target", static_cast<int>(i)), &targets[i]));
  }
  for (size_t i = 0; i < ccritics.size(); ++i) {
    COSAFE_RETURN_IF_ERROR(
        nn::LoadNetwork(ckpt, Indexed("cost_critic", static_cast<int>(i)), &ccritics[i]));
    COSAFE_RETURN_IF_ERROR(
        nn::LoadNetwork(ckpt, Indexed("cost_critic_target", static_cast<int>(i)), &ctargets[i]));
  }
  Eigen::VectorXf log_alpha(1), lambda(1);
  COSAFE_RETURN_IF_ERROR(nn::LoadTensor(ckpt, "log_alpha", {1}, {log_alpha.data(), 1}));
  if (cost_.enabled) {
    COSAFE_RETURN_IF_ERROR(nn::LoadTensor(ckpt, "lambda", {1}, {lambda.data(), 1}));
  }
  if (normalizer_) {
    nn::RunningMeanStd rms = *normalizer_;
    COSAFE_RETURN_IF_ERROR(nn::LoadNormalizerInto(ckpt, &rms));
    *normalizer_ = rms;
  }
  actor_ = std::move(actor);
  critics_ = std::move(critics);
  critic_targets_ = std::move(targets);
  cost_critics_ = std::move(ccritics);
  cost_critic_targets_ = std::move(ctargets);
  log_alpha_ = log_alpha;
  if (cost_.enabled) lambda_ = lambda;
  return absl::OkStatus();
}

}  // namespace cosafe::rl
