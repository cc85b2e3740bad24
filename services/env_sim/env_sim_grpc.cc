#include "services/env_sim/env_sim_grpc.h"

#include <chrono>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "libs/core/logging.h"
#include "libs/core/status.h"
#include "services/common/spec_flags.h"
#include "services/env_sim/env_sim_config.h"

namespace cosafe::services {
namespace {

namespace pb = ::cosafe::envsim::v1;

void ToProtoSpace(const sim::Space& space, pb::Space* out) {
  if (space.is_discrete()) {
    out->set_kind(pb::SPACE_KIND_DISCRETE);
    out->set_n(space.n);
    return;
  }
  out->set_kind(pb::SPACE_KIND_BOX);
  for (Eigen::Index i = 0; i < space.low.size(); ++i) out->add_low(space.low[i]);
  for (Eigen::Index i = 0; i < space.high.size(); ++i) out->add_high(space.high[i]);
}

std::string SimName(const std::string& run_id, uint32_t env_id) {
  return absl::StrCat("run '", run_id, "' env_id ", env_id);
}

}  // namespace

pb::EnvSimState EnvSimStateOf(bool started, bool stop_requested, const absl::Status& start_error,
                              const std::optional<absl::Status>& outcome, std::string* message) {
  if (message != nullptr) message->clear();
  const auto failed = [message](const absl::Status& s) {
    if (message != nullptr) *message = s.ToString();
    return pb::ENV_SIM_STATE_FAILED;
  };
  if (!start_error.ok()) return failed(start_error);
  if (!started) return stop_requested ? pb::ENV_SIM_STATE_STOPPED : pb::ENV_SIM_STATE_CONFIGURED;
  if (!outcome.has_value()) return pb::ENV_SIM_STATE_RUNNING;
  if (outcome->ok()) return pb::ENV_SIM_STATE_FINISHED;
  if (absl::IsCancelled(*outcome) && stop_requested) return pb::ENV_SIM_STATE_STOPPED;
  return failed(*outcome);
}

absl::StatusOr<std::unique_ptr<EnvSimGrpcHost>> EnvSimGrpcHost::Start(transport::Bus* bus,
                                                                     const std::string& listen) {
  if (bus == nullptr) return absl::InvalidArgumentError("EnvSimGrpcHost: bus is null");
  std::unique_ptr<EnvSimGrpcHost> host(new EnvSimGrpcHost(bus));
  COSAFE_ASSIGN_OR_RETURN(StartedGrpcServer started,
                          StartGrpcServer(listen, {host.get()}, {pb::EnvSim::service_full_name()}));
  host->server_ = std::move(started.server);
  host->port_ = started.port;
  return host;
}

EnvSimGrpcHost::EnvSimGrpcHost(transport::Bus* bus) : bus_(bus) {}

EnvSimGrpcHost::~EnvSimGrpcHost() { Shutdown(); }

std::string EnvSimGrpcHost::Describe() const {
  std::lock_guard<std::mutex> lock(mu_);
  return absl::StrCat(pb::EnvSim::service_full_name(), " (", sims_.size(), " sims configured)");
}

void EnvSimGrpcHost::Shutdown() {
  if (server_ != nullptr) {
    server_->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(2));
  }
  std::lock_guard<std::mutex> ops(ops_mu_);
  shut_down_ = true;
  std::map<Key, std::shared_ptr<Sim>> sims;
  {
    std::lock_guard<std::mutex> lock(mu_);
    sims.swap(sims_);
  }
  for (auto& [key, sim] : sims) {
    sim->stop_requested.store(true);
    sim->service->Stop();
  }
}

absl::StatusOr<std::shared_ptr<EnvSimGrpcHost::Sim>> EnvSimGrpcHost::Find(
    absl::string_view request, const std::string& run_id, uint32_t env_id) const {
  if (run_id.empty()) return absl::InvalidArgumentError(absl::StrCat(request, ".run_id is empty"));
  std::lock_guard<std::mutex> lock(mu_);
  auto it = sims_.find(Key{run_id, env_id});
  if (it == sims_.end()) {
    return absl::NotFoundError(absl::StrCat("no env-sim configured for ", SimName(run_id, env_id)));
  }
  return it->second;
}

void EnvSimGrpcHost::FillStats(const Key& key, const Sim& sim, pb::EnvSimStats* out) {
  const EnvSimStats s = sim.service->stats();
  std::string message;
  out->set_run_id(key.first);
  out->set_env_id(key.second);
  out->set_state(EnvSimStateOf(sim.started.load(), sim.stop_requested.load(),
                               sim.start_failed.load() ? sim.start_error : absl::OkStatus(),
                               sim.service->Outcome(), &message));
  out->set_vector_steps(static_cast<int64_t>(s.vector_steps));
  out->set_transitions(static_cast<int64_t>(s.transitions));
  out->set_episodes(static_cast<int64_t>(s.episodes));
  out->set_rejected_actions(static_cast<int64_t>(s.rejected_actions));
  out->set_stale_actions(static_cast<int64_t>(s.stale_actions));
  out->set_observation_resends(static_cast<int64_t>(s.resent_observations));
  const double seconds = absl::ToDoubleSeconds(sim.service->RunningTime());
  out->set_steps_per_second(seconds > 0.0 ? static_cast<double>(s.transitions) / seconds : 0.0);
  out->set_message(message);
}

