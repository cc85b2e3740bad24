// DDS Security on one DDS backend (COSAFE_SECURITY_BACKEND: "fastdds" or
// "cyclonedds"; this file is compiled once per vendor): credentials made by
// deploy/security/make-dds-security.sh at test time, then
// - two credentialed participants (learner -> policy-server) exchange a
//   PolicyUpdate;
// - a participant without credentials, and one whose certificate comes from
//   another CA, is matched by no secured participant and neither receives
//   nor delivers anything (a working secured pair on the same topic shows
//   that the wait was long enough);
// - permissions: only safety-filter may publish cosafe_limb_command, only
//   learner cosafe_policy_update (other roles are refused at CreatePublisher
//   with PermissionDenied); a learner that signs itself a limb-command grant
//   with a permissions CA of its own is not matched by the limb gateway;
// - the limb-gateway role's cosafe_limb_command subscriber (what the gateway
//   applies) receives the safety filter's commands and nothing from an
//   unauthenticated or foreign publisher;
// - a missing, empty or unreadable credential is an error naming the file,
//   and credentials a plugin refuses stop the bus from starting (never an
//   unsecured fallback); the loopback profile file still applies.
// Cyclone DDS 0.10 allows one security identity per domain and process, so
// the test process holds one participant per domain id and the others run
// in dds_security_peer processes (the same layout for both vendors).
// Every participant lives inside ../shared/tools/netns-run.
#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "gtest/gtest.h"
#include "libs/transport/bus.h"
#include "libs/transport/dds_security.h"
#include "tests/libs/transport/security/dds_security_test_support.h"

#if defined(COSAFE_SECURITY_FASTDDS)
#include "libs/transport/fastdds/fastdds_bus.h"
#else
#include "libs/transport/cyclonedds/cyclonedds_bus.h"
#endif

