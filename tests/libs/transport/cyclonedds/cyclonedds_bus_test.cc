// The cyclonedds backend: the shared contract suite, plus what is specific
// to Cyclone DDS: configuration (built-in loopback, profile files and their
// refusal), domains shared by buses of one process, every type's wire
// conversion, large samples, and measured latency / throughput.
// Runs inside netns-run (a namespace with only loopback).
#include "libs/transport/cyclonedds/cyclonedds_bus.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "libs/transport/cyclonedds/cyclonedds_domain.h"
#include "libs/transport/cyclonedds/cyclonedds_wire.h"
#include "tests/libs/transport/bus_contract.h"

namespace cosafe::transport::testing {
namespace {

using ::testing::HasSubstr;

// The backend must be registered before the suite's SetUp runs.
const bool kRegistered = [] {
  const absl::Status s = RegisterCycloneDdsBackend();
  if (!s.ok()) {
    std::fprintf(stderr, "RegisterCycloneDdsBackend: %s\n", s.ToString().c_str());
    std::abort();
  }
  return true;
}();

INSTANTIATE_TEST_SUITE_P(CycloneDds, BusContractTest, ::testing::Values("cyclonedds"));

// Domain ids 211..232 belong to the tests below (the suite uses 10..209).
std::unique_ptr<Bus> MakeBus(int domain_id, const std::string& profile = "",
                             const std::string& name = "cyclonedds-test") {
  BusOptions o;
  o.domain_id = domain_id;
  o.participant_name = name;
  o.profile_path = profile;
  auto bus = CreateBus("cyclonedds", o);
  EXPECT_TRUE(bus.ok()) << bus.status();
  return bus.ok() ? std::move(*bus) : nullptr;
}

std::string WriteTempFile(const std::string& name, const std::string& text) {
  const std::string path = ::testing::TempDir() + name;
  std::ofstream(path) << text;
  return path;
}

std::string DeployProfile(const std::string& file) {
  return absl::StrCat(COSAFE_SOURCE_DIR, "/deploy/dds/", file);
}

// Publishes `sample` on bus `from` and returns what a subscriber on bus
// `to` receives (nullopt after 5 s).
template <Message T>
std::optional<T> RoundTrip(Bus& from, Bus& to, const std::string& topic, const T& sample,
                           const QosProfile& qos = QosProfile::Batch()) {
  auto sub = to.CreateSubscriber<T>(topic, qos);
  auto pub = from.CreatePublisher<T>(topic, qos);
  EXPECT_TRUE(sub.ok()) << sub.status();
  EXPECT_TRUE(pub.ok()) << pub.status();
  if (!sub.ok() || !pub.ok()) return std::nullopt;
  EXPECT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }));
  EXPECT_TRUE((*pub)->Publish(sample).ok());
  return (*sub)->Take(absl::Seconds(5));
}

double Value(int i) { return 0.25 * i - 3.0 + 1e-9 * i * i; }

Eigen::MatrixXd Pattern(int rows, int cols, int salt) {
  Eigen::MatrixXd m(rows, cols);
  for (int c = 0; c < cols; ++c) {
    for (int r = 0; r < rows; ++r) m(r, c) = Value(salt + r + 100 * c);
  }
  return m;
}

TEST(CycloneDdsBackend, RegistrationIsIdempotent) {
  EXPECT_TRUE(RegisterCycloneDdsBackend().ok());
  EXPECT_TRUE(RegisterCycloneDdsBackend().ok());
  EXPECT_THAT(BusBackendNames(), ::testing::Contains("cyclonedds"));
  auto bus = MakeBus(211);
  ASSERT_NE(bus, nullptr);
  EXPECT_EQ(bus->backend_name(), "cyclonedds");
}

TEST(CycloneDdsBackend, MissingProfileRefusesNamingTheFile) {
  BusOptions o;
  o.domain_id = 212;
  o.profile_path = "/nonexistent/cosafe/cyclone_profile.xml";
  auto bus = CreateBus("cyclonedds", o);
  ASSERT_FALSE(bus.ok());
  EXPECT_TRUE(absl::IsNotFound(bus.status())) << bus.status();
  EXPECT_THAT(std::string(bus.status().message()), HasSubstr(o.profile_path));
  o.profile_path = ::testing::TempDir();  // a directory is not a profile either
  bus = CreateBus("cyclonedds", o);
  ASSERT_FALSE(bus.ok());
  EXPECT_THAT(std::string(bus.status().message()), HasSubstr(o.profile_path));
}

