// The 1-D double integrator of thesis §3.6.1.1: a point mass on a line,
// state (x, v), driven by a bounded acceleration. It is the small benchmark
// on which the Q-learning safety filter (ch. 3) is checked against the
// analytic safe set, because its 2-D state can be plotted as in Fig. 3.4.
//
// Dynamics (exact zero-order-hold discretisation, no integration error):
//   x' = x + v dt + a dt^2 / 2,   v' = v + a dt,
// then x' and v' are clipped to the absolute bounds (±4 m, ±5 m/s).
//
// Safety: X_safe = {|x| < 2 m, |v| < 3 m/s}. The signed distance reported in
// StepInfo::signed_distance is the minimum of the per-constraint distances,
// each normalised by its bound so that metres and metres per second can be
// compared:  d(x) = min((2 - |x|) / 2, (3 - |v|) / 3).
// It is 1 at the origin (max_signed_distance(), the denominator of eq. 3.4)
// and <= 0 outside the safe box; d = 0 (the boundary) counts as unsafe, as
// the text after eq. 3.4 says.
//
// Task: reach x = 1.8 m. Reward per step = |x - 1.8| - |x' - 1.8| (progress,
// in metres) plus goal_bonus while |x' - 1.8| < goal_tolerance; goal_reached
// has the same condition. The thesis does not give the task reward beyond
// "reach a goal at 1.8 m": these are our (documented) choices.
//
// Episodes: truncated at T = 200 steps (Gymnasium semantics: truncated is
// true whenever the step count reaches T, also if the same step
// terminates); with terminate_on_unsafe (default, §3.4.1) an episode
// terminates at the step that enters the unsafe set.
//
// Observation: [x, v, t / T]. Eq. 3.3 says the state "is comprised of time t,
// position and velocity": the r_safe penalty depends on t, so the safety
// critic must see it. State()/SetState() use the physical (x, v) only.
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

struct DoubleIntegrator1DOptions {
  double dt = 0.05;               // time step, s; > 0; default 0.05
  int max_steps = 200;            // episode length T, steps; >= 1; default 200
  double safe_position = 2.0;     // safe bound on |x|, m; > 0; default 2
  double safe_velocity = 3.0;     // safe bound on |v|, m/s; > 0; default 3
  double max_position = 4.0;      // absolute bound on |x| (clip), m; >= safe_position; default 4
  double max_velocity = 5.0;      // absolute bound on |v| (clip), m/s; >= safe_velocity; default 5
  double max_acceleration = 2.0;  // action bound on |a|, m/s^2; > 0; default 2
  double goal_position = 1.8;     // task goal, m; inside the safe box; default 1.8
  double goal_tolerance = 0.1;    // goal reached when |x - goal| < this, m; > 0; default 0.1
  double goal_bonus = 0.05;       // reward added per step at the goal, >= 0; default 0.05
  bool terminate_on_unsafe = true;  // end the episode on entering X_unsafe; default true
  bool random_start = true;       // true: start uniform in the safe box; false: fixed start
  double start_position = 0.0;    // fixed start x when !random_start, m; safe; default 0
  double start_velocity = 0.0;    // fixed start v when !random_start, m/s; safe; default 0
};

class DoubleIntegrator1D final : public Env {
 public:
  using Options = DoubleIntegrator1DOptions;

  // Validates `options` (InvalidArgument naming the field).
  static absl::StatusOr<std::unique_ptr<DoubleIntegrator1D>> Create(const Options& options);

  std::string name() const override { return "double_integrator_1d"; }
  const Space& observation_space() const override { return observation_space_; }
  const Space& action_space() const override { return action_space_; }

  absl::Status Reset(uint64_t seed, Eigen::VectorXd* observation) override;
  absl::Status Step(const Eigen::VectorXd& action, StepResult* result) override;
  // (x, v).
  Eigen::VectorXd State() const override;
  // state = (x, v), each finite and within the absolute bounds.
  absl::Status SetState(const Eigen::VectorXd& state, Eigen::VectorXd* observation) override;

  using Env::Reset;

  // The normalised signed distance d(x, v) described above (> 0 safe).
  double SignedDistance(double x, double v) const;
  // max over X_safe of SignedDistance: 1 (at the origin). Eq. 3.4's denominator.
  double max_signed_distance() const { return 1.0; }
  const Options& options() const { return options_; }
  int steps() const { return t_; }

 private:
  explicit DoubleIntegrator1D(const Options& options);
  void WriteObservation(Eigen::VectorXd* observation) const;

  Options options_;
  Space observation_space_;
  Space action_space_;
  core::RandomStream rng_;
  double x_ = 0.0;
  double v_ = 0.0;
  int t_ = 0;
  bool active_ = false;  // an episode is running (Reset/SetState done, not ended)
  Eigen::VectorXd action_;  // clipped-action scratch, size 1
};

}  // namespace cosafe::sim
