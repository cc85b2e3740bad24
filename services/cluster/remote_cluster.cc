#include "services/cluster/remote_cluster.h"

#include <netdb.h>
#include <sys/socket.h>

#include <algorithm>
#include <chrono>
#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/logging.h"
#include "libs/core/status.h"
#include "services/cluster/run_config_proto.h"
#include "services/common/grpc_server.h"

namespace cosafe::services {
namespace {

namespace envsim = ::cosafe::envsim::v1;
namespace policy = ::cosafe::policy::v1;
namespace safetyfilter = ::cosafe::safetyfilter::v1;

// Splits HOST:PORT ([v6]:PORT accepted).
absl::Status SplitHostPort(const std::string& host_port, std::string* host, std::string* port) {
  const size_t colon = host_port.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == host_port.size()) {
    return absl::InvalidArgumentError(
        absl::StrCat("address must be HOST:PORT, got '", host_port, "'"));
  }
  *host = host_port.substr(0, colon);
  *port = host_port.substr(colon + 1);
  if (host->size() > 2 && host->front() == '[' && host->back() == ']') {
    *host = host->substr(1, host->size() - 2);
  }
  for (char c : *port) {
    if (c < '0' || c > '9') {
      return absl::InvalidArgumentError(
          absl::StrCat("port of '", host_port, "' is not a number"));
    }
  }
  if (port->size() > 5 || std::stoi(*port) < 1 || std::stoi(*port) > 65535) {
    return absl::InvalidArgumentError(
        absl::StrCat("port of '", host_port, "' must be in 1..65535"));
  }
  return absl::OkStatus();
}

bool Unreachable(const grpc::Status& s) {
  return s.error_code() == grpc::StatusCode::UNAVAILABLE ||
         s.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED;
}

}  // namespace

absl::Status ValidateRemoteClusterOptions(const RemoteClusterOptions& o) {
  std::string host, port;
  if (o.policy_server.empty()) {
    return absl::InvalidArgumentError("RemoteClusterOptions.policy_server is required");
  }
  COSAFE_RETURN_IF_ERROR(core::Annotate(SplitHostPort(o.policy_server, &host, &port),
                                        "RemoteClusterOptions.policy_server"));
  if (o.safety_filter.empty()) {
    return absl::InvalidArgumentError("RemoteClusterOptions.safety_filter is required");
  }
  COSAFE_RETURN_IF_ERROR(core::Annotate(SplitHostPort(o.safety_filter, &host, &port),
                                        "RemoteClusterOptions.safety_filter"));
  if (o.env_sims.empty()) {
    return absl::InvalidArgumentError("RemoteClusterOptions.env_sims needs at least one address");
  }
  for (size_t i = 0; i < o.env_sims.size(); ++i) {
    COSAFE_RETURN_IF_ERROR(core::Annotate(SplitHostPort(o.env_sims[i], &host, &port),
                                          absl::StrCat("RemoteClusterOptions.env_sims[", i, "]")));
  }
  if (o.call_deadline_ms < 1) {
    return absl::InvalidArgumentError("RemoteClusterOptions.call_deadline_ms must be >= 1");
  }
  if (o.watchdog_period_ms < 10) {
    return absl::InvalidArgumentError("RemoteClusterOptions.watchdog_period_ms must be >= 10");
  }
  return absl::OkStatus();
}

absl::StatusOr<std::vector<std::string>> ResolveAll(const std::string& host_port) {
  std::string host, port;
  COSAFE_RETURN_IF_ERROR(SplitHostPort(host_port, &host, &port));
  addrinfo hints{};
  hints.ai_family = AF_INET;  // the services listen on IPv4 (127.0.0.1 by default)
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* found = nullptr;
  const int rc = getaddrinfo(host.c_str(), port.c_str(), &hints, &found);
  if (rc != 0) {
    return absl::NotFoundError(absl::StrCat("cannot resolve '", host, "': ", gai_strerror(rc)));
  }
  std::vector<std::string> out;
  for (addrinfo* a = found; a != nullptr; a = a->ai_next) {
    char name[NI_MAXHOST];
    if (getnameinfo(a->ai_addr, a->ai_addrlen, name, sizeof(name), nullptr, 0, NI_NUMERICHOST) !=
        0) {
      continue;
    }
    const std::string addr(name);
    out.push_back(addr.find(':') != std::string::npos ? absl::StrCat("[", addr, "]:", port)
                                                       : absl::StrCat(addr, ":", port));
  }
  freeaddrinfo(found);
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  if (out.empty()) return absl::NotFoundError(absl::StrCat("'", host, "' has no address"));
  return out;
}