TEST(CycloneDdsBackend, ProfileCycloneRejectsIsRefusedWithCyclonesReason) {
  const std::string path =
      WriteTempFile("cyclone_unknown_element.xml",
                    "<CycloneDDS><Domain id=\"any\"><General>"
                    "<Interfaces><NetworkInterface address=\"127.0.0.1\"/></Interfaces>"
                    "<AllowMulticast>false</AllowMulticast><NoSuchSetting>1</NoSuchSetting>"
                    "</General></Domain></CycloneDDS>");
  BusOptions o;
  o.domain_id = 213;
  o.profile_path = path;
  auto bus = CreateBus("cyclonedds", o);
  ASSERT_FALSE(bus.ok());
  EXPECT_TRUE(absl::IsInvalidArgument(bus.status())) << bus.status();
  EXPECT_THAT(std::string(bus.status().message()), HasSubstr(path));
  EXPECT_THAT(std::string(bus.status().message()), HasSubstr("NoSuchSetting"));

  const std::string malformed =
      WriteTempFile("cyclone_malformed.xml",
                    "<CycloneDDS><Domain id=\"any\"><General><Interfaces><NetworkInterface "
                    "address=\"127.0.0.1\"/></Interfaces><AllowMulticast>false</General>");
  o.profile_path = malformed;
  bus = CreateBus("cyclonedds", o);
  ASSERT_FALSE(bus.ok());
  EXPECT_THAT(std::string(bus.status().message()), HasSubstr(malformed));
  // Nothing was left behind: the built-in configuration still starts on 213.
  o.profile_path.clear();
  EXPECT_TRUE(CreateBus("cyclonedds", o).ok());
}

TEST(CycloneDdsBackend, ProfilesThatWouldFallBackToDefaultsAreRefused) {
  const std::string iface = "<Interfaces><NetworkInterface address=\"127.0.0.1\"/></Interfaces>";
  const std::string mcast = "<AllowMulticast>false</AllowMulticast>";
  struct Case {
    std::string name, xml, expect;
  };
  const std::vector<Case> cases = {
      {"other_domain.xml",
       "<CycloneDDS><Domain id=\"7\"><General>" + iface + mcast +
           "</General></Domain></CycloneDDS>",
       "no <Domain> element for domain 214"},
      {"no_interface.xml",
       "<CycloneDDS><Domain id=\"any\"><General>" + mcast + "</General></Domain></CycloneDDS>",
       "NetworkInterface"},
      {"no_multicast_choice.xml",
       "<CycloneDDS><Domain id=\"any\"><General>" + iface + "</General></Domain></CycloneDDS>",
       "AllowMulticast"},
      {"commented_out.xml",
       "<CycloneDDS><Domain id=\"any\"><General><!--" + iface + "-->" + mcast +
           "</General></Domain></CycloneDDS>",
       "NetworkInterface"},
      {"not_cyclone.xml", "<dds><profiles/></dds>", "<CycloneDDS>"},
  };
  for (const Case& c : cases) {
    BusOptions o;
    o.domain_id = 214;
    o.profile_path = WriteTempFile(c.name, c.xml);
    auto bus = CreateBus("cyclonedds", o);
    ASSERT_FALSE(bus.ok()) << c.name;
    EXPECT_TRUE(absl::IsInvalidArgument(bus.status())) << c.name << ": " << bus.status();
    EXPECT_THAT(std::string(bus.status().message()), HasSubstr(o.profile_path)) << c.name;
    EXPECT_THAT(std::string(bus.status().message()), HasSubstr(c.expect)) << c.name;
  }
  // The same domain id, "any" or no id is applied; other attributes and
  // elements named Domain* are not mistaken for it.
  for (const std::string domain :
       {"<Domain id=\"214\">", "<Domain id = 'any' >", "<Domain>", "<Domain xsi:id=\"3\">",
        "<DomainTag id=\"3\"/><Domain id=\"214\">"}) {
    EXPECT_TRUE(cyclonedds::CheckProfileText("<CycloneDDS>" + domain + "<General>" + iface + mcast +
                                                 "</General></Domain></CycloneDDS>",
                                             214, "x.xml")
                    .ok())
        << domain;
  }
  EXPECT_FALSE(cyclonedds::CheckProfileText("<CycloneDDS><DomainTag/><Domain id=\"3\"><General>" +
                                                iface + mcast + "</General></Domain></CycloneDDS>",
                                            214, "x.xml")
                   .ok());
}

