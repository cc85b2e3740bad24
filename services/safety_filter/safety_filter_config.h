// The safety filter of one run from its control-plane config
// (cosafe.safetyfilter.v1.SafetyFilterConfig): the same SafetyFilterOptions
// the embedded cluster builds from a run's spec
// (EmbeddedCluster::StartSafetyFilter), so embedded and distributed runs
// filter identically.
//
// Modes:
//   NONE / UNSPECIFIED  pass-through; the action space comes from
//                       `environment` (or spec.environment), required (the
//                       filter clips to it and checks the action size).
//   Q_FILTER            needs a spec that is a Q-filter recipe
//                       (experiment::IsQFilterRecipeSpec): Q_safe is built by
//                       MakeQFilterCriticFactory(ToQFilterRecipeOptions(spec,
//                       seed)), the recipe's SAC critic. Without one:
//                       Unimplemented (the DQN Q-network of the soft limb and
//                       critics from environment + critic_kind alone come
//                       with a later issue).
//   CBF_QP              environment.multi_agent: the ego's CBF-QP with
//                       cbf_qp's options (unset: spec.safety.cbf_qp, else
//                       every default), dt and a_max from the world.
// critic_checkpoint: a path on the server is read and decoded here (errors
// name the path) and loaded by SafetyFilterService::Create as critic
// version 1 (SafetyFilterOptions.initial_critic); `run:<id>` (the metrics
// store) is Unimplemented.
#pragma once

#include <cstdint>
#include <optional>

#include "absl/status/statusor.h"
#include "libs/experiment/q_filter_recipe.h"
#include "proto/cosafe/safetyfilter/v1/safetyfilter_service.pb.h"
#include "services/safety_filter/safety_filter_service.h"

namespace cosafe::services {

// What a host needs for one run besides the filter's options.
struct SafetyFilterRunPlan {
  SafetyFilterOptions options;
  int state_dim = 0;  // values of an observation
  int act_dim = 0;    // values of an action (1 for a discrete space)
  // Q_FILTER: the recipe the critic comes from (SearchEps2 rolls pi_safe out
  // in its environment); nullopt in the other modes.
  std::optional<experiment::QFilterRecipeOptions> recipe;
};

// Validates every field (InvalidArgument naming it, e.g.
// "SafetyFilterConfig.run_id is empty"; non-finite eps2 rejected) and builds
// the plan. Unimplemented for what is not wired (see the file comment);
// NotFound / PermissionDenied naming the path when critic_checkpoint cannot
// be read.
absl::StatusOr<SafetyFilterRunPlan> SafetyFilterRunPlanFromConfig(
    const cosafe::safetyfilter::v1::SafetyFilterConfig& config);

// The options alone (SafetyFilterRunPlanFromConfig(config)->options).
absl::StatusOr<SafetyFilterOptions> SafetyFilterOptionsFromConfig(
    const cosafe::safetyfilter::v1::SafetyFilterConfig& config);

}  // namespace cosafe::services
