#include "clients/limb_emulator/limb_emulator.h"

#include <fcntl.h>
#include <poll.h>
#include <sys/stat.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <climits>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <utility>

#include "absl/strings/str_cat.h"

namespace cosafe::limb {
namespace {

constexpr size_t kReadChunk = 512;
constexpr size_t kMaxReadPerTick = 64 * 1024;

absl::Status Invalid(const std::string& field, const std::string& what) {
  return absl::InvalidArgumentError(absl::StrCat("LimbEmulatorOptions.", field, " ", what));
}

absl::Status Errno(const std::string& what) {
  return absl::InternalError(absl::StrCat(what, ": ", std::strerror(errno)));
}

uint16_t Saturate16(uint32_t v) { return v > 0xFFFFu ? 0xFFFFu : static_cast<uint16_t>(v); }

// The bend sensor's reading as the firmware converts it (bend_sensor.h):
// int16 in 1/32 degree, theta_mdeg = raw * 125 / 4; beyond +-180° the
// firmware reports LIMB_SENSOR_BAD_DATA.
constexpr int32_t kSensorLsbPerDeg = 32;
constexpr int32_t kSensorMaxAbsMdeg = 180000;

int32_t SensorMilliDegrees(double deg) {
  const double raw = std::clamp(std::round(deg * kSensorLsbPerDeg), -32768.0, 32767.0);
  return static_cast<int32_t>(raw) * 125 / 4;
}

bool AllOff(const std::array<uint16_t, kLimbNumCoils>& d) {
  return std::all_of(d.begin(), d.end(), [](uint16_t v) { return v == 0; });
}

// Removes `link` only when it is still a symlink to `target`.
void RemoveLinkIfOurs(const std::string& link, const std::string& target) {
  if (link.empty() || target.empty()) return;
  char buf[PATH_MAX];
  const ssize_t n = ::readlink(link.c_str(), buf, sizeof buf - 1);
  if (n < 0) return;
  buf[n] = '\0';
  if (target == buf) ::unlink(link.c_str());
}

// Points `link` at `target` atomically (a temporary symlink renamed over it).
absl::Status PointLink(const std::string& link, const std::string& target) {
  const std::string tmp = absl::StrCat(link, ".tmp.", ::getpid());
  ::unlink(tmp.c_str());
  if (::symlink(target.c_str(), tmp.c_str()) != 0) return Errno(absl::StrCat("symlink ", tmp));
  if (::rename(tmp.c_str(), link.c_str()) != 0) {
    absl::Status status = Errno(absl::StrCat("rename ", tmp, " -> ", link));
    ::unlink(tmp.c_str());
    return status;
  }
  return absl::OkStatus();
}

}  // namespace

LimbGuardConfig DefaultGuardConfig() {
  LimbGuardConfig config;
  LimbGuardDefaultConfig(&config);
  return config;
}

absl::Status ValidateLimbEmulatorOptions(const LimbEmulatorOptions& o) {
  if (o.sensor_period_ms < 1 || o.sensor_period_ms > 1000) {
    return Invalid("sensor_period_ms", absl::StrCat("must be in 1..1000 ms, got ", o.sensor_period_ms));
  }
  if (o.status_period_ms < o.sensor_period_ms || o.status_period_ms % o.sensor_period_ms != 0) {
    return Invalid("status_period_ms",
                   absl::StrCat("must be a positive multiple of sensor_period_ms (",
                                o.sensor_period_ms, " ms), got ", o.status_period_ms));
  }
  if (o.guard.command_timeout_ms < 1) {
    return Invalid("guard.command_timeout_ms", "must be >= 1 ms, got 0");
  }
  if (o.guard.max_duty_permille > kLimbDutyFull) {
    return Invalid("guard.max_duty_permille",
                   absl::StrCat("must be <= 1000, got ", o.guard.max_duty_permille));
  }
  if (o.guard.max_on_time_ms < 100 || o.guard.max_on_time_ms % 100 != 0 ||
      o.guard.max_on_time_ms / 100 > 0xFFFFu) {
    return Invalid("guard.max_on_time_ms",
                   absl::StrCat("must be a multiple of 100 ms in 100..6553500, got ",
                                o.guard.max_on_time_ms));
  }
  if (!o.link_path.empty()) {
    const std::filesystem::path link(o.link_path);
    std::error_code ec;
    const std::filesystem::path dir =
        link.has_parent_path() ? link.parent_path() : std::filesystem::path(".");
    if (!std::filesystem::is_directory(dir, ec)) {
      return Invalid("link_path", absl::StrCat("'", o.link_path, "': directory '", dir.string(),
                                               "' does not exist"));
    }
    const auto st = std::filesystem::symlink_status(link, ec);
    if (std::filesystem::exists(st) && !std::filesystem::is_symlink(st)) {
      return Invalid("link_path",
                     absl::StrCat("'", o.link_path, "' exists and is not a symlink"));
    }
  }
  if (!o.initial_state.empty()) {
    if (o.initial_state.size() != static_cast<size_t>(sim::SoftLimb::kStateDim)) {
      return Invalid("initial_state", absl::StrCat("must be empty or have ", sim::SoftLimb::kStateDim,
                                                   " values, got ", o.initial_state.size()));
    }
    for (size_t i = 0; i < o.initial_state.size(); ++i) {
      if (!std::isfinite(o.initial_state[i])) {
        return Invalid(absl::StrCat("initial_state[", i, "]"), "must be finite");
      }
    }
  }
  if (o.sensor_fault > LIMB_SENSOR_BAD_DATA) {
    return Invalid("sensor_fault", absl::StrCat("must be 0..2 (LimbSensorStatus), got ",
                                                static_cast<int>(o.sensor_fault)));
  }
  if (!(o.rx_noise_probability >= 0.0 && o.rx_noise_probability <= 1.0)) {
    return Invalid("rx_noise_probability",
                   absl::StrCat("must be in [0, 1], got ", o.rx_noise_probability));
  }
  if (!(o.tx_noise_probability >= 0.0 && o.tx_noise_probability <= 1.0)) {
    return Invalid("tx_noise_probability",
                   absl::StrCat("must be in [0, 1], got ", o.tx_noise_probability));
  }
  if (o.tx_buffer_bytes < kLimbMaxFrame) {
    return Invalid("tx_buffer_bytes",
                   absl::StrCat("must be >= ", kLimbMaxFrame, " bytes, got ", o.tx_buffer_bytes));
  }
  if (o.max_catch_up_ms < o.sensor_period_ms) {
    return Invalid("max_catch_up_ms", absl::StrCat("must be >= sensor_period_ms (",
                                                   o.sensor_period_ms, " ms), got ",
                                                   o.max_catch_up_ms));
  }
  return absl::OkStatus();
}

LimbEmulator::LimbEmulator(const LimbEmulatorOptions& options)
    : options_(options),
      period_(std::chrono::milliseconds(options.sensor_period_ms)),
      status_every_ticks_(options.status_period_ms / options.sensor_period_ms),
      sensor_fault_(options.sensor_fault),
      action_(Eigen::VectorXd::Zero(4)),
      rx_noise_(core::RandomStream::ForStream(options.noise_seed, 1)),
      tx_noise_(core::RandomStream::ForStream(options.noise_seed, 2)) {}

absl::StatusOr<std::unique_ptr<LimbEmulator>> LimbEmulator::Create(
    const LimbEmulatorOptions& options) {
  if (absl::Status s = ValidateLimbEmulatorOptions(options); !s.ok()) return s;
  sim::SoftLimbOptions physics = options.physics;
  physics.action_mode = sim::SoftLimbActionMode::kContinuous;
  physics.sensor_period_s = options.sensor_period_ms / 1000.0;
  physics.decision_period_s = physics.sensor_period_s;
  physics.terminate_on_unsafe = false;
  physics.max_steps = INT_MAX;
  physics.hardware_like = options.hardware_like;
  physics.hardware_seed = options.hardware_seed;
  auto limb = sim::SoftLimb::Create(physics);
  if (!limb.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("LimbEmulatorOptions.physics: ", limb.status().message()));
  }
  std::unique_ptr<LimbEmulator> emulator(new LimbEmulator(options));
  emulator->limb_ = std::move(*limb);
  if (absl::Status s = emulator->limb_->Reset(options.reset_seed, &emulator->observation_); !s.ok()) {
    return s;
  }
  if (!options.initial_state.empty()) {
    const Eigen::VectorXd state = Eigen::Map<const Eigen::VectorXd>(
        options.initial_state.data(), static_cast<Eigen::Index>(options.initial_state.size()));
    if (absl::Status s = emulator->limb_->SetState(state, &emulator->observation_); !s.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("LimbEmulatorOptions.initial_state: ", s.message()));
    }
  }
  std::lock_guard<std::mutex> lock(emulator->mu_);
  if (absl::Status s = emulator->OpenPortLocked(); !s.ok()) return s;
  emulator->plugged_ = true;
  emulator->PowerOnLocked(LIMB_RESET_POWER_ON);
  return emulator;
}