TEST(CycloneDdsBackend, DomainIdBeyondThePortRangeIsInvalidArgument) {
  BusOptions o;
  o.domain_id = cyclonedds::kMaxDomainId + 1;
  auto bus = CreateBus("cyclonedds", o);
  ASSERT_FALSE(bus.ok());
  EXPECT_TRUE(absl::IsInvalidArgument(bus.status()));
  EXPECT_THAT(std::string(bus.status().message()), HasSubstr("BusOptions.domain_id"));
}

TEST(CycloneDdsBackend, DeployedLoopbackProfileWorks) {
  const std::string profile = DeployProfile("cyclonedds_loopback.xml");
  std::ostringstream text;
  text << std::ifstream(profile).rdbuf();
  ASSERT_TRUE(cyclonedds::CheckProfileText(text.str(), 215, profile).ok());
  auto a = MakeBus(215, profile, "a");
  auto b = MakeBus(215, profile, "b");
  ASSERT_TRUE(a && b);
  auto got = RoundTrip(*a, *b, "deployed", MakeObs(42));
  ASSERT_TRUE(got.has_value());
  EXPECT_EQ(got->step, 42u);
}

TEST(CycloneDdsBackend, LanProfileNeedsItsInterfaceVariable) {
  const std::string profile = DeployProfile("cyclonedds_lan.xml");
  ASSERT_EQ(unsetenv("COSAFE_DDS_INTERFACE"), 0);
  BusOptions o;
  o.domain_id = 216;
  o.profile_path = profile;
  auto bus = CreateBus("cyclonedds", o);
  ASSERT_FALSE(bus.ok());
  EXPECT_THAT(std::string(bus.status().message()), HasSubstr(profile));
  EXPECT_THAT(std::string(bus.status().message()), HasSubstr("COSAFE_DDS_INTERFACE"));
}

// With the variable set the LAN profile starts on the interface it names
// (here lo, the namespace's only interface: Cyclone disables multicast).
TEST(CycloneDdsBackend, LanProfileStartsOnTheInterfaceItNames) {
  ASSERT_EQ(setenv("COSAFE_DDS_INTERFACE", "lo", 1), 0);
  auto a = MakeBus(216, DeployProfile("cyclonedds_lan.xml"), "a");
  auto b = MakeBus(216, DeployProfile("cyclonedds_lan.xml"), "b");
  ASSERT_EQ(unsetenv("COSAFE_DDS_INTERFACE"), 0);
  ASSERT_TRUE(a && b);
  auto got = RoundTrip(*a, *b, "lan", MakeObs(5));
  ASSERT_TRUE(got.has_value());
  EXPECT_EQ(got->step, 5u);
}

TEST(CycloneDdsBackend, ABusWithAnotherConfigurationCannotJoinARunningDomain) {
  auto builtin = MakeBus(217);
  ASSERT_NE(builtin, nullptr);
  BusOptions o;
  o.domain_id = 217;
  o.profile_path = DeployProfile("cyclonedds_loopback.xml");
  auto other = CreateBus("cyclonedds", o);
  ASSERT_FALSE(other.ok());
  EXPECT_TRUE(absl::IsFailedPrecondition(other.status())) << other.status();
  EXPECT_THAT(std::string(other.status().message()), HasSubstr("built-in loopback"));
  // Once the domain is gone the file may create it.
  builtin.reset();
  EXPECT_TRUE(CreateBus("cyclonedds", o).ok());
}

