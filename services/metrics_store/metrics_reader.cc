#include "services/metrics_store/metrics_reader.h"

#include <chrono>
#include <limits>
#include <utility>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "grpcpp/grpcpp.h"
#include "libs/core/status.h"
#include "proto/cosafe/metrics/v1/metrics_service.grpc.pb.h"
#include "services/common/grpc_security.h"
#include "services/common/grpc_server.h"

namespace cosafe::services {

// ---------------------------------------------------------------------------
// StoreMetricsReader: forwards.

StoreMetricsReader::StoreMetricsReader(store::MetricsStore* store) : store_(store) {}

StoreMetricsReader::StoreMetricsReader(std::unique_ptr<store::MetricsStore> store)
    : owned_(std::move(store)), store_(owned_.get()) {}

const std::string& StoreMetricsReader::source() const { return store_->path(); }

absl::StatusOr<store::ExperimentRecord> StoreMetricsReader::GetExperiment(absl::string_view name) {
  return store_->GetExperiment(name);
}
absl::StatusOr<std::vector<store::ExperimentRecord>> StoreMetricsReader::ListExperiments() {
  return store_->ListExperiments();
}
absl::StatusOr<store::RunRecord> StoreMetricsReader::GetRun(absl::string_view run_id) {
  return store_->GetRun(run_id);
}
absl::StatusOr<std::vector<store::RunRecord>> StoreMetricsReader::ListRuns(
    const store::RunFilter& filter) {
  return store_->ListRuns(filter);
}
absl::StatusOr<std::map<std::string, std::string>> StoreMetricsReader::GetParams(
    absl::string_view run_id) {
  return store_->GetParams(run_id);
}
absl::StatusOr<std::map<std::string, std::string>> StoreMetricsReader::GetTags(
    absl::string_view run_id) {
  return store_->GetTags(run_id);
}
absl::StatusOr<std::vector<std::string>> StoreMetricsReader::MetricKeys(absl::string_view run_id) {
  return store_->MetricKeys(run_id);
}
absl::StatusOr<store::MetricSeries> StoreMetricsReader::QueryMetrics(absl::string_view run_id,
                                                                     absl::string_view key,
                                                                     store::StepRange range) {
  return store_->QueryMetrics(run_id, key, range);
}
absl::StatusOr<std::vector<store::MetricSeries>> StoreMetricsReader::QueryRunMetrics(
    absl::string_view run_id) {
  return store_->QueryRunMetrics(run_id);
}
absl::StatusOr<store::MetricPoint> StoreMetricsReader::LatestMetric(absl::string_view run_id,
                                                                    absl::string_view key) {
  return store_->LatestMetric(run_id, key);
}
absl::StatusOr<std::vector<store::EpisodeRecord>> StoreMetricsReader::GetEpisodes(
    absl::string_view run_id, store::EpisodePhase phase) {
  return store_->GetEpisodes(run_id, phase);
}
absl::StatusOr<std::vector<store::Trajectory>> StoreMetricsReader::GetTrajectories(
    absl::string_view run_id) {
  return store_->GetTrajectories(run_id);
}
absl::StatusOr<store::Artifact> StoreMetricsReader::GetArtifact(absl::string_view run_id,
                                                                absl::string_view name) {
  return store_->GetArtifact(run_id, name);
}
absl::StatusOr<std::vector<store::ArtifactInfo>> StoreMetricsReader::ListArtifacts(
    absl::string_view run_id) {
  return store_->ListArtifacts(run_id);
}

// ---------------------------------------------------------------------------
// GrpcMetricsReader.

namespace {

namespace pb = cosafe::metrics::v1;

// HOST and PORT of "HOST:PORT" ("[v6]:PORT" accepted), PORT 1..65535.
absl::Status SplitTarget(absl::string_view target, std::string* host, int* port) {
  const size_t colon = target.rfind(':');
  absl::string_view h = colon == absl::string_view::npos ? "" : target.substr(0, colon);
  if (h.size() >= 2 && h.front() == '[' && h.back() == ']') h = h.substr(1, h.size() - 2);
  int p = 0;
  if (h.empty() || !absl::SimpleAtoi(target.substr(colon + 1), &p) || p < 1 || p > 65535) {
    return absl::InvalidArgumentError(absl::StrCat(
        "GrpcMetricsReaderOptions.target must be HOST:PORT with PORT in [1, 65535], got '",
        target, "'"));
  }
  *host = std::string(h);
  *port = p;
  return absl::OkStatus();
}

// A channel target gRPC dials without name resolution for IP literals.
std::string ChannelTarget(const std::string& host, int port) {
  const bool ipv4 = host.find_first_not_of("0123456789.") == std::string::npos;
  if (ipv4) return absl::StrCat("ipv4:", host, ":", port);
  if (host.find(':') != std::string::npos) return absl::StrCat("ipv6:[", host, "]:", port);
  return absl::StrCat("dns:///", host, ":", port);
}

store::RunStatus FromProto(pb::RunStatus s) {
  switch (s) {
    case pb::RUN_STATUS_FINISHED: return store::RunStatus::kFinished;
    case pb::RUN_STATUS_FAILED: return store::RunStatus::kFailed;
    case pb::RUN_STATUS_CANCELLED: return store::RunStatus::kCancelled;
    default: return store::RunStatus::kRunning;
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

store::ExperimentRecord FromProto(const pb::Experiment& e) {
  return {e.experiment_id(), e.name(), e.created_ms()};
}

store::RunRecord FromProto(const pb::Run& r) {
  store::RunRecord out;
  out.run_id = r.run_id();
  out.experiment_id = r.experiment_id();
  out.experiment_name = r.experiment_name();
  out.name = r.name();
  out.status = FromProto(r.status());
  out.status_reason = r.status_reason();
  out.start_time_ms = r.start_time_ms();
  if (r.has_end_time_ms()) out.end_time_ms = r.end_time_ms();
  out.spec = r.spec();
  out.seed = r.seed();
  return out;
}

store::ArtifactInfo FromProto(const pb::ArtifactInfo& a) {
  return {a.name(), a.mime(), a.size(), a.crc32(), a.created_ms()};
}

}  // namespace

class GrpcMetricsReader::Impl {
 public:
  Impl(std::string target, std::shared_ptr<grpc::Channel> channel, int64_t deadline_ms)
      : target_(std::move(target)),
        channel_(std::move(channel)),
        stub_(pb::MetricsStore::NewStub(channel_)),
        deadline_ms_(deadline_ms) {}

  // A context whose deadline is the call deadline from now.
  std::unique_ptr<grpc::ClientContext> Context() const {
    auto context = std::make_unique<grpc::ClientContext>();
    context->set_deadline(std::chrono::system_clock::now() +
                          std::chrono::milliseconds(deadline_ms_));
    return context;
  }

  // The status with its gRPC code, naming the method and the server.
  absl::Status FromGrpc(absl::string_view method, const grpc::Status& s) const {
    return FromGrpcStatus(s, absl::StrCat("metrics-store ", method, " at ", target_));
  }

  // One unary call: `(stub.*method)(context, request, &response)`.
  template <typename Request, typename Response, typename Method>
  absl::Status Call(absl::string_view name, Method method, const Request& request,
                    Response* response) const {
    auto context = Context();
    return FromGrpc(name, ((*stub_).*method)(context.get(), request, response));
  }

  pb::MetricsStore::Stub& stub() { return *stub_; }

 private:
  const std::string target_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<pb::MetricsStore::Stub> stub_;
  const int64_t deadline_ms_;
};

absl::Status ValidateGrpcMetricsReaderOptions(const GrpcMetricsReaderOptions& o) {
  std::string host;
  int port = 0;
  COSAFE_RETURN_IF_ERROR(SplitTarget(o.target, &host, &port));
  if (o.call_deadline_ms < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "GrpcMetricsReaderOptions.call_deadline_ms must be >= 1, got ", o.call_deadline_ms));
  }
  if (o.max_message_bytes < (2 << 20)) {
    return absl::InvalidArgumentError(
        absl::StrCat("GrpcMetricsReaderOptions.max_message_bytes must be >= 2097152, got ",
                     o.max_message_bytes));
  }
  if (o.max_reconnect_backoff_ms < 100) {
    return absl::InvalidArgumentError(
        absl::StrCat("GrpcMetricsReaderOptions.max_reconnect_backoff_ms must be >= 100, got ",
                     o.max_reconnect_backoff_ms));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<GrpcMetricsReader>> GrpcMetricsReader::Create(
    GrpcMetricsReaderOptions options) {
  COSAFE_RETURN_IF_ERROR(ValidateGrpcMetricsReaderOptions(options));
  std::string host;
  int port = 0;
  COSAFE_RETURN_IF_ERROR(SplitTarget(options.target, &host, &port));
  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_ENABLE_HTTP_PROXY, 0);
  args.SetMaxReceiveMessageSize(options.max_message_bytes);
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, options.max_reconnect_backoff_ms);
  // The process's client TLS and bearer token (grpc_security.h); plaintext by default.
  auto channel = MakeProcessChannel(ChannelTarget(host, port), args);
  auto impl = std::make_unique<Impl>(options.target, std::move(channel), options.call_deadline_ms);
  return std::unique_ptr<GrpcMetricsReader>(
      new GrpcMetricsReader(std::move(options), std::move(impl)));
}

absl::StatusOr<std::unique_ptr<GrpcMetricsReader>> GrpcMetricsReader::Create(
    const std::string& address, int64_t deadline_ms) {
  GrpcMetricsReaderOptions options;
  options.target = address;
  options.call_deadline_ms = deadline_ms;
  return Create(std::move(options));
}

GrpcMetricsReader::GrpcMetricsReader(GrpcMetricsReaderOptions options, std::unique_ptr<Impl> impl)
    : options_(std::move(options)), impl_(std::move(impl)) {}

GrpcMetricsReader::~GrpcMetricsReader() = default;

const std::string& GrpcMetricsReader::source() const { return options_.target; }

absl::StatusOr<store::ExperimentRecord> GrpcMetricsReader::GetExperiment(absl::string_view name) {
  pb::GetExperimentRequest r;
  r.set_name(std::string(name));
  pb::Experiment e;
  COSAFE_RETURN_IF_ERROR(
      impl_->Call("GetExperiment", &pb::MetricsStore::Stub::GetExperiment, r, &e));
  return FromProto(e);
}

absl::StatusOr<std::vector<store::ExperimentRecord>> GrpcMetricsReader::ListExperiments() {
  pb::ListExperimentsResponse out;
  COSAFE_RETURN_IF_ERROR(impl_->Call("ListExperiments", &pb::MetricsStore::Stub::ListExperiments,
                                     pb::ListExperimentsRequest(), &out));
  std::vector<store::ExperimentRecord> list;
  for (const pb::Experiment& e : out.experiments()) list.push_back(FromProto(e));
  return list;
}

absl::StatusOr<store::RunRecord> GrpcMetricsReader::GetRun(absl::string_view run_id) {
  pb::GetRunRequest r;
  r.set_run_id(std::string(run_id));
  pb::Run run;
  COSAFE_RETURN_IF_ERROR(impl_->Call("GetRun", &pb::MetricsStore::Stub::GetRun, r, &run));
  return FromProto(run);
}

absl::StatusOr<std::vector<store::RunRecord>> GrpcMetricsReader::ListRuns(
    const store::RunFilter& filter) {
  pb::ListRunsRequest r;
  if (filter.experiment_id) r.set_experiment_id(*filter.experiment_id);
  if (filter.status) r.set_status(ToProto(*filter.status));
  r.set_limit(filter.limit);
  r.set_include_spec(filter.include_spec);
  pb::ListRunsResponse out;
  COSAFE_RETURN_IF_ERROR(impl_->Call("ListRuns", &pb::MetricsStore::Stub::ListRuns, r, &out));
  std::vector<store::RunRecord> runs;
  runs.reserve(static_cast<size_t>(out.runs_size()));
  for (const pb::Run& run : out.runs()) runs.push_back(FromProto(run));
  return runs;
}

absl::StatusOr<std::map<std::string, std::string>> GrpcMetricsReader::GetParams(
    absl::string_view run_id) {
  pb::GetParamsRequest r;
  r.set_run_id(std::string(run_id));
  pb::GetParamsResponse out;
  COSAFE_RETURN_IF_ERROR(impl_->Call("GetParams", &pb::MetricsStore::Stub::GetParams, r, &out));
  return std::map<std::string, std::string>(out.params().begin(), out.params().end());
}

absl::StatusOr<std::map<std::string, std::string>> GrpcMetricsReader::GetTags(
    absl::string_view run_id) {
  pb::GetTagsRequest r;
  r.set_run_id(std::string(run_id));
  pb::GetTagsResponse out;
  COSAFE_RETURN_IF_ERROR(impl_->Call("GetTags", &pb::MetricsStore::Stub::GetTags, r, &out));
  return std::map<std::string, std::string>(out.tags().begin(), out.tags().end());
}

absl::StatusOr<std::vector<std::string>> GrpcMetricsReader::MetricKeys(absl::string_view run_id) {
  pb::MetricKeysRequest r;
  r.set_run_id(std::string(run_id));
  pb::MetricKeysResponse out;
  COSAFE_RETURN_IF_ERROR(impl_->Call("MetricKeys", &pb::MetricsStore::Stub::MetricKeys, r, &out));
  return std::vector<std::string>(out.keys().begin(), out.keys().end());
}

absl::StatusOr<std::vector<store::MetricSeries>> GrpcMetricsReader::StreamMetrics(
    absl::string_view run_id, absl::string_view key, store::StepRange range) {
  pb::QueryMetricsRequest r;
  r.set_run_id(std::string(run_id));
  r.set_key(std::string(key));
  if (range.min_step != std::numeric_limits<int64_t>::min()) r.set_min_step(range.min_step);
  if (range.max_step != std::numeric_limits<int64_t>::max()) r.set_max_step(range.max_step);
  auto context = impl_->Context();
  std::unique_ptr<grpc::ClientReader<pb::MetricSeriesChunk>> reader =
      impl_->stub().QueryMetrics(context.get(), r);
  std::vector<store::MetricSeries> out;
  pb::MetricSeriesChunk chunk;
  absl::Status malformed;
  while (reader->Read(&chunk)) {
    if (!malformed.ok()) continue;  // drain so Finish() reports the call's own status
    if (chunk.timestamps_ms_size() != chunk.steps_size() ||
        chunk.values_size() != chunk.steps_size()) {
      malformed = absl::DataLossError(absl::StrCat(
          "metrics-store QueryMetrics at ", source(), ": chunk of '", chunk.key(), "' has ",
          chunk.steps_size(), " steps, ", chunk.timestamps_ms_size(), " timestamps and ",
          chunk.values_size(), " values"));
      continue;
    }
    // A key longer than a chunk continues in the next chunk with that key.
    if (out.empty() || out.back().key != chunk.key()) {
      out.emplace_back();
      out.back().key = chunk.key();
    }
    store::MetricSeries& s = out.back();
    s.steps.insert(s.steps.end(), chunk.steps().begin(), chunk.steps().end());
    s.timestamps_ms.insert(s.timestamps_ms.end(), chunk.timestamps_ms().begin(),
                           chunk.timestamps_ms().end());
    s.values.insert(s.values.end(), chunk.values().begin(), chunk.values().end());
  }
  COSAFE_RETURN_IF_ERROR(impl_->FromGrpc("QueryMetrics", reader->Finish()));
  COSAFE_RETURN_IF_ERROR(malformed);
  return out;
}

absl::StatusOr<store::MetricSeries> GrpcMetricsReader::QueryMetrics(absl::string_view run_id,
                                                                    absl::string_view key,
                                                                    store::StepRange range) {
  if (key.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat("metrics-store QueryMetrics at ", source(), ": the key must not be empty"));
  }
  COSAFE_ASSIGN_OR_RETURN(std::vector<store::MetricSeries> all,
                          StreamMetrics(run_id, key, range));
  if (all.empty()) {  // an unknown key, or no points in range
    store::MetricSeries empty;
    empty.key = std::string(key);
    return empty;
  }
  if (all.size() > 1 || all.front().key != key) {
    return absl::DataLossError(absl::StrCat("metrics-store QueryMetrics at ", source(),
                                            ": asked for '", key, "', got other keys"));
  }
  return std::move(all.front());
}

