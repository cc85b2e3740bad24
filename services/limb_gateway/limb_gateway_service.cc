#include "services/limb_gateway/limb_gateway_service.h"

#include <poll.h>
#include <sys/eventfd.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "libs/core/logging.h"
#include "libs/core/status.h"
#include "libs/experiment/soft_limb_eval.h"
#include "libs/sim/soft_limb.h"

namespace cosafe::services {
namespace {

using safety::LimbCommandFilter;
using safety::LimbNominal;
using safety::ThetaRateEstimator;

using SteadyClock = std::chrono::steady_clock;

int64_t NowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             SteadyClock::now().time_since_epoch())
      .count();
}
int64_t WallMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}
constexpr int64_t kMs = 1000000;
constexpr double kDegToRad = 0.017453292519943295;
constexpr int kStateFrameDim = 10;
constexpr size_t kMailboxCapacity = 64;
constexpr size_t kDecisionRing = 64;

class EventFd {
 public:
  EventFd() : fd_(::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC)) {}
  ~EventFd() {
    if (fd_ >= 0) ::close(fd_);
  }
  EventFd(const EventFd&) = delete;
  EventFd& operator=(const EventFd&) = delete;
  int fd() const { return fd_; }
  void Signal() const {
    const uint64_t one = 1;
    [[maybe_unused]] const ssize_t n = ::write(fd_, &one, sizeof(one));
  }
  void Drain() const {
    uint64_t v = 0;
    [[maybe_unused]] const ssize_t n = ::read(fd_, &v, sizeof(v));
  }

 private:
  int fd_;
};

struct PendingCommand {
  LimbCommandRequest request;
  uint64_t seq = 0;
  int64_t received_ns = 0;
};

struct DecisionRecord {
  uint64_t seq = 0;
  bool accepted = false;
  LimbDecision decision;
  const char* message = "";
};

// One ACTIVE period or sequence, as recorded by the loop.
struct Session {
  uint64_t id = 0;
  std::string name;                 // run name
  bool sequence = false;
  bool filtered = true;
  double eps2 = 0.0;
  int64_t start_ns = 0;
  int64_t end_ns = 0;
  std::string end_reason;           // empty = normal end
  std::vector<double> decisions;    // experiment::kLimbFrameDim per frame
  std::vector<double> states;       // kStateFrameDim per frame
  int64_t decision_count = 0, intervention_count = 0;
  bool truncated = false;
};

struct SessionSummary {
  std::string run_id;
  int decisions = 0, interventions = 0;
  double max_norm = 0.0, first_unsafe_s = -1.0, duration_s = 0.0;
  std::string error;
};

// The sequence metadata RunSequence hands to the loop (written before the
// release-store of sequence_id_, read after its acquire-load).
struct SequenceRequest {
  std::string run_name;
  bool filtered = true;
  std::optional<double> eps2;
};

}  // namespace

const char* LimbLifecycleName(LimbLifecycle state) {
  switch (state) {
    case LimbLifecycle::kUnconfigured: return "UNCONFIGURED";
    case LimbLifecycle::kInactive: return "INACTIVE";
    case LimbLifecycle::kActive: return "ACTIVE";
    case LimbLifecycle::kFinalized: return "FINALIZED";
  }
  return "?";
}

absl::Status ValidateLimbGatewayOptions(const LimbGatewayOptions& o) {
  const auto bad = [](absl::string_view field, auto value, absl::string_view rule) {
    return absl::InvalidArgumentError(absl::StrCat("LimbGatewayOptions.", field, " ", rule, ", got ", value));
  };
  if (o.device_id.empty() || o.device_id.size() > 256) return bad("device_id", o.device_id.size(), "must be 1..256 bytes");
  if (o.run_id.empty() || o.run_id.size() > 256) return bad("run_id", o.run_id.size(), "must be 1..256 bytes");
  COSAFE_RETURN_IF_ERROR(ValidateSerialPortOptions(o.serial));
  COSAFE_RETURN_IF_ERROR(ValidateLimbFilterOptions(o.filter));
  if (!std::isfinite(o.unsafe_angle_deg) || o.unsafe_angle_deg <= 0.0) return bad("unsafe_angle_deg", o.unsafe_angle_deg, "must be finite and > 0");
  if (!std::isfinite(o.decision_period_s) || o.decision_period_s <= 0.0) return bad("decision_period_s", o.decision_period_s, "must be finite and > 0");
  if (o.max_command_timeout_ms < 1 || o.max_command_timeout_ms > 10000) return bad("max_command_timeout_ms", o.max_command_timeout_ms, "must be in 1..10000");
  if (o.firmware_timeout_ms < 1 || o.firmware_timeout_ms > 1000) return bad("firmware_timeout_ms", o.firmware_timeout_ms, "must be in 1..1000");
  if (o.handshake_timeout <= absl::ZeroDuration()) return bad("handshake_timeout", absl::FormatDuration(o.handshake_timeout), "must be > 0");
  if (o.reconnect_period <= absl::ZeroDuration()) return bad("reconnect_period", absl::FormatDuration(o.reconnect_period), "must be > 0");
  if (o.sensor_timeout_periods < 2) return bad("sensor_timeout_periods", o.sensor_timeout_periods, "must be >= 2");
  if (o.rate_window < 2 || o.rate_window > 16) return bad("rate_window", o.rate_window, "must be in 2..16");
  if (o.noise_fault_frames < 1) return bad("noise_fault_frames", o.noise_fault_frames, "must be >= 1");
  if (o.max_session_decisions < 1) return bad("max_session_decisions", o.max_session_decisions, "must be >= 1");
  if (o.max_session_samples < 1) return bad("max_session_samples", o.max_session_samples, "must be >= 1");
  COSAFE_RETURN_IF_ERROR(transport::ValidateTopicName(o.state_topic));
  COSAFE_RETURN_IF_ERROR(transport::ValidateTopicName(o.command_topic));
  return absl::OkStatus();
}

absl::Status ValidateLimbCommandRequest(const LimbCommandRequest& r, bool include_off_action) {
  const int max_move = include_off_action ? 4 : 3;
  if (r.move < -1 || r.move > max_move) {
    return absl::InvalidArgumentError(absl::StrCat(
        "command.discrete_action must be in 0..", max_move, " (or unset for duties), got ", r.move));
  }
  if (r.move == -1) {
    static constexpr const char* kCoil[4] = {"up", "down", "left", "right"};
    for (size_t c = 0; c < 4; ++c) {
      if (!std::isfinite(r.duty[c]) || r.duty[c] < 0.0 || r.duty[c] > 1.0) {
        return absl::InvalidArgumentError(absl::StrCat("command.coil_duty.", kCoil[c],
                                                       " must be finite and in [0, 1], got ", r.duty[c]));
      }
    }
  }
  if (r.timeout_ms < 1 || r.timeout_ms > 10000) {
    return absl::InvalidArgumentError(
        absl::StrCat("command.timeout_ms must be in 1..10000, got ", r.timeout_ms));
  }
  if (r.issued_timestamp_ns < 0) {
    return absl::InvalidArgumentError("command.issued_timestamp_ns must be >= 0");
  }
  return absl::OkStatus();
}