TEST(CycloneDdsBackend, TwoBusesOfOneDomainExchangeSamplesBothWays) {
  auto a = MakeBus(218, "", "a");
  auto b = MakeBus(218, "", "b");
  ASSERT_TRUE(a && b);
  auto a_sub = a->CreateSubscriber<ActionBatch>("back", "command");
  auto b_pub = b->CreatePublisher<ActionBatch>("back", "command");
  auto b_sub = b->CreateSubscriber<ObservationBatch>("forth", "batch");
  auto a_pub = a->CreatePublisher<ObservationBatch>("forth", "batch");
  ASSERT_TRUE(a_sub.ok() && b_pub.ok() && b_sub.ok() && a_pub.ok());
  ASSERT_TRUE(WaitFor([&] {
    return (*a_pub)->matched_subscribers() == 1 && (*b_pub)->matched_subscribers() == 1;
  }));
  for (uint64_t i = 0; i < 20; ++i) {
    ASSERT_TRUE((*a_pub)->Publish(MakeObs(i)).ok());
    auto obs = (*b_sub)->Take(absl::Seconds(5));
    ASSERT_TRUE(obs.has_value());
    ActionBatch act;
    act.run_id = obs->run_id;
    act.step = obs->step;
    act.action = obs->obs.topRows(1);
    act.intervened.assign(static_cast<size_t>(obs->num_envs()), 1);
    ASSERT_TRUE((*b_pub)->Publish(act).ok());
    auto back = (*a_sub)->Take(absl::Seconds(5));
    ASSERT_TRUE(back.has_value());
    EXPECT_EQ(back->step, i);
    EXPECT_EQ(back->action, MakeObs(i).obs.topRows(1));
  }
  // A topic carries one type across the buses of a domain.
  auto wrong = b->CreateSubscriber<LimbState>("forth", "state");
  EXPECT_TRUE(absl::IsInvalidArgument(wrong.status())) << wrong.status();
  // Stopping one bus leaves the other working.
  b->Stop();
  EXPECT_TRUE(WaitFor([&] { return (*a_pub)->matched_subscribers() == 0; }));
  EXPECT_TRUE((*a_pub)->Publish(MakeObs(99)).ok());
}

TEST(CycloneDdsBackend, OneMegabytePolicyUpdateArrivesIntact) {
  auto a = MakeBus(219, "", "learner");
  auto b = MakeBus(219, "", "policy-server");
  ASSERT_TRUE(a && b);
  auto sub = b->CreateSubscriber<PolicyUpdate>("big_policy", "policy");
  auto pub = a->CreatePublisher<PolicyUpdate>("big_policy", "policy");
  ASSERT_TRUE(sub.ok() && pub.ok());
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }));
  for (uint64_t v = 1; v <= 3; ++v) {
    const PolicyUpdate sent = MakePolicy(v, (size_t{1} << 20) + 12345, v == 3 ? "safety" : "task");
    ASSERT_TRUE((*pub)->Publish(sent).ok());
    auto got = (*sub)->Take(absl::Seconds(10));
    ASSERT_TRUE(got.has_value()) << "version " << v;
    EXPECT_EQ(got->run_id, sent.run_id);
    EXPECT_EQ(got->policy, sent.policy);
    EXPECT_EQ(got->version, v);
    EXPECT_EQ(got->trained_steps, sent.trained_steps);
    EXPECT_EQ(got->format, sent.format);
    EXPECT_EQ(got->checkpoint, sent.checkpoint);
  }
  EXPECT_EQ((*sub)->stats().rejected, 0u);
}

