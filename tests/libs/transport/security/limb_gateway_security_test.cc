// The real limb gateway (services/limb_gateway) with DDS Security on, against
// the firmware emulator on a pty: an ACTIVE gateway whose bus runs as the
// limb-gateway role applies nothing that an unauthenticated participant, or
// one with a foreign CA's safety-filter certificate, publishes on
// cosafe_limb_command (its counters stay at zero, the coils stay off), and
// applies the credentialed safety filter's commands (the positive control).
// Cyclone DDS; the publishers are dds_security_peer processes. Runs inside
// ../shared/tools/netns-run.
#include <stdlib.h>

#include <array>
#include <cstdio>
#include <memory>
#include <string>

#include "clients/limb_emulator/limb_emulator.h"
#include "gtest/gtest.h"
#include "libs/transport/bus.h"
#include "libs/transport/cyclonedds/cyclonedds_bus.h"
#include "services/limb_gateway/limb_gateway_service.h"
#include "tests/libs/safety/limb_test_critic.h"
#include "tests/libs/transport/security/dds_security_test_support.h"

namespace cosafe::transport::testing {
namespace {

constexpr int kDomain = 81;
constexpr char kRunId[] = "limb-sec";
constexpr char kDevice[] = "limb0";

class SecuredLimbGatewayTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(RegisterCycloneDdsBackend().ok());
    char tmpl[] = "/tmp/cosafe-limb-sec-XXXXXX";
    ASSERT_NE(::mkdtemp(tmpl), nullptr);
    dir_ = tmpl;
    limb::LimbEmulatorOptions eo;
    eo.link_path = dir_ + "/limb0";
    absl::StatusOr<std::unique_ptr<limb::LimbEmulator>> e = limb::LimbEmulator::Create(eo);
    ASSERT_TRUE(e.ok()) << e.status();
    emulator_ = std::move(*e);
    ASSERT_TRUE(emulator_->Start().ok());

    BusOptions bo;
    bo.domain_id = kDomain;
    bo.participant_name = "cosafe-limb-gateway";
    bo.security_dir = Creds().main;
    bo.security_role = "limb-gateway";
    absl::StatusOr<std::unique_ptr<Bus>> bus = CreateBus("cyclonedds", bo);
    ASSERT_TRUE(bus.ok()) << bus.status();
    bus_ = std::move(*bus);

    services::LimbGatewayOptions o;
    o.serial.path = eo.link_path;
    o.run_id = kRunId;
    o.device_id = kDevice;
    o.critic_source = "analytic test critic";
    absl::StatusOr<std::unique_ptr<services::LimbGatewayService>> g =
        services::LimbGatewayService::Create(
            o, bus_.get(), std::make_unique<safety::testing::AnalyticLimbCritic>(20.0, 5.0));
    ASSERT_TRUE(g.ok()) << g.status();
    gateway_ = std::move(*g);
    ASSERT_TRUE(gateway_->Start().ok());
    ASSERT_TRUE(WaitFor([&] { return gateway_->status().connected; }, absl::Seconds(3)))
        << "gateway did not connect to the emulator";
    ASSERT_TRUE(gateway_->Activate().ok());
  }
  void TearDown() override {
    gateway_.reset();
    bus_.reset();
    emulator_.reset();
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }

  std::string dir_;
  std::unique_ptr<limb::LimbEmulator> emulator_;
  std::unique_ptr<Bus> bus_;
  std::unique_ptr<services::LimbGatewayService> gateway_;
};

bool AnyOn(const std::array<uint16_t, 4>& d) { return d[0] || d[1] || d[2] || d[3]; }

TEST_F(SecuredLimbGatewayTest, AppliesNothingFromAnUnauthenticatedSource) {
  // 30 commands 10 ms apart from each intruder, after waiting 5 s for a
  // match (a secured pair matches in 0.2-2.4 s).
  Peer anon("pub-limb", kDomain, "", "none", "unsecured", 30, 5, kRunId, kDevice);
  Peer rogue("pub-limb", kDomain, Creds().foreign, "safety-filter", "foreign", 30, 5, kRunId,
             kDevice);
  bool moved = false;
  const absl::Time until = absl::Now() + absl::Seconds(7);
  while (absl::Now() < until) {
    moved = moved || AnyOn(emulator_->AppliedDuties());
    absl::SleepFor(absl::Milliseconds(5));
  }
  EXPECT_EQ(anon.Value("published"), 30) << anon.Finish();
  EXPECT_EQ(rogue.Value("published"), 30) << rogue.Finish();
  EXPECT_EQ(anon.Matched(), 0) << anon.Finish();
  EXPECT_EQ(rogue.Matched(), 0) << rogue.Finish();
  services::LimbGatewayStatus st = gateway_->status();
  EXPECT_EQ(st.lifecycle, services::LimbLifecycle::kActive);
  EXPECT_EQ(st.commands_received, 0);
  EXPECT_EQ(st.commands_applied, 0);
  EXPECT_FALSE(moved) << "a coil was driven by an unauthenticated command";

  // The credentialed safety filter's commands are applied.
  Peer filter("pub-limb", kDomain, Creds().main, "safety-filter", "safety-filter", 30, 20, kRunId,
              kDevice);
  const absl::Time deadline = absl::Now() + absl::Seconds(25);
  while (absl::Now() < deadline && !moved) {
    moved = AnyOn(emulator_->AppliedDuties());
    absl::SleepFor(absl::Milliseconds(5));
  }
  filter.Finish();
  EXPECT_EQ(filter.Matched(), 1) << filter.Finish();
  EXPECT_TRUE(moved) << "the safety filter's commands never drove the coils";
  st = gateway_->status();
  std::printf("secured gateway: received %lld, applied %lld, intervened %lld of 30 from the "
              "safety filter; 0 of 60 from the intruders\n",
              static_cast<long long>(st.commands_received),
              static_cast<long long>(st.commands_applied),
              static_cast<long long>(st.commands_intervened));
  EXPECT_GE(st.commands_received, 25) << "of 30 published";
  EXPECT_GT(st.commands_applied + st.commands_intervened, 0);
}

}  // namespace
}  // namespace cosafe::transport::testing