LimbEmulator::~LimbEmulator() { Stop(); }

absl::Status LimbEmulator::OpenPortLocked() {
  UniqueFd master(::posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK));
  if (!master) return Errno("posix_openpt");
  if (::grantpt(master.get()) != 0) return Errno("grantpt");
  if (::unlockpt(master.get()) != 0) return Errno("unlockpt");
  char name[128];
  if (::ptsname_r(master.get(), name, sizeof name) != 0) return Errno("ptsname_r");
  struct termios tio;
  if (::tcgetattr(master.get(), &tio) != 0) return Errno("tcgetattr(pty master)");
  ::cfmakeraw(&tio);
  if (::tcsetattr(master.get(), TCSANOW, &tio) != 0) return Errno("tcsetattr(pty master)");
  {
    // Opening and closing the slave once sets it raw and leaves the master
    // in the "no host" state (POLLHUP) until a gateway opens it.
    UniqueFd slave(::open(name, O_RDWR | O_NOCTTY | O_NONBLOCK));
    if (!slave) return Errno(absl::StrCat("open ", name));
    if (::tcgetattr(slave.get(), &tio) != 0) return Errno("tcgetattr(pty slave)");
    ::cfmakeraw(&tio);
    if (::tcsetattr(slave.get(), TCSANOW, &tio) != 0) return Errno("tcsetattr(pty slave)");
  }
  if (!options_.link_path.empty()) {
    if (absl::Status s = PointLink(options_.link_path, name); !s.ok()) return s;
  }
  master_ = std::move(master);
  pty_path_ = name;
  host_connected_ = false;
  tx_pending_.clear();
  return absl::OkStatus();
}