absl::Status EnvSimGrpcHost::DoConfigure(const pb::ConfigureRequest& request,
                                         pb::ConfigureResponse* response) {
  if (!request.has_config()) return absl::InvalidArgumentError("ConfigureRequest.config is required");
  COSAFE_ASSIGN_OR_RETURN(EnvSimOptions options, EnvSimOptionsFromConfig(request.config()));
  absl::StatusOr<EnvSpaces> spaces = SpacesOf(options.factory);
  if (!spaces.ok()) return core::Annotate(spaces.status(), "EnvSimConfig.environment");
  const Key key{options.run_id, options.env_id};

  std::lock_guard<std::mutex> ops(ops_mu_);
  if (shut_down_) return absl::UnavailableError("env-sim host is shutting down");
  std::shared_ptr<Sim> old;
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = sims_.find(key);
    if (it != sims_.end()) old = it->second;
  }
  if (old != nullptr) {
    pb::EnvSimStats current;
    FillStats(key, *old, &current);
    if (current.state() == pb::ENV_SIM_STATE_RUNNING) {
      return absl::FailedPreconditionError(absl::StrCat(
          "env-sim for ", SimName(key.first, key.second), " is running; Stop it before Configure"));
    }
    // Its endpoints go before the new ones subscribe to the same topics.
    old->service->Stop();
    std::lock_guard<std::mutex> lock(mu_);
    sims_.erase(key);
  }
  old.reset();
  auto sim = std::make_shared<Sim>();
  sim->num_envs = options.num_envs;
  COSAFE_ASSIGN_OR_RETURN(sim->service, EnvSimService::Create(bus_, std::move(options)));
  {
    std::lock_guard<std::mutex> lock(mu_);
    sims_[key] = sim;
  }
  ToProtoSpace(spaces->observation, response->mutable_observation_space());
  ToProtoSpace(spaces->action, response->mutable_action_space());
  response->set_num_envs(sim->num_envs);
  COSAFE_LOG_INFO("env-sim: configured {}: {}", SimName(key.first, key.second),
                  sim->service->Describe());
  return absl::OkStatus();
}

absl::Status EnvSimGrpcHost::DoStart(const std::string& run_id, uint32_t env_id) {
  std::lock_guard<std::mutex> ops(ops_mu_);
  COSAFE_ASSIGN_OR_RETURN(std::shared_ptr<Sim> sim, Find("StartRequest", run_id, env_id));
  if (sim->started.load() || sim->start_failed.load() || sim->stop_requested.load()) {
    return absl::FailedPreconditionError(
        absl::StrCat("env-sim for ", SimName(run_id, env_id),
                     sim->started.load() && !sim->service->Outcome().has_value()
                         ? " is running already"
                         : " was started or stopped already; Configure it again"));
  }
  if (absl::Status s = sim->service->Start(); !s.ok()) {
    sim->start_error = s;
    sim->start_failed.store(true);
    return s;
  }
  sim->started.store(true);
  return absl::OkStatus();
}

absl::Status EnvSimGrpcHost::DoStop(const std::string& run_id, uint32_t env_id,
                                    pb::EnvSimStats* stats) {
  std::lock_guard<std::mutex> ops(ops_mu_);
  COSAFE_ASSIGN_OR_RETURN(std::shared_ptr<Sim> sim, Find("StopRequest", run_id, env_id));
  sim->stop_requested.store(true);
  sim->service->Stop();
  FillStats(Key{run_id, env_id}, *sim, stats);
  return absl::OkStatus();
}

grpc::Status EnvSimGrpcHost::Configure(grpc::ServerContext* /*context*/,
                                       const pb::ConfigureRequest* request,
                                       pb::ConfigureResponse* response) {
  return ToGrpcStatus(DoConfigure(*request, response));
}

grpc::Status EnvSimGrpcHost::Start(grpc::ServerContext* /*context*/,
                                   const pb::StartRequest* request,
                                   pb::StartResponse* /*response*/) {
  return ToGrpcStatus(DoStart(request->run_id(), request->env_id()));
}

grpc::Status EnvSimGrpcHost::Stop(grpc::ServerContext* /*context*/, const pb::StopRequest* request,
                                  pb::StopResponse* response) {
  return ToGrpcStatus(DoStop(request->run_id(), request->env_id(), response->mutable_stats()));
}

grpc::Status EnvSimGrpcHost::GetStats(grpc::ServerContext* /*context*/,
                                      const pb::GetStatsRequest* request,
                                      pb::EnvSimStats* response) {
  absl::StatusOr<std::shared_ptr<Sim>> sim = Find("GetStatsRequest", request->run_id(),
                                                  request->env_id());
  if (!sim.ok()) return ToGrpcStatus(sim.status());
  FillStats(Key{request->run_id(), request->env_id()}, **sim, response);
  return grpc::Status::OK;
}

grpc::Status EnvSimGrpcHost::Release(grpc::ServerContext* /*context*/,
                                     const pb::ReleaseRequest* request,
                                     pb::ReleaseResponse* response) {
  if (request->run_id().empty()) {
    return ToGrpcStatus(absl::InvalidArgumentError("ReleaseRequest.run_id is empty"));
  }
  std::lock_guard<std::mutex> ops(ops_mu_);
  std::shared_ptr<Sim> sim;
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = sims_.find(Key{request->run_id(), request->env_id()});
    if (it != sims_.end()) {
      sim = std::move(it->second);
      sims_.erase(it);
    }
  }
  if (sim != nullptr) {
    sim->stop_requested.store(true);
    sim->service->Stop();
  }
  response->set_released(sim != nullptr);
  return grpc::Status::OK;
}

}  // namespace cosafe::services
