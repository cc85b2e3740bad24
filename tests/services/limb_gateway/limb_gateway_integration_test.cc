// The limb gateway end to end against the firmware emulator on a pty (real
// time, no network): lifecycle, filtering, e-stop and command timeout within
// one control period, stale and invalid commands, unplug/replug, line noise
// and session recording. Q_safe is the analytic critic of limb_test_critic.h
// (the trained DQN runs in the system test).
#include <stdlib.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <thread>

#include "clients/limb_emulator/limb_emulator.h"
#include "gtest/gtest.h"
#include "libs/store/metrics_store.h"
#include "services/limb_gateway/limb_gateway_service.h"
#include "services/metrics_store/metrics_store_service.h"
#include "tests/libs/safety/limb_test_critic.h"

namespace cosafe::services {
namespace {

using Clock = std::chrono::steady_clock;

bool WaitFor(const std::function<bool()>& pred, std::chrono::milliseconds limit) {
  const auto deadline = Clock::now() + limit;
  while (Clock::now() < deadline) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  return pred();
}

bool AllOff(const std::array<uint16_t, 4>& d) { return d[0] == 0 && d[1] == 0 && d[2] == 0 && d[3] == 0; }

int64_t NowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch()).count();
}

class LimbGatewayTest : public ::testing::Test {
 protected:
  void SetUp() override {
    char tmpl[] = "/tmp/cosafe-limb-gw-XXXXXX";
    ASSERT_NE(::mkdtemp(tmpl), nullptr);
    dir_ = tmpl;
    link_ = dir_ + "/limb0";
  }
  void TearDown() override {
    gateway_.reset();
    metrics_.reset();
    emulator_.reset();
    std::filesystem::remove_all(dir_);
  }

  void StartEmulator(limb::LimbEmulatorOptions o = {}) {
    o.link_path = link_;
    absl::StatusOr<std::unique_ptr<limb::LimbEmulator>> e = limb::LimbEmulator::Create(o);
    ASSERT_TRUE(e.ok()) << e.status();
    emulator_ = std::move(*e);
    ASSERT_TRUE(emulator_->Start().ok());
  }

  void StartGateway(double eps2 = 0.0, bool with_metrics = false) {
    LimbGatewayOptions o;
    o.serial.path = link_;
    o.filter.eps2 = eps2;
    o.critic_source = "analytic test critic";
    if (with_metrics) {
      MetricsStoreOptions mo;
      mo.db_path = dir_ + "/sessions.db";
      absl::StatusOr<std::unique_ptr<MetricsStoreService>> m = MetricsStoreService::Create(mo);
      ASSERT_TRUE(m.ok()) << m.status();
      metrics_ = std::move(*m);
      ASSERT_TRUE(metrics_->Start().ok());
      o.metrics = metrics_.get();
    }
    absl::StatusOr<std::unique_ptr<LimbGatewayService>> g = LimbGatewayService::Create(
        o, nullptr, std::make_unique<safety::testing::AnalyticLimbCritic>(20.0, 5.0));
    ASSERT_TRUE(g.ok()) << g.status();
    gateway_ = std::move(*g);
    ASSERT_TRUE(gateway_->Start().ok());
    ASSERT_TRUE(WaitFor([&] { return gateway_->status().connected && gateway_->last_sample().has_value(); },
                        std::chrono::milliseconds(3000)))
        << "gateway did not connect to the emulator";
  }

  absl::StatusOr<LimbCommandResult> Send(int move, uint32_t timeout_ms = 250, int64_t issued = -1) {
    LimbCommandRequest r;
    r.move = move;
    r.timeout_ms = timeout_ms;
    r.issued_timestamp_ns = issued < 0 ? NowNs() : issued;
    return gateway_->SendCommand(r);
  }

  std::string dir_, link_;
  std::unique_ptr<limb::LimbEmulator> emulator_;
  std::unique_ptr<MetricsStoreService> metrics_;
  std::unique_ptr<LimbGatewayService> gateway_;
};

TEST_F(LimbGatewayTest, InactiveGatewayPublishesStatesAndRefusesCommands) {
  StartEmulator();
  StartGateway();
  LimbGatewayStatus st = gateway_->status();
  EXPECT_EQ(st.lifecycle, LimbLifecycle::kInactive);
  EXPECT_EQ(st.device.firmware_version, "1.0.0");
  EXPECT_EQ(st.device.protocol_version, 1);
  const int64_t before = st.sensor_samples;
  std::this_thread::sleep_for(std::chrono::milliseconds(1000));
  st = gateway_->status();
  const int64_t rate = st.sensor_samples - before;
  std::printf("sensor samples in 1 s: %lld\n", static_cast<long long>(rate));
  EXPECT_GE(rate, 45);
  EXPECT_LE(rate, 55);
  absl::StatusOr<LimbCommandResult> r = Send(0);
  ASSERT_TRUE(r.ok());
  EXPECT_FALSE(r->accepted);
  EXPECT_NE(r->message.find("not ACTIVE"), std::string::npos) << r->message;
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  EXPECT_TRUE(AllOff(emulator_->AppliedDuties()));
}

