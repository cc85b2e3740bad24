#include "clients/cli/run_command.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <optional>
#include <sstream>
#include <utility>

#include "absl/strings/str_cat.h"
#include "clients/cli/chapter2_report.h"
#include "clients/cli/progress_bar.h"
#include "clients/cli/report_command.h"
#include "clients/cli/table.h"
#include "libs/core/status.h"
#include "libs/experiment/spec_yaml.h"
#include "services/embedded/embedded_cluster.h"

namespace cosafe::cli {
namespace {

constexpr int kExitOk = 0;
constexpr int kExitRunFailed = 1;
constexpr int kExitBadInput = 2;

void PrintError(const absl::Status& status) {
  std::fprintf(stderr, "cosafe: error: %s\n", std::string(status.message()).c_str());
}

double Latest(store::MetricsStore& store, const std::string& run_id, const std::string& key) {
  auto p = store.LatestMetric(run_id, key);
  return p.ok() ? p->value : std::nan("");
}

std::string Cell(double v) { return std::isnan(v) ? "-" : FormatValue(v); }

std::string Mean(double mean) { return std::isfinite(mean) ? FormatValue(mean) : "-"; }

// A change in per cent in ASCII for the terminal: "-64.1 %" for a reduction.
std::string AsciiChange(double reduction_percent) {
  if (!std::isfinite(reduction_percent)) return "-";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%+.1f %%", -reduction_percent);
  return buf;
}

// A co-safe run (thesis ch. 2): baseline against co-safe ego, totals over
// agents (mean +- std over the trials), then the reductions beside the
// thesis's figures.
void PrintCoSafeResults(const std::map<std::string, double>& latest) {
  const CoSafeRunResult r = CoSafeResultFromMetrics(latest);
  Table table({"ego", "total DTW (m)", "+-", "total ToC (s)", "+-", "success", "collisions",
               "min separation (m)"});
  for (size_t c = 1; c < 8; ++c) table.SetAlign(c, Align::kRight);
  for (const auto& [label, v] :
       {std::pair<const char*, const CoSafeVariantResult*>{"baseline", &r.baseline},
        {"co-safe", &r.co_safe}}) {
    if (!v->present) continue;
    table.AddRow({label, Mean(v->total_dtw_mean), Mean(v->total_dtw_std), Mean(v->total_toc_s_mean),
                  Mean(v->total_toc_s_std), FormatPercent(v->success_rate),
                  Cell(v->collision_events), Cell(v->min_separation)});
  }
  std::printf("%s", table.Render().c_str());
  if (r.baseline.present) {
    std::string line = absl::StrCat("total DTW ", AsciiChange(r.dtw_reduction_percent),
                                    ", total ToC ", AsciiChange(r.toc_reduction_percent));
    if (std::optional<CoSafeThesisReduction> t = ThesisReduction(r.num_agents)) {
      absl::StrAppend(&line, " (thesis, ", r.num_agents, " agents, ", t->figure, ": DTW ",
                      AsciiChange(t->dtw_percent), ", ToC ", AsciiChange(t->toc_percent), ")");
    } else if (r.num_agents > 0) {
      absl::StrAppend(&line, " (", r.num_agents,
                      " agents: beyond the thesis, which reports 2 and 4)");
    }
    std::printf("%s\n", line.c_str());
  }
  std::vector<std::pair<std::string, std::string>> facts;
  if (std::isfinite(r.co_safe.trials)) facts.emplace_back("trials", Cell(r.co_safe.trials));
  if (std::isfinite(r.train_seconds)) {
    facts.emplace_back("training time", absl::StrCat(FormatValue(r.train_seconds), " s"));
  }
  if (std::isfinite(r.eval_seconds)) {
    facts.emplace_back("evaluation time", absl::StrCat(FormatValue(r.eval_seconds), " s"));
  }
  if (!facts.empty()) std::printf("%s", RenderKeyValues(facts).c_str());
}

// The results table: one row per evaluated policy (the co-safe table for a
// co-safe run).
void PrintResults(store::MetricsStore& store, const std::string& run_id) {
  {
    std::map<std::string, double> latest;
    if (auto series = store.QueryRunMetrics(run_id); series.ok()) {
      for (const store::MetricSeries& m : *series) {
        if (m.size() > 0) latest[m.key] = m.values.back();
      }
    }
    auto tags = store.GetTags(run_id);
    if (IsCoSafeRun(tags.ok() ? *tags : std::map<std::string, std::string>{}, latest)) {
      PrintCoSafeResults(latest);
      return;
    }
  }
  Table table({"policy", "safety rate", "return", "+-", "success", "interventions"});
  for (size_t c = 1; c < 6; ++c) table.SetAlign(c, Align::kRight);
  struct Row {
    const char* key;
    const char* label;
  };
  for (const Row& r : {Row{"filtered", "pi_filter (eq. 3.5, eps2)"}, Row{"task", "task, unfiltered"},
                       Row{"safe", "pi_safe alone"}, Row{"filter0", "pi_filter, eps2 = 0"},
                       Row{"random", "random, unfiltered"}, Row{"random_f", "random, filtered"}}) {
    const std::string p = absl::StrCat("eval/", r.key, "/");
    const double safety = Latest(store, run_id, p + "safety_rate");
    if (std::isnan(safety)) continue;
    const double rate = Latest(store, run_id, p + "intervention_rate");
    table.AddRow({r.label, FormatPercent(safety), Cell(Latest(store, run_id, p + "mean_return")),
                  Cell(Latest(store, run_id, p + "std_return")),
                  FormatPercent(Latest(store, run_id, p + "success_rate")),
                  std::isnan(rate) ? "-" : FormatPercent(rate)});
  }
  std::printf("%s", table.Render().c_str());
  std::vector<std::pair<std::string, std::string>> facts;
  const double eps2 = Latest(store, run_id, "filter/eps2");
  if (!std::isnan(eps2)) facts.emplace_back("eps2 (Alg. 1)", FormatValue(eps2));
  const double inside = Latest(store, run_id, "safe_set/eps0/share_inside");
  if (!std::isnan(inside)) {
    facts.emplace_back("learned safe set inside the analytic one", FormatPercent(inside));
    facts.emplace_back("coverage of the analytic safe set",
                       FormatPercent(Latest(store, run_id, "safe_set/eps0/coverage")));
  }
  const double total = Latest(store, run_id, "time/total_seconds");
  if (!std::isnan(total)) facts.emplace_back("wall time", absl::StrCat(FormatValue(total), " s"));
  if (!facts.empty()) std::printf("%s", RenderKeyValues(facts).c_str());
}

}  // namespace

int RunCommand(const RunCommandArgs& args) {
  // 1. The experiment, completely checked before anything is opened.
  experiment::LoadOptions load;
  load.variant = args.variant;
  load.overrides = args.overrides;
  absl::StatusOr<experiment::LoadedSpec> loaded = experiment::LoadSpecFile(args.experiment_file, load);
  if (!loaded.ok()) {
    PrintError(loaded.status());
    return kExitBadInput;
  }
  std::string spec_text;
  {
    std::ifstream in(args.experiment_file, std::ios::binary);
    std::ostringstream text;
    text << in.rdbuf();
    spec_text = text.str();
    for (const std::string& o : args.overrides) absl::StrAppend(&spec_text, "\n# --set ", o);
    if (!args.variant.empty()) absl::StrAppend(&spec_text, "\n# --variant ", args.variant);
  }
  services::EmbeddedOptions options;
  options.db_path = args.db_path;
  // The learner's own checks (conversion of every run), still writing nothing.
  absl::StatusOr<int64_t> total_steps = services::LearnerService::CheckSpec(loaded->spec);
  if (!total_steps.ok()) {
    PrintError(total_steps.status());
    return kExitBadInput;
  }

  // 2. The cluster: database, bus, services.
  absl::StatusOr<std::unique_ptr<services::EmbeddedCluster>> cluster =
      services::EmbeddedCluster::Create(options);
  if (!cluster.ok()) {
    PrintError(cluster.status());
    return kExitRunFailed;
  }
  if (absl::Status s = (*cluster)->Start(); !s.ok()) {
    PrintError(s);
    return kExitRunFailed;
  }
  services::LearnerService& learner = (*cluster)->learner();
  ProgressBarOptions bar_options;
  bar_options.interactive = StdoutIsTerminal();
  bar_options.total_steps = *total_steps;
  if (bar_options.interactive) bar_options.terminal_columns = StdoutColumns();
  std::unique_ptr<ProgressBar> bar;
  if (!args.quiet) {
    absl::StatusOr<std::unique_ptr<ProgressBar>> created = ProgressBar::Create(std::cout, bar_options);
    if (created.ok()) bar = std::move(*created);
  }
  std::string phase_label;
  learner.SetProgressCallback([&](const services::RunProgress& p) {
    if (bar == nullptr) return;
    ProgressSample sample;
    sample.step = p.steps;
    sample.mean_return = p.mean_return;
    sample.safety_rate = p.safety_rate;
    if (p.phase == "alg1") {
      phase_label = absl::StrCat("eps2 search (Alg. 1) ", p.phase_done, "/", p.phase_total);
    } else if (p.phase == "eval") {
      phase_label = absl::StrCat("evaluation ", p.phase_done, "/", p.phase_total);
    } else {
      phase_label = p.phase;
    }
    sample.phase = phase_label;
    bar->Update(sample);
  });
  absl::StatusOr<std::vector<std::string>> ids = learner.Submit(loaded->spec, spec_text);
  if (!ids.ok()) {
    PrintError(ids.status());
    (*cluster)->Stop();
    return absl::IsInvalidArgument(ids.status()) ? kExitBadInput : kExitRunFailed;
  }
  std::printf("cosafe: experiment %s: %zu run(s), database %s\n", loaded->spec.name().c_str(),
              ids->size(), args.db_path.c_str());
  std::fflush(stdout);
  int exit_code = kExitOk;
  for (const std::string& run_id : *ids) {
    std::printf("run %s\n", run_id.c_str());
    std::fflush(stdout);
    const absl::Status status = learner.Wait(run_id, absl::InfiniteDuration());
    if (bar != nullptr) bar->Finish();
    if (!status.ok()) {
      std::fprintf(stderr, "cosafe: run %s failed: %s\n", run_id.c_str(),
                   status.ToString().c_str());
      exit_code = kExitRunFailed;
      continue;
    }
    PrintResults((*cluster)->metrics().store(), run_id);
    const bool want_report =
        args.report && (!loaded->spec.output().has_report() || loaded->spec.output().report());
    if (want_report) {
      std::string dir = args.report_dir;
      if (dir.empty()) {
        dir = loaded->spec.output().report_dir().empty()
                  ? absl::StrCat("runs/", run_id, "/report")
                  : loaded->spec.output().report_dir();
        if (ids->size() > 1) dir = absl::StrCat(dir, "/", run_id);
      }
      absl::StatusOr<std::string> path = WriteRunReport((*cluster)->metrics().store(), run_id, dir);
      if (path.ok()) {
        std::printf("report: %s\n", path->c_str());
      } else {
        std::fprintf(stderr, "cosafe: report of run %s: %s\n", run_id.c_str(),
                     path.status().ToString().c_str());
        exit_code = kExitRunFailed;
      }
    }
    std::printf("run id: %s\n", run_id.c_str());
  }
  (*cluster)->Stop();
  return exit_code;
}

}  // namespace cosafe::cli
