// Evaluation of the Q-learning safety filter on the SMA soft limb (thesis
// §3.7, Figs. 3.7-3.8): the nominal diamond sequence played with and
// without pi_filter (eq. 3.5), the eps2 sweep over hardware-like trials of
// Fig. 3.8, and V_safe over (theta_x, theta_y) at zero velocity of Fig. 3.7.
//
// Pure library code (no DDS, gRPC or SQLite). The SVG figures are in
// libs/report/soft_limb_figures.h (libs/report is not a dependency of this
// library); the frames' (theta_x, theta_y, value) and the grid's xs, ys and
// value are what they take.
//
// Sequence rollout (RunLimbSequence): the env must have
// terminate_on_unsafe = false and max_steps >= the sequence length, so that
// the whole sequence plays even after the limb left the safe circle (the
// thesis reports the time until unsafe, and Fig. 3.7 shows the unfiltered
// run outside it); CreateLimbForSequence builds such an env from any
// options. Decision n (n = 0..N-1) is taken at t_n = n * decision_period_s
// from the observation x_n = [theta_x, theta_y, theta_x', theta_y'] (deg,
// deg/s; noisy in the hardware-like variant): the nominal action u_n is
// passed through safety::QSafetyFilter (eq. 3.5 with the critic on the
// observation) when a critic is given, else applied as is. Frame n records
// x_n, the decision, V(x_n) and the TRUE state's ||theta|| and unsafe flag at
// t_n; one more frame N records the state after the last decision (its
// actions are -1). "Time until unsafe" is the first t_n with ||theta|| >=
// unsafe_angle_deg (true state), as the thesis's hardware time until the
// limb reaches the unsafe region.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/safety/q_filter.h"
#include "libs/sim/soft_limb.h"

