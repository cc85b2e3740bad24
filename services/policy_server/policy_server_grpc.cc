#include "services/policy_server/policy_server_grpc.h"

#include <chrono>
#include <cmath>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/experiment/spec_convert.h"
#include "services/policy_server/policy_server_config.h"

namespace cosafe::services {
namespace {

namespace pv1 = ::cosafe::policy::v1;

constexpr int kMaxInferEnvs = 1024;

absl::Status Prefixed(const absl::Status& status, absl::string_view prefix) {
  if (status.ok()) return status;
  return absl::Status(status.code(), absl::StrCat(prefix, status.message()));
}

// Builds `policy` once so that Configure refuses what every later load
// would fail on (bad hyperparameters, unknown policy names).
absl::Status CheckPolicyBuilds(const PolicyServerOptions& options, const std::string& policy,
                               absl::string_view field) {
  absl::StatusOr<std::unique_ptr<rl::Algorithm>> algorithm = options.factory(policy);
  if (algorithm.ok() && *algorithm != nullptr) return absl::OkStatus();
  const absl::Status s =
      algorithm.ok() ? absl::InternalError("factory returned no algorithm") : algorithm.status();
  const absl::StatusCode code = absl::IsNotFound(s) ? absl::StatusCode::kInvalidArgument : s.code();
  return absl::Status(code, absl::StrCat("PolicyServerConfig.", field, " '", policy,
                                         "' cannot be built: ", s.message()));
}

}  // namespace

absl::StatusOr<std::unique_ptr<PolicyServerGrpcHost>> PolicyServerGrpcHost::Start(
    transport::Bus* bus, const std::string& listen) {
  if (bus == nullptr) return absl::InvalidArgumentError("PolicyServerGrpcHost: bus is null");
  std::unique_ptr<PolicyServerGrpcHost> host(new PolicyServerGrpcHost(bus));
  COSAFE_ASSIGN_OR_RETURN(
      StartedGrpcServer started,
      StartGrpcServer(listen, {host.get()}, {std::string(pv1::PolicyServer::service_full_name())}));
  host->server_ = std::move(started.server);
  host->port_ = started.port;
  host->listen_ = listen;
  return host;
}

PolicyServerGrpcHost::~PolicyServerGrpcHost() { Shutdown(); }

std::string PolicyServerGrpcHost::Describe() const {
  return absl::StrCat(pv1::PolicyServer::service_full_name(), " on port ", port_,
                      "; runs are configured over gRPC");
}

void PolicyServerGrpcHost::Shutdown() {
  if (server_ != nullptr) {
    server_->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(2));
  }
  absl::MutexLock configure_lock(&configure_mu_);
  std::map<std::string, std::shared_ptr<Run>> runs;
  {
    absl::MutexLock lock(&mu_);
    shut_down_ = true;
    runs.swap(runs_);
  }
  for (auto& [run_id, run] : runs) run->service->Stop();
}

absl::StatusOr<std::shared_ptr<PolicyServerGrpcHost::Run>> PolicyServerGrpcHost::FindRun(
    const std::string& run_id, absl::string_view field) {
  if (run_id.empty()) return absl::InvalidArgumentError(absl::StrCat(field, " is empty"));
  absl::MutexLock lock(&mu_);
  const auto it = runs_.find(run_id);
  if (it == runs_.end()) {
    return absl::NotFoundError(
        absl::StrCat(field, " '", run_id, "' is not configured on this policy server"));
  }
  return it->second;
}

