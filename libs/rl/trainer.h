// The in-process trainer shared by every algorithm: trains for a step
// budget over a VecEnv, evaluates deterministically every K steps on fresh
// environments, reports progress through a callback and checkpoints.
//
// Loop (see algorithm.h for the division of labour):
//   ctx = TrainContext(env, total_steps)        // resets the env
//   algorithm.BeginTraining(ctx)
//   while ctx.steps() < total_steps:
//     algorithm.Step(ctx)                       // collect a chunk + update
//     if a multiple of eval_every_steps was crossed: Evaluate(...)
//     if a multiple of progress_every_steps was crossed (or an evaluation
//       ran): callback(progress)
//     if a multiple of checkpoint_every_steps was crossed: checkpoint
//   final: evaluation (if eval_every_steps > 0 and the last one is stale),
//          callback(progress) with final = true, checkpoint (if a path).
// "Crossed": steps advance in chunks, so the event fires once after the
// Step during which steps passed k * every for some new k.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "libs/rl/algorithm.h"
#include "libs/rl/evaluate.h"
#include "libs/sim/env.h"
#include "libs/sim/vec_env.h"

namespace cosafe::rl {

struct TrainerOptions {
  int64_t total_steps = 100000;       // env transitions (N per vector step), >= 1
  int64_t eval_every_steps = 0;       // 0 = never evaluate; else >= 1
  int eval_episodes = 10;             // episodes per evaluation, >= 1
  uint64_t eval_seed = 0;             // EvalOptions::seed (same starts every evaluation)
  bool eval_deterministic = true;     // evaluate the policy's mode
  int64_t progress_every_steps = 0;   // 0 = after every Algorithm::Step; else >= 1
  std::string checkpoint_path;        // empty = never checkpoint
  int64_t checkpoint_every_steps = 0; // 0 = only at the end; else >= 1 (needs a path)
};

// InvalidArgument naming the field.
absl::Status ValidateTrainerOptions(const TrainerOptions& options);

struct TrainProgress {
  int64_t steps = 0;              // env transitions so far
  int64_t total_steps = 0;        // the budget
  int64_t episodes = 0;           // finished training episodes
  // Over the last 100 finished training episodes (NaN before the first):
  double mean_return = 0.0;
  double mean_cost = 0.0;
  double mean_length = 0.0;
  double success_rate = 0.0;      // goal reached at episode end
  double unsafe_rate = 0.0;       // episodes with an unsafe step
  double steps_per_second = 0.0;  // training throughput since the start (wall clock)
  double elapsed_seconds = 0.0;
  // Latest evaluation (NaN / -1 when none has run yet):
  int64_t eval_steps = -1;        // steps at which it ran
  double eval_mean_return = 0.0;
  double eval_std_return = 0.0;
  double eval_success_rate = 0.0;
  double eval_safety_rate = 0.0;
  double eval_mean_cost = 0.0;
  double eval_mean_length = 0.0;
  bool evaluated_now = false;     // an evaluation ran just before this report
  bool final = false;             // the last report of the run
  std::vector<Metric> metrics;    // Algorithm::AppendMetrics of the latest update
};

using ProgressCallback = std::function<void(const TrainProgress&)>;

// Trains `algorithm` on `train_env` (see the file comment). `eval_factory`
// may be empty when eval_every_steps == 0. `callback` may be empty. Returns
// the final progress report.
absl::StatusOr<TrainProgress> Train(Algorithm& algorithm, sim::VecEnv& train_env,
                                    const sim::EnvFactory& eval_factory,
                                    const TrainerOptions& options,
                                    const ProgressCallback& callback);

}  // namespace cosafe::rl
