// A DDS participant in a process of its own for dds_security_test.cc
// (Cyclone DDS 0.10 allows one DDS Security identity per domain and
// process, so every other participant of a scenario runs here). Compiled
// once per vendor (COSAFE_SECURITY_BACKEND). Runs only inside the test's
// network namespace (it is started by the test, which runs in netns-run).
//
//   peer MODE DOMAIN DIR ROLE SOURCE COUNT SECONDS [RUN_ID DEVICE_ID]
//
//   MODE  pub-limb | pub-policy: wait up to SECONDS for a matched
//           subscriber, then publish COUNT samples (LimbCommand.run_id /
//           PolicyUpdate.format = SOURCE) 10 ms apart, linger 0.5 s;
//         sub-limb | sub-policy: take samples until COUNT arrived or
//           SECONDS passed.
//   DIR   "-" for an unsecured participant.
//   RUN_ID DEVICE_ID  (pub-limb) the commands' keys instead of SOURCE /
//         "limb0": commands a limb gateway with these options applies
//         (move 2, 200 ms timeout, issued now on CLOCK_MONOTONIC).
// COSAFE_PEER_DDS_PROFILE=FILE: use that DDS profile (default the built-in
// loopback one).
// Prints "created", "matched N", "published N", "received SOURCE N" (one
// line per source), "policy VERSION STEPS CHECKPOINT..." for each policy
// update, and "error MESSAGE" (exit 2) when a step fails.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "libs/transport/bus.h"

#if defined(COSAFE_SECURITY_FASTDDS)
#include "libs/transport/fastdds/fastdds_bus.h"
#else
#include "libs/transport/cyclonedds/cyclonedds_bus.h"
#endif

using namespace cosafe::transport;  // NOLINT: a test helper's main

namespace {

int Fail(const absl::Status& s) {
  std::printf("error %s\n", s.ToString().c_str());
  std::fflush(stdout);
  return 2;
}

template <typename T>
int Publish(Bus& bus, absl::string_view topic, absl::string_view qos, int count,
            absl::Duration wait, const std::function<T(int)>& make) {
  auto pub = bus.CreatePublisher<T>(topic, qos);
  if (!pub.ok()) return Fail(pub.status());
  std::printf("created\n");
  std::fflush(stdout);
  const absl::Time deadline = absl::Now() + wait;
  while ((*pub)->matched_subscribers() == 0 && absl::Now() < deadline) {
    absl::SleepFor(absl::Milliseconds(10));
  }
  std::printf("matched %d\n", (*pub)->matched_subscribers());
  int published = 0;
  for (int i = 1; i <= count; ++i) {
    if ((*pub)->Publish(make(i)).ok()) ++published;
    absl::SleepFor(absl::Milliseconds(10));
  }
  absl::SleepFor(absl::Milliseconds(500));
  std::printf("published %d\n", published);
  std::fflush(stdout);
  return 0;
}

template <typename T>
int Subscribe(Bus& bus, absl::string_view topic, absl::string_view qos, int count,
              absl::Duration wait, const std::function<std::string(const T&)>& source_of,
              const std::function<void(const T&)>& print) {
  auto sub = bus.CreateSubscriber<T>(topic, qos);
  if (!sub.ok()) return Fail(sub.status());
  std::printf("created\n");
  std::fflush(stdout);
  std::map<std::string, int> by_source;
  int total = 0;
  const absl::Time deadline = absl::Now() + wait;
  while (total < count && absl::Now() < deadline) {
    std::optional<T> got = (*sub)->Take(absl::Milliseconds(50));
    if (!got.has_value()) continue;
    ++total;
    ++by_source[source_of(*got)];
    print(*got);
  }
  for (const auto& [source, n] : by_source) std::printf("received %s %d\n", source.c_str(), n);
  std::printf("stats %llu\n", static_cast<unsigned long long>((*sub)->stats().received));
  std::fflush(stdout);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 8 && argc != 10) {
    std::fprintf(stderr, "usage: %s MODE DOMAIN DIR ROLE SOURCE COUNT SECONDS [RUN_ID DEVICE_ID]\n",
                 argv[0]);
    return 64;
  }
  const bool for_gateway = argc == 10;
  const std::string run_id = for_gateway ? argv[8] : "";
  const std::string device_id = for_gateway ? argv[9] : "limb0";
  const std::string mode = argv[1];
  BusOptions o;
  o.domain_id = std::atoi(argv[2]);
  o.participant_name = absl::StrCat("peer-", argv[4]);
  // A DDS profile file instead of the built-in loopback one (the partition
  // test's veth profiles).
  if (const char* profile = std::getenv("COSAFE_PEER_DDS_PROFILE"); profile != nullptr) {
    o.profile_path = profile;
  }
  if (std::string(argv[3]) != "-") {
    o.security_dir = argv[3];
    o.security_role = argv[4];
  }
  const std::string source = argv[5];
  const int count = std::atoi(argv[6]);
  const absl::Duration wait = absl::Seconds(std::atof(argv[7]));
#if defined(COSAFE_SECURITY_FASTDDS)
  absl::Status registered = RegisterFastDdsBackend();
#else
  absl::Status registered = RegisterCycloneDdsBackend();
#endif
  if (!registered.ok()) return Fail(registered);
  absl::StatusOr<std::unique_ptr<Bus>> bus = CreateBus(COSAFE_SECURITY_BACKEND, o);
  if (!bus.ok()) return Fail(bus.status());

  if (mode == "pub-limb") {
    return Publish<LimbCommand>(**bus, kLimbCommandTopic, "command", count, wait, [&](int i) {
      LimbCommand c;
      c.run_id = for_gateway ? run_id : source;
      c.device_id = device_id;
      c.sequence_number = static_cast<uint64_t>(i);
      c.discrete_action = 2;
      c.timeout_ms = for_gateway ? 200 : 100;
      if (for_gateway) {
        c.issued_timestamp_ns = std::chrono::duration_cast<std::chrono::nanoseconds>(
                                    std::chrono::steady_clock::now().time_since_epoch())
                                    .count();
      }
      return c;
    });
  }
  if (mode == "pub-policy") {
    return Publish<PolicyUpdate>(**bus, kPolicyUpdateTopic, "policy", count, wait, [&](int i) {
      PolicyUpdate p;
      p.run_id = "run-sec";
      p.policy = "task";
      p.version = static_cast<uint64_t>(i);
      p.trained_steps = 1000 * p.version;
      p.format = source;
      p.checkpoint = {1, 2, 3, static_cast<uint8_t>(i)};
      return p;
    });
  }
  if (mode == "sub-limb") {
    return Subscribe<LimbCommand>(
        **bus, kLimbCommandTopic, "command", count, wait,
        [](const LimbCommand& c) { return c.run_id; }, [](const LimbCommand&) {});
  }
  if (mode == "sub-policy") {
    return Subscribe<PolicyUpdate>(
        **bus, kPolicyUpdateTopic, "policy", count, wait,
        [](const PolicyUpdate& p) { return p.format; },
        [](const PolicyUpdate& p) {
          std::string bytes;
          for (uint8_t b : p.checkpoint) absl::StrAppend(&bytes, " ", static_cast<int>(b));
          std::printf("policy %llu %llu%s\n", static_cast<unsigned long long>(p.version),
                      static_cast<unsigned long long>(p.trained_steps), bytes.c_str());
        });
  }
  std::fprintf(stderr, "unknown MODE '%s'\n", mode.c_str());
  return 64;
}