namespace cosafe::transport::testing {
namespace {

constexpr char kBackend[] = COSAFE_SECURITY_BACKEND;
// Longer than a secured pair takes to match (measured 0.2-2.4 s, the
// handshake's resend period dominates), so "nothing in this time" means
// refused, not slow; the intruders publish only after it, and a secured
// pair on the same topic matches within it (the positive control).
constexpr absl::Duration kRefusalWait = absl::Seconds(5);
constexpr absl::Duration kMatchTimeout = absl::Seconds(20);

const bool kRegistered = [] {
#if defined(COSAFE_SECURITY_FASTDDS)
  const absl::Status s = RegisterFastDdsBackend();
#else
  const absl::Status s = RegisterCycloneDdsBackend();
#endif
  if (!s.ok()) {
    std::fprintf(stderr, "register %s: %s\n", kBackend, s.ToString().c_str());
    std::abort();
  }
  return true;
}();

BusOptions Options(int domain, const std::string& name, const std::string& dir,
                   const std::string& role) {
  BusOptions o;
  o.domain_id = domain;
  o.participant_name = name;
  o.security_dir = dir;
  o.security_role = role;
  return o;
}

BusOptions Secured(int domain, const std::string& role) {
  return Options(domain, absl::StrCat("sec-", role), Creds().main, role);
}

BusOptions Unsecured(int domain) { return Options(domain, "unsecured", "", ""); }

std::unique_ptr<Bus> MustCreate(const BusOptions& o) {
  absl::StatusOr<std::unique_ptr<Bus>> bus = CreateBus(kBackend, o);
  if (!bus.ok()) {
    ADD_FAILURE() << "CreateBus(" << o.participant_name << ", role '" << o.security_role
                  << "'): " << bus.status();
    return nullptr;
  }
  return *std::move(bus);
}

PolicyUpdate Policy(uint64_t version, const std::string& from) {
  PolicyUpdate p;
  p.run_id = "run-sec";
  p.policy = "task";
  p.version = version;
  p.trained_steps = 1000 * version;
  p.format = from;
  p.checkpoint = {1, 2, 3, static_cast<uint8_t>(version)};
  return p;
}

// ---- Script ------------------------------------------------------------------

TEST(DdsSecurityScript, MakesEveryFileAndRefusesToOverwrite) {
  const Credentials& c = Creds();
  for (const char* f : {"identity_ca.pem", "permissions_ca.pem", "governance.p7s"}) {
    EXPECT_TRUE(fs::is_regular_file(fs::path(c.main) / f)) << f;
  }
  for (const char* role : {"learner", "env-sim", "policy-server", "safety-filter",
                           "metrics-store", "limb-gateway"}) {
    BusOptions o = Secured(0, role);
    absl::StatusOr<std::optional<DdsSecurityFiles>> files = ResolveDdsSecurity(o);
    ASSERT_TRUE(files.ok()) << files.status();
    ASSERT_TRUE(files->has_value());
    EXPECT_EQ((*files)->role, role);
    const std::string text = ReadFile(fs::path(c.main) / role / "permissions.xml");
    EXPECT_TRUE(absl::StrContains(text, absl::StrCat("<subject_name>CN=", role, ",O=cosafe<")))
        << role;
    // Only safety-filter may publish limb commands, only learner policy updates.
    const std::string publish = text.substr(0, text.find("<subscribe>"));
    EXPECT_EQ(absl::StrContains(publish, "cosafe_limb_command"),
              std::string(role) == "safety-filter")
        << role;
    EXPECT_EQ(absl::StrContains(publish, "cosafe_policy_update"), std::string(role) == "learner")
        << role;
  }
  const std::string key = absl::StrCat(c.main, "/learner/key.pem");
  const auto before = fs::last_write_time(key);
  EXPECT_EQ(RunScript(absl::StrCat("'", c.main, "'")), 0) << "a complete DIR is left as it is";
  EXPECT_EQ(fs::last_write_time(key), before);
  EXPECT_EQ(RunScript(absl::StrCat("'", c.main, "' learner")), 1)
      << "another role set in an existing DIR needs --force";
  EXPECT_EQ(fs::last_write_time(key), before);
  EXPECT_EQ(DefaultSecurityRole("cosafe-safety-filter"), "safety-filter");
  EXPECT_EQ(DefaultSecurityRole("limb-gateway"), "limb-gateway");
}

// ---- Peers in processes of their own ----------------------------------------

// A callback subscriber on cosafe_limb_command (the limb gateway's command
// input) counting the commands by sender (LimbCommand.run_id).
class CommandCounter {
 public:
  absl::Status Attach(Bus& bus) {
    auto sub = bus.CreateCallbackSubscriber<LimbCommand>(
        kLimbCommandTopic, "command", [this](const LimbCommand& c) {
          std::lock_guard<std::mutex> lock(mu_);
          ++by_source_[c.run_id];
        });
    if (!sub.ok()) return sub.status();
    sub_ = *std::move(sub);
    return absl::OkStatus();
  }
  std::map<std::string, int> counts() {
    std::lock_guard<std::mutex> lock(mu_);
    return by_source_;
  }
  uint64_t received() const { return sub_->stats().received; }

 private:
  std::mutex mu_;
  std::map<std::string, int> by_source_;
  std::unique_ptr<Subscriber<LimbCommand>> sub_;
};

std::string Describe(const std::map<std::string, int>& m) {
  std::string out;
  for (const auto& [k, v] : m) absl::StrAppend(&out, k, "=", v, " ");
  return out;
}

// ---- Authentication ------------------------------------------------------------

TEST(DdsSecurity, CredentialedLearnerAndPolicyServerExchangePolicyUpdate) {
  const int domain = 61;
  const absl::Time start = absl::Now();
  auto learner = MustCreate(Secured(domain, "learner"));
  ASSERT_NE(learner, nullptr);
  auto pub = learner->CreatePublisher<PolicyUpdate>(kPolicyUpdateTopic, "policy");
  ASSERT_TRUE(pub.ok()) << pub.status();
  Peer server("sub-policy", domain, Creds().main, "policy-server", "-", 1, 30);
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }, kMatchTimeout))
      << "secured learner and policy server never matched";
  const absl::Duration matched = absl::Now() - start;
  std::printf("[%s] secured discovery (learner here, policy server in a new process): %.0f ms\n",
              kBackend, absl::ToDoubleMilliseconds(matched));
  ::testing::Test::RecordProperty("secured_match_ms",
                                  static_cast<int>(absl::ToInt64Milliseconds(matched)));
  ASSERT_TRUE((*pub)->Publish(Policy(7, "learner")).ok());
  const std::string out = server.Finish();
  EXPECT_EQ(server.exit_code(), 0) << out;
  EXPECT_TRUE(absl::StrContains(out, "policy 7 7000 1 2 3 7\n")) << out;
  EXPECT_EQ(server.Received("learner"), 1) << out;
}