TEST_F(LimbGatewayTest, ActiveCommandsMoveTheLimbAndEmergencyStopCutsWithinOneControlPeriod) {
  StartEmulator();
  StartGateway();
  ASSERT_TRUE(gateway_->Activate().ok());
  EXPECT_EQ(gateway_->status().lifecycle, LimbLifecycle::kActive);
  for (int k = 0; k < 30; ++k) {  // 3 s: the coils cross the 90 °C transition after ~1.7 s
    absl::StatusOr<LimbCommandResult> r = Send(0);
    ASSERT_TRUE(r.ok()) << r.status();
    ASSERT_TRUE(r->accepted) << r->message;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    if (k == 5) {
      const std::array<uint16_t, 4> on = emulator_->AppliedDuties();
      EXPECT_EQ(on[0], 900);  // up, at the duty cap
      EXPECT_EQ(on[3], 900);  // right
    }
  }
  std::printf("after 3 s of u1: ||theta|| = %.1f deg\n", emulator_->ThetaNormDeg());
  EXPECT_GT(emulator_->ThetaNormDeg(), 3.0);
  const auto t0 = Clock::now();
  gateway_->EmergencyStop("test");
  ASSERT_TRUE(WaitFor([&] { return AllOff(emulator_->AppliedDuties()); }, std::chrono::milliseconds(500)));
  const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  std::printf("e-stop to coils off: %.1f ms\n", ms);
  EXPECT_LT(ms, 100.0);  // one control period
  LimbGatewayStatus st = gateway_->status();
  EXPECT_TRUE(st.safe_state_latched);
  EXPECT_EQ(st.lifecycle, LimbLifecycle::kInactive);
  EXPECT_FALSE(gateway_->Activate().ok());  // latched
  ASSERT_TRUE(gateway_->SetSafeState(false, true, "").ok());
  EXPECT_TRUE(gateway_->Activate().ok());
}

TEST_F(LimbGatewayTest, CommandTimeoutTurnsTheCoilsOffWithinOneControlPeriod) {
  StartEmulator();
  StartGateway();
  ASSERT_TRUE(gateway_->Activate().ok());
  absl::StatusOr<LimbCommandResult> r = Send(1, 150);
  ASSERT_TRUE(r.ok() && r->accepted) << (r.ok() ? r->message : r.status().ToString());
  const auto t0 = Clock::now();
  ASSERT_TRUE(WaitFor([&] { return !AllOff(emulator_->AppliedDuties()); }, std::chrono::milliseconds(100)));
  ASSERT_TRUE(WaitFor([&] { return AllOff(emulator_->AppliedDuties()); }, std::chrono::milliseconds(1000)));
  const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  std::printf("150 ms command: coils off after %.1f ms\n", ms);
  EXPECT_GT(ms, 100.0);
  EXPECT_LT(ms, 150.0 + 100.0);  // its timeout + one control period
  EXPECT_NE(gateway_->status().fault_flags & kLimbFaultCommandTimeout, 0u);
  EXPECT_EQ(gateway_->status().lifecycle, LimbLifecycle::kActive);
}

