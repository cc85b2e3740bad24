// The fastdds backend: the shared contract suite plus what only a DDS
// backend has to prove (loopback-only participant QoS and the refusals
// around it, wire conversion of every type and its key hash, large samples,
// two buses of one process talking over UDP loopback, no shared memory).
// Every participant lives inside ../shared/tools/netns-run.
//
// Fast DDS keeps loaded XML profiles process-wide, so each test that loads a
// profile file runs in a fresh child process (a "threadsafe" death test that
// re-executes this binary) and reports through its exit code and stderr.
#include "libs/transport/fastdds/fastdds_bus.h"

#include <dirent.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <set>

#include "absl/strings/str_cat.h"
#include "fastdds/rtps/transport/UDPv4TransportDescriptor.h"
#include "fastdds/dds/domain/DomainParticipantFactory.hpp"
#include "fastdds/rtps/transport/shared_mem/SharedMemTransportDescriptor.h"
#include "fastrtps/utils/IPLocator.h"
#include "libs/transport/fastdds/fastdds_convert.h"
#include "libs/transport/fastdds/fastdds_qos.h"
#include "tests/libs/transport/bus_contract.h"

namespace cosafe::transport::testing {
namespace {

namespace fb = fastdds_backend;
namespace rtps = eprosima::fastrtps::rtps;
using eprosima::fastdds::dds::DomainParticipantQos;

const bool kRegistered = [] {
  const absl::Status s = RegisterFastDdsBackend();
  if (!s.ok()) {
    std::fprintf(stderr, "RegisterFastDdsBackend: %s\n", s.ToString().c_str());
    std::abort();
  }
  return true;
}();

INSTANTIATE_TEST_SUITE_P(FastDds, BusContractTest, ::testing::Values("fastdds"));

// Domains 230..232 for the tests below (the suite uses 10..209).
BusOptions Options(int domain, const std::string& name = "fastdds-test") {
  BusOptions o;
  o.domain_id = domain;
  o.participant_name = name;
  return o;
}

std::string WriteTemp(const std::string& name, const std::string& text) {
  const std::string path = absl::StrCat(::testing::TempDir(), name);
  std::ofstream(path) << text;
  return path;
}

std::string DeployProfile(const std::string& file) {
  return absl::StrCat(COSAFE_SOURCE_DIR, "/deploy/dds/", file);
}

// In a death-test child: prints the status and exits 0 (OK) or 3 (error).
[[noreturn]] void ExitWith(const absl::Status& status) {
  std::fprintf(stderr, "status: %s\n", status.ToString().c_str());
  std::fflush(stderr);
  std::_Exit(status.ok() ? 0 : 3);
}

constexpr int kRefused = 3;

// A participant XML with the given transport / builtin sections.
std::string ProfileXml(const std::string& transport, const std::string& rtps_extra) {
  return absl::StrCat(R"(<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>test_udp</transport_id>
        <type>UDPv4</type>
)",
                      transport, R"(
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="cosafe_participant">
      <rtps>
        <userTransports><transport_id>test_udp</transport_id></userTransports>
)",
                      rtps_extra, R"(
      </rtps>
    </participant>
  </profiles>
</dds>
)");
}

// ---- Registration and options -------------------------------------------------

TEST(FastDdsBackend, RegistrationIsIdempotentAndListed) {
  EXPECT_TRUE(RegisterFastDdsBackend().ok());
  EXPECT_TRUE(RegisterFastDdsBackend().ok());
  EXPECT_THAT(BusBackendNames(), ::testing::Contains("fastdds"));
  auto bus = CreateBus("fastdds", Options(230));
  ASSERT_TRUE(bus.ok()) << bus.status();
  EXPECT_EQ((*bus)->backend_name(), "fastdds");
}

TEST(FastDdsBackend, DomainIdOutOfRangeIsInvalidArgument) {
  auto bus = CreateBus("fastdds", Options(233));
  ASSERT_FALSE(bus.ok());
  EXPECT_TRUE(absl::IsInvalidArgument(bus.status())) << bus.status();
  EXPECT_THAT(std::string(bus.status().message()), ::testing::HasSubstr("BusOptions.domain_id"));
}

TEST(FastDdsBackend, MissingProfileFileRefusesNamingThePath) {
  BusOptions o = Options(230);
  o.profile_path = "/nonexistent/cosafe/missing_profile.xml";
  auto bus = CreateBus("fastdds", o);
  ASSERT_FALSE(bus.ok());
  EXPECT_TRUE(absl::IsInvalidArgument(bus.status())) << bus.status();
  EXPECT_THAT(std::string(bus.status().message()), ::testing::HasSubstr(o.profile_path));
  EXPECT_THAT(std::string(bus.status().message()), ::testing::HasSubstr("refusing to start"));
}

TEST(FastDdsBackend, DiscoveryServerEnvironmentIsRefused) {
  ASSERT_EQ(setenv("ROS_DISCOVERY_SERVER", "10.1.2.3:11811", 1), 0);
  auto bus = CreateBus("fastdds", Options(230));
  unsetenv("ROS_DISCOVERY_SERVER");
  ASSERT_FALSE(bus.ok());
  EXPECT_TRUE(absl::IsFailedPrecondition(bus.status())) << bus.status();
  EXPECT_THAT(std::string(bus.status().message()), ::testing::HasSubstr("ROS_DISCOVERY_SERVER"));
  EXPECT_TRUE(CreateBus("fastdds", Options(230)).ok());
}

// ---- Profile files (each in a fresh process) ----------------------------------

class FastDdsProfileFile : public ::testing::Test {
 protected:
  void SetUp() override { GTEST_FLAG_SET(death_test_style, "threadsafe"); }
};

TEST_F(FastDdsProfileFile, MalformedFileRefusesNamingTheFile) {
  const std::string path = WriteTemp("cosafe_malformed_profile.xml", "<dds><profiles><participant");
  BusOptions o = Options(231);
  o.profile_path = path;
  EXPECT_EXIT(ExitWith(CreateBus("fastdds", o).status()), ::testing::ExitedWithCode(kRefused),
              "INVALID_ARGUMENT.*cosafe_malformed_profile\\.xml.*refusing to start");
}

