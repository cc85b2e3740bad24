// The soft limb of thesis §3.7 behind a pseudo-terminal: an emulator of the
// Arduino UNO limb firmware that speaks its serial protocol byte for byte
// (libs/limb_protocol/limb_protocol.h) and applies the firmware's own
// protection (the same C code, libs/limb_protocol/limb_guard.h), with the
// soft-limb simulator (libs/sim/soft_limb.h, hardware-like variant by
// default) as the physical limb. The limb gateway opens the pty slave (or
// the stable symlink `link_path`, like udev's /dev/serial/by-id names) as it
// would open /dev/ttyACM0 on the lab PC and runs end to end unchanged.
//
// Every sensor period (20 ms) a real-time thread, paced by absolute
// steady-clock deadlines (tick k at start + k * period, so no drift; late
// ticks are caught up, more than `max_catch_up_ms` behind are skipped and
// counted) does what the firmware's main loop (clients/limb_firmware/main.c)
// does, at device time t = k * period since power-on:
//   1. reads the bytes the host sent (non-blocking) into a LimbDecoder;
//      HELLO -> LimbGuardAllOff + DEVICE_INFO echoing the nonce, COMMAND ->
//      LimbGuardCommand(t), HEARTBEAT -> a STATUS;
//   2. samples the bend sensor (the SoftLimb observation, quantised like the
//      firmware's driver: 1/32 degree, theta_mdeg = raw * 125 / 4; beyond
//      +-180° BAD_DATA). The first sample is one period after power-on;
//      until then the status is NO_ANSWER;
//   3. LimbGuardTick(t) decides the applied duties (permille); as in the
//      firmware every coil is held off while the sensor status is not OK;
//   4. sends the HEARTBEAT answers, the SENSOR frame, and a STATUS every
//      `status_period_ms` (first at t = status period). STATUS duties are
//      the applied ones; RX_ERROR = a frame was rejected since the last
//      STATUS, SENSOR = the last sample failed, WATCHDOG_RESET = the reset
//      cause was the watchdog, rx_rejected = the decoder's count;
//   5. steps the SoftLimb one sensor period with duty = permille / 1000
//      (one Step = one sensor period: decision_period_s = sensor_period_s).
// The firmware loops at ~1 kHz; here commands take effect on the 20 ms
// grid (at the next tick) and the command timeout is counted from that tick.
//
// The host side is detected as a real USB-serial link behaves: while no
// process has the slave open the master polls POLLHUP (reads give EIO); the
// device keeps running (guard, physics, clock) but its output is discarded,
// as a CDC-ACM port drops data while the port is closed, so a gateway that
// opens the port never reads stale frames. The emulator keeps no slave fd
// of its own for that reason: an open slave with no reader would buffer
// seconds of old SENSOR frames.
//
// Unplug() is the USB cable pulled: the master closes (the gateway's reads
// return EOF with POLLHUP, its writes EIO), the link disappears and the
// board loses power (coils off; the physics keeps running: the limb cools
// and relaxes). Replug() opens a new pty, re-points the link atomically and
// powers the board up: power-on state (all coils off, guard reset, device
// clock and sequence numbers from 0, reset cause POWER_ON in DEVICE_INFO).
//
// Not emulated: the UNO's auto-reset when the host asserts DTR on open (a
// pty has no modem lines; ResetDevice() does it explicitly) and the serial
// baud rate (bytes arrive as fast as the pty carries them).
#pragma once

#include <array>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "clients/limb_emulator/unique_fd.h"
#include "libs/core/random.h"
#include "libs/limb_protocol/limb_guard.h"
#include "libs/limb_protocol/limb_protocol.h"
#include "libs/sim/soft_limb.h"

