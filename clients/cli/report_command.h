// `cosafe report RUN -o DIR` (issue 4): reads what the learner stored for a
// run from the metrics store (a MetricsReader: the local SQLite file with
// --db or a remote metrics store with --server, the page is the same but
// for the footer naming the source) and writes one self-contained HTML page,
// DIR/index.html, with SVG figures (libs/report).
//
// Everything is optional: a section whose data is absent is skipped, so a
// report can be written for any run (running, failed, or a foreign one).
// What is read, by the learner's conventions:
// - the run record, its tags and params, the spec (YAML text) and the list
//   of artifacts;
// - metrics: "train/<m>" training curves over environment steps
//   (train/mean_return and train/safety_rate first), "task/<m>" and
//   "safety/<m>" per-agent update metrics, "eval/<policy>/<stat>" (the
//   results table: one row per policy, one column per stat, latest values;
//   curves when evaluated more than once), the scalars "filter/eps2",
//   "filter/conservative_eps2", "alg1/eps2", "alg1/trials"; every other key
//   under "Other metrics";
// - artifact value_grid.csv (x,v,v_safe,pi_safe,in_safe_box,analytic_safe,
//   discrete_safe; v outer, x inner): thesis Fig. 3.4: V_safe with the
//   analytic safe set, the eps2 = 0, chosen-eps2 and conservative contours
//   and the safe box; pi_safe with the analytic contour; the learned safe
//   sets' agreement with the analytic one. value_grid_box.csv (the finer
//   grid over the safe box; also accepted as value_box_grid.csv) the same
//   over the box. alg1_trials.csv: Alg. 1's start -> final states over
//   V_safe, and the trial table;
// - trajectories named "<prefix>/<k>" with frame_dim >= 2: one x-v plot per
//   prefix with up to max_trajectories paths;
// - training episodes: return per episode and the violation rate over a
//   sliding window.
// - a co-safe run (thesis ch. 2; the keys of services/learner/co_safe_run.h):
//   section "Co-safe evaluation (thesis §2.5)" with the totals of baseline
//   and co-safe ego (cosafe/<v>/*), the measured change beside the thesis's
//   (2 and 4 agents), per-agent DTW and ToC, the curriculum's stages
//   (stage/<k>/*) and timings; trial 0's fields rebuilt from the
//   trajectories co_safe/scenario, co_safe/<v>/joint, co_safe/<v>/solo/<i>
//   (else the artifacts fig_trajectories_<v>.svg), the per-agent bars and
//   the animation (rebuilt, else the artifact animation_co_safe.svg, vetted).
//   The co_safe/* trajectories are then left out of the generic plots; the
//   per-stage curves train/<stage>/* are under "Training".
#pragma once

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/store/metrics_store.h"
#include "services/metrics_store/metrics_reader.h"

namespace cosafe::cli {

struct RunReportOptions {
  int max_trajectories = 10;    // paths per trajectory plot, >= 1; default 10
  int violation_window = 100;   // episodes in the sliding violation rate and mean return, >= 1; default 100
  int max_line_points = 2000;   // points per plotted series (evenly thinned beyond), >= 10; default 2000
};

// InvalidArgument naming the field.
absl::Status ValidateRunReportOptions(const RunReportOptions& options);

// The report page of `run_id` (HTML text). NotFound naming the id for an
// unknown run; other store errors pass through. A malformed artifact
// becomes a note in its section, not an error.
absl::StatusOr<std::string> RenderRunReport(services::MetricsReader& reader,
                                            const std::string& run_id,
                                            const RunReportOptions& options = {});
// The same over a local store.
absl::StatusOr<std::string> RenderRunReport(store::MetricsStore& store, const std::string& run_id,
                                            const RunReportOptions& options = {});

// Renders the report and writes it atomically to `out_dir`/index.html,
// creating `out_dir`; returns the file's path. Nothing is written when the
// run is unknown (NotFound naming the id) or rendering fails.
absl::StatusOr<std::string> WriteRunReport(services::MetricsReader& reader,
                                           const std::string& run_id, const std::string& out_dir,
                                           const RunReportOptions& options = {});
// The same over a local store.
absl::StatusOr<std::string> WriteRunReport(store::MetricsStore& store, const std::string& run_id,
                                           const std::string& out_dir,
                                           const RunReportOptions& options = {});

}  // namespace cosafe::cli