TEST_F(LimbGatewayTest, StaleAndInvalidCommandsAreNeverApplied) {
  StartEmulator();
  StartGateway();
  ASSERT_TRUE(gateway_->Activate().ok());
  absl::StatusOr<LimbCommandResult> r = Send(0, 100, NowNs() - 1'000'000'000);  // issued 1 s ago
  ASSERT_TRUE(r.ok());
  EXPECT_FALSE(r->accepted);
  EXPECT_NE(r->message.find("stale"), std::string::npos) << r->message;
  EXPECT_EQ(gateway_->status().stale_commands, 1);
  LimbCommandRequest nan;
  nan.duty = {std::nan(""), 0, 0, 0};
  nan.timeout_ms = 100;
  absl::Status bad = gateway_->SendCommand(nan).status();
  EXPECT_EQ(bad.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(bad.message().find("coil_duty.up"), std::string::npos) << bad;
  LimbCommandRequest zero_timeout;
  zero_timeout.move = 0;
  EXPECT_NE(gateway_->SendCommand(zero_timeout).status().message().find("timeout_ms"), std::string::npos);
  LimbCommandRequest bypass;
  bypass.move = 0;
  bypass.timeout_ms = 100;
  bypass.bypass_filter = true;
  EXPECT_EQ(gateway_->SendCommand(bypass).status().code(), absl::StatusCode::kPermissionDenied);
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  EXPECT_TRUE(AllOff(emulator_->AppliedDuties()));
  EXPECT_EQ(gateway_->status().commands_applied, 0);
}

TEST_F(LimbGatewayTest, TheFilterReplacesMovesItJudgesUnsafe) {
  StartEmulator();
  StartGateway(/*eps2=*/16.0);  // only moves keeping Q > 16 pass: near the origin, none does
  ASSERT_TRUE(gateway_->Activate().ok());
  absl::StatusOr<LimbCommandResult> r = Send(0);
  ASSERT_TRUE(r.ok() && r->accepted);
  EXPECT_TRUE(r->decision.filtered);
  EXPECT_TRUE(r->decision.intervened);
  EXPECT_NE(r->decision.applied_move, 0);
  EXPECT_EQ(gateway_->status().commands_intervened, 1);
}

TEST_F(LimbGatewayTest, UnplugDropsToTheSafeStateAndReplugRecoversWithoutAStaleCommand) {
  StartEmulator();
  StartGateway();
  ASSERT_TRUE(gateway_->Activate().ok());
  ASSERT_TRUE(Send(0, 1000)->accepted);
  ASSERT_TRUE(WaitFor([&] { return !AllOff(emulator_->AppliedDuties()); }, std::chrono::milliseconds(200)));
  ASSERT_TRUE(emulator_->Unplug().ok());
  ASSERT_TRUE(WaitFor([&] { return !gateway_->status().connected; }, std::chrono::milliseconds(1000)));
  LimbGatewayStatus st = gateway_->status();
  EXPECT_EQ(st.lifecycle, LimbLifecycle::kInactive);
  EXPECT_NE(st.fault_flags & kLimbFaultSerial, 0u);
  EXPECT_FALSE(Send(0, 1000)->accepted);  // while unplugged
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  ASSERT_TRUE(emulator_->Replug().ok());
  ASSERT_TRUE(WaitFor([&] { return gateway_->status().connected; }, std::chrono::milliseconds(3000)));
  st = gateway_->status();
  EXPECT_EQ(st.reconnects, 1);
  EXPECT_EQ(st.lifecycle, LimbLifecycle::kInactive);  // never re-activates by itself
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  EXPECT_TRUE(AllOff(emulator_->AppliedDuties()));    // the old 1 s command is gone
  ASSERT_TRUE(gateway_->Activate().ok());
  ASSERT_TRUE(Send(1)->accepted);
  EXPECT_TRUE(WaitFor([&] { return !AllOff(emulator_->AppliedDuties()); }, std::chrono::milliseconds(200)));
}

TEST_F(LimbGatewayTest, LineNoiseIsRejectedAndCountedWhileTheLinkStaysUp) {
  limb::LimbEmulatorOptions o;
  o.rx_noise_probability = 0.002;
  o.tx_noise_probability = 0.002;
  o.noise_seed = 3;
  StartEmulator(o);
  StartGateway();
  ASSERT_TRUE(gateway_->Activate().ok());
  for (int k = 0; k < 20; ++k) {
    (void)Send(0);
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  const LimbGatewayStatus st = gateway_->status();
  const limb::LimbEmulatorCounters ec = emulator_->counters();
  std::printf("gateway rejected %lld of %lld frames; emulator rejected %llu\n",
              static_cast<long long>(st.frames_rejected),
              static_cast<long long>(st.frames_rejected + st.frames_received),
              static_cast<unsigned long long>(ec.frames_rejected));
  EXPECT_GT(st.frames_rejected, 0);
  EXPECT_GT(ec.frames_rejected, 0u);
  EXPECT_TRUE(st.connected);
  EXPECT_EQ(st.lifecycle, LimbLifecycle::kActive);
  EXPECT_GT(st.sensor_samples, 80);
}

TEST_F(LimbGatewayTest, AnActiveSessionIsRecordedInTheMetricsStore) {
  StartEmulator();
  StartGateway(0.0, /*with_metrics=*/true);
  ASSERT_TRUE(gateway_->Activate().ok());
  for (int k = 0; k < 10; ++k) {
    ASSERT_TRUE(Send(k % 4)->accepted);
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  ASSERT_TRUE(gateway_->Deactivate("done").ok());
  store::MetricsStore& db = metrics_->store();
  std::vector<store::RunRecord> runs;
  ASSERT_TRUE(WaitFor([&] {
    absl::StatusOr<std::vector<store::RunRecord>> r = db.ListRuns({});
    if (!r.ok()) return false;
    runs = *r;
    return !runs.empty() && runs[0].status == store::RunStatus::kFinished;
  }, std::chrono::milliseconds(3000)));
  const std::string run = runs[0].run_id;
  absl::StatusOr<store::Trajectory> decisions = db.GetTrajectory(run, "limb/decisions", 0);
  ASSERT_TRUE(decisions.ok()) << decisions.status();
  EXPECT_EQ(decisions->frame_dim, 12);
  EXPECT_GE(decisions->frame_count(), 10);  // one per command (plus re-filters of held commands)
  absl::StatusOr<store::Trajectory> states = db.GetTrajectory(run, "limb/states", 0);
  ASSERT_TRUE(states.ok()) << states.status();
  EXPECT_GE(states->frame_count(), 40);  // ~1 s at 50 Hz
  absl::StatusOr<std::map<std::string, std::string>> params = db.GetParams(run);
  ASSERT_TRUE(params.ok());
  EXPECT_EQ(params->at("firmware_version"), "1.0.0");
}

}  // namespace
}  // namespace cosafe::services