// The same layout without security, for the discovery-time comparison.
TEST(DdsSecurity, UnsecuredBaselineDiscoveryTime) {
  const int domain = 62;
  const absl::Time start = absl::Now();
  auto a = MustCreate(Unsecured(domain));
  ASSERT_NE(a, nullptr);
  auto pub = a->CreatePublisher<PolicyUpdate>(kPolicyUpdateTopic, "policy");
  ASSERT_TRUE(pub.ok()) << pub.status();
  Peer b("sub-policy", domain, "", "none", "-", 1, 30);
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }, kMatchTimeout));
  const absl::Duration matched = absl::Now() - start;
  std::printf("[%s] unsecured discovery (same layout): %.0f ms\n", kBackend,
              absl::ToDoubleMilliseconds(matched));
  ::testing::Test::RecordProperty("unsecured_match_ms",
                                  static_cast<int>(absl::ToInt64Milliseconds(matched)));
  ASSERT_TRUE((*pub)->Publish(Policy(1, "plain")).ok());
  EXPECT_EQ(b.Received("plain"), 1) << b.Finish();
}

// The limb gateway's command subscriber (limb-gateway role) and three
// publishers of cosafe_limb_command: the safety filter (credentialed), a
// participant without credentials and one with a foreign CA's
// safety-filter certificate. Only the safety filter's commands arrive.
TEST(DdsSecurity, LimbGatewayReceivesOnlyTheCredentialedSafetyFilter) {
  const int domain = 63;
  auto gateway = MustCreate(Secured(domain, "limb-gateway"));
  ASSERT_NE(gateway, nullptr);
  CommandCounter counter;
  ASSERT_TRUE(counter.Attach(*gateway).ok());
  Peer filter("pub-limb", domain, Creds().main, "safety-filter", "safety-filter", 20, 30);
  Peer anon("pub-limb", domain, "", "none", "unsecured", 20, absl::ToDoubleSeconds(kRefusalWait));
  Peer rogue("pub-limb", domain, Creds().foreign, "safety-filter", "foreign", 20,
             absl::ToDoubleSeconds(kRefusalWait));
  filter.Finish();
  anon.Finish();
  rogue.Finish();
  absl::SleepFor(absl::Milliseconds(300));
  EXPECT_EQ(filter.Matched(), 1) << filter.Finish();
  EXPECT_TRUE(anon.Created()) << anon.Finish();
  EXPECT_EQ(anon.Matched(), 0) << "unauthenticated publisher matched the gateway";
  EXPECT_TRUE(rogue.Created()) << "the foreign CA's own permissions allow it: " << rogue.Finish();
  EXPECT_EQ(rogue.Matched(), 0) << "foreign-CA publisher matched the gateway";
  EXPECT_EQ(anon.Value("published"), 20) << anon.Finish();
  EXPECT_EQ(rogue.Value("published"), 20) << rogue.Finish();
  const std::map<std::string, int> counts = counter.counts();
  EXPECT_EQ(counts, (std::map<std::string, int>{{"safety-filter", 20}})) << Describe(counts);
  EXPECT_EQ(counter.received(), 20u);
}

