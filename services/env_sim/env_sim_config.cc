#include "services/env_sim/env_sim_config.h"

#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/match.h"
#include "libs/core/status.h"
#include "libs/experiment/spec_convert.h"
#include "libs/experiment/spec_validate.h"
#include "libs/transport/messages.h"

namespace cosafe::services {
namespace {

// The spec's checks of its environment (ranges, finiteness, cross-field
// rules, the environment's own Create): a spec holding only this
// environment, keeping the issues under "environment".
absl::Status ValidateEnvironment(const experiment::v1::Environment& env) {
  experiment::v1::ExperimentSpec spec;
  spec.set_name("env_sim");
  *spec.mutable_environment() = env;
  std::vector<std::string> lines;
  for (const experiment::SpecIssue& issue : experiment::CheckSpec(spec)) {
    if (issue.path == "environment" || absl::StartsWith(issue.path, "environment.")) {
      lines.push_back(absl::StrCat("EnvSimConfig.", issue.path, ": ", issue.message));
    }
  }
  if (lines.empty()) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrJoin(lines, "\n"));
}

}  // namespace

absl::StatusOr<EnvSimOptions> EnvSimOptionsFromConfig(const cosafe::envsim::v1::EnvSimConfig& config) {
  if (config.run_id().empty()) return absl::InvalidArgumentError("EnvSimConfig.run_id is empty");
  if (config.run_id().size() > transport::kMaxIdLength) {
    return absl::InvalidArgumentError(absl::StrCat("EnvSimConfig.run_id has ", config.run_id().size(),
                                                   " bytes, at most ", transport::kMaxIdLength));
  }
  if (!config.has_environment() ||
      config.environment().kind_case() == experiment::v1::Environment::KIND_NOT_SET) {
    return absl::InvalidArgumentError(
        "EnvSimConfig.environment is required: choose one of double_integrator, dubins_car, "
        "soft_limb, multi_agent");
  }
  if (config.has_num_envs() &&
      (config.num_envs() < 1 || config.num_envs() > kMaxEnvSimInstances)) {
    return absl::InvalidArgumentError(absl::StrCat("EnvSimConfig.num_envs must be in [1, ",
                                                   kMaxEnvSimInstances, "], got ",
                                                   config.num_envs()));
  }
  if (config.max_steps() < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("EnvSimConfig.max_steps must be >= 0, got ", config.max_steps()));
  }
  if (config.has_action_timeout_ms() && config.action_timeout_ms() < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "EnvSimConfig.action_timeout_ms must be >= 1, got ", config.action_timeout_ms()));
  }
  COSAFE_RETURN_IF_ERROR(ValidateEnvironment(config.environment()));

  EnvSimOptions o;
  o.run_id = config.run_id();
  o.env_id = config.env_id();
  absl::StatusOr<sim::EnvFactory> factory = experiment::MakeEnvFactory(config.environment());
  if (!factory.ok()) return core::Annotate(factory.status(), "EnvSimConfig.environment");
  o.factory = *std::move(factory);
  o.num_envs = config.has_num_envs() ? config.num_envs() : 1;
  o.seed = config.seed();
  o.max_transitions = config.max_steps();
  o.first_step = config.first_step();
  o.resend_interval = absl::Milliseconds(
      config.has_action_timeout_ms() ? config.action_timeout_ms() : kDefaultActionTimeoutMs);
  // A hosted sim serves a learner in another process: wait for discovery.
  o.match_timeout = kHostedMatchTimeout;
  COSAFE_RETURN_IF_ERROR(ValidateEnvSimOptions(o));
  return o;
}

}  // namespace cosafe::services
