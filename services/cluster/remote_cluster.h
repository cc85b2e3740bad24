// The distributed mode's ClusterControl: the learner configures the run's
// services in other processes (cosafe-policy-server, cosafe-safety-filter,
// cosafe-env-sim in --listen mode) over their gRPC control planes; the data
// itself (observations, actions, transitions, weights) travels over DDS.
//
//   StartPolicyServer  PolicyServer.Configure
//   StartSafetyFilter  SafetyFilter.Configure
//   StartEnvSim        EnvSim.Configure, then EnvSim.Start (env_id k on
//                      the k-th env-sim address)
//   StopRun            EnvSim.Stop, then Release on every service
//   Stats              GetStats of each
//
// Env-sim addresses: each HOST:PORT is resolved when a run starts
// (EnvSimCount); a host name with several addresses (Docker's DNS for a
// scaled service) counts as one env-sim per address.
//
// Restarts: a watchdog thread asks the policy server and the safety filter
// of every running run for their stats every watchdog_period_ms. A service
// that answers NOT_FOUND for the run (it was restarted and came back idle)
// is configured again from the run's stored config — the policy server's
// random warm-up shortened by the transitions already stepped — and then
// receives the newest weights from the transient-local PolicyUpdate topic,
// so the run continues (reconfigures() counts these). A restarted env-sim
// is noticed by the learner, which stops receiving its transitions, and
// configured again through RecoverEnvSim.
#pragma once

#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/synchronization/notification.h"
#include "proto/cosafe/envsim/v1/envsim_service.grpc.pb.h"
#include "proto/cosafe/policy/v1/policy_service.grpc.pb.h"
#include "proto/cosafe/safetyfilter/v1/safetyfilter_service.grpc.pb.h"
#include "services/learner/cluster_control.h"

namespace cosafe::services {

struct RemoteClusterOptions {
  std::string policy_server;           // HOST:PORT of cosafe-policy-server --listen; required
  std::string safety_filter;           // HOST:PORT of cosafe-safety-filter --listen; required
  std::vector<std::string> env_sims;   // HOST:PORT of each cosafe-env-sim --listen; >= 1
  int64_t call_deadline_ms = 10000;    // deadline of every control call, ms, >= 1; default 10000
  int64_t watchdog_period_ms = 500;    // restart checks, ms, >= 10; default 500
};

absl::Status ValidateRemoteClusterOptions(const RemoteClusterOptions& options);

// Resolves HOST:PORT to one "ADDRESS:PORT" per IPv4 address of HOST (sorted,
// duplicates removed; an IP literal resolves to itself; the services listen
// on IPv4).
// InvalidArgument for a malformed address, NotFound when HOST does not
// resolve.
absl::StatusOr<std::vector<std::string>> ResolveAll(const std::string& host_port);

class RemoteClusterControl final : public ClusterControl {
 public:
  static absl::StatusOr<std::unique_ptr<RemoteClusterControl>> Create(RemoteClusterOptions options);
  ~RemoteClusterControl() override;

  // Waits until every service answers a control call (GetStats of no run:
  // any answer but UNAVAILABLE / DEADLINE_EXCEEDED), or `timeout_ms`
  // passes: Unavailable naming the first service that did not.
  absl::Status WaitUntilReachable(int64_t timeout_ms);

  absl::Status StartPolicyServer(const PolicyRunConfig& config) override;
  absl::Status StartSafetyFilter(const SafetyFilterRunConfig& config) override;
  absl::Status StartEnvSim(const EnvSimRunConfig& config) override;
  // GetStats of the run's env_id at the address it was started on:
  // NOT_FOUND (restarted, idle) configures and starts it again (counted in
  // reconfigures()).
  bool RecoverEnvSim(const EnvSimRunConfig& config) override;
  void StopRun(const std::string& run_id) override;
  // Stops and releases `run_id` on every service and every env-sim address
  // (env_id k on the k-th), whether or not this process started it: a
  // restarted learner cleans up the runs its predecessor left (issue 9).
  void ReleaseOrphanRun(const std::string& run_id);
  RunServiceStats Stats(const std::string& run_id) override;
  int EnvSimCount() const override;

  // Services configured again after a restart, since Create.
  int64_t reconfigures() const { return reconfigures_.load(); }
  // The env-sim addresses of the last EnvSimCount().
  std::vector<std::string> env_sim_addresses() const;

 private:
  struct RunState {
    ::cosafe::policy::v1::PolicyServerConfig policy;
    bool has_policy = false;
    ::cosafe::safetyfilter::v1::SafetyFilterConfig filter;
    bool has_filter = false;
    std::map<uint32_t, std::string> env_sims;  // env_id -> address, fixed when started
  };
  explicit RemoteClusterControl(RemoteClusterOptions options);
  void WatchdogLoop();
  void CheckRun(const std::string& run_id);
  void ReleaseServices(const std::string& run_id, const RunState& run);
  // The (cached) stub of the env-sim at `address`; stubs live as long as
  // the cluster.
  ::cosafe::envsim::v1::EnvSim::Stub* StubFor(const std::string& address) const;
  int64_t EnvTransitions(const std::string& run_id,
                         const std::map<uint32_t, std::string>& env_sims);

  RemoteClusterOptions options_;
  std::unique_ptr<::cosafe::policy::v1::PolicyServer::Stub> policy_;
  std::unique_ptr<::cosafe::safetyfilter::v1::SafetyFilter::Stub> filter_;

  absl::Mutex check_mu_;  // held by a watchdog check, by StartPolicyServer/StartSafetyFilter and by StopRun while it removes a run
  mutable absl::Mutex mu_;
  mutable std::vector<std::string> env_addresses_ ABSL_GUARDED_BY(mu_);
  mutable std::map<std::string, std::unique_ptr<::cosafe::envsim::v1::EnvSim::Stub>> env_stubs_
      ABSL_GUARDED_BY(mu_);
  std::map<std::string, RunState> runs_ ABSL_GUARDED_BY(mu_);

  std::atomic<int64_t> reconfigures_{0};
  absl::Notification stop_;
  std::thread watchdog_;
};

}  // namespace cosafe::services