// A secured publisher (the learner) and a subscriber without credentials:
// nothing is matched or delivered the other way round either.
TEST(DdsSecurity, UnsecuredSubscriberGetsNothingFromSecuredPublisher) {
  const int domain = 64;
  auto learner = MustCreate(Secured(domain, "learner"));
  ASSERT_NE(learner, nullptr);
  auto pub = learner->CreatePublisher<PolicyUpdate>(kPolicyUpdateTopic, "policy");
  ASSERT_TRUE(pub.ok()) << pub.status();
  Peer server("sub-policy", domain, Creds().main, "policy-server", "-", 1, 30);
  Peer spy("sub-policy", domain, "", "none", "-", 1, 2 * absl::ToDoubleSeconds(kRefusalWait));
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() >= 1; }, kMatchTimeout));
  absl::SleepFor(kRefusalWait);
  EXPECT_EQ((*pub)->matched_subscribers(), 1) << "only the credentialed policy server";
  ASSERT_TRUE((*pub)->Publish(Policy(3, "learner")).ok());
  EXPECT_EQ(server.Received("learner"), 1) << server.Finish();
  EXPECT_TRUE(spy.Created()) << spy.Finish();
  EXPECT_EQ(spy.Received("learner"), 0) << spy.Finish();
  EXPECT_EQ(spy.Value("stats"), 0) << spy.Finish();
}

// Cyclone DDS 0.10 keeps one local permission set per domain instance, so
// the backend refuses a second identity (or none) on a secured domain id in
// one process; Fast DDS keeps permissions per participant and allows it.
TEST(DdsSecurity, SecondIdentityInOneProcess) {
  const int domain = 71;
  auto learner = MustCreate(Secured(domain, "learner"));
  ASSERT_NE(learner, nullptr);
  absl::StatusOr<std::unique_ptr<Bus>> other = CreateBus(kBackend, Secured(domain, "policy-server"));
  absl::StatusOr<std::unique_ptr<Bus>> plain = CreateBus(kBackend, Unsecured(domain));
  if (std::string(kBackend) == "cyclonedds") {
    ASSERT_FALSE(other.ok());
    EXPECT_EQ(other.status().code(), absl::StatusCode::kFailedPrecondition);
    EXPECT_TRUE(absl::StrContains(other.status().message(), "one local permission set"))
        << other.status();
    ASSERT_FALSE(plain.ok());
    EXPECT_EQ(plain.status().code(), absl::StatusCode::kFailedPrecondition) << plain.status();
    // The same identity again joins the domain.
    EXPECT_NE(MustCreate(Secured(domain, "learner")), nullptr);
  } else {
    ASSERT_TRUE(other.ok()) << other.status();
    ASSERT_TRUE(plain.ok()) << plain.status();
    auto pub = learner->CreatePublisher<PolicyUpdate>(kPolicyUpdateTopic, "policy");
    auto sub = (*other)->CreateSubscriber<PolicyUpdate>(kPolicyUpdateTopic, "policy");
    auto spy = (*plain)->CreateSubscriber<PolicyUpdate>(kPolicyUpdateTopic, "policy");
    ASSERT_TRUE(pub.ok() && sub.ok() && spy.ok());
    ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }, kMatchTimeout));
    ASSERT_TRUE((*pub)->Publish(Policy(5, "learner")).ok());
    std::optional<PolicyUpdate> got = (*sub)->Take(absl::Seconds(10));
    ASSERT_TRUE(got.has_value());
    EXPECT_EQ(got->version, 5u);
    EXPECT_FALSE((*spy)->Take(absl::Seconds(1)).has_value());
    EXPECT_EQ((*pub)->matched_subscribers(), 1);
  }
}

// ---- Access control -------------------------------------------------------------

