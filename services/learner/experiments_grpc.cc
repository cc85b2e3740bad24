#include "services/learner/experiments_grpc.h"

#include <chrono>
#include <cmath>
#include <thread>
#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/experiment/spec_convert.h"
#include "libs/experiment/spec_validate.h"
#include "libs/experiment/spec_yaml.h"

namespace cosafe::services {
namespace {

namespace pb = ::cosafe::experiments::v1;
namespace mpb = ::cosafe::metrics::v1;

mpb::RunStatus ToProtoStatus(store::RunStatus s) {
  switch (s) {
    case store::RunStatus::kRunning: return mpb::RUN_STATUS_RUNNING;
    case store::RunStatus::kFinished: return mpb::RUN_STATUS_FINISHED;
    case store::RunStatus::kFailed: return mpb::RUN_STATUS_FAILED;
    case store::RunStatus::kCancelled: return mpb::RUN_STATUS_CANCELLED;
  }
  return mpb::RUN_STATUS_UNSPECIFIED;
}

pb::RunPhase ToProtoPhase(const std::string& phase) {
  if (phase == "queued") return pb::RUN_PHASE_QUEUED;
  if (phase == "train") return pb::RUN_PHASE_TRAINING;
  if (phase == "alg1") return pb::RUN_PHASE_SEARCHING_EPS2;
  if (phase == "eval") return pb::RUN_PHASE_EVALUATING;
  if (phase == "done") return pb::RUN_PHASE_DONE;
  return pb::RUN_PHASE_UNSPECIFIED;
}

int64_t NowMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

void FillRunInfo(const store::RunRecord& r, pb::RunInfo* out) {
  out->set_run_id(r.run_id);
  out->set_name(r.name);
  out->set_experiment_name(r.experiment_name);
  out->set_experiment_id(r.experiment_id);
  out->set_status(ToProtoStatus(r.status));
  out->set_status_reason(r.status_reason);
  out->set_start_time_ms(r.start_time_ms);
  if (r.end_time_ms.has_value()) out->set_end_time_ms(*r.end_time_ms);
  out->set_seed(r.seed);
}

}  // namespace


pb::RunProgress ToProto(const RunProgress& p) {
  pb::RunProgress out;
  out.set_run_id(p.run_id);
  out.set_phase(p.status == store::RunStatus::kRunning ? ToProtoPhase(p.phase)
                                                       : pb::RUN_PHASE_DONE);
  out.set_steps(p.steps);
  out.set_total_steps(p.total_steps);
  out.set_episodes(p.episodes);
  if (std::isfinite(p.mean_return)) out.set_mean_return(p.mean_return);
  if (std::isfinite(p.safety_rate)) out.set_safety_rate(p.safety_rate);
  out.set_steps_per_second(std::isfinite(p.steps_per_second) ? p.steps_per_second : 0.0);
  out.set_elapsed_seconds(p.elapsed_seconds);
  if (std::isfinite(p.eta_seconds)) out.set_eta_seconds(p.eta_seconds);
  out.set_status(ToProtoStatus(p.status));
  out.set_message(p.message);
  out.set_timestamp_ms(NowMs());
  return out;
}

absl::Status ValidateExperimentsServerOptions(const ExperimentsServerOptions& o) {
  if (o.listen.empty()) {
    return absl::InvalidArgumentError("ExperimentsServerOptions.listen must be host:port");
  }
  if (o.watch_interval_ms < 10) {
    return absl::InvalidArgumentError("ExperimentsServerOptions.watch_interval_ms must be >= 10");
  }
  return absl::OkStatus();
}

ExperimentsGrpcServer::ExperimentsGrpcServer(LearnerService* learner, MetricsReader* store,
                                             ExperimentsServerOptions options)
    : learner_(learner), store_(store), options_(std::move(options)) {}

absl::StatusOr<std::unique_ptr<ExperimentsGrpcServer>> ExperimentsGrpcServer::Start(
    LearnerService* learner, MetricsReader* store, ExperimentsServerOptions options) {
  if (learner == nullptr || store == nullptr) {
    return absl::InvalidArgumentError("ExperimentsGrpcServer: learner and store are required");
  }
  COSAFE_RETURN_IF_ERROR(ValidateExperimentsServerOptions(options));
  std::unique_ptr<ExperimentsGrpcServer> s(
      new ExperimentsGrpcServer(learner, store, std::move(options)));
  absl::StatusOr<StartedGrpcServer> started = StartGrpcServer(
      s->options_.listen, {s.get()},
      {std::string(::cosafe::experiments::v1::Experiments::service_full_name())});
  if (!started.ok()) {
    return absl::Status(started.status().code(),
                        absl::StrCat("Experiments API: ", started.status().message()));
  }
  s->server_ = std::move(started->server);
  s->port_ = started->port;
  return s;
}

ExperimentsGrpcServer::~ExperimentsGrpcServer() { Shutdown(); }

void ExperimentsGrpcServer::Shutdown() {
  if (shutting_down_.exchange(true)) return;
  if (server_ != nullptr) {
    server_->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(2));
  }
}

