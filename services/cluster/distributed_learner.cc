#include "services/cluster/distributed_learner.h"

#include <algorithm>
#include <chrono>
#include <thread>
#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/logging.h"
#include "libs/core/status.h"

namespace cosafe::services {

absl::Status ValidateDistributedLearnerOptions(const DistributedLearnerOptions& o) {
  COSAFE_RETURN_IF_ERROR(ValidateRemoteClusterOptions(o.cluster));
  if (o.metrics_store.empty()) {
    return absl::InvalidArgumentError("DistributedLearnerOptions.metrics_store is required");
  }
  if (o.reachable_timeout_ms < 0) {
    return absl::InvalidArgumentError("DistributedLearnerOptions.reachable_timeout_ms must be >= 0");
  }
  if (o.call_deadline_ms < 1) {
    return absl::InvalidArgumentError("DistributedLearnerOptions.call_deadline_ms must be >= 1");
  }
  return ValidateLearnerOptions(o.learner);
}

absl::StatusOr<std::unique_ptr<DistributedLearner>> DistributedLearner::Create(
    transport::Bus* bus, DistributedLearnerOptions options) {
  if (bus == nullptr) return absl::InvalidArgumentError("DistributedLearner: bus is required");
  COSAFE_RETURN_IF_ERROR(ValidateDistributedLearnerOptions(options));
  std::unique_ptr<DistributedLearner> d(new DistributedLearner());
  d->options_ = std::move(options);
  COSAFE_ASSIGN_OR_RETURN(d->cluster_, RemoteClusterControl::Create(d->options_.cluster));
  GrpcMetricsClientOptions client;
  client.target = d->options_.metrics_store;
  client.call_deadline_ms = d->options_.call_deadline_ms;
  COSAFE_ASSIGN_OR_RETURN(d->metrics_, GrpcMetricsClient::Create(client));
  COSAFE_ASSIGN_OR_RETURN(d->reader_, GrpcMetricsReader::Create(d->options_.metrics_store,
                                                                d->options_.call_deadline_ms));
  COSAFE_ASSIGN_OR_RETURN(d->learner_, LearnerService::Create(bus, d->cluster_.get(),
                                                              d->metrics_.get(),
                                                              d->options_.learner));
  return d;
}

DistributedLearner::~DistributedLearner() { Stop(); }

absl::Status DistributedLearner::Start(const std::function<bool()>& stop_requested) {
  const auto until = std::chrono::steady_clock::now() +
                     std::chrono::milliseconds(options_.reachable_timeout_ms);
  const auto stopping = [&] { return stop_requested && stop_requested(); };
  // The metrics store: any answer but UNAVAILABLE / DEADLINE_EXCEEDED.
  for (;;) {
    if (stopping()) return absl::CancelledError("stopped while waiting for the metrics store");
    const absl::StatusOr<std::vector<store::ExperimentRecord>> e = reader_->ListExperiments();
    if (e.ok() || (!absl::IsUnavailable(e.status()) && !absl::IsDeadlineExceeded(e.status()))) {
      break;
    }
    if (std::chrono::steady_clock::now() >= until) {
      return absl::UnavailableError(absl::StrCat("metrics store at ", options_.metrics_store,
                                                 " is not reachable: ", e.status().message()));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  // The services, in slices so that a stop request is seen.
  for (;;) {
    if (stopping()) return absl::CancelledError("stopped while waiting for the services");
    const int64_t left = std::chrono::duration_cast<std::chrono::milliseconds>(
                             until - std::chrono::steady_clock::now())
                             .count();
    const absl::Status reachable = cluster_->WaitUntilReachable(std::clamp<int64_t>(left, 1, 500));
    if (reachable.ok()) break;
    if (!absl::IsUnavailable(reachable) || left <= 500) return reachable;
  }
  // The store's answer does not stop the learner: a run it could not mark
  // stays RUNNING and is found again at the next start.
  if (absl::Status orphans = FailOrphanedRuns(); !orphans.ok()) {
    COSAFE_LOG_WARN("learner: checking for runs a previous learner left RUNNING: {}",
                    orphans.ToString());
  }
  return learner_->Start();
}

absl::Status DistributedLearner::FailOrphanedRuns() {
  const std::string& id = options_.learner.instance_id;
  if (id.empty()) return absl::OkStatus();
  store::RunFilter running;
  running.status = store::RunStatus::kRunning;
  COSAFE_ASSIGN_OR_RETURN(const std::vector<store::RunRecord> runs, reader_->ListRuns(running));
  for (const store::RunRecord& run : runs) {
    COSAFE_ASSIGN_OR_RETURN(const auto tags, reader_->GetTags(run.run_id));
    const auto it = tags.find("learner");
    if (it == tags.end() || it->second != id) continue;
    const std::string reason = absl::StrCat(
        "the learner (instance ", id,
        ") stopped while the run was RUNNING (killed or crashed); the restarted learner found "
        "it and failed it instead of resuming it (this learner does not resume runs): its metrics "
        "up to the crash are kept");
    cluster_->ReleaseOrphanRun(run.run_id);
    COSAFE_RETURN_IF_ERROR(metrics_->SetRunStatus(run.run_id, store::RunStatus::kFailed, reason));
    ++orphans_failed_;
    COSAFE_LOG_WARN("learner: run {} was left RUNNING by a previous learner {}: marked FAILED",
                    run.run_id, id);
  }
  return absl::OkStatus();
}

void DistributedLearner::Stop() {
  if (stopped_) return;
  stopped_ = true;
  if (learner_) learner_->Stop();
  if (metrics_) (void)metrics_->Flush();
}

}  // namespace cosafe::services
