#include "services/metrics_store/metrics_store_grpc.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <utility>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "grpcpp/ext/proto_server_reflection_plugin.h"
#include "grpcpp/grpcpp.h"
#include "grpcpp/health_check_service_interface.h"
#include "libs/core/logging.h"
#include "libs/core/status.h"
#include "proto/cosafe/metrics/v1/metrics_service.grpc.pb.h"
#include "services/common/grpc_security.h"
#include "services/common/grpc_server.h"

namespace cosafe::services {
namespace {

namespace pb = cosafe::metrics::v1;

constexpr int kDefaultChunkPoints = 8192;
constexpr int kMaxChunkPoints = 65536;
constexpr int kMaxSliceBytes = 1 << 20;
constexpr int64_t kMaxArtifactBytes = int64_t{256} << 20;

absl::Status Invalid(absl::string_view a, absl::string_view b = "", absl::string_view c = "") {
  return absl::InvalidArgumentError(absl::StrCat(a, b, c));
}

absl::Status RequireRunId(absl::string_view message, const std::string& run_id) {
  if (run_id.empty()) return Invalid(message, ".run_id must not be empty");
  return absl::OkStatus();
}

absl::Status RequireFinite(const std::string& field, double v) {
  if (std::isfinite(v)) return absl::OkStatus();
  return Invalid(field, " must be finite, got ", absl::StrCat(v));
}

absl::Status RequireNonNegative(const std::string& field, int64_t v) {
  if (v >= 0) return absl::OkStatus();
  return Invalid(field, " must be >= 0, got ", absl::StrCat(v));
}

absl::StatusOr<store::RunStatus> FromProto(absl::string_view field, pb::RunStatus s) {
  switch (s) {
    case pb::RUN_STATUS_RUNNING: return store::RunStatus::kRunning;
    case pb::RUN_STATUS_FINISHED: return store::RunStatus::kFinished;
    case pb::RUN_STATUS_FAILED: return store::RunStatus::kFailed;
    case pb::RUN_STATUS_CANCELLED: return store::RunStatus::kCancelled;
    default:
      return Invalid(field, " must be a RunStatus other than UNSPECIFIED, got ",
                     absl::StrCat(static_cast<int>(s)));
  }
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

absl::StatusOr<store::EpisodePhase> FromProto(absl::string_view field, pb::EpisodePhase p) {
  switch (p) {
    case pb::EPISODE_PHASE_TRAIN: return store::EpisodePhase::kTrain;
    case pb::EPISODE_PHASE_EVAL: return store::EpisodePhase::kEval;
    default:
      return Invalid(field, " must be TRAIN or EVAL, got ", absl::StrCat(static_cast<int>(p)));
  }
}

pb::EpisodePhase ToProto(store::EpisodePhase p) {
  return p == store::EpisodePhase::kTrain ? pb::EPISODE_PHASE_TRAIN : pb::EPISODE_PHASE_EVAL;
}

void ToProto(const store::ExperimentRecord& e, pb::Experiment* out) {
  out->set_experiment_id(e.experiment_id);
  out->set_name(e.name);
  out->set_created_ms(e.created_ms);
}

void ToProto(const store::RunRecord& r, pb::Run* out) {
  out->set_run_id(r.run_id);
  out->set_experiment_id(r.experiment_id);
  out->set_experiment_name(r.experiment_name);
  out->set_name(r.name);
  out->set_status(ToProto(r.status));
  out->set_status_reason(r.status_reason);
  out->set_start_time_ms(r.start_time_ms);
  if (r.end_time_ms) out->set_end_time_ms(*r.end_time_ms);
  out->set_spec(r.spec);
  out->set_seed(r.seed);
}

void ToProto(const store::EpisodeRecord& e, pb::Episode* out) {
  out->set_phase(ToProto(e.phase));
  out->set_episode(e.episode);
  out->set_step(e.step);
  out->set_episode_return(e.episode_return);
  out->set_cost(e.cost);
  out->set_length(e.length);
  out->set_violated(e.violated);
  out->set_success(e.success);
}

void ToProto(const store::ArtifactInfo& a, pb::ArtifactInfo* out) {
  out->set_name(a.name);
  out->set_mime(a.mime);
  out->set_size(a.size);
  out->set_crc32(a.crc32);
  out->set_created_ms(a.created_ms);
}

void ToProto(const store::Trajectory& t, pb::Trajectory* out) {
  out->set_name(t.name);
  out->set_episode(t.episode);
  out->set_frame_dim(t.frame_dim);
  out->mutable_frames()->Assign(t.frames.begin(), t.frames.end());
}

absl::StatusOr<std::vector<store::MetricPoint>> PointsOf(const pb::MetricBatch& batch) {
  COSAFE_RETURN_IF_ERROR(RequireRunId("MetricBatch", batch.run_id()));
  std::vector<store::MetricPoint> points;
  points.reserve(static_cast<size_t>(batch.points_size()));
  for (int i = 0; i < batch.points_size(); ++i) {
    const pb::MetricPoint& p = batch.points(i);
    const std::string field = absl::StrCat("MetricBatch.points[", i, "]");
    if (p.key().empty()) return Invalid(field, ".key must not be empty");
    COSAFE_RETURN_IF_ERROR(RequireFinite(absl::StrCat(field, ".value"), p.value()));
    points.push_back({p.key(), p.step(), p.timestamp_ms(), p.value()});
  }
  return points;
}

absl::StatusOr<std::vector<store::EpisodeRecord>> EpisodesOf(const pb::LogEpisodesRequest& r) {
  COSAFE_RETURN_IF_ERROR(RequireRunId("LogEpisodesRequest", r.run_id()));
  std::vector<store::EpisodeRecord> out;
  for (int i = 0; i < r.episodes_size(); ++i) {
    const pb::Episode& e = r.episodes(i);
    const std::string field = absl::StrCat("LogEpisodesRequest.episodes[", i, "]");
    store::EpisodeRecord rec;
    COSAFE_ASSIGN_OR_RETURN(rec.phase, FromProto(absl::StrCat(field, ".phase"), e.phase()));
    COSAFE_RETURN_IF_ERROR(RequireNonNegative(absl::StrCat(field, ".episode"), e.episode()));
    COSAFE_RETURN_IF_ERROR(RequireNonNegative(absl::StrCat(field, ".step"), e.step()));
    COSAFE_RETURN_IF_ERROR(RequireNonNegative(absl::StrCat(field, ".length"), e.length()));
    COSAFE_RETURN_IF_ERROR(
        RequireFinite(absl::StrCat(field, ".episode_return"), e.episode_return()));
    COSAFE_RETURN_IF_ERROR(RequireFinite(absl::StrCat(field, ".cost"), e.cost()));
    rec.episode = e.episode();
    rec.step = e.step();
    rec.episode_return = e.episode_return();
    rec.cost = e.cost();
    rec.length = e.length();
    rec.violated = e.violated();
    rec.success = e.success();
    out.push_back(rec);
  }
  return out;
}

absl::StatusOr<store::Trajectory> TrajectoryOf(const pb::PutTrajectoryRequest& r) {
  COSAFE_RETURN_IF_ERROR(RequireRunId("PutTrajectoryRequest", r.run_id()));
  if (!r.has_trajectory()) return Invalid("PutTrajectoryRequest.trajectory is required");
  const pb::Trajectory& t = r.trajectory();
  if (t.name().empty()) return Invalid("PutTrajectoryRequest.trajectory.name must not be empty");
  COSAFE_RETURN_IF_ERROR(
      RequireNonNegative("PutTrajectoryRequest.trajectory.episode", t.episode()));
  if (t.frame_dim() < 1) {
    return Invalid("PutTrajectoryRequest.trajectory.frame_dim must be >= 1, got ",
                   absl::StrCat(t.frame_dim()));
  }
  if (t.frames_size() % t.frame_dim() != 0) {
    return Invalid("PutTrajectoryRequest.trajectory.frames has ", absl::StrCat(t.frames_size()),
                   absl::StrCat(" values, not a multiple of frame_dim ", t.frame_dim()));
  }
  for (int i = 0; i < t.frames_size(); ++i) {
    COSAFE_RETURN_IF_ERROR(RequireFinite(
        absl::StrCat("PutTrajectoryRequest.trajectory.frames[", i, "]"), t.frames(i)));
  }
  return store::Trajectory{t.name(), t.episode(), t.frame_dim(),
                           std::vector<double>(t.frames().begin(), t.frames().end())};
}

// Appends `series` as chunks of at most `chunk` points; false once the
// client has gone.
bool WriteSeries(const store::MetricSeries& series, size_t chunk,
                 grpc::ServerWriter<pb::MetricSeriesChunk>* writer) {
  for (size_t begin = 0; begin < series.size(); begin += chunk) {
    const size_t end = std::min(series.size(), begin + chunk);
    pb::MetricSeriesChunk out;
    out.set_key(series.key);
    out.mutable_steps()->Assign(series.steps.begin() + static_cast<ptrdiff_t>(begin),
                                series.steps.begin() + static_cast<ptrdiff_t>(end));
    out.mutable_timestamps_ms()->Assign(
        series.timestamps_ms.begin() + static_cast<ptrdiff_t>(begin),
        series.timestamps_ms.begin() + static_cast<ptrdiff_t>(end));
    out.mutable_values()->Assign(series.values.begin() + static_cast<ptrdiff_t>(begin),
                                 series.values.begin() + static_cast<ptrdiff_t>(end));
    if (!writer->Write(out)) return false;
  }
  return true;
}

const grpc::Status kCancelled(grpc::StatusCode::CANCELLED, "metrics-store: call cancelled");

// Storage faults (full disk, read-only file, busy/IO errors) are logged, so
// that the operator sees the cause in the service's log as well as in the
// client's error; request errors (bad fields, unknown runs) are not.
void LogWriteFailure(const absl::Status& s) {
  if (s.code() == absl::StatusCode::kResourceExhausted ||
      s.code() == absl::StatusCode::kFailedPrecondition ||
      s.code() == absl::StatusCode::kUnavailable) {
    COSAFE_LOG_WARN("metrics-store: write refused, data kept as it was: {}", s.ToString());
  }
}

}  // namespace

class MetricsStoreGrpcServer::Handlers final : public pb::MetricsStore::Service {
 public:
  // Writes go to `store`, reads to `reads` (a second connection to the
  // same file, or `store` itself).
  Handlers(store::MetricsStore* store, store::MetricsStore* reads) : store_(store), reads_(reads) {}

