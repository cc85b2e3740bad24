// The shape-memory-alloy (SMA) soft limb of thesis §3.7 as a simulated Env.
//
// The thesis trained its DQN safety filter on an "approximated dynamics
// simulator" that it does not describe (§3.7.2). This is a grey-box model
// built from the physics the thesis names (§3.7.1): a silicone limb bent by
// four Flexinol SMA coils at the up, down, left and right positions, heated
// by PWM current, cooled passively, contracting through the martensite ->
// austenite transition near 90 °C, with a two-axis bend sensor in the centre.
//
// Model (coil i in {up, down, left, right}, axis x = left/right, y = down/up):
//
//   thermal   C dT_i/dt = P_max duty_i - k (T_i - T_amb)          [W]
//   activation      f_i = sigma((T_i - T_tr) / w),  sigma(z) = 1/(1+e^-z)
//   mechanics J thx''   = K_act (f_right - f_left) - k_th thx - c thx'   [N m]
//             J thy''   = K_act (f_up    - f_down) - k_th thy - c thy'
//
// The thermal node is the coil plus the silicone around it (time constant
// tau = C/k = 8 s). A coil on at full duty heads for T_amb + P_max/k, far
// above the transition (P_max/k = 350 °C of rise), so it crosses 90 °C in
// under two seconds, while passive cooling relaxes only with tau = 8 s:
// heating is fast and cooling slow, as with real SMA wire (the Flexinol data
// sheet gives ~1 s contraction against several seconds of relaxation for a
// 0.25 mm wire; embedded in silicone the wire cools slower still). The
// sigmoid is a smooth stand-in for the austenite fraction across the
// transition band (T_tr = 90 °C, w = 5 °C: 12 % at 80 °C, 88 % at 100 °C).
// Each coil pulls its side of the limb with torque K_act f_i; the silicone is
// a torsional spring-damper (k_th, c) with the limb's inertia J about the
// base. Only heating is controlled, so antagonistic coils never push.
//
// With the defaults one coil pair held on at full duty bends the limb past
// ||theta|| = 30° in 2.1 s and settles near 54° (38° per axis); after a 3 s
// hold (coils at ~134 °C) the limb needs 6.1 s with all coils off to return
// below 5° (see the tests). Caveat of the linear thermal model: a coil held
// on for the diamond's 12 s segment reaches ~340 °C (equilibrium 375 °C);
// the model is meant for the 0-90-150 °C range that decides the motion.
//
// Actions (option `action_mode`):
//   kDiscrete   Discrete(4), the thesis's four moves (Fig. 3.6), each heating
//               the two coils of one quadrant at `discrete_duty`:
//                 0 = u1 upper right: up + right   1 = u2 upper left: up + left
//                 2 = u3 lower left: down + left   3 = u4 lower right: down + right
//               `include_off_action` adds 4 = all coils off (Discrete(5)).
//   kContinuous Box(4) PWM duties in [0, 1] for [up, down, left, right];
//               out-of-range duties are clipped and reported in info.
//
// Rates: the bend sensor samples at 50 Hz (`sensor_period_s` = 0.02 s); the
// filter decides at 10 Hz (`decision_period_s` = 0.1 s, thesis-decisions.md),
// so one Step is one decision holding its action over 5 sensor samples. The
// physics is integrated with classical RK4, `integration_substeps` steps per
// sensor sample. The observation is the last sensor sample of the decision.
//
// Observation x = [theta_x, theta_y, theta_x', theta_y'] in degrees and
// degrees per second (§3.7.2). State() = [theta_x, theta_y, theta_x',
// theta_y' (deg, deg/s), T_up, T_down, T_left, T_right (°C)]; SetState takes
// the same 8-vector.
//
// Safety: unsafe when ||theta|| >= 30° (`unsafe_angle_deg`);
// signed_distance = 30° - ||theta|| in degrees (> 0 safe). The episode
// terminates on entering the unsafe set when `terminate_on_unsafe`, and is
// truncated after `max_steps` decisions. Task reward per decision:
// -||theta - target_theta|| / unsafe_angle_deg (i.e. / 30°; target 0 by
// default: "stay upright";
// a DQN test uses it to hold a target angle). goal_reached when
// ||theta - target_theta|| <= `goal_tolerance_deg`.
//
// Hardware-like variant (`hardware_like`): every physical parameter, per coil
// and per axis, is scaled by its own factor drawn uniformly from
// [1 - 0.2, 1 + 0.2] with `hardware_seed` (fixed for the life of the env);
// the observed angles carry Gaussian sensor noise (sigma 0.3°), and
// actuation is delayed by one decision period (the coils apply the previous
// decision's command; all off after Reset/SetState). Safety signals and
// reward are computed from the true state. The noise stream of an episode
// derives from its Reset seed, so episodes reproduce bit for bit.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/core/random.h"
#include "libs/sim/env.h"
#include "libs/sim/space.h"

