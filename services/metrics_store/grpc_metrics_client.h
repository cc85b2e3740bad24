// GrpcMetricsClient: the services' MetricsClient over cosafe.metrics.v1
// (the distributed mode, issue 5), talking to a MetricsStoreGrpcServer.
//
// Every call carries a deadline (call_deadline_ms) and fails fast: the
// channel does not wait for a connection (no wait_for_ready), so a server
// that is down gives UNAVAILABLE within a connection attempt instead of a
// hang. Channels never use an HTTP proxy.
//
// Log*Async enqueue (bounded; full is ResourceExhausted, nothing enqueued)
// and return; one background sender thread sends the queue in order:
// consecutive metric batches go as one LogMetrics client stream (each batch
// one store transaction), episode batches as LogEpisodes calls.
//
// Faults (issue 9). A send that fails with a transient error leaves its
// batches at the head of the queue and is resent after an exponential
// back-off (initial_retry_backoff_ms, doubling, at most
// max_retry_backoff_ms; cut short when a lost connection comes back) for
// as long as the store has answered nothing but errors for less than
// retry_budget_ms. Transient, for the async batches:
//   UNAVAILABLE (store down, restarting, connection lost, SQLite busy/IO),
//   DEADLINE_EXCEEDED, ABORTED, CANCELLED (this client never cancels its
//   own calls, so it is the server's Stop() cancelling calls in flight),
//   RESOURCE_EXHAUSTED (the store's disk is full) and FAILED_PRECONDITION
//   (for LogMetrics/LogEpisodes the store's only such answer is its
//   read-only refusal; an operator can fix the file and restart the store
//   while the points wait here).
// Anything else (INVALID_ARGUMENT, NOT_FOUND, PERMISSION_DENIED, ...) is
// permanent: that batch is dropped, the rest of the queue goes on. When the
// budget runs out the failing batch and everything queued behind it are
// dropped. Nothing is dropped silently: delivery_stats() counts what was
// sent, what was dropped and why, and Flush() returns an error saying how
// many points and episodes could not be delivered since the previous Flush.
// Resending is safe because the store upserts metrics on (run, key, step)
// and episodes on (run, phase, episode) (libs/store/metrics_store.h); a
// stream that failed part-way says in its trailing metadata how many of its
// batches were committed (metrics_store_grpc.h), and only the rest is
// resent or counted as undelivered.
//
// The synchronous calls retry the same transient codes except
// FAILED_PRECONDITION (for LogParams it means a conflicting param) within
// the budget; SetRunStatus, LogParams, SetTags, PutTrajectory and
// PutArtifact are idempotent on the server (status set, immutable params,
// last-write-wins upserts). CreateRun is not (each call creates a run): it
// first waits, within the budget, until the channel is connected, and is
// then sent once and never resent (a failure after sending may have
// created the run). Its GetOrCreateExperiment is retried.
//
// Flush() and the destructor are bounded: once the store has failed for
// retry_budget_ms (plus the last attempt's call_deadline_ms) everything
// queued is dropped and counted.
#pragma once

#include <chrono>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <variant>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "grpcpp/channel.h"
#include "proto/cosafe/metrics/v1/metrics_service.grpc.pb.h"
#include "services/metrics_store/metrics_client.h"

namespace cosafe::services {

struct GrpcMetricsClientOptions {
  // The server, HOST:PORT (e.g. "127.0.0.1:50051"); required. An IPv4
  // literal host is dialled directly (no name resolution).
  std::string target;
  // Deadline of every call (a whole stream counts as one call), ms, >= 1.
  // Default 10000.
  int64_t call_deadline_ms = 10000;
  // Async batches waiting for the sender, >= 1. Default 4096.
  size_t max_queued_batches = 4096;
  // Metric batches sent in one LogMetrics stream at most, >= 1. Default 256.
  size_t max_batches_per_stream = 256;
  // Largest message sent or received, bytes, >= 2 MiB (a 1 MiB artifact
  // slice plus header). Default 16 MiB.
  int max_message_bytes = 16 << 20;
  // Bytes per PutArtifact slice, 1..1048576 (the proto's limit). Default 1 MiB.
  size_t artifact_chunk_bytes = 1 << 20;
  // Longest wait between reconnection attempts to a down server, ms, >= 100.
  // Default 1000 (gRPC's own default is 120 s).
  int max_reconnect_backoff_ms = 1000;
  // First wait before resending after a transient error, ms, >= 1.
  // Default 100. The wait doubles after each further failure.
  int64_t initial_retry_backoff_ms = 100;
  // Longest wait between resends, ms, >= initial_retry_backoff_ms.
  // Default 5000.
  int64_t max_retry_backoff_ms = 5000;
  // How long a failing send keeps being retried, ms, counted from the first
  // failure since the store last accepted something; >= 0, 0 = never retry
  // (every failure drops its batch). Default 120000 (2 min: a store restart
  // or a freed disk).
  int64_t retry_budget_ms = 120000;
};

// What the async sender delivered (acknowledged as committed by the store)
// and what it gave up on, since the client was created.
struct DeliveryStats {
  int64_t points_sent = 0;
  int64_t points_undelivered = 0;  // dropped: permanent error or budget exhausted
  int64_t episodes_sent = 0;
  int64_t episodes_undelivered = 0;
  int64_t retries = 0;  // resends of batches and of synchronous calls
  absl::Status last_error;  // the most recent failed send or call; OK if none
};

// The codes GrpcMetricsClient resends (see the top of this file);
// `async_batch` adds FAILED_PRECONDITION (the store's read-only refusal).
bool IsTransientMetricsStoreError(absl::StatusCode code, bool async_batch);

absl::Status ValidateGrpcMetricsClientOptions(const GrpcMetricsClientOptions& options);

class GrpcMetricsClient final : public MetricsClient {
 public:
  // Creates the channel (lazily connected) and starts the sender thread.
  static absl::StatusOr<std::unique_ptr<GrpcMetricsClient>> Create(
      GrpcMetricsClientOptions options);
  // Sends what is queued (with retries; bounded as Flush), then joins.
  ~GrpcMetricsClient() override;
  GrpcMetricsClient(const GrpcMetricsClient&) = delete;
  GrpcMetricsClient& operator=(const GrpcMetricsClient&) = delete;