  grpc::Status CreateExperiment(grpc::ServerContext*, const pb::CreateExperimentRequest* r,
                                pb::Experiment* out) override {
    if (r->name().empty()) return ToGrpcStatus(Invalid("CreateExperimentRequest.name must not be empty"));
    auto id = store_->CreateExperiment(r->name());
    if (!id.ok()) return ToGrpcStatus(id.status());
    return FillExperiment(r->name(), out);
  }

  grpc::Status GetOrCreateExperiment(grpc::ServerContext*,
                                     const pb::GetOrCreateExperimentRequest* r,
                                     pb::Experiment* out) override {
    if (r->name().empty()) {
      return ToGrpcStatus(Invalid("GetOrCreateExperimentRequest.name must not be empty"));
    }
    auto id = store_->GetOrCreateExperiment(r->name());
    if (!id.ok()) return ToGrpcStatus(id.status());
    return FillExperiment(r->name(), out);
  }

  grpc::Status GetExperiment(grpc::ServerContext*, const pb::GetExperimentRequest* r,
                             pb::Experiment* out) override {
    if (r->name().empty()) return ToGrpcStatus(Invalid("GetExperimentRequest.name must not be empty"));
    return FillExperiment(r->name(), out);
  }

  grpc::Status ListExperiments(grpc::ServerContext*, const pb::ListExperimentsRequest*,
                               pb::ListExperimentsResponse* out) override {
    auto list = reads_->ListExperiments();
    if (!list.ok()) return ToGrpcStatus(list.status());
    for (const auto& e : *list) ToProto(e, out->add_experiments());
    return grpc::Status::OK;
  }

