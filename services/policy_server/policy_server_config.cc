#include "services/policy_server/policy_server_config.h"

#include <cmath>
#include <memory>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "google/protobuf/util/message_differencer.h"
#include "libs/core/random.h"
#include "libs/core/status.h"
#include "libs/experiment/algorithm_factory.h"
#include "libs/experiment/q_filter_spec.h"
#include "libs/experiment/spec_convert.h"
#include "libs/transport/bus.h"

namespace cosafe::services {
namespace {

namespace ev1 = ::cosafe::experiment::v1;
using ::google::protobuf::util::MessageDifferencer;

absl::Status CheckName(const std::string& value, absl::string_view field) {
  if (value.size() > transport::kMaxIdLength) {
    return absl::InvalidArgumentError(absl::StrCat("PolicyServerConfig.", field, " has ",
                                                   value.size(), " bytes, at most ",
                                                   transport::kMaxIdLength));
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<ev1::ExperimentSpec> PolicyServerSpecFromConfig(
    const ::cosafe::policy::v1::PolicyServerConfig& config) {
  if (config.has_spec()) {
    const ev1::ExperimentSpec& spec = config.spec();
    if (config.has_algorithm() &&
        !MessageDifferencer::Equals(config.algorithm(), spec.algorithm())) {
      return absl::InvalidArgumentError(
          "PolicyServerConfig.algorithm differs from PolicyServerConfig.spec.algorithm (leave it "
          "unset when spec is set)");
    }
    if (config.has_environment() &&
        !MessageDifferencer::Equals(config.environment(), spec.environment())) {
      return absl::InvalidArgumentError(
          "PolicyServerConfig.environment differs from PolicyServerConfig.spec.environment (leave "
          "it unset when spec is set)");
    }
    if (spec.algorithm().kind() == ev1::ALGORITHM_KIND_UNSPECIFIED) {
      return absl::InvalidArgumentError("PolicyServerConfig.spec.algorithm.kind is unspecified");
    }
    if (spec.environment().kind_case() == ev1::Environment::KIND_NOT_SET) {
      return absl::InvalidArgumentError("PolicyServerConfig.spec.environment is not set");
    }
    return spec;
  }
  if (config.algorithm().kind() == ev1::ALGORITHM_KIND_UNSPECIFIED) {
    return absl::InvalidArgumentError(
        "PolicyServerConfig.algorithm.kind is unspecified (set algorithm or spec)");
  }
  if (config.environment().kind_case() == ev1::Environment::KIND_NOT_SET) {
    return absl::InvalidArgumentError(
        "PolicyServerConfig.environment is not set (set environment or spec)");
  }
  ev1::ExperimentSpec spec;
  spec.set_name(absl::StrCat("policy-server-", config.run_id()));
  *spec.mutable_algorithm() = config.algorithm();
  *spec.mutable_environment() = config.environment();
  return spec;
}

absl::StatusOr<PolicyServerOptions> PolicyServerOptionsFromConfig(
    const ::cosafe::policy::v1::PolicyServerConfig& config) {
  if (config.run_id().empty()) {
    return absl::InvalidArgumentError("PolicyServerConfig.run_id is empty");
  }
  COSAFE_RETURN_IF_ERROR(CheckName(config.run_id(), "run_id"));
  COSAFE_RETURN_IF_ERROR(CheckName(config.primary_policy(), "primary_policy"));
  COSAFE_RETURN_IF_ERROR(CheckName(config.secondary_policy(), "secondary_policy"));
  const std::string primary = config.primary_policy().empty() ? "task" : config.primary_policy();
  if (config.secondary_policy() == primary) {
    return absl::InvalidArgumentError(absl::StrCat(
        "PolicyServerConfig.secondary_policy must differ from primary_policy '", primary, "'"));
  }
  const double p = config.secondary_episode_probability();
  if (!std::isfinite(p) || p < 0.0 || p > 1.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "PolicyServerConfig.secondary_episode_probability must be finite in [0, 1], got ", p));
  }
  if (p > 0.0 && config.secondary_policy().empty()) {
    return absl::InvalidArgumentError(
        "PolicyServerConfig.secondary_episode_probability > 0 needs secondary_policy");
  }
  if (config.random_steps() < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("PolicyServerConfig.random_steps must be >= 0, got ", config.random_steps()));
  }
  COSAFE_ASSIGN_OR_RETURN(const ev1::ExperimentSpec spec, PolicyServerSpecFromConfig(config));
  const absl::string_view env_field =
      config.has_spec() ? "PolicyServerConfig.spec.environment" : "PolicyServerConfig.environment";

  PolicyServerOptions o;
  o.run_id = config.run_id();
  if (experiment::IsQFilterRecipeSpec(spec)) {
    absl::StatusOr<experiment::QFilterRecipeOptions> recipe =
        experiment::ToQFilterRecipeOptions(spec, config.seed());
    if (!recipe.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("PolicyServerConfig.spec: ", recipe.status().message()));
    }
    o.factory = experiment::MakeQFilterPolicyFactory(*recipe);
  } else {
    o.factory = experiment::MakeTaskPolicyFactory(spec, config.seed());
  }
  o.primary_policy = primary;
  o.secondary_policy = config.secondary_policy();
  o.secondary_episode_probability = p;
  o.deterministic = config.deterministic();
  o.random_steps = config.random_steps();
  absl::StatusOr<sim::EnvFactory> env_factory = experiment::MakeEnvFactory(spec.environment());
  if (!env_factory.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat(env_field, ": ", env_factory.status().message()));
  }
  absl::StatusOr<std::unique_ptr<sim::Env>> env = (*env_factory)();
  if (!env.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(env_field, ": ", env.status().message()));
  }
  o.action_space = (*env)->action_space();
  o.seed = core::DeriveSeed(config.seed(), kPolicyServerSeedStream);
  COSAFE_RETURN_IF_ERROR(ValidatePolicyServerOptions(o));
  return o;
}

}  // namespace cosafe::services
