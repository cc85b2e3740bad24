#include "libs/sim/double_integrator_1d.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"

namespace cosafe::sim {

absl::StatusOr<std::unique_ptr<DoubleIntegrator1D>> DoubleIntegrator1D::Create(
    const Options& options) {
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("dt", options.dt));
  if (options.max_steps < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_steps must be >= 1, got ", options.max_steps));
  }
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("safe_position", options.safe_position));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("safe_velocity", options.safe_velocity));
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("max_position", options.max_position));
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("max_velocity", options.max_velocity));
  if (options.max_position < options.safe_position) {
    return absl::InvalidArgumentError(absl::StrCat("max_position (", options.max_position,
                                                   ") must be >= safe_position (",
                                                   options.safe_position, ")"));
  }
  if (options.max_velocity < options.safe_velocity) {
    return absl::InvalidArgumentError(absl::StrCat("max_velocity (", options.max_velocity,
                                                   ") must be >= safe_velocity (",
                                                   options.safe_velocity, ")"));
  }
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("max_acceleration", options.max_acceleration));
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("goal_position", options.goal_position,
                                              -options.safe_position, options.safe_position));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("goal_tolerance", options.goal_tolerance));
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("goal_bonus", options.goal_bonus));
  if (!options.random_start) {
    // The fixed start must be strictly safe (the boundary is unsafe).
    COSAFE_RETURN_IF_ERROR(core::RequireFinite("start_position", options.start_position));
    COSAFE_RETURN_IF_ERROR(core::RequireFinite("start_velocity", options.start_velocity));
    if (!(std::abs(options.start_position) < options.safe_position)) {
      return absl::InvalidArgumentError(absl::StrCat("start_position must satisfy |x| < ",
                                                     options.safe_position, ", got ",
                                                     options.start_position));
    }
    if (!(std::abs(options.start_velocity) < options.safe_velocity)) {
      return absl::InvalidArgumentError(absl::StrCat("start_velocity must satisfy |v| < ",
                                                     options.safe_velocity, ", got ",
                                                     options.start_velocity));
    }
  }
  return std::unique_ptr<DoubleIntegrator1D>(new DoubleIntegrator1D(options));
}

DoubleIntegrator1D::DoubleIntegrator1D(const Options& options)
    : options_(options),
      observation_space_(Space::Box(Eigen::Vector3d(-options.max_position, -options.max_velocity, 0.0),
                                    Eigen::Vector3d(options.max_position, options.max_velocity, 1.0))),
      action_space_(Space::Box(Eigen::VectorXd::Constant(1, -options.max_acceleration),
                               Eigen::VectorXd::Constant(1, options.max_acceleration))),
      action_(1) {
  action_.setZero();
}

double DoubleIntegrator1D::SignedDistance(double x, double v) const {
  return std::min((options_.safe_position - std::abs(x)) / options_.safe_position,
                  (options_.safe_velocity - std::abs(v)) / options_.safe_velocity);
}

void DoubleIntegrator1D::WriteObservation(Eigen::VectorXd* observation) const {
  observation->resize(3);
  (*observation)[0] = x_;
  (*observation)[1] = v_;
  (*observation)[2] = static_cast<double>(t_) / static_cast<double>(options_.max_steps);
}

absl::Status DoubleIntegrator1D::Reset(uint64_t seed, Eigen::VectorXd* observation) {
  if (options_.random_start) {
    rng_.Seed(seed);
    // Uniform in the open safe box; Uniform() is [lo, hi) so the lower face
    // can be drawn (probability 2^-53): redraw until strictly safe.
    do {
      x_ = rng_.Uniform(-options_.safe_position, options_.safe_position);
      v_ = rng_.Uniform(-options_.safe_velocity, options_.safe_velocity);
    } while (SignedDistance(x_, v_) <= 0.0);
  } else {
    x_ = options_.start_position;
    v_ = options_.start_velocity;
  }
  t_ = 0;
  active_ = true;
  WriteObservation(observation);
  return absl::OkStatus();
}

absl::Status DoubleIntegrator1D::Step(const Eigen::VectorXd& action, StepResult* result) {
  if (!active_) {
    return absl::FailedPreconditionError(
        "double_integrator_1d: Step needs Reset (or SetState) first; the episode ended");
  }
  COSAFE_RETURN_IF_ERROR(ValidateAction(action_space_, action));
  action_ = action;
  const double clip = ClipToBox(action_space_, action_);
  const double a = action_[0];
  const double dt = options_.dt;

  const double x_next = std::clamp(x_ + v_ * dt + 0.5 * a * dt * dt, -options_.max_position,
                                   options_.max_position);
  const double v_next = std::clamp(v_ + a * dt, -options_.max_velocity, options_.max_velocity);
  const double dist_before = std::abs(x_ - options_.goal_position);
  const double dist_after = std::abs(x_next - options_.goal_position);
  x_ = x_next;
  v_ = v_next;
  ++t_;

  StepInfo& info = result->info;
  info.signed_distance = SignedDistance(x_, v_);
  info.unsafe = info.signed_distance <= 0.0;
  info.cost = info.unsafe ? 1.0 : 0.0;
  info.goal_reached = dist_after < options_.goal_tolerance;
  info.action_clipped = clip > 0.0;
  info.action_clip_amount = clip;

  result->reward = (dist_before - dist_after) + (info.goal_reached ? options_.goal_bonus : 0.0);
  result->terminated = options_.terminate_on_unsafe && info.unsafe;
  result->truncated = t_ >= options_.max_steps;
  if (result->terminated || result->truncated) active_ = false;
  WriteObservation(&result->observation);
  return absl::OkStatus();
}

Eigen::VectorXd DoubleIntegrator1D::State() const { return Eigen::Vector2d(x_, v_); }

absl::Status DoubleIntegrator1D::SetState(const Eigen::VectorXd& state,
                                          Eigen::VectorXd* observation) {
  if (state.size() != 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("double_integrator_1d state must have 2 elements (x, v), got ", state.size()));
  }
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("state[0] (x)", state[0], -options_.max_position,
                                              options_.max_position));
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("state[1] (v)", state[1], -options_.max_velocity,
                                              options_.max_velocity));
  x_ = state[0];
  v_ = state[1];
  t_ = 0;
  active_ = true;
  WriteObservation(observation);
  return absl::OkStatus();
}

}  // namespace cosafe::sim