  grpc::Status CreateRun(grpc::ServerContext*, const pb::CreateRunRequest* r,
                         pb::Run* out) override {
    if (r->experiment_id() < 1) {
      return ToGrpcStatus(Invalid("CreateRunRequest.experiment_id must be >= 1, got ",
                            absl::StrCat(r->experiment_id())));
    }
    auto id = store_->CreateRun(r->experiment_id(), r->name(), r->spec(), r->seed());
    if (!id.ok()) return ToGrpcStatus(id.status());
    return FillRun(*id, out);
  }

  grpc::Status SetRunStatus(grpc::ServerContext*, const pb::SetRunStatusRequest* r,
                            pb::Run* out) override {
    if (auto s = RequireRunId("SetRunStatusRequest", r->run_id()); !s.ok()) return ToGrpcStatus(s);
    auto status = FromProto("SetRunStatusRequest.status", r->status());
    if (!status.ok()) return ToGrpcStatus(status.status());
    if (auto s = store_->SetRunStatus(r->run_id(), *status, r->reason()); !s.ok()) return ToGrpcStatus(s);
    return FillRun(r->run_id(), out);
  }

  grpc::Status GetRun(grpc::ServerContext*, const pb::GetRunRequest* r, pb::Run* out) override {
    if (auto s = RequireRunId("GetRunRequest", r->run_id()); !s.ok()) return ToGrpcStatus(s);
    return FillRun(r->run_id(), out);
  }

