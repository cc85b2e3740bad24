// `cosafe report --chapter 3 -o DIR` (issue 6): the thesis's chapter 3
// results (Tables 3.1 and 3.2, Fig. 3.5, the soft limb's Figs. 3.7-3.8)
// recomputed from what the learner stored in the metrics store, next to the
// thesis's numbers.
//
// Run selection (as `--chapter 2`, both in clients/cli/chapter_report_common.h):
// runs are grouped by RunRecord.experiment_name; within an experiment, per
// seed, only the newest FINISHED run counts (older, failed,
// cancelled and running runs are ignored). A metric's value is its latest
// point (highest step). Experiments are recognised by name, and a name may
// carry a suffix ("dubins_table_3_1_filtered_quick"): each suffix is its own
// table, so quick runs are never mixed with full ones.
// - Table 3.1: "dubins_table_3_1_<method><suffix>", method one of
//   unconstrained, reward_penalty, lr, recovery_rl, filtered; per run
//   eval/filtered/{mean_return,safety_rate} when the run has either, else
//   eval/task/{mean_return,safety_rate}. Cells are mean ± sample std over
//   seeds (metrics/statistics.h; std 0 for one seed) with the seed count.
//   A line says whether the thesis's pattern holds: the Filtered policy has
//   safety rate 1.000 and the highest return among the methods with safety
//   rate 1.000 (rates that round to 1.000).
// - Fig. 3.5: the same filtered experiments' sweep/<k>/{eps2,mean_return,
//   safety_rate}: per eps2, mean over seeds with ± std error bars, return and
//   safety rate against eps2 in two panels; Alg. 1's estimate (mean over
//   seeds of alg1/eps2) is a blue cross on each curve (interpolated).
// - Table 3.2: "dubins_table_3_2<suffix>": wrap/<p>/{safety_rate,
//   unfiltered_safety_rate,mean_return,intervention_rate} for p in
//   co_trained, ppo, ddpg, td3, random.
// - Soft limb: "soft_limb_safety_filter<suffix>": limb/{unfiltered,filtered}/
//   {max_theta_deg,time_outside_fraction}; limb/hw/<k>/{eps2,
//   mean_time_to_unsafe_s,safety_rate} (thesis Fig. 3.8: the time until the
//   limb leaves the safe region grows with eps2; the report says whether the
//   measured means are monotone). Figs. 3.7 and 3.8 are rebuilt from the
//   newest run with their data, drawn as the learner draws them
//   (services/learner/limb_evaluation.cc, libs/report/soft_limb_figures.h):
//   Fig. 3.7 from the artifact limb_value_grid.csv (V over theta at zero
//   velocity; contours at 0, 90 and the run's filter/eps2) with the
//   trajectories limb/unfiltered and limb/filtered; Fig. 3.8 with one panel
//   per trajectory limb/hw/<k> (trial 0 of eps2 = limb/hw/<k>/eps2, coloured
//   by V on its frames, titled with limb/hw/<k>/mean_time_to_unsafe_s over
//   the learner's 5 trials). Only when no run has the data is the newest
//   run's artifact fig_3_7.svg or fig_3_8.svg embedded (an SVG with
//   scripts, event handlers or foreign objects is refused with a note).
//   Data that cannot be drawn becomes a note.
// A section without runs is skipped with a one-line note.
#pragma once

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/store/metrics_store.h"
#include "services/metrics_store/metrics_reader.h"

namespace cosafe::cli {

struct Chapter3ReportOptions {
  int return_digits = 2;  // decimals of returns and times, [0, 6]; default 2 (as the thesis)
  int rate_digits = 3;  // decimals of safety/intervention rates, [0, 6]; default 3 (as the thesis)
};

// InvalidArgument naming the field.
absl::Status ValidateChapter3ReportOptions(const Chapter3ReportOptions& options);

// Everything the report consists of. Markdown files are GitHub tables with
// a "thesis" column; a skipped section is its one-line note.
struct Chapter3Report {
  std::string index_html;  // self-contained page, SVG inline
  std::string table_3_1_md;
  std::string table_3_2_md;
  std::string soft_limb_md;
  // Fig. 3.5 as a standalone SVG (both panels), of the first Table 3.1
  // suffix with sweep data (no suffix before any other); empty without one.
  std::string fig_3_5_svg;
  // Figs. 3.7 and 3.8 rebuilt from the data, of the first soft-limb suffix
  // having it (no suffix before any other); empty without (a stored
  // artifact embedded instead is not copied here).
  std::string fig_3_7_svg;
  std::string fig_3_8_svg;
};

// Reads every run of the store. Store errors pass through; malformed data
// (an unreadable artifact, a sweep point without its eps2) becomes a note.
absl::StatusOr<Chapter3Report> RenderChapter3Report(services::MetricsReader& reader,
                                                    const Chapter3ReportOptions& options = {});
// The same over a local store.
absl::StatusOr<Chapter3Report> RenderChapter3Report(store::MetricsStore& store,
                                                    const Chapter3ReportOptions& options = {});

// Renders and writes `out_dir`/{index.html, table_3_1.md, table_3_2.md,
// soft_limb.md, fig_3_5.svg, fig_3_7.svg, fig_3_8.svg}, creating `out_dir`,
// each file atomically (report::WriteFileAtomically); a figure that is empty
// in the Chapter3Report is not written and a stale file of it is removed. Returns index.html's path. Nothing is
// written when rendering fails.
absl::StatusOr<std::string> WriteChapter3Report(services::MetricsReader& reader,
                                                const std::string& out_dir,
                                                const Chapter3ReportOptions& options = {});
// The same over a local store.
absl::StatusOr<std::string> WriteChapter3Report(store::MetricsStore& store,
                                                const std::string& out_dir,
                                                const Chapter3ReportOptions& options = {});

}  // namespace cosafe::cli