TEST(CycloneDdsBackend, EveryTypeCrossesTheWireUnchanged) {
  auto a = MakeBus(220, "", "a");
  auto b = MakeBus(220, "", "b");
  ASSERT_TRUE(a && b);

  ObservationBatch obs = MakeObs(7, 5, 3, "run-obs", 11);
  obs.obs = Pattern(3, 5, 1);
  obs.timestamp_ns = -123456789;
  obs.episode_start = {1, 0, 0, 1, 0};
  auto obs_got = RoundTrip(*a, *b, "t_obs", obs);
  ASSERT_TRUE(obs_got.has_value());
  EXPECT_EQ(obs_got->run_id, obs.run_id);
  EXPECT_EQ(obs_got->env_id, 11u);
  EXPECT_EQ(obs_got->step, 7u);
  EXPECT_EQ(obs_got->timestamp_ns, obs.timestamp_ns);
  EXPECT_EQ(obs_got->obs, obs.obs);
  EXPECT_EQ(obs_got->episode_start, obs.episode_start);

  NominalActionBatch nom;
  nom.run_id = "run-nom";
  nom.env_id = 3;
  nom.step = 1ull << 40;
  nom.timestamp_ns = 5;
  nom.policy_version = 17;
  nom.action = Pattern(2, 4, 7);
  nom.action(1, 2) = std::numeric_limits<double>::quiet_NaN();  // travels (the filter's job)
  nom.action(0, 3) = -std::numeric_limits<double>::infinity();
  auto nom_got = RoundTrip(*a, *b, "t_nom", nom);
  ASSERT_TRUE(nom_got.has_value());
  EXPECT_EQ(nom_got->policy_version, 17u);
  EXPECT_EQ(nom_got->step, nom.step);
  ASSERT_EQ(nom_got->action.rows(), 2);
  ASSERT_EQ(nom_got->action.cols(), 4);
  EXPECT_TRUE(std::isnan(nom_got->action(1, 2)));
  EXPECT_EQ(nom_got->action(0, 3), -std::numeric_limits<double>::infinity());
  EXPECT_EQ(nom_got->action(1, 1), nom.action(1, 1));

  ActionBatch act;
  act.run_id = "run-act";
  act.env_id = 4;
  act.step = 9;
  act.timestamp_ns = 10;
  act.policy_version = 2;
  act.action = Pattern(3, 2, 13);
  act.intervened = {0, 1};
  auto act_got = RoundTrip(*a, *b, "t_act", act);
  ASSERT_TRUE(act_got.has_value());
  EXPECT_EQ(act_got->action, act.action);
  EXPECT_EQ(act_got->intervened, act.intervened);
  EXPECT_EQ(act_got->timestamp_ns, 10);

  TransitionBatch tr;
  tr.run_id = "run-tr";
  tr.env_id = 5;
  tr.step = 77;
  tr.policy_version = 8;
  tr.Resize(3, 4, 2);
  tr.obs = Pattern(4, 3, 20);
  tr.action = Pattern(2, 3, 30);
  tr.next_obs = Pattern(4, 3, 40);
  // Comma initialisers, not Vector3d temporaries (GCC 12 -Warray-bounds
  // false positive on their AVX-512 copy with -march=native).
  tr.reward << 1.5, -2.0, 0.125;
  tr.cost << 0.0, 1.0, 0.5;
  tr.signed_distance << 0.3, -0.1, 2.0;
  tr.terminated = {0, 1, 0};
  tr.truncated = {1, 0, 0};
  tr.unsafe = {0, 1, 1};
  tr.intervened = {1, 1, 0};
  auto tr_got = RoundTrip(*a, *b, "t_tr", tr);
  ASSERT_TRUE(tr_got.has_value());
  EXPECT_EQ(tr_got->policy_version, 8u);
  EXPECT_EQ(tr_got->obs, tr.obs);
  EXPECT_EQ(tr_got->action, tr.action);
  EXPECT_EQ(tr_got->next_obs, tr.next_obs);
  EXPECT_EQ(tr_got->reward, tr.reward);
  EXPECT_EQ(tr_got->cost, tr.cost);
  EXPECT_EQ(tr_got->signed_distance, tr.signed_distance);
  EXPECT_EQ(tr_got->terminated, tr.terminated);
  EXPECT_EQ(tr_got->truncated, tr.truncated);
  EXPECT_EQ(tr_got->unsafe, tr.unsafe);
  EXPECT_EQ(tr_got->intervened, tr.intervened);

  LimbState ls;
  ls.run_id = "run-limb";
  ls.device_id = "limb-0";
  ls.timestamp_ns = 99;
  ls.sequence_number = 1234;
  ls.theta_x = 0.1;
  ls.theta_y = -0.2;
  ls.theta_dot_x = 3.0;
  ls.theta_dot_y = -4.0;
  ls.coil_duty = {0.0, 0.25, 0.5, 1.0};
  ls.fault_flags = 0x5;
  auto ls_got = RoundTrip(*a, *b, "t_ls", ls, QosProfile::State());
  ASSERT_TRUE(ls_got.has_value());
  EXPECT_EQ(ls_got->device_id, "limb-0");
  EXPECT_EQ(ls_got->sequence_number, 1234u);
  EXPECT_EQ(ls_got->theta_x, 0.1);
  EXPECT_EQ(ls_got->theta_y, -0.2);
  EXPECT_EQ(ls_got->theta_dot_x, 3.0);
  EXPECT_EQ(ls_got->theta_dot_y, -4.0);
  EXPECT_EQ(ls_got->coil_duty, ls.coil_duty);
  EXPECT_EQ(ls_got->fault_flags, 0x5u);

  LimbCommand lc;
  lc.run_id = "run-limb";
  lc.device_id = "limb-1";
  lc.sequence_number = 8;
  lc.issued_timestamp_ns = 1000;
  lc.discrete_action = 3;
  lc.coil_duty = {0.1, 0.2, 0.3, 0.4};
  lc.timeout_ms = 250;
  auto lc_got = RoundTrip(*a, *b, "t_lc", lc, QosProfile::Command());
  ASSERT_TRUE(lc_got.has_value());
  EXPECT_EQ(lc_got->device_id, "limb-1");
  EXPECT_EQ(lc_got->issued_timestamp_ns, 1000);
  EXPECT_EQ(lc_got->discrete_action, 3);
  EXPECT_EQ(lc_got->coil_duty, lc.coil_duty);
  EXPECT_EQ(lc_got->timeout_ms, 250u);
}