void LimbEmulator::ClosePortLocked() {
  RemoveLinkIfOurs(options_.link_path, pty_path_);
  master_.reset();
  pty_path_.clear();
  host_connected_ = false;
  tx_pending_.clear();
}

void LimbEmulator::AccumulateDecoderLocked() {
  decoder_base_.frames_ok += decoder_.frames_ok;
  decoder_base_.frames_rejected += decoder_.rejected;
  decoder_base_.cobs_errors += decoder_.cobs_errors;
  decoder_base_.length_errors += decoder_.length_errors;
  decoder_base_.crc_errors += decoder_.crc_errors;
  decoder_base_.version_errors += decoder_.version_errors;
  decoder_base_.type_errors += decoder_.type_errors;
  decoder_base_.range_errors += decoder_.range_errors;
  decoder_base_.overflows += decoder_.overflows;
  LimbDecoderInit(&decoder_);
}

void LimbEmulator::PowerOnLocked(uint8_t cause) {
  AccumulateDecoderLocked();
  LimbGuardInit(&guard_, &options_.guard);
  tx_seq_ = 0;
  reset_cause_ = cause;
  rejected_at_last_status_ = 0;
  pending_status_replies_ = 0;
  sensor_status_ = LIMB_SENSOR_NO_ANSWER;
  power_on_tick_ = tick_index_;
  tx_pending_.clear();
  ++counters_.power_ons;
}

