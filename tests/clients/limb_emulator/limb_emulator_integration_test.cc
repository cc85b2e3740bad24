// The emulator from the host's side of the pty, in real time, as the limb
// gateway sees it: DEVICE_INFO, the 50 Hz SENSOR stream, a held COMMAND that
// bends the simulated limb past 30°, the firmware's command timeout, USB
// unplug/replug and line noise. Independent checks: the protocol is decoded
// by the test's own LimbDecoder, and the limb's motion is replayed offline on
// a second SoftLimb from the duties the emulator applied.
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <climits>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "clients/limb_emulator/limb_emulator.h"
#include "gtest/gtest.h"
#include "libs/sim/soft_limb.h"
#include "tests/clients/limb_emulator/limb_test_host.h"

namespace cosafe::limb {
namespace {

using testing::TestHost;
using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

class LimbEmulatorIntegrationTest : public ::testing::Test {
 protected:
  void SetUp() override {
    char tmpl[] = "/tmp/limb_emulator_it_XXXXXX";
    const char* dir = ::mkdtemp(tmpl);
    ASSERT_NE(dir, nullptr);
    dir_ = dir;
    options_.link_path = dir_ + "/limb0";
    options_.hardware_seed = 3;
    options_.reset_seed = 11;
    options_.device_id = 0xC0FFEE;
  }
  void TearDown() override {
    if (emulator_) emulator_->Stop();
    std::filesystem::remove_all(dir_);
  }
  void StartEmulator(LimbEmulator::TickObserver observer = nullptr) {
    auto emulator = LimbEmulator::Create(options_);
    ASSERT_TRUE(emulator.ok()) << emulator.status();
    emulator_ = std::move(*emulator);
    if (observer) emulator_->SetTickObserver(std::move(observer));
    ASSERT_TRUE(emulator_->Start().ok());
  }
  // Opens the link, says HELLO and waits for the DEVICE_INFO echoing `nonce`.
  void Connect(TestHost* host, uint32_t nonce, LimbDeviceInfoMsg* info = nullptr) {
    ASSERT_TRUE(host->Open(options_.link_path)) << options_.link_path;
    const size_t from = host->received().size();
    ASSERT_TRUE(host->SendHello(nonce));
    int index = -1;
    ASSERT_TRUE(host->PumpUntil(
        [&] {
          index = host->Find(LIMB_MSG_DEVICE_INFO, from);
          return index >= 0;
        },
        milliseconds(1000)));
    EXPECT_EQ(host->received()[index].message.body.device_info.nonce, nonce);
    if (info) *info = host->received()[index].message.body.device_info;
  }

  static double SensorNorm(const LimbSensorMsg& s) {
    return std::hypot(s.theta_x_mdeg / 1000.0, s.theta_y_mdeg / 1000.0);
  }