  grpc::Status ListRuns(grpc::ServerContext*, const pb::ListRunsRequest* r,
                        pb::ListRunsResponse* out) override {
    if (r->limit() < 0) {
      return ToGrpcStatus(Invalid("ListRunsRequest.limit must be >= 0, got ", absl::StrCat(r->limit())));
    }
    store::RunFilter filter;
    if (r->has_experiment_id()) filter.experiment_id = r->experiment_id();
    if (r->status() != pb::RUN_STATUS_UNSPECIFIED) {
      auto status = FromProto("ListRunsRequest.status", r->status());
      if (!status.ok()) return ToGrpcStatus(status.status());
      filter.status = *status;
    }
    filter.limit = r->limit();
    filter.include_spec = r->include_spec();
    auto runs = reads_->ListRuns(filter);
    if (!runs.ok()) return ToGrpcStatus(runs.status());
    for (const auto& run : *runs) ToProto(run, out->add_runs());
    return grpc::Status::OK;
  }

  grpc::Status LogParams(grpc::ServerContext*, const pb::LogParamsRequest* r,
                         pb::LogParamsResponse*) override {
    if (auto s = RequireRunId("LogParamsRequest", r->run_id()); !s.ok()) return ToGrpcStatus(s);
    return ToGrpcStatus(store_->LogParams(r->run_id(), {r->params().begin(), r->params().end()}));
  }

  grpc::Status GetParams(grpc::ServerContext*, const pb::GetParamsRequest* r,
                         pb::GetParamsResponse* out) override {
    if (auto s = RequireRunId("GetParamsRequest", r->run_id()); !s.ok()) return ToGrpcStatus(s);
    auto params = reads_->GetParams(r->run_id());
    if (!params.ok()) return ToGrpcStatus(params.status());
    out->mutable_params()->insert(params->begin(), params->end());
    return grpc::Status::OK;
  }

  grpc::Status SetTags(grpc::ServerContext*, const pb::SetTagsRequest* r,
                       pb::SetTagsResponse*) override {
    if (auto s = RequireRunId("SetTagsRequest", r->run_id()); !s.ok()) return ToGrpcStatus(s);
    return ToGrpcStatus(store_->SetTags(r->run_id(), {r->tags().begin(), r->tags().end()}));
  }

  grpc::Status GetTags(grpc::ServerContext*, const pb::GetTagsRequest* r,
                       pb::GetTagsResponse* out) override {
    if (auto s = RequireRunId("GetTagsRequest", r->run_id()); !s.ok()) return ToGrpcStatus(s);
    auto tags = reads_->GetTags(r->run_id());
    if (!tags.ok()) return ToGrpcStatus(tags.status());
    out->mutable_tags()->insert(tags->begin(), tags->end());
    return grpc::Status::OK;
  }

  grpc::Status LogMetrics(grpc::ServerContext* context, grpc::ServerReader<pb::MetricBatch>* reader,
                          pb::LogMetricsResponse* out) override {
    pb::MetricBatch batch;
    // On an error the client learns from the trailers which batches are
    // already committed (it resends or counts only the rest).
    const auto fail = [&](grpc::Status status) {
      context->AddTrailingMetadata(kBatchesWrittenKey, absl::StrCat(out->batches_written()));
      return status;
    };
    while (reader->Read(&batch)) {
      auto points = PointsOf(batch);
      if (!points.ok()) return fail(ToGrpcStatus(points.status()));
      if (context->IsCancelled()) return fail(kCancelled);
      if (auto s = store_->LogMetrics(batch.run_id(), *points); !s.ok()) {
        LogWriteFailure(s);
        return fail(ToGrpcStatus(s));
      }
      out->set_points_written(out->points_written() + static_cast<int64_t>(points->size()));
      out->set_batches_written(out->batches_written() + 1);
    }
    if (context->IsCancelled()) return fail(kCancelled);
    return grpc::Status::OK;
  }