absl::StatusOr<std::unique_ptr<RemoteClusterControl>> RemoteClusterControl::Create(
    RemoteClusterOptions options) {
  COSAFE_RETURN_IF_ERROR(ValidateRemoteClusterOptions(options));
  std::unique_ptr<RemoteClusterControl> c(new RemoteClusterControl(std::move(options)));
  c->watchdog_ = std::thread([raw = c.get()] { raw->WatchdogLoop(); });
  return c;
}

RemoteClusterControl::RemoteClusterControl(RemoteClusterOptions options)
    : options_(std::move(options)),
      policy_(policy::PolicyServer::NewStub(MakeServiceChannel(options_.policy_server))),
      filter_(safetyfilter::SafetyFilter::NewStub(MakeServiceChannel(options_.safety_filter))) {}

RemoteClusterControl::~RemoteClusterControl() {
  stop_.Notify();
  if (watchdog_.joinable()) watchdog_.join();
}

absl::Status RemoteClusterControl::WaitUntilReachable(int64_t timeout_ms) {
  const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
  const auto wait = [&](absl::string_view what, const std::string& address,
                        const auto& probe) -> absl::Status {
    for (;;) {
      const grpc::Status s = probe();
      if (!Unreachable(s)) return absl::OkStatus();
      if (std::chrono::steady_clock::now() >= until) {
        return absl::UnavailableError(
            absl::StrCat(what, " at ", address, " is not reachable: ", s.error_message()));
      }
      if (stop_.WaitForNotificationWithTimeout(absl::Milliseconds(100))) {
        return absl::CancelledError("stopping");
      }
    }
  };
  COSAFE_RETURN_IF_ERROR(wait("policy server", options_.policy_server, [&] {
    policy::GetStatsRequest r;
    r.set_run_id("-");
    policy::PolicyServerStats out;
    return policy_->GetStats(ContextWithDeadline(500).get(), r, &out);
  }));
  COSAFE_RETURN_IF_ERROR(wait("safety filter", options_.safety_filter, [&] {
    safetyfilter::GetStatsRequest r;
    r.set_run_id("-");
    safetyfilter::SafetyFilterStats out;
    return filter_->GetStats(ContextWithDeadline(500).get(), r, &out);
  }));
  EnvSimCount();
  for (const std::string& address : env_sim_addresses()) {
    envsim::EnvSim::Stub* stub = StubFor(address);
    COSAFE_RETURN_IF_ERROR(wait("env-sim", address, [&] {
      envsim::GetStatsRequest r;
      r.set_run_id("-");
      envsim::EnvSimStats out;
      return stub->GetStats(ContextWithDeadline(500).get(), r, &out);
    }));
  }
  return absl::OkStatus();
}

int RemoteClusterControl::EnvSimCount() const {
  std::vector<std::string> addresses;
  for (const std::string& e : options_.env_sims) {
    absl::StatusOr<std::vector<std::string>> resolved = ResolveAll(e);
    if (!resolved.ok()) {
      COSAFE_LOG_WARN("remote cluster: env-sim {}: {}", e, resolved.status().ToString());
      addresses.push_back(e);
      continue;
    }
    addresses.insert(addresses.end(), resolved->begin(), resolved->end());
  }
  absl::MutexLock lock(&mu_);
  env_addresses_ = addresses;
  return static_cast<int>(env_addresses_.size());
}

std::vector<std::string> RemoteClusterControl::env_sim_addresses() const {
  absl::MutexLock lock(&mu_);
  return env_addresses_;
}

envsim::EnvSim::Stub* RemoteClusterControl::StubFor(const std::string& address) const {
  absl::MutexLock lock(&mu_);
  std::unique_ptr<envsim::EnvSim::Stub>& stub = env_stubs_[address];
  if (stub == nullptr) stub = envsim::EnvSim::NewStub(MakeServiceChannel(address));
  return stub.get();
}

absl::Status RemoteClusterControl::StartPolicyServer(const PolicyRunConfig& config) {
  // Under check_mu_: the watchdog must not see the recorded run before its
  // Configure returned (it would find it NOT_FOUND and configure it twice).
  absl::MutexLock check(&check_mu_);
  policy::ConfigureRequest request;
  *request.mutable_config() = ToPolicyServerConfig(config);
  {
    // Recorded first: whatever the call's outcome (a deadline can hide a
    // success), StopRun releases it.
    absl::MutexLock lock(&mu_);
    RunState& run = runs_[config.run_id];
    run.policy = request.config();
    run.has_policy = true;
  }
  policy::ConfigureResponse response;
  return FromGrpcStatus(
      policy_->Configure(ContextWithDeadline(options_.call_deadline_ms).get(), request, &response),
      absl::StrCat("PolicyServer.Configure at ", options_.policy_server));
}