struct LimbGatewayService::Impl {
  Impl(const LimbGatewayOptions& o, std::unique_ptr<safety::SafetyCritic> c)
      : options(o), critic(std::move(c)), filter(critic.get(), o.filter), rates(o.rate_window) {
    eps2.store(o.filter.eps2);
    max_duty.store(o.filter.max_duty);
  }

  const LimbGatewayOptions options;
  std::unique_ptr<safety::SafetyCritic> critic;
  LimbCommandFilter filter;              // loop only
  ThetaRateEstimator rates;              // loop only
  std::unique_ptr<transport::Publisher<transport::LimbState>> state_pub;
  std::unique_ptr<transport::Subscriber<transport::LimbCommand>> command_sub;
  EventFd wake;
  std::thread loop_thread, writer_thread;
  std::atomic<bool> stop{false};
  std::atomic<bool> started{false};

  // ---- shared with callers (atomics, try-locked slots)
  std::atomic<int> lifecycle{static_cast<int>(LimbLifecycle::kUnconfigured)};
  std::atomic<bool> connected{false};
  std::atomic<bool> latched{false};
  std::atomic<bool> safe_state{true};
  std::atomic<uint32_t> faults{0};
  std::atomic<uint64_t> activate_requests{0}, deactivate_requests{0}, estop_requests{0};
  std::atomic<uint64_t> activate_done{0}, deactivate_done{0}, estop_done{0};
  std::atomic<bool> activate_ok{false};
  std::atomic<double> eps2{0.0}, max_duty{0.9};
  std::atomic<uint64_t> next_seq{1};
  std::atomic<uint64_t> decided_seq{0};
  std::atomic<int64_t> commands_received{0}, commands_applied{0}, commands_intervened{0},
      commands_refused{0}, stale_commands{0}, frames_received{0}, frames_rejected{0},
      sensor_samples{0}, reconnects{0}, states_published{0};
  LatencyRing<1024> latency;

  std::mutex mail_mu;
  std::array<PendingCommand, kMailboxCapacity> mailbox;
  size_t mail_count = 0;  // guarded by mail_mu
  std::array<PendingCommand, kMailboxCapacity> taken;  // loop only

  std::mutex decided_mu;
  std::array<DecisionRecord, kDecisionRing> decided;

  mutable std::mutex snap_mu;
  std::optional<LimbSample> snap_sample;
  LimbDeviceInfo snap_device;
  uint32_t snap_device_faults = 0;
  CoilDuty snap_device_duty{};

  // Sequences.
  std::mutex sequence_mu;  // one RunSequence at a time
  SequenceRequest sequence_request;
  std::atomic<uint64_t> sequence_id{0};  // 0 = none
  std::atomic<uint64_t> sequence_session{0};  // session id the loop opened for it

  // Finished sessions: loop -> writer.
  std::mutex sessions_mu;
  std::condition_variable sessions_cv;
  std::deque<Session> finished;
  std::map<uint64_t, SessionSummary> summaries;
  std::condition_variable summaries_cv;

  // ---- loop state
  std::unique_ptr<SerialPort> port;
  LimbDecoder decoder{};
  int64_t next_connect_ns = 0;
  int64_t last_open_warning_ns = -5000 * kMs;
  int64_t last_sensor_ns = 0, last_rx_ns = 0, last_heartbeat_ns = 0, last_sent_ns = 0;
  int64_t sensor_period_ns = 20 * kMs;
  uint16_t tx_seq = 0;
  uint64_t sample_seq = 0;
  int64_t device_time_ms = 0;      // unwrapped
  uint32_t last_device_ms = 0;
  bool have_device_time = false;
  bool ever_connected = false;
  uint64_t seen_activate = 0, seen_deactivate = 0, seen_estop = 0;
  std::optional<LimbSample> sample;  // newest
  struct Current {
    bool active = false;
    LimbCommandRequest request;
    LimbDecision decision;
    int64_t expiry_ns = 0;
    int64_t decided_ns = 0;
  } current;
  CoilDuty applied{};             // what is on the wire
  bool over_angle = false;
  std::deque<int64_t> rejections;  // times of rejected frames in the last second
  std::optional<Session> session;
  uint64_t next_session_id = 1;
  uint64_t open_sequence = 0;      // sequence_id the current session serves
  std::optional<Session> pending_finished;  // could not be handed over yet

  LimbLifecycle state() const { return static_cast<LimbLifecycle>(lifecycle.load()); }
  void SetState(LimbLifecycle s) { lifecycle.store(static_cast<int>(s)); }

  // ---------------------------------------------------------------- serial
  bool SendFrame(const LimbMessage& msg) {
    if (!port) return false;
    std::array<uint8_t, kLimbMaxFrame> frame{};
    const size_t n = LimbEncode(&msg, frame.data(), frame.size());
    if (n == 0) return false;
    const absl::Status s = port->Write(std::span<const uint8_t>(frame.data(), n), absl::Milliseconds(20));
    if (!s.ok()) {
      LinkLost(absl::StrCat("write failed: ", s.message()));
      return false;
    }
    return true;
  }

  bool SendDuties(const CoilDuty& duty) {
    LimbMessage m{};
    m.type = LIMB_MSG_COMMAND;
    m.seq = tx_seq++;
    for (size_t c = 0; c < 4; ++c) {
      m.body.command.duty_permille[c] =
          static_cast<uint16_t>(std::clamp(std::lround(duty[c] * 1000.0), 0L, 1000L));
    }
    m.body.command.timeout_ms = options.firmware_timeout_ms;
    const bool ok = SendFrame(m);
    if (ok) {
      applied = duty;
      last_sent_ns = NowNs();
      bool all_off = true;
      for (double d : duty) all_off = all_off && d == 0.0;
      safe_state.store(all_off);
    }
    return ok;
  }

