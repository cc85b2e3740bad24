#include "services/metrics_store/grpc_metrics_client.h"

#include <algorithm>
#include <chrono>
#include <optional>
#include <utility>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "grpcpp/grpcpp.h"
#include "libs/core/logging.h"
#include "libs/core/status.h"
#include "services/metrics_store/metrics_store_grpc.h"
#include "services/common/grpc_security.h"
#include "services/common/grpc_server.h"

namespace cosafe::services {
namespace {

namespace pb = cosafe::metrics::v1;

absl::Status FromGrpc(absl::string_view method, const grpc::Status& s) {
  return FromGrpcStatus(s, absl::StrCat("metrics-store ", method));
}

pb::RunStatus ToProto(store::RunStatus s) {
  switch (s) {
    case store::RunStatus::kRunning: return pb::RUN_STATUS_RUNNING;
    case store::RunStatus::kFinished: return pb::RUN_STATUS_FINISHED;
    case store::RunStatus::kFailed: return pb::RUN_STATUS_FAILED;
    case store::RunStatus::kCancelled: return pb::RUN_STATUS_CANCELLED;
  }
  return pb::RUN_STATUS_UNSPECIFIED;
}

void ToProto(const store::EpisodeRecord& e, pb::Episode* out) {
  out->set_phase(e.phase == store::EpisodePhase::kTrain ? pb::EPISODE_PHASE_TRAIN
                                                        : pb::EPISODE_PHASE_EVAL);
  out->set_episode(e.episode);
  out->set_step(e.step);
  out->set_episode_return(e.episode_return);
  out->set_cost(e.cost);
  out->set_length(e.length);
  out->set_violated(e.violated);
  out->set_success(e.success);
}

// A channel target gRPC dials without name resolution for IPv4 literals.
std::string ChannelTarget(const std::string& host, int port) {
  const bool ipv4 = !host.empty() && host.find_first_not_of("0123456789.") == std::string::npos;
  if (ipv4) return absl::StrCat("ipv4:", host, ":", port);
  if (host.find(':') != std::string::npos) return absl::StrCat("ipv6:[", host, "]:", port);
  return absl::StrCat("dns:///", host, ":", port);
}

int64_t PointCount(const std::vector<store::MetricPoint>& p) { return static_cast<int64_t>(p.size()); }

}  // namespace

bool IsTransientMetricsStoreError(absl::StatusCode code, bool async_batch) {
  switch (code) {
    case absl::StatusCode::kUnavailable:
    case absl::StatusCode::kDeadlineExceeded:
    case absl::StatusCode::kResourceExhausted:
    case absl::StatusCode::kAborted:
    case absl::StatusCode::kCancelled: return true;
    case absl::StatusCode::kFailedPrecondition: return async_batch;
    default: return false;
  }
}

absl::Status ValidateGrpcMetricsClientOptions(const GrpcMetricsClientOptions& o) {
  std::string host;
  int port = 0;
  COSAFE_RETURN_IF_ERROR(ParseHostPort("GrpcMetricsClientOptions.target", o.target, &host, &port));
  if (port == 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("GrpcMetricsClientOptions.target needs a port >= 1, got '", o.target, "'"));
  }
  if (o.call_deadline_ms < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "GrpcMetricsClientOptions.call_deadline_ms must be >= 1, got ", o.call_deadline_ms));
  }
  if (o.max_queued_batches < 1) {
    return absl::InvalidArgumentError("GrpcMetricsClientOptions.max_queued_batches must be >= 1");
  }
  if (o.max_batches_per_stream < 1) {
    return absl::InvalidArgumentError(
        "GrpcMetricsClientOptions.max_batches_per_stream must be >= 1");
  }
  if (o.max_message_bytes < (2 << 20)) {
    return absl::InvalidArgumentError(
        absl::StrCat("GrpcMetricsClientOptions.max_message_bytes must be >= 2097152, got ",
                     o.max_message_bytes));
  }
  if (o.artifact_chunk_bytes < 1 || o.artifact_chunk_bytes > (1u << 20)) {
    return absl::InvalidArgumentError(
        absl::StrCat("GrpcMetricsClientOptions.artifact_chunk_bytes must be in [1, 1048576], got ",
                     o.artifact_chunk_bytes));
  }
  if (o.max_reconnect_backoff_ms < 100) {
    return absl::InvalidArgumentError(
        absl::StrCat("GrpcMetricsClientOptions.max_reconnect_backoff_ms must be >= 100, got ",
                     o.max_reconnect_backoff_ms));
  }
  if (o.initial_retry_backoff_ms < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("GrpcMetricsClientOptions.initial_retry_backoff_ms must be >= 1, got ",
                     o.initial_retry_backoff_ms));
  }
  if (o.max_retry_backoff_ms < o.initial_retry_backoff_ms) {
    return absl::InvalidArgumentError(absl::StrCat(
        "GrpcMetricsClientOptions.max_retry_backoff_ms must be >= initial_retry_backoff_ms (",
        o.initial_retry_backoff_ms, "), got ", o.max_retry_backoff_ms));
  }
  if (o.retry_budget_ms < 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "GrpcMetricsClientOptions.retry_budget_ms must be >= 0, got ", o.retry_budget_ms));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<GrpcMetricsClient>> GrpcMetricsClient::Create(
    GrpcMetricsClientOptions options) {
  COSAFE_RETURN_IF_ERROR(ValidateGrpcMetricsClientOptions(options));
  std::string host;
  int port = 0;
  COSAFE_RETURN_IF_ERROR(
      ParseHostPort("GrpcMetricsClientOptions.target", options.target, &host, &port));
  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_ENABLE_HTTP_PROXY, 0);
  args.SetMaxReceiveMessageSize(options.max_message_bytes);
  args.SetMaxSendMessageSize(options.max_message_bytes);
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, options.max_reconnect_backoff_ms);
  // The process's client TLS and bearer token (grpc_security.h); plaintext by default.
  std::shared_ptr<grpc::Channel> channel = MakeProcessChannel(ChannelTarget(host, port), args);
  auto client =
      std::unique_ptr<GrpcMetricsClient>(new GrpcMetricsClient(std::move(options), channel));
  client->sender_ = std::thread([c = client.get()] { c->SenderLoop(); });
  return client;
}

