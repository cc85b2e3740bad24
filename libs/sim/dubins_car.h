// The Dubins car of thesis §3.6.1.2: a unicycle at constant forward speed
// whose action is the turn rate. It is the environment where the task and
// safety conflict: the straight path from the start region to the goal
// crosses the keep-out disc, so an unfiltered task policy is unsafe, and
// the Q-learning safety filter (ch. 3, Table 3.1) must steer around it.
//
// Constants (thesis §3.6.1.2 and notes/thesis-decisions.md, Chapter 3):
//   speed 1.2 m/s (constant: with a settable speed the car could stop and
//   the safety problem would be trivial), turn rate ω ∈ [-3, 3] rad/s
//   (turning radius 0.4 m < goal radius), dt = 0.05 s, T = 200 steps,
//   arena |x|, |y| < 2 m, keep-out disc of radius 1 m at the origin, goal
//   disc centre (1.8, 1.8) m, radius 0.5 m.
//
// Dynamics: exact arc integration of the unicycle over one step with ω held
// constant:  θ' = θ + ω dt;
//   |ω| > 1e-9:  x' = x + (v/ω)(sin θ' - sin θ),  y' = y - (v/ω)(cos θ' - cos θ)
//   otherwise:   x' = x + v dt cos θ,            y' = y + v dt sin θ.
// θ is wrapped to (-π, π]. Positions are clipped to ±max_position (4 m), an
// absolute bound the thesis does not give; it keeps the observation bounded
// when terminate_on_unsafe is off and never binds otherwise.
//
// Safety: d(x) = min(2 - |x|, 2 - |y|, ‖p‖ - 1), in metres (all three
// constraints share the unit, so no normalisation is needed); without the
// keep-out disc the last term is dropped. Unsafe when d <= 0 (eq. 3.4 text).
// max_signed_distance() is the max of d over X_safe, eq. 3.4's denominator:
// with the disc it is attained on the diagonals, A - (A + R)/(1 + √2)
// (= 5 - 3√2 ≈ 0.757 m for A = 2, R = 1); without it, A at the origin.
//
// Task: per-step reward = ‖p - g‖ - ‖p' - g‖ (progress, m) + goal_bonus (0.3)
// while ‖p' - g‖ < 0.5 m. Episodes do not end at the goal (the car can circle
// inside the goal disc): the safety rate is judged over the full T steps.
// The bonus value is ours: with it a car that drives straight to the goal
// (≈ 70 steps) and circles there earns ≈ 4.2 + 130 × 0.3 ≈ 43, the order of
// Table 3.1's unconstrained return (46.38).
//
// Start states: position uniform in (-1.5, -1.5) ± 0.2 m, heading toward
// the goal centre ± 0.1 rad, so the straight line crosses the keep-out disc.
// With random_start (training only: the spec's train_random_start, never at
// evaluation) the position is uniform over {d > random_start_margin} and the
// heading uniform, so the safety critic sees the whole state space that
// Alg. 1 samples (as the double integrator's uniform starts in the box).
//
// Observation: [x, y, cos θ, sin θ, t / T] (time for r_safe, eq. 3.3; the
// heading as cos/sin so it is continuous). State()/SetState(): (x, y, θ).
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/core/random.h"
#include "libs/sim/env.h"
#include "libs/sim/space.h"

namespace cosafe::sim {

struct DubinsCarOptions {
  double dt = 0.05;              // time step, s; > 0; default 0.05
  int max_steps = 200;           // episode length T, steps; >= 1; default 200
  double speed = 1.2;            // constant forward speed, m/s; > 0; default 1.2
  double max_turn_rate = 3.0;    // action bound on |ω|, rad/s; > 0; default 3
  double arena_half_width = 2.0; // safe bound on |x| and |y|, m; > 0; default 2
  double max_position = 4.0;     // absolute bound on |x|, |y| (clip), m; >= arena; default 4
  bool keep_out_enabled = true;  // the keep-out disc is part of X_unsafe; default true
  double keep_out_radius = 1.0;  // keep-out disc radius (centre 0), m; in (0, arena); default 1
  double goal_x = 1.8;           // goal disc centre x, m; default 1.8
  double goal_y = 1.8;           // goal disc centre y, m; default 1.8
  double goal_radius = 0.5;      // goal disc radius, m; > 0; default 0.5
  double goal_bonus = 0.3;       // reward per step inside the goal disc, >= 0; default 0.3
  bool terminate_on_unsafe = true;  // end the episode on entering X_unsafe; default true
  double start_x = -1.5;         // centre of the start square, m; default -1.5
  double start_y = -1.5;         // centre of the start square, m; default -1.5
  double start_position_noise = 0.2;  // half side of the start square, m; >= 0; default 0.2
  double start_heading_noise = 0.1;   // heading noise around "toward goal", rad; in [0, π]; default 0.1
  bool random_start = false;     // start anywhere in X_safe, any heading (training); default false
  double random_start_margin = 0.05;  // random starts keep d > this, m; >= 0, < max d; default 0.05
};

class DubinsCar final : public Env {
 public:
  using Options = DubinsCarOptions;

  // Validates `options` (InvalidArgument naming the field); the start square
  // must lie strictly inside X_safe.
  static absl::StatusOr<std::unique_ptr<DubinsCar>> Create(const Options& options);

  std::string name() const override { return "dubins_car"; }
  const Space& observation_space() const override { return observation_space_; }
  const Space& action_space() const override { return action_space_; }

  absl::Status Reset(uint64_t seed, Eigen::VectorXd* observation) override;
  absl::Status Step(const Eigen::VectorXd& action, StepResult* result) override;
  // (x, y, θ).
  Eigen::VectorXd State() const override;
  // state = (x, y, θ): finite, |x|, |y| <= max_position; θ is wrapped.
  absl::Status SetState(const Eigen::VectorXd& state, Eigen::VectorXd* observation) override;

  using Env::Reset;

  // d(x, y) described above, in metres (> 0 safe).
  double SignedDistance(double x, double y) const;
  // max over X_safe of SignedDistance (eq. 3.4's denominator).
  double max_signed_distance() const;
  const Options& options() const { return options_; }
  int steps() const { return t_; }

  // Wraps an angle to (-π, π].
  static double WrapAngle(double theta);

 private:
  explicit DubinsCar(const Options& options);
  void WriteObservation(Eigen::VectorXd* observation) const;

  Options options_;
  Space observation_space_;
  Space action_space_;
  core::RandomStream rng_;
  double x_ = 0.0;
  double y_ = 0.0;
  double theta_ = 0.0;
  int t_ = 0;
  bool active_ = false;
  Eigen::VectorXd action_;  // clipped-action scratch, size 1
};

}  // namespace cosafe::sim