absl::Status RemoteClusterControl::StartSafetyFilter(const SafetyFilterRunConfig& config) {
  absl::MutexLock check(&check_mu_);  // as in StartPolicyServer
  safetyfilter::ConfigureRequest request;
  *request.mutable_config() = ToSafetyFilterConfig(config);
  {
    absl::MutexLock lock(&mu_);
    RunState& run = runs_[config.run_id];
    run.filter = request.config();
    run.has_filter = true;
  }
  safetyfilter::ConfigureResponse response;
  return FromGrpcStatus(
      filter_->Configure(ContextWithDeadline(options_.call_deadline_ms).get(), request, &response),
      absl::StrCat("SafetyFilter.Configure at ", options_.safety_filter));
}

absl::Status RemoteClusterControl::StartEnvSim(const EnvSimRunConfig& config) {
  std::string address;
  {
    absl::MutexLock lock(&mu_);
    if (config.env_id >= env_addresses_.size()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "env_id ", config.env_id, " has no env-sim (the cluster has ", env_addresses_.size(),
          "; EnvSimCount() resolves them)"));
    }
    address = env_addresses_[config.env_id];
    // Recorded first, so StopRun releases it whatever the calls return.
    runs_[config.run_id].env_sims[config.env_id] = address;
  }
  envsim::EnvSim::Stub* stub = StubFor(address);
  envsim::ConfigureRequest configure;
  *configure.mutable_config() = ToEnvSimConfig(config);
  envsim::ConfigureResponse configured;
  COSAFE_RETURN_IF_ERROR(FromGrpcStatus(
      stub->Configure(ContextWithDeadline(options_.call_deadline_ms).get(), configure, &configured),
      absl::StrCat("EnvSim.Configure at ", address)));
  if (config.before_start) {
    COSAFE_RETURN_IF_ERROR(core::Annotate(config.before_start(),
                                          absl::StrCat("env-sim env_id ", config.env_id, " at ",
                                                       address)));
  }
  envsim::StartRequest start;
  start.set_run_id(config.run_id);
  start.set_env_id(config.env_id);
  envsim::StartResponse started;
  return FromGrpcStatus(
      stub->Start(ContextWithDeadline(options_.call_deadline_ms).get(), start, &started),
      absl::StrCat("EnvSim.Start at ", address));
}

bool RemoteClusterControl::RecoverEnvSim(const EnvSimRunConfig& config) {
  std::string address;
  {
    absl::MutexLock lock(&mu_);
    auto it = runs_.find(config.run_id);
    if (it == runs_.end()) return false;
    auto sim = it->second.env_sims.find(config.env_id);
    if (sim == it->second.env_sims.end()) return false;
    address = sim->second;
  }
  envsim::EnvSim::Stub* stub = StubFor(address);
  envsim::GetStatsRequest r;
  r.set_run_id(config.run_id);
  r.set_env_id(config.env_id);
  envsim::EnvSimStats out;
  const grpc::Status s = stub->GetStats(ContextWithDeadline(1000).get(), r, &out);
  const auto release = [&] {
    envsim::ReleaseRequest rr;
    rr.set_run_id(config.run_id);
    rr.set_env_id(config.env_id);
    envsim::ReleaseResponse released;
    (void)stub->Release(ContextWithDeadline(options_.call_deadline_ms).get(), rr, &released);
  };
  // Lost (restarted, idle), or configured but not stepping (a recovery
  // whose Start failed, or a worker that failed): released and started again.
  const bool stalled = s.ok() && (out.state() == envsim::ENV_SIM_STATE_CONFIGURED ||
                                  out.state() == envsim::ENV_SIM_STATE_FAILED);
  if (s.error_code() != grpc::StatusCode::NOT_FOUND && !stalled) return false;
  if (stalled) release();
  envsim::ConfigureRequest configure;
  *configure.mutable_config() = ToEnvSimConfig(config);
  envsim::ConfigureResponse configured;
  grpc::Status c =
      stub->Configure(ContextWithDeadline(options_.call_deadline_ms).get(), configure, &configured);
  if (c.ok() && config.before_start) {
    if (absl::Status ready = config.before_start(); !ready.ok()) {
      COSAFE_LOG_WARN("remote cluster: run {}: restarting env-sim env_id {} at {}: {}",
                      config.run_id, config.env_id, address, ready.ToString());
      release();
      return false;
    }
  }
  if (c.ok()) {
    envsim::StartRequest start;
    start.set_run_id(config.run_id);
    start.set_env_id(config.env_id);
    envsim::StartResponse started;
    c = stub->Start(ContextWithDeadline(options_.call_deadline_ms).get(), start, &started);
  }
  if (!c.ok()) {
    COSAFE_LOG_WARN("remote cluster: run {}: restarting env-sim env_id {} at {}: {}",
                    config.run_id, config.env_id, address, c.error_message());
    release();  // the next check finds it NOT_FOUND and tries again
    return false;
  }
  ++reconfigures_;
  COSAFE_LOG_WARN(
      "remote cluster: the env-sim at {} lost run {} env_id {} (restarted?): configured again "
      "from vector step {} with {} transitions left",
      address, config.run_id, config.env_id, config.first_step, config.max_transitions);
  return true;
}