absl::Status PolicyServerGrpcHost::DoConfigure(const pv1::ConfigureRequest& request,
                                               pv1::ConfigureResponse* response) {
  if (!request.has_config())
    return absl::InvalidArgumentError("ConfigureRequest.config is required");
  const pv1::PolicyServerConfig& config = request.config();
  COSAFE_ASSIGN_OR_RETURN(PolicyServerOptions options, PolicyServerOptionsFromConfig(config));
  COSAFE_RETURN_IF_ERROR(CheckPolicyBuilds(options, options.primary_policy, "primary_policy"));
  if (!options.secondary_policy.empty()) {
    COSAFE_RETURN_IF_ERROR(
        CheckPolicyBuilds(options, options.secondary_policy, "secondary_policy"));
  }
  COSAFE_ASSIGN_OR_RETURN(const experiment::v1::ExperimentSpec spec,
                          PolicyServerSpecFromConfig(config));
  COSAFE_ASSIGN_OR_RETURN(const sim::EnvFactory env_factory,
                          experiment::MakeEnvFactory(spec.environment()));
  COSAFE_ASSIGN_OR_RETURN(const std::unique_ptr<sim::Env> env, env_factory());
  auto run = std::make_shared<Run>();
  run->obs_dim = env->observation_space().dim();
  run->act_dim = options.action_space.dim();

  absl::MutexLock configure_lock(&configure_mu_);
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<PolicyServerService> service,
                          PolicyServerService::Create(bus_, std::move(options)));
  run->service = std::move(service);
  std::shared_ptr<Run> old;
  {
    absl::MutexLock lock(&mu_);
    if (shut_down_) return absl::UnavailableError("policy server is shutting down");
    std::shared_ptr<Run>& slot = runs_[config.run_id()];
    old = std::move(slot);
    slot = run;
  }
  // The old server stops answering before the new one starts, so no batch
  // is answered twice.
  if (old != nullptr) old->service->Stop();
  if (absl::Status started = run->service->Start(); !started.ok()) {
    // Nothing half-configured stays behind: the run is not served.
    absl::MutexLock lock(&mu_);
    auto it = runs_.find(config.run_id());
    if (it != runs_.end() && it->second == run) runs_.erase(it);
    return started;
  }
  response->set_obs_dim(run->obs_dim);
  response->set_act_dim(run->act_dim);
  return absl::OkStatus();
}

absl::Status PolicyServerGrpcHost::DoLoadCheckpoint(const pv1::LoadCheckpointRequest& request,
                                                    pv1::LoadCheckpointResponse* response) {
  if (request.policy().empty())
    return absl::InvalidArgumentError("LoadCheckpointRequest.policy is empty");
  if (request.policy().size() > transport::kMaxIdLength) {
    return absl::InvalidArgumentError(absl::StrCat("LoadCheckpointRequest.policy has ",
                                                   request.policy().size(), " bytes, at most ",
                                                   transport::kMaxIdLength));
  }
  if (request.checkpoint().empty()) {
    return absl::InvalidArgumentError("LoadCheckpointRequest.checkpoint is empty");
  }
  COSAFE_ASSIGN_OR_RETURN(const std::shared_ptr<Run> run,
                          FindRun(request.run_id(), "LoadCheckpointRequest.run_id"));
  absl::StatusOr<uint64_t> version =
      run->service->LoadCheckpoint(request.policy(), request.checkpoint(), request.version());
  if (!version.ok()) {
    const absl::Status& s = version.status();
    const absl::string_view field = absl::IsNotFound(s) ? "LoadCheckpointRequest.policy: "
                                    : absl::IsFailedPrecondition(s)
                                        ? "LoadCheckpointRequest.version: "
                                        : "LoadCheckpointRequest.checkpoint: ";
    return Prefixed(s, field);
  }
  response->set_version(*version);
  return absl::OkStatus();
}

absl::Status PolicyServerGrpcHost::DoGetStats(const pv1::GetStatsRequest& request,
                                              pv1::PolicyServerStats* response) {
  COSAFE_ASSIGN_OR_RETURN(const std::shared_ptr<Run> run,
                          FindRun(request.run_id(), "GetStatsRequest.run_id"));
  const PolicyServerStats s = run->service->stats();
  const PolicyServerOptions& o = run->service->options();
  response->set_run_id(request.run_id());
  response->set_answered_batches(static_cast<int64_t>(s.answered));
  response->set_answered_instances(static_cast<int64_t>(s.answered_transitions));
  response->set_rejected_observations(static_cast<int64_t>(s.act_errors));
  (*response->mutable_policy_versions())[o.primary_policy] = s.primary_version;
  if (!o.secondary_policy.empty()) {
    (*response->mutable_policy_versions())[o.secondary_policy] = s.secondary_version;
  }
  response->set_swaps(static_cast<int64_t>(s.swaps));
  response->set_rejected_updates(static_cast<int64_t>(s.stale_updates + s.failed_loads));
  response->set_latency_p50_us(s.latency_p50_us);
  response->set_latency_p99_us(s.latency_p99_us);
  return absl::OkStatus();
}

