#include "libs/sim/soft_limb.h"

#include <cmath>
#include <limits>
#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"

namespace cosafe::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDegPerRad = 180.0 / kPi;
constexpr double kRadPerDeg = kPi / 180.0;

// Stream ids derived from a Reset seed and from hardware_seed.
constexpr uint64_t kStartStream = 0;
constexpr uint64_t kNoiseStream = 1;
constexpr uint64_t kPerturbationStream = 2;

double Sigmoid(double z) { return 1.0 / (1.0 + std::exp(-z)); }

// Coils heated by each discrete move (u1..u4), as (coil, coil).
constexpr int kMoveCoils[4][2] = {
    {SoftLimb::kUp, SoftLimb::kRight},    // u1 upper right
    {SoftLimb::kUp, SoftLimb::kLeft},     // u2 upper left
    {SoftLimb::kDown, SoftLimb::kLeft},   // u3 lower left
    {SoftLimb::kDown, SoftLimb::kRight},  // u4 lower right
};

absl::Status ValidateOptions(const SoftLimbOptions& o) {
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("ambient_c", o.ambient_c));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("heat_capacity_j_per_k", o.heat_capacity_j_per_k));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("conductance_w_per_k", o.conductance_w_per_k));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("max_power_w", o.max_power_w));
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("transition_c", o.transition_c));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("transition_width_c", o.transition_width_c));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("inertia_kg_m2", o.inertia_kg_m2));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("stiffness_nm_per_rad", o.stiffness_nm_per_rad));
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("damping_nms_per_rad", o.damping_nms_per_rad));
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("force_gain_nm", o.force_gain_nm));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("sensor_period_s", o.sensor_period_s));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("decision_period_s", o.decision_period_s));
  const double ratio = o.decision_period_s / o.sensor_period_s;
  if (ratio < 1.0 - 1e-9 || std::abs(ratio - std::round(ratio)) > 1e-9 * ratio) {
    return absl::InvalidArgumentError(
        absl::StrCat("decision_period_s (", o.decision_period_s,
                     ") must be a positive integer multiple of sensor_period_s (",
                     o.sensor_period_s, ")"));
  }
  if (o.integration_substeps < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("integration_substeps must be >= 1, got ", o.integration_substeps));
  }
  if (o.action_mode != SoftLimbActionMode::kDiscrete &&
      o.action_mode != SoftLimbActionMode::kContinuous) {
    return absl::InvalidArgumentError("action_mode must be kDiscrete or kContinuous");
  }
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("discrete_duty", o.discrete_duty, 0.0, 1.0));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("discrete_duty", o.discrete_duty));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("unsafe_angle_deg", o.unsafe_angle_deg));
  if (o.max_steps < 1) {
    return absl::InvalidArgumentError(absl::StrCat("max_steps must be >= 1, got ", o.max_steps));
  }
  COSAFE_RETURN_IF_ERROR(core::RequireAllFinite("target_theta_deg", o.target_theta_deg));
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("goal_tolerance_deg", o.goal_tolerance_deg));
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("init_theta_deg", o.init_theta_deg));
  COSAFE_RETURN_IF_ERROR(
      core::RequireNonNegative("init_temperature_spread_c", o.init_temperature_spread_c));
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("parameter_spread", o.parameter_spread));
  if (!(o.parameter_spread < 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("parameter_spread must be < 1, got ", o.parameter_spread));
  }
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("sensor_noise_deg", o.sensor_noise_deg));
  COSAFE_RETURN_IF_ERROR(
      core::RequireNonNegative("sensor_noise_rate_deg_s", o.sensor_noise_rate_deg_s));
  if (o.actuation_delay_decisions != 0 && o.actuation_delay_decisions != 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "actuation_delay_decisions must be 0 or 1, got ", o.actuation_delay_decisions));
  }
  return absl::OkStatus();
}

}  // namespace

SoftLimbParameters SoftLimbParameters::Nominal(const SoftLimbOptions& o) {
  SoftLimbParameters p;
  p.ambient_c = o.ambient_c;
  p.heat_capacity.fill(o.heat_capacity_j_per_k);
  p.conductance.fill(o.conductance_w_per_k);
  p.max_power.fill(o.max_power_w);
  p.transition_c.fill(o.transition_c);
  p.transition_width_c.fill(o.transition_width_c);
  p.force_gain.fill(o.force_gain_nm);
  p.inertia.fill(o.inertia_kg_m2);
  p.stiffness.fill(o.stiffness_nm_per_rad);
  p.damping.fill(o.damping_nms_per_rad);
  return p;
}