TEST(DdsSecurity, OnlySafetyFilterMayPublishLimbCommands) {
  const int domain = 65;
  for (const char* role : {"learner", "env-sim", "policy-server", "metrics-store",
                           "limb-gateway"}) {
    auto bus = MustCreate(Secured(domain, role));
    ASSERT_NE(bus, nullptr);
    auto pub = bus->CreatePublisher<LimbCommand>(kLimbCommandTopic, "command");
    ASSERT_FALSE(pub.ok()) << role << " may publish cosafe_limb_command";
    EXPECT_EQ(pub.status().code(), absl::StatusCode::kPermissionDenied) << pub.status();
    EXPECT_TRUE(absl::StrContains(pub.status().message(), role)) << pub.status();
    EXPECT_TRUE(absl::StrContains(pub.status().message(), "cosafe_limb_command") ||
                absl::StrContains(pub.status().message(), "topic"))
        << pub.status();
    // Subscribing stays allowed.
    auto sub = bus->CreateSubscriber<LimbCommand>(kLimbCommandTopic, "command");
    EXPECT_TRUE(sub.ok()) << role << ": " << sub.status();
  }
  auto filter = MustCreate(Secured(domain, "safety-filter"));
  ASSERT_NE(filter, nullptr);
  EXPECT_TRUE(filter->CreatePublisher<LimbCommand>(kLimbCommandTopic, "command").ok());
}

TEST(DdsSecurity, OnlyLearnerMayPublishPolicyUpdates) {
  const int domain = 66;
  for (const char* role : {"safety-filter", "env-sim", "policy-server", "metrics-store",
                           "limb-gateway"}) {
    auto bus = MustCreate(Secured(domain, role));
    ASSERT_NE(bus, nullptr);
    auto pub = bus->CreatePublisher<PolicyUpdate>(kPolicyUpdateTopic, "policy");
    ASSERT_FALSE(pub.ok()) << role << " may publish cosafe_policy_update";
    EXPECT_EQ(pub.status().code(), absl::StatusCode::kPermissionDenied) << pub.status();
  }
  auto learner = MustCreate(Secured(domain, "learner"));
  ASSERT_NE(learner, nullptr);
  EXPECT_TRUE(learner->CreatePublisher<PolicyUpdate>(kPolicyUpdateTopic, "policy").ok());
}

// Each service publishes its own topics (DESIGN.md data flow); one role at a
// time (Cyclone: one identity per domain and process).
TEST(DdsSecurity, EveryRolePublishesItsOwnTopics) {
  const int domain = 67;
  {
    auto env = MustCreate(Secured(domain, "env-sim"));
    ASSERT_NE(env, nullptr);
    EXPECT_OK(env->CreatePublisher<ObservationBatch>(kObservationTopic, "batch"));
    EXPECT_OK(env->CreatePublisher<TransitionBatch>(kTransitionTopic, "batch"));
    EXPECT_FALSE(env->CreatePublisher<ActionBatch>(kActionTopic, "command").ok())
        << "env-sim must not publish actions";
  }
  {
    auto server = MustCreate(Secured(domain, "policy-server"));
    ASSERT_NE(server, nullptr);
    EXPECT_OK(server->CreatePublisher<NominalActionBatch>(kNominalActionTopic, "command"));
    EXPECT_FALSE(server->CreatePublisher<ActionBatch>(kActionTopic, "command").ok());
  }
  {
    auto filter = MustCreate(Secured(domain, "safety-filter"));
    ASSERT_NE(filter, nullptr);
    EXPECT_OK(filter->CreatePublisher<ActionBatch>(kActionTopic, "command"));
    EXPECT_OK(filter->CreatePublisher<LimbCommand>(kLimbCommandTopic, "command"));
    EXPECT_FALSE(filter->CreatePublisher<LimbState>(kLimbStateTopic, "state").ok());
  }
  {
    auto gateway = MustCreate(Secured(domain, "limb-gateway"));
    ASSERT_NE(gateway, nullptr);
    EXPECT_OK(gateway->CreatePublisher<LimbState>(kLimbStateTopic, "state"));
  }
  {
    auto store = MustCreate(Secured(domain, "metrics-store"));
    ASSERT_NE(store, nullptr);
    EXPECT_FALSE(store->CreatePublisher<LimbState>(kLimbStateTopic, "state").ok());
    EXPECT_OK(store->CreateSubscriber<TransitionBatch>(kTransitionTopic, "batch"));
  }
}