namespace cosafe::limb {

// The firmware's guard defaults (limb_guard.h): 200 ms command timeout, 900
// permille duty cap, 15 s maximum continuous on-time, 5 s cool-down.
LimbGuardConfig DefaultGuardConfig();

struct LimbEmulatorOptions {
  // Path; default "" (none). A symlink to the pty slave, replaced atomically
  // (symlink + rename) on Replug and removed on Unplug/Stop. Its directory
  // must exist; an existing non-symlink file there is refused.
  std::string link_path;
  // ms, 1..1000; default 20 (50 Hz). SENSOR period = one tick = one SoftLimb Step.
  uint16_t sensor_period_ms = 20;
  // ms, a positive multiple of sensor_period_ms; default 100 (10 Hz).
  uint16_t status_period_ms = 100;
  // The firmware protection (limb_guard.h); default DefaultGuardConfig().
  // max_on_time_ms must be a multiple of 100 (DEVICE_INFO reports 100 ms units).
  LimbGuardConfig guard = DefaultGuardConfig();
  // {major, minor, patch}; default 1.0.0; reported in DEVICE_INFO.
  std::array<uint8_t, 3> firmware_version = {1, 0, 0};
  // Default 1; reported in DEVICE_INFO.
  uint32_t device_id = 1;
  // Default true: the simulator's hardware-like variant (perturbed
  // parameters, 0.3° sensor noise, one-period actuation delay).
  bool hardware_like = true;
  // Default 0; seed of the hardware-like parameter perturbation.
  uint64_t hardware_seed = 0;
  // The limb's physical parameters (SoftLimbOptions defaults). The emulator
  // overrides its rates and episode fields: action_mode kContinuous,
  // sensor_period_s = decision_period_s = sensor_period_ms / 1000,
  // terminate_on_unsafe false, max_steps INT_MAX, hardware_like and
  // hardware_seed from the two fields above.
  sim::SoftLimbOptions physics = {};
  // Default 1; SoftLimb::Reset seed: the start state (unless initial_state
  // is given) and the sensor-noise stream.
  uint64_t reset_seed = 1;
  // Empty (default) or 8 values [theta_x, theta_y (deg), rates (deg/s),
  // T_up, T_down, T_left, T_right (°C)]: the limb's state at Create.
  std::vector<double> initial_state;
  // --- fault injection (tests) ---
  // LimbSensorStatus, 0..2; default 0 (ok). Non-zero: the bend sensor does
  // not answer (1) or answers out of range (2): SENSOR frames carry the
  // status and zero angles, STATUS the LIMB_DEV_FAULT_SENSOR bit, and the
  // firmware holds every coil off.
  uint8_t sensor_fault = LIMB_SENSOR_OK;
  // Probability in [0, 1] per byte; default 0. Each byte the host sends has
  // one random bit flipped with this probability before the decoder sees it.
  double rx_noise_probability = 0.0;
  // Probability in [0, 1] per byte; default 0. The same on bytes to the host.
  double tx_noise_probability = 0.0;
  // Default 1; seed of the line noise (one stream per direction: the same
  // bytes sent get the same flips).
  uint64_t noise_seed = 1;
  // Bytes, >= kLimbMaxFrame; default 4096. Output waiting for a slow reader
  // before whole frames are dropped (counted), like a UART's TX buffer.
  uint32_t tx_buffer_bytes = 4096;
  // ms, >= sensor_period_ms; default 1000. Lateness the thread catches up
  // tick by tick; beyond it the missed ticks are skipped (device clock jumps,
  // the physics loses that time) and counted.
  uint32_t max_catch_up_ms = 1000;
};

// InvalidArgument naming the first offending field.
absl::Status ValidateLimbEmulatorOptions(const LimbEmulatorOptions& options);

// Totals since Create (over every power-on).
struct LimbEmulatorCounters {
  // Decoder of the host's bytes (LimbDecoder counters).
  uint64_t frames_ok = 0;
  uint64_t frames_rejected = 0;
  uint64_t cobs_errors = 0, length_errors = 0, crc_errors = 0, version_errors = 0,
           type_errors = 0, range_errors = 0, overflows = 0;
  // Valid messages by type; unexpected = a device-to-host type sent by the host.
  uint64_t hellos = 0, commands = 0, heartbeats = 0, unexpected_messages = 0;
  // Frames the device produced; tx_dropped = not delivered (no host or the
  // TX buffer full).
  uint64_t sensor_frames = 0, status_frames = 0, device_info_frames = 0, tx_dropped = 0;
  uint64_t rx_bytes = 0, tx_bytes = 0;
  uint64_t rx_noise_flips = 0, tx_noise_flips = 0;
  // Ticks run (incl. caught-up ones), of which late (run after their
  // deadline's next period began), and skipped.
  uint64_t ticks = 0, late_ticks = 0, skipped_ticks = 0;
  uint64_t power_ons = 0;  // Create, each Replug and ResetDevice
};

// What one tick did (the tick observer's argument).
struct LimbEmulatorTick {
  std::chrono::steady_clock::time_point time;  // when the tick ran
  bool plugged = false;
  uint32_t device_time_ms = 0;                 // device clock (0 while unplugged)
  std::array<double, 2> theta_deg{};           // true [theta_x, theta_y] after the tick's Step, deg
  std::array<uint16_t, kLimbNumCoils> applied{};  // permille, [up, down, left, right]
};

// A consistent copy of the emulator's state (one lock).
struct LimbEmulatorSnapshot {
  bool plugged = false;
  bool host_connected = false;  // a process has the pty slave open
  std::string pty_path;         // "" while unplugged
  uint32_t device_time_ms = 0;
  uint8_t reset_cause = LIMB_RESET_POWER_ON;
  std::array<uint16_t, kLimbNumCoils> applied{};  // permille, guard output
  std::array<double, sim::SoftLimb::kStateDim> true_state{};  // SoftLimb::State()
  double theta_norm_deg = 0.0;  // ||theta|| of the true state
  // Last valid COMMAND (steady time of its tick, device ms) and the last
  // on -> all-off transition of the applied duties (guard or power loss).
  std::optional<std::chrono::steady_clock::time_point> last_command_time;
  uint32_t last_command_device_ms = 0;
  std::optional<std::chrono::steady_clock::time_point> last_all_off_time;
  uint32_t last_all_off_device_ms = 0;
  LimbEmulatorCounters counters;
};

class LimbEmulator {
 public:
  using Clock = std::chrono::steady_clock;
  using TickObserver = std::function<void(const LimbEmulatorTick&)>;

