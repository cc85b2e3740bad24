// A soft-limb gateway cut off from its command source by a network
// partition (issue 9) goes to the safe state. The real gateway
// (services/limb_gateway, ACTIVE against the firmware emulator on a pty)
// runs in this test's namespace (host A, 10.77.0.1); the safety filter's
// LimbCommands come from a dds_security_peer process in a second namespace
// (host B, 10.77.0.2), over one veth pair with Fast DDS unicast discovery
// (allowed by libs/transport/netns_guard.h). Each command holds the coils
// for 200 ms. While commands flow the coils are driven; the link is cut and
// every coil must be off within the command timeout plus one control tick;
// after the link is restored fresh commands drive the coils again. Runs
// inside ../shared/tools/netns-run (root: it creates the namespace and the
// veth pair).
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <string>

#include "absl/strings/str_cat.h"
#include "clients/limb_emulator/limb_emulator.h"
#include "gtest/gtest.h"
#include "libs/transport/bus.h"
#include "libs/transport/fastdds/fastdds_bus.h"
#include "libs/transport/netns_guard.h"
#include "services/limb_gateway/limb_gateway_service.h"
#include "tests/libs/safety/limb_test_critic.h"
#include "tests/libs/transport/security/dds_security_test_support.h"

namespace cosafe::transport::testing {
namespace {

constexpr int kDomain = 83;
constexpr char kRunId[] = "limb-partition";
constexpr char kDevice[] = "limb0";
constexpr char kAddrA[] = "10.77.0.1";
constexpr char kAddrB[] = "10.77.0.2";

std::string FastDdsVethProfile(const std::string& own, const std::string& peer) {
  const auto locator = [](const std::string& a) {
    return absl::StrCat("<locator><udpv4><address>", a, "</address></udpv4></locator>");
  };
  return absl::StrCat(
      "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
      "<dds xmlns=\"http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles\"><profiles>"
      "<transport_descriptors><transport_descriptor>"
      "<transport_id>cosafe_udpv4_veth</transport_id><type>UDPv4</type>"
      "<interfaceWhiteList><address>",
      own,
      "</address></interfaceWhiteList><maxInitialPeersRange>32</maxInitialPeersRange>"
      "</transport_descriptor></transport_descriptors>"
      "<participant profile_name=\"cosafe_participant\"><rtps>"
      "<useBuiltinTransports>false</useBuiltinTransports>"
      "<userTransports><transport_id>cosafe_udpv4_veth</transport_id></userTransports>"
      "<defaultUnicastLocatorList>",
      locator(own),
      "</defaultUnicastLocatorList><builtin>"
      "<discovery_config><discoveryProtocol>SIMPLE</discoveryProtocol></discovery_config>"
      "<avoid_builtin_multicast>true</avoid_builtin_multicast>"
      "<metatrafficUnicastLocatorList>",
      locator(own), "</metatrafficUnicastLocatorList><initialPeersList>", locator(own),
      locator(peer), "</initialPeersList></builtin></rtps></participant></profiles></dds>\n");
}

bool AnyOn(const std::array<uint16_t, 4>& d) { return d[0] || d[1] || d[2] || d[3]; }

class LimbPartitionTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (geteuid() != 0) GTEST_SKIP() << "needs root (a network namespace and a veth pair)";
    ASSERT_TRUE(RegisterFastDdsBackend().ok());
    setenv(kAllowVethEnv, "1", 1);  // the opt-in of netns_guard.h, for this process
    char tmpl[] = "/tmp/cosafe-limb-partition-XXXXXX";
    ASSERT_NE(::mkdtemp(tmpl), nullptr);
    dir_ = tmpl;
    // Host B: a namespace held by a sleeping child, joined by a veth pair.
    holder_ = fork();
    if (holder_ == 0) {
      execlp("unshare", "unshare", "--net", "sleep", "600", static_cast<char*>(nullptr));
      _exit(127);
    }
    ASSERT_GT(holder_, 0);
    ::usleep(200 * 1000);
    nsenter_ = absl::StrCat("nsenter --net=/proc/", holder_, "/ns/net ");
    const std::string b = absl::StrCat(holder_);
    ASSERT_EQ(Sh("ip link add cosafe-la type veth peer name cosafe-lb"), 0);
    ASSERT_EQ(Sh(absl::StrCat("ip link set cosafe-lb netns ", b)), 0);
    ASSERT_EQ(Sh(absl::StrCat("ip addr add ", kAddrA, "/30 dev cosafe-la")), 0);
    ASSERT_EQ(Sh("ip link set cosafe-la up"), 0);
    ASSERT_EQ(Sh(nsenter_ + "ip link set lo up"), 0);
    ASSERT_EQ(Sh(absl::StrCat(nsenter_, "ip addr add ", kAddrB, "/30 dev cosafe-lb")), 0);
    ASSERT_EQ(Sh(nsenter_ + "ip link set cosafe-lb up"), 0);
    profile_a_ = dir_ + "/a.xml";
    profile_b_ = dir_ + "/b.xml";
    std::ofstream(profile_a_) << FastDdsVethProfile(kAddrA, kAddrB);
    std::ofstream(profile_b_) << FastDdsVethProfile(kAddrB, kAddrA);