// The learner gives itself a limb-command grant and signs it with a
// permissions CA of its own (its identity is genuine): locally the writer is
// created, but the gateway rejects the permissions and never matches it.
TEST(DdsSecurity, SelfSignedGrantIsRejectedByTheGateway) {
  const int domain = 68;
  const Credentials& c = Creds();
  const fs::path forged = fs::path(c.root) / "forged";
  fs::create_directories(forged / "learner");
  for (const char* f : {"identity_ca.pem", "learner/cert.pem", "learner/key.pem"}) {
    fs::copy_file(fs::path(c.main) / f, forged / f, fs::copy_options::overwrite_existing);
  }
  // The foreign permissions CA and its governance; the grant of safety-filter
  // rewritten for the learner's subject and re-signed by that CA.
  fs::copy_file(fs::path(c.foreign) / "permissions_ca.pem", forged / "permissions_ca.pem",
                fs::copy_options::overwrite_existing);
  fs::copy_file(fs::path(c.foreign) / "governance.p7s", forged / "governance.p7s",
                fs::copy_options::overwrite_existing);
  std::string xml = ReadFile(fs::path(c.foreign) / "safety-filter" / "permissions.xml");
  const std::string from = "CN=safety-filter,O=cosafe";
  ASSERT_NE(xml.find(from), std::string::npos);
  xml.replace(xml.find(from), from.size(), "CN=learner,O=cosafe");
  std::ofstream(forged / "learner" / "permissions.xml") << xml;
  const std::string sign = absl::StrCat(
      "openssl smime -sign -text -in '", (forged / "learner" / "permissions.xml").string(),
      "' -out '", (forged / "learner" / "permissions.p7s").string(), "' -signer '", c.foreign,
      "/permissions_ca.pem' -inkey '", c.foreign, "/permissions_ca.key' 2>/dev/null");
  ASSERT_EQ(std::system(sign.c_str()), 0);

  auto gateway = MustCreate(Secured(domain, "limb-gateway"));
  ASSERT_NE(gateway, nullptr);
  CommandCounter counter;
  ASSERT_TRUE(counter.Attach(*gateway).ok());
  Peer filter("pub-limb", domain, Creds().main, "safety-filter", "safety-filter", 5, 30);
  Peer forger("pub-limb", domain, forged.string(), "learner", "forged", 10,
              absl::ToDoubleSeconds(kRefusalWait));
  filter.Finish();
  forger.Finish();
  absl::SleepFor(absl::Milliseconds(300));
  EXPECT_EQ(filter.Matched(), 1) << filter.Finish();
  EXPECT_TRUE(forger.Created()) << "its own (forged) permissions allow it locally: "
                                << forger.Finish();
  EXPECT_EQ(forger.Matched(), 0) << forger.Finish();
  const std::map<std::string, int> counts = counter.counts();
  EXPECT_EQ(counts, (std::map<std::string, int>{{"safety-filter", 5}})) << Describe(counts);
}

// The loopback-only profile still applies with security on: a deployment
// profile file loads, a missing one refuses the bus naming it.
TEST(DdsSecurity, ProfileFileStillAppliesWithSecurity) {
  const int domain = 72;
  BusOptions o = Secured(domain, "learner");
  o.profile_path = absl::StrCat(COSAFE_SOURCE_DIR, "/deploy/dds/", kBackend, "_loopback.xml");
  {
    absl::StatusOr<std::unique_ptr<Bus>> bus = CreateBus(kBackend, o);
    ASSERT_TRUE(bus.ok()) << bus.status();
    EXPECT_OK((*bus)->CreatePublisher<PolicyUpdate>(kPolicyUpdateTopic, "policy"));
    EXPECT_FALSE((*bus)->CreatePublisher<LimbCommand>(kLimbCommandTopic, "command").ok());
  }
  o.profile_path = absl::StrCat(Creds().root, "/no-such-profile.xml");
  absl::StatusOr<std::unique_ptr<Bus>> bus = CreateBus(kBackend, o);
  ASSERT_FALSE(bus.ok());
  EXPECT_TRUE(absl::StrContains(bus.status().message(), o.profile_path)) << bus.status();
}