void LimbEmulator::SetTickObserver(TickObserver observer) {
  std::lock_guard<std::mutex> lock(mu_);
  observer_ = std::move(observer);
}

absl::Status LimbEmulator::Start() {
  std::lock_guard<std::mutex> lock(mu_);
  if (started_ || stopped_) {
    return absl::FailedPreconditionError("LimbEmulator::Start: already started or stopped");
  }
  started_ = true;
  next_deadline_ = Clock::now();
  thread_ = std::thread([this] { Run(); });
  return absl::OkStatus();
}

void LimbEmulator::Stop() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopped_) return;
    stop_ = true;
    stopped_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
  std::lock_guard<std::mutex> lock(mu_);
  ClosePortLocked();
  plugged_ = false;
}

absl::Status LimbEmulator::Unplug() {
  std::lock_guard<std::mutex> lock(mu_);
  if (stopped_) return absl::FailedPreconditionError("LimbEmulator::Unplug: stopped");
  if (!plugged_) return absl::FailedPreconditionError("LimbEmulator::Unplug: already unplugged");
  ClosePortLocked();
  plugged_ = false;
  NoteAppliedLocked({}, Clock::now(), 0);
  return absl::OkStatus();
}

absl::Status LimbEmulator::Replug() {
  std::lock_guard<std::mutex> lock(mu_);
  if (stopped_) return absl::FailedPreconditionError("LimbEmulator::Replug: stopped");
  if (plugged_) return absl::FailedPreconditionError("LimbEmulator::Replug: already plugged");
  if (absl::Status s = OpenPortLocked(); !s.ok()) return s;
  plugged_ = true;
  PowerOnLocked(LIMB_RESET_POWER_ON);
  return absl::OkStatus();
}

absl::Status LimbEmulator::ResetDevice(uint8_t cause) {
  if (cause > LIMB_RESET_UNKNOWN) {
    return absl::InvalidArgumentError(
        absl::StrCat("ResetDevice: cause must be 0..4 (LimbResetCause), got ", static_cast<int>(cause)));
  }
  std::lock_guard<std::mutex> lock(mu_);
  if (stopped_ || !plugged_) {
    return absl::FailedPreconditionError("LimbEmulator::ResetDevice: not plugged");
  }
  PowerOnLocked(cause);
  NoteAppliedLocked({}, Clock::now(), 0);
  return absl::OkStatus();
}

absl::Status LimbEmulator::SetSensorFault(uint8_t sensor_status) {
  if (sensor_status > LIMB_SENSOR_BAD_DATA) {
    return absl::InvalidArgumentError(absl::StrCat(
        "SetSensorFault: sensor_status must be 0..2 (LimbSensorStatus), got ",
        static_cast<int>(sensor_status)));
  }
  std::lock_guard<std::mutex> lock(mu_);
  sensor_fault_ = sensor_status;
  return absl::OkStatus();
}