  std::string dir_;
  LimbEmulatorOptions options_;
  std::unique_ptr<LimbEmulator> emulator_;
};

TEST_F(LimbEmulatorIntegrationTest, HelloAnswersDeviceInfo) {
  StartEmulator();
  TestHost host;
  LimbDeviceInfoMsg info{};
  Connect(&host, 0x12345678u, &info);
  EXPECT_EQ(info.fw_major, 1);
  EXPECT_EQ(info.fw_minor, 0);
  EXPECT_EQ(info.fw_patch, 0);
  EXPECT_EQ(info.protocol_version, kLimbProtocolVersion);
  EXPECT_EQ(info.device_id, 0xC0FFEEu);
  EXPECT_EQ(info.sensor_period_ms, 20);
  EXPECT_EQ(info.command_timeout_ms, 200);
  EXPECT_EQ(info.max_duty_permille, 900);
  EXPECT_EQ(info.max_on_time_100ms, 150);
  EXPECT_EQ(info.reset_cause, LIMB_RESET_POWER_ON);
  EXPECT_EQ(host.decoder().rejected, 0u);
  const LimbEmulatorSnapshot s = emulator_->Snapshot();
  EXPECT_TRUE(s.host_connected);
  EXPECT_EQ(s.counters.hellos, 1u);
  EXPECT_EQ(s.counters.device_info_frames, 1u);
  EXPECT_EQ(s.counters.frames_rejected, 0u);
}

TEST_F(LimbEmulatorIntegrationTest, SensorStreamIsFiftyHertz) {
  StartEmulator();
  TestHost host;
  Connect(&host, 1);
  const size_t from = host.received().size();
  host.Pump(milliseconds(2000));
  std::vector<uint32_t> times;
  int status = 0;
  for (size_t i = from; i < host.received().size(); ++i) {
    const LimbMessage& m = host.received()[i].message;
    if (m.type == LIMB_MSG_SENSOR) {
      times.push_back(m.body.sensor.device_time_ms);
      EXPECT_EQ(m.body.sensor.sensor_status, LIMB_SENSOR_OK);
      EXPECT_LT(SensorNorm(m.body.sensor), 10.0);  // the limb rests near upright
    }
    if (m.type == LIMB_MSG_STATUS) ++status;
  }
  EXPECT_NEAR(static_cast<double>(times.size()), 100.0, 10.0);
  EXPECT_NEAR(status, 20, 3);
  for (size_t i = 1; i < times.size(); ++i) EXPECT_EQ(times[i] - times[i - 1], 20u) << i;
  EXPECT_EQ(host.decoder().rejected, 0u);
  EXPECT_EQ(emulator_->counters().skipped_ticks, 0u);
}

// u1 (up + right) at full duty, capped by the firmware to 900 permille and
// refreshed every 100 ms, bends the limb past 30° towards +x, +y; when the
// commands stop, the firmware's 200 ms timeout turns every coil off.
TEST_F(LimbEmulatorIntegrationTest, HeldCommandBendsTheLimbAndTheTimeoutStopsIt) {
  std::mutex log_mu;
  std::vector<std::array<uint16_t, 4>> applied_log;
  std::vector<std::array<double, 2>> theta_log;
  StartEmulator([&](const LimbEmulatorTick& tick) {
    std::lock_guard<std::mutex> lock(log_mu);
    applied_log.push_back(tick.applied);
    theta_log.push_back(tick.theta_deg);
  });
  TestHost host;
  Connect(&host, 2);

  const Clock::time_point start = Clock::now();
  Clock::time_point next_command = start;
  double norm = 0.0;
  LimbSensorMsg last_sensor{};
  size_t scanned = 0;
  while (norm <= 30.0 && Clock::now() - start < std::chrono::seconds(8)) {
    if (Clock::now() >= next_command) {
      ASSERT_TRUE(host.SendCommand(1000, 0, 0, 1000, 200));
      next_command += milliseconds(100);
    }
    host.Pump(milliseconds(10));
    for (; scanned < host.received().size(); ++scanned) {
      const LimbMessage& m = host.received()[scanned].message;
      if (m.type == LIMB_MSG_SENSOR) {
        last_sensor = m.body.sensor;
        norm = SensorNorm(last_sensor);
      }
    }
  }
  const double bend_s = std::chrono::duration<double>(Clock::now() - start).count();
  ASSERT_GT(norm, 30.0) << "after " << bend_s << " s";
  EXPECT_LT(bend_s, 6.0);
  EXPECT_GT(last_sensor.theta_x_mdeg, 0);
  EXPECT_GT(last_sensor.theta_y_mdeg, 0);
  RecordProperty("bend_past_30deg_s", std::to_string(bend_s));
  std::printf("bent past 30 deg after %.2f s\n", bend_s);
  EXPECT_EQ(emulator_->AppliedDuties(), (std::array<uint16_t, 4>{900, 0, 0, 900}));
  const int status_index = host.Find(LIMB_MSG_STATUS, host.received().size() > 20 ? host.received().size() - 20 : 0);
  ASSERT_GE(status_index, 0);
  const LimbStatusMsg& on_status = host.received()[status_index].message.body.status;
  EXPECT_EQ(on_status.duty_permille[0], 900);
  EXPECT_EQ(on_status.duty_permille[3], 900);
  EXPECT_NE(on_status.fault_flags & LIMB_DEV_FAULT_DUTY_CAPPED, 0);
  EXPECT_EQ(on_status.fault_flags & LIMB_DEV_FAULT_COMMAND_TIMEOUT, 0);

  // One last command, then only heartbeats (they keep nothing on).
  host.Pump(milliseconds(0));
  uint32_t device_ms_at_write = 0;
  for (const auto& r : host.received()) {
    if (r.message.type == LIMB_MSG_SENSOR) device_ms_at_write = r.message.body.sensor.device_time_ms;
  }
  const Clock::time_point last_write = Clock::now();
  ASSERT_TRUE(host.SendCommand(1000, 0, 0, 1000, 200));
  const size_t after = host.received().size();
  int off_index = -1;
  ASSERT_TRUE(host.PumpUntil(
      [&] {
        host.SendHeartbeat(0);
        for (size_t i = after; i < host.received().size(); ++i) {
          const LimbMessage& m = host.received()[i].message;
          if (m.type == LIMB_MSG_STATUS && m.body.status.duty_permille[0] == 0 &&
              m.body.status.duty_permille[3] == 0) {
            off_index = static_cast<int>(i);
            return true;
          }
        }
        return false;
      },
      milliseconds(1000)));
  const LimbStatusMsg& off = host.received()[off_index].message.body.status;
  for (int c = 0; c < 4; ++c) EXPECT_EQ(off.duty_permille[c], 0) << c;
  EXPECT_NE(off.fault_flags & LIMB_DEV_FAULT_COMMAND_TIMEOUT, 0);
  // Applied at the next tick (<= one period after the write), off 200 ms later.
  EXPECT_LE(off.device_time_ms - device_ms_at_write, 200u + 2 * 20u);
  EXPECT_GE(off.device_time_ms - device_ms_at_write, 200u);

  const LimbEmulatorSnapshot s = emulator_->Snapshot();
  EXPECT_EQ(s.applied, (std::array<uint16_t, 4>{0, 0, 0, 0}));
  ASSERT_TRUE(s.last_all_off_time.has_value());
  ASSERT_TRUE(s.last_command_time.has_value());
  EXPECT_EQ(s.last_all_off_device_ms - s.last_command_device_ms, 200u);
  const double off_after_write_ms =
      std::chrono::duration<double, std::milli>(*s.last_all_off_time - last_write).count();
  RecordProperty("all_off_after_last_command_ms", std::to_string(off_after_write_ms));
  std::printf("all coils off %.1f ms after the last command was written\n", off_after_write_ms);
  EXPECT_LE(off_after_write_ms, 200.0 + 20.0 + 30.0);  // + scheduling slack
  EXPECT_GE(off_after_write_ms, 190.0);

  // Replay: a second SoftLimb driven by the applied duties moves the same way.
  emulator_->Stop();
  std::lock_guard<std::mutex> lock(log_mu);
  ASSERT_GT(applied_log.size(), 50u);
  sim::SoftLimbOptions physics;
  physics.action_mode = sim::SoftLimbActionMode::kContinuous;
  physics.sensor_period_s = 0.02;
  physics.decision_period_s = 0.02;
  physics.terminate_on_unsafe = false;
  physics.max_steps = INT_MAX;
  physics.hardware_like = true;
  physics.hardware_seed = options_.hardware_seed;
  auto replay = sim::SoftLimb::Create(physics);
  ASSERT_TRUE(replay.ok());
  ASSERT_TRUE((*replay)->Reset(options_.reset_seed).ok());
  // The observer sees each tick's duties and the true state after that
  // tick's Step.
  Eigen::VectorXd action(4);
  sim::StepResult step;
  ASSERT_EQ(emulator_->counters().ticks, applied_log.size()) << "observer missed ticks";
  double max_error = 0.0;
  for (size_t k = 0; k < applied_log.size(); ++k) {
    for (int c = 0; c < 4; ++c) action[c] = applied_log[k][c] / 1000.0;
    ASSERT_TRUE((*replay)->Step(action, &step).ok());
    const Eigen::VectorXd state = (*replay)->State();
    max_error = std::max({max_error, std::abs(state[0] - theta_log[k][0]),
                          std::abs(state[1] - theta_log[k][1])});
  }
  EXPECT_LT(max_error, 1e-9);
}

// Unplug: the gateway's fd reports hang-up (EOF, POLLHUP; writes EIO) and
// the link disappears. Replug: the same path opens a new, powered-on device.
TEST_F(LimbEmulatorIntegrationTest, UnplugAndReplugAtTheSamePath) {
  StartEmulator();
  TestHost host;
  Connect(&host, 3);
  ASSERT_TRUE(host.SendCommand(500, 0, 500, 0, 200));
  ASSERT_TRUE(host.PumpUntil([&] { return emulator_->AppliedDuties()[0] == 500; }, milliseconds(500)));
  const std::string old_pty = emulator_->pty_path();

  ASSERT_TRUE(emulator_->Unplug().ok());
  host.Pump(milliseconds(100));
  EXPECT_TRUE(host.eof());
  EXPECT_TRUE(host.hup_seen());
  uint8_t byte = 0;
  errno = 0;
  EXPECT_EQ(::write(host.fd(), &byte, 1), -1);
  EXPECT_EQ(errno, EIO);
  struct stat st;
  EXPECT_NE(::lstat(options_.link_path.c_str(), &st), 0);
  LimbEmulatorSnapshot s = emulator_->Snapshot();
  EXPECT_FALSE(s.plugged);
  EXPECT_EQ(s.applied, (std::array<uint16_t, 4>{0, 0, 0, 0}));
  EXPECT_TRUE(s.last_all_off_time.has_value());
  TestHost none;
  EXPECT_FALSE(none.Open(options_.link_path));

  std::this_thread::sleep_for(milliseconds(200));
  ASSERT_TRUE(emulator_->Replug().ok());
  s = emulator_->Snapshot();
  EXPECT_TRUE(s.plugged);
  EXPECT_EQ(s.applied, (std::array<uint16_t, 4>{0, 0, 0, 0}));
  char target[PATH_MAX];
  const ssize_t n = ::readlink(options_.link_path.c_str(), target, sizeof target - 1);
  ASSERT_GT(n, 0);
  EXPECT_EQ(std::string(target, static_cast<size_t>(n)), s.pty_path);

  TestHost again;
  LimbDeviceInfoMsg info{};
  Connect(&again, 4, &info);
  EXPECT_EQ(info.reset_cause, LIMB_RESET_POWER_ON);
  const size_t from = again.received().size();
  ASSERT_TRUE(again.PumpUntil([&] { return again.Find(LIMB_MSG_STATUS, from) >= 0; }, milliseconds(500)));
  const LimbStatusMsg& status = again.received()[again.Find(LIMB_MSG_STATUS, from)].message.body.status;
  for (int c = 0; c < 4; ++c) EXPECT_EQ(status.duty_permille[c], 0) << c;
  EXPECT_EQ(status.rx_rejected, 0);
  // The device clock restarted at power-on.
  const int sensor = again.Find(LIMB_MSG_SENSOR);
  ASSERT_GE(sensor, 0);
  EXPECT_LT(again.received()[sensor].message.body.sensor.device_time_ms, 1000u);
  // The new device obeys commands again.
  ASSERT_TRUE(again.SendCommand(0, 300, 0, 0, 200));
  EXPECT_TRUE(again.PumpUntil([&] { return emulator_->AppliedDuties()[1] == 300; }, milliseconds(500)));
  EXPECT_EQ(emulator_->counters().power_ons, 2u);
}

// Bit errors on the host -> device line: corrupted frames are rejected and
// counted by the device's decoder (and reported in STATUS), every frame that
// passes is exactly one the host sent.
TEST_F(LimbEmulatorIntegrationTest, LineNoiseIsRejectedAndCounted) {
  options_.rx_noise_probability = 0.02;
  options_.noise_seed = 7;
  StartEmulator();
  TestHost host;
  ASSERT_TRUE(host.Open(options_.link_path));
  host.Pump(milliseconds(60));
  constexpr int kHellos = 300;
  std::set<uint32_t> sent;
  for (int i = 0; i < kHellos; ++i) {
    const uint32_t nonce = 0xA0000000u + static_cast<uint32_t>(i);
    sent.insert(nonce);
    ASSERT_TRUE(host.SendHello(nonce));
    host.Pump(milliseconds(3));
  }
  host.Pump(milliseconds(300));
  std::set<uint32_t> echoed;
  int replies = 0;
  for (const auto& r : host.received()) {
    if (r.message.type != LIMB_MSG_DEVICE_INFO) continue;
    ++replies;
    echoed.insert(r.message.body.device_info.nonce);
    EXPECT_EQ(sent.count(r.message.body.device_info.nonce), 1u);
  }
  const LimbEmulatorCounters c = emulator_->counters();
  EXPECT_EQ(static_cast<int>(echoed.size()), replies);  // no duplicates
  EXPECT_EQ(c.frames_ok, static_cast<uint64_t>(replies));
  EXPECT_EQ(c.hellos, static_cast<uint64_t>(replies));
  EXPECT_GT(c.rx_noise_flips, 0u);
  EXPECT_GT(c.frames_rejected, 0u);
  EXPECT_GT(replies, kHellos / 2);
  EXPECT_LT(replies, kHellos);
  // A flipped delimiter merges two frames into one rejected frame.
  EXPECT_GE(2 * c.frames_rejected, static_cast<uint64_t>(kHellos - replies));
  EXPECT_EQ(c.frames_rejected, c.cobs_errors + c.length_errors + c.crc_errors + c.version_errors +
                                   c.type_errors + c.range_errors + c.overflows);
  RecordProperty("hellos_accepted", replies);
  RecordProperty("frames_rejected", static_cast<int>(c.frames_rejected));

  bool rx_error_flag = false;
  uint16_t last_rx_rejected = 0;
  for (const auto& r : host.received()) {
    if (r.message.type != LIMB_MSG_STATUS) continue;
    rx_error_flag |= (r.message.body.status.fault_flags & LIMB_DEV_FAULT_RX_ERROR) != 0;
    last_rx_rejected = r.message.body.status.rx_rejected;
  }
  EXPECT_TRUE(rx_error_flag);
  EXPECT_EQ(last_rx_rejected, c.frames_rejected);
}

// Bit errors on the device -> host line: the host's decoder rejects the
// corrupted frames, the rest arrive intact (device clock on the 20 ms grid).
TEST_F(LimbEmulatorIntegrationTest, TxNoiseReachesTheHostsDecoder) {
  options_.tx_noise_probability = 0.01;
  options_.noise_seed = 5;
  StartEmulator();
  TestHost host;
  ASSERT_TRUE(host.Open(options_.link_path));
  host.Pump(milliseconds(1000));
  int sensors = 0;
  for (const auto& r : host.received()) {
    if (r.message.type != LIMB_MSG_SENSOR) continue;
    ++sensors;
    EXPECT_EQ(r.message.body.sensor.device_time_ms % 20, 0u);
  }
  EXPECT_GT(host.decoder().rejected, 0u);
  EXPECT_GT(sensors, 30);
  EXPECT_GT(emulator_->counters().tx_noise_flips, 0u);
}

// Sensor fault and a watchdog reset, injected at run time.
TEST_F(LimbEmulatorIntegrationTest, InjectedSensorFaultAndWatchdogReset) {
  StartEmulator();
  TestHost host;
  Connect(&host, 5);
  ASSERT_TRUE(emulator_->SetSensorFault(LIMB_SENSOR_NO_ANSWER).ok());
  size_t from = host.received().size();
  host.Pump(milliseconds(250));
  int faulty = 0;
  bool sensor_flag = false;
  for (size_t i = from; i < host.received().size(); ++i) {
    const LimbMessage& m = host.received()[i].message;
    if (m.type == LIMB_MSG_SENSOR && m.body.sensor.sensor_status == LIMB_SENSOR_NO_ANSWER) {
      ++faulty;
      EXPECT_EQ(m.body.sensor.theta_x_mdeg, 0);
    }
    if (m.type == LIMB_MSG_STATUS) sensor_flag |= (m.body.status.fault_flags & LIMB_DEV_FAULT_SENSOR) != 0;
  }
  EXPECT_GE(faulty, 5);
  EXPECT_TRUE(sensor_flag);
  // Blind firmware: a command does not turn any coil on.
  ASSERT_TRUE(host.SendCommand(600, 0, 0, 0, 200));
  host.Pump(milliseconds(60));
  EXPECT_EQ(emulator_->AppliedDuties(), (std::array<uint16_t, 4>{0, 0, 0, 0}));
  ASSERT_TRUE(emulator_->SetSensorFault(LIMB_SENSOR_OK).ok());
  ASSERT_TRUE(host.SendCommand(600, 0, 0, 0, 200));
  EXPECT_TRUE(host.PumpUntil([&] { return emulator_->AppliedDuties()[0] == 600; }, milliseconds(200)));

  ASSERT_TRUE(emulator_->ResetDevice(LIMB_RESET_WATCHDOG).ok());
  LimbDeviceInfoMsg info{};
  Connect(&host, 6, &info);
  EXPECT_EQ(info.reset_cause, LIMB_RESET_WATCHDOG);
  from = host.received().size();
  ASSERT_TRUE(host.PumpUntil([&] { return host.Find(LIMB_MSG_STATUS, from) >= 0; }, milliseconds(500)));
  EXPECT_NE(host.received()[host.Find(LIMB_MSG_STATUS, from)].message.body.status.fault_flags &
                LIMB_DEV_FAULT_WATCHDOG_RESET,
            0);
}

}  // namespace
}  // namespace cosafe::limb
