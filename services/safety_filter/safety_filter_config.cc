#include "services/safety_filter/safety_filter_config.h"

#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <iterator>
#include <memory>
#include <string>
#include <utility>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "google/protobuf/util/message_differencer.h"
#include "libs/core/status.h"
#include "libs/experiment/q_filter_spec.h"
#include "libs/experiment/spec_convert.h"
#include "libs/transport/messages.h"

namespace cosafe::services {
namespace {

namespace v1 = ::cosafe::experiment::v1;
namespace sf = ::cosafe::safetyfilter::v1;

template <typename T>
absl::StatusOr<T> Annotated(absl::StatusOr<T> value, absl::string_view context) {
  if (!value.ok()) return core::Annotate(value.status(), context);
  return value;
}

absl::Status CheckId(absl::string_view field, const std::string& value) {
  if (value.size() > transport::kMaxIdLength) {
    return absl::InvalidArgumentError(absl::StrCat("SafetyFilterConfig.", field, " has ",
                                                   value.size(), " bytes, at most ",
                                                   transport::kMaxIdLength));
  }
  return absl::OkStatus();
}

// The whole file; NotFound / PermissionDenied / Internal naming the path.
absl::StatusOr<std::vector<uint8_t>> ReadCheckpointFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    const int err = errno;
    const std::string what = absl::StrCat("SafetyFilterConfig.critic_checkpoint: cannot open '",
                                          path, "': ", std::strerror(err));
    if (err == ENOENT) return absl::NotFoundError(what);
    if (err == EACCES) return absl::PermissionDeniedError(what);
    return absl::InvalidArgumentError(what);
  }
  std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(in)),
                             std::istreambuf_iterator<char>());
  if (in.bad()) {
    return absl::InternalError(
        absl::StrCat("SafetyFilterConfig.critic_checkpoint: reading '", path, "' failed"));
  }
  if (bytes.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat("SafetyFilterConfig.critic_checkpoint: '", path, "' is empty"));
  }
  return bytes;
}

// config.environment and spec.environment must agree when both are set.
absl::StatusOr<v1::Environment> EnvironmentOf(const sf::SafetyFilterConfig& c) {
  const bool own = c.has_environment();
  const bool spec = c.has_spec() && c.spec().has_environment();
  if (own && spec &&
      !google::protobuf::util::MessageDifferencer::Equals(c.environment(),
                                                          c.spec().environment())) {
    return absl::InvalidArgumentError(
        "SafetyFilterConfig.environment differs from SafetyFilterConfig.spec.environment (leave "
        "it unset or equal)");
  }
  if (own) return c.environment();
  if (spec) return c.spec().environment();
  return absl::InvalidArgumentError(
      "SafetyFilterConfig.environment is required (or spec.environment): the filter needs the "
      "action space");
}

}  // namespace