void RemoteClusterControl::StopRun(const std::string& run_id) {
  RunState run;
  {
    // Under check_mu_: a watchdog check in progress finishes first, and
    // none reconfigures this run afterwards.
    absl::MutexLock check(&check_mu_);
    absl::MutexLock lock(&mu_);
    auto it = runs_.find(run_id);
    if (it == runs_.end()) return;
    run = std::move(it->second);
    runs_.erase(it);
  }
  ReleaseServices(run_id, run);
}

void RemoteClusterControl::ReleaseOrphanRun(const std::string& run_id) {
  RunState run;
  run.has_policy = true;
  run.has_filter = true;
  (void)EnvSimCount();  // resolves the env-sim addresses
  {
    absl::MutexLock lock(&mu_);
    for (size_t k = 0; k < env_addresses_.size(); ++k) {
      run.env_sims[static_cast<uint32_t>(k)] = env_addresses_[k];
    }
  }
  ReleaseServices(run_id, run);
}

void RemoteClusterControl::ReleaseServices(const std::string& run_id, const RunState& run) {
  const auto log_error = [&](const grpc::Status& s, absl::string_view what) {
    if (!s.ok() && s.error_code() != grpc::StatusCode::UNIMPLEMENTED) {
      COSAFE_LOG_WARN("remote cluster: run {}: {}: {}", run_id, std::string(what),
                      s.error_message());
    }
  };
  for (const auto& [k, address] : run.env_sims) {
    envsim::EnvSim::Stub* stub = StubFor(address);
    envsim::StopRequest stop;
    stop.set_run_id(run_id);
    stop.set_env_id(k);
    envsim::StopResponse stopped;
    const grpc::Status s =
        stub->Stop(ContextWithDeadline(options_.call_deadline_ms).get(), stop, &stopped);
    log_error(s, "EnvSim.Stop");
    if (s.ok()) {
      COSAFE_LOG_INFO("remote cluster: run {}: env-sim env_id {} at {} stepped {} transitions",
                      run_id, k, address, stopped.stats().transitions());
    }
    envsim::ReleaseRequest release;
    release.set_run_id(run_id);
    release.set_env_id(k);
    envsim::ReleaseResponse released;
    log_error(
        stub->Release(ContextWithDeadline(options_.call_deadline_ms).get(), release, &released),
        "EnvSim.Release");
  }
  if (run.has_policy) {
    policy::ReleaseRequest r;
    r.set_run_id(run_id);
    policy::ReleaseResponse out;
    log_error(policy_->Release(ContextWithDeadline(options_.call_deadline_ms).get(), r, &out),
              "PolicyServer.Release");
  }
  if (run.has_filter) {
    safetyfilter::ReleaseRequest r;
    r.set_run_id(run_id);
    safetyfilter::ReleaseResponse out;
    log_error(filter_->Release(ContextWithDeadline(options_.call_deadline_ms).get(), r, &out),
              "SafetyFilter.Release");
  }
}

int64_t RemoteClusterControl::EnvTransitions(const std::string& run_id,
                                             const std::map<uint32_t, std::string>& env_sims) {
  int64_t transitions = 0;
  for (const auto& [k, address] : env_sims) {
    envsim::GetStatsRequest r;
    r.set_run_id(run_id);
    r.set_env_id(k);
    envsim::EnvSimStats out;
    if (StubFor(address)->GetStats(ContextWithDeadline(1000).get(), r, &out).ok()) {
      transitions += out.transitions();
    }
  }
  return transitions;
}

