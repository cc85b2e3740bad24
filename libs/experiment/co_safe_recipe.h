// The co-safe PPO recipe of thesis chapter 2 (§2.4–2.5), in process: the
// ego agent of the multi-agent world (sim/multi_agent_world.h) trained with
// PPO through the two-stage curriculum of §2.4.5, then evaluated against
// the goal-reaching baseline on the same random trials (§2.5.1).
//
// Training. One PPO agent (rl/ppo.h; the thesis: actor and critic MLPs
// [256, 256, 256]) acts on a VecEnv of `num_envs` worlds. Stage k runs
// stages[k].total_steps env transitions in worlds whose reward is
// r_prog with lambda_1 = stages[k].lambda_progress, plus r_safe + r_co-safe
// (§2.4.3, eq. 2.4) when stages[k].use_safety_rewards; each stage continues
// the same agent (networks, optimiser state, log-std). The thesis: stage 1
// goal reaching only (lambda_1 = 1), stage 2 all rewards (lambda_1 = 10).
// During training the ego is unfiltered (§2.4.5; filter_ego_in_training
// passes its actions through its CBF-QP too, an ablation beyond the
// thesis), the neighbours are PD-CBF agents.
//
// Baseline (Figs. 2.6(a), 2.9(a)). The ego policy at the end of stage
// `baseline_stage` (default 0: the goal-reaching stage, trained without the
// neighbours' h and alpha mattering to its reward). It is the policy the
// thesis calls "trained for goal reaching only"; taking it as the snapshot
// of the first curriculum stage makes the comparison isolate the co-safe
// rewards of stage 2 and halves the training cost. At evaluation both the
// baseline and the co-safe ego pass the ego's own CBF-QP (filter_ego), so
// the comparison is between equally safe systems.
//
// Evaluation. experiment::EvaluateCoSafe (co_safe_eval.h) on
// eval.trials random trials from eval.seed, for the baseline and the
// co-safe ego alike: every agent's solo and joint trajectory, DTW and time
// of completion per agent and in total, collisions and minimum separation,
// and the percentage reductions of total DTW and ToC (CompareCoSafe).
//
// Determinism: same options => the same networks and the same evaluation
// (one thread; PPO's streams derive from ppo.seed, the worlds' episode
// seeds from `seed`).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/experiment/co_safe_eval.h"
#include "libs/nn/checkpoint.h"
#include "libs/rl/algorithm.h"
#include "libs/rl/ppo.h"
#include "libs/sim/multi_agent_world.h"

namespace cosafe::experiment {

// One curriculum stage (§2.4.5).
struct CoSafeStage {
  std::string name = "train";      // label in progress and metrics
  int64_t total_steps = 100000;    // env transitions of this stage, >= 1 (rounded up to whole
                                   // PPO rollouts of n_steps x num_envs)
  double lambda_progress = 1.0;    // lambda_1 of r_prog, 1/m, finite
  bool use_safety_rewards = false; // add r_safe + r_co-safe
};

// PpoOptions with the thesis's [256, 256, 256] actor and critic, n_steps
// 1024, batch 256; everything else PpoOptions' (SB3's) defaults.
rl::PpoOptions DefaultCoSafePpoOptions();

struct CoSafeRecipeOptions {
  // The training world; each stage overrides lambda_progress and
  // use_safety_rewards, filter_ego is filter_ego_in_training. Default: the world's.
  sim::MultiAgentWorldOptions world;
  // In order, >= 1. Default: the thesis's two stages at 5M steps each.
  std::vector<CoSafeStage> stages = {
      {"goal_reaching", 5'000'000, 1.0, false},
      {"co_safe", 5'000'000, 10.0, true},
  };
  // The stage whose final policy is the baseline ego, in [0, stages) or -1
  // for none (then only the co-safe ego is evaluated); default 0.
  int baseline_stage = 0;
  // Pass the ego's training actions through its CBF-QP; default false (the
  // thesis, §2.4.5: unfiltered during training).
  bool filter_ego_in_training = false;
  // Worlds stepped together, >= 1; default 8.
  int num_envs = 8;
  // PPO; seed is overwritten with the recipe seed's PPO stream. Default:
  // PpoOptions with [256, 256, 256] actor and critic (the thesis).
  rl::PpoOptions ppo = DefaultCoSafePpoOptions();
  // The evaluation's trials, seed and DTW settings; its world is always
  // `world` with filter_ego set (eval.world is ignored).
  CoSafeEvalOptions eval;
  // Run seed: PPO's streams and the training worlds' episode seeds.
  uint64_t seed = 0;
  // Progress callback cadence, env transitions, >= 0 (0 = every PPO
  // rollout); default 0.
  int64_t progress_every_steps = 0;
};

// InvalidArgument naming the field.
absl::Status ValidateCoSafeRecipeOptions(const CoSafeRecipeOptions& options);

struct CoSafeProgress {
  std::string phase;          // "train", "eval_baseline", "eval_co_safe"
  int stage = 0;              // index of the stage being trained
  std::string stage_name;
  int64_t steps = 0;          // env transitions so far, all stages
  int64_t total_steps = 0;    // sum of the stages' budgets
  int64_t episodes = 0;       // finished training episodes, all stages
  double mean_return = 0.0;   // last 100 training episodes of this stage (NaN before one)
  double success_rate = 0.0;  // ego reached its goal
  double unsafe_rate = 0.0;   // episodes with an unsafe ego step
  double mean_length = 0.0;
  double steps_per_second = 0.0;
  double elapsed_seconds = 0.0;
  std::vector<rl::Metric> metrics;  // PPO's latest update
};

// Return false to cancel: the recipe then stops with Cancelled after the
// rollout during which the callback ran (callbacks come every
// progress_every_steps, at least once per rollout, and before each
// evaluation).
using CoSafeCallback = std::function<bool(const CoSafeProgress&)>;

struct CoSafeStageSummary {
  std::string name;
  int64_t steps = 0;
  double seconds = 0.0;
  double final_mean_return = 0.0;
  double final_success_rate = 0.0;
  double final_unsafe_rate = 0.0;
};

struct CoSafeRecipeResult {
  std::unique_ptr<rl::Ppo> ego;                    // the co-safe ego (end of the last stage)
  nn::ckpt_pb::Checkpoint baseline_checkpoint;     // the baseline ego (when baseline_stage >= 0)
  bool has_baseline = false;
  CoSafeEvalResult baseline;                       // when has_baseline
  CoSafeEvalResult co_safe;
  CoSafeComparison comparison;                     // when has_baseline
  std::vector<CoSafeStageSummary> stages;
  int64_t train_steps = 0;
  double train_seconds = 0.0;
  double eval_seconds = 0.0;
};

// Trains and evaluates (see the file comment). `callback` may be empty.
absl::StatusOr<CoSafeRecipeResult> RunCoSafeRecipe(const CoSafeRecipeOptions& options,
                                                   const CoSafeCallback& callback);

// The deterministic policy of a PPO ego as the world's EgoPolicy (borrows
// `ego`, which must outlive the function; Act's buffers are reused, the
// returned vector is a copy). A failed Act yields NaN actions, which the
// evaluation rejects with an error naming the step.
sim::EgoPolicy EgoPolicyOf(rl::Algorithm* ego);

}  // namespace cosafe::experiment