  grpc::Status MetricKeys(grpc::ServerContext*, const pb::MetricKeysRequest* r,
                          pb::MetricKeysResponse* out) override {
    if (auto s = RequireRunId("MetricKeysRequest", r->run_id()); !s.ok()) return ToGrpcStatus(s);
    auto keys = reads_->MetricKeys(r->run_id());
    if (!keys.ok()) return ToGrpcStatus(keys.status());
    for (auto& k : *keys) out->add_keys(std::move(k));
    return grpc::Status::OK;
  }

  grpc::Status QueryMetrics(grpc::ServerContext* context, const pb::QueryMetricsRequest* r,
                            grpc::ServerWriter<pb::MetricSeriesChunk>* writer) override {
    if (auto s = RequireRunId("QueryMetricsRequest", r->run_id()); !s.ok()) return ToGrpcStatus(s);
    store::StepRange range;
    if (r->has_min_step()) range.min_step = r->min_step();
    if (r->has_max_step()) range.max_step = r->max_step();
    if (range.max_step < range.min_step) {
      return ToGrpcStatus(Invalid("QueryMetricsRequest.max_step must be >= min_step, got ",
                            absl::StrCat(range.max_step, " < ", range.min_step)));
    }
    if (r->max_points_per_chunk() < 0) {
      return ToGrpcStatus(Invalid("QueryMetricsRequest.max_points_per_chunk must be >= 0, got ",
                            absl::StrCat(r->max_points_per_chunk())));
    }
    const size_t chunk = static_cast<size_t>(
        r->max_points_per_chunk() == 0 ? kDefaultChunkPoints
                                       : std::min(r->max_points_per_chunk(), kMaxChunkPoints));
    std::vector<std::string> keys;
    if (r->key().empty()) {
      auto all = reads_->MetricKeys(r->run_id());
      if (!all.ok()) return ToGrpcStatus(all.status());
      keys = std::move(*all);
    } else {
      keys.push_back(r->key());
    }
    for (const std::string& key : keys) {
      auto series = reads_->QueryMetrics(r->run_id(), key, range);
      if (!series.ok()) return ToGrpcStatus(series.status());
      if (!WriteSeries(*series, chunk, writer) || context->IsCancelled()) return kCancelled;
    }
    return grpc::Status::OK;
  }

  grpc::Status LatestMetric(grpc::ServerContext*, const pb::LatestMetricRequest* r,
                            pb::MetricPoint* out) override {
    if (auto s = RequireRunId("LatestMetricRequest", r->run_id()); !s.ok()) return ToGrpcStatus(s);
    if (r->key().empty()) return ToGrpcStatus(Invalid("LatestMetricRequest.key must not be empty"));
    auto p = reads_->LatestMetric(r->run_id(), r->key());
    if (!p.ok()) return ToGrpcStatus(p.status());
    out->set_key(p->key);
    out->set_step(p->step);
    out->set_timestamp_ms(p->timestamp_ms);
    out->set_value(p->value);
    return grpc::Status::OK;
  }

  grpc::Status LogEpisodes(grpc::ServerContext*, const pb::LogEpisodesRequest* r,
                           pb::LogEpisodesResponse* out) override {
    auto episodes = EpisodesOf(*r);
    if (!episodes.ok()) return ToGrpcStatus(episodes.status());
    if (auto s = store_->LogEpisodes(r->run_id(), *episodes); !s.ok()) {
      LogWriteFailure(s);
      return ToGrpcStatus(s);
    }
    out->set_episodes_written(static_cast<int64_t>(episodes->size()));
    return grpc::Status::OK;
  }

  grpc::Status GetEpisodes(grpc::ServerContext*, const pb::GetEpisodesRequest* r,
                           pb::GetEpisodesResponse* out) override {
    if (auto s = RequireRunId("GetEpisodesRequest", r->run_id()); !s.ok()) return ToGrpcStatus(s);
    auto phase = FromProto("GetEpisodesRequest.phase", r->phase());
    if (!phase.ok()) return ToGrpcStatus(phase.status());
    auto episodes = reads_->GetEpisodes(r->run_id(), *phase);
    if (!episodes.ok()) return ToGrpcStatus(episodes.status());
    for (const auto& e : *episodes) ToProto(e, out->add_episodes());
    return grpc::Status::OK;
  }