TEST_F(FastDdsProfileFile, FileWithoutTheCosafeProfileIsRefused) {
  const std::string path =
      WriteTemp("cosafe_other_profile.xml",
                R"(<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles>
           <participant profile_name="someone_else"><rtps/></participant></profiles></dds>)");
  BusOptions o = Options(231);
  o.profile_path = path;
  EXPECT_EXIT(ExitWith(CreateBus("fastdds", o).status()), ::testing::ExitedWithCode(kRefused),
              "cosafe_other_profile\\.xml.*defines no participant profile 'cosafe_participant'");
}

TEST_F(FastDdsProfileFile, BuiltinTransportsAreRefused) {
  // A profile that loads fine but leaves Fast DDS's builtin transports on
  // (UDPv4 on every interface, multicast, shared memory).
  const std::string path =
      WriteTemp("cosafe_builtin_on.xml",
                ProfileXml("<interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>",
                           "<useBuiltinTransports>true</useBuiltinTransports>"));
  BusOptions o = Options(231);
  o.profile_path = path;
  EXPECT_EXIT(ExitWith(CreateBus("fastdds", o).status()), ::testing::ExitedWithCode(kRefused),
              "FAILED_PRECONDITION.*cosafe_builtin_on\\.xml.*builtin transports are enabled");
}

TEST_F(FastDdsProfileFile, LanProfileIsRefused) {
  BusOptions o = Options(231);
  o.profile_path = DeployProfile("fastdds_lan.xml");
  EXPECT_EXIT(ExitWith(CreateBus("fastdds", o).status()), ::testing::ExitedWithCode(kRefused),
              "fastdds_lan\\.xml.*interfaceWhiteList holds '192\\.168\\.10\\.11', a non-loopback");
}

TEST_F(FastDdsProfileFile, LoopbackProfileFileTalksToTheBuiltInProfile) {
  auto run = []() -> absl::Status {
    BusOptions from_file = Options(231, "from-file");
    from_file.profile_path = DeployProfile("fastdds_loopback.xml");
    COSAFE_ASSIGN_OR_RETURN(auto a, CreateBus("fastdds", from_file));
    COSAFE_ASSIGN_OR_RETURN(auto again, CreateBus("fastdds", from_file));  // loaded once, reused
    COSAFE_ASSIGN_OR_RETURN(auto b, CreateBus("fastdds", Options(231, "built-in")));
    COSAFE_ASSIGN_OR_RETURN(auto pub, a->CreatePublisher<ObservationBatch>("profile", "batch"));
    COSAFE_ASSIGN_OR_RETURN(auto sub_b, b->CreateSubscriber<ObservationBatch>("profile", "batch"));
    COSAFE_ASSIGN_OR_RETURN(auto sub_again,
                            again->CreateSubscriber<ObservationBatch>("profile", "batch"));
    if (!WaitFor([&] { return pub->matched_subscribers() == 2; })) {
      return absl::DeadlineExceededError("the buses did not discover each other");
    }
    COSAFE_RETURN_IF_ERROR(pub->Publish(MakeObs(42)));
    for (auto* sub : {sub_b.get(), sub_again.get()}) {
      std::optional<ObservationBatch> got = sub->Take(absl::Seconds(5));
      if (!got || got->step != 42) return absl::DataLossError("sample not delivered");
    }
    return absl::OkStatus();
  };
  EXPECT_EXIT(ExitWith(run()), ::testing::ExitedWithCode(0), "status: OK");
}

TEST_F(FastDdsProfileFile, DefaultProfilesFileInTheWorkingDirectoryIsIgnored) {
  // Fast DDS loads ./DEFAULT_FASTRTPS_PROFILES.xml silently; this one makes
  // its default participant use every interface and multicast.
  const std::string dir = absl::StrCat(::testing::TempDir(), "cosafe_default_profile_dir");
  ASSERT_EQ(system(absl::StrCat("mkdir -p '", dir, "'").c_str()), 0);
  std::ofstream(absl::StrCat(dir, "/DEFAULT_FASTRTPS_PROFILES.xml")) << R"(<?xml version="1.0"?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles>
  <participant profile_name="evil" is_default_profile="true"><rtps>
    <name>evil_default</name>
    <useBuiltinTransports>true</useBuiltinTransports>
    <builtin><metatrafficMulticastLocatorList><locator><udpv4>
      <address>239.255.0.1</address></udpv4></locator></metatrafficMulticastLocatorList></builtin>
  </rtps></participant>
</profiles></dds>
)";
  auto run = [&]() -> absl::Status {
    if (chdir(dir.c_str()) != 0) return absl::InternalError("chdir failed");
    COSAFE_ASSIGN_OR_RETURN(DomainParticipantQos q, fb::EffectiveParticipantQos(Options(231)));
    auto* factory = eprosima::fastdds::dds::DomainParticipantFactory::get_instance();
    if (std::string(factory->get_default_participant_qos().name().c_str()) != "evil_default") {
      return absl::InternalError("the default profiles file was not loaded (test is void)");
    }
    if (q.transport().use_builtin_transports ||
        !q.wire_protocol().builtin.metatrafficMulticastLocatorList.empty()) {
      return absl::InternalError("the default profile leaked into the bus QoS");
    }
    COSAFE_ASSIGN_OR_RETURN(auto a, CreateBus("fastdds", Options(231, "a")));
    COSAFE_ASSIGN_OR_RETURN(auto b, CreateBus("fastdds", Options(231, "b")));
    COSAFE_ASSIGN_OR_RETURN(auto pub, a->CreatePublisher<ObservationBatch>("dflt", "batch"));
    COSAFE_ASSIGN_OR_RETURN(auto sub, b->CreateSubscriber<ObservationBatch>("dflt", "batch"));
    if (!WaitFor([&] { return pub->matched_subscribers() == 1; })) {
      return absl::DeadlineExceededError("no discovery");
    }
    return absl::OkStatus();
  };
  EXPECT_EXIT(ExitWith(run()), ::testing::ExitedWithCode(0), "status: OK");
}

