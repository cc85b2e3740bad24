// The learner of distributed mode: a LearnerService whose ClusterControl is
// the remote cluster (services in other processes, configured over gRPC,
// data over the DDS bus) and whose metrics go to a remote metrics store
// (GrpcMetricsClient to write, GrpcMetricsReader for the Experiments API's
// List and Get). `cosafe-learner --listen ... --metrics-store ...
// --policy-server ... --safety-filter ... --env-sim ...` runs one.
#pragma once

#include <functional>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/transport/bus.h"
#include "services/cluster/remote_cluster.h"
#include "services/learner/learner_service.h"
#include "services/metrics_store/grpc_metrics_client.h"
#include "services/metrics_store/metrics_reader.h"

namespace cosafe::services {

struct DistributedLearnerOptions {
  RemoteClusterOptions cluster;           // the services' addresses (required fields there)
  std::string metrics_store;              // HOST:PORT of cosafe-metrics-store --listen; required
  int64_t reachable_timeout_ms = 60000;   // Start waits this long for every service, ms, >= 0; default 60000
  int64_t call_deadline_ms = 10000;       // metrics-store calls, ms, >= 1; default 10000
  LearnerOptions learner;                 // the learner's knobs
};

absl::Status ValidateDistributedLearnerOptions(const DistributedLearnerOptions& options);

class DistributedLearner {
 public:
  // `bus` (a DDS bus shared with the services) must outlive the learner.
  static absl::StatusOr<std::unique_ptr<DistributedLearner>> Create(
      transport::Bus* bus, DistributedLearnerOptions options);
  ~DistributedLearner();

  // Waits until the services and the metrics store answer, marks the runs
  // a previous learner with the same LearnerOptions::instance_id left
  // RUNNING as FAILED with the reason (and releases them on the services:
  // that learner was killed), then starts the learner. Unavailable naming the first service that did not answer;
  // Cancelled as soon as `stop_requested` (optional, polled about every
  // 100 ms) returns true, so a signal is not ignored while waiting.
  absl::Status Start(const std::function<bool()>& stop_requested = nullptr);
  // Stops the learner (cancelling its run; the run's services are
  // released) and flushes the metrics. Idempotent.
  void Stop();

  LearnerService& learner() { return *learner_; }
  MetricsReader& reader() { return *reader_; }
  RemoteClusterControl& cluster() { return *cluster_; }
  // Runs FailOrphanedRuns marked FAILED at Start.
  int orphans_failed() const { return orphans_failed_; }

 private:
  DistributedLearner() = default;
  absl::Status FailOrphanedRuns();

  DistributedLearnerOptions options_;
  std::unique_ptr<RemoteClusterControl> cluster_;
  std::unique_ptr<GrpcMetricsClient> metrics_;
  std::unique_ptr<GrpcMetricsReader> reader_;
  std::unique_ptr<LearnerService> learner_;
  bool stopped_ = false;
  int orphans_failed_ = 0;
};

}  // namespace cosafe::services
