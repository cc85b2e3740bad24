// The soft-limb part of the Q-filter recipe's evaluation (thesis §3.7,
// Figs. 3.7-3.8), run by the learner after FinishQFilterRecipe on a soft-limb
// run: glue between libs/experiment's limb rollouts and libs/report's
// figures (the two libraries do not depend on each other).
//
//   1. The nominal diamond sequence of §3.7.2 on the simulator the safety
//      agent trained on, unfiltered and filtered by eq. 3.5 with the run's
//      eps2 (Fig. 3.7's orange and blue paths).
//   2. The sim-to-real gap: the hardware-like variant (perturbed parameters,
//      sensor noise, actuation delay), `trials` filtered diamonds per eps2
//      of `hardware_eps2`, time until the limb first leaves the 30° circle
//      (Fig. 3.8's t; a larger eps2 should keep it safe longer, §3.7.3).
//   3. V_safe over (theta_x, theta_y) at zero velocity (Fig. 3.7's map) as
//      CSV, and both figures as SVG.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "libs/experiment/q_filter_recipe.h"
#include "libs/experiment/soft_limb_eval.h"
#include "libs/safety/q_filter.h"

namespace cosafe::services {

struct LimbEvaluationOptions {
  std::vector<double> hardware_eps2 = {0.0, 30.0, 60.0, 90.0};  // Fig. 3.8 thresholds, finite, >= 1; default {0, 30, 60, 90}
  int trials = 5;                   // hardware-like trials per eps2, >= 1; default 5 (thesis)
  uint64_t seed = 0;                // trial seeds (experiment::LimbTrialHardwareSeed); default 0
  int grid_cells = 81;              // cells per axis of the value map, >= 2; default 81
};

struct LimbEvaluation {
  experiment::LimbRollout unfiltered;     // diamond on the simulator, no filter
  experiment::LimbRollout filtered;       // diamond on the simulator, eq. 3.5 with eps2
  experiment::LimbSweepResult hardware;   // hardware-like variant, per eps2
  experiment::LimbValueGrid grid;         // V over (theta_x, theta_y), theta' = 0
  std::string grid_csv;                   // experiment::LimbValueGridCsv(grid)
  std::string fig_3_7_svg;                // value map + both diamonds
  std::string fig_3_8_svg;                // one panel per hardware eps2
};

// Runs 1-3 above with `critic` (Q_safe over limb observations) on the
// recipe's soft-limb options. InvalidArgument unless the recipe is a soft-limb
// one and the options are valid; rollout and rendering errors pass through.
absl::StatusOr<LimbEvaluation> EvaluateSoftLimb(const experiment::QFilterRecipeOptions& recipe,
                                                safety::SafetyCritic& critic, double eps2,
                                                const LimbEvaluationOptions& options);

}  // namespace cosafe::services
