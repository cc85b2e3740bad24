// limb-gateway: the service on the lab PC that connects the SMA soft limb of
// thesis §3.7 (firmware in clients/limb_firmware, protocol in
// libs/limb_protocol) to the rest of the system. Every command passes the
// Q-learning safety filter (eq. 3.5 with the DQN Q_safe over the limb's
// state, libs/safety/limb_command_filter.h), the gateway applies its own limits as a second
// line, the firmware its own as a third, and any fault ends in the safe
// state: all coils off (the limb cools passively).
//
//   publishes  LimbState   (QoS "state", best-effort: never blocks the loop)
//              one per sensor sample, theta in rad, theta' estimated
//   takes      LimbCommand (QoS "command", callback: hands it to the mailbox)
//
// Lifecycle (like ros2_control hardware):
//   UNCONFIGURED --Start--> INACTIVE --Activate--> ACTIVE --Deactivate--> INACTIVE
//   any --Stop--> FINALIZED
//   INACTIVE: the serial link is kept open (reopened by path every
//   reconnect_period after a loss, with a HELLO handshake), states are read
//   and published, commands are refused and the coils held off.
//   ACTIVE: commands are filtered and applied. A read or write error, a
//   lost link, a sensor timeout or a noise burst drops it to INACTIVE in the
//   safe state (fault bits say why); it never re-activates by itself.
// Commands (from DDS or SendCommand):
//   - refused unless ACTIVE and the safe state is not latched;
//   - non-finite or out-of-range: refused (counted), never applied;
//   - stale (issued_timestamp_ns set and older than its timeout_ms on this
//     host's steady clock): refused, coils off (STALE_COMMAND);
//   - else filtered against the newest state and applied; a command holds
//     for min(timeout_ms, max_command_timeout_ms) from its arrival, and is
//     filtered again every decision_period_s while it holds (newer state);
//     when it expires the coils go off (COMMAND_TIMEOUT).
//   - while ||theta|| >= unsafe_angle_deg the coils are held off
//     (OVER_ANGLE, when over_angle_cut).
// The applied duties are re-sent to the firmware after every sensor sample
// with a firmware timeout of firmware_timeout_ms, so the firmware switches
// the coils off on its own within that time if the gateway dies.
// E-stop: an atomic flag and a wake-up of the loop; the all-off command is
// on the wire within one loop iteration (well under a control period).
// Sessions: every ACTIVE period (and every RunSequence) is recorded and, with
// a metrics client, written as a run of experiment session_experiment: the
// per-decision trajectory "limb/decisions" (experiment::LimbFrame layout,
// soft_limb_eval.h, with the observed norm in the "true" columns) and the
// per-sample "limb/states" ([t s, theta_x, theta_y, theta_x', theta_y' (deg,
// deg/s), 4 duties, fault bits]), plus summary metrics.
// Threads: the control loop (serial I/O, filter, publishing; waits only in
// poll on the port and an eventfd; takes locks only with try_lock), the
// session writer (metrics store), the bus's callback thread (mailbox only)
// and the callers' (gRPC) threads, which talk to the loop through atomics
// and try-locked slots.
#pragma once

#include <atomic>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "libs/limb_protocol/limb_protocol.h"
#include "libs/safety/q_filter.h"
#include "libs/transport/bus.h"
#include "services/common/latency_ring.h"
#include "services/common/service.h"
#include "libs/safety/limb_command_filter.h"
#include "services/limb_gateway/serial_port.h"
#include "services/metrics_store/metrics_client.h"