absl::StatusOr<std::vector<store::MetricSeries>> GrpcMetricsReader::QueryRunMetrics(
    absl::string_view run_id) {
  return StreamMetrics(run_id, "", {});
}

absl::StatusOr<store::MetricPoint> GrpcMetricsReader::LatestMetric(absl::string_view run_id,
                                                                   absl::string_view key) {
  pb::LatestMetricRequest r;
  r.set_run_id(std::string(run_id));
  r.set_key(std::string(key));
  pb::MetricPoint p;
  COSAFE_RETURN_IF_ERROR(
      impl_->Call("LatestMetric", &pb::MetricsStore::Stub::LatestMetric, r, &p));
  return store::MetricPoint{p.key(), p.step(), p.timestamp_ms(), p.value()};
}

absl::StatusOr<std::vector<store::EpisodeRecord>> GrpcMetricsReader::GetEpisodes(
    absl::string_view run_id, store::EpisodePhase phase) {
  pb::GetEpisodesRequest r;
  r.set_run_id(std::string(run_id));
  r.set_phase(phase == store::EpisodePhase::kTrain ? pb::EPISODE_PHASE_TRAIN
                                                   : pb::EPISODE_PHASE_EVAL);
  pb::GetEpisodesResponse out;
  COSAFE_RETURN_IF_ERROR(impl_->Call("GetEpisodes", &pb::MetricsStore::Stub::GetEpisodes, r, &out));
  std::vector<store::EpisodeRecord> episodes;
  episodes.reserve(static_cast<size_t>(out.episodes_size()));
  for (const pb::Episode& e : out.episodes()) {
    store::EpisodeRecord rec;
    rec.phase = e.phase() == pb::EPISODE_PHASE_EVAL ? store::EpisodePhase::kEval
                                                    : store::EpisodePhase::kTrain;
    rec.episode = e.episode();
    rec.step = e.step();
    rec.episode_return = e.episode_return();
    rec.cost = e.cost();
    rec.length = e.length();
    rec.violated = e.violated();
    rec.success = e.success();
    episodes.push_back(rec);
  }
  return episodes;
}

