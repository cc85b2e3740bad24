// The experiment spec of the co-safe PPO recipe (co_safe_recipe.h): what
// `cosafe run examples/cosafe_2agents.yaml` converts the file into.
//
// A spec is a co-safe recipe when its environment is multi_agent and its
// algorithm is PPO without a checkpoint, with safety mode cbf_qp (or unset;
// none is refused); the thesis trains the ego unfiltered (§2.4.5) and both
// egos pass their CBF-QP at evaluation (§2.5.1). Mapping:
//   environment.multi_agent        -> world (stages override lambda_1 and
//                                     the safety rewards)
//   safety.cbf_qp.apply           -> filter_ego_in_training
//                                     (training_and_evaluation; default
//                                     evaluation only)
//   safety.cbf_qp.slack_weight /
//   responsibility                 -> world.slack_weight /
//                                     neighbour_responsibility
//   budget.stages (or total_steps) -> stages
//   evaluation.baseline_stage      -> baseline_stage (default 0)
//   evaluation.episodes            -> eval.trials (default 20)
//   evaluation.seeds[0]            -> eval.seed (default 1000)
//   evaluation.solo_reference      -> eval.solo_reference (default true)
//   num_envs                       -> num_envs (default 8)
//   algorithm.ppo                  -> ppo (DefaultCoSafePpoOptions' networks,
//                                     n_steps and batch size, PpoOptions'
//                                     defaults otherwise, for unset fields)
// Evaluation fields the recipe has no use for (deterministic false, more
// than one seed, every_steps, unfiltered_baseline true, wrap) and safety.mode
// none are refused naming the field, not ignored.
#pragma once

#include <cstdint>

#include "absl/status/statusor.h"
#include "libs/experiment/co_safe_recipe.h"
#include "proto/cosafe/experiment/v1/experiment.pb.h"

namespace cosafe::experiment {

// True when `spec` selects the co-safe recipe (see the file comment).
bool IsCoSafeRecipeSpec(const ::cosafe::experiment::v1::ExperimentSpec& spec);

// The recipe options of one run of `spec` with seed `run_seed`.
// InvalidArgument naming the spec path when a value is out of range or the
// spec is not a co-safe recipe.
absl::StatusOr<CoSafeRecipeOptions> ToCoSafeRecipeOptions(
    const ::cosafe::experiment::v1::ExperimentSpec& spec, uint64_t run_seed);

}  // namespace cosafe::experiment
