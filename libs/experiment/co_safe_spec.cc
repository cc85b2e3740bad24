#include "libs/experiment/co_safe_spec.h"

#include <vector>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/experiment/spec_convert.h"
#include "libs/rl/ppo.h"

namespace cosafe::experiment {

bool IsCoSafeRecipeSpec(const v1::ExperimentSpec& spec) {
  const v1::SafetyMode mode = spec.safety().mode();
  return spec.environment().kind_case() == v1::Environment::kMultiAgent &&
         spec.algorithm().kind() == v1::ALGORITHM_KIND_PPO &&
         spec.algorithm().checkpoint().empty() &&
         (mode == v1::SAFETY_MODE_UNSPECIFIED || mode == v1::SAFETY_MODE_NONE ||
          mode == v1::SAFETY_MODE_CBF_QP);
}

absl::StatusOr<CoSafeRecipeOptions> ToCoSafeRecipeOptions(const v1::ExperimentSpec& spec,
                                                          uint64_t run_seed) {
  if (!IsCoSafeRecipeSpec(spec)) {
    return absl::InvalidArgumentError(
        "not a co-safe recipe: needs environment.multi_agent, algorithm.kind ppo (no checkpoint) "
        "and safety.mode none or cbf_qp");
  }
  const v1::CbfQpFilter& cbf = spec.safety().cbf_qp();
  if (spec.safety().mode() == v1::SAFETY_MODE_NONE) {
    return absl::InvalidArgumentError(
        "safety.mode: the co-safe recipe evaluates both egos through the ego's CBF-QP "
        "(thesis §2.5.1); use cbf_qp or leave it unset");
  }
  const v1::Evaluation& ev = spec.evaluation();
  if (ev.has_deterministic() && !ev.deterministic()) {
    return absl::InvalidArgumentError(
        "evaluation.deterministic: the co-safe evaluation runs the policy's mean (true)");
  }
  if (ev.seeds_size() > 1) {
    return absl::InvalidArgumentError(
        "evaluation.seeds: the co-safe evaluation takes one seed (trial k uses seed + k)");
  }
  if (ev.every_steps() > 0) {
    return absl::InvalidArgumentError(
        "evaluation.every_steps: the co-safe recipe evaluates after its stages only");
  }
  if (ev.has_unfiltered_baseline() && ev.unfiltered_baseline()) {
    return absl::InvalidArgumentError(
        "evaluation.unfiltered_baseline: the co-safe egos are evaluated filtered only");
  }
  if (ev.wrap_size() > 0) {
    return absl::InvalidArgumentError("evaluation.wrap: Table 3.2 only, not the co-safe recipe");
  }
  CoSafeRecipeOptions o;
  o.seed = run_seed;
  COSAFE_ASSIGN_OR_RETURN(o.world, ToMultiAgentOptions(spec.environment().multi_agent()));
  o.filter_ego_in_training = cbf.apply() == v1::FILTER_PHASE_TRAINING_AND_EVALUATION;
  if (cbf.has_slack_weight()) o.world.slack_weight = cbf.slack_weight();
  if (cbf.has_responsibility()) o.world.neighbour_responsibility = cbf.responsibility();
  o.stages.clear();
  for (const v1::CurriculumStage& s : Stages(spec)) {
    CoSafeStage stage;
    stage.name = s.name().empty() ? "train" : s.name();
    stage.total_steps = s.total_steps();
    stage.lambda_progress = s.has_lambda_progress() ? s.lambda_progress() : o.world.lambda_progress;
    stage.use_safety_rewards =
        s.has_use_safety_rewards() ? s.use_safety_rewards() : o.world.use_safety_rewards;
    o.stages.push_back(stage);
  }
  if (spec.has_num_envs()) o.num_envs = spec.num_envs();
  // PpoOptions' (SB3's) defaults with the thesis's networks and the recipe's
  // rollout shape for the fields the spec leaves unset.
  const v1::PpoHyperparameters& hp = spec.algorithm().ppo();
  COSAFE_ASSIGN_OR_RETURN(o.ppo, ToPpoOptions(hp, 0, o.num_envs));
  const rl::PpoOptions recipe = DefaultCoSafePpoOptions();
  if (!hp.has_n_steps()) o.ppo.n_steps = recipe.n_steps;
  if (!hp.has_batch_size()) o.ppo.batch_size = recipe.batch_size;
  if (hp.policy_hidden_size() == 0) o.ppo.policy_hidden = recipe.policy_hidden;
  if (hp.value_hidden_size() == 0) o.ppo.value_hidden = recipe.value_hidden;
  if (absl::Status s = rl::ValidatePpoOptions(o.ppo, o.num_envs); !s.ok()) {
    return core::Annotate(s, "algorithm.ppo");
  }
  o.baseline_stage = ev.has_baseline_stage() ? ev.baseline_stage() : 0;
  if (o.baseline_stage >= static_cast<int>(o.stages.size())) {
    return absl::InvalidArgumentError(absl::StrCat(
        "evaluation.baseline_stage: ", o.baseline_stage, " is not a stage (the run has ",
        o.stages.size(), ")"));
  }
  o.eval.world = o.world;
  o.eval.trials = ev.has_episodes() ? ev.episodes() : 20;
  o.eval.seed = ev.seeds_size() > 0 ? ev.seeds(0) : 1000;
  o.eval.solo_reference = ev.has_solo_reference() ? ev.solo_reference() : true;
  if (absl::Status s = ValidateCoSafeRecipeOptions(o); !s.ok()) return s;
  return o;
}

}  // namespace cosafe::experiment
