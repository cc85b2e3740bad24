#include "bench/loop/loop_bench.h"

#include <fcntl.h>
#include <net/if.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <sstream>
#include <thread>
#include <utility>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "libs/core/status.h"
#include "libs/transport/bus.h"
#include "libs/transport/cyclonedds/cyclonedds_bus.h"
#include "libs/transport/cyclonedds/cyclonedds_domain.h"
#include "libs/transport/fastdds/fastdds_bus.h"
#include "libs/transport/messages.h"
#include "services/common/spec_flags.h"

extern char** environ;

namespace cosafe::bench {
namespace {

using Clock = std::chrono::steady_clock;

// A child process whose stdout and stderr go to `log`.
struct Child {
  std::string name;
  std::string log;
  pid_t pid = -1;
  int exit = 0;
  bool reaped = false;
};

int ExitOf(int status) {
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return -WTERMSIG(status);
  return -1;
}

// fork + execve; only async-signal-safe calls between them (the bus has threads).
absl::Status Spawn(const std::vector<std::string>& argv, const std::vector<std::string>& extra_env,
                   Child* child) {
  std::vector<char*> args;
  for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  std::vector<std::string> env_strings(extra_env);
  for (char** e = environ; *e != nullptr; ++e) {
    const absl::string_view entry(*e);
    const bool overridden =
        std::any_of(extra_env.begin(), extra_env.end(), [&](const std::string& x) {
          return entry.substr(0, entry.find('=') + 1) ==
                 absl::string_view(x).substr(0, x.find('=') + 1);
        });
    if (!overridden) env_strings.emplace_back(entry);
  }
  std::vector<char*> envp;
  for (const std::string& e : env_strings) envp.push_back(const_cast<char*>(e.c_str()));
  envp.push_back(nullptr);
  const pid_t parent = getpid();
  const pid_t pid = fork();
  if (pid < 0) return absl::InternalError(absl::StrCat("fork for ", child->name, " failed"));
  if (pid == 0) {
    prctl(PR_SET_PDEATHSIG, SIGTERM);  // never outlive the bench
    if (getppid() != parent) _exit(126);
    const int fd = open(child->log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd >= 0) {
      dup2(fd, STDOUT_FILENO);
      dup2(fd, STDERR_FILENO);
      close(fd);
    }
    execve(args[0], args.data(), envp.data());
    _exit(127);
  }
  child->pid = pid;
  return absl::OkStatus();
}

// True once the child has exited (reaped, exit recorded).
bool Exited(Child* c) {
  if (c->reaped) return true;
  int status = 0;
  if (waitpid(c->pid, &status, WNOHANG) != c->pid) return false;
  c->exit = ExitOf(status);
  c->reaped = true;
  return true;
}

// Waits up to `timeout` for the child to exit on its own.
bool WaitExited(Child* c, absl::Duration timeout) {
  const Clock::time_point deadline = Clock::now() + absl::ToChronoNanoseconds(timeout);
  while (!Exited(c)) {
    if (Clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return true;
}

// `sig`, a bounded wait, then SIGKILL.
void StopChild(Child* c, int sig, absl::Duration timeout) {
  if (c->pid <= 0 || Exited(c)) return;
  kill(c->pid, sig);
  if (WaitExited(c, timeout)) return;
  kill(c->pid, SIGKILL);
  int status = 0;
  waitpid(c->pid, &status, 0);
  c->exit = ExitOf(status);
  c->reaped = true;
}

std::string ReadFile(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

std::string Tail(const std::string& path, size_t max_chars = 2000) {
  std::string text = ReadFile(path);
  if (text.size() > max_chars) text = text.substr(text.size() - max_chars);
  return text;
}

// Stops the children when it goes out of scope, whatever the outcome.
class ChildGuard {
 public:
  ChildGuard(std::vector<Child*> children, absl::Duration timeout)
      : children_(std::move(children)), timeout_(timeout) {}
  ~ChildGuard() { StopAll(); }
  ChildGuard(const ChildGuard&) = delete;
  ChildGuard& operator=(const ChildGuard&) = delete;
  void StopAll() {
    for (Child* c : children_) {
      if (c->pid > 0 && !Exited(c)) kill(c->pid, SIGTERM);
    }
    for (Child* c : children_) StopChild(c, SIGTERM, timeout_);
  }

 private:
  std::vector<Child*> children_;
  absl::Duration timeout_;
};

absl::Status DeadChild(const std::vector<Child*>& children) {
  for (Child* c : children) {
    if (Exited(c)) {
      return absl::UnavailableError(absl::StrCat(c->name, " exited with ", c->exit,
                                                 " before the bench finished; its output (", c->log,
                                                 "):\n", Tail(c->log)));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<int> ObservationDim(const std::string& experiment) {
  services::SpecFlags flags;
  flags.experiment = experiment;
  COSAFE_ASSIGN_OR_RETURN(auto spec, services::LoadSpecFromFlags(flags));
  COSAFE_ASSIGN_OR_RETURN(sim::EnvFactory env,
                          services::EnvFactoryForSpec(spec, services::FirstRunSeed(spec)));
  COSAFE_ASSIGN_OR_RETURN(services::EnvSpaces spaces, services::SpacesOf(env));
  return spaces.observation.dim();
}

// The loop part: bus, children, readiness, the steps. Fills result->loop*.
absl::Status RunLoop(const LoopBenchOptions& o, LoopBenchResult* result) {
  COSAFE_ASSIGN_OR_RETURN(const int obs_dim, ObservationDim(o.experiment));
  COSAFE_RETURN_IF_ERROR(transport::RegisterFastDdsBackend());
  COSAFE_RETURN_IF_ERROR(transport::RegisterCycloneDdsBackend());
  transport::BusOptions bus_options;
  bus_options.domain_id = o.domain;
  bus_options.participant_name = "cosafe-loop-bench";
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<transport::Bus> bus,
                          transport::CreateBus(o.transport, bus_options));
  COSAFE_ASSIGN_OR_RETURN(auto obs_pub, bus->CreatePublisher<transport::ObservationBatch>(
                                            transport::kObservationTopic, "batch"));
  transport::SubscriberOptions sub_options;
  sub_options.run_id_filter = o.run_id;
  COSAFE_ASSIGN_OR_RETURN(auto action_sub, bus->CreateSubscriber<transport::ActionBatch>(
                                               transport::kActionTopic, "command", sub_options));

  const std::string domain = std::to_string(o.domain);
  Child filter{"cosafe-safety-filter", result->log_dir + "/safety_filter.log"};
  Child policy{"cosafe-policy-server", result->log_dir + "/policy_server.log"};
  ChildGuard guard({&filter, &policy}, o.stop_timeout);
  COSAFE_RETURN_IF_ERROR(
      Spawn({o.safety_filter_bin, "--run-id", o.run_id, "--transport", o.transport, "--domain",
             domain, "--experiment", o.experiment, "--mode", "none", "--log-level", "warn"},
            {}, &filter));
  COSAFE_RETURN_IF_ERROR(Spawn(
      {o.policy_server_bin, "--run-id", o.run_id, "--transport", o.transport, "--domain", domain,
       "--experiment", o.experiment, "--random-steps", "1000000000000", "--log-level", "warn"},
      {}, &policy));
  const std::vector<Child*> children = {&filter, &policy};

  auto batch = [&](uint64_t step) {
    auto b = std::make_shared<transport::ObservationBatch>();
    b->run_id = o.run_id;
    b->step = step;
    b->obs = Eigen::MatrixXd::Constant(obs_dim, o.num_envs, 0.25);
    b->episode_start.assign(static_cast<size_t>(o.num_envs), step == 0 ? 1 : 0);
    return b;
  };

  // Readiness: probe step 0 every 100 ms until its action comes back.
  const Clock::time_point ready_deadline =
      Clock::now() + absl::ToChronoNanoseconds(o.ready_timeout);
  bool ready = false;
  while (!ready) {
    COSAFE_RETURN_IF_ERROR(DeadChild(children));
    if (Clock::now() >= ready_deadline) {
      return absl::UnavailableError(
          absl::StrCat("the loop did not answer within ", absl::FormatDuration(o.ready_timeout),
                       " (observation subscribers matched: ", obs_pub->matched_subscribers(),
                       "); policy server output:\n", Tail(policy.log), "\nsafety filter output:\n",
                       Tail(filter.log)));
    }
    if (obs_pub->matched_subscribers() > 0) {
      auto probe = batch(0);
      probe->timestamp_ns = Clock::now().time_since_epoch().count();
      COSAFE_RETURN_IF_ERROR(obs_pub->Publish(probe));
    }
    const Clock::time_point probe_end = Clock::now() + std::chrono::milliseconds(100);
    while (!ready && Clock::now() < probe_end) {
      if (auto a = action_sub->TakeShared(absl::Milliseconds(20)); a != nullptr && a->step == 0) {
        ready = true;
      }
    }
  }

  std::vector<double> rtt_us;
  rtt_us.reserve(static_cast<size_t>(o.samples));
  const int total = o.warmup + o.samples;
  const Clock::time_point loop_start = Clock::now();
  for (int i = 1; i <= total; ++i) {
    const auto step = static_cast<uint64_t>(i);
    std::shared_ptr<transport::ObservationBatch> obs = batch(step);
    const Clock::time_point sent = Clock::now();
    obs->timestamp_ns = sent.time_since_epoch().count();
    COSAFE_RETURN_IF_ERROR(core::Annotate(obs_pub->Publish(std::move(obs)),
                                          absl::StrCat("publishing the observation of step ", i)));
    const Clock::time_point deadline = sent + absl::ToChronoNanoseconds(o.step_timeout);
    for (;;) {
      const Clock::time_point now = Clock::now();
      if (now >= deadline) {
        COSAFE_RETURN_IF_ERROR(DeadChild(children));
        return absl::DeadlineExceededError(absl::StrCat("step ", i, ": no ActionBatch within ",
                                                        absl::FormatDuration(o.step_timeout)));
      }
      std::shared_ptr<const transport::ActionBatch> a =
          action_sub->TakeShared(absl::FromChrono(deadline - now));
      if (a == nullptr || a->step != step) continue;  // stale step-0 answers
      const Clock::time_point got = Clock::now();
      if (a->num_envs() != o.num_envs) {
        return absl::InternalError(absl::StrCat("step ", i, ": ActionBatch has ", a->num_envs(),
                                                " envs, expected ", o.num_envs));
      }
      if (i > o.warmup) {
        rtt_us.push_back(std::chrono::duration<double, std::micro>(got - sent).count());
      }
      break;
    }
  }
  result->loop_seconds = std::chrono::duration<double>(Clock::now() - loop_start).count();
  result->round_trips_us = rtt_us;
  COSAFE_ASSIGN_OR_RETURN(result->loop, Summarize(std::move(rtt_us)));

  guard.StopAll();
  result->safety_filter_exit = filter.exit;
  result->policy_server_exit = policy.exit;
  bus->Stop();
  return absl::OkStatus();
}

absl::Status RunDdsperf(const LoopBenchOptions& o, LoopBenchResult* result) {
  const int seconds = std::clamp(static_cast<int>(std::ceil(result->loop_seconds)), 3, 60);
  result->ddsperf_seconds = seconds;
  const std::vector<std::string> env = {
      absl::StrCat("CYCLONEDDS_URI=", transport::cyclonedds::LoopbackConfigXml())};
  const std::string domain = std::to_string(o.domain);
  Child pong{"ddsperf pong", result->log_dir + "/ddsperf_pong.log"};
  Child ping{"ddsperf ping", result->log_dir + "/ddsperf_ping.log"};
  ChildGuard guard({&ping, &pong}, o.stop_timeout);
  COSAFE_RETURN_IF_ERROR(
      Spawn({o.ddsperf, "-i", domain, "-D", std::to_string(seconds + 15), "pong"}, env, &pong));
  COSAFE_RETURN_IF_ERROR(Spawn({o.ddsperf, "-i", domain, "-Qminmatch:1", "-Qinitwait:10", "-D",
                                std::to_string(seconds), "ping"},
                               env, &ping));
  if (!WaitExited(&ping, absl::Seconds(seconds + 20))) {
    return absl::DeadlineExceededError(absl::StrCat("ddsperf ping ran past ", seconds + 20, " s"));
  }
  guard.StopAll();
  const std::string out = ReadFile(ping.log);
  if (ping.exit != 0) {
    return absl::InternalError(absl::StrCat("ddsperf ping exited with ", ping.exit, ":\n", out));
  }
  COSAFE_ASSIGN_OR_RETURN(result->ddsperf, ParseDdsperfPing(out));
  return absl::OkStatus();
}

// A JSON number, or null when absent or non-finite.
std::string Num(std::optional<double> v) {
  if (!v.has_value() || !std::isfinite(*v)) return "null";
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.3f", *v);
  return buf;
}

std::string Bool(std::optional<bool> v) {
  if (!v.has_value()) return "null";
  return *v ? "true" : "false";
}

// The value after `key` in a ddsperf line ("50% 13.3us"), in microseconds.
absl::StatusOr<double> FieldUs(const std::vector<absl::string_view>& tokens,
                               absl::string_view key) {
  for (size_t i = 0; i + 1 < tokens.size(); ++i) {
    if (tokens[i] != key) continue;
    absl::string_view v = tokens[i + 1];
    double scale = 1.0;
    if (absl::ConsumeSuffix(&v, "us")) {
    } else if (absl::ConsumeSuffix(&v, "ms")) {
      scale = 1e3;
    } else if (absl::ConsumeSuffix(&v, "ns")) {
      scale = 1e-3;
    } else if (absl::ConsumeSuffix(&v, "s")) {
      scale = 1e6;
    }
    double x = 0.0;
    if (!absl::SimpleAtod(v, &x) || !std::isfinite(x) || x < 0.0) {
      return absl::InvalidArgumentError(
          absl::StrCat("ddsperf line: bad value '", tokens[i + 1], "' after '", key, "'"));
    }
    return x * scale;
  }
  return absl::InvalidArgumentError(absl::StrCat("ddsperf line: no '", key, "' field"));
}

}  // namespace

absl::Status ValidateLoopBenchOptions(const LoopBenchOptions& o) {
  if (o.transport != "fastdds" && o.transport != "cyclonedds") {
    return absl::InvalidArgumentError(absl::StrCat(
        "LoopBenchOptions.transport must be fastdds or cyclonedds, got '", o.transport, "'"));
  }
  if (o.samples < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("LoopBenchOptions.samples must be >= 1, got ", o.samples));
  }
  if (o.warmup < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("LoopBenchOptions.warmup must be >= 0, got ", o.warmup));
  }
  if (o.num_envs < 1 || o.num_envs > 1024) {
    return absl::InvalidArgumentError(
        absl::StrCat("LoopBenchOptions.num_envs must be in [1, 1024], got ", o.num_envs));
  }
  if (o.domain < 0 || o.domain > transport::cyclonedds::kMaxDomainId) {
    return absl::InvalidArgumentError(absl::StrCat("LoopBenchOptions.domain must be in [0, ",
                                                   transport::cyclonedds::kMaxDomainId, "], got ",
                                                   o.domain));
  }
  if (o.run_id.empty() || o.run_id.size() > transport::kMaxIdLength) {
    return absl::InvalidArgumentError("LoopBenchOptions.run_id must be 1..256 characters");
  }
  const std::pair<const char*, const std::string*> binaries[] = {
      {"policy_server_bin", &o.policy_server_bin}, {"safety_filter_bin", &o.safety_filter_bin}};
  for (const auto& [field, path] : binaries) {
    if (path->empty() || access(path->c_str(), X_OK) != 0) {
      return absl::InvalidArgumentError(
          absl::StrCat("LoopBenchOptions.", field, " '", *path, "' is not an executable file"));
    }
  }
  if (!o.ddsperf.empty() && access(o.ddsperf.c_str(), X_OK) != 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("LoopBenchOptions.ddsperf '", o.ddsperf, "' is not an executable file"));
  }
  if (o.experiment.empty() || access(o.experiment.c_str(), R_OK) != 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("LoopBenchOptions.experiment '", o.experiment, "' is not a readable file"));
  }
  const std::pair<const char*, absl::Duration> durations[] = {{"ready_timeout", o.ready_timeout},
                                                              {"step_timeout", o.step_timeout},
                                                              {"stop_timeout", o.stop_timeout}};
  for (const auto& [field, d] : durations) {
    if (d <= absl::ZeroDuration() || d == absl::InfiniteDuration()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "LoopBenchOptions.", field, " must be finite and > 0, got ", absl::FormatDuration(d)));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<LatencySummary> Summarize(std::vector<double> samples_us) {
  if (samples_us.empty()) return absl::InvalidArgumentError("Summarize: no samples");
  for (double x : samples_us) {
    if (!std::isfinite(x)) return absl::InvalidArgumentError("Summarize: non-finite sample");
  }
  std::sort(samples_us.begin(), samples_us.end());
  const size_t n = samples_us.size();
  auto rank = [&](double p) {
    const auto k = static_cast<size_t>(std::ceil(p * static_cast<double>(n)));
    return samples_us[std::clamp<size_t>(k, 1, n) - 1];
  };
  LatencySummary s;
  s.count = static_cast<int64_t>(n);
  s.min_us = samples_us.front();
  s.max_us = samples_us.back();
  double sum = 0.0;
  for (double x : samples_us) sum += x;
  s.mean_us = sum / static_cast<double>(n);
  s.median_us = rank(0.5);
  s.p90_us = rank(0.9);
  s.p99_us = rank(0.99);
  return s;
}

absl::StatusOr<DdsperfSummary> ParseDdsperfPing(absl::string_view output) {
  DdsperfSummary s;
  double median_sum = 0.0;
  double p99_sum = 0.0;
  for (absl::string_view line : absl::StrSplit(output, '\n')) {
    std::vector<absl::string_view> tokens = absl::StrSplit(line, ' ', absl::SkipEmpty());
    if (std::find(tokens.begin(), tokens.end(), "50%") == tokens.end() ||
        std::find(tokens.begin(), tokens.end(), "cnt") == tokens.end()) {
      continue;
    }
    COSAFE_ASSIGN_OR_RETURN(const double median, FieldUs(tokens, "50%"));
    COSAFE_ASSIGN_OR_RETURN(const double p99, FieldUs(tokens, "99%"));
    const auto cnt_it = std::find(tokens.begin(), tokens.end(), "cnt");
    int64_t cnt = 0;
    if (cnt_it + 1 == tokens.end() || !absl::SimpleAtoi(*(cnt_it + 1), &cnt) || cnt < 0) {
      return absl::InvalidArgumentError(absl::StrCat("ddsperf line: bad cnt in '", line, "'"));
    }
    if (cnt == 0) continue;
    median_sum += median * static_cast<double>(cnt);
    p99_sum += p99 * static_cast<double>(cnt);
    s.roundtrips += cnt;
    ++s.intervals;
  }
  if (s.roundtrips == 0) {
    return absl::NotFoundError("ddsperf ping printed no round-trip statistics");
  }
  s.median_us = median_sum / static_cast<double>(s.roundtrips);
  s.p99_us = p99_sum / static_cast<double>(s.roundtrips);
  return s;
}

absl::StatusOr<std::vector<std::string>> NetworkInterfaces() {
  struct if_nameindex* list = if_nameindex();
  if (list == nullptr) return absl::InternalError("if_nameindex failed");
  std::vector<std::string> names;
  for (struct if_nameindex* i = list; i->if_index != 0 && i->if_name != nullptr; ++i) {
    names.emplace_back(i->if_name);
  }
  if_freenameindex(list);
  std::sort(names.begin(), names.end());
  return names;
}

absl::Status CheckLoopbackOnlyNamespace() {
  COSAFE_ASSIGN_OR_RETURN(std::vector<std::string> names, NetworkInterfaces());
  if (names == std::vector<std::string>{"lo"}) return absl::OkStatus();
  return absl::FailedPreconditionError(absl::StrCat(
      "not in a loopback-only network namespace (interfaces: ", absl::StrJoin(names, ", "),
      "): run it under tools/netns-run, or pass --allow-host-network"));
}

absl::StatusOr<LoopBenchResult> RunLoopBench(const LoopBenchOptions& options) {
  COSAFE_RETURN_IF_ERROR(ValidateLoopBenchOptions(options));
  if (!options.allow_host_network) COSAFE_RETURN_IF_ERROR(CheckLoopbackOnlyNamespace());
  LoopBenchResult result;
  result.log_dir = options.log_dir;
  if (result.log_dir.empty()) {
    char dir[] = "/tmp/cosafe-loop-bench-XXXXXX";
    if (mkdtemp(dir) == nullptr)
      return absl::InternalError("mkdtemp for the children's logs failed");
    result.log_dir = dir;
  }
  COSAFE_RETURN_IF_ERROR(RunLoop(options, &result));
  if (!options.raw_csv.empty()) {
    std::ofstream csv(options.raw_csv);
    csv << "step,round_trip_us\n";
    for (size_t i = 0; i < result.round_trips_us.size(); ++i) {
      csv << i + 1 << ',' << result.round_trips_us[i] << '\n';
    }
    if (!csv) {
      return absl::InternalError(
          absl::StrCat("LoopBenchOptions.raw_csv: cannot write '", options.raw_csv, "'"));
    }
  }
  if (!options.ddsperf.empty()) COSAFE_RETURN_IF_ERROR(RunDdsperf(options, &result));
  return result;
}

std::string FormatTable(const LoopBenchOptions& o, const LoopBenchResult& r) {
  const LatencySummary& l = r.loop;
  std::string out = absl::StrCat(
      "cosafe-loop-bench: transport ", o.transport, ", ", l.count, " steps (after ", o.warmup,
      " warm-up), ", o.num_envs, " envs per batch, one step at a time\n",
      "loop: env-sim (this process) -> cosafe-policy-server -> cosafe-safety-filter (mode none) "
      "-> env-sim\n");
  char line[256];
  std::snprintf(line, sizeof(line), "%-28s %10s %10s %10s %10s %10s %10s\n", "round trip (us)",
                "min", "mean", "median", "p90", "p99", "max");
  absl::StrAppend(&out, line);
  std::snprintf(line, sizeof(line), "%-28s %10.1f %10.1f %10.1f %10.1f %10.1f %10.1f\n",
                absl::StrCat("loop (", o.transport, ")").c_str(), l.min_us, l.mean_us, l.median_us,
                l.p90_us, l.p99_us, l.max_us);
  absl::StrAppend(&out, line);
  if (r.ddsperf.has_value()) {
    std::snprintf(line, sizeof(line), "%-28s %10s %10s %10.1f %10s %10.1f %10s\n",
                  "ddsperf ping/pong (cyclone)", "", "", r.ddsperf->median_us, "",
                  r.ddsperf->p99_us, "");
    absl::StrAppend(&out, line);
    const double ratio = l.median_us / r.ddsperf->median_us;
    std::snprintf(line, sizeof(line),
                  "ddsperf: %d s, %lld round trips; median ratio %.2fx (target <= %.1fx: %s), "
                  "p99 ratio %.2fx\n",
                  r.ddsperf_seconds, static_cast<long long>(r.ddsperf->roundtrips), ratio,
                  kTargetMedianRatio, ratio <= kTargetMedianRatio ? "met" : "missed",
                  l.p99_us / r.ddsperf->p99_us);
    absl::StrAppend(&out, line);
  }
  std::snprintf(line, sizeof(line), "p99 %.1f us (target < %.0f us: %s); loop wall time %.2f s\n",
                l.p99_us, kTargetP99Us, l.p99_us < kTargetP99Us ? "met" : "missed", r.loop_seconds);
  absl::StrAppend(&out, line);
  absl::StrAppend(&out, "children exit statuses: policy server ", r.policy_server_exit,
                  ", safety filter ", r.safety_filter_exit, "; logs in ", r.log_dir, "\n");
  return out;
}

std::string FormatJson(const LoopBenchOptions& o, const LoopBenchResult& r) {
  const LatencySummary& l = r.loop;
  std::optional<double> dm, dp, rm, rp;
  std::optional<bool> median_met;
  if (r.ddsperf.has_value()) {
    dm = r.ddsperf->median_us;
    dp = r.ddsperf->p99_us;
    rm = l.median_us / *dm;
    rp = l.p99_us / *dp;
    median_met = *rm <= kTargetMedianRatio;
  }
  return absl::StrCat("{\"transport\": \"", o.transport, "\", \"samples\": ", l.count,
                      ", \"median_us\": ", Num(l.median_us), ", \"p99_us\": ", Num(l.p99_us),
                      ", \"ddsperf_median_us\": ", Num(dm), ", \"ddsperf_p99_us\": ", Num(dp),
                      ", \"ratio_median\": ", Num(rm), ", \"ratio_p99\": ", Num(rp),
                      ", \"min_us\": ", Num(l.min_us), ", \"mean_us\": ", Num(l.mean_us),
                      ", \"p90_us\": ", Num(l.p90_us), ", \"max_us\": ", Num(l.max_us),
                      ", \"warmup\": ", o.warmup, ", \"num_envs\": ", o.num_envs,
                      ", \"policy_server_exit\": ", r.policy_server_exit,
                      ", \"safety_filter_exit\": ", r.safety_filter_exit,
                      ", \"target_median_met\": ", Bool(median_met),
                      ", \"target_p99_met\": ", Bool(l.p99_us < kTargetP99Us), "}");
}

}  // namespace cosafe::bench