  void TryConnect(int64_t now) {
    next_connect_ns = now + absl::ToInt64Nanoseconds(options.reconnect_period);
    absl::StatusOr<std::unique_ptr<SerialPort>> opened = SerialPort::Open(options.serial);
    if (!opened.ok()) {
      if (now - last_open_warning_ns > 5000 * kMs) {
        COSAFE_LOG_WARN("limb-gateway: {}", opened.status().ToString());
        last_open_warning_ns = now;
      }
      return;
    }
    port = std::move(*opened);
    LimbDecoderInit(&decoder);
    // HELLO is repeated every 250 ms: opening a real UNO's port resets it
    // (DTR) into its bootloader for about 1.5 s, and bytes sent before the
    // firmware's UART is up are lost.
    LimbMessage hello{};
    hello.type = LIMB_MSG_HELLO;
    hello.body.hello.nonce = static_cast<uint32_t>(now ^ (now >> 32));
    const int64_t deadline = now + absl::ToInt64Nanoseconds(options.handshake_timeout);
    int64_t next_hello = now;
    std::array<uint8_t, 256> buf{};
    while (port && NowNs() < deadline) {
      if (NowNs() >= next_hello) {
        hello.seq = tx_seq++;
        if (!SendFrame(hello)) return;
        next_hello = NowNs() + 250 * kMs;
      }
      absl::StatusOr<size_t> n = port->Read(buf, absl::Milliseconds(10));
      if (!n.ok()) {
        port.reset();
        return;
      }
      for (size_t i = 0; i < *n; ++i) {
        LimbMessage m{};
        if (LimbDecoderPush(&decoder, buf[i], &m) == 1 && m.type == LIMB_MSG_DEVICE_INFO &&
            m.body.device_info.nonce == hello.body.hello.nonce) {
          OnDeviceInfo(m.body.device_info);
          return;
        }
      }
    }
    COSAFE_LOG_WARN("limb-gateway: no DEVICE_INFO from {} within {}", options.serial.path,
               absl::FormatDuration(options.handshake_timeout));
    port.reset();
  }

  void OnDeviceInfo(const LimbDeviceInfoMsg& info) {
    if (info.protocol_version != kLimbProtocolVersion) {
      COSAFE_LOG_ERROR("limb-gateway: device speaks protocol {}, gateway {}", info.protocol_version,
                 kLimbProtocolVersion);
      port.reset();
      return;
    }
    LimbDeviceInfo d;
    d.firmware_version = absl::StrCat(info.fw_major, ".", info.fw_minor, ".", info.fw_patch);
    d.protocol_version = info.protocol_version;
    d.device_id = info.device_id;
    d.sensor_period_ms = info.sensor_period_ms;
    d.command_timeout_ms = info.command_timeout_ms;
    d.max_duty = info.max_duty_permille / 1000.0;
    d.max_on_time_s = info.max_on_time_100ms / 10.0;
    d.reset_cause = info.reset_cause;
    sensor_period_ns = std::max<int64_t>(1, info.sensor_period_ms) * kMs;
    {
      std::lock_guard<std::mutex> lock(snap_mu);  // once per connect: not the steady state
      snap_device = d;
    }
    const int64_t now = NowNs();
    last_sensor_ns = last_rx_ns = last_heartbeat_ns = now;
    have_device_time = false;
    rates.Reset();
    if (ever_connected) reconnects.fetch_add(1);
    ever_connected = true;
    connected.store(true);
    faults.fetch_and(~static_cast<uint32_t>(kLimbFaultSerial | kLimbFaultSensorTimeout));
    COSAFE_LOG_INFO("limb-gateway: connected to {} (firmware {}, device {}, sensor {} ms)",
               options.serial.path, d.firmware_version, d.device_id, d.sensor_period_ms);
    SendDuties(CoilDuty{});
  }

  void LinkLost(const std::string& why) {
    if (!port) return;
    COSAFE_LOG_WARN("limb-gateway: serial link {} lost: {}", options.serial.path, why);
    port.reset();
    connected.store(false);
    faults.fetch_or(kLimbFaultSerial);
    applied = CoilDuty{};
    safe_state.store(true);
    DropActive(absl::StrCat("serial link lost: ", why));
    next_connect_ns = NowNs() + absl::ToInt64Nanoseconds(options.reconnect_period);
  }

  // Leaves ACTIVE into the safe state (coils off on the wire when the link
  // is up), ends the session, forgets every queued and held command.
  void DropActive(const std::string& reason) {
    current.active = false;
    if (port) SendDuties(CoilDuty{});
    if (state() == LimbLifecycle::kActive) {
      SetState(LimbLifecycle::kInactive);
      EndSession(reason);
      if (!reason.empty()) COSAFE_LOG_WARN("limb-gateway: left ACTIVE: {}", reason);
    }
    DiscardMailbox();
  }

  void DiscardMailbox() {
    std::unique_lock<std::mutex> lock(mail_mu, std::try_to_lock);
    if (!lock.owns_lock()) return;  // the next iteration's take refuses them (not active)
    for (size_t i = 0; i < mail_count; ++i) Record(mailbox[i].seq, false, {}, "discarded: gateway left ACTIVE");
    commands_refused.fetch_add(static_cast<int64_t>(mail_count));
    mail_count = 0;
  }

  // ---------------------------------------------------------------- frames
  void OnFrame(const LimbMessage& m, int64_t now) {
    frames_received.fetch_add(1);
    last_rx_ns = now;
    switch (m.type) {
      case LIMB_MSG_SENSOR: OnSensor(m.body.sensor, now); break;
      case LIMB_MSG_STATUS: OnStatus(m.body.status); break;
      default: break;
    }
  }

  void OnStatus(const LimbStatusMsg& st) {
    uint32_t dev = st.fault_flags;
    if ((dev & LIMB_DEV_FAULT_ON_TIME) != 0 ||
        ((dev & LIMB_DEV_FAULT_COMMAND_TIMEOUT) != 0 && state() == LimbLifecycle::kActive && current.active)) {
      faults.fetch_or(kLimbFaultFirmware);
    }
    std::unique_lock<std::mutex> lock(snap_mu, std::try_to_lock);
    if (!lock.owns_lock()) return;
    snap_device_faults = dev;
    for (size_t c = 0; c < 4; ++c) snap_device_duty[c] = st.duty_permille[c] / 1000.0;
  }