  grpc::Status PutTrajectory(grpc::ServerContext*, const pb::PutTrajectoryRequest* r,
                             pb::PutTrajectoryResponse*) override {
    auto t = TrajectoryOf(*r);
    if (!t.ok()) return ToGrpcStatus(t.status());
    return ToGrpcStatus(store_->PutTrajectory(r->run_id(), *t));
  }

  grpc::Status GetTrajectories(grpc::ServerContext* context, const pb::GetTrajectoriesRequest* r,
                               grpc::ServerWriter<pb::Trajectory>* writer) override {
    if (auto s = RequireRunId("GetTrajectoriesRequest", r->run_id()); !s.ok()) return ToGrpcStatus(s);
    if (r->has_episode() && r->name().empty()) {
      return ToGrpcStatus(Invalid("GetTrajectoriesRequest.episode needs GetTrajectoriesRequest.name"));
    }
    auto all = reads_->GetTrajectories(r->run_id());
    if (!all.ok()) return ToGrpcStatus(all.status());
    for (const store::Trajectory& t : *all) {
      if (!r->name().empty() && t.name != r->name()) continue;
      if (r->has_episode() && t.episode != r->episode()) continue;
      pb::Trajectory out;
      ToProto(t, &out);
      if (!writer->Write(out) || context->IsCancelled()) return kCancelled;
    }
    return grpc::Status::OK;
  }

  grpc::Status PutArtifact(grpc::ServerContext* context,
                           grpc::ServerReader<pb::PutArtifactChunk>* reader,
                           pb::ArtifactInfo* out) override {
    pb::PutArtifactChunk chunk;
    if (!reader->Read(&chunk)) {
      if (context->IsCancelled()) return kCancelled;
      return ToGrpcStatus(Invalid("PutArtifactChunk.header is required on the first chunk"));
    }
    if (!chunk.has_header()) {
      return ToGrpcStatus(Invalid("PutArtifactChunk.header is required on the first chunk"));
    }
    const pb::PutArtifactHeader header = chunk.header();
    if (auto s = RequireRunId("PutArtifactHeader", header.run_id()); !s.ok()) return ToGrpcStatus(s);
    if (header.name().empty()) return ToGrpcStatus(Invalid("PutArtifactHeader.name must not be empty"));
    if (header.size() < 0 || header.size() > kMaxArtifactBytes) {
      return ToGrpcStatus(Invalid("PutArtifactHeader.size must be in [0, 268435456], got ",
                            absl::StrCat(header.size())));
    }
    std::string bytes;
    bytes.reserve(static_cast<size_t>(std::min<int64_t>(header.size(), 16 << 20)));
    int64_t index = 0;
    do {
      if (index > 0 && chunk.has_header()) {
        return ToGrpcStatus(
            Invalid("PutArtifactChunk.header is only valid on the first chunk, got it on ",
                    absl::StrCat("chunk ", index)));
      }
      if (chunk.data().size() > static_cast<size_t>(kMaxSliceBytes)) {
        return ToGrpcStatus(Invalid("PutArtifactChunk.data must be at most 1048576 bytes, got ",
                              absl::StrCat(chunk.data().size(), " in chunk ", index)));
      }
      if (static_cast<int64_t>(bytes.size() + chunk.data().size()) > header.size()) {
        return ToGrpcStatus(Invalid("PutArtifactChunk.data exceeds PutArtifactHeader.size ",
                              absl::StrCat(header.size())));
      }
      bytes.append(chunk.data());
      ++index;
    } while (reader->Read(&chunk));
    if (context->IsCancelled()) return kCancelled;
    if (static_cast<int64_t>(bytes.size()) != header.size()) {
      return ToGrpcStatus(Invalid("PutArtifactHeader.size is ", absl::StrCat(header.size()),
                            absl::StrCat(" but the stream carried ", bytes.size(), " bytes")));
    }
    if (header.has_crc32() && store::Crc32(bytes) != header.crc32()) {
      return ToGrpcStatus(absl::DataLossError(absl::StrCat("PutArtifactHeader.crc32 ", header.crc32(),
                                                     " does not match the received bytes (",
                                                     store::Crc32(bytes), ")")));
    }
    if (auto s = store_->PutArtifact(header.run_id(), header.name(), header.mime(), bytes);
        !s.ok()) {
      return ToGrpcStatus(s);
    }
    auto list = reads_->ListArtifacts(header.run_id());
    if (!list.ok()) return ToGrpcStatus(list.status());
    for (const auto& info : *list) {
      if (info.name == header.name()) ToProto(info, out);
    }
    return grpc::Status::OK;
  }