void LimbEmulator::Run() {
  std::unique_lock<std::mutex> lock(mu_);
  const auto max_lag = std::chrono::milliseconds(options_.max_catch_up_ms);
  while (!stop_) {
    if (cv_.wait_until(lock, next_deadline_, [this] { return stop_; })) break;
    const Clock::time_point now = Clock::now();
    if (now - next_deadline_ > max_lag) {
      const auto missed = static_cast<uint64_t>((now - next_deadline_ - max_lag) / period_) + 1;
      next_deadline_ += period_ * static_cast<int64_t>(missed);
      tick_index_ += missed;
      counters_.skipped_ticks += missed;
    }
    while (!stop_ && next_deadline_ <= Clock::now()) {
      const Clock::time_point tick_time = Clock::now();
      if (tick_time - next_deadline_ >= period_) ++counters_.late_ticks;
      TickLocked(tick_time);
      next_deadline_ += period_;
      if (observer_) {
        LimbEmulatorTick tick;
        tick.time = tick_time;
        tick.plugged = plugged_;
        tick.device_time_ms =
            plugged_ ? static_cast<uint32_t>((tick_index_ - 1 - power_on_tick_) *
                                             options_.sensor_period_ms)
                     : 0;
        const Eigen::VectorXd state = limb_->State();
        tick.theta_deg = {state[0], state[1]};
        tick.applied = applied_;
        TickObserver observer = observer_;
        lock.unlock();
        observer(tick);
        lock.lock();
      }
    }
  }
}

bool LimbEmulator::PollHostLocked() {
  struct pollfd p = {master_.get(), POLLIN, 0};
  const bool present = ::poll(&p, 1, 0) >= 0 && (p.revents & (POLLHUP | POLLERR | POLLNVAL)) == 0;
  if (!present) {
    // No reader: what was queued for the slave would reach the next
    // gateway as stale data, so discard it (the CDC port drops it too).
    ::tcflush(master_.get(), TCIOFLUSH);
    tx_pending_.clear();
  }
  host_connected_ = present;
  return present;
}

void LimbEmulator::ReadHostLocked(uint32_t device_ms) {
  uint8_t buf[kReadChunk];
  size_t total = 0;
  while (total < kMaxReadPerTick) {
    const ssize_t n = ::read(master_.get(), buf, sizeof buf);
    if (n <= 0) break;  // EAGAIN (nothing more), EIO (the host closed)
    total += static_cast<size_t>(n);
    counters_.rx_bytes += static_cast<uint64_t>(n);
    for (ssize_t i = 0; i < n; ++i) {
      uint8_t byte = buf[i];
      if (options_.rx_noise_probability > 0 && rx_noise_.Bernoulli(options_.rx_noise_probability)) {
        byte ^= static_cast<uint8_t>(1u << rx_noise_.UniformInt(8));
        ++counters_.rx_noise_flips;
      }
      LimbMessage message;
      if (LimbDecoderPush(&decoder_, byte, &message) == 1) HandleMessageLocked(message, device_ms);
    }
  }
}

void LimbEmulator::HandleMessageLocked(const LimbMessage& message, uint32_t device_ms) {
  switch (message.type) {
    case LIMB_MSG_HELLO: {
      ++counters_.hellos;
      LimbGuardAllOff(&guard_);
      LimbMessage reply{};
      reply.type = LIMB_MSG_DEVICE_INFO;
      LimbDeviceInfoMsg& info = reply.body.device_info;
      info.fw_major = options_.firmware_version[0];
      info.fw_minor = options_.firmware_version[1];
      info.fw_patch = options_.firmware_version[2];
      info.protocol_version = kLimbProtocolVersion;
      info.nonce = message.body.hello.nonce;
      info.device_id = options_.device_id;
      info.sensor_period_ms = options_.sensor_period_ms;
      info.command_timeout_ms = options_.guard.command_timeout_ms;
      info.max_duty_permille = options_.guard.max_duty_permille;
      info.max_on_time_100ms = static_cast<uint16_t>(options_.guard.max_on_time_ms / 100);
      info.reset_cause = reset_cause_;
      SendLocked(&reply);
      ++counters_.device_info_frames;
      break;
    }
    case LIMB_MSG_COMMAND:
      ++counters_.commands;
      LimbGuardCommand(&guard_, &message.body.command, message.seq, device_ms);
      record_.last_command_time = Clock::now();
      record_.last_command_device_ms = device_ms;
      break;
    case LIMB_MSG_HEARTBEAT:
      ++counters_.heartbeats;
      ++pending_status_replies_;
      break;
    default:
      ++counters_.unexpected_messages;
      break;
  }
}