void ExperimentsGrpcServer::Wait() {
  if (server_ != nullptr) server_->Wait();
}

grpc::Status ExperimentsGrpcServer::Submit(grpc::ServerContext* context,
                                           const pb::SubmitRequest* request,
                                           pb::SubmitResponse* response) {
  (void)context;
  experiment::LoadOptions load;
  load.variant = request->variant();
  load.overrides.assign(request->overrides().begin(), request->overrides().end());
  experiment::v1::ExperimentSpec spec;
  std::string text = request->yaml();
  if (request->has_spec()) {
    spec = request->spec();
    if (!load.variant.empty()) {
      if (absl::Status s = experiment::ApplyVariant(&spec, load.variant); !s.ok()) {
        return ToGrpcStatus(s);
      }
    }
    for (const std::string& o : load.overrides) {
      absl::StatusOr<std::pair<std::string, std::string>> kv = experiment::ParseOverride(o);
      if (!kv.ok()) return ToGrpcStatus(kv.status());
      if (absl::Status s = experiment::ApplyOverride(&spec, kv->first, kv->second); !s.ok()) {
        return ToGrpcStatus(s);
      }
    }
    if (text.empty()) text = spec.DebugString();
  } else if (!text.empty()) {
    absl::StatusOr<experiment::LoadedSpec> loaded =
        experiment::ParseSpecYaml(text, "SubmitRequest.yaml", load);
    if (!loaded.ok()) return ToGrpcStatus(loaded.status());
    spec = loaded->spec;
  } else {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                        "SubmitRequest: set spec or yaml (both are empty)");
  }
  absl::StatusOr<int64_t> checked = LearnerService::CheckSpec(spec);
  if (!checked.ok()) return ToGrpcStatus(checked.status());
  *response->mutable_resolved_spec() = spec;
  for (uint64_t seed : experiment::RunSeeds(spec)) response->add_seeds(seed);
  if (request->validate_only()) return grpc::Status::OK;
  absl::StatusOr<std::vector<std::string>> ids = learner_->Submit(spec, text);
  if (!ids.ok()) return ToGrpcStatus(ids.status());
  for (const std::string& id : *ids) response->add_run_ids(id);
  return grpc::Status::OK;
}