// A flag byte other than 0/1 is not a DDS boolean: Cyclone cannot
// serialise it, so Publish refuses it naming the flag (every other invalid
// content travels and is rejected by subscribers, see the contract suite).
TEST(CycloneDdsBackend, FlagBytesOtherThanZeroOrOneAreRefusedAtPublish) {
  auto a = MakeBus(221, "", "a");
  auto b = MakeBus(221, "", "b");
  ASSERT_TRUE(a && b);
  auto sub = b->CreateSubscriber<ObservationBatch>("flags", "batch");
  auto pub = a->CreatePublisher<ObservationBatch>("flags", "batch");
  ASSERT_TRUE(sub.ok() && pub.ok());
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }));
  ObservationBatch bad = MakeObs(1);
  bad.episode_start[2] = 2;
  const absl::Status refused = (*pub)->Publish(bad);
  EXPECT_TRUE(absl::IsInvalidArgument(refused)) << refused;
  EXPECT_THAT(std::string(refused.message()), HasSubstr("ObservationBatch.episode_start[2]"));
  ASSERT_TRUE((*pub)->Publish(MakeObs(2)).ok());
  auto got = (*sub)->Take(absl::Seconds(5));
  ASSERT_TRUE(got.has_value());
  EXPECT_EQ(got->step, 2u);
  EXPECT_FALSE((*sub)->Take(absl::Milliseconds(20)).has_value());
  EXPECT_EQ((*pub)->stats().published, 1u);
}

// A subscriber whose queue is a single sample still delivers everything
// (its only slot is in the DDS reader; consumers pull from there).
TEST(CycloneDdsBackend, ReliableQueueOfOneDeliversEverySample) {
  auto bus = MakeBus(224);
  ASSERT_NE(bus, nullptr);
  const QosProfile qos = ReliableQueue(1, absl::Seconds(10));
  std::atomic<uint64_t> next{0};
  std::atomic<bool> ordered{true};
  auto cb =
      bus->CreateCallbackSubscriber<ObservationBatch>("one", qos, [&](const ObservationBatch& o) {
        if (o.step != next.load()) ordered = false;
        next = o.step + 1;
      });
  auto sub = bus->CreateSubscriber<ObservationBatch>("one", qos);
  auto pub = bus->CreatePublisher<ObservationBatch>("one", qos);
  ASSERT_TRUE(cb.ok() && sub.ok() && pub.ok());
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 2; }));
  constexpr uint64_t kN = 100;
  std::vector<uint64_t> got;
  std::thread reader([&] {
    while (got.size() < kN) {
      auto o = (*sub)->Take(absl::Seconds(10));
      if (!o) return;
      got.push_back(o->step);
    }
  });
  for (uint64_t i = 0; i < kN; ++i) ASSERT_TRUE((*pub)->Publish(MakeObs(i)).ok()) << i;
  reader.join();
  ASSERT_EQ(got.size(), kN);
  for (uint64_t i = 0; i < kN; ++i) ASSERT_EQ(got[i], i);
  ASSERT_TRUE(WaitFor([&] { return next.load() == kN; }));
  EXPECT_TRUE(ordered.load());
}