// ---- Refusals ----------------------------------------------------------------

// A copy of main's credentials with `edit` applied, as its own directory.
std::string EditedCopy(const std::string& name, const std::function<void(const fs::path&)>& edit) {
  const fs::path dir = fs::path(Creds().root) / name;
  fs::remove_all(dir);
  fs::copy(Creds().main, dir, fs::copy_options::recursive);
  edit(dir);
  return dir.string();
}

TEST(DdsSecurity, MissingFileIsAnErrorNamingIt) {
  const std::string dir =
      EditedCopy("nokey", [](const fs::path& d) { fs::remove(d / "safety-filter" / "key.pem"); });
  absl::StatusOr<std::unique_ptr<Bus>> bus =
      CreateBus(kBackend, Options(69, "nokey", dir, "safety-filter"));
  ASSERT_FALSE(bus.ok());
  EXPECT_EQ(bus.status().code(), absl::StatusCode::kNotFound) << bus.status();
  EXPECT_TRUE(absl::StrContains(bus.status().message(), dir + "/safety-filter/key.pem"))
      << bus.status();

  for (const char* f : {"identity_ca.pem", "permissions_ca.pem", "governance.p7s"}) {
    const std::string d =
        EditedCopy(absl::StrCat("no-", f), [&](const fs::path& p) { fs::remove(p / f); });
    bus = CreateBus(kBackend, Options(69, "missing", d, "learner"));
    ASSERT_FALSE(bus.ok()) << f;
    EXPECT_TRUE(absl::StrContains(bus.status().message(), absl::StrCat(d, "/", f)))
        << bus.status();
  }
}