  // Validates `options`, builds the limb, opens the pty (raw mode) and the
  // link, powers the device on. The thread starts with Start().
  static absl::StatusOr<std::unique_ptr<LimbEmulator>> Create(const LimbEmulatorOptions& options);
  ~LimbEmulator();
  LimbEmulator(const LimbEmulator&) = delete;
  LimbEmulator& operator=(const LimbEmulator&) = delete;

  // Called by the thread after every tick, without the emulator's lock (it
  // may call the accessors); keep it short. Set before Start().
  void SetTickObserver(TickObserver observer);
  // Starts the real-time thread (first tick now). FailedPrecondition when
  // already started or stopped.
  absl::Status Start();
  // Joins the thread, closes the pty, removes the link. Idempotent.
  void Stop();

  // USB cable pulled / plugged back (see above). FailedPrecondition when
  // already unplugged / plugged or stopped.
  absl::Status Unplug();
  absl::Status Replug();
  // The board resets with `cause` (LimbResetCause) while the link stays:
  // power-on state, DEVICE_INFO then reports the cause (a watchdog reset
  // also sets LIMB_DEV_FAULT_WATCHDOG_RESET in STATUS).
  absl::Status ResetDevice(uint8_t cause);
  // Fault injection at run time: the sensor status (LimbSensorStatus).
  absl::Status SetSensorFault(uint8_t sensor_status);

  const LimbEmulatorOptions& options() const { return options_; }
  LimbEmulatorSnapshot Snapshot() const;
  std::string pty_path() const;
  std::array<uint16_t, kLimbNumCoils> AppliedDuties() const;
  double ThetaNormDeg() const;
  LimbEmulatorCounters counters() const;

 private:
  explicit LimbEmulator(const LimbEmulatorOptions& options);
  absl::Status OpenPortLocked();
  void ClosePortLocked();
  void PowerOnLocked(uint8_t cause);
  void Run();
  void TickLocked(Clock::time_point now);
  bool PollHostLocked();
  void ReadHostLocked(uint32_t device_ms);
  void HandleMessageLocked(const LimbMessage& message, uint32_t device_ms);
  void SendLocked(LimbMessage* message);
  void SendStatusLocked(uint32_t device_ms);
  void FlushTxLocked();
  void BendSensorSampleLocked(uint32_t device_ms, LimbSensorMsg* out) const;
  void StepLimbLocked(const std::array<uint16_t, kLimbNumCoils>& duties);
  void NoteAppliedLocked(const std::array<uint16_t, kLimbNumCoils>& duties, Clock::time_point now,
                         uint32_t device_ms);
  void AccumulateDecoderLocked();

  const LimbEmulatorOptions options_;
  const Clock::duration period_;
  const uint32_t status_every_ticks_;

  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::thread thread_;
  bool started_ = false;
  bool stop_ = false;
  bool stopped_ = false;
  TickObserver observer_;

  // The port (valid while plugged).
  bool plugged_ = false;
  UniqueFd master_;
  std::string pty_path_;
  bool host_connected_ = false;
  std::string tx_pending_;

  // The device (reset at power-on).
  LimbGuard guard_{};
  LimbDecoder decoder_{};
  uint16_t tx_seq_ = 0;
  uint8_t reset_cause_ = LIMB_RESET_POWER_ON;
  uint8_t sensor_fault_ = LIMB_SENSOR_OK;          // injected
  uint8_t sensor_status_ = LIMB_SENSOR_NO_ANSWER;  // of the last sample
  uint32_t rejected_at_last_status_ = 0;
  int pending_status_replies_ = 0;
  uint64_t power_on_tick_ = 0;

  // The limb and the clock.
  std::unique_ptr<sim::SoftLimb> limb_;
  Eigen::VectorXd observation_;
  Eigen::VectorXd action_;
  sim::StepResult step_;
  uint64_t tick_index_ = 0;
  Clock::time_point next_deadline_;
  std::array<uint16_t, kLimbNumCoils> applied_{};
  core::RandomStream rx_noise_;  // line noise, one stream per direction so that
  core::RandomStream tx_noise_;  // each depends only on that direction's bytes

  LimbEmulatorSnapshot record_;  // command/all-off times
  LimbEmulatorCounters counters_;
  LimbEmulatorCounters decoder_base_;  // decoder totals of earlier power-ons
};

}  // namespace cosafe::limb