TEST(CycloneDdsWire, LengthsThatDisagreeWithTheDimensionsNameTheField) {
  std::vector<double> data(5, 1.0);
  cosafe_ObservationBatch w{};
  w.run_id = const_cast<char*>("run");
  w.num_envs = 2;
  w.obs_dim = 3;
  w.data = {5, 5, data.data(), false};
  auto got = cyclonedds::FromWire(w);
  ASSERT_FALSE(got.ok());
  EXPECT_TRUE(absl::IsInvalidArgument(got.status()));
  EXPECT_THAT(std::string(got.status().message()), HasSubstr("ObservationBatch.data"));
  EXPECT_THAT(std::string(got.status().message()), HasSubstr("3x2"));

  std::vector<double> six(6);
  for (size_t i = 0; i < six.size(); ++i) six[i] = static_cast<double>(i);
  w.data = {6, 6, six.data(), false};
  got = cyclonedds::FromWire(w);
  ASSERT_TRUE(got.ok()) << got.status();
  // Column-major: column 1 (instance 1) holds data[3..5].
  EXPECT_EQ(got->obs(0, 1), 3.0);
  EXPECT_EQ(got->obs(2, 0), 2.0);
}

TEST(CycloneDdsWire, PublishSideBorrowsTheLibraryMemory) {
  ObservationBatch b = MakeObs(3, 4, 2);
  cosafe_ObservationBatch w{};
  ASSERT_TRUE(cyclonedds::ToWire(b, w).ok());
  EXPECT_EQ(w.data._buffer, b.obs.data());
  EXPECT_EQ(w.data._length, 8u);
  EXPECT_FALSE(w.data._release);
  EXPECT_EQ(w.num_envs, 4u);
  EXPECT_EQ(w.obs_dim, 2u);
  EXPECT_EQ(w.run_id, b.run_id.c_str());
}

TEST(CycloneDdsBackend, DestroyingASubscriberReleasesItsBlockedPublisher) {
  auto bus = MakeBus(225);
  ASSERT_NE(bus, nullptr);
  RunBounded(absl::Seconds(10), [&] {
    const QosProfile qos = ReliableQueue(2, absl::Seconds(30));
    auto sub = bus->CreateSubscriber<ObservationBatch>("release", qos);  // never reads
    auto pub = bus->CreatePublisher<ObservationBatch>("release", qos);
    ASSERT_TRUE(sub.ok() && pub.ok());
    ASSERT_TRUE((*pub)->Publish(MakeObs(0)).ok());
    ASSERT_TRUE((*pub)->Publish(MakeObs(1)).ok());
    absl::Status blocked = absl::UnknownError("not run");
    absl::Duration waited;
    std::thread t([&] {
      const absl::Time t0 = absl::Now();
      blocked = (*pub)->Publish(MakeObs(2));
      waited = absl::Now() - t0;
    });
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    sub->reset();
    t.join();
    EXPECT_TRUE(blocked.ok()) << blocked;
    EXPECT_GE(waited, absl::Milliseconds(80));
    EXPECT_LT(waited, absl::Seconds(5));
    EXPECT_EQ((*pub)->matched_subscribers(), 0);
  });
}

TEST(CycloneDdsBackend, CallbackMayDestroyItsOwnSubscriber) {
  auto bus = MakeBus(226);
  ASSERT_NE(bus, nullptr);
  RunBounded(absl::Seconds(10), [&] {
    std::unique_ptr<Subscriber<ObservationBatch>> sub;
    std::mutex mu;
    std::atomic<int> calls{0};
    auto created = bus->CreateCallbackSubscriber<ObservationBatch>(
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
    auto pub = bus->CreatePublisher<ObservationBatch>("selfdestroy", "batch");
    ASSERT_TRUE(pub.ok());
    ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }));
    ASSERT_TRUE((*pub)->Publish(MakeObs(0)).ok());
    ASSERT_TRUE(WaitFor([&] { return calls.load() == 1; }));
    ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 0; }));
    EXPECT_TRUE((*pub)->Publish(MakeObs(1)).ok());
    EXPECT_EQ(calls.load(), 1);
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(20));  // the detached thread exits
}