    limb::LimbEmulatorOptions eo;
    eo.link_path = dir_ + "/limb0";
    absl::StatusOr<std::unique_ptr<limb::LimbEmulator>> e = limb::LimbEmulator::Create(eo);
    ASSERT_TRUE(e.ok()) << e.status();
    emulator_ = std::move(*e);
    ASSERT_TRUE(emulator_->Start().ok());

    BusOptions bo;
    bo.domain_id = kDomain;
    bo.participant_name = "cosafe-limb-gateway";
    bo.profile_path = profile_a_;
    absl::StatusOr<std::unique_ptr<Bus>> bus = CreateBus("fastdds", bo);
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
    (void)Sh("ip link del cosafe-la 2>/dev/null");
    if (holder_ > 0) {
      kill(holder_, SIGKILL);
      waitpid(holder_, nullptr, 0);
    }
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  static int Sh(const std::string& command) { return std::system(command.c_str()); }

  // Waits up to `timeout` for the coils to be driven (`on`) or all off;
  // the time it took, or a negative duration on timeout.
  double WaitForCoils(bool on, absl::Duration timeout) {
    const absl::Time start = absl::Now();
    while (absl::Now() - start < timeout) {
      if (AnyOn(emulator_->AppliedDuties()) == on) return absl::ToDoubleMilliseconds(absl::Now() - start);
      absl::SleepFor(absl::Milliseconds(1));
    }
    return -1.0;
  }

  std::string dir_;
  pid_t holder_ = -1;
  std::string nsenter_;
  std::string profile_a_, profile_b_;
  std::unique_ptr<limb::LimbEmulator> emulator_;
  std::unique_ptr<Bus> bus_;
  std::unique_ptr<services::LimbGatewayService> gateway_;
};

TEST_F(LimbPartitionTest, GatewayCutOffFromItsSafetyFilterGoesToTheSafeState) {
  // The safety filter on host B: 1500 commands 10 ms apart (15 s), each
  // holding move 2 for 200 ms.
  Peer filter("pub-limb", kDomain, "", "safety-filter", "safety-filter", 1500, 20, kRunId, kDevice,
              absl::StrCat("COSAFE_DDS_ALLOW_VETH=1 COSAFE_PEER_DDS_PROFILE='", profile_b_, "' ",
                           nsenter_));
  const double first_on = WaitForCoils(true, absl::Seconds(15));
  ASSERT_GE(first_on, 0.0) << "the commands from host B never drove the coils\n"
                           << filter.Finish();
  absl::SleepFor(absl::Milliseconds(500));
  ASSERT_TRUE(AnyOn(emulator_->AppliedDuties())) << "commands stopped before the cut";

  ASSERT_EQ(Sh("ip link set cosafe-la down"), 0);
  const double off_ms = WaitForCoils(false, absl::Seconds(2));
  const services::LimbGatewayStatus cut = gateway_->status();
  // Stays off for the rest of the cut.
  bool driven_during_cut = false;
  const absl::Time cut_until = absl::Now() + absl::Seconds(2);
  while (absl::Now() < cut_until) {
    driven_during_cut = driven_during_cut || AnyOn(emulator_->AppliedDuties());
    absl::SleepFor(absl::Milliseconds(2));
  }
  ASSERT_EQ(Sh("ip link set cosafe-la up"), 0);
  const double back_on = WaitForCoils(true, absl::Seconds(15));
  const services::LimbGatewayStatus after = gateway_->status();
  filter.Finish();

  std::printf(
      "limb partition: coils on %.0f ms after the commands started; link cut -> all coils off "
      "in %.0f ms (command timeout 200 ms); restored -> driven again after %.0f ms; commands "
      "received %lld, applied %lld\n",
      first_on, off_ms, back_on, static_cast<long long>(after.commands_received),
      static_cast<long long>(after.commands_applied));
  EXPECT_GE(off_ms, 0.0) << "the coils stayed driven after the link was cut";
  EXPECT_LT(off_ms, 450.0) << "the 200 ms command timeout plus a 20 ms tick, with margin for a "
                              "loaded machine";
  EXPECT_FALSE(driven_during_cut) << "a coil was driven while the link was down";
  EXPECT_EQ(cut.lifecycle, services::LimbLifecycle::kActive)
      << "a lost command source is not a device fault: the gateway stays ACTIVE with coils off";
  EXPECT_GE(back_on, 0.0) << "fresh commands did not drive the coils after the link came back";
}

}  // namespace
}  // namespace cosafe::transport::testing
