// The experiment spec of the Q-learning safety filter recipe
// (q_filter_recipe.h) and the factories the services need to act with its
// agents: what `cosafe run examples/quickstart.yaml` converts the file into.
//
// A spec is a Q-filter recipe when its safety mode is q_filter with a safety
// agent trained beside the task agent (no checkpoint) and either
//  * the double integrator or the Dubins car with SAC task and safety
//    agents (§3.6), or
//  * the soft limb with discrete actions and DQN task and safety agents
//    (§3.7.2);
// and also when the Dubins car's task algorithm is recovery_rl (Recovery RL
// [47], Table 3.1: the recipe with the risk reward, q_filter_recipe.h). The
// recipe's own defaults (DefaultTask/SafetySacOptions, DefaultTask/
// SafetyDqnOptions, DefaultRecipeAlg1Options: smaller networks and a
// schedule sized for the budgets here) are the base; every field the spec
// sets overrides them.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "libs/experiment/q_filter_recipe.h"
#include "libs/rl/algorithm.h"
#include "libs/safety/q_filter.h"
#include "proto/cosafe/experiment/v1/experiment.pb.h"

namespace cosafe::experiment {

// True when `spec` selects the Q-filter recipe (see the file comment).
bool IsQFilterRecipeSpec(const ::cosafe::experiment::v1::ExperimentSpec& spec);

// The recipe options of one run of `spec` with seed `run_seed`.
// InvalidArgument naming the spec path when a value is out of range or the
// spec is not a Q-filter recipe.
absl::StatusOr<QFilterRecipeOptions> ToQFilterRecipeOptions(
    const ::cosafe::experiment::v1::ExperimentSpec& spec, uint64_t run_seed);

// Builds an untrained algorithm for a named policy of a run; the policy
// server then loads the weights of each PolicyUpdate into a fresh instance.
using PolicyFactory =
    std::function<absl::StatusOr<std::unique_ptr<rl::Algorithm>>(const std::string& policy)>;

// Builds Q_safe from the framed checkpoint bytes (nn/checkpoint.h) of the
// safety agent (the safety filter's eq. 3.5 critic).
using SafetyCriticFactory = std::function<absl::StatusOr<std::unique_ptr<safety::SafetyCritic>>(
    absl::string_view checkpoint_bytes)>;

// Policies "task" and "safety" of the Q-filter recipe: SAC or DQN agents
// with the recipe's options (the shapes the learner's checkpoints have). NotFound for
// another policy name.
PolicyFactory MakeQFilterPolicyFactory(const QFilterRecipeOptions& options);

// Q_safe over the recipe's safety agent: decodes the checkpoint, loads it
// into a fresh agent (MakeRecipeAgent) and wraps it in MakeAgentCritic's
// critic, which then owns the agent.
SafetyCriticFactory MakeQFilterCriticFactory(const QFilterRecipeOptions& options);

// The spec's set fields as flat "path.to.field" -> value strings (the run's
// params in the metrics store): scalars as text, repeated fields as
// "[a, b]", map entries as path.key, enums by name.
std::map<std::string, std::string> SpecParams(
    const ::cosafe::experiment::v1::ExperimentSpec& spec);

}  // namespace cosafe::experiment