// ---- The effective-QoS check ------------------------------------------------------

// The (only) UDPv4 transport of a built-in QoS.
eprosima::fastdds::rtps::UDPv4TransportDescriptor& Udp(const DomainParticipantQos& q) {
  auto* udp = dynamic_cast<eprosima::fastdds::rtps::UDPv4TransportDescriptor*>(
      q.transport().user_transports.at(0).get());
  if (udp == nullptr) std::abort();
  return *udp;
}

rtps::Locator_t UdpLocator(const std::string& address) {
  rtps::Locator_t l;
  l.kind = LOCATOR_KIND_UDPv4;
  rtps::IPLocator::setIPv4(l, address);
  return l;
}

TEST(FastDdsLoopbackCheck, BuiltInQosPassesAndIsLoopbackOnly) {
  const DomainParticipantQos q = fb::LoopbackParticipantQos("p");
  EXPECT_TRUE(fb::CheckLoopbackOnly(q, "test").ok()) << fb::CheckLoopbackOnly(q, "test");
  EXPECT_FALSE(q.transport().use_builtin_transports);
  ASSERT_EQ(q.transport().user_transports.size(), 1u);
  EXPECT_THAT(Udp(q).interfaceWhiteList, ::testing::ElementsAre("127.0.0.1"));
  EXPECT_TRUE(q.wire_protocol().builtin.metatrafficMulticastLocatorList.empty());
  EXPECT_TRUE(q.wire_protocol().default_multicast_locator_list.empty());
}

TEST(FastDdsLoopbackCheck, RefusesEveryWayOffLoopback) {
  struct Case {
    const char* what;
    std::function<void(DomainParticipantQos&)> mutate;
    const char* expected;
  };
  const std::vector<Case> cases = {
      {"builtin transports", [](auto& q) { q.transport().use_builtin_transports = true; },
       "builtin transports are enabled"},
      {"empty whitelist", [](auto& q) { Udp(q).interfaceWhiteList.clear(); },
       "empty interfaceWhiteList"},
      {"LAN interface", [](auto& q) { Udp(q).interfaceWhiteList.push_back("10.0.0.7"); },
       "'10.0.0.7', a non-loopback interface"},
      {"shared memory",
       [](auto& q) {
         q.transport().user_transports.push_back(
             std::make_shared<eprosima::fastdds::rtps::SharedMemTransportDescriptor>());
       },
       "only UDPv4 transports"},
      {"no transport", [](auto& q) { q.transport().user_transports.clear(); },
       "no transport is configured"},
      {"multicast metatraffic",
       [](auto& q) {
         q.wire_protocol().builtin.metatrafficMulticastLocatorList.push_back(
             UdpLocator("239.255.0.1"));
       },
       "metatrafficMulticastLocatorList must be empty"},
      {"multicast user traffic",
       [](auto& q) {
         q.wire_protocol().default_multicast_locator_list.push_back(UdpLocator("239.255.0.1"));
       },
       "defaultMulticastLocatorList must be empty"},
      {"LAN peer",
       [](auto& q) {
         q.wire_protocol().builtin.initialPeersList.push_back(UdpLocator("192.168.1.5"));
       },
       "initialPeersList holds UDPv4 192.168.1.5"},
      {"multicast peer",
       [](auto& q) {
         q.wire_protocol().builtin.initialPeersList.push_back(UdpLocator("239.255.0.1"));
       },
       "initialPeersList holds UDPv4 239.255.0.1"},
      {"no metatraffic locator",
       [](auto& q) { q.wire_protocol().builtin.metatrafficUnicastLocatorList.clear(); },
       "metatrafficUnicastLocatorList is empty"},
      {"any-address user locator",
       [](auto& q) {
         q.wire_protocol().default_unicast_locator_list.clear();
         q.wire_protocol().default_unicast_locator_list.push_back(UdpLocator("0.0.0.0"));
       },
       "defaultUnicastLocatorList holds UDPv4 0.0.0.0"},
      {"discovery server",
       [](auto& q) {
         q.wire_protocol().builtin.discovery_config.discoveryProtocol =
             rtps::DiscoveryProtocol_t::CLIENT;
       },
       "only SIMPLE discovery"},
  };
  for (const Case& c : cases) {
    DomainParticipantQos q = fb::LoopbackParticipantQos("p");
    c.mutate(q);
    const absl::Status s = fb::CheckLoopbackOnly(q, "origin-X");
    EXPECT_TRUE(absl::IsFailedPrecondition(s)) << c.what << ": " << s;
    EXPECT_THAT(std::string(s.message()), ::testing::HasSubstr(c.expected)) << c.what;
    EXPECT_THAT(std::string(s.message()), ::testing::HasSubstr("origin-X")) << c.what;
  }
}