namespace {

// Visits every scalar of `p` in the order Flatten() lists them.
template <typename P, typename F>
void ForEachParameter(P& p, F&& f) {
  f(p.ambient_c);
  for (auto& v : p.heat_capacity) f(v);
  for (auto& v : p.conductance) f(v);
  for (auto& v : p.max_power) f(v);
  for (auto& v : p.transition_c) f(v);
  for (auto& v : p.transition_width_c) f(v);
  for (auto& v : p.force_gain) f(v);
  for (auto& v : p.inertia) f(v);
  for (auto& v : p.stiffness) f(v);
  for (auto& v : p.damping) f(v);
}

}  // namespace

std::vector<double> SoftLimbParameters::Flatten() const {
  std::vector<double> out;
  ForEachParameter(*this, [&out](const double& v) { out.push_back(v); });
  return out;
}

std::vector<int> DiamondSequence(double decision_period_s) {
  std::vector<int> sequence;
  if (!std::isfinite(decision_period_s) || decision_period_s <= 0.0) return sequence;
  // (discrete action, hold seconds): u1 3 s, u4 3 s, u3 6 s, u2 12 s, u1 6 s, u3 3 s.
  constexpr std::pair<int, double> kSegments[] = {{0, 3.0}, {3, 3.0},  {2, 6.0},
                                                  {1, 12.0}, {0, 6.0}, {2, 3.0}};
  for (const auto& [action, seconds] : kSegments) {
    const long count = std::max(1L, std::lround(seconds / decision_period_s));
    sequence.insert(sequence.end(), static_cast<size_t>(count), action);
  }
  return sequence;
}

absl::StatusOr<std::unique_ptr<SoftLimb>> SoftLimb::Create(const SoftLimbOptions& options) {
  COSAFE_RETURN_IF_ERROR(ValidateOptions(options));
  SoftLimbParameters params = SoftLimbParameters::Nominal(options);
  if (options.hardware_like) {
    core::RandomStream rng =
        core::RandomStream::ForStream(options.hardware_seed, kPerturbationStream);
    const double s = options.parameter_spread;
    ForEachParameter(params, [&rng, s](double& v) { v *= rng.Uniform(1.0 - s, 1.0 + s); });
  }
  return std::unique_ptr<SoftLimb>(new SoftLimb(options, params));
}

SoftLimb::SoftLimb(const SoftLimbOptions& options, const SoftLimbParameters& params)
    : options_(options), params_(params) {
  const double inf = std::numeric_limits<double>::infinity();
  observation_space_ = Space::Box(Eigen::VectorXd::Constant(kObsDim, -inf),
                                  Eigen::VectorXd::Constant(kObsDim, inf));
  if (options_.action_mode == SoftLimbActionMode::kDiscrete) {
    action_space_ = Space::Discrete(options_.include_off_action ? 5 : 4);
  } else {
    action_space_ = Space::Box(Eigen::VectorXd::Zero(4), Eigen::VectorXd::Ones(4));
  }
  samples_per_decision_ =
      static_cast<int>(std::lround(options_.decision_period_s / options_.sensor_period_s));
  action_buffer_ = Eigen::VectorXd::Zero(4);
  x_.tail<4>().setConstant(params_.ambient_c);
}

SoftLimb::State8 SoftLimb::Derivative(const State8& x, const Eigen::Vector4d& duty) const {
  const SoftLimbParameters& p = params_;
  State8 dx;
  std::array<double, 4> torque;
  for (int i = 0; i < 4; ++i) {
    const double t = x[4 + i];
    dx[4 + i] = (p.max_power[i] * duty[i] - p.conductance[i] * (t - p.ambient_c)) /
                p.heat_capacity[i];
    torque[i] = p.force_gain[i] * Sigmoid((t - p.transition_c[i]) / p.transition_width_c[i]);
  }
  const double drive_x = torque[kRight] - torque[kLeft];
  const double drive_y = torque[kUp] - torque[kDown];
  dx[0] = x[2];
  dx[1] = x[3];
  dx[2] = (drive_x - p.stiffness[0] * x[0] - p.damping[0] * x[2]) / p.inertia[0];
  dx[3] = (drive_y - p.stiffness[1] * x[1] - p.damping[1] * x[3]) / p.inertia[1];
  return dx;
}