absl::StatusOr<SafetyFilterRunPlan> SafetyFilterRunPlanFromConfig(
    const sf::SafetyFilterConfig& c) {
  if (c.run_id().empty()) return absl::InvalidArgumentError("SafetyFilterConfig.run_id is empty");
  COSAFE_RETURN_IF_ERROR(CheckId("run_id", c.run_id()));
  COSAFE_RETURN_IF_ERROR(CheckId("critic_policy", c.critic_policy()));
  if (!v1::SafetyMode_IsValid(c.mode())) {
    return absl::InvalidArgumentError(
        absl::StrCat("SafetyFilterConfig.mode has the unknown value ", c.mode()));
  }
  if (!std::isfinite(c.eps2())) {
    return absl::InvalidArgumentError(
        absl::StrCat("SafetyFilterConfig.eps2 must be finite, got ", c.eps2()));
  }
  if (!v1::SafetyAgentKind_IsValid(c.critic_kind())) {
    return absl::InvalidArgumentError(
        absl::StrCat("SafetyFilterConfig.critic_kind has the unknown value ", c.critic_kind()));
  }
  const bool q_filter = c.mode() == v1::SAFETY_MODE_Q_FILTER;
  const bool cbf_qp = c.mode() == v1::SAFETY_MODE_CBF_QP;
  if (c.has_cbf_qp() && !cbf_qp) {
    return absl::InvalidArgumentError(
        "SafetyFilterConfig.cbf_qp is only valid with mode SAFETY_MODE_CBF_QP");
  }
  if (!q_filter && !c.critic_checkpoint().empty()) {
    return absl::InvalidArgumentError(
        "SafetyFilterConfig.critic_checkpoint is only valid with mode SAFETY_MODE_Q_FILTER");
  }
  if (!q_filter && c.critic_kind() != v1::SAFETY_AGENT_KIND_UNSPECIFIED) {
    return absl::InvalidArgumentError(
        "SafetyFilterConfig.critic_kind is only valid with mode SAFETY_MODE_Q_FILTER");
  }
  COSAFE_ASSIGN_OR_RETURN(const v1::Environment env, EnvironmentOf(c));
  COSAFE_ASSIGN_OR_RETURN(
      const sim::EnvFactory factory,
      Annotated(experiment::MakeEnvFactory(env), "SafetyFilterConfig.environment"));
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::Env> probe, factory());

  SafetyFilterRunPlan plan;
  SafetyFilterOptions& o = plan.options;
  o.run_id = c.run_id();
  o.eps2 = c.eps2();
  o.action_space = probe->action_space();
  o.observation_dim = probe->observation_space().dim();
  plan.state_dim = o.observation_dim;
  plan.act_dim = o.action_space.dim();
  if (!c.critic_policy().empty()) o.critic_policy = c.critic_policy();

  if (q_filter) {
    if (c.critic_kind() == v1::SAFETY_AGENT_KIND_UNSPECIFIED) {
      return absl::InvalidArgumentError(
          "SafetyFilterConfig.critic_kind is required for SAFETY_MODE_Q_FILTER (SAC or DQN)");
    }
    const v1::SafetyAgentKind expected = o.action_space.is_discrete()
                                              ? v1::SAFETY_AGENT_KIND_DQN
                                              : v1::SAFETY_AGENT_KIND_SAC;
    if (c.critic_kind() != expected) {
      return absl::InvalidArgumentError(absl::StrCat(
          "SafetyFilterConfig.critic_kind ", v1::SafetyAgentKind_Name(c.critic_kind()),
          " does not fit the environment's ",
          o.action_space.is_discrete() ? "discrete" : "continuous", " actions (expected ",
          v1::SafetyAgentKind_Name(expected), ")"));
    }
    if (!c.has_spec() || !experiment::IsQFilterRecipeSpec(c.spec())) {
      return absl::UnimplementedError(absl::StrCat(
          "SAFETY_MODE_Q_FILTER needs SafetyFilterConfig.spec to be a Q-filter recipe spec "
          "(q_filter_spec.h: SAC agents on the double integrator or Dubins car, DQN agents on "
          "the soft limb, or Recovery RL on the Dubins car): ",
          c.has_spec() ? "the given spec is not one" : "spec is unset",
          "; Q_safe is built from the recipe's safety agent"));
    }
    COSAFE_ASSIGN_OR_RETURN(experiment::QFilterRecipeOptions recipe,
                            Annotated(experiment::ToQFilterRecipeOptions(c.spec(), c.seed()),
                                      "SafetyFilterConfig.spec"));
    const experiment::SafetyCriticFactory critic = experiment::MakeQFilterCriticFactory(recipe);
    o.mode = SafetyFilterMode::kQFilter;
    o.critic_factory = [critic](const transport::PolicyUpdate& update) {
      return critic(absl::string_view(reinterpret_cast<const char*>(update.checkpoint.data()),
                                      update.checkpoint.size()));
    };
    const std::string& ckpt = c.critic_checkpoint();
    if (absl::StartsWith(ckpt, "run:")) {
      return absl::UnimplementedError(absl::StrCat(
          "SafetyFilterConfig.critic_checkpoint '", ckpt,
          "': the run:<id> form needs the metrics store, which the safety filter does not reach "
          "yet; pass a path on the server"));
    }
    if (!ckpt.empty()) {
      COSAFE_ASSIGN_OR_RETURN(o.initial_critic, ReadCheckpointFile(ckpt));
      transport::PolicyUpdate file_update;
      file_update.checkpoint = o.initial_critic;
      const auto decoded = o.critic_factory(file_update);
      if (!decoded.ok()) {
        return core::Annotate(decoded.status(),
                              absl::StrCat("SafetyFilterConfig.critic_checkpoint '", ckpt,
                                           "' is not the recipe's safety critic"));
      }
    }
    plan.recipe = std::move(recipe);
  } else if (cbf_qp) {
    if (env.kind_case() != v1::Environment::kMultiAgent) {
      return absl::InvalidArgumentError(
          "SAFETY_MODE_CBF_QP needs SafetyFilterConfig.environment.multi_agent");
    }
    const v1::MultiAgentEnv& world = env.multi_agent();
    const v1::CbfQpFilter qp = c.has_cbf_qp() ? c.cbf_qp()
                               : (c.has_spec() && c.spec().safety().has_cbf_qp())
                                   ? c.spec().safety().cbf_qp()
                                   : v1::CbfQpFilter();
    o.mode = SafetyFilterMode::kCbfQp;
    COSAFE_ASSIGN_OR_RETURN(o.world, Annotated(experiment::ToMultiAgentOptions(world),
                                      "SafetyFilterConfig.environment.multi_agent"));
    COSAFE_ASSIGN_OR_RETURN(o.cbf_qp, Annotated(experiment::ToCbfQpFilterOptions(qp, world),
                                      "SafetyFilterConfig.cbf_qp"));
  } else {
    o.mode = SafetyFilterMode::kNone;
  }
  COSAFE_RETURN_IF_ERROR(ValidateSafetyFilterOptions(o));
  return plan;
}

absl::StatusOr<SafetyFilterOptions> SafetyFilterOptionsFromConfig(
    const sf::SafetyFilterConfig& config) {
  COSAFE_ASSIGN_OR_RETURN(SafetyFilterRunPlan plan, SafetyFilterRunPlanFromConfig(config));
  return std::move(plan.options);
}

}  // namespace cosafe::services