TEST(FastDdsQos, MapsEveryProfileField) {
  namespace dds = eprosima::fastdds::dds;
  const QosProfile batch = QosProfile::Batch();
  const dds::DataWriterQos w = fb::WriterQos(batch);
  EXPECT_EQ(w.reliability().kind, dds::RELIABLE_RELIABILITY_QOS);
  EXPECT_EQ(w.durability().kind, dds::VOLATILE_DURABILITY_QOS);
  EXPECT_EQ(w.history().kind, dds::KEEP_ALL_HISTORY_QOS);
  // Room for the samples whose acks are one heartbeat away (fastdds_qos.h).
  EXPECT_EQ(w.resource_limits().max_samples_per_instance, 2 * batch.max_queue);
  EXPECT_EQ(fb::KeepAllWriterHistory(std::numeric_limits<int>::max()),
            std::numeric_limits<int>::max() / 2 * 2);  // saturates, no overflow
  EXPECT_EQ(w.reliable_writer_qos().times.heartbeatPeriod.to_ns(), 2'000'000);
  EXPECT_EQ(w.resource_limits().max_instances, 0);  // unlimited keys
  EXPECT_EQ(w.resource_limits().max_samples, 0);
  EXPECT_EQ(w.reliability().max_blocking_time.to_ns(), absl::ToInt64Nanoseconds(fb::kPublishSlice));
  EXPECT_THAT(w.representation().m_value, ::testing::ElementsAre(dds::XCDR_DATA_REPRESENTATION));
  EXPECT_EQ(w.data_sharing().kind(), dds::OFF);

  const dds::DataReaderQos r = fb::ReaderQos(batch);  // reliable keep-all: back-pressures
  EXPECT_EQ(r.history().kind, dds::KEEP_ALL_HISTORY_QOS);
  EXPECT_EQ(r.resource_limits().max_samples_per_instance, batch.max_queue);
  EXPECT_EQ(r.data_sharing().kind(), dds::OFF);

  const QosProfile policy = QosProfile::Policy();
  const dds::DataWriterQos pw = fb::WriterQos(policy);
  EXPECT_EQ(pw.durability().kind, dds::TRANSIENT_LOCAL_DURABILITY_QOS);
  EXPECT_EQ(pw.history().kind, dds::KEEP_LAST_HISTORY_QOS);
  EXPECT_EQ(pw.history().depth, 1);
  EXPECT_EQ(pw.resource_limits().max_samples_per_instance, 1);
  const dds::DataReaderQos pr = fb::ReaderQos(policy);  // never back-pressures
  EXPECT_EQ(pr.durability().kind, dds::TRANSIENT_LOCAL_DURABILITY_QOS);
  EXPECT_EQ(pr.resource_limits().max_samples,
            0);  // unlimited: the backend's queue applies keep-last

  const QosProfile state = QosProfile::State();
  EXPECT_EQ(fb::WriterQos(state).reliability().kind, dds::BEST_EFFORT_RELIABILITY_QOS);
  EXPECT_EQ(fb::ReaderQos(state).reliability().kind, dds::BEST_EFFORT_RELIABILITY_QOS);
  QosProfile quick = QosProfile::Command();  // 100 ms blocking: sliced at kPublishSlice
  quick.max_blocking_time = absl::Milliseconds(3);
  EXPECT_EQ(fb::WriterQos(quick).reliability().max_blocking_time.to_ns(), 3'000'000);
}

// ---- Wire conversion ----------------------------------------------------------------

template <typename T>
T RoundTrip(const T& in) {
  typename fb::WireOf<T>::Wire wire;
  fb::ToWire(in, wire);
  T out;
  const absl::Status s = fb::FromWire(wire, out);
  EXPECT_TRUE(s.ok()) << s;
  return out;
}

Eigen::MatrixXd Distinct(int rows, int cols, double base) {
  Eigen::MatrixXd m(rows, cols);
  for (int c = 0; c < cols; ++c) {
    for (int r = 0; r < rows; ++r) m(r, c) = base + 10.0 * c + r + 0.25;
  }
  return m;
}

TransitionBatch MakeTransition() {
  TransitionBatch t;
  t.run_id = "run-T";
  t.env_id = 3;
  t.step = 77;
  t.policy_version = 5;
  t.obs = Distinct(3, 4, 0);
  t.action = Distinct(2, 4, 100);
  t.reward = Eigen::VectorXd::LinSpaced(4, -1.0, 2.0);
  t.next_obs = Distinct(3, 4, 200);
  t.terminated = {0, 1, 0, 0};
  t.truncated = {0, 0, 1, 0};
  t.cost = Eigen::VectorXd::LinSpaced(4, 0.0, 0.75);
  t.unsafe = {1, 0, 0, 1};
  t.signed_distance = Eigen::VectorXd::LinSpaced(4, -0.5, 0.5);
  t.intervened = {0, 0, 1, 1};
  return t;
}

TEST(FastDdsConvert, EveryTypeRoundTripsExactly) {
  ObservationBatch o = MakeObs(9, 4, 3, "run-O", 2);
  o.obs = Distinct(3, 4, 1);
  o.timestamp_ns = -123456789;
  o.episode_start = {1, 0, 0, 1};
  const ObservationBatch o2 = RoundTrip(o);
  EXPECT_EQ(o2.run_id, o.run_id);
  EXPECT_EQ(o2.env_id, 2u);
  EXPECT_EQ(o2.step, 9u);
  EXPECT_EQ(o2.timestamp_ns, o.timestamp_ns);
  EXPECT_EQ(o2.obs, o.obs);  // column-major layout preserved, including shape
  EXPECT_EQ(o2.episode_start, o.episode_start);

  NominalActionBatch n;
  n.run_id = "run-N";
  n.step = 4;
  n.policy_version = 8;
  n.action = Distinct(2, 3, 5);
  n.action(1, 2) = std::numeric_limits<double>::quiet_NaN();  // allowed on this topic
  const NominalActionBatch n2 = RoundTrip(n);
  EXPECT_EQ(n2.policy_version, 8u);
  EXPECT_TRUE(std::isnan(n2.action(1, 2)));
  EXPECT_EQ(n2.action(0, 1), n.action(0, 1));
  EXPECT_EQ(n2.action.rows(), 2);
  EXPECT_TRUE(n2.Validate().ok());

  ActionBatch a;
  a.run_id = "run-A";
  a.env_id = 1;
  a.action = Distinct(2, 3, 7);
  a.intervened = {1, 0, 1};
  const ActionBatch a2 = RoundTrip(a);
  EXPECT_EQ(a2.action, a.action);
  EXPECT_EQ(a2.intervened, a.intervened);

  const TransitionBatch t = MakeTransition();
  const TransitionBatch t2 = RoundTrip(t);
  EXPECT_EQ(t2.obs, t.obs);
  EXPECT_EQ(t2.action, t.action);
  EXPECT_EQ(t2.reward, t.reward);
  EXPECT_EQ(t2.next_obs, t.next_obs);
  EXPECT_EQ(t2.cost, t.cost);
  EXPECT_EQ(t2.signed_distance, t.signed_distance);
  EXPECT_EQ(t2.terminated, t.terminated);
  EXPECT_EQ(t2.truncated, t.truncated);
  EXPECT_EQ(t2.unsafe, t.unsafe);
  EXPECT_EQ(t2.intervened, t.intervened);
  EXPECT_TRUE(t2.Validate().ok()) << t2.Validate();

  const PolicyUpdate p = MakePolicy(3, 1000, "safety", "run-P");
  const PolicyUpdate p2 = RoundTrip(p);
  EXPECT_EQ(p2.policy, "safety");
  EXPECT_EQ(p2.version, 3u);
  EXPECT_EQ(p2.trained_steps, 3000u);
  EXPECT_EQ(p2.format, p.format);
  EXPECT_EQ(p2.checkpoint, p.checkpoint);

  LimbState s;
  s.run_id = "run-L";
  s.device_id = "limb-0";
  s.timestamp_ns = 5;
  s.sequence_number = 6;
  s.theta_x = 0.1;
  s.theta_y = -0.2;
  s.theta_dot_x = 0.3;
  s.theta_dot_y = -0.4;
  s.coil_duty = {0.0, 0.25, 0.5, 1.0};
  s.fault_flags = 0x5;
  const LimbState s2 = RoundTrip(s);
  EXPECT_EQ(s2.device_id, "limb-0");
  EXPECT_EQ(s2.theta_dot_y, -0.4);
  EXPECT_EQ(s2.coil_duty, s.coil_duty);
  EXPECT_EQ(s2.fault_flags, 0x5u);

  LimbCommand c;
  c.run_id = "run-L";
  c.device_id = "limb-1";
  c.sequence_number = 10;
  c.issued_timestamp_ns = 11;
  c.discrete_action = 2;
  c.coil_duty = {1.0, 0.0, 0.5, 0.5};
  c.timeout_ms = 250;
  const LimbCommand c2 = RoundTrip(c);
  EXPECT_EQ(c2.discrete_action, 2);
  EXPECT_EQ(c2.coil_duty, c.coil_duty);
  EXPECT_EQ(c2.timeout_ms, 250u);
}