// Measured figures (printed; the bounds only catch a broken path).
TEST(CycloneDdsBackend, PingPongLatencyBetweenTwoBuses) {
  auto a = MakeBus(222, "", "ping");
  auto b = MakeBus(222, "", "pong");
  ASSERT_TRUE(a && b);
  auto ping_pub = a->CreatePublisher<ObservationBatch>("lat_ping", "command");
  auto ping_sub = b->CreateSubscriber<ObservationBatch>("lat_ping", "command");
  auto pong_pub = b->CreatePublisher<ObservationBatch>("lat_pong", "command");
  auto pong_sub = a->CreateSubscriber<ObservationBatch>("lat_pong", "command");
  ASSERT_TRUE(ping_pub.ok() && ping_sub.ok() && pong_pub.ok() && pong_sub.ok());
  ASSERT_TRUE(WaitFor([&] {
    return (*ping_pub)->matched_subscribers() == 1 && (*pong_pub)->matched_subscribers() == 1;
  }));
  std::atomic<bool> done{false};
  std::thread echo([&] {
    while (!done.load()) {
      auto s = (*ping_sub)->Take(absl::Milliseconds(20));
      if (s) (void)(*pong_pub)->Publish(*s);
    }
  });
  constexpr int kRounds = 2000;
  std::vector<double> us;
  us.reserve(kRounds);
  ObservationBatch b4 = MakeObs(0, 4, 3);
  for (int i = 0; i < kRounds; ++i) {
    b4.step = static_cast<uint64_t>(i);
    const absl::Time t0 = absl::Now();
    ASSERT_TRUE((*ping_pub)->Publish(b4).ok());
    auto back = (*pong_sub)->Take(absl::Seconds(5));
    ASSERT_TRUE(back.has_value());
    ASSERT_EQ(back->step, b4.step);
    us.push_back(absl::ToDoubleMicroseconds(absl::Now() - t0));
  }
  done = true;
  echo.join();
  std::sort(us.begin(), us.end());
  const double median = us[us.size() / 2];
  const double p99 = us[us.size() * 99 / 100];
  std::printf(
      "cyclonedds in-process ping-pong (4x3 ObservationBatch, reliable): median %.1f us, "
      "p99 %.1f us over %d rounds\n",
      median, p99, kRounds);
  RecordProperty("median_us", std::to_string(median));
  RecordProperty("p99_us", std::to_string(p99));
  EXPECT_LT(median, 5000.0);
}

TEST(CycloneDdsBackend, SmallBatchThroughput) {
  auto a = MakeBus(223, "", "producer");
  auto b = MakeBus(223, "", "consumer");
  ASSERT_TRUE(a && b);
  const QosProfile qos = ReliableQueue(64, absl::Seconds(10));
  auto pub = a->CreatePublisher<ObservationBatch>("tput", qos);
  auto sub = b->CreateSubscriber<ObservationBatch>("tput", qos);
  ASSERT_TRUE(pub.ok() && sub.ok());
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }));
  constexpr uint64_t kN = 20000;
  uint64_t received = 0;
  std::thread consumer([&] {
    while (received < kN) {
      if (!(*sub)->TakeShared(absl::Seconds(10))) return;
      ++received;
    }
  });
  ObservationBatch s = MakeObs(0, 4, 3);
  const absl::Time t0 = absl::Now();
  for (uint64_t i = 0; i < kN; ++i) {
    s.step = i;
    ASSERT_TRUE((*pub)->Publish(s).ok());
  }
  consumer.join();
  const double seconds = absl::ToDoubleSeconds(absl::Now() - t0);
  std::printf(
      "cyclonedds in-process throughput (4x3 ObservationBatch, reliable keep-all 64): "
      "%.0f samples/s\n",
      static_cast<double>(kN) / seconds);
  RecordProperty("samples_per_s", std::to_string(static_cast<double>(kN) / seconds));
  EXPECT_EQ(received, kN);
}

}  // namespace
}  // namespace cosafe::transport::testing