void SoftLimb::Integrate(const Eigen::Vector4d& duty, double dt) {
  const State8 k1 = Derivative(x_, duty);
  const State8 k2 = Derivative(x_ + 0.5 * dt * k1, duty);
  const State8 k3 = Derivative(x_ + 0.5 * dt * k2, duty);
  const State8 k4 = Derivative(x_ + dt * k3, duty);
  x_ += (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
}

double SoftLimb::ThetaNormDeg() const { return std::hypot(x_[0], x_[1]) * kDegPerRad; }

void SoftLimb::WriteObservation(Eigen::VectorXd* observation) {
  observation->resize(kObsDim);
  for (int i = 0; i < kObsDim; ++i) (*observation)[i] = x_[i] * kDegPerRad;
  if (options_.hardware_like) {
    for (int i = 0; i < 2; ++i) {
      if (options_.sensor_noise_deg > 0) {
        (*observation)[i] += noise_.Normal(0.0, options_.sensor_noise_deg);
      }
      if (options_.sensor_noise_rate_deg_s > 0) {
        (*observation)[2 + i] += noise_.Normal(0.0, options_.sensor_noise_rate_deg_s);
      }
    }
  }
}

absl::Status SoftLimb::Reset(uint64_t seed, Eigen::VectorXd* observation) {
  core::RandomStream start = core::RandomStream::ForStream(seed, kStartStream);
  noise_.Seed(core::DeriveSeed(seed, kNoiseStream));
  const double a = options_.init_theta_deg * kRadPerDeg;
  x_[0] = start.Uniform(-a, a);
  x_[1] = start.Uniform(-a, a);
  x_[2] = 0.0;
  x_[3] = 0.0;
  const double s = options_.init_temperature_spread_c;
  for (int i = 0; i < 4; ++i) x_[4 + i] = params_.ambient_c + start.Uniform(-s, s);
  pending_duty_.setZero();
  steps_ = 0;
  started_ = true;
  done_ = false;
  WriteObservation(observation);
  return absl::OkStatus();
}

absl::Status SoftLimb::SetState(const Eigen::VectorXd& state, Eigen::VectorXd* observation) {
  if (state.size() != kStateDim) {
    return absl::InvalidArgumentError(
        absl::StrCat("soft_limb state must have ", kStateDim,
                     " elements [theta_x, theta_y, rate_x, rate_y, T_up, T_down, T_left, "
                     "T_right], got ",
                     state.size()));
  }
  for (int i = 0; i < kStateDim; ++i) {
    if (!std::isfinite(state[i])) {
      return absl::InvalidArgumentError(
          absl::StrCat("state[", i, "] must be finite, got ", state[i]));
    }
  }
  for (int i = 0; i < 4; ++i) x_[i] = state[i] * kRadPerDeg;
  for (int i = 4; i < 8; ++i) x_[i] = state[i];
  pending_duty_.setZero();
  steps_ = 0;
  started_ = true;
  done_ = false;
  WriteObservation(observation);
  return absl::OkStatus();
}

Eigen::VectorXd SoftLimb::State() const {
  Eigen::VectorXd s(kStateDim);
  for (int i = 0; i < 4; ++i) s[i] = x_[i] * kDegPerRad;
  for (int i = 4; i < 8; ++i) s[i] = x_[i];
  return s;
}

absl::Status SoftLimb::Step(const Eigen::VectorXd& action, StepResult* result) {
  if (!started_) return absl::FailedPreconditionError("soft_limb: Step before Reset");
  if (done_) return absl::FailedPreconditionError("soft_limb: Step after the episode ended");
  COSAFE_RETURN_IF_ERROR(ValidateAction(action_space_, action));

  Eigen::Vector4d command = Eigen::Vector4d::Zero();
  double clip = 0.0;
  if (action_space_.is_discrete()) {
    const int index = static_cast<int>(action[0]);
    if (index < 4) {
      command[kMoveCoils[index][0]] = options_.discrete_duty;
      command[kMoveCoils[index][1]] = options_.discrete_duty;
    }  // index 4: all coils off
  } else {
    action_buffer_ = action;  // same size: no allocation
    clip = ClipToBox(action_space_, action_buffer_);
    command = action_buffer_.head<4>();
  }

  Eigen::Vector4d applied = command;
  if (options_.hardware_like && options_.actuation_delay_decisions == 1) {
    applied = pending_duty_;
    pending_duty_ = command;
  }

  const double dt = options_.sensor_period_s / options_.integration_substeps;
  for (int s = 0; s < samples_per_decision_; ++s) {
    for (int k = 0; k < options_.integration_substeps; ++k) Integrate(applied, dt);
  }
  ++steps_;

  WriteObservation(&result->observation);
  const double norm = ThetaNormDeg();
  const double ex = x_[0] * kDegPerRad - options_.target_theta_deg[0];
  const double ey = x_[1] * kDegPerRad - options_.target_theta_deg[1];
  const double target_error = std::hypot(ex, ey);
  StepInfo& info = result->info;
  info.signed_distance = options_.unsafe_angle_deg - norm;
  info.unsafe = norm >= options_.unsafe_angle_deg;
  info.cost = info.unsafe ? 1.0 : 0.0;
  info.goal_reached = target_error <= options_.goal_tolerance_deg;
  info.action_clipped = clip > 0.0;
  info.action_clip_amount = clip;
  result->reward = -target_error / options_.unsafe_angle_deg;
  result->terminated = info.unsafe && options_.terminate_on_unsafe;
  result->truncated = !result->terminated && steps_ >= options_.max_steps;
  done_ = result->terminated || result->truncated;
  return absl::OkStatus();
}

}  // namespace cosafe::sim
