#include "libs/sim/dubins_car.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"

namespace cosafe::sim {

absl::StatusOr<std::unique_ptr<DubinsCar>> DubinsCar::Create(const Options& options) {
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("dt", options.dt));
  if (options.max_steps < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_steps must be >= 1, got ", options.max_steps));
  }
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("speed", options.speed));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("max_turn_rate", options.max_turn_rate));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("arena_half_width", options.arena_half_width));
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("max_position", options.max_position));
  if (options.max_position < options.arena_half_width) {
    return absl::InvalidArgumentError(absl::StrCat("max_position (", options.max_position,
                                                   ") must be >= arena_half_width (",
                                                   options.arena_half_width, ")"));
  }
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("keep_out_radius", options.keep_out_radius));
  if (!(options.keep_out_radius < options.arena_half_width)) {
    return absl::InvalidArgumentError(absl::StrCat("keep_out_radius (", options.keep_out_radius,
                                                   ") must be < arena_half_width (",
                                                   options.arena_half_width, ")"));
  }
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("goal_x", options.goal_x));
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("goal_y", options.goal_y));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("goal_radius", options.goal_radius));
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("goal_bonus", options.goal_bonus));
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("start_x", options.start_x));
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("start_y", options.start_y));
  COSAFE_RETURN_IF_ERROR(
      core::RequireNonNegative("start_position_noise", options.start_position_noise));
  COSAFE_RETURN_IF_ERROR(
      core::RequireNonNegative("random_start_margin", options.random_start_margin));
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("start_heading_noise", options.start_heading_noise,
                                              0.0, std::numbers::pi));
  // The whole start square must be strictly safe.
  const double half = options.arena_half_width;
  const double noise = options.start_position_noise;
  if (!(std::abs(options.start_x) + noise < half) || !(std::abs(options.start_y) + noise < half)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "start square (start_x, start_y) ± start_position_noise must lie inside the arena |x|, |y| < ",
        half));
  }
  if (options.keep_out_enabled) {
    // Nearest point of the square to the origin.
    const double nx = std::max(0.0, std::abs(options.start_x) - noise);
    const double ny = std::max(0.0, std::abs(options.start_y) - noise);
    if (!(std::hypot(nx, ny) > options.keep_out_radius)) {
      return absl::InvalidArgumentError(
          absl::StrCat("start square (start_x, start_y) ± start_position_noise must lie outside "
                       "the keep-out disc of keep_out_radius ",
                       options.keep_out_radius));
    }
  }
  std::unique_ptr<DubinsCar> car(new DubinsCar(options));
  if (options.random_start && !(options.random_start_margin < car->max_signed_distance())) {
    return absl::InvalidArgumentError(
        absl::StrCat("random_start_margin must be < the largest d(x) in the arena (",
                     car->max_signed_distance(), " m), got ", options.random_start_margin));
  }
  return car;
}

DubinsCar::DubinsCar(const Options& options)
    : options_(options),
      action_space_(Space::Box(Eigen::VectorXd::Constant(1, -options.max_turn_rate),
                               Eigen::VectorXd::Constant(1, options.max_turn_rate))),
      action_(1) {
  Eigen::VectorXd low(5);
  Eigen::VectorXd high(5);
  low << -options.max_position, -options.max_position, -1.0, -1.0, 0.0;
  high << options.max_position, options.max_position, 1.0, 1.0, 1.0;
  observation_space_ = Space::Box(std::move(low), std::move(high));
  action_.setZero();
}

double DubinsCar::WrapAngle(double theta) {
  double wrapped = std::remainder(theta, 2.0 * std::numbers::pi);  // [-π, π]
  if (wrapped <= -std::numbers::pi) wrapped += 2.0 * std::numbers::pi;
  return wrapped;
}

double DubinsCar::SignedDistance(double x, double y) const {
  const double half = options_.arena_half_width;
  double d = std::min(half - std::abs(x), half - std::abs(y));
  if (options_.keep_out_enabled) d = std::min(d, std::hypot(x, y) - options_.keep_out_radius);
  return d;
}

double DubinsCar::max_signed_distance() const {
  const double half = options_.arena_half_width;
  if (!options_.keep_out_enabled) return half;
  // On the diagonal (a, a): half - a = a√2 - R at the maximiser.
  const double a = (half + options_.keep_out_radius) / (1.0 + std::numbers::sqrt2);
  return half - a;
}