void LimbEmulator::SendLocked(LimbMessage* message) {
  message->seq = tx_seq_++;
  uint8_t frame[kLimbMaxFrame];
  const size_t n = LimbEncode(message, frame, sizeof frame);
  if (n == 0 || !host_connected_ || tx_pending_.size() + n > options_.tx_buffer_bytes) {
    ++counters_.tx_dropped;
    return;
  }
  for (size_t i = 0; i < n; ++i) {
    if (options_.tx_noise_probability > 0 && tx_noise_.Bernoulli(options_.tx_noise_probability)) {
      frame[i] ^= static_cast<uint8_t>(1u << tx_noise_.UniformInt(8));
      ++counters_.tx_noise_flips;
    }
  }
  tx_pending_.append(reinterpret_cast<const char*>(frame), n);
}

void LimbEmulator::SendStatusLocked(uint32_t device_ms) {
  LimbMessage message{};
  message.type = LIMB_MSG_STATUS;
  LimbStatusMsg& status = message.body.status;
  LimbGuardStatus(&guard_, device_ms, &status);
  status.device_time_ms = device_ms;
  for (int c = 0; c < kLimbNumCoils; ++c) status.duty_permille[c] = applied_[c];
  status.rx_rejected = Saturate16(decoder_.rejected);
  if (decoder_.rejected != rejected_at_last_status_) status.fault_flags |= LIMB_DEV_FAULT_RX_ERROR;
  if (sensor_status_ != LIMB_SENSOR_OK) status.fault_flags |= LIMB_DEV_FAULT_SENSOR;
  if (reset_cause_ == LIMB_RESET_WATCHDOG) status.fault_flags |= LIMB_DEV_FAULT_WATCHDOG_RESET;
  rejected_at_last_status_ = decoder_.rejected;
  SendLocked(&message);
  ++counters_.status_frames;
}

void LimbEmulator::BendSensorSampleLocked(uint32_t device_ms, LimbSensorMsg* out) const {
  out->device_time_ms = device_ms;
  out->theta_x_mdeg = 0;
  out->theta_y_mdeg = 0;
  out->sensor_status = sensor_fault_;
  if (sensor_fault_ != LIMB_SENSOR_OK) return;
  const int32_t x = SensorMilliDegrees(observation_[0]);
  const int32_t y = SensorMilliDegrees(observation_[1]);
  if (std::abs(x) > kSensorMaxAbsMdeg || std::abs(y) > kSensorMaxAbsMdeg) {
    out->sensor_status = LIMB_SENSOR_BAD_DATA;
    return;
  }
  out->theta_x_mdeg = x;
  out->theta_y_mdeg = y;
}

void LimbEmulator::FlushTxLocked() {
  while (!tx_pending_.empty()) {
    const ssize_t n = ::write(master_.get(), tx_pending_.data(), tx_pending_.size());
    if (n <= 0) break;  // EAGAIN: the reader is slow; EIO: it left (next tick sees it)
    counters_.tx_bytes += static_cast<uint64_t>(n);
    tx_pending_.erase(0, static_cast<size_t>(n));
  }
}

void LimbEmulator::StepLimbLocked(const std::array<uint16_t, kLimbNumCoils>& duties) {
  for (int c = 0; c < kLimbNumCoils; ++c) action_[c] = duties[c] / 1000.0;
  if (limb_->Step(action_, &step_).ok()) {
    observation_ = step_.observation;
    if (step_.truncated) (void)limb_->SetState(limb_->State(), &observation_);
  }
}

void LimbEmulator::NoteAppliedLocked(const std::array<uint16_t, kLimbNumCoils>& duties,
                                     Clock::time_point now, uint32_t device_ms) {
  if (!AllOff(applied_) && AllOff(duties)) {
    record_.last_all_off_time = now;
    record_.last_all_off_device_ms = device_ms;
  }
  applied_ = duties;
}