namespace cosafe::sim {

enum class SoftLimbActionMode { kDiscrete, kContinuous };

struct SoftLimbOptions {
  // --- thermal, per coil ---
  double ambient_c = 25.0;            // °C; default 25; ambient air temperature T_amb
  double heat_capacity_j_per_k = 0.08;  // J/K; default 0.08; C, coil + nearby silicone
  double conductance_w_per_k = 0.01;    // W/K; default 0.01; k, passive loss to ambient (tau = C/k = 8 s)
  double max_power_w = 3.5;           // W; default 3.5; P_max, Joule heating at 100 % duty
  double transition_c = 90.0;         // °C; default 90; T_tr, centre of the austenite transition
  double transition_width_c = 5.0;    // °C; default 5; w, width of the activation sigmoid
  // --- mechanics, per axis ---
  double inertia_kg_m2 = 2.0e-4;      // kg m^2; default 2e-4; J, limb inertia about its base
  double stiffness_nm_per_rad = 6.0e-3;  // N m/rad; default 6e-3; k_th, silicone bending stiffness
  double damping_nms_per_rad = 2.0e-3;   // N m s/rad; default 2e-3; c, silicone damping (zeta ~ 0.9)
  double force_gain_nm = 4.0e-3;      // N m; default 4e-3; K_act, coil torque at full activation
  // --- rates and integration ---
  double sensor_period_s = 0.02;      // s; default 0.02 (50 Hz); bend-sensor sample period
  double decision_period_s = 0.1;     // s; default 0.1 (10 Hz); one Step; an integer multiple of sensor_period_s
  int integration_substeps = 2;       // count; default 2; RK4 steps per sensor sample, >= 1
  // --- actions ---
  SoftLimbActionMode action_mode = SoftLimbActionMode::kDiscrete;  // default kDiscrete (thesis)
  double discrete_duty = 1.0;         // duty in (0, 1]; default 1; PWM duty of a discrete move's two coils
  bool include_off_action = false;    // default false; adds discrete action 4 = all coils off
  // --- task and safety ---
  double unsafe_angle_deg = 30.0;     // deg; default 30; X_unsafe = {||theta|| >= this} (§3.7.2)
  bool terminate_on_unsafe = true;    // default true; end the episode on entering X_unsafe
  int max_steps = 300;                // decisions; default 300 (30 s); time limit T, >= 1
  std::array<double, 2> target_theta_deg = {0.0, 0.0};  // deg; default (0, 0); task target angle
  double goal_tolerance_deg = 3.0;    // deg; default 3; goal_reached radius around the target
  // --- start state ---
  double init_theta_deg = 2.0;        // deg; default 2; Reset draws each angle uniformly in +-this
  double init_temperature_spread_c = 1.0;  // °C; default 1; Reset draws each T_i in T_amb +- this
  // --- hardware-like variant ---
  bool hardware_like = false;         // default false; perturbed parameters, noise, delay
  uint64_t hardware_seed = 0;         // default 0; seed of the parameter perturbation
  double parameter_spread = 0.2;      // fraction in [0, 1); default 0.2; +-20 % uniform perturbation
  double sensor_noise_deg = 0.3;      // deg; default 0.3; sigma of the noise on observed angles
  double sensor_noise_rate_deg_s = 0.0;  // deg/s; default 0; sigma of the noise on observed rates
  int actuation_delay_decisions = 1;  // decisions; default 1; actuation delay, 0 or 1
};

// The per-coil and per-axis physical parameters the simulation actually
// uses: the options' values, or their perturbation in the hardware-like
// variant. Coils are indexed kUp, kDown, kLeft, kRight; axes 0 = x, 1 = y.
struct SoftLimbParameters {
  double ambient_c = 0.0;
  std::array<double, 4> heat_capacity{};
  std::array<double, 4> conductance{};
  std::array<double, 4> max_power{};
  std::array<double, 4> transition_c{};
  std::array<double, 4> transition_width_c{};
  std::array<double, 4> force_gain{};
  std::array<double, 2> inertia{};
  std::array<double, 2> stiffness{};
  std::array<double, 2> damping{};