  grpc::Status GetArtifact(grpc::ServerContext* context, const pb::GetArtifactRequest* r,
                           grpc::ServerWriter<pb::GetArtifactChunk>* writer) override {
    if (auto s = RequireRunId("GetArtifactRequest", r->run_id()); !s.ok()) return ToGrpcStatus(s);
    if (r->name().empty()) return ToGrpcStatus(Invalid("GetArtifactRequest.name must not be empty"));
    if (r->max_chunk_bytes() < 0 || r->max_chunk_bytes() > kMaxSliceBytes) {
      return ToGrpcStatus(Invalid("GetArtifactRequest.max_chunk_bytes must be in [0, 1048576], got ",
                            absl::StrCat(r->max_chunk_bytes())));
    }
    const size_t slice =
        static_cast<size_t>(r->max_chunk_bytes() == 0 ? kMaxSliceBytes : r->max_chunk_bytes());
    auto artifact = reads_->GetArtifact(r->run_id(), r->name());
    if (!artifact.ok()) return ToGrpcStatus(artifact.status());
    const std::string& bytes = artifact->bytes;
    size_t offset = 0;
    do {
      pb::GetArtifactChunk chunk;
      if (offset == 0) ToProto(artifact->info, chunk.mutable_info());
      chunk.set_offset(static_cast<int64_t>(offset));
      const size_t n = std::min(slice, bytes.size() - offset);
      chunk.set_data(bytes.substr(offset, n));
      offset += n;
      if (!writer->Write(chunk) || context->IsCancelled()) return kCancelled;
    } while (offset < bytes.size());
    return grpc::Status::OK;
  }

  grpc::Status ListArtifacts(grpc::ServerContext*, const pb::ListArtifactsRequest* r,
                             pb::ListArtifactsResponse* out) override {
    if (auto s = RequireRunId("ListArtifactsRequest", r->run_id()); !s.ok()) return ToGrpcStatus(s);
    auto list = reads_->ListArtifacts(r->run_id());
    if (!list.ok()) return ToGrpcStatus(list.status());
    for (const auto& info : *list) ToProto(info, out->add_artifacts());
    return grpc::Status::OK;
  }

 private:
  grpc::Status FillExperiment(const std::string& name, pb::Experiment* out) {
    auto e = reads_->GetExperiment(name);
    if (!e.ok()) return ToGrpcStatus(e.status());
    ToProto(*e, out);
    return grpc::Status::OK;
  }

  grpc::Status FillRun(const std::string& run_id, pb::Run* out) {
    auto run = reads_->GetRun(run_id);
    if (!run.ok()) return ToGrpcStatus(run.status());
    ToProto(*run, out);
    return grpc::Status::OK;
  }