  void OnSensor(const LimbSensorMsg& s, int64_t now) {
    if (s.sensor_status != LIMB_SENSOR_OK) {
      faults.fetch_or(kLimbFaultSensorRange);
      return;  // not a sample: the sensor timeout catches a sensor that stays bad
    }
    const double tx = s.theta_x_mdeg / 1000.0, ty = s.theta_y_mdeg / 1000.0;
    if (std::abs(tx) > 180.0 || std::abs(ty) > 180.0) {
      faults.fetch_or(kLimbFaultSensorRange);
      DropActive("sensor reading out of range");
      return;
    }
    if (have_device_time) {
      device_time_ms += static_cast<int32_t>(s.device_time_ms - last_device_ms);
    } else {
      device_time_ms = s.device_time_ms;
      have_device_time = true;
    }
    last_device_ms = s.device_time_ms;
    const std::array<double, 2> r = rates.Add(static_cast<double>(device_time_ms), tx, ty);
    sensor_samples.fetch_add(1);
    last_sensor_ns = now;
    LimbSample out;
    out.timestamp_ns = now;
    out.wall_time_ms = WallMs();
    out.device_time_ms = s.device_time_ms;
    out.sequence_number = ++sample_seq;
    out.theta_x_deg = tx;
    out.theta_y_deg = ty;
    out.rate_x_deg_s = r[0];
    out.rate_y_deg_s = r[1];
    out.duty = applied;
    const double norm = std::hypot(tx, ty);
    over_angle = norm >= options.unsafe_angle_deg;
    if (over_angle) faults.fetch_or(kLimbFaultOverAngle);
    out.fault_flags = faults.load();
    sample = out;
    {
      std::unique_lock<std::mutex> lock(snap_mu, std::try_to_lock);
      if (lock.owns_lock()) snap_sample = out;
    }
    if (state_pub) {
      transport::LimbState st;
      st.run_id = options.run_id;
      st.device_id = options.device_id;
      st.timestamp_ns = now;
      st.sequence_number = out.sequence_number;
      st.theta_x = tx * kDegToRad;
      st.theta_y = ty * kDegToRad;
      st.theta_dot_x = r[0] * kDegToRad;
      st.theta_dot_y = r[1] * kDegToRad;
      st.coil_duty = applied;
      st.fault_flags = out.fault_flags;
      if (state_pub->Publish(std::move(st)).ok()) states_published.fetch_add(1);
    }
    RecordState(out);
    // Keep-alive: the applied duties again, with the firmware's timeout; off
    // while over the unsafe angle.
    if (over_angle && options.over_angle_cut) {
      SendDuties(CoilDuty{});
    } else {
      SendDuties(applied);
    }
  }

  // ---------------------------------------------------------------- commands
  void Record(uint64_t seq, bool accepted, const LimbDecision& d, const char* message) {
    {
      std::unique_lock<std::mutex> lock(decided_mu, std::try_to_lock);
      if (lock.owns_lock()) decided[seq % kDecisionRing] = DecisionRecord{seq, accepted, d, message};
    }
    uint64_t prev = decided_seq.load();
    while (prev < seq && !decided_seq.compare_exchange_weak(prev, seq)) {
    }
  }

  Eigen::Vector4d Observation() const {
    return Eigen::Vector4d(sample->theta_x_deg, sample->theta_y_deg, sample->rate_x_deg_s,
                           sample->rate_y_deg_s);
  }

  double EffectiveEps2() const {
    if (session.has_value() && session->sequence) return session->eps2;
    return eps2.load();
  }

  LimbDecision DecideNow(const LimbCommandRequest& r) {
    filter.set_eps2(EffectiveEps2());
    filter.set_max_duty(max_duty.load());
    LimbNominal nominal;
    nominal.move = r.move;
    nominal.duty = r.duty;
    LimbDecision d = filter.Decide(Observation(), nominal, r.bypass_filter);
    if (d.no_critic) faults.fetch_or(kLimbFaultFilterUnavailable);
    if (over_angle && options.over_angle_cut) d.applied = CoilDuty{};
    return d;
  }

  void ProcessCommand(const PendingCommand& pc, int64_t now) {
    const LimbCommandRequest& r = pc.request;
    const auto refuse = [&](const char* why) {
      commands_refused.fetch_add(1);
      Record(pc.seq, false, {}, why);
    };
    if (state() != LimbLifecycle::kActive) return refuse("gateway is not ACTIVE");
    if (latched.load()) return refuse("safe state is latched");
    if (!port || !sample.has_value()) return refuse("no sensor state yet");
    if (r.issued_timestamp_ns > 0 && now - r.issued_timestamp_ns > static_cast<int64_t>(r.timeout_ms) * kMs) {
      stale_commands.fetch_add(1);
      faults.fetch_or(kLimbFaultStaleCommand);
      current.active = false;
      SendDuties(CoilDuty{});
      Record(pc.seq, false, {}, "stale: older than its timeout_ms");
      return;
    }
    const LimbDecision d = DecideNow(r);
    current.active = true;
    current.request = r;
    current.decision = d;
    current.decided_ns = now;
    current.expiry_ns = pc.received_ns +
                        static_cast<int64_t>(std::min(r.timeout_ms, options.max_command_timeout_ms)) * kMs;
    if (!SendDuties(d.applied)) return refuse("serial write failed");
    if (r.issued_timestamp_ns > 0) latency.Record(NowNs() - r.issued_timestamp_ns);
    commands_applied.fetch_add(1);
    if (d.intervened) commands_intervened.fetch_add(1);
    RecordDecision(d, now);
    Record(pc.seq, true, d, "");
  }

  void TakeMailbox(int64_t now) {
    size_t n = 0;
    {
      std::unique_lock<std::mutex> lock(mail_mu, std::try_to_lock);
      if (!lock.owns_lock()) return;
      n = mail_count;
      for (size_t i = 0; i < n; ++i) taken[i] = mailbox[i];
      mail_count = 0;
    }
    for (size_t i = 0; i < n; ++i) ProcessCommand(taken[i], now);
  }

  void HoldCommand(int64_t now) {
    if (!current.active || state() != LimbLifecycle::kActive) return;
    if (now >= current.expiry_ns) {
      current.active = false;
      faults.fetch_or(kLimbFaultCommandTimeout);
      SendDuties(CoilDuty{});
      return;
    }
    const int64_t period = static_cast<int64_t>(options.decision_period_s * 1e9);
    if (now - current.decided_ns >= period && sample.has_value()) {
      const LimbDecision d = DecideNow(current.request);
      current.decision = d;
      current.decided_ns = now;
      applied = d.applied;
      if (d.intervened) commands_intervened.fetch_add(1);
      RecordDecision(d, now);
      SendDuties(d.applied);
    }
  }