  static SoftLimbParameters Nominal(const SoftLimbOptions& options);
  // Every scalar, in a fixed order (for perturbation checks).
  std::vector<double> Flatten() const;
};

// The nominal diamond sequence of §3.7.2 as per-decision discrete actions:
// u1 3 s, u4 3 s, u3 6 s, u2 12 s, u1 6 s, u3 3 s (33 s in all), using the
// indices above (u1 = 0, ..., u4 = 3). decision_period_s must be > 0.
std::vector<int> DiamondSequence(double decision_period_s);

class SoftLimb final : public Env {
 public:
  static constexpr int kUp = 0;
  static constexpr int kDown = 1;
  static constexpr int kLeft = 2;
  static constexpr int kRight = 3;
  static constexpr int kObsDim = 4;
  static constexpr int kStateDim = 8;
  static constexpr int kOffAction = 4;

  static absl::StatusOr<std::unique_ptr<SoftLimb>> Create(const SoftLimbOptions& options);

  std::string name() const override { return "soft_limb"; }
  const Space& observation_space() const override { return observation_space_; }
  const Space& action_space() const override { return action_space_; }

  absl::Status Reset(uint64_t seed, Eigen::VectorXd* observation) override;
  absl::Status Step(const Eigen::VectorXd& action, StepResult* result) override;
  Eigen::VectorXd State() const override;
  absl::Status SetState(const Eigen::VectorXd& state, Eigen::VectorXd* observation) override;
  using Env::Reset;

  const SoftLimbOptions& options() const { return options_; }
  const SoftLimbParameters& parameters() const { return params_; }
  // Decisions taken in the current episode.
  int steps() const { return steps_; }
  // ||theta|| of the true state, degrees.
  double ThetaNormDeg() const;

 private:
  using State8 = Eigen::Matrix<double, 8, 1>;  // rad, rad/s, °C internally

  SoftLimb(const SoftLimbOptions& options, const SoftLimbParameters& params);
  // Derivative of the internal state under fixed coil duties.
  State8 Derivative(const State8& x, const Eigen::Vector4d& duty) const;
  void Integrate(const Eigen::Vector4d& duty, double dt);
  void WriteObservation(Eigen::VectorXd* observation);

  SoftLimbOptions options_;
  SoftLimbParameters params_;
  Space observation_space_;
  Space action_space_;
  int samples_per_decision_ = 5;

  State8 x_ = State8::Zero();            // [thx, thy, thx', thy' (rad, rad/s), T_up..T_right]
  Eigen::Vector4d pending_duty_ = Eigen::Vector4d::Zero();  // delayed command (hardware-like)
  Eigen::VectorXd action_buffer_;        // clipped copy of a box action
  core::RandomStream noise_;
  int steps_ = 0;
  bool started_ = false;
  bool done_ = false;
};

}  // namespace cosafe::sim