absl::Status PolicyServerGrpcHost::DoInfer(const pv1::InferRequest& request,
                                           pv1::InferResponse* response) {
  if (request.run_id().empty()) return absl::InvalidArgumentError("InferRequest.run_id is empty");
  if (request.num_envs() < 1 || request.num_envs() > kMaxInferEnvs) {
    return absl::InvalidArgumentError(absl::StrCat("InferRequest.num_envs must be in [1, ",
                                                   kMaxInferEnvs, "], got ", request.num_envs()));
  }
  if (request.obs_dim() < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("InferRequest.obs_dim must be >= 1, got ", request.obs_dim()));
  }
  const int64_t expected = static_cast<int64_t>(request.obs_dim()) * request.num_envs();
  if (request.observations_size() != expected) {
    return absl::InvalidArgumentError(
        absl::StrCat("InferRequest.observations has ", request.observations_size(),
                     " values, obs_dim * num_envs = ", request.obs_dim(), " * ", request.num_envs(),
                     " = ", expected));
  }
  for (int i = 0; i < request.observations_size(); ++i) {
    if (!std::isfinite(request.observations(i))) {
      return absl::InvalidArgumentError(absl::StrCat(
          "InferRequest.observations[", i, "] must be finite, got ", request.observations(i)));
    }
  }
  COSAFE_ASSIGN_OR_RETURN(const std::shared_ptr<Run> run,
                          FindRun(request.run_id(), "InferRequest.run_id"));
  if (request.obs_dim() != run->obs_dim) {
    return absl::InvalidArgumentError(
        absl::StrCat("InferRequest.obs_dim must equal the run's obs_dim ", run->obs_dim, ", got ",
                     request.obs_dim()));
  }
  const Eigen::MatrixXd obs = Eigen::Map<const Eigen::MatrixXd>(
      request.observations().data(), request.obs_dim(), request.num_envs());
  const bool deterministic =
      request.has_deterministic() ? request.deterministic() : run->service->options().deterministic;
  absl::StatusOr<PolicyServerService::InferResult> result =
      run->service->Infer(request.policy(), obs, deterministic);
  if (!result.ok()) {
    return Prefixed(result.status(),
                    absl::IsNotFound(result.status()) ? "InferRequest.policy: " : "");
  }
  response->mutable_actions()->Assign(result->actions.data(),
                                      result->actions.data() + result->actions.size());
  response->set_act_dim(static_cast<int>(result->actions.rows()));
  response->set_num_envs(request.num_envs());
  response->set_policy_version(result->version);
  return absl::OkStatus();
}

grpc::Status PolicyServerGrpcHost::Configure(grpc::ServerContext* /*context*/,
                                             const pv1::ConfigureRequest* request,
                                             pv1::ConfigureResponse* response) {
  return ToGrpcStatus(DoConfigure(*request, response));
}

grpc::Status PolicyServerGrpcHost::LoadCheckpoint(grpc::ServerContext* /*context*/,
                                                  const pv1::LoadCheckpointRequest* request,
                                                  pv1::LoadCheckpointResponse* response) {
  return ToGrpcStatus(DoLoadCheckpoint(*request, response));
}

grpc::Status PolicyServerGrpcHost::GetStats(grpc::ServerContext* /*context*/,
                                            const pv1::GetStatsRequest* request,
                                            pv1::PolicyServerStats* response) {
  return ToGrpcStatus(DoGetStats(*request, response));
}

grpc::Status PolicyServerGrpcHost::Infer(grpc::ServerContext* /*context*/,
                                         const pv1::InferRequest* request,
                                         pv1::InferResponse* response) {
  return ToGrpcStatus(DoInfer(*request, response));
}

grpc::Status PolicyServerGrpcHost::Release(grpc::ServerContext* /*context*/,
                                           const pv1::ReleaseRequest* request,
                                           pv1::ReleaseResponse* response) {
  if (request->run_id().empty()) {
    return ToGrpcStatus(absl::InvalidArgumentError("ReleaseRequest.run_id is empty"));
  }
  absl::MutexLock configure_lock(&configure_mu_);
  std::shared_ptr<Run> run;
  {
    absl::MutexLock lock(&mu_);
    auto it = runs_.find(request->run_id());
    if (it != runs_.end()) {
      run = std::move(it->second);
      runs_.erase(it);
    }
  }
  if (run != nullptr) run->service->Stop();
  response->set_released(run != nullptr);
  return grpc::Status::OK;
}

}  // namespace cosafe::services