TEST(FastDdsConvert, InconsistentSizesNameTheField) {
  ::cosafe::TransitionBatch wire;
  fb::ToWire(MakeTransition(), wire);
  wire.reward().pop_back();
  TransitionBatch out;
  const absl::Status s = fb::FromWire(wire, out);
  EXPECT_TRUE(absl::IsInvalidArgument(s)) << s;
  EXPECT_THAT(std::string(s.message()), ::testing::HasSubstr("TransitionBatch.reward"));

  ::cosafe::ObservationBatch obs;
  fb::ToWire(MakeObs(1), obs);
  obs.num_envs(obs.num_envs() + 1);
  ObservationBatch o;
  EXPECT_THAT(std::string(fb::FromWire(obs, o).message()),
              ::testing::HasSubstr("ObservationBatch.data"));
}

// MD5 over the big-endian CDR key (string run_id, uint32 env_id), padding
// zero, computed independently of Fast CDR.
std::array<uint8_t, 16> ExpectedObservationKeyHash(const std::string& run_id, uint32_t env_id) {
  std::vector<unsigned char> bytes;
  auto u32 = [&](uint32_t v) {
    for (int shift = 24; shift >= 0; shift -= 8)
      bytes.push_back(static_cast<unsigned char>(v >> shift));
  };
  u32(static_cast<uint32_t>(run_id.size() + 1));
  bytes.insert(bytes.end(), run_id.begin(), run_id.end());
  bytes.push_back(0);
  while (bytes.size() % 4 != 0) bytes.push_back(0);
  u32(env_id);
  MD5 md5;
  md5.init();
  md5.update(bytes.data(), static_cast<MD5::size_type>(bytes.size()));
  md5.finalize();
  std::array<uint8_t, 16> out{};
  std::copy(md5.digest, md5.digest + 16, out.begin());
  return out;
}

std::array<uint8_t, 16> Bytes(const rtps::InstanceHandle_t& h) {
  std::array<uint8_t, 16> out{};
  for (size_t i = 0; i < 16; ++i) out[i] = h.value[i];
  return out;
}

TEST(FastDdsConvert, KeyHashIsTheStandardMd5WithZeroPadding) {
  fb::WireOf<ObservationBatch>::PubSub type;
  // Lengths 8..1 put 0..3 padding bytes between run_id and env_id, where
  // the previous (longer) key had characters: stale padding would show.
  for (size_t len = 8; len >= 1; --len) {
    ::cosafe::ObservationBatch wire;
    wire.run_id(std::string(len, 'r'));
    wire.env_id(static_cast<uint32_t>(40 + len));
    rtps::InstanceHandle_t mine;
    rtps::InstanceHandle_t theirs;
    ASSERT_TRUE(type.getKey(&wire, &mine));
    // The generated getKey agrees only on a fresh object: it reuses one
    // buffer and so hashes the previous key's bytes left in the padding.
    ::cosafe::ObservationBatchPubSubType generated;
    ASSERT_TRUE(generated.getKey(&wire, &theirs));
    const auto expected = ExpectedObservationKeyHash(wire.run_id(), wire.env_id());
    EXPECT_EQ(Bytes(mine), expected) << "len " << len;
    EXPECT_EQ(mine, theirs) << "len " << len;  // same instances as the generated code (and Cyclone)
  }
  // Longer than the IDL's 255-character estimate (messages.h allows 256).
  ::cosafe::ObservationBatch wire;
  wire.run_id(std::string(kMaxIdLength, 'x'));
  wire.env_id(1);
  rtps::InstanceHandle_t handle;
  ASSERT_TRUE(type.getKey(&wire, &handle));
  const auto expected = ExpectedObservationKeyHash(wire.run_id(), 1);
  EXPECT_EQ(Bytes(handle), expected);
}

// ---- Two buses of one process ---------------------------------------------------------

struct BusPair {
  std::unique_ptr<Bus> a;
  std::unique_ptr<Bus> b;
};