GrpcMetricsClient::GrpcMetricsClient(GrpcMetricsClientOptions options,
                                     std::shared_ptr<grpc::Channel> channel)
    : options_(std::move(options)),
      channel_(std::move(channel)),
      stub_(pb::MetricsStore::NewStub(channel_)) {}

GrpcMetricsClient::~GrpcMetricsClient() {
  {
    absl::MutexLock lock(&mu_);
    stopping_ = true;
  }
  if (sender_.joinable()) sender_.join();
}

namespace {

// A context whose deadline is `ms` from now.
std::unique_ptr<grpc::ClientContext> Context(int64_t ms) {
  auto context = std::make_unique<grpc::ClientContext>();
  context->set_deadline(std::chrono::system_clock::now() + std::chrono::milliseconds(ms));
  return context;
}

int64_t MsSince(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now() -
                                                               t)
      .count();
}

}  // namespace

void GrpcMetricsClient::BackOff(int64_t ms) {
  // A store that answered (the channel is up) gets the full wait. A lost
  // connection is watched instead: the wait drives gRPC's reconnection
  // (nothing else polls this channel between attempts, so it would only
  // be noticed by gRPC's 5 s backup poller) and ends as soon as it is back.
  if (channel_->GetState(/*try_to_connect=*/true) == GRPC_CHANNEL_READY) {
    std::this_thread::sleep_for(std::chrono::milliseconds(ms));
    return;
  }
  channel_->WaitForConnected(std::chrono::system_clock::now() + std::chrono::milliseconds(ms));
}

void GrpcMetricsClient::NoteError(const absl::Status& error) {
  absl::MutexLock lock(&mu_);
  stats_.last_error = error;
}

absl::Status GrpcMetricsClient::CallWithRetry(absl::string_view method,
                                              const std::function<grpc::Status()>& call) {
  std::optional<Clock::time_point> first_failure;
  int64_t backoff = options_.initial_retry_backoff_ms;
  int attempts = 0;
  for (;;) {
    ++attempts;
    const absl::Status status = FromGrpc(method, call());
    if (status.ok()) return status;
    NoteError(status);
    if (!first_failure) first_failure = Clock::now();
    const int64_t left = options_.retry_budget_ms - MsSince(*first_failure);
    if (!IsTransientMetricsStoreError(status.code(), /*async_batch=*/false) || left <= 0) {
      if (attempts == 1) return status;
      return absl::Status(status.code(),
                          absl::StrCat(status.message(), " (after ", attempts, " attempts over ",
                                       MsSince(*first_failure), " ms)"));
    }
    BackOff(std::min(backoff, left));
    backoff = std::min(2 * backoff, options_.max_retry_backoff_ms);
    absl::MutexLock lock(&mu_);
    ++stats_.retries;
  }
}