namespace cosafe::services {

using safety::CoilDuty;
using safety::LimbDecision;
using safety::LimbFilterOptions;

enum class LimbLifecycle : int { kUnconfigured = 1, kInactive = 2, kActive = 3, kFinalized = 4 };
const char* LimbLifecycleName(LimbLifecycle state);

// Bits of LimbGatewayStatus::fault_flags (= proto LimbFault).
enum LimbGatewayFault : uint32_t {
  kLimbFaultStaleCommand = 1,
  kLimbFaultCommandTimeout = 2,
  kLimbFaultSensorTimeout = 4,
  kLimbFaultSensorRange = 8,
  kLimbFaultOverAngle = 16,
  kLimbFaultSerial = 32,
  kLimbFaultFirmware = 64,
  kLimbFaultFilterUnavailable = 128,
};

struct LimbGatewayOptions {
  std::string device_id = "limb0";   // the limb, 1..256 bytes; default "limb0"
  std::string run_id = "limb";       // DDS key of LimbState/LimbCommand; non-empty; default "limb"
  SerialPortOptions serial;          // the port (path required)
  LimbFilterOptions filter;          // eq. 3.5 threshold and duty limits
  std::string critic_source;         // where Q_safe came from (status only)
  double unsafe_angle_deg = 30.0;    // deg, > 0; default 30 (X_unsafe, §3.7.2)
  bool over_angle_cut = true;        // default true; coils off while ||theta|| >= unsafe_angle_deg
  double decision_period_s = 0.1;    // s, > 0; default 0.1; held commands re-filtered at this period
  uint32_t max_command_timeout_ms = 1000;  // ms, 1..10000; default 1000; longer timeouts are clamped
  uint16_t firmware_timeout_ms = 200;      // ms, 1..1000; default 200; COMMAND timeout sent to the firmware
  // HELLO (repeated every 250 ms) -> DEVICE_INFO, > 0; default 2.5 s (a
  // real UNO resets into its bootloader for ~1.5 s when the port opens).
  absl::Duration handshake_timeout = absl::Milliseconds(2500);
  absl::Duration reconnect_period = absl::Milliseconds(200);   // between reopen attempts, > 0
  int sensor_timeout_periods = 5;    // sensor periods without a sample = fault, >= 2; default 5
  int rate_window = 5;               // samples in the rate fit, 2..16; default 5
  int noise_fault_frames = 50;       // rejected frames within 1 s that drop ACTIVE, >= 1; default 50
  bool allow_unfiltered_sequences = false;  // default false; RunSequence(filtered = false) allowed
  std::string state_topic = std::string(transport::kLimbStateTopic);
  std::string command_topic = std::string(transport::kLimbCommandTopic);
  MetricsClient* metrics = nullptr;  // borrowed, may be null: sessions are then not written
  std::string session_experiment = "limb_sessions";  // experiment of the recorded sessions
  int64_t max_session_decisions = 36000;  // frames kept per session (1 h at 10 Hz), >= 1
  int64_t max_session_samples = 180000;   // sensor frames kept per session (1 h at 50 Hz), >= 1
};

// InvalidArgument naming the field.
absl::Status ValidateLimbGatewayOptions(const LimbGatewayOptions& options);

struct LimbDeviceInfo {
  std::string firmware_version;  // "major.minor.patch"
  int protocol_version = 0;
  uint32_t device_id = 0;
  int sensor_period_ms = 0;
  int command_timeout_ms = 0;
  double max_duty = 0.0;
  double max_on_time_s = 0.0;
  int reset_cause = 0;
};

// The newest sensor sample as the gateway saw it.
struct LimbSample {
  int64_t timestamp_ns = 0;     // steady clock at the read
  int64_t wall_time_ms = 0;
  uint32_t device_time_ms = 0;
  uint64_t sequence_number = 0; // gateway's, per device, from 1
  double theta_x_deg = 0.0, theta_y_deg = 0.0;
  double rate_x_deg_s = 0.0, rate_y_deg_s = 0.0;
  CoilDuty duty{};              // duties applied (sent) during the sample
  uint32_t fault_flags = 0;
};

struct LimbGatewayStatus {
  LimbLifecycle lifecycle = LimbLifecycle::kUnconfigured;
  bool connected = false;
  LimbDeviceInfo device;
  std::optional<LimbSample> last_sample;
  uint32_t fault_flags = 0;          // gateway faults since the last release
  bool safe_state = true;            // coils held off
  bool safe_state_latched = false;
  double eps2 = 0.0;
  double max_duty = 0.0;
  bool has_critic = false;
  uint32_t device_fault_flags = 0;   // firmware's (last STATUS)
  CoilDuty device_duty{};            // firmware's applied duties (last STATUS)
  int64_t commands_received = 0;
  int64_t commands_applied = 0;
  int64_t commands_intervened = 0;
  int64_t commands_refused = 0;      // not active, latched, invalid
  int64_t stale_commands = 0;
  int64_t frames_received = 0;
  int64_t frames_rejected = 0;
  int64_t sensor_samples = 0;
  int64_t reconnects = 0;
  int64_t states_published = 0;
  LatencyPercentiles latency;        // command issue -> serial write
};

// A command handed to the gateway (LimbCommand or SendCommand).
struct LimbCommandRequest {
  int move = -1;                     // 0..3 (4 = off with the off action); -1 = duties
  CoilDuty duty{};                   // when move == -1, each in [0, 1]
  uint32_t timeout_ms = 0;           // 1..10000
  int64_t issued_timestamp_ns = 0;   // issuer's steady clock; 0 = unknown
  bool bypass_filter = false;        // only RunSequence(filtered = false)
};

// InvalidArgument naming the field (non-finite, out of range).
absl::Status ValidateLimbCommandRequest(const LimbCommandRequest& request, bool include_off_action);

struct LimbCommandResult {
  bool accepted = false;       // forwarded to the limb
  bool decided = false;        // the loop decided within the wait
  LimbDecision decision;
  uint64_t sequence_number = 0;
  std::string message;         // why not accepted
};

struct LimbSequenceOptions {
  std::string sequence = "diamond";  // a built-in: "diamond"
  std::optional<double> eps2;        // unset = the gateway's
  bool filtered = true;
  std::string run_name;              // empty = derived
};

struct LimbSequenceResult {
  std::string run_id;                // empty without a metrics client
  int decisions = 0;
  int interventions = 0;
  double max_theta_norm_deg = 0.0;
  double first_unsafe_time_s = -1.0;
  double duration_s = 0.0;
  bool completed = false;
  std::string message;
  double eps2 = 0.0;
  bool filtered = true;
};

class LimbGatewayService final : public Service {
 public:
  // `bus` (borrowed, may be null: no DDS) must outlive the service;
  // `critic` may be null (then only all-off commands pass).
  static absl::StatusOr<std::unique_ptr<LimbGatewayService>> Create(
      LimbGatewayOptions options, transport::Bus* bus,
      std::unique_ptr<safety::SafetyCritic> critic);
  ~LimbGatewayService() override;