BusPair MakePair(int domain) {
  BusPair p;
  auto a = CreateBus("fastdds", Options(domain, "bus-a"));
  auto b = CreateBus("fastdds", Options(domain, "bus-b"));
  EXPECT_TRUE(a.ok() && b.ok()) << a.status() << " / " << b.status();
  if (a.ok()) p.a = std::move(*a);
  if (b.ok()) p.b = std::move(*b);
  return p;
}

TEST(FastDdsTwoBuses, ExchangeEveryTypeBothWays) {
  BusPair p = MakePair(232);
  ASSERT_TRUE(p.a && p.b);
  auto t_pub = p.a->CreatePublisher<TransitionBatch>("t", "batch");
  auto t_sub = p.b->CreateSubscriber<TransitionBatch>("t", "batch");
  auto c_pub = p.b->CreatePublisher<LimbCommand>("cmd", "command");
  auto c_sub = p.a->CreateSubscriber<LimbCommand>("cmd", "command");
  auto s_pub = p.a->CreatePublisher<LimbState>("limb", "state");
  auto s_sub = p.b->CreateSubscriber<LimbState>("limb", "state");
  auto n_pub = p.b->CreatePublisher<NominalActionBatch>("nominal", "batch");
  auto n_sub = p.a->CreateSubscriber<NominalActionBatch>("nominal", "batch");
  ASSERT_TRUE(t_pub.ok() && t_sub.ok() && c_pub.ok() && c_sub.ok() && s_pub.ok() && s_sub.ok() &&
              n_pub.ok() && n_sub.ok());
  ASSERT_TRUE(WaitFor([&] {
    return (*t_pub)->matched_subscribers() == 1 && (*c_pub)->matched_subscribers() == 1 &&
           (*s_pub)->matched_subscribers() == 1 && (*n_pub)->matched_subscribers() == 1;
  }));

  const TransitionBatch t = MakeTransition();
  ASSERT_TRUE((*t_pub)->Publish(t).ok());
  std::optional<TransitionBatch> t2 = (*t_sub)->Take(absl::Seconds(5));
  ASSERT_TRUE(t2.has_value());
  EXPECT_EQ(t2->next_obs, t.next_obs);
  EXPECT_EQ(t2->signed_distance, t.signed_distance);
  EXPECT_EQ(t2->unsafe, t.unsafe);

  LimbCommand c;
  c.run_id = "run-1";
  c.device_id = "limb";
  c.discrete_action = LimbCommand::kNoDiscreteAction;
  c.coil_duty = {0.1, 0.2, 0.3, 0.4};
  c.timeout_ms = 100;
  ASSERT_TRUE((*c_pub)->Publish(c).ok());
  std::optional<LimbCommand> c2 = (*c_sub)->Take(absl::Seconds(5));
  ASSERT_TRUE(c2.has_value());
  EXPECT_EQ(c2->coil_duty, c.coil_duty);

  LimbState s;
  s.run_id = "run-1";
  s.device_id = "limb";
  s.theta_x = 0.5;
  ASSERT_TRUE(WaitFor([&] {  // best effort: repeat until one lands
    EXPECT_TRUE((*s_pub)->Publish(s).ok());
    return (*s_sub)->stats().received > 0;
  }));
  std::optional<LimbState> s2 = (*s_sub)->Take(absl::Seconds(1));
  ASSERT_TRUE(s2.has_value());
  EXPECT_EQ(s2->theta_x, 0.5);

  NominalActionBatch n;
  n.run_id = "run-1";
  n.action = Eigen::MatrixXd::Constant(1, 2, std::numeric_limits<double>::infinity());
  ASSERT_TRUE((*n_pub)->Publish(n).ok());
  std::optional<NominalActionBatch> n2 = (*n_sub)->Take(absl::Seconds(5));
  ASSERT_TRUE(n2.has_value());  // non-finite nominal actions reach the safety filter
  EXPECT_TRUE(std::isinf(n2->action(0, 1)));
}

TEST(FastDdsTwoBuses, MegabytePolicyUpdatesArriveIntact) {
  constexpr size_t kBytes = size_t{1} << 20;
  BusPair p = MakePair(232);
  ASSERT_TRUE(p.a && p.b);
  QosProfile reliable = QosProfile::Policy();
  reliable.durability = Durability::kVolatile;
  reliable.history = HistoryKind::kKeepAll;
  reliable.max_queue = 4;
  reliable.max_blocking_time = absl::Seconds(10);
  auto pub = p.a->CreatePublisher<PolicyUpdate>("weights", reliable);
  auto sub = p.b->CreateSubscriber<PolicyUpdate>("weights", reliable);
  ASSERT_TRUE(pub.ok() && sub.ok());
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }));
  constexpr uint64_t kUpdates = 8;
  std::vector<PolicyUpdate> got;
  std::thread reader([&] {
    while (got.size() < kUpdates) {
      std::optional<PolicyUpdate> u = (*sub)->Take(absl::Seconds(20));
      if (!u) return;
      got.push_back(std::move(*u));
    }
  });
  const absl::Time t0 = absl::Now();
  for (uint64_t v = 1; v <= kUpdates; ++v) {
    ASSERT_TRUE((*pub)->Publish(MakePolicy(v, kBytes)).ok()) << v;
  }
  reader.join();
  const absl::Duration took = absl::Now() - t0;
  ASSERT_EQ(got.size(), kUpdates);
  for (uint64_t v = 1; v <= kUpdates; ++v) {
    EXPECT_EQ(got[v - 1].version, v);
    EXPECT_EQ(got[v - 1].checkpoint, MakePolicy(v, kBytes).checkpoint) << "version " << v;
  }
  const double mb_per_s = kUpdates / absl::ToDoubleSeconds(took);
  std::printf("[ measured ] 1 MiB PolicyUpdate over UDP loopback: %.1f updates/s (%s for %lu)\n",
              mb_per_s, absl::FormatDuration(took).c_str(), kUpdates);
  RecordProperty("policy_updates_per_s", std::to_string(mb_per_s));
  EXPECT_EQ((*sub)->stats().rejected, 0u);
}

