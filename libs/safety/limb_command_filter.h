// The limb gateway's decisions (services/limb_gateway), as pure library
// code tested without a serial port: the rate estimate of the bend angles
// and the filtering of one command through eq. 3.5.
//
// Rate estimate. The firmware sends angles only (the Bend Labs sensor
// measures angles); the safety critic's observation is
// x = [theta_x, theta_y, theta_x', theta_y'] in degrees and degrees per
// second (thesis §3.7.2). The rates are the least-squares slope of the last
// `window` samples against the device's own timestamps: with sensor noise
// sigma and period dt the slope's noise is sigma * sqrt(12 / (N (N^2 - 1)))
// / dt (4.7 deg/s for N = 5, sigma = 0.3 deg, dt = 20 ms) against 21 deg/s
// for a plain difference.
//
// Command filter (eq. 3.5, QSafetyFilter on the DQN Q_safe):
// - a discrete move u (0..3, the thesis's u1..u4; 4 = all off when the model
//   has the off action) passes when Q_safe(x, u) > eps2, else
//   argmax_u Q_safe(x, u) replaces it;
// - raw duties are judged as the quadrant move whose two coils carry the
//   largest commanded duty (the move they push the limb towards): when
//   that move passes, the duties apply (capped); else the critic's move
//   replaces them;
// - all coils off is the safe state itself and always passes, unfiltered;
// - without a critic nothing but all-off passes (FILTER_UNAVAILABLE).
// A move's duties are the model's discrete duty on its two coils, capped by
// the gateway's max_duty (the second line behind the firmware's own cap).
#pragma once

#include <array>
#include <cstdint>
#include <optional>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "libs/safety/q_filter.h"

namespace cosafe::safety {

// Coil order [up, down, left, right] (sim::SoftLimb::kUp ...).
using CoilDuty = std::array<double, 4>;

// The duties of discrete move `move` (0..3 quadrants, 4 = off) at `duty`.
CoilDuty MoveDuties(int move, double duty);
// The quadrant move (0..3) the duties push towards; -1 when all are zero.
int QuadrantOf(const CoilDuty& duties);

class ThetaRateEstimator {
 public:
  // window: samples in the fit, 2..16.
  explicit ThetaRateEstimator(int window = 5);
  // Adds a sample (device time, ms; angles, deg) and returns the rates, deg/s
  // (0 until two samples; a device clock that went backwards restarts the fit).
  std::array<double, 2> Add(double time_ms, double theta_x_deg, double theta_y_deg);
  void Reset() { count_ = 0; }

 private:
  int window_;
  int count_ = 0;
  int head_ = 0;
  std::array<double, 16> t_{};
  std::array<double, 16> x_{};
  std::array<double, 16> y_{};
};

struct LimbFilterOptions {
  double discrete_duty = 1.0;      // duty of a move's two coils, (0, 1]; default 1 (the simulator's)
  double max_duty = 0.9;           // gateway cap on any duty, (0, 1]; default 0.9 (the firmware's)
  bool include_off_action = false; // the critic's model has move 4 = all off; default false
  double eps2 = 0.0;               // eq. 3.5 threshold, finite; default 0
};

absl::Status ValidateLimbFilterOptions(const LimbFilterOptions& options);

// One command as the filter sees it: a move, or raw duties (move = -1).
struct LimbNominal {
  int move = -1;
  CoilDuty duty{};
};

struct LimbDecision {
  CoilDuty applied{};        // duties to send, each in [0, max_duty]
  int nominal_move = -1;     // the move judged (-1: all off, nothing judged)
  int applied_move = -1;     // the move applied; -1 when raw duties or all off were applied
  bool filtered = false;     // the critic decided
  bool intervened = false;   // eq. 3.5 replaced the command
  bool no_critic = false;    // refused for want of a critic (coils off)
  double q = 0.0;            // Q_safe(x, nominal move); 0 when not filtered
  double v = 0.0;            // V_safe(x); 0 when not filtered
};

class LimbCommandFilter {
 public:
  // `critic` (borrowed, may be null = no critic) must outlive the filter.
  LimbCommandFilter(SafetyCritic* critic, const LimbFilterOptions& options);

  // x: [theta_x, theta_y, theta_x', theta_y'] (deg, deg/s). `bypass` plays
  // the command unfiltered (the gateway allows it only for unfiltered
  // sequences on emulators). Never allocates.
  LimbDecision Decide(const Eigen::Vector4d& x, const LimbNominal& nominal, bool bypass);

  void set_critic(SafetyCritic* critic) { critic_ = critic; }
  void set_eps2(double eps2) { options_.eps2 = eps2; }
  void set_max_duty(double max_duty) { options_.max_duty = max_duty; }
  const LimbFilterOptions& options() const { return options_; }
  bool has_critic() const { return critic_ != nullptr; }

 private:
  CoilDuty Capped(const CoilDuty& duty) const;
  SafetyCritic* critic_;
  LimbFilterOptions options_;
  Eigen::VectorXd x_;
  Eigen::VectorXd u_;
  Eigen::VectorXd u_safe_;
};

}  // namespace cosafe::safety