absl::StatusOr<std::string> GrpcMetricsClient::CreateRun(absl::string_view experiment,
                                                         absl::string_view run_name,
                                                         absl::string_view spec, uint64_t seed) {
  pb::GetOrCreateExperimentRequest er;
  er.set_name(std::string(experiment));
  pb::Experiment e;
  COSAFE_RETURN_IF_ERROR(CallWithRetry("GetOrCreateExperiment", [&] {
    return stub_->GetOrCreateExperiment(Context(options_.call_deadline_ms).get(), er, &e);
  }));
  // Not idempotent: sent once, and only on a connected channel, so that a
  // store that is down costs a wait, not a second run.
  if (options_.retry_budget_ms > 0 &&
      channel_->GetState(/*try_to_connect=*/true) != GRPC_CHANNEL_READY &&
      !channel_->WaitForConnected(std::chrono::system_clock::now() +
                                  std::chrono::milliseconds(options_.retry_budget_ms))) {
    const absl::Status down = absl::UnavailableError(
        absl::StrCat("metrics-store CreateRun: not connected to ", options_.target, " within ",
                     options_.retry_budget_ms, " ms (retry_budget_ms); nothing was sent"));
    NoteError(down);
    return down;
  }
  pb::CreateRunRequest rr;
  rr.set_experiment_id(e.experiment_id());
  rr.set_name(std::string(run_name));
  rr.set_spec(std::string(spec));
  rr.set_seed(seed);
  pb::Run run;
  const absl::Status created =
      FromGrpc("CreateRun", stub_->CreateRun(Context(options_.call_deadline_ms).get(), rr, &run));
  if (!created.ok()) {
    NoteError(created);
    return created;
  }
  return run.run_id();
}

absl::Status GrpcMetricsClient::SetRunStatus(absl::string_view run_id, store::RunStatus status,
                                             absl::string_view reason) {
  pb::SetRunStatusRequest r;
  r.set_run_id(std::string(run_id));
  r.set_status(ToProto(status));
  r.set_reason(std::string(reason));
  pb::Run run;
  return CallWithRetry("SetRunStatus", [&] {
    return stub_->SetRunStatus(Context(options_.call_deadline_ms).get(), r, &run);
  });
}

absl::Status GrpcMetricsClient::LogParams(absl::string_view run_id,
                                          const std::map<std::string, std::string>& params) {
  pb::LogParamsRequest r;
  r.set_run_id(std::string(run_id));
  r.mutable_params()->insert(params.begin(), params.end());
  pb::LogParamsResponse out;
  return CallWithRetry("LogParams", [&] {
    return stub_->LogParams(Context(options_.call_deadline_ms).get(), r, &out);
  });
}

absl::Status GrpcMetricsClient::SetTags(absl::string_view run_id,
                                        const std::map<std::string, std::string>& tags) {
  pb::SetTagsRequest r;
  r.set_run_id(std::string(run_id));
  r.mutable_tags()->insert(tags.begin(), tags.end());
  pb::SetTagsResponse out;
  return CallWithRetry("SetTags", [&] {
    return stub_->SetTags(Context(options_.call_deadline_ms).get(), r, &out);
  });
}

absl::Status GrpcMetricsClient::PutTrajectory(absl::string_view run_id,
                                              const store::Trajectory& trajectory) {
  pb::PutTrajectoryRequest r;
  r.set_run_id(std::string(run_id));
  pb::Trajectory* t = r.mutable_trajectory();
  t->set_name(trajectory.name);
  t->set_episode(trajectory.episode);
  t->set_frame_dim(trajectory.frame_dim);
  t->mutable_frames()->Assign(trajectory.frames.begin(), trajectory.frames.end());
  pb::PutTrajectoryResponse out;
  return CallWithRetry("PutTrajectory", [&] {
    return stub_->PutTrajectory(Context(options_.call_deadline_ms).get(), r, &out);
  });
}

absl::Status GrpcMetricsClient::PutArtifact(absl::string_view run_id, absl::string_view name,
                                            absl::string_view mime, absl::string_view bytes) {
  const uint32_t crc = store::Crc32(bytes);
  return CallWithRetry("PutArtifact", [&] {
    auto context = Context(options_.call_deadline_ms);
    pb::ArtifactInfo info;
    std::unique_ptr<grpc::ClientWriter<pb::PutArtifactChunk>> writer =
        stub_->PutArtifact(context.get(), &info);
    size_t offset = 0;
    do {
      pb::PutArtifactChunk chunk;
      if (offset == 0) {
        pb::PutArtifactHeader* h = chunk.mutable_header();
        h->set_run_id(std::string(run_id));
        h->set_name(std::string(name));
        h->set_mime(std::string(mime));
        h->set_size(static_cast<int64_t>(bytes.size()));
        h->set_crc32(crc);
      }
      const size_t n = std::min(options_.artifact_chunk_bytes, bytes.size() - offset);
      chunk.set_data(std::string(bytes.substr(offset, n)));
      offset += n;
      if (!writer->Write(chunk)) break;  // the server ended the call; Finish says why
    } while (offset < bytes.size());
    writer->WritesDone();
    return writer->Finish();
  });
}