void DubinsCar::WriteObservation(Eigen::VectorXd* observation) const {
  observation->resize(5);
  (*observation)[0] = x_;
  (*observation)[1] = y_;
  (*observation)[2] = std::cos(theta_);
  (*observation)[3] = std::sin(theta_);
  (*observation)[4] = static_cast<double>(t_) / static_cast<double>(options_.max_steps);
}

absl::Status DubinsCar::Reset(uint64_t seed, Eigen::VectorXd* observation) {
  rng_.Seed(seed);
  if (options_.random_start) {
    // Uniform over {d > random_start_margin} (rejection; the set is most of
    // the arena), uniform heading.
    const double a = options_.arena_half_width;
    do {
      x_ = rng_.Uniform(-a, a);
      y_ = rng_.Uniform(-a, a);
    } while (SignedDistance(x_, y_) <= options_.random_start_margin);
    theta_ = WrapAngle(rng_.Uniform(-std::numbers::pi, std::numbers::pi));
  } else {
    const double noise = options_.start_position_noise;
    x_ = options_.start_x + rng_.Uniform(-noise, noise);
    y_ = options_.start_y + rng_.Uniform(-noise, noise);
    const double toward_goal = std::atan2(options_.goal_y - y_, options_.goal_x - x_);
    const double heading_noise = options_.start_heading_noise;
    theta_ = WrapAngle(toward_goal + rng_.Uniform(-heading_noise, heading_noise));
  }
  t_ = 0;
  active_ = true;
  WriteObservation(observation);
  return absl::OkStatus();
}

absl::Status DubinsCar::Step(const Eigen::VectorXd& action, StepResult* result) {
  if (!active_) {
    return absl::FailedPreconditionError(
        "dubins_car: Step needs Reset (or SetState) first; the episode ended");
  }
  COSAFE_RETURN_IF_ERROR(ValidateAction(action_space_, action));
  action_ = action;
  const double clip = ClipToBox(action_space_, action_);
  const double omega = action_[0];
  const double dt = options_.dt;
  const double v = options_.speed;

  const double theta_next = theta_ + omega * dt;
  double x_next;
  double y_next;
  if (std::abs(omega) > 1e-9) {
    const double r = v / omega;
    x_next = x_ + r * (std::sin(theta_next) - std::sin(theta_));
    y_next = y_ - r * (std::cos(theta_next) - std::cos(theta_));
  } else {
    x_next = x_ + v * dt * std::cos(theta_);
    y_next = y_ + v * dt * std::sin(theta_);
  }
  x_next = std::clamp(x_next, -options_.max_position, options_.max_position);
  y_next = std::clamp(y_next, -options_.max_position, options_.max_position);

  const double dist_before = std::hypot(x_ - options_.goal_x, y_ - options_.goal_y);
  const double dist_after = std::hypot(x_next - options_.goal_x, y_next - options_.goal_y);
  x_ = x_next;
  y_ = y_next;
  theta_ = WrapAngle(theta_next);
  ++t_;

  StepInfo& info = result->info;
  info.signed_distance = SignedDistance(x_, y_);
  info.unsafe = info.signed_distance <= 0.0;
  info.cost = info.unsafe ? 1.0 : 0.0;
  info.goal_reached = dist_after < options_.goal_radius;
  info.action_clipped = clip > 0.0;
  info.action_clip_amount = clip;

  result->reward = (dist_before - dist_after) + (info.goal_reached ? options_.goal_bonus : 0.0);
  result->terminated = options_.terminate_on_unsafe && info.unsafe;
  result->truncated = t_ >= options_.max_steps;
  if (result->terminated || result->truncated) active_ = false;
  WriteObservation(&result->observation);
  return absl::OkStatus();
}

Eigen::VectorXd DubinsCar::State() const { return Eigen::Vector3d(x_, y_, theta_); }

absl::Status DubinsCar::SetState(const Eigen::VectorXd& state, Eigen::VectorXd* observation) {
  if (state.size() != 3) {
    return absl::InvalidArgumentError(
        absl::StrCat("dubins_car state must have 3 elements (x, y, theta), got ", state.size()));
  }
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("state[0] (x)", state[0], -options_.max_position,
                                              options_.max_position));
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("state[1] (y)", state[1], -options_.max_position,
                                              options_.max_position));
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("state[2] (theta)", state[2]));
  x_ = state[0];
  y_ = state[1];
  theta_ = WrapAngle(state[2]);
  t_ = 0;
  active_ = true;
  WriteObservation(observation);
  return absl::OkStatus();
}

}  // namespace cosafe::sim
