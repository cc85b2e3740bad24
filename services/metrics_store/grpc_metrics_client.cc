#include "services/metrics_store/grpc_metrics_client.h"

#include <algorithm>
#include <chrono>
#include <optional>
#include <utility>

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

}  // namespace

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

}  // namespace

absl::StatusOr<std::string> GrpcMetricsClient::CreateRun(absl::string_view experiment,
                                                         absl::string_view run_name,
                                                         absl::string_view spec, uint64_t seed) {
  pb::GetOrCreateExperimentRequest er;
  er.set_name(std::string(experiment));
  pb::Experiment e;
  COSAFE_RETURN_IF_ERROR(
      FromGrpc("GetOrCreateExperiment",
               stub_->GetOrCreateExperiment(Context(options_.call_deadline_ms).get(), er, &e)));
  pb::CreateRunRequest rr;
  rr.set_experiment_id(e.experiment_id());
  rr.set_name(std::string(run_name));
  rr.set_spec(std::string(spec));
  rr.set_seed(seed);
  pb::Run run;
  COSAFE_RETURN_IF_ERROR(
      FromGrpc("CreateRun", stub_->CreateRun(Context(options_.call_deadline_ms).get(), rr, &run)));
  return run.run_id();
}

absl::Status GrpcMetricsClient::SetRunStatus(absl::string_view run_id, store::RunStatus status,
                                             absl::string_view reason) {
  pb::SetRunStatusRequest r;
  r.set_run_id(std::string(run_id));
  r.set_status(ToProto(status));
  r.set_reason(std::string(reason));
  pb::Run run;
  return FromGrpc("SetRunStatus",
                  stub_->SetRunStatus(Context(options_.call_deadline_ms).get(), r, &run));
}

absl::Status GrpcMetricsClient::LogParams(absl::string_view run_id,
                                          const std::map<std::string, std::string>& params) {
  pb::LogParamsRequest r;
  r.set_run_id(std::string(run_id));
  r.mutable_params()->insert(params.begin(), params.end());
  pb::LogParamsResponse out;
  return FromGrpc("LogParams", stub_->LogParams(Context(options_.call_deadline_ms).get(), r, &out));
}

absl::Status GrpcMetricsClient::SetTags(absl::string_view run_id,
                                        const std::map<std::string, std::string>& tags) {
  pb::SetTagsRequest r;
  r.set_run_id(std::string(run_id));
  r.mutable_tags()->insert(tags.begin(), tags.end());
  pb::SetTagsResponse out;
  return FromGrpc("SetTags", stub_->SetTags(Context(options_.call_deadline_ms).get(), r, &out));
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
  return FromGrpc("PutTrajectory",
                  stub_->PutTrajectory(Context(options_.call_deadline_ms).get(), r, &out));
}

absl::Status GrpcMetricsClient::PutArtifact(absl::string_view run_id, absl::string_view name,
                                            absl::string_view mime, absl::string_view bytes) {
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
      h->set_crc32(store::Crc32(bytes));
    }
    const size_t n = std::min(options_.artifact_chunk_bytes, bytes.size() - offset);
    chunk.set_data(std::string(bytes.substr(offset, n)));
    offset += n;
    if (!writer->Write(chunk)) break;  // the server ended the call; Finish says why
  } while (offset < bytes.size());
  writer->WritesDone();
  return FromGrpc("PutArtifact", writer->Finish());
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
  if (queue_.size() >= options_.max_queued_batches) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "metrics-store client: ", queue_.size(), " batches already queued (max_queued_batches)"));
  }
  queue_.push_back(std::move(batch));
  return absl::OkStatus();
}

absl::Status GrpcMetricsClient::Flush() {
  absl::MutexLock lock(&mu_);
  mu_.Await(absl::Condition(
      +[](GrpcMetricsClient* c)
           ABSL_NO_THREAD_SAFETY_ANALYSIS { return c->queue_.empty() && !c->in_flight_; },
      this));
  absl::Status error = std::move(first_error_);
  first_error_ = absl::OkStatus();
  return error;
}

void GrpcMetricsClient::SenderLoop() {
  for (;;) {
    std::vector<MetricsBatch> metrics;
    std::optional<EpisodesBatch> episodes;
    {
      absl::MutexLock lock(&mu_);
      mu_.Await(absl::Condition(
          +[](GrpcMetricsClient* c)
               ABSL_NO_THREAD_SAFETY_ANALYSIS { return !c->queue_.empty() || c->stopping_; },
          this));
      if (queue_.empty()) return;  // stopping and drained
      // Consecutive metric batches share one stream; an episodes batch goes alone.
      while (!queue_.empty() && metrics.size() < options_.max_batches_per_stream) {
        auto* m = std::get_if<MetricsBatch>(&queue_.front());
        if (m == nullptr) break;
        metrics.push_back(std::move(*m));
        queue_.pop_front();
      }
      if (metrics.empty()) {
        episodes = std::move(std::get<EpisodesBatch>(queue_.front()));
        queue_.pop_front();
      }
      in_flight_ = true;
    }
    const absl::Status status =
        metrics.empty() ? SendEpisodes(*episodes) : SendMetrics(std::move(metrics));
    if (!status.ok()) COSAFE_LOG_WARN("metrics-store client: {}", status.ToString());
    absl::MutexLock lock(&mu_);
    in_flight_ = false;
    if (!status.ok() && first_error_.ok()) first_error_ = status;
  }
}

absl::Status GrpcMetricsClient::SendMetrics(std::vector<MetricsBatch> batches) {
  auto context = Context(options_.call_deadline_ms);
  pb::LogMetricsResponse response;
  std::unique_ptr<grpc::ClientWriter<pb::MetricBatch>> writer =
      stub_->LogMetrics(context.get(), &response);
  for (MetricsBatch& b : batches) {
    pb::MetricBatch batch;
    batch.set_run_id(std::move(b.run_id));
    for (store::MetricPoint& p : b.points) {
      pb::MetricPoint* out = batch.add_points();
      out->set_key(std::move(p.key));
      out->set_step(p.step);
      out->set_timestamp_ms(p.timestamp_ms);
      out->set_value(p.value);
    }
    if (!writer->Write(batch)) break;  // the server ended the call; Finish says why
  }
  writer->WritesDone();
  return FromGrpc("LogMetrics", writer->Finish());
}

absl::Status GrpcMetricsClient::SendEpisodes(const EpisodesBatch& batch) {
  pb::LogEpisodesRequest r;
  r.set_run_id(batch.run_id);
  for (const store::EpisodeRecord& e : batch.episodes) ToProto(e, r.add_episodes());
  pb::LogEpisodesResponse out;
  return FromGrpc("LogEpisodes",
                  stub_->LogEpisodes(Context(options_.call_deadline_ms).get(), r, &out));
}

}  // namespace cosafe::services