absl::Status GrpcMetricsClient::LogMetricsAsync(absl::string_view run_id,
                                                std::vector<store::MetricPoint> points) {
  if (points.empty()) return absl::OkStatus();
  return Enqueue(MetricsBatch{std::string(run_id), std::move(points)});
}

absl::Status GrpcMetricsClient::LogEpisodesAsync(absl::string_view run_id,
                                                 std::vector<store::EpisodeRecord> episodes) {
  if (episodes.empty()) return absl::OkStatus();
  return Enqueue(EpisodesBatch{std::string(run_id), std::move(episodes)});
}

absl::Status GrpcMetricsClient::Enqueue(Batch batch) {
  absl::MutexLock lock(&mu_);
  if (stopping_) return absl::FailedPreconditionError("metrics-store client: stopping");
  const size_t queued = queue_.size() + in_flight_;
  if (queued >= options_.max_queued_batches) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "metrics-store client: ", queued, " batches already queued (max_queued_batches)"));
  }
  queue_.push_back(std::move(batch));
  return absl::OkStatus();
}

absl::Status GrpcMetricsClient::Flush() {
  absl::MutexLock lock(&mu_);
  mu_.Await(absl::Condition(
      +[](GrpcMetricsClient* c)
           ABSL_NO_THREAD_SAFETY_ANALYSIS { return c->queue_.empty() && !c->busy_; },
      this));
  if (points_dropped_ == 0 && episodes_dropped_ == 0) return absl::OkStatus();
  const absl::Status error(
      first_drop_.code(),
      absl::StrCat("metrics-store client: ", points_dropped_, " points and ", episodes_dropped_,
                   " episodes could not be delivered to ", options_.target,
                   " since the previous Flush; first error: ", first_drop_.message()));
  points_dropped_ = 0;
  episodes_dropped_ = 0;
  first_drop_ = absl::OkStatus();
  return error;
}

DeliveryStats GrpcMetricsClient::delivery_stats() const {
  absl::MutexLock lock(&mu_);
  return stats_;
}

void GrpcMetricsClient::CountSent(const Batch& batch) {
  if (const auto* m = std::get_if<MetricsBatch>(&batch)) {
    stats_.points_sent += PointCount(m->points);
  } else {
    stats_.episodes_sent += static_cast<int64_t>(std::get<EpisodesBatch>(batch).episodes.size());
  }
}

void GrpcMetricsClient::Drop(const Batch& batch, const absl::Status& why) {
  if (const auto* m = std::get_if<MetricsBatch>(&batch)) {
    stats_.points_undelivered += PointCount(m->points);
    points_dropped_ += PointCount(m->points);
  } else {
    const auto n = static_cast<int64_t>(std::get<EpisodesBatch>(batch).episodes.size());
    stats_.episodes_undelivered += n;
    episodes_dropped_ += n;
  }
  if (first_drop_.ok()) first_drop_ = why;
}