RunServiceStats RemoteClusterControl::Stats(const std::string& run_id) {
  RunServiceStats s;
  std::map<uint32_t, std::string> env_sims;
  {
    absl::MutexLock lock(&mu_);
    auto it = runs_.find(run_id);
    if (it == runs_.end()) return s;
    env_sims = it->second.env_sims;
  }
  for (const auto& [k, address] : env_sims) {
    envsim::EnvSim::Stub* stub = StubFor(address);
    envsim::GetStatsRequest r;
    r.set_run_id(run_id);
    r.set_env_id(k);
    envsim::EnvSimStats out;
    if (stub->GetStats(ContextWithDeadline(options_.call_deadline_ms).get(), r, &out).ok()) {
      s.env_vector_steps += static_cast<uint64_t>(out.vector_steps());
      s.env_stale_actions += static_cast<uint64_t>(out.stale_actions());
    }
  }
  {
    policy::GetStatsRequest r;
    r.set_run_id(run_id);
    policy::PolicyServerStats out;
    if (policy_->GetStats(ContextWithDeadline(options_.call_deadline_ms).get(), r, &out).ok()) {
      s.policy_answered = static_cast<uint64_t>(out.answered_batches());
      s.policy_swaps = static_cast<uint64_t>(out.swaps());
    }
  }
  {
    safetyfilter::GetStatsRequest r;
    r.set_run_id(run_id);
    safetyfilter::SafetyFilterStats out;
    if (filter_->GetStats(ContextWithDeadline(options_.call_deadline_ms).get(), r, &out).ok()) {
      s.filter_decisions = static_cast<uint64_t>(out.decisions());
      s.filter_interventions = static_cast<uint64_t>(out.interventions());
      s.filter_nonfinite_replaced = static_cast<uint64_t>(out.nonfinite_replaced());
    }
  }
  return s;
}

void RemoteClusterControl::WatchdogLoop() {
  while (!stop_.WaitForNotificationWithTimeout(absl::Milliseconds(options_.watchdog_period_ms))) {
    std::vector<std::string> ids;
    {
      absl::MutexLock lock(&mu_);
      for (const auto& [id, run] : runs_) ids.push_back(id);
    }
    for (const std::string& id : ids) CheckRun(id);
  }
}

void RemoteClusterControl::CheckRun(const std::string& run_id) {
  absl::MutexLock check(&check_mu_);  // StopRun waits for this check
  RunState run;
  {
    absl::MutexLock lock(&mu_);
    auto it = runs_.find(run_id);
    if (it == runs_.end()) return;
    run = it->second;
  }
  if (run.has_policy) {
    policy::GetStatsRequest r;
    r.set_run_id(run_id);
    policy::PolicyServerStats out;
    const grpc::Status s = policy_->GetStats(ContextWithDeadline(1000).get(), r, &out);
    if (s.error_code() == grpc::StatusCode::NOT_FOUND) {
      policy::ConfigureRequest again;
      *again.mutable_config() = run.policy;
      const int64_t done = EnvTransitions(run_id, run.env_sims);
      again.mutable_config()->set_random_steps(
          std::max<int64_t>(0, run.policy.random_steps() - done));
      policy::ConfigureResponse response;
      const grpc::Status c = policy_->Configure(
          ContextWithDeadline(options_.call_deadline_ms).get(), again, &response);
      if (c.ok()) {
        ++reconfigures_;
        COSAFE_LOG_WARN(
            "remote cluster: the policy server at {} lost run {} (restarted?): configured "
            "again after {} env transitions",
            options_.policy_server, run_id, done);
      } else {
        COSAFE_LOG_WARN("remote cluster: run {}: reconfiguring the policy server: {}", run_id,
                        c.error_message());
      }
    }
  }
  if (run.has_filter) {
    safetyfilter::GetStatsRequest r;
    r.set_run_id(run_id);
    safetyfilter::SafetyFilterStats out;
    const grpc::Status s = filter_->GetStats(ContextWithDeadline(1000).get(), r, &out);
    if (s.error_code() == grpc::StatusCode::NOT_FOUND) {
      safetyfilter::ConfigureRequest again;
      *again.mutable_config() = run.filter;
      safetyfilter::ConfigureResponse response;
      const grpc::Status c = filter_->Configure(
          ContextWithDeadline(options_.call_deadline_ms).get(), again, &response);
      if (c.ok()) {
        ++reconfigures_;
        COSAFE_LOG_WARN("remote cluster: the safety filter at {} lost run {}: configured again",
                        options_.safety_filter, run_id);
      }
    }
  }
}

}  // namespace cosafe::services
