#include "libs/experiment/co_safe_recipe.h"

#include <chrono>
#include <cmath>
#include <limits>
#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/random.h"
#include "libs/core/status.h"
#include "libs/experiment/policy_eval.h"
#include "libs/sim/vec_env.h"

namespace cosafe::experiment {
namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

sim::MultiAgentWorldOptions StageWorld(const CoSafeRecipeOptions& options,
                                       const CoSafeStage& stage) {
  sim::MultiAgentWorldOptions o = options.world;
  o.filter_ego = options.filter_ego_in_training;
  o.lambda_progress = stage.lambda_progress;
  o.use_safety_rewards = stage.use_safety_rewards;
  return o;
}

// The evaluation options: eval's trials and seeds in the training world,
// the ego through its CBF-QP.
CoSafeEvalOptions EvalOptionsOf(const CoSafeRecipeOptions& options) {
  CoSafeEvalOptions eval = options.eval;
  eval.world = options.world;
  eval.world.filter_ego = true;
  return eval;
}

absl::StatusOr<CoSafeEvalResult> Evaluate(const CoSafeRecipeOptions& options, rl::Algorithm* ego) {
  return EvaluateCoSafe(EvalOptionsOf(options), EgoPolicyOf(ego));
}

}  // namespace

rl::PpoOptions DefaultCoSafePpoOptions() {
  rl::PpoOptions o;
  o.n_steps = 1024;
  o.batch_size = 256;
  o.policy_hidden = {256, 256, 256};
  o.value_hidden = {256, 256, 256};
  return o;
}

absl::Status ValidateCoSafeRecipeOptions(const CoSafeRecipeOptions& options) {
  if (options.stages.empty()) return absl::InvalidArgumentError("stages: at least one stage");
  for (size_t k = 0; k < options.stages.size(); ++k) {
    const CoSafeStage& s = options.stages[k];
    if (s.total_steps < 1) {
      return absl::InvalidArgumentError(absl::StrCat("stages[", k, "].total_steps: must be >= 1"));
    }
    if (!std::isfinite(s.lambda_progress)) {
      return absl::InvalidArgumentError(
          absl::StrCat("stages[", k, "].lambda_progress: must be finite"));
    }
    COSAFE_RETURN_IF_ERROR(core::Annotate(sim::MultiAgentWorld::Create(StageWorld(options, s)).status(),
                                          absl::StrCat("stages[", k, "] world")));
  }
  if (options.baseline_stage < -1 ||
      options.baseline_stage >= static_cast<int>(options.stages.size())) {
    return absl::InvalidArgumentError(absl::StrCat(
        "baseline_stage: must be -1 or a stage index below ", options.stages.size(), ", got ",
        options.baseline_stage));
  }
  if (options.num_envs < 1) return absl::InvalidArgumentError("num_envs: must be >= 1");
  if (options.progress_every_steps < 0) {
    return absl::InvalidArgumentError("progress_every_steps: must be >= 0");
  }
  COSAFE_RETURN_IF_ERROR(core::Annotate(rl::ValidatePpoOptions(options.ppo, options.num_envs), "ppo"));
  return core::Annotate(ValidateCoSafeEvalOptions(EvalOptionsOf(options)), "eval");
}

sim::EgoPolicy EgoPolicyOf(rl::Algorithm* ego) {
  return [act = ActionFnOf(ego, /*deterministic=*/true)](const Eigen::VectorXd& observation) {
    Eigen::VectorXd action(2);
    if (!act(observation, &action).ok()) {
      // Non-finite: the evaluation stops with an error naming the step.
      action.setConstant(std::numeric_limits<double>::quiet_NaN());
    }
    return action;
  };
}