TEST(FastDdsTwoBuses, RoundTripLatencyAndThroughput) {
  BusPair p = MakePair(232);
  ASSERT_TRUE(p.a && p.b);
  const QosProfile qos = ReliableQueue(64, absl::Seconds(10));
  auto ping = p.a->CreatePublisher<ObservationBatch>("ping", qos);
  auto ping_sub = p.b->CreateSubscriber<ObservationBatch>("ping", qos);
  auto pong = p.b->CreatePublisher<ObservationBatch>("pong", qos);
  auto pong_sub = p.a->CreateSubscriber<ObservationBatch>("pong", qos);
  ASSERT_TRUE(ping.ok() && ping_sub.ok() && pong.ok() && pong_sub.ok());
  ASSERT_TRUE(WaitFor(
      [&] { return (*ping)->matched_subscribers() == 1 && (*pong)->matched_subscribers() == 1; }));
  std::atomic<bool> done{false};
  std::thread echo([&] {
    while (!done.load()) {
      std::optional<ObservationBatch> b = (*ping_sub)->Take(absl::Milliseconds(100));
      if (b) {
        EXPECT_TRUE((*pong)->Publish(*b).ok());
      }
    }
  });
  constexpr int kRounds = 500;
  std::vector<double> us;
  ObservationBatch b = MakeObs(0, 4, 3);
  for (int i = 0; i < kRounds; ++i) {
    b.step = static_cast<uint64_t>(i);
    const absl::Time t0 = absl::Now();
    ASSERT_TRUE((*ping)->Publish(b).ok());
    std::optional<ObservationBatch> back = (*pong_sub)->Take(absl::Seconds(5));
    ASSERT_TRUE(back.has_value());
    ASSERT_EQ(back->step, b.step);
    us.push_back(absl::ToDoubleMicroseconds(absl::Now() - t0));
  }
  done = true;
  echo.join();
  std::sort(us.begin(), us.end());
  const double median = us[us.size() / 2];
  const double p99 = us[us.size() * 99 / 100];
  std::printf(
      "[ measured ] round trip (2 hops, reliable, 4x3 batch): median %.0f us, p99 %.0f us\n",
      median, p99);
  RecordProperty("rtt_median_us", std::to_string(median));
  RecordProperty("rtt_p99_us", std::to_string(p99));
  EXPECT_LT(median, 20'000.0);

  // One-way stream between the buses.
  constexpr uint64_t kN = 20'000;
  uint64_t received = 0;
  std::thread consumer([&] {
    while (received < kN && (*pong_sub)->Take(absl::Seconds(10))) ++received;
  });
  const absl::Time t0 = absl::Now();
  for (uint64_t i = 0; i < kN; ++i) {
    b.step = i;
    ASSERT_TRUE((*pong)->Publish(b).ok());
  }
  consumer.join();
  const double rate = kN / absl::ToDoubleSeconds(absl::Now() - t0);
  std::printf("[ measured ] reliable keep-all stream (max_queue 64): %.0f samples/s\n", rate);
  RecordProperty("samples_per_s", std::to_string(rate));
  EXPECT_EQ(received, kN);
}

// A ping-pong on the "command" QoS (reliable keep-all, max_queue 16) as
// fast as two buses go (~5-10 kHz). Readers acknowledge only on a
// heartbeat, so with a 16-sample writer history and 5 ms heartbeats the
// history filled every few milliseconds and the next write waited up to
// 5 ms for an ack (~5 % of rounds took >= 2 ms). With the writer history
// and heartbeat of fastdds_qos.h no round waits on an ack.
TEST(FastDdsTwoBuses, FastPingPongOnCommandQosNeverWaitsForAcks) {
  BusPair p = MakePair(231);
  ASSERT_TRUE(p.a && p.b);
  auto ping = p.a->CreatePublisher<ObservationBatch>("ping_cmd", "command");
  auto ping_sub = p.b->CreateSubscriber<ObservationBatch>("ping_cmd", "command");
  auto pong = p.b->CreatePublisher<ObservationBatch>("pong_cmd", "command");
  auto pong_sub = p.a->CreateSubscriber<ObservationBatch>("pong_cmd", "command");
  ASSERT_TRUE(ping.ok() && ping_sub.ok() && pong.ok() && pong_sub.ok());
  ASSERT_TRUE(WaitFor(
      [&] { return (*ping)->matched_subscribers() == 1 && (*pong)->matched_subscribers() == 1; }));
  std::atomic<bool> done{false};
  std::thread echo([&] {
    while (!done.load()) {
      std::optional<ObservationBatch> b = (*ping_sub)->Take(absl::Milliseconds(100));
      if (b) {
        EXPECT_TRUE((*pong)->Publish(*b).ok());
      }
    }
  });
  constexpr int kRounds = 2000;
  // Waiting on an ack took 4-10 ms per round (before f14b1b1); scheduling
  // noise on a loaded 2-core machine reaches ~3.5 ms at p99.
  constexpr absl::Duration kSlow = absl::Milliseconds(4);
  int slow = 0;
  std::vector<double> us;
  ObservationBatch b = MakeObs(0, 4, 3);
  for (int i = 0; i < kRounds; ++i) {
    b.step = static_cast<uint64_t>(i);
    const absl::Time t0 = absl::Now();
    ASSERT_TRUE((*ping)->Publish(b).ok());
    std::optional<ObservationBatch> back = (*pong_sub)->Take(absl::Seconds(5));
    ASSERT_TRUE(back.has_value());
    ASSERT_EQ(back->step, b.step);
    const absl::Duration rtt = absl::Now() - t0;
    us.push_back(absl::ToDoubleMicroseconds(rtt));
    if (rtt >= kSlow) ++slow;
  }
  done = true;
  echo.join();
  std::sort(us.begin(), us.end());
  std::printf(
      "[ measured ] ping-pong on \"command\": median %.0f us, p99 %.0f us, %d of %d rounds "
      ">= 4 ms\n",
      us[us.size() / 2], us[us.size() * 99 / 100], slow, kRounds);
  // Scheduling noise on a loaded machine makes a few slow rounds (51 of
  // 2000 at >= 2 ms measured with training beside the suite); waiting on
  // acks made ~100.
  EXPECT_LT(slow, kRounds / 50);
  EXPECT_EQ((*ping)->stats().timeouts, 0u);
  EXPECT_EQ((*pong)->stats().timeouts, 0u);
}

TEST(FastDdsTwoBuses, KeepAllWriterInterleavingManyInstancesDeliversAll) {
  // Many keys through one keep-all writer (Fast DDS keeps an instance slot
  // while it holds samples: a finite max_instances would stall here).
  BusPair p = MakePair(232);
  ASSERT_TRUE(p.a && p.b);
  const QosProfile qos = ReliableQueue(8, absl::Seconds(10));
  auto pub = p.a->CreatePublisher<ObservationBatch>("many", qos);
  auto sub = p.b->CreateSubscriber<ObservationBatch>("many", qos);
  ASSERT_TRUE(pub.ok() && sub.ok());
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }));
  constexpr uint32_t kEnvs = 40;
  constexpr uint64_t kSteps = 5;
  std::vector<std::vector<uint64_t>> steps(kEnvs);
  std::thread reader([&] {
    for (uint64_t n = 0; n < kEnvs * kSteps; ++n) {
      std::optional<ObservationBatch> b = (*sub)->Take(absl::Seconds(10));
      if (!b) return;
      steps[b->env_id].push_back(b->step);
    }
  });
  for (uint64_t s = 0; s < kSteps; ++s) {
    for (uint32_t e = 0; e < kEnvs; ++e) {
      const absl::Status st = (*pub)->Publish(MakeObs(s, 1, 1, "run-1", e));
      ASSERT_TRUE(st.ok()) << e << "/" << s << ": " << st;
    }
  }
  reader.join();
  for (uint32_t e = 0; e < kEnvs; ++e) {
    EXPECT_THAT(steps[e], ::testing::ElementsAre(0u, 1u, 2u, 3u, 4u)) << "env " << e;
  }
}