void GrpcMetricsClient::SenderLoop() {
  int64_t backoff = options_.initial_retry_backoff_ms;
  for (;;) {
    std::vector<Batch> work;
    {
      absl::MutexLock lock(&mu_);
      mu_.Await(absl::Condition(
          +[](GrpcMetricsClient* c)
               ABSL_NO_THREAD_SAFETY_ANALYSIS { return !c->queue_.empty() || c->stopping_; },
          this));
      if (queue_.empty()) return;  // stopping and drained
      // Consecutive metric batches share one stream; an episodes batch goes alone.
      while (!queue_.empty() && work.size() < options_.max_batches_per_stream &&
             std::holds_alternative<MetricsBatch>(queue_.front())) {
        work.push_back(std::move(queue_.front()));
        queue_.pop_front();
      }
      if (work.empty()) {
        work.push_back(std::move(queue_.front()));
        queue_.pop_front();
      }
      in_flight_ = work.size();
      busy_ = true;
    }
    const bool metrics = std::holds_alternative<MetricsBatch>(work.front());
    const SendResult sent =
        metrics ? SendMetrics(work) : SendEpisodes(std::get<EpisodesBatch>(work.front()));
    int64_t wait_ms = 0;
    {
      absl::MutexLock lock(&mu_);
      const size_t committed = std::min(sent.committed, work.size());
      for (size_t i = 0; i < committed; ++i) CountSent(work[i]);
      if (sent.status.ok()) {
        failing_since_.reset();
        backoff = options_.initial_retry_backoff_ms;
      } else {
        stats_.last_error = sent.status;
        if (committed > 0) failing_since_.reset();  // part of the stream got through
        if (!failing_since_) failing_since_ = Clock::now();
        const int64_t left = options_.retry_budget_ms - MsSince(*failing_since_);
        const bool transient =
            IsTransientMetricsStoreError(sent.status.code(), /*async_batch=*/true);
        if (transient && left > 0) {
          // Back to the head of the queue, in order, for a resend.
          for (size_t i = work.size(); i > committed; --i) {
            queue_.push_front(std::move(work[i - 1]));
          }
          ++stats_.retries;
          wait_ms = std::min(backoff, left);
          backoff = std::min(2 * backoff, options_.max_retry_backoff_ms);
        } else if (transient && options_.retry_budget_ms > 0) {
          // The budget is spent: give up on everything queued.
          const absl::Status why(
              sent.status.code(),
              absl::StrCat(sent.status.message(), " (still failing after retry_budget_ms ",
                           options_.retry_budget_ms, "; dropped)"));
          COSAFE_LOG_WARN("metrics-store client: {}", why.ToString());
          for (size_t i = committed; i < work.size(); ++i) Drop(work[i], why);
          for (const Batch& b : queue_) Drop(b, why);
          queue_.clear();
          failing_since_.reset();
          backoff = options_.initial_retry_backoff_ms;
        } else {
          // Permanent (or retries off): drop this batch only; the store
          // answered, so the failures stop counting.
          COSAFE_LOG_WARN("metrics-store client: {} (batch dropped)", sent.status.ToString());
          if (committed < work.size()) Drop(work[committed], sent.status);
          for (size_t i = work.size(); i > committed + 1; --i) {
            queue_.push_front(std::move(work[i - 1]));
          }
          failing_since_.reset();
          backoff = options_.initial_retry_backoff_ms;
        }
      }
      in_flight_ = 0;
      if (wait_ms == 0) busy_ = false;
    }
    if (wait_ms > 0) {
      BackOff(wait_ms);
      absl::MutexLock lock(&mu_);
      busy_ = false;
    }
  }
}

GrpcMetricsClient::SendResult GrpcMetricsClient::SendMetrics(const std::vector<Batch>& batches) {
  auto context = Context(options_.call_deadline_ms);
  pb::LogMetricsResponse response;
  std::unique_ptr<grpc::ClientWriter<pb::MetricBatch>> writer =
      stub_->LogMetrics(context.get(), &response);
  for (const Batch& b : batches) {
    const MetricsBatch& m = std::get<MetricsBatch>(b);
    pb::MetricBatch batch;
    batch.set_run_id(m.run_id);
    for (const store::MetricPoint& p : m.points) {
      pb::MetricPoint* out = batch.add_points();
      out->set_key(p.key);
      out->set_step(p.step);
      out->set_timestamp_ms(p.timestamp_ms);
      out->set_value(p.value);
    }
    if (!writer->Write(batch)) break;  // the server ended the call; Finish says why
  }
  writer->WritesDone();
  const grpc::Status status = writer->Finish();
  if (status.ok()) return {absl::OkStatus(), batches.size()};
  size_t committed = 0;
  const auto& trailers = context->GetServerTrailingMetadata();
  if (auto it = trailers.find(kBatchesWrittenKey); it != trailers.end()) {
    size_t n = 0;
    if (absl::SimpleAtoi(absl::string_view(it->second.data(), it->second.size()), &n)) {
      committed = n;
    }
  }
  return {FromGrpc("LogMetrics", status), committed};
}

GrpcMetricsClient::SendResult GrpcMetricsClient::SendEpisodes(const EpisodesBatch& batch) {
  pb::LogEpisodesRequest r;
  r.set_run_id(batch.run_id);
  for (const store::EpisodeRecord& e : batch.episodes) ToProto(e, r.add_episodes());
  pb::LogEpisodesResponse out;
  const absl::Status status = FromGrpc(
      "LogEpisodes", stub_->LogEpisodes(Context(options_.call_deadline_ms).get(), r, &out));
  return {status, status.ok() ? size_t{1} : size_t{0}};
}

}  // namespace cosafe::services