TEST(DdsSecurity, UnknownRoleOrDirectoryIsRefused) {
  absl::StatusOr<std::unique_ptr<Bus>> bus =
      CreateBus(kBackend, Options(69, "x", Creds().main, "janitor"));
  ASSERT_FALSE(bus.ok());
  EXPECT_EQ(bus.status().code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(absl::StrContains(bus.status().message(), "janitor")) << bus.status();

  bus = CreateBus(kBackend, Options(69, "x", Creds().main, ""));
  ASSERT_FALSE(bus.ok());
  EXPECT_EQ(bus.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(absl::StrContains(bus.status().message(), "security_role")) << bus.status();

  bus = CreateBus(kBackend, Options(69, "x", Creds().main, "../learner"));
  ASSERT_FALSE(bus.ok());
  EXPECT_EQ(bus.status().code(), absl::StatusCode::kInvalidArgument);

  const std::string nowhere = absl::StrCat(Creds().root, "/does-not-exist");
  bus = CreateBus(kBackend, Options(69, "x", nowhere, "learner"));
  ASSERT_FALSE(bus.ok());
  EXPECT_TRUE(absl::StrContains(bus.status().message(), nowhere)) << bus.status();
}

TEST(DdsSecurity, EmptyUnreadableOrUnsignedFileIsAnErrorNamingIt) {
  std::string dir = EditedCopy("empty", [](const fs::path& d) {
    std::ofstream(d / "learner" / "cert.pem", std::ios::trunc);
  });
  absl::StatusOr<std::unique_ptr<Bus>> bus =
      CreateBus(kBackend, Options(69, "x", dir, "learner"));
  ASSERT_FALSE(bus.ok());
  EXPECT_TRUE(absl::StrContains(bus.status().message(), dir + "/learner/cert.pem"))
      << bus.status();

  dir = EditedCopy("unsigned", [](const fs::path& d) {
    fs::copy_file(d / "learner" / "permissions.xml", d / "learner" / "permissions.p7s",
                  fs::copy_options::overwrite_existing);
  });
  bus = CreateBus(kBackend, Options(69, "x", dir, "learner"));
  ASSERT_FALSE(bus.ok());
  EXPECT_EQ(bus.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(absl::StrContains(bus.status().message(), dir + "/learner/permissions.p7s"))
      << bus.status();

  if (geteuid() != 0) {  // root reads any file
    dir = EditedCopy("unreadable", [](const fs::path& d) {
      chmod((d / "learner" / "key.pem").c_str(), 0);
    });
    bus = CreateBus(kBackend, Options(69, "x", dir, "learner"));
    ASSERT_FALSE(bus.ok());
    EXPECT_EQ(bus.status().code(), absl::StatusCode::kPermissionDenied);
    EXPECT_TRUE(absl::StrContains(bus.status().message(), dir + "/learner/key.pem"));
  }
}

// Files that pass the shallow checks but that the plugins refuse: the bus
// does not start (no silent fallback to an unsecured participant).
TEST(DdsSecurity, CredentialsThePluginsRefuseStopTheBus) {
  // A certificate of the foreign identity CA against the main identity CA.
  std::string dir = EditedCopy("wrong-chain", [](const fs::path& d) {
    fs::copy_file(fs::path(Creds().foreign) / "learner" / "cert.pem", d / "learner" / "cert.pem",
                  fs::copy_options::overwrite_existing);
    fs::copy_file(fs::path(Creds().foreign) / "learner" / "key.pem", d / "learner" / "key.pem",
                  fs::copy_options::overwrite_existing);
  });
  absl::StatusOr<std::unique_ptr<Bus>> bus =
      CreateBus(kBackend, Options(70, "wrong-chain", dir, "learner"));
  EXPECT_FALSE(bus.ok()) << "a certificate the identity CA did not sign was accepted";
  if (!bus.ok()) {
    EXPECT_TRUE(absl::StrContains(bus.status().message(), "learner")) << bus.status();
  }

  // Permissions signed by the foreign permissions CA.
  dir = EditedCopy("wrong-signer", [](const fs::path& d) {
    fs::copy_file(fs::path(Creds().foreign) / "learner" / "permissions.p7s",
                  d / "learner" / "permissions.p7s", fs::copy_options::overwrite_existing);
  });
  bus = CreateBus(kBackend, Options(70, "wrong-signer", dir, "learner"));
  EXPECT_FALSE(bus.ok()) << "permissions the permissions CA did not sign were accepted";

  // The learner's certificate with the policy server's permissions (another subject).
  dir = EditedCopy("wrong-subject", [](const fs::path& d) {
    fs::copy_file(d / "policy-server" / "permissions.p7s", d / "learner" / "permissions.p7s",
                  fs::copy_options::overwrite_existing);
  });
  bus = CreateBus(kBackend, Options(70, "wrong-subject", dir, "learner"));
  EXPECT_FALSE(bus.ok()) << "permissions of another subject were accepted";

  // A domain outside the governance and the grants (0-230): Cyclone refuses
  // the participant; Fast DDS 2.9 creates it, but it may create no endpoint
  // (no topic rule, no grant) and authorizes no remote participant.
  bus = CreateBus(kBackend, Secured(231, "learner"));
  if (bus.ok()) {
    auto pub = (*bus)->CreatePublisher<PolicyUpdate>(kPolicyUpdateTopic, "policy");
    EXPECT_FALSE(pub.ok()) << "a participant on domain 231 (not granted) created a writer";
    auto sub = (*bus)->CreateSubscriber<PolicyUpdate>(kPolicyUpdateTopic, "policy");
    EXPECT_FALSE(sub.ok()) << "a participant on domain 231 (not granted) created a reader";
  }
}

}  // namespace
}  // namespace cosafe::transport::testing