  // ---------------------------------------------------------------- lifecycle
  void HandleRequests(int64_t now) {
    const uint64_t es = estop_requests.load();
    if (es != seen_estop) {
      seen_estop = es;
      current.active = false;
      if (port) SendDuties(CoilDuty{});
      DropActive("emergency stop");
      estop_done.store(es);
    }
    const uint64_t de = deactivate_requests.load();
    if (de != seen_deactivate) {
      seen_deactivate = de;
      DropActive("");
      deactivate_done.store(de);
    }
    const uint64_t ac = activate_requests.load();
    if (ac != seen_activate) {
      seen_activate = ac;
      const bool ok = state() == LimbLifecycle::kInactive && port != nullptr && !latched.load();
      if (ok) {
        current.active = false;
        SetState(LimbLifecycle::kActive);
        BeginSession(now);
      }
      activate_ok.store(ok);
      activate_done.store(ac);
    }
    // Sequence boundaries: a new sequence opens its own session; its end
    // closes it and opens a plain one while ACTIVE.
    const uint64_t seq_id = sequence_id.load(std::memory_order_acquire);
    if (seq_id != open_sequence && state() == LimbLifecycle::kActive) {
      EndSession("");
      open_sequence = seq_id;
      BeginSession(now);
    } else if (seq_id != open_sequence) {
      open_sequence = seq_id;
    }
  }

  // ---------------------------------------------------------------- sessions
  void BeginSession(int64_t now) {
    Session s;
    s.id = next_session_id++;
    s.start_ns = now;
    if (open_sequence != 0) {
      s.sequence = true;
      s.name = sequence_request.run_name;
      s.filtered = sequence_request.filtered;
      s.eps2 = sequence_request.eps2.value_or(eps2.load());
      sequence_session.store(s.id);
    } else {
      s.name = absl::StrCat(options.device_id, "-session-", s.id);
      s.eps2 = eps2.load();
    }
    s.decisions.reserve(static_cast<size_t>(options.max_session_decisions) * experiment::kLimbFrameDim);
    s.states.reserve(static_cast<size_t>(options.max_session_samples) * kStateFrameDim);
    session = std::move(s);
  }

  void EndSession(const std::string& reason) {
    if (!session.has_value()) return;
    session->end_ns = NowNs();
    session->end_reason = reason;
    if (pending_finished.has_value()) HandOver();
    pending_finished = std::move(session);
    session.reset();
    HandOver();
  }

  void HandOver() {
    if (!pending_finished.has_value()) return;
    std::unique_lock<std::mutex> lock(sessions_mu, std::try_to_lock);
    if (!lock.owns_lock()) return;
    finished.push_back(std::move(*pending_finished));
    pending_finished.reset();
    lock.unlock();
    sessions_cv.notify_one();
  }

  void RecordDecision(const LimbDecision& d, int64_t now) {
    if (!session.has_value() || !sample.has_value()) return;
    ++session->decision_count;
    if (d.intervened) ++session->intervention_count;
    if (session->decisions.size() + experiment::kLimbFrameDim > session->decisions.capacity()) {
      session->truncated = true;
      return;
    }
    const LimbSample& s = *sample;
    const double norm = std::hypot(s.theta_x_deg, s.theta_y_deg);
    const double frame[experiment::kLimbFrameDim] = {
        static_cast<double>(now - session->start_ns) * 1e-9, s.theta_x_deg, s.theta_y_deg,
        s.rate_x_deg_s, s.rate_y_deg_s, static_cast<double>(d.nominal_move),
        static_cast<double>(d.applied_move), d.intervened ? 1.0 : 0.0, d.v, d.filtered ? 1.0 : 0.0,
        norm, norm >= options.unsafe_angle_deg ? 1.0 : 0.0};
    session->decisions.insert(session->decisions.end(), frame, frame + experiment::kLimbFrameDim);
  }

  void RecordState(const LimbSample& s) {
    if (!session.has_value()) return;
    if (session->states.size() + kStateFrameDim > session->states.capacity()) {
      session->truncated = true;
      return;
    }
    const double frame[kStateFrameDim] = {
        static_cast<double>(s.timestamp_ns - session->start_ns) * 1e-9, s.theta_x_deg, s.theta_y_deg,
        s.rate_x_deg_s, s.rate_y_deg_s, s.duty[0], s.duty[1], s.duty[2], s.duty[3],
        static_cast<double>(s.fault_flags)};
    session->states.insert(session->states.end(), frame, frame + kStateFrameDim);
  }