absl::StatusOr<CoSafeRecipeResult> RunCoSafeRecipe(const CoSafeRecipeOptions& options,
                                                   const CoSafeCallback& callback) {
  COSAFE_RETURN_IF_ERROR(ValidateCoSafeRecipeOptions(options));
  const Clock::time_point start = Clock::now();
  int64_t total = 0;
  for (const CoSafeStage& s : options.stages) total += s.total_steps;

  CoSafeRecipeResult result;
  rl::PpoOptions ppo_options = options.ppo;
  ppo_options.seed = core::DeriveSeed(options.seed, 1);
  int64_t steps_before = 0;
  int64_t episodes_before = 0;
  for (size_t k = 0; k < options.stages.size(); ++k) {
    const CoSafeStage& stage = options.stages[k];
    const Clock::time_point stage_start = Clock::now();
    sim::VecEnvOptions vec_options;
    vec_options.num_envs = options.num_envs;
    vec_options.seed = core::DeriveSeed(options.seed, 10 + k);
    COSAFE_ASSIGN_OR_RETURN(
        std::unique_ptr<sim::VecEnv> env,
        sim::VecEnv::Create(sim::EnvFactoryFor<sim::MultiAgentWorld>(
                                StageWorld(options, stage)),
                            vec_options));
    if (result.ego == nullptr) {
      COSAFE_ASSIGN_OR_RETURN(result.ego, rl::Ppo::Create(env->observation_space(),
                                                          env->action_space(), ppo_options));
    }
    COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<rl::TrainContext> ctx,
                            rl::TrainContext::Create(env.get(), stage.total_steps));
    COSAFE_RETURN_IF_ERROR(result.ego->BeginTraining(*ctx));
    int64_t next_report = options.progress_every_steps;
    bool stage_done = false;  // result.train_seconds already counts this stage
    const auto progress = [&](absl::string_view phase) {
      CoSafeProgress p;
      p.phase = std::string(phase);
      p.stage = static_cast<int>(k);
      p.stage_name = stage.name;
      p.steps = steps_before + ctx->steps();
      p.total_steps = total;
      p.episodes = episodes_before + ctx->episodes().episodes();
      p.mean_return = ctx->episodes().mean_return();
      p.success_rate = ctx->episodes().success_rate();
      p.unsafe_rate = ctx->episodes().unsafe_rate();
      p.mean_length = ctx->episodes().mean_length();
      p.elapsed_seconds = SecondsSince(start);
      const double train_s = stage_done ? result.train_seconds
                                        : result.train_seconds + SecondsSince(stage_start);
      p.steps_per_second = train_s > 0.0 ? static_cast<double>(p.steps) / train_s : 0.0;
      result.ego->AppendMetrics(&p.metrics);
      return p;
    };
    while (ctx->steps() < stage.total_steps) {
      COSAFE_RETURN_IF_ERROR(core::Annotate(result.ego->Step(*ctx), absl::StrCat("stage ", stage.name)));
      if (ctx->steps() >= next_report || ctx->steps() >= stage.total_steps) {
        while (next_report <= ctx->steps()) {
          if (options.progress_every_steps == 0) break;
          next_report += options.progress_every_steps;
        }
        if (callback && !callback(progress("train"))) {
          return absl::CancelledError(absl::StrCat("cancelled in stage ", stage.name));
        }
      }
    }
    CoSafeStageSummary summary;
    summary.name = stage.name;
    summary.steps = ctx->steps();
    summary.seconds = SecondsSince(stage_start);
    summary.final_mean_return = ctx->episodes().mean_return();
    summary.final_success_rate = ctx->episodes().success_rate();
    summary.final_unsafe_rate = ctx->episodes().unsafe_rate();
    result.stages.push_back(summary);
    result.train_seconds += summary.seconds;
    stage_done = true;

    if (static_cast<int>(k) == options.baseline_stage) {
      result.baseline_checkpoint =
          nn::NewCheckpoint(result.ego->name(), steps_before + ctx->steps());
      COSAFE_RETURN_IF_ERROR(result.ego->SaveCheckpoint(&result.baseline_checkpoint));
      result.has_baseline = true;
      if (callback && !callback(progress("eval_baseline"))) {
        return absl::CancelledError("cancelled before the baseline evaluation");
      }
      const Clock::time_point eval_start = Clock::now();
      absl::StatusOr<CoSafeEvalResult> baseline = Evaluate(options, result.ego.get());
      if (!baseline.ok()) return core::Annotate(baseline.status(), "baseline evaluation");
      result.baseline = std::move(*baseline);
      result.eval_seconds += SecondsSince(eval_start);
    }
    steps_before += ctx->steps();
    episodes_before += ctx->episodes().episodes();
  }
  result.train_steps = steps_before;
  if (callback) {
    CoSafeProgress p;
    p.phase = "eval_co_safe";
    p.stage = static_cast<int>(options.stages.size()) - 1;
    p.stage_name = options.stages.back().name;
    p.steps = steps_before;
    p.total_steps = total;
    p.episodes = episodes_before;
    p.mean_return = p.success_rate = p.unsafe_rate = p.mean_length =
        std::numeric_limits<double>::quiet_NaN();
    p.elapsed_seconds = SecondsSince(start);
    p.steps_per_second = result.train_seconds > 0.0
                             ? static_cast<double>(steps_before) / result.train_seconds
                             : 0.0;
    if (!callback(p)) return absl::CancelledError("cancelled before the co-safe evaluation");
  }
  const Clock::time_point eval_start = Clock::now();
  absl::StatusOr<CoSafeEvalResult> co_safe = Evaluate(options, result.ego.get());
  if (!co_safe.ok()) return core::Annotate(co_safe.status(), "co-safe evaluation");
  result.co_safe = std::move(*co_safe);
  result.eval_seconds += SecondsSince(eval_start);
  if (result.has_baseline) result.comparison = CompareCoSafe(result.baseline, result.co_safe);
  return result;
}

}  // namespace cosafe::experiment
