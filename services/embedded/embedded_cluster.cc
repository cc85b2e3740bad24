#include "services/embedded/embedded_cluster.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/random.h"
#include "libs/core/status.h"
#include "libs/experiment/algorithm_factory.h"
#include "libs/experiment/q_filter_spec.h"
#include "libs/experiment/spec_convert.h"
#include "services/cluster/run_config_proto.h"
#include "services/env_sim/env_sim_config.h"
#include "services/policy_server/policy_server_config.h"

namespace cosafe::services {
namespace {

namespace v1 = ::cosafe::experiment::v1;

absl::StatusOr<sim::Space> ActionSpaceOf(const v1::ExperimentSpec& spec) {
  COSAFE_ASSIGN_OR_RETURN(const sim::EnvFactory factory,
                          experiment::MakeEnvFactory(spec.environment()));
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::Env> env, factory());
  return env->action_space();
}

}  // namespace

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
  learner_->Stop();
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
  metrics_->Stop();
  bus_->Stop();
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
  SafetyFilterOptions o;
  o.run_id = config.run_id;
  switch (config.mode) {
    case v1::SAFETY_MODE_Q_FILTER: {
      if (!experiment::IsQFilterRecipeSpec(config.spec)) {
        return absl::UnimplementedError(
            "embedded cluster: q_filter is wired for the Q-filter recipe's SAC critic only");
      }
      COSAFE_ASSIGN_OR_RETURN(const experiment::QFilterRecipeOptions recipe,
                              experiment::ToQFilterRecipeOptions(config.spec, config.seed));
      o.mode = SafetyFilterMode::kQFilter;
      const experiment::SafetyCriticFactory critic = experiment::MakeQFilterCriticFactory(recipe);
      o.critic_factory = [critic](const transport::PolicyUpdate& update) {
        return critic(absl::string_view(reinterpret_cast<const char*>(update.checkpoint.data()),
                                        update.checkpoint.size()));
      };
      break;
    }
    case v1::SAFETY_MODE_CBF_QP:
      return absl::UnimplementedError(
          "embedded cluster: cbf_qp runs are not wired into the pipeline yet");
    default:
      o.mode = SafetyFilterMode::kNone;
      break;
  }
  o.eps2 = config.eps2;
  COSAFE_ASSIGN_OR_RETURN(o.action_space, ActionSpaceOf(config.spec));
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