grpc::Status ExperimentsGrpcServer::Watch(grpc::ServerContext* context,
                                          const pb::WatchRequest* request,
                                          grpc::ServerWriter<pb::RunProgress>* writer) {
  if (request->run_id().empty()) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "WatchRequest.run_id is required");
  }
  const int interval_ms = request->has_min_interval_ms()
                              ? std::max(request->min_interval_ms(), 10)
                              : options_.watch_interval_ms;
  for (;;) {
    absl::StatusOr<RunProgress> p = learner_->GetProgress(request->run_id());
    if (!p.ok()) {
      // A run this learner does not hold: report its stored state once.
      absl::StatusOr<store::RunRecord> r = store_->GetRun(request->run_id());
      if (!r.ok()) return ToGrpcStatus(r.status());
      pb::RunProgress once;
      once.set_run_id(r->run_id);
      once.set_status(ToProtoStatus(r->status));
      once.set_phase(store::IsTerminal(r->status) ? pb::RUN_PHASE_DONE : pb::RUN_PHASE_UNSPECIFIED);
      once.set_message(r->status_reason);
      once.set_timestamp_ms(NowMs());
      writer->Write(once);
      return grpc::Status::OK;
    }
    if (!writer->Write(ToProto(*p))) return grpc::Status::OK;  // the client went away
    if (p->status != store::RunStatus::kRunning) return grpc::Status::OK;
    if (context->IsCancelled() || shutting_down_) {
      return grpc::Status(grpc::StatusCode::CANCELLED, "watch ended by the server or client");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(interval_ms));
  }
}

grpc::Status ExperimentsGrpcServer::Cancel(grpc::ServerContext* context,
                                           const pb::CancelRequest* request,
                                           pb::CancelResponse* response) {
  (void)context;
  if (request->run_id().empty()) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "CancelRequest.run_id is required");
  }
  if (absl::Status s = learner_->Cancel(request->run_id()); !s.ok()) return ToGrpcStatus(s);
  (void)learner_->Wait(request->run_id(), absl::Seconds(30));
  absl::StatusOr<store::RunRecord> r = store_->GetRun(request->run_id());
  if (!r.ok()) return ToGrpcStatus(r.status());
  response->set_status(ToProtoStatus(r->status));
  return grpc::Status::OK;
}

grpc::Status ExperimentsGrpcServer::List(grpc::ServerContext* context,
                                         const pb::ListRequest* request,
                                         pb::ListResponse* response) {
  (void)context;
  if (request->limit() < 0) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "ListRequest.limit must be >= 0");
  }
  store::RunFilter filter;
  filter.limit = request->limit() == 0 ? 100 : request->limit();
  if (!request->experiment_name().empty()) {
    absl::StatusOr<store::ExperimentRecord> e = store_->GetExperiment(request->experiment_name());
    if (!e.ok()) return absl::IsNotFound(e.status()) ? grpc::Status::OK : ToGrpcStatus(e.status());
    filter.experiment_id = e->experiment_id;
  }
  switch (request->status()) {
    case mpb::RUN_STATUS_RUNNING: filter.status = store::RunStatus::kRunning; break;
    case mpb::RUN_STATUS_FINISHED: filter.status = store::RunStatus::kFinished; break;
    case mpb::RUN_STATUS_FAILED: filter.status = store::RunStatus::kFailed; break;
    case mpb::RUN_STATUS_CANCELLED: filter.status = store::RunStatus::kCancelled; break;
    default: break;
  }
  absl::StatusOr<std::vector<store::RunRecord>> runs = store_->ListRuns(filter);
  if (!runs.ok()) return ToGrpcStatus(runs.status());
  for (const store::RunRecord& r : *runs) FillRunInfo(r, response->add_runs());
  return grpc::Status::OK;
}

grpc::Status ExperimentsGrpcServer::Get(grpc::ServerContext* context,
                                        const pb::GetRequest* request, pb::RunInfo* response) {
  (void)context;
  if (request->run_id().empty()) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "GetRequest.run_id is required");
  }
  absl::StatusOr<store::RunRecord> r = store_->GetRun(request->run_id());
  if (!r.ok()) return ToGrpcStatus(r.status());
  FillRunInfo(*r, response);
  experiment::LoadOptions no_validation;
  no_validation.validate = false;
  if (absl::StatusOr<experiment::LoadedSpec> spec =
          experiment::ParseSpecYaml(r->spec, "stored spec", no_validation);
      spec.ok()) {
    *response->mutable_spec() = spec->spec;
  }
  if (absl::StatusOr<RunProgress> p = learner_->GetProgress(request->run_id()); p.ok()) {
    *response->mutable_progress() = ToProto(*p);
  }
  return grpc::Status::OK;
}

}  // namespace cosafe::services