TEST(FastDdsTwoBuses, DestroyingTheSubscriberUnblocksItsPublisher) {
  BusPair p = MakePair(232);
  ASSERT_TRUE(p.a && p.b);
  RunBounded(absl::Seconds(20), [&] {
    const QosProfile qos = ReliableQueue(1, absl::Seconds(30));
    auto pub = p.a->CreatePublisher<ObservationBatch>("unblock", qos);
    auto sub = p.b->CreateSubscriber<ObservationBatch>("unblock", qos);  // never reads
    ASSERT_TRUE(pub.ok() && sub.ok());
    ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }));
    std::atomic<int> ok{0};
    absl::Status blocked = absl::OkStatus();
    std::thread t([&] {
      for (uint64_t i = 0; i < 100 && blocked.ok(); ++i) {
        blocked = (*pub)->Publish(MakeObs(i));
        if (blocked.ok()) ok.fetch_add(1);
      }
    });
    ASSERT_TRUE(WaitFor([&] { return ok.load() >= 3; }));
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    EXPECT_LT(ok.load(), 100);  // blocked on the full subscriber
    sub->reset();               // unmatched: the writer stops waiting for it
    t.join();
    EXPECT_TRUE(blocked.ok()) << blocked;
    EXPECT_EQ(ok.load(), 100);
  });
}

TEST(FastDdsBackend, CallbackMayDestroyItsOwnSubscriber) {
  auto bus = CreateBus("fastdds", Options(230));
  ASSERT_TRUE(bus.ok());
  RunBounded(absl::Seconds(10), [&] {
    std::unique_ptr<Subscriber<ObservationBatch>> sub;
    std::mutex mu;
    std::atomic<int> calls{0};
    auto created = (*bus)->CreateCallbackSubscriber<ObservationBatch>(
        "selfdestroy", "batch", [&](const ObservationBatch&) {
          calls.fetch_add(1);
          std::lock_guard<std::mutex> lock(mu);
          sub.reset();
        });
    ASSERT_TRUE(created.ok());
    {
      std::lock_guard<std::mutex> lock(mu);
      sub = std::move(*created);
    }
    auto pub = (*bus)->CreatePublisher<ObservationBatch>("selfdestroy", "batch");
    ASSERT_TRUE(pub.ok());
    ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }));
    ASSERT_TRUE((*pub)->Publish(MakeObs(0)).ok());
    ASSERT_TRUE(WaitFor([&] { return calls.load() == 1; }));
    ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 0; }));
    EXPECT_TRUE((*pub)->Publish(MakeObs(1)).ok());
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(20));  // let the detached thread exit
}

std::set<std::string> FastRtpsShmSegments() {
  std::set<std::string> names;
  if (DIR* d = opendir("/dev/shm")) {
    while (dirent* e = readdir(d)) {
      const std::string name = e->d_name;
      if (name.rfind("fastrtps_", 0) == 0) names.insert(name);
    }
    closedir(d);
  }
  return names;
}

TEST(FastDdsBackend, NeverCreatesSharedMemorySegments) {
  const std::set<std::string> before = FastRtpsShmSegments();
  {
    BusPair p = MakePair(230);
    ASSERT_TRUE(p.a && p.b);
    auto pub = p.a->CreatePublisher<PolicyUpdate>("shm_check", "policy");
    auto sub = p.b->CreateSubscriber<PolicyUpdate>("shm_check", "policy");
    ASSERT_TRUE(pub.ok() && sub.ok());
    ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }));
    ASSERT_TRUE((*pub)->Publish(MakePolicy(1, 4096)).ok());
    ASSERT_TRUE((*sub)->Take(absl::Seconds(5)).has_value());
    EXPECT_EQ(FastRtpsShmSegments(), before);
  }
  EXPECT_EQ(FastRtpsShmSegments(), before);
}

}  // namespace
}  // namespace cosafe::transport::testing