  store::MetricsStore* const store_;
  store::MetricsStore* const reads_;
};

absl::Status ParseHostPort(absl::string_view field, absl::string_view address, std::string* host,
                           int* port) {
  const size_t colon = address.rfind(':');
  if (colon == absl::string_view::npos || colon == 0) {
    return Invalid(field, absl::StrCat(" must be HOST:PORT, got '", address, "'"));
  }
  absl::string_view h = address.substr(0, colon);
  if (h.front() == '[' && h.back() == ']') h = h.substr(1, h.size() - 2);
  int p = -1;
  if (h.empty() || !absl::SimpleAtoi(address.substr(colon + 1), &p) || p < 0 || p > 65535) {
    return Invalid(field,
                   absl::StrCat(" must be HOST:PORT with PORT in [0, 65535], got '", address, "'"));
  }
  *host = std::string(h);
  *port = p;
  return absl::OkStatus();
}

absl::Status ValidateMetricsStoreGrpcOptions(const MetricsStoreGrpcOptions& o) {
  std::string host;
  int port = 0;
  COSAFE_RETURN_IF_ERROR(ParseHostPort("MetricsStoreGrpcOptions.listen", o.listen, &host, &port));
  if (o.max_message_bytes < (2 << 20)) {
    return Invalid("MetricsStoreGrpcOptions.max_message_bytes must be >= 2097152, got ",
                   absl::StrCat(o.max_message_bytes));
  }
  if (o.shutdown_grace_ms < 0) {
    return Invalid("MetricsStoreGrpcOptions.shutdown_grace_ms must be >= 0, got ",
                   absl::StrCat(o.shutdown_grace_ms));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<MetricsStoreGrpcServer>> MetricsStoreGrpcServer::Create(
    MetricsStoreService* service, MetricsStoreGrpcOptions options) {
  if (service == nullptr) return Invalid("MetricsStoreGrpcServer needs a MetricsStoreService");
  COSAFE_RETURN_IF_ERROR(ValidateMetricsStoreGrpcOptions(options));
  std::string host;
  int port = 0;
  COSAFE_RETURN_IF_ERROR(
      ParseHostPort("MetricsStoreGrpcOptions.listen", options.listen, &host, &port));
  return std::unique_ptr<MetricsStoreGrpcServer>(
      new MetricsStoreGrpcServer(service, std::move(options), std::move(host)));
}

namespace {

// A read-only connection to the store's file, so that queries run beside
// the writes (WAL: readers see the last commit and never wait for a
// writer) instead of queueing behind them on the one write connection;
// null (reads share the write connection) for an in-memory store or when
// it cannot be opened.
std::unique_ptr<store::MetricsStore> OpenReadConnection(store::MetricsStore& writes) {
  const std::string& path = writes.path();
  if (path.empty() || path == ":memory:" || path.rfind("file:", 0) == 0) return nullptr;
  store::StoreOptions options;
  options.read_only = true;
  auto reads = store::MetricsStore::Open(path, options);
  if (!reads.ok()) {
    COSAFE_LOG_WARN("metrics-store gRPC: reads share the write connection ({})",
                    reads.status().ToString());
    return nullptr;
  }
  return std::move(*reads);
}

}  // namespace

MetricsStoreGrpcServer::MetricsStoreGrpcServer(MetricsStoreService* service,
                                               MetricsStoreGrpcOptions options, std::string host)
    : service_(service),
      options_(std::move(options)),
      host_(std::move(host)),
      read_store_(OpenReadConnection(service_->store())),
      handlers_(std::make_unique<Handlers>(
          &service_->store(), read_store_ ? read_store_.get() : &service_->store())) {}

MetricsStoreGrpcServer::~MetricsStoreGrpcServer() { Stop(); }

absl::Status MetricsStoreGrpcServer::Start() {
  if (server_ || stopped_)
    return absl::FailedPreconditionError("metrics-store gRPC: already started");
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  // TLS, client certificates and the bearer-token check of the process's
  // --tls-* / --token-file flags (grpc_security.h); loopback plaintext by default.
  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> credentials =
      ServerCredentialsFor(options_.listen, ProcessGrpcSecurity());
  if (!credentials.ok()) return credentials.status();
  grpc::ServerBuilder builder;
  int bound = 0;
  builder.AddListeningPort(options_.listen, *credentials, &bound);
  builder.SetMaxReceiveMessageSize(options_.max_message_bytes);
  builder.SetMaxSendMessageSize(options_.max_message_bytes);
  builder.RegisterService(handlers_.get());
  server_ = builder.BuildAndStart();
  if (!server_ || bound == 0) {
    server_.reset();
    return absl::UnavailableError(
        absl::StrCat("metrics-store gRPC: cannot bind ", options_.listen));
  }
  port_ = bound;
  server_->GetHealthCheckService()->SetServingStatus(
      cosafe::metrics::v1::MetricsStore::service_full_name(), true);
  COSAFE_LOG_INFO("{}: serving {} on {}", service_->name(),
                  cosafe::metrics::v1::MetricsStore::service_full_name(), address());
  return absl::OkStatus();
}

void MetricsStoreGrpcServer::Stop() {
  if (stopped_ || !server_) {
    stopped_ = true;
    return;
  }
  stopped_ = true;
  server_->GetHealthCheckService()->SetServingStatus(false);
  server_->Shutdown(std::chrono::system_clock::now() +
                    std::chrono::milliseconds(options_.shutdown_grace_ms));
  server_->Wait();
}

void MetricsStoreGrpcServer::Wait() {
  if (server_) server_->Wait();
}

std::string MetricsStoreGrpcServer::address() const {
  const bool v6 = host_.find(':') != std::string::npos;
  return v6 ? absl::StrCat("[", host_, "]:", port_) : absl::StrCat(host_, ":", port_);
}

}  // namespace cosafe::services
