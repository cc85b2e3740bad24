#include "services/learner/limb_evaluation.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"
#include "libs/report/grid.h"
#include "libs/report/soft_limb_figures.h"
#include "libs/sim/soft_limb.h"

namespace cosafe::services {
namespace {

std::vector<report::Point2> ThetaPath(const experiment::LimbRollout& r) {
  std::vector<report::Point2> out;
  out.reserve(r.frames.size());
  for (const experiment::LimbFrame& f : r.frames) out.push_back({f.theta_x_deg, f.theta_y_deg});
  return out;
}

}  // namespace

absl::StatusOr<LimbEvaluation> EvaluateSoftLimb(const experiment::QFilterRecipeOptions& recipe,
                                                safety::SafetyCritic& critic, double eps2,
                                                const LimbEvaluationOptions& options) {
  if (recipe.env_kind != experiment::RecipeEnvKind::kSoftLimb) {
    return absl::InvalidArgumentError("EvaluateSoftLimb: the recipe is not a soft-limb one");
  }
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("eps2", eps2));
  if (options.hardware_eps2.empty()) {
    return absl::InvalidArgumentError("LimbEvaluationOptions.hardware_eps2 must not be empty");
  }
  if (options.trials < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("LimbEvaluationOptions.trials must be >= 1, got ", options.trials));
  }
  LimbEvaluation out;
  const std::vector<int> diamond = sim::DiamondSequence(recipe.soft_limb.decision_period_s);
  const int length = static_cast<int>(diamond.size());
  const uint64_t reset_seed = core::DeriveSeed(options.seed, 1);
  for (const bool filtered : {false, true}) {
    COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::SoftLimb> env,
                            experiment::CreateLimbForSequence(recipe.soft_limb, length));
    COSAFE_ASSIGN_OR_RETURN(experiment::LimbRollout r,
                            experiment::RunLimbSequence(*env, reset_seed, diamond,
                                                        filtered ? &critic : nullptr, eps2));
    (filtered ? out.filtered : out.unfiltered) = std::move(r);
  }
  experiment::LimbSweepOptions sweep;
  sweep.env = recipe.soft_limb;
  sweep.env.hardware_like = true;
  sweep.eps2_values = options.hardware_eps2;
  sweep.trials_per_eps2 = options.trials;
  sweep.base_seed = options.seed;
  COSAFE_ASSIGN_OR_RETURN(out.hardware, experiment::LimbEps2Sweep(sweep, critic));

  experiment::LimbGridOptions grid;
  grid.nx = grid.ny = options.grid_cells;
  grid.unsafe_angle_deg = recipe.soft_limb.unsafe_angle_deg;
  COSAFE_ASSIGN_OR_RETURN(out.grid, experiment::ComputeLimbValueGrid(critic, grid));
  out.grid_csv = experiment::LimbValueGridCsv(out.grid);

  report::LimbValueFigure fig7;
  fig7.value.xs = out.grid.xs;
  fig7.value.ys = out.grid.ys;
  fig7.value.values = out.grid.value;
  fig7.contour_levels = {0.0, 90.0};
  if (eps2 != 0.0 && eps2 != 90.0) fig7.contour_levels.push_back(eps2);
  fig7.safe_radius_deg = recipe.soft_limb.unsafe_angle_deg;
  fig7.unfiltered = ThetaPath(out.unfiltered);
  fig7.filtered = ThetaPath(out.filtered);
  COSAFE_ASSIGN_OR_RETURN(out.fig_3_7_svg, report::RenderLimbValueFigure(fig7));

  report::LimbEps2Figure fig8;
  fig8.safe_radius_deg = recipe.soft_limb.unsafe_angle_deg;
  for (const experiment::LimbEps2Result& e : out.hardware.per_eps2) {
    report::LimbEps2Panel panel;
    panel.eps2 = e.eps2;
    panel.mean_time_s = e.mean_time_s;
    panel.trials = static_cast<int>(e.times_s.size());
    panel.theta_deg = ThetaPath(e.first_trial);
    for (const experiment::LimbFrame& f : e.first_trial.frames) panel.value.push_back(f.value);
    fig8.panels.push_back(std::move(panel));
  }
  COSAFE_ASSIGN_OR_RETURN(out.fig_3_8_svg, report::RenderLimbEps2Figure(fig8));
  return out;
}

}  // namespace cosafe::services