absl::StatusOr<std::vector<store::Trajectory>> GrpcMetricsReader::GetTrajectories(
    absl::string_view run_id) {
  pb::GetTrajectoriesRequest r;
  r.set_run_id(std::string(run_id));
  auto context = impl_->Context();
  std::unique_ptr<grpc::ClientReader<pb::Trajectory>> reader =
      impl_->stub().GetTrajectories(context.get(), r);
  std::vector<store::Trajectory> out;
  pb::Trajectory t;
  while (reader->Read(&t)) {
    out.push_back(store::Trajectory{t.name(), t.episode(), t.frame_dim(),
                                    std::vector<double>(t.frames().begin(), t.frames().end())});
  }
  COSAFE_RETURN_IF_ERROR(impl_->FromGrpc("GetTrajectories", reader->Finish()));
  return out;
}

absl::StatusOr<store::Artifact> GrpcMetricsReader::GetArtifact(absl::string_view run_id,
                                                               absl::string_view name) {
  pb::GetArtifactRequest r;
  r.set_run_id(std::string(run_id));
  r.set_name(std::string(name));
  auto context = impl_->Context();
  std::unique_ptr<grpc::ClientReader<pb::GetArtifactChunk>> reader =
      impl_->stub().GetArtifact(context.get(), r);
  const std::string what = absl::StrCat("metrics-store GetArtifact at ", source(), ": artifact '",
                                        name, "' of run '", run_id, "'");
  store::Artifact artifact;
  bool have_info = false;
  absl::Status malformed;
  pb::GetArtifactChunk chunk;
  while (reader->Read(&chunk)) {
    if (!malformed.ok()) continue;  // drain so Finish() reports the call's own status
    if (!have_info) {
      if (!chunk.has_info()) {
        malformed = absl::DataLossError(absl::StrCat(what, ": the first chunk has no info"));
        continue;
      }
      artifact.info = FromProto(chunk.info());
      if (artifact.info.size >= 0) artifact.bytes.reserve(static_cast<size_t>(artifact.info.size));
      have_info = true;
    }
    if (chunk.offset() != static_cast<int64_t>(artifact.bytes.size())) {
      malformed = absl::DataLossError(absl::StrCat(what, ": a chunk at offset ", chunk.offset(),
                                                   " after ", artifact.bytes.size(), " bytes"));
      continue;
    }
    artifact.bytes.append(chunk.data());
  }
  COSAFE_RETURN_IF_ERROR(impl_->FromGrpc("GetArtifact", reader->Finish()));
  COSAFE_RETURN_IF_ERROR(malformed);
  if (!have_info) return absl::DataLossError(absl::StrCat(what, ": the stream was empty"));
  if (static_cast<int64_t>(artifact.bytes.size()) != artifact.info.size) {
    return absl::DataLossError(absl::StrCat(what, ": received ", artifact.bytes.size(),
                                            " bytes, its size is ", artifact.info.size));
  }
  const uint32_t crc = store::Crc32(artifact.bytes);
  if (crc != artifact.info.crc32) {
    return absl::DataLossError(absl::StrCat(what, ": CRC-32 of the received bytes is ", crc,
                                            ", the stored one ", artifact.info.crc32));
  }
  return artifact;
}

absl::StatusOr<std::vector<store::ArtifactInfo>> GrpcMetricsReader::ListArtifacts(
    absl::string_view run_id) {
  pb::ListArtifactsRequest r;
  r.set_run_id(std::string(run_id));
  pb::ListArtifactsResponse out;
  COSAFE_RETURN_IF_ERROR(
      impl_->Call("ListArtifacts", &pb::MetricsStore::Stub::ListArtifacts, r, &out));
  std::vector<store::ArtifactInfo> list;
  for (const pb::ArtifactInfo& a : out.artifacts()) list.push_back(FromProto(a));
  return list;
}

}  // namespace cosafe::services