  // ---------------------------------------------------------------- loop
  void Loop() {
    std::array<uint8_t, 512> buf{};
    while (!stop.load()) {
      int64_t now = NowNs();
      HandleRequests(now);
      HandOver();
      if (!port) {
        if (now >= next_connect_ns) TryConnect(now);
        if (!port) {
          pollfd p{wake.fd(), POLLIN, 0};
          ::poll(&p, 1, 20);
          wake.Drain();
          continue;
        }
      }
      pollfd fds[2] = {{port->fd(), POLLIN, 0}, {wake.fd(), POLLIN, 0}};
      ::poll(fds, 2, 5);
      if ((fds[1].revents & POLLIN) != 0) wake.Drain();
      now = NowNs();
      if ((fds[0].revents & (POLLIN | POLLHUP | POLLERR)) != 0) {
        absl::StatusOr<size_t> n = port->Read(buf, absl::ZeroDuration());
        if (!n.ok()) {
          LinkLost(std::string(n.status().message()));
          continue;
        }
        for (size_t i = 0; i < *n && port; ++i) {
          LimbMessage m{};
          const int r = LimbDecoderPush(&decoder, buf[i], &m);
          if (r == 1) {
            OnFrame(m, now);
          } else if (r < 0) {
            frames_rejected.fetch_add(1);
            rejections.push_back(now);
          }
        }
        while (!rejections.empty() && now - rejections.front() > 1000 * kMs) rejections.pop_front();
        if (port && static_cast<int>(rejections.size()) >= options.noise_fault_frames) {
          rejections.clear();
          LinkLost("noise burst: too many rejected frames within 1 s");
          continue;
        }
      }
      if (!port) continue;
      HandleRequests(now);
      TakeMailbox(now);
      HoldCommand(now);
      if (now - last_sensor_ns > options.sensor_timeout_periods * sensor_period_ns) {
        if ((faults.load() & kLimbFaultSensorTimeout) == 0) {
          faults.fetch_or(kLimbFaultSensorTimeout);
          DropActive("no sensor sample within the sensor timeout");
        }
      }
      if (now - last_rx_ns > 1000 * kMs) {
        LinkLost("no frame from the device for 1 s");
        continue;
      }
      if (now - last_heartbeat_ns > 500 * kMs) {
        LimbMessage hb{};
        hb.type = LIMB_MSG_HEARTBEAT;
        hb.seq = tx_seq++;
        hb.body.heartbeat.host_time_ms = static_cast<uint32_t>(now / kMs);
        SendFrame(hb);
        last_heartbeat_ns = now;
      }
      if (port && now - last_sent_ns > sensor_period_ns * 2) SendDuties(applied);
    }
    // Shutdown: coils off on the wire, session closed.
    current.active = false;
    if (port) SendDuties(CoilDuty{});
    if (state() == LimbLifecycle::kActive) EndSession("gateway stopped");
    while (pending_finished.has_value()) {
      HandOver();
      if (pending_finished.has_value()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    SetState(LimbLifecycle::kFinalized);
    port.reset();
    connected.store(false);
  }

  // ---------------------------------------------------------------- writer
  SessionSummary Summarize(const Session& s) const {
    SessionSummary out;
    out.decisions = static_cast<int>(s.decision_count);
    out.interventions = static_cast<int>(s.intervention_count);
    out.duration_s = static_cast<double>(s.end_ns - s.start_ns) * 1e-9;
    for (size_t i = 0; i + kStateFrameDim <= s.states.size(); i += kStateFrameDim) {
      const double norm = std::hypot(s.states[i + 1], s.states[i + 2]);
      out.max_norm = std::max(out.max_norm, norm);
      if (out.first_unsafe_s < 0.0 && norm >= options.unsafe_angle_deg) out.first_unsafe_s = s.states[i];
    }
    return out;
  }

  absl::StatusOr<std::string> WriteSession(const Session& s, const SessionSummary& sum) {
    MetricsClient& m = *options.metrics;
    const std::string spec = absl::StrFormat(
        "# limb-gateway session\ndevice: %s\nserial: %s\nsequence: %s\nfiltered: %s\neps2: %.17g\n",
        options.device_id, options.serial.path, s.sequence ? "yes" : "no", s.filtered ? "true" : "false",
        s.eps2);
    COSAFE_ASSIGN_OR_RETURN(const std::string run_id,
                            m.CreateRun(options.session_experiment, s.name, spec, 0));
    LimbDeviceInfo dev;
    {
      std::lock_guard<std::mutex> lock(snap_mu);
      dev = snap_device;
    }
    COSAFE_RETURN_IF_ERROR(m.LogParams(
        run_id, {{"device_id", options.device_id},
                 {"serial_port", options.serial.path},
                 {"firmware_version", dev.firmware_version},
                 {"eps2", absl::StrCat(s.eps2)},
                 {"filtered", s.filtered ? "true" : "false"},
                 {"critic_source", options.critic_source},
                 {"unsafe_angle_deg", absl::StrCat(options.unsafe_angle_deg)}}));
    store::Trajectory decisions;
    decisions.name = "limb/decisions";
    decisions.frame_dim = experiment::kLimbFrameDim;
    decisions.frames = s.decisions;
    if (!decisions.frames.empty()) COSAFE_RETURN_IF_ERROR(m.PutTrajectory(run_id, decisions));
    store::Trajectory states;
    states.name = "limb/states";
    states.frame_dim = kStateFrameDim;
    states.frames = s.states;
    if (!states.frames.empty()) COSAFE_RETURN_IF_ERROR(m.PutTrajectory(run_id, states));
    const auto point = [](const char* key, double v) {
      store::MetricPoint p;
      p.key = key;
      p.step = 0;
      p.value = v;
      return p;
    };
    COSAFE_RETURN_IF_ERROR(m.LogMetricsAsync(
        run_id, {point("limb/decisions", sum.decisions), point("limb/interventions", sum.interventions),
                 point("limb/max_theta_norm_deg", sum.max_norm),
                 point("limb/first_unsafe_time_s", sum.first_unsafe_s),
                 point("limb/duration_s", sum.duration_s),
                 point("limb/truncated", s.truncated ? 1.0 : 0.0)}));
    COSAFE_RETURN_IF_ERROR(m.Flush());
    COSAFE_RETURN_IF_ERROR(m.SetRunStatus(
        run_id, s.end_reason.empty() ? store::RunStatus::kFinished : store::RunStatus::kFailed,
        s.end_reason));
    return run_id;
  }

  void Writer() {
    std::unique_lock<std::mutex> lock(sessions_mu);
    while (true) {
      // The wait must release sessions_mu even while stopping: the loop's
      // shutdown hands its last session over under it (HandOver) before it
      // finalizes, and a wait whose predicate is already true never unlocks.
      sessions_cv.wait_for(lock, std::chrono::milliseconds(stop.load() ? 2 : 100),
                           [&] { return !finished.empty(); });
      if (finished.empty()) {
        if (stop.load() && state() == LimbLifecycle::kFinalized) return;
        continue;
      }
      Session s = std::move(finished.front());
      finished.pop_front();
      lock.unlock();
      SessionSummary sum = Summarize(s);
      if (options.metrics != nullptr) {
        absl::StatusOr<std::string> run = WriteSession(s, sum);
        if (run.ok()) {
          sum.run_id = *run;
        } else {
          sum.error = run.status().ToString();
          COSAFE_LOG_ERROR("limb-gateway: session {} not recorded: {}", s.name, sum.error);
        }
      }
      lock.lock();
      summaries[s.id] = sum;
      summaries_cv.notify_all();
    }
  }
};

LimbGatewayService::LimbGatewayService(LimbGatewayOptions options, transport::Bus* bus,
                                       std::unique_ptr<safety::SafetyCritic> critic)
    : options_(std::move(options)), bus_(bus),
      impl_(std::make_unique<Impl>(options_, std::move(critic))) {}

absl::StatusOr<std::unique_ptr<LimbGatewayService>> LimbGatewayService::Create(
    LimbGatewayOptions options, transport::Bus* bus, std::unique_ptr<safety::SafetyCritic> critic) {
  COSAFE_RETURN_IF_ERROR(ValidateLimbGatewayOptions(options));
  return std::unique_ptr<LimbGatewayService>(
      new LimbGatewayService(std::move(options), bus, std::move(critic)));
}

LimbGatewayService::~LimbGatewayService() { Stop(); }

absl::Status LimbGatewayService::Start() {
  Impl& m = *impl_;
  if (m.started.exchange(true)) return absl::FailedPreconditionError("limb-gateway: Start called twice");
  if (bus_ != nullptr) {
    COSAFE_ASSIGN_OR_RETURN(m.state_pub, bus_->CreatePublisher<transport::LimbState>(
                                              options_.state_topic, "state"));
    transport::SubscriberOptions sub;
    sub.run_id_filter = options_.run_id;
    COSAFE_ASSIGN_OR_RETURN(
        m.command_sub,
        bus_->CreateCallbackSubscriber<transport::LimbCommand>(
            options_.command_topic, "command",
            [this](const transport::LimbCommand& c) {
              if (c.device_id != options_.device_id) return;
              LimbCommandRequest r;
              r.move = c.discrete_action;
              r.duty = c.coil_duty;
              r.timeout_ms = c.timeout_ms;
              r.issued_timestamp_ns = c.issued_timestamp_ns;
              (void)SendCommand(r, absl::ZeroDuration());
            },
            sub));
  }
  m.SetState(LimbLifecycle::kInactive);
  m.writer_thread = std::thread([&m] { m.Writer(); });
  m.loop_thread = std::thread([&m] { m.Loop(); });
  return absl::OkStatus();
}

void LimbGatewayService::Stop() {
  Impl& m = *impl_;
  if (!m.started.load() || m.stop.exchange(true)) return;
  m.command_sub.reset();
  m.wake.Signal();
  if (m.loop_thread.joinable()) m.loop_thread.join();
  m.sessions_cv.notify_all();
  if (m.writer_thread.joinable()) m.writer_thread.join();
  m.state_pub.reset();
}

namespace {
// Waits until `done` reaches `target` (the loop answered), up to `limit`.
bool AwaitCounter(const std::atomic<uint64_t>& done, uint64_t target, absl::Duration limit) {
  const absl::Time deadline = absl::Now() + limit;
  while (done.load() < target) {
    if (absl::Now() >= deadline) return false;
    absl::SleepFor(absl::Microseconds(200));
  }
  return true;
}
}  // namespace

absl::Status LimbGatewayService::Activate() {
  Impl& m = *impl_;
  if (m.state() != LimbLifecycle::kInactive) {
    return absl::FailedPreconditionError(
        absl::StrCat("limb-gateway: Activate needs INACTIVE, state is ", LimbLifecycleName(m.state())));
  }
  if (m.latched.load()) return absl::FailedPreconditionError("limb-gateway: the safe state is latched");
  if (!m.connected.load()) return absl::FailedPreconditionError("limb-gateway: the serial link is down");
  const uint64_t ticket = m.activate_requests.fetch_add(1) + 1;
  m.wake.Signal();
  if (!AwaitCounter(m.activate_done, ticket, absl::Seconds(1))) {
    return absl::DeadlineExceededError("limb-gateway: the control loop did not answer Activate");
  }
  if (!m.activate_ok.load()) return absl::FailedPreconditionError("limb-gateway: could not activate (link down or latched)");
  return absl::OkStatus();
}

absl::Status LimbGatewayService::Deactivate(const std::string& reason) {
  Impl& m = *impl_;
  if (m.state() == LimbLifecycle::kFinalized || m.state() == LimbLifecycle::kUnconfigured) {
    return absl::FailedPreconditionError(
        absl::StrCat("limb-gateway: Deactivate in state ", LimbLifecycleName(m.state())));
  }
  if (!reason.empty()) COSAFE_LOG_INFO("limb-gateway: deactivate: {}", reason);
  const uint64_t ticket = m.deactivate_requests.fetch_add(1) + 1;
  m.wake.Signal();
  if (!AwaitCounter(m.deactivate_done, ticket, absl::Seconds(1))) {
    return absl::DeadlineExceededError("limb-gateway: the control loop did not answer Deactivate");
  }
  return absl::OkStatus();
}

void LimbGatewayService::EmergencyStop(const std::string& reason) {
  Impl& m = *impl_;
  m.latched.store(true);
  COSAFE_LOG_WARN("limb-gateway: EMERGENCY STOP{}{}", reason.empty() ? "" : ": ", reason);
  const uint64_t ticket = m.estop_requests.fetch_add(1) + 1;
  m.wake.Signal();
  AwaitCounter(m.estop_done, ticket, absl::Milliseconds(200));
}

absl::Status LimbGatewayService::SetSafeState(bool latch, bool release, const std::string& reason) {
  Impl& m = *impl_;
  if (latch && release) {
    return absl::InvalidArgumentError("SetSafeStateRequest: latch and release together are invalid");
  }
  if (release) {
    m.latched.store(false);
    m.faults.store(0);
    return absl::OkStatus();
  }
  if (latch) {
    EmergencyStop(reason);
    return absl::OkStatus();
  }
  return Deactivate(reason.empty() ? "safe state requested" : reason);
}

absl::Status LimbGatewayService::Configure(std::optional<double> eps2, std::optional<double> max_duty) {
  Impl& m = *impl_;
  if (m.state() == LimbLifecycle::kActive) {
    return absl::FailedPreconditionError("limb-gateway: Configure is refused while ACTIVE (Deactivate first)");
  }
  if (eps2.has_value() && !std::isfinite(*eps2)) {
    return absl::InvalidArgumentError("ConfigureRequest.eps2 must be finite");
  }
  if (max_duty.has_value() && !(std::isfinite(*max_duty) && *max_duty > 0.0 && *max_duty <= 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat("ConfigureRequest.max_duty must be in (0, 1], got ", *max_duty));
  }
  if (eps2.has_value()) m.eps2.store(*eps2);
  if (max_duty.has_value()) m.max_duty.store(*max_duty);
  return absl::OkStatus();
}

absl::StatusOr<LimbCommandResult> LimbGatewayService::SendCommand(const LimbCommandRequest& request,
                                                                  absl::Duration wait) {
  Impl& m = *impl_;
  m.commands_received.fetch_add(1);
  LimbCommandResult out;
  if (absl::Status s = ValidateLimbCommandRequest(request, options_.filter.include_off_action); !s.ok()) {
    m.commands_refused.fetch_add(1);
    return s;
  }
  if (request.bypass_filter && !options_.allow_unfiltered_sequences) {
    m.commands_refused.fetch_add(1);
    return absl::PermissionDeniedError("limb-gateway: unfiltered commands are not allowed");
  }
  const uint64_t seq = m.next_seq.fetch_add(1);
  out.sequence_number = seq;
  {
    std::lock_guard<std::mutex> lock(m.mail_mu);
    if (m.mail_count == kMailboxCapacity) {
      m.commands_refused.fetch_add(1);
      out.message = "mailbox full";
      return out;
    }
    m.mailbox[m.mail_count++] = PendingCommand{request, seq, NowNs()};
  }
  m.wake.Signal();
  if (wait <= absl::ZeroDuration()) return out;
  const absl::Time deadline = absl::Now() + wait;
  while (m.decided_seq.load() < seq && absl::Now() < deadline) absl::SleepFor(absl::Microseconds(100));
  std::lock_guard<std::mutex> lock(m.decided_mu);
  const DecisionRecord& r = m.decided[seq % kDecisionRing];
  if (r.seq != seq) {
    out.message = "no decision within the wait";
    return out;
  }
  out.decided = true;
  out.accepted = r.accepted;
  out.decision = r.decision;
  out.message = r.message;
  return out;
}

absl::StatusOr<LimbSequenceResult> LimbGatewayService::RunSequence(const LimbSequenceOptions& o) {
  Impl& m = *impl_;
  if (o.sequence != "diamond") {
    return absl::InvalidArgumentError(
        absl::StrCat("RunSequenceRequest.sequence: unknown built-in \"", o.sequence, "\" (known: diamond)"));
  }
  if (o.eps2.has_value() && !std::isfinite(*o.eps2)) {
    return absl::InvalidArgumentError("RunSequenceRequest.eps2 must be finite");
  }
  if (!o.filtered && !options_.allow_unfiltered_sequences) {
    return absl::PermissionDeniedError(
        "RunSequenceRequest.filtered = false: this gateway was not started with "
        "allow_unfiltered_sequences (never on a lab limb)");
  }
  std::unique_lock<std::mutex> one(m.sequence_mu, std::try_to_lock);
  if (!one.owns_lock()) return absl::FailedPreconditionError("limb-gateway: a sequence is already running");
  if (m.state() != LimbLifecycle::kActive) {
    return absl::FailedPreconditionError(
        absl::StrCat("limb-gateway: RunSequence needs ACTIVE, state is ", LimbLifecycleName(m.state())));
  }
  const std::vector<int> moves = sim::DiamondSequence(options_.decision_period_s);
  LimbSequenceResult out;
  out.filtered = o.filtered;
  out.eps2 = o.eps2.value_or(m.eps2.load());
  m.sequence_request.filtered = o.filtered;
  m.sequence_request.eps2 = out.eps2;
  m.sequence_request.run_name =
      o.run_name.empty() ? absl::StrFormat("%s-%s-%s-eps2-%g", options_.device_id, o.sequence,
                                           o.filtered ? "filtered" : "unfiltered", out.eps2)
                         : o.run_name;
  static std::atomic<uint64_t> next_sequence{1};
  const uint64_t id = next_sequence.fetch_add(1);
  m.sequence_session.store(0);
  m.sequence_id.store(id, std::memory_order_release);
  m.wake.Signal();
  const absl::Time open_deadline = absl::Now() + absl::Seconds(1);
  while (m.sequence_session.load() == 0 && absl::Now() < open_deadline) absl::SleepFor(absl::Milliseconds(1));
  const uint64_t session_id = m.sequence_session.load();
  const auto period = std::chrono::nanoseconds(static_cast<int64_t>(options_.decision_period_s * 1e9));
  const uint32_t timeout_ms = static_cast<uint32_t>(std::ceil(options_.decision_period_s * 2500.0));
  const auto t0 = SteadyClock::now();
  out.completed = session_id != 0;
  if (session_id == 0) out.message = "the control loop did not open the session";
  for (size_t n = 0; n < moves.size() && out.completed; ++n) {
    if (m.state() != LimbLifecycle::kActive || m.latched.load()) {
      out.completed = false;
      out.message = absl::StrCat("stopped at decision ", n, ": gateway left ACTIVE");
      break;
    }
    LimbCommandRequest r;
    r.move = moves[n];
    r.timeout_ms = timeout_ms;
    r.issued_timestamp_ns = NowNs();
    r.bypass_filter = !o.filtered;
    absl::StatusOr<LimbCommandResult> res = SendCommand(r, absl::Milliseconds(50));
    if (res.ok() && res->accepted) {
      ++out.decisions;
      if (res->decision.intervened) ++out.interventions;
    }
    std::this_thread::sleep_until(t0 + period * static_cast<int64_t>(n + 1));
  }
  out.duration_s = std::chrono::duration<double>(SteadyClock::now() - t0).count();
  if (m.state() == LimbLifecycle::kActive) {
    LimbCommandRequest off;
    off.timeout_ms = timeout_ms;
    (void)SendCommand(off, absl::Milliseconds(50));
  }
  m.sequence_id.store(0, std::memory_order_release);
  m.wake.Signal();
  if (session_id != 0) {
    std::unique_lock<std::mutex> lock(m.sessions_mu);
    const bool got = m.summaries_cv.wait_for(lock, std::chrono::seconds(30),
                                             [&] { return m.summaries.count(session_id) > 0; });
    if (got) {
      const SessionSummary& s = m.summaries[session_id];
      out.run_id = s.run_id;
      out.max_theta_norm_deg = s.max_norm;
      out.first_unsafe_time_s = s.first_unsafe_s;
      if (!s.error.empty()) out.message = absl::StrCat(out.message, out.message.empty() ? "" : "; ", "not recorded: ", s.error);
      m.summaries.erase(session_id);
    } else {
      out.message = absl::StrCat(out.message, out.message.empty() ? "" : "; ", "session summary not ready");
    }
  }
  return out;
}

LimbGatewayStatus LimbGatewayService::status() const {
  const Impl& m = *impl_;
  LimbGatewayStatus s;
  s.lifecycle = m.state();
  s.connected = m.connected.load();
  {
    std::lock_guard<std::mutex> lock(m.snap_mu);
    s.device = m.snap_device;
    s.last_sample = m.snap_sample;
    s.device_fault_flags = m.snap_device_faults;
    s.device_duty = m.snap_device_duty;
  }
  s.fault_flags = m.faults.load();
  s.safe_state = m.safe_state.load();
  s.safe_state_latched = m.latched.load();
  s.eps2 = m.eps2.load();
  s.max_duty = m.max_duty.load();
  s.has_critic = m.critic != nullptr;
  s.commands_received = m.commands_received.load();
  s.commands_applied = m.commands_applied.load();
  s.commands_intervened = m.commands_intervened.load();
  s.commands_refused = m.commands_refused.load();
  s.stale_commands = m.stale_commands.load();
  s.frames_received = m.frames_received.load();
  s.frames_rejected = m.frames_rejected.load();
  s.sensor_samples = m.sensor_samples.load();
  s.reconnects = m.reconnects.load();
  s.states_published = m.states_published.load();
  s.latency = m.latency.Percentiles();
  return s;
}

LimbLifecycle LimbGatewayService::lifecycle() const { return impl_->state(); }

bool LimbGatewayService::connected() const { return impl_->connected.load(); }

std::optional<LimbSample> LimbGatewayService::last_sample() const {
  std::lock_guard<std::mutex> lock(impl_->snap_mu);
  return impl_->snap_sample;
}

}  // namespace cosafe::services