void LimbEmulator::TickLocked(Clock::time_point now) {
  ++counters_.ticks;
  const uint64_t device_tick = tick_index_ - power_on_tick_;
  ++tick_index_;
  if (!plugged_) {
    NoteAppliedLocked({}, now, 0);
    StepLimbLocked(applied_);
    return;
  }
  const auto device_ms = static_cast<uint32_t>(device_tick * options_.sensor_period_ms);
  const bool host = PollHostLocked();
  if (host) ReadHostLocked(device_ms);

  // The firmware's first sample is one period after power-on; until then
  // the sensor status is "no answer" and the coils are held off.
  const bool sample = device_tick > 0;
  LimbMessage sensor{};
  if (sample) {
    sensor.type = LIMB_MSG_SENSOR;
    BendSensorSampleLocked(device_ms, &sensor.body.sensor);
    sensor_status_ = sensor.body.sensor.sensor_status;
  }
  std::array<uint16_t, kLimbNumCoils> duties{};
  LimbGuardTick(&guard_, device_ms, duties.data());
  if (sensor_status_ != LIMB_SENSOR_OK) duties = {};
  NoteAppliedLocked(duties, now, device_ms);

  for (; pending_status_replies_ > 0; --pending_status_replies_) SendStatusLocked(device_ms);
  if (sample) {
    SendLocked(&sensor);
    ++counters_.sensor_frames;
    if (device_tick % status_every_ticks_ == 0) SendStatusLocked(device_ms);
  }
  if (host) FlushTxLocked();
  StepLimbLocked(applied_);
}

LimbEmulatorSnapshot LimbEmulator::Snapshot() const {
  std::lock_guard<std::mutex> lock(mu_);
  LimbEmulatorSnapshot s = record_;
  s.plugged = plugged_;
  s.host_connected = host_connected_;
  s.pty_path = pty_path_;
  s.device_time_ms =
      plugged_ && tick_index_ > power_on_tick_
          ? static_cast<uint32_t>((tick_index_ - 1 - power_on_tick_) * options_.sensor_period_ms)
          : 0;
  s.reset_cause = reset_cause_;
  s.applied = applied_;
  const Eigen::VectorXd state = limb_->State();
  for (int i = 0; i < sim::SoftLimb::kStateDim; ++i) s.true_state[i] = state[i];
  s.theta_norm_deg = limb_->ThetaNormDeg();
  s.counters = counters_;
  LimbEmulatorCounters& c = s.counters;
  c.frames_ok = decoder_base_.frames_ok + decoder_.frames_ok;
  c.frames_rejected = decoder_base_.frames_rejected + decoder_.rejected;
  c.cobs_errors = decoder_base_.cobs_errors + decoder_.cobs_errors;
  c.length_errors = decoder_base_.length_errors + decoder_.length_errors;
  c.crc_errors = decoder_base_.crc_errors + decoder_.crc_errors;
  c.version_errors = decoder_base_.version_errors + decoder_.version_errors;
  c.type_errors = decoder_base_.type_errors + decoder_.type_errors;
  c.range_errors = decoder_base_.range_errors + decoder_.range_errors;
  c.overflows = decoder_base_.overflows + decoder_.overflows;
  return s;
}

std::string LimbEmulator::pty_path() const {
  std::lock_guard<std::mutex> lock(mu_);
  return pty_path_;
}

std::array<uint16_t, kLimbNumCoils> LimbEmulator::AppliedDuties() const {
  std::lock_guard<std::mutex> lock(mu_);
  return applied_;
}

double LimbEmulator::ThetaNormDeg() const {
  std::lock_guard<std::mutex> lock(mu_);
  return limb_->ThetaNormDeg();
}

LimbEmulatorCounters LimbEmulator::counters() const { return Snapshot().counters; }

}  // namespace cosafe::limb