  // Gets or creates the experiment by name, then creates the run.
  absl::StatusOr<std::string> CreateRun(absl::string_view experiment, absl::string_view run_name,
                                        absl::string_view spec, uint64_t seed) override;
  absl::Status SetRunStatus(absl::string_view run_id, store::RunStatus status,
                            absl::string_view reason) override;
  absl::Status LogParams(absl::string_view run_id,
                         const std::map<std::string, std::string>& params) override;
  absl::Status SetTags(absl::string_view run_id,
                       const std::map<std::string, std::string>& tags) override;
  absl::Status LogMetricsAsync(absl::string_view run_id,
                               std::vector<store::MetricPoint> points) override;
  absl::Status LogEpisodesAsync(absl::string_view run_id,
                                std::vector<store::EpisodeRecord> episodes) override;
  absl::Status PutTrajectory(absl::string_view run_id,
                             const store::Trajectory& trajectory) override;
  // Streams the bytes in artifact_chunk_bytes slices with size and CRC-32.
  absl::Status PutArtifact(absl::string_view run_id, absl::string_view name, absl::string_view mime,
                           absl::string_view bytes) override;
  // Waits until the queue is empty (every batch sent or dropped after its
  // retries); OK, or an error (the first dropping error's code) saying how
  // many points and episodes could not be delivered since the previous
  // Flush and why.
  absl::Status Flush() override;

  DeliveryStats delivery_stats() const;

  // The channel, for callers that need other cosafe.metrics.v1 calls.
  std::shared_ptr<grpc::Channel> channel() const { return channel_; }

 private:
  struct MetricsBatch {
    std::string run_id;
    std::vector<store::MetricPoint> points;
  };
  struct EpisodesBatch {
    std::string run_id;
    std::vector<store::EpisodeRecord> episodes;
  };
  using Batch = std::variant<MetricsBatch, EpisodesBatch>;
  using Clock = std::chrono::steady_clock;
  // A send's outcome: its status and how many of its batches the store
  // committed (all on OK).
  struct SendResult {
    absl::Status status;
    size_t committed = 0;
  };

  GrpcMetricsClient(GrpcMetricsClientOptions options, std::shared_ptr<grpc::Channel> channel);
  absl::Status Enqueue(Batch batch);
  void SenderLoop();
  SendResult SendMetrics(const std::vector<Batch>& batches);
  SendResult SendEpisodes(const EpisodesBatch& batch);
  void CountSent(const Batch& batch) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  void Drop(const Batch& batch, const absl::Status& why) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  void NoteError(const absl::Status& error);
  // Waits `ms` before a resend, or less once a lost connection is back.
  void BackOff(int64_t ms);
  // Runs `call` (one attempt, a fresh context each time) until it succeeds,
  // fails permanently or the budget is spent.
  absl::Status CallWithRetry(absl::string_view method,
                             const std::function<grpc::Status()>& call);

  const GrpcMetricsClientOptions options_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<cosafe::metrics::v1::MetricsStore::Stub> stub_;
  mutable absl::Mutex mu_;
  std::deque<Batch> queue_ ABSL_GUARDED_BY(mu_);
  size_t in_flight_ ABSL_GUARDED_BY(mu_) = 0;  // batches taken by the sender
  bool busy_ ABSL_GUARDED_BY(mu_) = false;     // sending or backing off
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  DeliveryStats stats_ ABSL_GUARDED_BY(mu_);
  // Since the previous Flush: what was dropped and the first reason.
  int64_t points_dropped_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t episodes_dropped_ ABSL_GUARDED_BY(mu_) = 0;
  absl::Status first_drop_ ABSL_GUARDED_BY(mu_);
  // Sender thread only: start of the current run of failed sends.
  std::optional<Clock::time_point> failing_since_;
  std::thread sender_;
};

}  // namespace cosafe::services
