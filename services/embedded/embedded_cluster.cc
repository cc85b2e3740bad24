#include "services/embedded/embedded_cluster.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "services/cluster/run_config_proto.h"
#include "services/env_sim/env_sim_config.h"
#include "services/policy_server/policy_server_config.h"
#include "services/safety_filter/safety_filter_config.h"

namespace cosafe::services {

absl::StatusOr<std::unique_ptr<EmbeddedCluster>> EmbeddedCluster::Create(EmbeddedOptions options) {
  if (options.domain_id < 0) {
    return absl::InvalidArgumentError("EmbeddedOptions.domain_id must be >= 0");
  }
  COSAFE_RETURN_IF_ERROR(ValidateLearnerOptions(options.learner));
  std::unique_ptr<EmbeddedCluster> c(new EmbeddedCluster());
  transport::BusOptions bus_options;
  bus_options.domain_id = options.domain_id;
  bus_options.participant_name = "cosafe-embedded";
  COSAFE_ASSIGN_OR_RETURN(c->bus_, transport::CreateBus("inproc", bus_options));
  MetricsStoreOptions store_options;
  store_options.db_path = options.db_path;
  COSAFE_ASSIGN_OR_RETURN(c->metrics_, MetricsStoreService::Create(std::move(store_options)));
  COSAFE_ASSIGN_OR_RETURN(c->learner_, LearnerService::Create(c->bus_.get(), c.get(),
                                                              c->metrics_.get(), options.learner));
  return c;
}

EmbeddedCluster::~EmbeddedCluster() { Stop(); }

absl::Status EmbeddedCluster::Start() {
  COSAFE_RETURN_IF_ERROR(metrics_->Start());
  return learner_->Start();
}

void EmbeddedCluster::Stop() {
  if (stopped_) return;
  stopped_ = true;
  // A Create that failed half-way destroys a cluster whose later parts were
  // never built (a segfault on learner_ when the database was busy).
  if (learner_) learner_->Stop();
  std::map<std::string, RunServices> runs;
  {
    absl::MutexLock lock(&mu_);
    runs.swap(runs_);
  }
  for (auto& [id, services] : runs) {
    if (services.env) services.env->Stop();
    if (services.policy) services.policy->Stop();
    if (services.filter) services.filter->Stop();
  }
  if (metrics_) metrics_->Stop();
  if (bus_) bus_->Stop();
}

absl::Status EmbeddedCluster::StartPolicyServer(const PolicyRunConfig& config) {
  // The distributed policy server's own conversion (the same PolicyServerConfig).
  COSAFE_ASSIGN_OR_RETURN(PolicyServerOptions o,
                          PolicyServerOptionsFromConfig(ToPolicyServerConfig(config)));
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<PolicyServerService> service,
                          PolicyServerService::Create(bus_.get(), std::move(o)));
  absl::MutexLock lock(&mu_);
  RunServices& run = runs_[config.run_id];
  if (run.policy) {
    return absl::AlreadyExistsError(absl::StrCat("run ", config.run_id, " has a policy server"));
  }
  COSAFE_RETURN_IF_ERROR(service->Start());
  run.policy = std::move(service);
  return absl::OkStatus();
}

absl::Status EmbeddedCluster::StartSafetyFilter(const SafetyFilterRunConfig& config) {
  // The distributed safety filter's own conversion (the same SafetyFilterConfig).
  COSAFE_ASSIGN_OR_RETURN(SafetyFilterOptions o,
                          SafetyFilterOptionsFromConfig(ToSafetyFilterConfig(config)));
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<SafetyFilterService> service,
                          SafetyFilterService::Create(bus_.get(), std::move(o)));
  absl::MutexLock lock(&mu_);
  RunServices& run = runs_[config.run_id];
  if (run.filter) {
    return absl::AlreadyExistsError(absl::StrCat("run ", config.run_id, " has a safety filter"));
  }
  COSAFE_RETURN_IF_ERROR(service->Start());
  run.filter = std::move(service);
  return absl::OkStatus();
}

absl::Status EmbeddedCluster::StartEnvSim(const EnvSimRunConfig& config) {
  // The distributed env-sim's own conversion (the same EnvSimConfig).
  COSAFE_ASSIGN_OR_RETURN(EnvSimOptions o, EnvSimOptionsFromConfig(ToEnvSimConfig(config)));
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<EnvSimService> service,
                          EnvSimService::Create(bus_.get(), std::move(o)));
  if (config.before_start) COSAFE_RETURN_IF_ERROR(config.before_start());
  absl::MutexLock lock(&mu_);
  RunServices& run = runs_[config.run_id];
  if (run.env) return absl::AlreadyExistsError(absl::StrCat("run ", config.run_id, " has an env-sim"));
  COSAFE_RETURN_IF_ERROR(service->Start());
  run.env = std::move(service);
  return absl::OkStatus();
}

void EmbeddedCluster::StopRun(const std::string& run_id) {
  RunServices services;
  {
    absl::MutexLock lock(&mu_);
    auto it = runs_.find(run_id);
    if (it == runs_.end()) return;
    services = std::move(it->second);
    runs_.erase(it);
  }
  // env-sim first: nothing new enters the pipeline.
  if (services.env) services.env->Stop();
  if (services.policy) services.policy->Stop();
  if (services.filter) services.filter->Stop();
}

RunServiceStats EmbeddedCluster::Stats(const std::string& run_id) {
  RunServiceStats s;
  absl::MutexLock lock(&mu_);
  auto it = runs_.find(run_id);
  if (it == runs_.end()) return s;
  if (it->second.env) {
    const EnvSimStats e = it->second.env->stats();
    s.env_vector_steps = e.vector_steps;
    s.env_stale_actions = e.stale_actions;
  }
  if (it->second.policy) {
    const PolicyServerStats p = it->second.policy->stats();
    s.policy_answered = p.answered;
    s.policy_swaps = p.swaps;
  }
  if (it->second.filter) {
    const SafetyFilterStats f = it->second.filter->stats();
    s.filter_decisions = f.decisions;
    s.filter_interventions = f.interventions;
    s.filter_nonfinite_replaced = f.nonfinite_replaced;
  }
  return s;
}

}  // namespace cosafe::services
