// `cosafe report --chapter 2 -o DIR`: the thesis's chapter 2 results (§2.5.2,
// Figs. 2.6-2.10: total DTW and time of completion of the baseline and the
// co-safe ego, their reductions) recomputed from what the learner stored
// for its co-safe runs (services/learner/co_safe_run.h lists the keys), next
// to the thesis's numbers. Also the pieces `cosafe report RUN` and
// `cosafe run` use for one co-safe run (CoSafeRunResult, CoSafeTrialFigure).
//
// Run selection (as `--chapter 3`, both in clients/cli/chapter_report_common.h):
// runs are grouped by RunRecord.experiment_name; within an experiment, per
// seed, only the newest FINISHED run counts. A metric's value is its latest
// point. Experiments:
// "cosafe_2agents", "cosafe_4agents", "cosafe_8agents" and
// "cosafe_heterogeneous", each possibly with a suffix ("cosafe_2agents_quick";
// each suffix is its own table, so quick and full runs are never mixed);
// other experiments whose runs are tagged recipe=co_safe follow as their own
// tables ("beyond the thesis"). A run counts when it has
// cosafe/co_safe/total_dtw_mean.
//
// Per experiment (a table in chapter2.md and index.html):
// - Baseline and co-safe rows: total DTW and total ToC as mean ± sample std
//   over seeds of each run's mean over its trials (cosafe/<v>/total_*_mean),
//   the success rate (mean ± std over seeds), collision events (summed over
//   seeds) and the minimum separation (smallest over seeds);
// - "Reduction": 100 (baseline - co-safe) / baseline of the seed means of the
//   totals, shown as a change ("−64.1 %" is the thesis's 64.1 % reduction);
// - "Thesis": 64.1 % / 24.1 % (cosafe_2agents, Fig. 2.8) and 44.7 % / 28.4 %
//   (cosafe_4agents, Fig. 2.10); "beyond the thesis" for the others and for a
//   run whose env/num_agents differs from the experiment's N;
// - the training time (time/train_seconds, mean ± std over seeds) and a
//   per-seed table; per-agent DTW and ToC (means over seeds).
// Figures rebuilt from the data (never the stored SVG artifacts): trial 0's
// trajectories of baseline and co-safe (co_safe/scenario, co_safe/<v>/joint,
// co_safe/<v>/solo/<i>; Figs. 2.6, 2.7, 2.9) of the run with the smallest
// seed having them, and the per-agent bars of DTW and ToC (Figs. 2.8, 2.10;
// seed means with the std over seeds as error bars). A section of a known
// experiment without runs is a one-line note.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/experiment/co_safe_eval.h"
#include "libs/report/co_safe_figures.h"
#include "libs/store/metrics_store.h"
#include "services/metrics_store/metrics_reader.h"

namespace cosafe::cli {

// One evaluated ego variant (cosafe/<v>/...; NaN where absent).
struct CoSafeVariantResult {
  bool present = false;  // cosafe/<v>/total_dtw_mean exists
  double total_dtw_mean = 0, total_dtw_std = 0;
  double total_toc_s_mean = 0, total_toc_s_std = 0;
  double success_rate = 0, collision_events = 0;
  double min_separation = 0, min_margin = 0, min_margin_both = 0;
  double trials = 0;
  std::vector<double> agent_dtw,
      agent_toc_s;  // agent/<i>/..., i = 0.. while present
};

// One co-safe run's stored scalars (latest values).
struct CoSafeRunResult {
  CoSafeVariantResult baseline, co_safe;
  // 100 (baseline - co-safe) / baseline of the mean totals; NaN without a
  // baseline (recomputed when the stored cosafe/*_reduction_percent is absent).
  double dtw_reduction_percent = 0, toc_reduction_percent = 0;
  int num_agents = 0;  // env/num_agents, else the agents with a DTW; 0 if unknown
  double train_seconds = 0, eval_seconds = 0;  // NaN when absent
};

// From a run's latest metric values (key -> value).
CoSafeRunResult CoSafeResultFromMetrics(const std::map<std::string, double>& latest);

// True for a run of the co-safe recipe: tag recipe=co_safe or the metric
// cosafe/co_safe/total_dtw_mean.
bool IsCoSafeRun(const std::map<std::string, std::string>& tags,
                 const std::map<std::string, double>& latest);

// The thesis's reductions (§2.5.2) for N agents (libs/experiment/co_safe_eval.h).
using experiment::CoSafeThesisReduction;
using experiment::ThesisReduction;

// "−64.1 %" for a reduction of 64.1 %, "+3.0 %" for an increase; "—" for NaN.
std::string ChangeText(double reduction_percent);

// The field size and time step of a run's world from its params
// (environment.multi_agent.field_size / .dt; defaults 20 m and 0.05 s).
double CoSafeFieldSize(const std::map<std::string, std::string>& params);
double CoSafeDt(const std::map<std::string, std::string>& params);

// Trial `episode`'s trajectory figure of variant `variant` ("baseline" or
// "co_safe") from a run's trajectories: the joint paths of co_safe/<v>/joint,
// the solo paths co_safe/<v>/solo/<i> and the goals and D_s of
// co_safe/scenario. nullopt when the joint path or the scenario is absent;
// InvalidArgument naming the trajectory for inconsistent data (frame sizes
// that do not match the scenario's agent count).
absl::StatusOr<std::optional<report::CoSafeTrajectoryFigure>> CoSafeTrialFigure(
    const std::vector<store::Trajectory>& trajectories, const std::string& variant, int64_t episode,
    double field_size, double dt);

// Per-agent bars of DTW (what = "dtw") or ToC ("toc") of baseline against
// co-safe; error bars when `baseline_err`/`co_safe_err` are given.
report::CoSafeBarFigure CoSafeBars(const std::string& what, const std::string& title,
                                   const std::vector<double>& baseline,
                                   const std::vector<double>& co_safe,
                                   const std::vector<double>& baseline_err = {},
                                   const std::vector<double>& co_safe_err = {});

// Everything the chapter report consists of.
struct Chapter2Report {
  std::string index_html;   // self-contained page, SVG inline
  std::string chapter2_md;  // GitHub markdown tables, notes for skipped sections
  // Standalone SVG files by file name: fig_<experiment>_trajectories_
  // {baseline,co_safe}.svg, fig_<experiment>_{dtw,toc}.svg.
  std::map<std::string, std::string> figures;
};

// Reads every run of the store. Store errors pass through; data that cannot
// be drawn becomes a note.
absl::StatusOr<Chapter2Report> RenderChapter2Report(services::MetricsReader& reader);
absl::StatusOr<Chapter2Report> RenderChapter2Report(store::MetricsStore& store);

// Renders and writes `out_dir`/{index.html, chapter2.md, the figures},
// creating `out_dir`, each file atomically; stale fig_*.svg files of an
// earlier report that this one does not have are removed. Returns
// index.html's path. Nothing is written when rendering fails.
absl::StatusOr<std::string> WriteChapter2Report(services::MetricsReader& reader,
                                                const std::string& out_dir);
absl::StatusOr<std::string> WriteChapter2Report(store::MetricsStore& store,
                                                const std::string& out_dir);

}  // namespace cosafe::cli