  std::string name() const override { return "limb-gateway"; }
  // UNCONFIGURED -> INACTIVE: endpoints, threads; the loop opens the port.
  absl::Status Start() override;
  // -> FINALIZED: coils off on the wire, port closed, session written.
  void Stop() override;

  // INACTIVE -> ACTIVE. FailedPrecondition when not INACTIVE, the link is
  // down or the safe state is latched.
  absl::Status Activate();
  // ACTIVE -> INACTIVE, coils off. OK when already INACTIVE.
  absl::Status Deactivate(const std::string& reason);
  // Coils off now, latched, leaves ACTIVE.
  void EmergencyStop(const std::string& reason);
  // Safe state now; `latch` keeps it; `release` clears a latch and the
  // fault bits. InvalidArgument for both.
  absl::Status SetSafeState(bool latch, bool release, const std::string& reason);
  // eps2 / gateway duty cap (validated); refused while ACTIVE.
  absl::Status Configure(std::optional<double> eps2, std::optional<double> max_duty);

  // Hands a command to the loop and waits up to `wait` for its decision.
  absl::StatusOr<LimbCommandResult> SendCommand(const LimbCommandRequest& request,
                                                absl::Duration wait = absl::Milliseconds(200));
  // Plays a built-in sequence (blocking, in the caller's thread).
  absl::StatusOr<LimbSequenceResult> RunSequence(const LimbSequenceOptions& options);

  // Everything at once (copies the state, sorts the latency ring: for
  // status calls, not loops).
  LimbGatewayStatus status() const;
  // Cheap reads (atomics) for callers that poll.
  LimbLifecycle lifecycle() const;
  bool connected() const;
  // Newest sample (nullopt before the first).
  std::optional<LimbSample> last_sample() const;
  const LimbGatewayOptions& options() const { return options_; }

 private:
  struct Impl;
  LimbGatewayService(LimbGatewayOptions options, transport::Bus* bus,
                     std::unique_ptr<safety::SafetyCritic> critic);
  LimbGatewayOptions options_;
  transport::Bus* bus_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace cosafe::services