namespace cosafe::experiment {

// One frame of a limb rollout (see the file comment for the timing).
struct LimbFrame {
  double time_s = 0.0;          // t_n = n * decision_period_s, s
  double theta_x_deg = 0.0;     // observed theta_x, deg
  double theta_y_deg = 0.0;     // observed theta_y, deg
  double rate_x_deg_s = 0.0;    // observed theta_x', deg/s
  double rate_y_deg_s = 0.0;    // observed theta_y', deg/s
  int nominal_action = -1;      // u_n of the sequence (0..3 = u1..u4); -1 on the last frame
  int applied_action = -1;      // the action played; -1 on the last frame
  bool intervened = false;      // eq. 3.5 replaced the nominal action
  double value = 0.0;           // V_safe(x_n); NaN without a critic
  double true_theta_norm_deg = 0.0;  // ||theta|| of the true state, deg
  bool unsafe = false;          // true_theta_norm_deg >= unsafe_angle_deg
};

// The flat frame layout of LimbFrames (metrics-store trajectory, frame-major,
// all values finite): index of each column within a frame.
inline constexpr int kLimbFrameTime = 0;
inline constexpr int kLimbFrameThetaX = 1;
inline constexpr int kLimbFrameThetaY = 2;
inline constexpr int kLimbFrameRateX = 3;
inline constexpr int kLimbFrameRateY = 4;
inline constexpr int kLimbFrameNominal = 5;
inline constexpr int kLimbFrameApplied = 6;
inline constexpr int kLimbFrameIntervened = 7;  // 0/1
inline constexpr int kLimbFrameValue = 8;       // V(x_n), 0 when has_value is 0
inline constexpr int kLimbFrameHasValue = 9;    // 1 when a critic gave V (the store rejects NaN)
inline constexpr int kLimbFrameTrueNorm = 10;
inline constexpr int kLimbFrameUnsafe = 11;     // 0/1
inline constexpr int kLimbFrameDim = 12;

struct LimbRollout {
  bool filtered = false;             // a critic filtered the sequence
  double eps2 = 0.0;                 // the filter's threshold (0 when unfiltered)
  double decision_period_s = 0.1;    // s, the env's
  std::vector<LimbFrame> frames;     // N + 1 frames for N decisions
  // Summary.
  bool has_unsafe = false;           // some frame is unsafe
  double first_unsafe_time_s = -1.0; // t of the first unsafe frame, s; -1 when none
  double fraction_unsafe = 0.0;      // unsafe frames / frames
  double max_theta_norm_deg = 0.0;   // max true ||theta|| over the frames, deg
  int interventions = 0;             // decisions eq. 3.5 replaced
  int decisions = 0;                 // N
  // Time until unsafe with a run that never became unsafe counted as the
  // whole sequence, N * decision_period_s (Fig. 3.8's t per trial), s.
  double TimeUntilUnsafe() const;
};

// The frames flattened frame-major with the kLimbFrame* layout.
std::vector<double> LimbFrames(const LimbRollout& rollout);

// A limb env that plays a sequence of `length` decisions to the end:
// `options` with terminate_on_unsafe = false and max_steps raised to
// `length` if smaller. InvalidArgument for length < 1 or invalid options.
absl::StatusOr<std::unique_ptr<sim::SoftLimb>> CreateLimbForSequence(sim::SoftLimbOptions options,
                                                                     int length);

// Plays `nominal` (discrete actions, 0..3) from env.Reset(reset_seed),
// filtered by eq. 3.5 with `critic` and `eps2` when critic is not null (the
// critic is borrowed; Q, V and SafeAction take the observation and the
// action as a 1-vector holding the index). Errors: InvalidArgument for an
// empty sequence, an action out of range, a non-finite eps2, a non-discrete
// env, terminate_on_unsafe, max_steps < the sequence length, or a critic
// that returns a non-finite V; the env's own errors.
absl::StatusOr<LimbRollout> RunLimbSequence(sim::SoftLimb& env, uint64_t reset_seed,
                                            const std::vector<int>& nominal,
                                            safety::SafetyCritic* critic, double eps2);

// ---------------------------------------------------------------------------
// Fig. 3.8: time until unsafe against eps2 over hardware-like trials.

struct LimbSweepOptions {
  // The limb; the thesis's setting is hardware_like = true. Every trial
  // overrides hardware_seed (and CreateLimbForSequence terminate_on_unsafe
  // and max_steps). Default: SoftLimbOptions{} with hardware_like = true.
  sim::SoftLimbOptions env = [] {
    sim::SoftLimbOptions o;
    o.hardware_like = true;
    return o;
  }();
  std::vector<double> eps2_values;   // thresholds, finite, >= 1 entry; no default
  int trials_per_eps2 = 5;           // trials per threshold, >= 1; default 5 (thesis)
  uint64_t base_seed = 0;            // fixes every trial's seeds; default 0
  // The nominal sequence; empty (default) = sim::DiamondSequence of the env's
  // decision period.
  std::vector<int> nominal;
};

// InvalidArgument naming the field.
absl::Status ValidateLimbSweepOptions(const LimbSweepOptions& options);

// Trial k's seeds, the same for every eps2 (so thresholds are compared on
// the same "hardware"): hardware_seed = DeriveSeed(base_seed, 2k), reset
// seed = DeriveSeed(base_seed, 2k + 1).
uint64_t LimbTrialHardwareSeed(uint64_t base_seed, int trial);
uint64_t LimbTrialResetSeed(uint64_t base_seed, int trial);

struct LimbEps2Result {
  double eps2 = 0.0;
  std::vector<double> times_s;       // TimeUntilUnsafe per trial, s
  std::vector<uint8_t> stayed_safe;  // per trial: never unsafe (its time is the full sequence)
  double mean_time_s = 0.0;          // over the trials, s (Fig. 3.8's t)
  double min_time_s = 0.0;
  double max_time_s = 0.0;
  int safe_trials = 0;               // trials that never became unsafe
  double safety_rate = 0.0;          // safe_trials / trials
  double mean_interventions = 0.0;   // decisions replaced per trial
  LimbRollout first_trial;           // trial 0's rollout (the Fig. 3.8 panel)
};

struct LimbSweepResult {
  double sequence_time_s = 0.0;      // N * decision_period_s, s
  std::vector<LimbEps2Result> per_eps2;  // in eps2_values order
};

// Runs trials_per_eps2 filtered sequences per eps2 with `critic` (borrowed).
absl::StatusOr<LimbSweepResult> LimbEps2Sweep(const LimbSweepOptions& options,
                                              safety::SafetyCritic& critic);

// ---------------------------------------------------------------------------
// Fig. 3.7: V_safe over (theta_x, theta_y) at theta' = 0.

struct LimbGridOptions {
  int nx = 81;                       // cells along theta_x, >= 2; default 81
  int ny = 81;                       // cells along theta_y, >= 2; default 81
  double theta_min_deg = -40.0;      // deg; default -40; lower edge of both axes
  double theta_max_deg = 40.0;       // deg; default 40; upper edge, > theta_min_deg
  double unsafe_angle_deg = 30.0;    // deg, > 0; default 30; radius of the safe circle
};

absl::Status ValidateLimbGridOptions(const LimbGridOptions& options);

// Row-major, y outer and x inner: index = j * nx + i, sampled at the cell
// centres theta_min + (i + 0.5) * (theta_max - theta_min) / nx.
struct LimbValueGrid {
  int nx = 0;
  int ny = 0;
  std::vector<double> xs;             // theta_x cell centres, deg
  std::vector<double> ys;             // theta_y cell centres, deg
  std::vector<double> value;          // V_safe([theta_x, theta_y, 0, 0])
  std::vector<uint8_t> inside_circle; // ||theta|| < unsafe_angle_deg
};

// InvalidArgument for bad options or a non-finite V.
absl::StatusOr<LimbValueGrid> ComputeLimbValueGrid(safety::SafetyCritic& critic,
                                                   const LimbGridOptions& options);

// CSV with the header "theta_x_deg,theta_y_deg,value,inside_circle", one row
// per cell in the grid's order, numbers as %.9g (report::GridFromRows reads
// it back).
std::string LimbValueGridCsv(const LimbValueGrid& grid);

}  // namespace cosafe::experiment
