// The co-safe PPO run (thesis ch. 2) as the learner executes it: glue
// between libs/experiment's recipe and evaluation, libs/report's figures and
// the metrics store (the libraries do not depend on each other).
//
// On-policy PPO with 10M env steps per setting needs about a thousand steps
// per second on two cores; the pipeline's round trips (env-sim ->
// policy-server -> env-sim, docs/BENCHMARKS.md) would cap it far below
// that, and PPO's ratio needs the behaviour log-probability of every
// action. So the learner runs the co-safe recipe's rollouts in its own
// vectorised worlds (the env-sim's library objects, not a copy) and
// publishes only the results; docs/ARCHITECTURE.md records the decision.
//
// What is stored for run `run_id` (keys read by `cosafe report --chapter 2`):
//   metrics  cosafe/<v>/total_dtw_mean|std, total_toc_s_mean|std,
//            success_rate, collision_events, min_separation, min_margin,
//            min_margin_both,
//            agent/<i>/dtw, agent/<i>/toc_s for v in {baseline, co_safe};
//            cosafe/dtw_reduction_percent, cosafe/toc_reduction_percent;
//            stage/<k>/final_mean_return|success_rate|unsafe_rate|seconds;
//            time/train_seconds, time/eval_seconds
//   trajectories (at most `max_trials` trials):
//            co_safe/scenario  episode k: N frames (start x, y, goal x, y, D_s, alpha, a_max)
//            co_safe/<v>/joint episode k: frames of 2N (x, y per agent) per step
//            co_safe/<v>/solo/<i> episode k: frames (x, y) of agent i alone
//   artifacts co_safe_table.md, fig_trajectories_<v>.svg (trial 0),
//            animation_co_safe.svg, fig_dtw.svg, fig_toc.svg,
//            checkpoints/ego.ckpt, checkpoints/baseline.ckpt
#pragma once

#include <string>

#include "absl/status/status.h"
#include "libs/experiment/co_safe_recipe.h"
#include "services/metrics_store/metrics_client.h"

namespace cosafe::services {


absl::Status StoreCoSafeResult(MetricsClient& metrics, const std::string& run_id,
                               const experiment::CoSafeRecipeOptions& options,
                               const experiment::CoSafeRecipeResult& result, int max_trials);

}  // namespace cosafe::services
