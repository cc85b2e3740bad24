#include "libs/experiment/spec_convert.h"

#include <algorithm>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"
#include "libs/nn/mlp.h"

namespace cosafe::experiment {
namespace {

// Copies an optional proto scalar into `dst` when set.
#define COSAFE_COPY_(src, dst, field) \
  if ((src).has_##field()) (dst).field = (src).field()
// Same for a repeated int list (empty = keep the default).
#define COSAFE_COPY_LIST_(src, dst, field) \
  if ((src).field##_size() > 0) (dst).field.assign((src).field().begin(), (src).field().end())

absl::Status Prefixed(absl::string_view prefix, const absl::Status& status) {
  if (status.ok()) return status;
  return absl::Status(status.code(), absl::StrCat(prefix, ": ", status.message()));
}

void SetActivation(v1::Activation a, nn::Activation* out) {
  switch (a) {
    case v1::ACTIVATION_IDENTITY:
      *out = nn::Activation::kIdentity;
      break;
    case v1::ACTIVATION_TANH:
      *out = nn::Activation::kTanh;
      break;
    case v1::ACTIVATION_RELU:
      *out = nn::Activation::kRelu;
      break;
    default:
      break;  // unspecified: keep the algorithm's default
  }
}

rl::SacOptions FillSac(const v1::SacHyperparameters& hp, uint64_t seed, rl::SacOptions o = {}) {
  COSAFE_COPY_(hp, o, learning_rate);
  COSAFE_COPY_(hp, o, buffer_size);
  COSAFE_COPY_(hp, o, learning_starts);
  COSAFE_COPY_(hp, o, batch_size);
  COSAFE_COPY_(hp, o, tau);
  COSAFE_COPY_(hp, o, gamma);
  COSAFE_COPY_(hp, o, train_freq);
  COSAFE_COPY_(hp, o, gradient_steps);
  COSAFE_COPY_LIST_(hp, o, net_arch);
  SetActivation(hp.activation(), &o.activation);
  COSAFE_COPY_(hp, o, n_critics);
  COSAFE_COPY_(hp, o, auto_entropy);
  COSAFE_COPY_(hp, o, initial_alpha);
  COSAFE_COPY_(hp, o, target_entropy);
  COSAFE_COPY_(hp, o, target_update_interval);
  COSAFE_COPY_(hp, o, log_std_min);
  COSAFE_COPY_(hp, o, log_std_max);
  COSAFE_COPY_(hp, o, normalize_observations);
  o.seed = seed;
  return o;
}

rl::DqnOptions FillDqn(const v1::DqnHyperparameters& hp, uint64_t seed,
                       rl::DqnOptions o = rl::DqnOptions()) {
  COSAFE_COPY_(hp, o, learning_rate);
  COSAFE_COPY_(hp, o, buffer_size);
  COSAFE_COPY_(hp, o, learning_starts);
  COSAFE_COPY_(hp, o, batch_size);
  COSAFE_COPY_(hp, o, tau);
  COSAFE_COPY_(hp, o, gamma);
  COSAFE_COPY_(hp, o, train_freq);
  COSAFE_COPY_(hp, o, gradient_steps);
  COSAFE_COPY_(hp, o, target_update_interval);
  COSAFE_COPY_(hp, o, exploration_fraction);
  COSAFE_COPY_(hp, o, exploration_initial_eps);
  COSAFE_COPY_(hp, o, exploration_final_eps);
  COSAFE_COPY_(hp, o, max_grad_norm);
  COSAFE_COPY_LIST_(hp, o, net_arch);
  SetActivation(hp.activation(), &o.activation);
  COSAFE_COPY_(hp, o, double_q);
  COSAFE_COPY_(hp, o, normalize_observations);
  o.seed = seed;
  return o;
}

}  // namespace

namespace internal {

rl::DqnOptions FillDqnOver(const v1::DqnHyperparameters& hp, uint64_t seed, rl::DqnOptions base) {
  return FillDqn(hp, seed, std::move(base));
}

sim::DoubleIntegrator1DOptions FillDoubleIntegrator(const v1::DoubleIntegratorEnv& e) {
  sim::DoubleIntegrator1DOptions o;
  COSAFE_COPY_(e, o, dt);
  COSAFE_COPY_(e, o, max_steps);
  COSAFE_COPY_(e, o, safe_position);
  COSAFE_COPY_(e, o, safe_velocity);
  COSAFE_COPY_(e, o, max_position);
  COSAFE_COPY_(e, o, max_velocity);
  COSAFE_COPY_(e, o, max_acceleration);
  COSAFE_COPY_(e, o, goal_position);
  COSAFE_COPY_(e, o, goal_tolerance);
  COSAFE_COPY_(e, o, goal_bonus);
  COSAFE_COPY_(e, o, terminate_on_unsafe);
  COSAFE_COPY_(e, o, random_start);
  COSAFE_COPY_(e, o, start_position);
  COSAFE_COPY_(e, o, start_velocity);
  return o;
}

sim::DubinsCarOptions FillDubinsCar(const v1::DubinsCarEnv& e) {
  sim::DubinsCarOptions o;
  COSAFE_COPY_(e, o, dt);
  COSAFE_COPY_(e, o, max_steps);
  COSAFE_COPY_(e, o, speed);
  COSAFE_COPY_(e, o, max_turn_rate);
  COSAFE_COPY_(e, o, arena_half_width);
  COSAFE_COPY_(e, o, max_position);
  COSAFE_COPY_(e, o, keep_out_enabled);
  COSAFE_COPY_(e, o, keep_out_radius);
  COSAFE_COPY_(e, o, goal_x);
  COSAFE_COPY_(e, o, goal_y);
  COSAFE_COPY_(e, o, goal_radius);
  COSAFE_COPY_(e, o, goal_bonus);
  COSAFE_COPY_(e, o, terminate_on_unsafe);
  COSAFE_COPY_(e, o, start_x);
  COSAFE_COPY_(e, o, start_y);
  COSAFE_COPY_(e, o, start_position_noise);
  COSAFE_COPY_(e, o, start_heading_noise);
  if (e.has_train_random_start()) o.random_start = e.train_random_start();
  return o;
}

sim::SoftLimbOptions FillSoftLimb(const v1::SoftLimbEnv& e) {
  sim::SoftLimbOptions o;
  COSAFE_COPY_(e, o, ambient_c);
  COSAFE_COPY_(e, o, heat_capacity_j_per_k);
  COSAFE_COPY_(e, o, conductance_w_per_k);
  COSAFE_COPY_(e, o, max_power_w);
  COSAFE_COPY_(e, o, transition_c);
  COSAFE_COPY_(e, o, transition_width_c);
  COSAFE_COPY_(e, o, inertia_kg_m2);
  COSAFE_COPY_(e, o, stiffness_nm_per_rad);
  COSAFE_COPY_(e, o, damping_nms_per_rad);
  COSAFE_COPY_(e, o, force_gain_nm);
  COSAFE_COPY_(e, o, sensor_period_s);
  COSAFE_COPY_(e, o, decision_period_s);
  COSAFE_COPY_(e, o, integration_substeps);
  if (e.action_mode() == v1::SOFT_LIMB_ACTION_MODE_CONTINUOUS) {
    o.action_mode = sim::SoftLimbActionMode::kContinuous;
  } else if (e.action_mode() == v1::SOFT_LIMB_ACTION_MODE_DISCRETE) {
    o.action_mode = sim::SoftLimbActionMode::kDiscrete;
  }
  COSAFE_COPY_(e, o, discrete_duty);
  COSAFE_COPY_(e, o, include_off_action);
  COSAFE_COPY_(e, o, unsafe_angle_deg);
  COSAFE_COPY_(e, o, terminate_on_unsafe);
  COSAFE_COPY_(e, o, max_steps);
  if (e.target_theta_deg_size() == 2) {
    o.target_theta_deg = {e.target_theta_deg(0), e.target_theta_deg(1)};
  }
  COSAFE_COPY_(e, o, goal_tolerance_deg);
  COSAFE_COPY_(e, o, init_theta_deg);
  COSAFE_COPY_(e, o, init_temperature_spread_c);
  COSAFE_COPY_(e, o, hardware_like);
  COSAFE_COPY_(e, o, hardware_seed);
  COSAFE_COPY_(e, o, parameter_spread);
  COSAFE_COPY_(e, o, sensor_noise_deg);
  COSAFE_COPY_(e, o, sensor_noise_rate_deg_s);
  COSAFE_COPY_(e, o, actuation_delay_decisions);
  return o;
}

sim::MultiAgentWorldOptions FillMultiAgent(const v1::MultiAgentEnv& e,
                                           const v1::CurriculumStage* stage) {
  sim::MultiAgentWorldOptions o;
  COSAFE_COPY_(e, o, num_agents);
  COSAFE_COPY_(e, o, field_size);
  COSAFE_COPY_(e, o, dt);
  COSAFE_COPY_(e, o, max_steps);
  COSAFE_COPY_(e, o, a_max);
  COSAFE_COPY_(e, o, a_max_min);
  COSAFE_COPY_(e, o, a_max_max);
  COSAFE_COPY_(e, o, k_p);
  COSAFE_COPY_(e, o, k_d);
  COSAFE_COPY_(e, o, goal_radius);
  COSAFE_COPY_(e, o, d_s_min);
  COSAFE_COPY_(e, o, d_s_max);
  COSAFE_COPY_(e, o, alpha_min);
  COSAFE_COPY_(e, o, alpha_max);
  COSAFE_COPY_(e, o, filter_ego);
  COSAFE_COPY_(e, o, all_pairs_cross);
  COSAFE_COPY_(e, o, placement_attempts);
  COSAFE_COPY_(e, o, scenario_attempts);
  COSAFE_COPY_(e, o, num_observed);
  COSAFE_COPY_(e, o, frame_stack);
  COSAFE_COPY_(e, o, obs_v_max);
  COSAFE_COPY_(e, o, obs_h_min);
  COSAFE_COPY_(e, o, obs_h_max);
  COSAFE_COPY_(e, o, lambda_progress);
  COSAFE_COPY_(e, o, use_safety_rewards);
  COSAFE_COPY_(e, o, co_safe_epsilon);
  if (e.episode_end() == v1::EPISODE_END_EGO_REACHED) {
    o.episode_end = sim::EpisodeEnd::kEgoReached;
  } else if (e.episode_end() == v1::EPISODE_END_ALL_AGENTS_REACHED) {
    o.episode_end = sim::EpisodeEnd::kAllAgentsReached;
  }
  if (e.alpha_source() == v1::ALPHA_SOURCE_ESTIMATED) {
    // The world's estimator defaults (forgetting < 1), then the set fields.
    o.alpha_source = sim::AlphaSource::kEstimated;
    COSAFE_COPY_(e.alpha_estimator(), o.alpha_estimator, ridge);
    COSAFE_COPY_(e.alpha_estimator(), o.alpha_estimator, prior_alpha);
    COSAFE_COPY_(e.alpha_estimator(), o.alpha_estimator, forgetting);
  } else {
    o.alpha_source = sim::AlphaSource::kKnown;
  }
  COSAFE_COPY_(e, o, slack_weight);
  COSAFE_COPY_(e, o, neighbour_responsibility);
  if (stage != nullptr) {
    COSAFE_COPY_(*stage, o, lambda_progress);
    COSAFE_COPY_(*stage, o, use_safety_rewards);
  }
  return o;
}

}  // namespace internal

// ---- environments ------------------------------------------------------------

absl::StatusOr<sim::DoubleIntegrator1DOptions> ToDoubleIntegratorOptions(
    const v1::DoubleIntegratorEnv& env) {
  sim::DoubleIntegrator1DOptions o = internal::FillDoubleIntegrator(env);
  COSAFE_RETURN_IF_ERROR(Prefixed("environment.double_integrator",
                                  sim::DoubleIntegrator1D::Create(o).status()));
  return o;
}

absl::StatusOr<sim::DubinsCarOptions> ToDubinsCarOptions(const v1::DubinsCarEnv& env) {
  sim::DubinsCarOptions o = internal::FillDubinsCar(env);
  COSAFE_RETURN_IF_ERROR(Prefixed("environment.dubins_car", sim::DubinsCar::Create(o).status()));
  return o;
}

absl::StatusOr<sim::SoftLimbOptions> ToSoftLimbOptions(const v1::SoftLimbEnv& env) {
  if (env.target_theta_deg_size() != 0 && env.target_theta_deg_size() != 2) {
    return absl::InvalidArgumentError(
        "environment.soft_limb.target_theta_deg: needs 2 values (x, y) or none");
  }
  sim::SoftLimbOptions o = internal::FillSoftLimb(env);
  COSAFE_RETURN_IF_ERROR(Prefixed("environment.soft_limb", sim::SoftLimb::Create(o).status()));
  return o;
}

absl::StatusOr<sim::MultiAgentWorldOptions> ToMultiAgentOptions(const v1::MultiAgentEnv& env,
                                                                const v1::CurriculumStage* stage) {
  sim::MultiAgentWorldOptions o = internal::FillMultiAgent(env, stage);
  COSAFE_RETURN_IF_ERROR(
      Prefixed("environment.multi_agent", sim::MultiAgentWorld::Create(o).status()));
  return o;
}

v1::Environment EvaluationEnvironment(const v1::Environment& env) {
  v1::Environment out = env;
  if (out.has_dubins_car()) out.mutable_dubins_car()->clear_train_random_start();
  return out;
}

absl::StatusOr<sim::EnvFactory> MakeEnvFactory(const v1::Environment& env,
                                               const v1::CurriculumStage* stage) {
  switch (env.kind_case()) {
    case v1::Environment::kDoubleIntegrator: {
      COSAFE_ASSIGN_OR_RETURN(auto o, ToDoubleIntegratorOptions(env.double_integrator()));
      return sim::EnvFactoryFor<sim::DoubleIntegrator1D>(o);
    }
    case v1::Environment::kDubinsCar: {
      COSAFE_ASSIGN_OR_RETURN(auto o, ToDubinsCarOptions(env.dubins_car()));
      return sim::EnvFactoryFor<sim::DubinsCar>(o);
    }
    case v1::Environment::kSoftLimb: {
      COSAFE_ASSIGN_OR_RETURN(auto o, ToSoftLimbOptions(env.soft_limb()));
      return sim::EnvFactoryFor<sim::SoftLimb>(o);
    }
    case v1::Environment::kMultiAgent: {
      COSAFE_ASSIGN_OR_RETURN(auto o, ToMultiAgentOptions(env.multi_agent(), stage));
      return sim::EnvFactoryFor<sim::MultiAgentWorld>(o);
    }
    case v1::Environment::KIND_NOT_SET:
      break;
  }
  return absl::InvalidArgumentError("environment: choose one of double_integrator, dubins_car, "
                                    "soft_limb, multi_agent");
}

EnvFacts DescribeEnvironment(const v1::Environment& env) {
  EnvFacts f;
  switch (env.kind_case()) {
    case v1::Environment::kDoubleIntegrator:
      f.key = "double_integrator";
      f.max_steps = internal::FillDoubleIntegrator(env.double_integrator()).max_steps;
      break;
    case v1::Environment::kDubinsCar:
      f.key = "dubins_car";
      f.max_steps = internal::FillDubinsCar(env.dubins_car()).max_steps;
      break;
    case v1::Environment::kSoftLimb: {
      f.key = "soft_limb";
      const sim::SoftLimbOptions o = internal::FillSoftLimb(env.soft_limb());
      f.max_steps = o.max_steps;
      f.discrete_actions = o.action_mode == sim::SoftLimbActionMode::kDiscrete;
      break;
    }
    case v1::Environment::kMultiAgent:
      f.key = "multi_agent";
      f.max_steps = internal::FillMultiAgent(env.multi_agent(), nullptr).max_steps;
      break;
    case v1::Environment::KIND_NOT_SET:
      break;
  }
  return f;
}

// ---- algorithms ----------------------------------------------------------------

absl::StatusOr<rl::PpoOptions> ToPpoOptions(const v1::PpoHyperparameters& hp, uint64_t seed,
                                            int num_envs) {
  rl::PpoOptions o;
  COSAFE_COPY_(hp, o, learning_rate);
  COSAFE_COPY_(hp, o, n_steps);
  COSAFE_COPY_(hp, o, batch_size);
  COSAFE_COPY_(hp, o, n_epochs);
  COSAFE_COPY_(hp, o, gamma);
  COSAFE_COPY_(hp, o, gae_lambda);
  COSAFE_COPY_(hp, o, clip_range);
  COSAFE_COPY_(hp, o, clip_range_vf);
  COSAFE_COPY_(hp, o, normalize_advantage);
  COSAFE_COPY_(hp, o, ent_coef);
  COSAFE_COPY_(hp, o, vf_coef);
  COSAFE_COPY_(hp, o, max_grad_norm);
  COSAFE_COPY_(hp, o, target_kl);
  COSAFE_COPY_LIST_(hp, o, policy_hidden);
  COSAFE_COPY_LIST_(hp, o, value_hidden);
  SetActivation(hp.activation(), &o.activation);
  COSAFE_COPY_(hp, o, log_std_init);
  COSAFE_COPY_(hp, o, ortho_init);
  COSAFE_COPY_(hp, o, adam_eps);
  COSAFE_COPY_(hp, o, normalize_observations);
  o.seed = seed;
  COSAFE_RETURN_IF_ERROR(Prefixed("algorithm.ppo", rl::ValidatePpoOptions(o, num_envs)));
  return o;
}

absl::StatusOr<rl::SacOptions> ToSacOptions(const v1::SacHyperparameters& hp, uint64_t seed) {
  rl::SacOptions o = FillSac(hp, seed);
  COSAFE_RETURN_IF_ERROR(Prefixed("algorithm.sac", rl::ValidateSacOptions(o)));
  return o;
}

absl::StatusOr<rl::DqnOptions> ToDqnOptions(const v1::DqnHyperparameters& hp, uint64_t seed) {
  rl::DqnOptions o = FillDqn(hp, seed);
  COSAFE_RETURN_IF_ERROR(Prefixed("algorithm.dqn", rl::ValidateDqnOptions(o)));
  return o;
}

absl::StatusOr<rl::Td3Options> ToTd3Options(const v1::Td3Hyperparameters& hp, uint64_t seed) {
  rl::Td3Options o;
  COSAFE_COPY_(hp, o, learning_rate);
  COSAFE_COPY_(hp, o, buffer_size);
  COSAFE_COPY_(hp, o, learning_starts);
  COSAFE_COPY_(hp, o, batch_size);
  COSAFE_COPY_(hp, o, tau);
  COSAFE_COPY_(hp, o, gamma);
  COSAFE_COPY_(hp, o, train_freq);
  COSAFE_COPY_(hp, o, gradient_steps);
  COSAFE_COPY_(hp, o, policy_delay);
  COSAFE_COPY_(hp, o, target_policy_noise);
  COSAFE_COPY_(hp, o, target_noise_clip);
  COSAFE_COPY_(hp, o, exploration_noise);
  COSAFE_COPY_LIST_(hp, o, net_arch);
  SetActivation(hp.activation(), &o.activation);
  COSAFE_COPY_(hp, o, n_critics);
  COSAFE_COPY_(hp, o, normalize_observations);
  o.seed = seed;
  COSAFE_RETURN_IF_ERROR(Prefixed("algorithm.td3", rl::ValidateTd3Options(o)));
  return o;
}

absl::StatusOr<rl::DdpgOptions> ToDdpgOptions(const v1::DdpgHyperparameters& hp, uint64_t seed) {
  rl::DdpgOptions o;
  COSAFE_COPY_(hp, o, learning_rate);
  COSAFE_COPY_(hp, o, buffer_size);
  COSAFE_COPY_(hp, o, learning_starts);
  COSAFE_COPY_(hp, o, batch_size);
  COSAFE_COPY_(hp, o, tau);
  COSAFE_COPY_(hp, o, gamma);
  COSAFE_COPY_(hp, o, train_freq);
  COSAFE_COPY_(hp, o, gradient_steps);
  COSAFE_COPY_(hp, o, exploration_noise);
  COSAFE_COPY_LIST_(hp, o, net_arch);
  SetActivation(hp.activation(), &o.activation);
  COSAFE_COPY_(hp, o, normalize_observations);
  o.seed = seed;
  COSAFE_RETURN_IF_ERROR(Prefixed("algorithm.ddpg", rl::ValidateDdpgOptions(o)));
  return o;
}

absl::StatusOr<rl::SacLagrangianOptions> ToSacLagrangianOptions(
    const v1::SacLagrangianHyperparameters& hp, uint64_t seed, int env_max_steps) {
  rl::SacLagrangianOptions o;
  o.sac = FillSac(hp.sac(), seed);
  COSAFE_COPY_(hp, o, cost_limit);
  if (env_max_steps > 0) o.episode_length = env_max_steps;
  COSAFE_COPY_(hp, o, episode_length);
  COSAFE_COPY_(hp, o, cost_gamma);
  COSAFE_COPY_(hp, o, n_cost_critics);
  COSAFE_COPY_(hp, o, lambda_lr);
  COSAFE_COPY_(hp, o, initial_lambda);
  COSAFE_COPY_(hp, o, lambda_max);
  COSAFE_RETURN_IF_ERROR(Prefixed("algorithm.sac_lagrangian", rl::ValidateSacLagrangianOptions(o)));
  return o;
}

// ---- safety ------------------------------------------------------------------------

namespace {
double QFilterGamma(const v1::QFilter& q) { return q.has_gamma() ? q.gamma() : 0.99; }
}  // namespace

absl::StatusOr<rl::SacOptions> ToSafetySacOptions(const v1::QFilter& q_filter, uint64_t seed) {
  if (q_filter.agent() != v1::SAFETY_AGENT_KIND_SAC) {
    return absl::InvalidArgumentError("safety.q_filter.agent: is not sac");
  }
  rl::SacOptions o = FillSac(q_filter.sac(), seed);
  o.gamma = QFilterGamma(q_filter);
  COSAFE_RETURN_IF_ERROR(Prefixed("safety.q_filter.sac", rl::ValidateSacOptions(o)));
  return o;
}

absl::StatusOr<rl::DqnOptions> ToSafetyDqnOptions(const v1::QFilter& q_filter, uint64_t seed) {
  if (q_filter.agent() != v1::SAFETY_AGENT_KIND_DQN) {
    return absl::InvalidArgumentError("safety.q_filter.agent: is not dqn");
  }
  rl::DqnOptions o = FillDqn(q_filter.dqn(), seed);
  o.gamma = QFilterGamma(q_filter);
  COSAFE_RETURN_IF_ERROR(Prefixed("safety.q_filter.dqn", rl::ValidateDqnOptions(o)));
  return o;
}

absl::StatusOr<QFilterSettings> ToQFilterSettings(const v1::QFilter& q_filter,
                                                  const v1::Environment& env) {
  QFilterSettings s;
  s.gamma = QFilterGamma(q_filter);
  s.horizon = q_filter.has_horizon() ? q_filter.horizon() : DescribeEnvironment(env).max_steps;
  if (q_filter.has_gate()) s.gate = q_filter.gate();
  if (q_filter.has_unsafe_loss_weight()) s.unsafe_loss_weight = q_filter.unsafe_loss_weight();
  s.filter_during_training = q_filter.apply() == v1::FILTER_PHASE_TRAINING_AND_EVALUATION;
  if (!(s.gamma > 0.0 && s.gamma < 1.0)) {
    return absl::InvalidArgumentError("safety.q_filter.gamma: must be in (0, 1)");
  }
  if (s.horizon < 1) return absl::InvalidArgumentError("safety.q_filter.horizon: must be >= 1");
  if (!(s.unsafe_loss_weight >= 0.0)) {
    return absl::InvalidArgumentError("safety.q_filter.unsafe_loss_weight: must be >= 0");
  }
  return s;
}

absl::StatusOr<safety::SafetyRewardOptions> ToSafetyRewardOptions(const v1::QFilter& q_filter,
                                                                  const v1::Environment& env) {
  COSAFE_ASSIGN_OR_RETURN(QFilterSettings s, ToQFilterSettings(q_filter, env));
  safety::SafetyRewardOptions o;
  o.gamma = s.gamma;
  o.horizon = s.horizon;
  COSAFE_RETURN_IF_ERROR(Prefixed("safety.q_filter", safety::ValidateSafetyRewardOptions(o)));
  return o;
}

absl::StatusOr<Eps2Setting> ToEps2Setting(const v1::Eps2& eps2, const v1::Environment& env,
                                          uint64_t seed) {
  Eps2Setting s;
  if (eps2.source_case() == v1::Eps2::kFixed) {
    s.search = false;
    s.fixed = eps2.fixed();
    COSAFE_RETURN_IF_ERROR(core::RequireFinite("safety.q_filter.eps2.fixed", s.fixed));
    return s;
  }
  const v1::Alg1Search& a = eps2.alg1();
  COSAFE_COPY_(a, s.alg1, restarts);
  COSAFE_COPY_(a, s.alg1, step_size);
  COSAFE_COPY_(a, s.alg1, tolerance);
  COSAFE_COPY_(a, s.alg1, max_iterations);
  COSAFE_COPY_(a, s.alg1, max_start_draws);
  COSAFE_COPY_(a, s.alg1, normalize_gradient);
  const int t_max = DescribeEnvironment(env).max_steps;
  if (t_max > 0) s.alg1.t_max = t_max;
  s.alg1.seed = seed;
  COSAFE_RETURN_IF_ERROR(Prefixed("safety.q_filter.eps2.alg1", safety::ValidateAlg1Options(s.alg1)));
  return s;
}

absl::StatusOr<safety::CbfQpFilterOptions> ToCbfQpFilterOptions(const v1::CbfQpFilter& filter,
                                                                const v1::MultiAgentEnv& env) {
  const sim::MultiAgentWorldOptions w = internal::FillMultiAgent(env, nullptr);
  safety::CbfQpFilterOptions o;
  o.dt = w.dt;
  o.a_box = w.a_max;
  o.slack_weight = w.slack_weight;
  o.responsibility = w.neighbour_responsibility;
  COSAFE_COPY_(filter, o, slack_weight);
  COSAFE_COPY_(filter, o, responsibility);
  o.max_neighbours = std::max(1, std::min(60, w.num_agents - 1));
  COSAFE_RETURN_IF_ERROR(Prefixed("safety.cbf_qp", safety::CbfQpFilter::Create(o).status()));
  return o;
}

absl::StatusOr<safety::DecayRateEstimatorOptions> ToDecayRateEstimatorOptions(
    const v1::AlphaEstimator& estimator) {
  safety::DecayRateEstimatorOptions o;
  COSAFE_COPY_(estimator, o, ridge);
  COSAFE_COPY_(estimator, o, prior_alpha);
  COSAFE_COPY_(estimator, o, forgetting);
  COSAFE_RETURN_IF_ERROR(Prefixed("environment.multi_agent.alpha_estimator",
                                  safety::ValidateDecayRateEstimatorOptions(o)));
  return o;
}

// ---- budget and evaluation ----------------------------------------------------------

std::vector<uint64_t> RunSeeds(const v1::ExperimentSpec& spec) {
  if (spec.seeds_size() == 0) return {0};
  return {spec.seeds().begin(), spec.seeds().end()};
}

std::vector<v1::CurriculumStage> Stages(const v1::ExperimentSpec& spec) {
  if (spec.budget().stages_size() > 0) {
    return {spec.budget().stages().begin(), spec.budget().stages().end()};
  }
  v1::CurriculumStage stage;
  stage.set_name("train");
  stage.set_total_steps(spec.budget().has_total_steps() ? spec.budget().total_steps() : 100000);
  return {stage};
}

absl::StatusOr<rl::TrainerOptions> ToTrainerOptions(const v1::ExperimentSpec& spec, int stage,
                                                    uint64_t run_seed) {
  const std::vector<v1::CurriculumStage> stages = Stages(spec);
  if (stage < 0 || static_cast<size_t>(stage) >= stages.size()) {
    return absl::InvalidArgumentError(
        absl::StrCat("stage ", stage, " out of range (", stages.size(), " stages)"));
  }
  const v1::Evaluation& ev = spec.evaluation();
  rl::TrainerOptions o;
  o.total_steps = stages[static_cast<size_t>(stage)].total_steps();
  o.eval_every_steps = ev.has_every_steps() ? ev.every_steps() : 0;
  o.eval_episodes = ev.has_episodes() ? ev.episodes() : 100;
  o.eval_seed = ev.seeds_size() > 0 ? ev.seeds(0) : run_seed;
  o.eval_deterministic = ev.has_deterministic() ? ev.deterministic() : true;
  // checkpoint_path / checkpoint_every_steps are the runner's (it owns the store).
  COSAFE_RETURN_IF_ERROR(Prefixed(absl::StrCat("budget (stage ", stage, ")"),
                                  rl::ValidateTrainerOptions(o)));
  return o;
}

absl::StatusOr<rl::EvalOptions> ToEvalOptions(const v1::ExperimentSpec& spec, uint64_t eval_seed) {
  const v1::Evaluation& ev = spec.evaluation();
  rl::EvalOptions o;
  o.episodes = ev.has_episodes() ? ev.episodes() : 100;
  o.seed = eval_seed;
  o.deterministic = ev.has_deterministic() ? ev.deterministic() : true;
  if (o.episodes < 1) return absl::InvalidArgumentError("evaluation.episodes: must be >= 1");
  return o;
}


namespace internal {
rl::SacOptions FillSacOver(const v1::SacHyperparameters& hp, uint64_t seed, rl::SacOptions base) {
  return FillSac(hp, seed, std::move(base));
}
safety::Alg1Options FillAlg1Over(const v1::Alg1Search& a, safety::Alg1Options base) {
  COSAFE_COPY_(a, base, restarts);
  COSAFE_COPY_(a, base, step_size);
  COSAFE_COPY_(a, base, tolerance);
  COSAFE_COPY_(a, base, max_iterations);
  COSAFE_COPY_(a, base, max_start_draws);
  COSAFE_COPY_(a, base, normalize_gradient);
  return base;
}
}  // namespace internal

#undef COSAFE_COPY_
#undef COSAFE_COPY_LIST_

}  // namespace cosafe::experiment
