#include "clients/cli/chapter2_report.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <set>
#include <system_error>
#include <utility>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "clients/cli/chapter_report_common.h"
#include "libs/core/status.h"
#include "libs/experiment/co_safe_eval.h"
#include "libs/metrics/statistics.h"
#include "libs/report/html.h"
#include "libs/experiment/co_safe_approx.h"
#include "libs/report/co_safe_approx_figure.h"
#include "libs/report/svg.h"

namespace cosafe::cli {
namespace {

using metrics::MeanStd;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr const char* kNone = "\xE2\x80\x94";  // em dash
constexpr const char* kBeyond = "beyond the thesis";
constexpr int kTotalDigits = 2;
constexpr int kRateDigits = 3;
constexpr int kThesisTrials = 20;  // Figs. 2.8 and 2.10

// The thesis's experiments, in the report's order.
struct Stem {
  const char* name;
  int num_agents;  // 0: not fixed (the thesis has no figures)
  const char* heading;
};
constexpr Stem kStems[] = {
    {"cosafe_2agents", 2,
     "2 agents (thesis \xC2\xA7"
     "2.5.2, Figs. 2.6-2.8)"},
    {"cosafe_4agents", 4,
     "4 agents (thesis \xC2\xA7"
     "2.5.2, Figs. 2.9-2.10)"},
    {"cosafe_8agents", 8, "8 agents (beyond the thesis)"},
    {"cosafe_heterogeneous", 0, "Heterogeneous agents (beyond the thesis)"},
};
constexpr const char* kOtherHeading = "Other co-safe experiments (beyond the thesis)";

const Stem* StemOf(const std::string& experiment) {
  for (const Stem& s : kStems) {
    if (ExperimentSuffix(experiment, s.name).has_value()) return &s;
  }
  return nullptr;
}

std::optional<double> Find(const std::map<std::string, double>& m, const std::string& key) {
  auto it = m.find(key);
  if (it == m.end() || !std::isfinite(it->second)) return std::nullopt;
  return it->second;
}
double Get(const std::map<std::string, double>& m, const std::string& key) {
  return Find(m, key).value_or(kNaN);
}

double Reduction(double baseline, double co_safe) {
  if (!std::isfinite(baseline) || baseline == 0.0 || !std::isfinite(co_safe)) return kNaN;
  return 100.0 * (baseline - co_safe) / baseline;
}

CoSafeVariantResult VariantOf(const std::map<std::string, double>& latest, const std::string& v) {
  const std::string p = absl::StrCat("cosafe/", v, "/");
  CoSafeVariantResult r;
  r.present = Find(latest, p + "total_dtw_mean").has_value();
  r.total_dtw_mean = Get(latest, p + "total_dtw_mean");
  r.total_dtw_std = Get(latest, p + "total_dtw_std");
  r.total_toc_s_mean = Get(latest, p + "total_toc_s_mean");
  r.total_toc_s_std = Get(latest, p + "total_toc_s_std");
  r.success_rate = Get(latest, p + "success_rate");
  r.collision_events = Get(latest, p + "collision_events");
  r.min_separation = Get(latest, p + "min_separation");
  r.min_margin = Get(latest, p + "min_margin");
  r.min_margin_both = Get(latest, p + "min_margin_both");
  r.trials = Get(latest, p + "trials");
  for (int i = 0;; ++i) {
    std::optional<double> dtw = Find(latest, absl::StrCat(p, "agent/", i, "/dtw"));
    std::optional<double> toc = Find(latest, absl::StrCat(p, "agent/", i, "/toc_s"));
    if (!dtw.has_value() && !toc.has_value()) break;
    r.agent_dtw.push_back(dtw.value_or(kNaN));
    r.agent_toc_s.push_back(toc.value_or(kNaN));
  }
  return r;
}

std::string Fixed(double v, int digits) {
  if (!std::isfinite(v)) return kNone;
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

double MeanOf(const std::optional<MeanStd>& s) { return s.has_value() ? s->mean : kNaN; }

// One run: record, latest values, params and its co-safe results.
struct RunData {
  store::RunRecord run;
  std::map<std::string, double> latest;
  std::map<std::string, std::string> params;
  CoSafeRunResult result;
};

struct Group {
  std::string experiment;
  std::vector<RunData> runs;  // by seed
};

// Stem index (std::size(kStems) = other) -> experiments of it.
using Groups = std::map<size_t, std::vector<Group>>;

absl::StatusOr<Groups> LoadGroups(services::MetricsReader& reader) {
  auto co_safe = [&](const store::RunRecord& run) -> absl::StatusOr<bool> {
    if (StemOf(run.experiment_name) != nullptr) return true;
    COSAFE_ASSIGN_OR_RETURN(const auto tags, reader.GetTags(run.run_id));
    auto it = tags.find("recipe");
    return it != tags.end() && it->second == "co_safe";
  };
  COSAFE_ASSIGN_OR_RETURN(std::vector<LatestRun> runs, LoadNewestFinishedRuns(reader, co_safe));
  std::map<std::string, std::vector<RunData>> by_name;
  for (LatestRun& r : runs) {
    RunData data;
    COSAFE_ASSIGN_OR_RETURN(data.params, reader.GetParams(r.run.run_id));
    data.result = CoSafeResultFromMetrics(r.latest);
    data.run = std::move(r.run);
    data.latest = std::move(r.latest);
    by_name[data.run.experiment_name].push_back(std::move(data));
  }
  Groups groups;
  for (auto& [name, list] : by_name) {
    std::sort(list.begin(), list.end(),
              [](const RunData& a, const RunData& b) { return a.run.seed < b.run.seed; });
    const Stem* stem = StemOf(name);
    const size_t index = stem == nullptr ? std::size(kStems) : static_cast<size_t>(stem - kStems);
    groups[index].push_back(Group{name, std::move(list)});
  }
  // Within a stem: no suffix first, then by name.
  for (auto& [index, list] : groups) {
    std::stable_sort(list.begin(), list.end(), [&](const Group& a, const Group& b) {
      if (index < std::size(kStems)) {
        const bool a_plain = a.experiment == kStems[index].name;
        const bool b_plain = b.experiment == kStems[index].name;
        if (a_plain != b_plain) return a_plain;
      }
      return a.experiment < b.experiment;
    });
  }
  return groups;
}

std::string FileStem(const std::string& experiment) {
  std::string out;
  for (char c : experiment) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '_' || c == '-';
    out += ok ? c : '_';
  }
  return out;
}

std::vector<std::string> AgentLabels(size_t n) {
  std::vector<std::string> out;
  for (size_t i = 0; i < n; ++i) out.push_back(i == 0 ? "ego" : absl::StrCat("agent ", i));
  return out;
}

// Per-variant aggregates over seeds.
struct VariantSummary {
  std::optional<MeanStd> dtw, toc, success;
  double collisions = kNaN;      // summed over seeds
  double min_separation = kNaN;  // smallest over seeds
  size_t seeds = 0;
  // Per agent, the values over seeds (an agent index every run has).
  std::vector<std::vector<double>> agent_dtw, agent_toc;
};

VariantSummary Summarise(const std::vector<const RunData*>& runs, bool baseline) {
  VariantSummary s;
  std::vector<double> dtw, toc, success;
  size_t agents = std::numeric_limits<size_t>::max();
  std::vector<const CoSafeVariantResult*> used;
  for (const RunData* r : runs) {
    const CoSafeVariantResult& v = baseline ? r->result.baseline : r->result.co_safe;
    if (!v.present) continue;
    used.push_back(&v);
    dtw.push_back(v.total_dtw_mean);
    if (std::isfinite(v.total_toc_s_mean)) toc.push_back(v.total_toc_s_mean);
    if (std::isfinite(v.success_rate)) success.push_back(v.success_rate);
    if (std::isfinite(v.collision_events)) {
      s.collisions = (std::isfinite(s.collisions) ? s.collisions : 0.0) + v.collision_events;
    }
    if (std::isfinite(v.min_separation)) {
      s.min_separation = std::isfinite(s.min_separation)
                             ? std::min(s.min_separation, v.min_separation)
                             : v.min_separation;
    }
    agents = std::min(agents, v.agent_dtw.size());
  }
  s.seeds = used.size();
  s.dtw = SeedSummary(dtw);
  s.toc = SeedSummary(toc);
  s.success = SeedSummary(success);
  if (used.empty()) return s;
  s.agent_dtw.resize(agents);
  s.agent_toc.resize(agents);
  for (const CoSafeVariantResult* v : used) {
    for (size_t i = 0; i < agents; ++i) {
      if (std::isfinite(v->agent_dtw[i])) s.agent_dtw[i].push_back(v->agent_dtw[i]);
      if (std::isfinite(v->agent_toc_s[i])) s.agent_toc[i].push_back(v->agent_toc_s[i]);
    }
  }
  return s;
}

std::vector<double> Means(const std::vector<std::vector<double>>& per_agent) {
  std::vector<double> out;
  for (const auto& v : per_agent) out.push_back(MeanOf(SeedSummary(v)));
  return out;
}
std::vector<double> Stds(const std::vector<std::vector<double>>& per_agent) {
  std::vector<double> out;
  for (const auto& v : per_agent) {
    std::optional<MeanStd> s = SeedSummary(v);
    out.push_back(s.has_value() ? s->std : 0.0);
  }
  return out;
}

std::vector<std::string> VariantRow(const std::string& label, const VariantSummary& s) {
  return {label,
          MeanStdCell(s.dtw, kTotalDigits),
          MeanStdCell(s.toc, kTotalDigits),
          MeanStdCell(s.success, kRateDigits),
          std::isfinite(s.collisions) ? Fixed(s.collisions, 0) : kNoData,
          std::isfinite(s.min_separation) ? Fixed(s.min_separation, kTotalDigits) : kNoData,
          absl::StrCat(s.seeds)};
}

std::string SeedList(const std::vector<const RunData*>& runs) {
  std::vector<uint64_t> seeds;
  for (const RunData* r : runs) seeds.push_back(r->run.seed);
  return absl::StrJoin(seeds, ", ");
}

// Adds the figures of one experiment (page and files); notes for data that
// cannot be drawn.
void AddFigures(const std::string& experiment, const std::vector<const RunData*>& runs,
                const VariantSummary& baseline, const VariantSummary& co_safe,
                services::MetricsReader& reader, SectionOutput& out,
                std::map<std::string, std::string>* files) {
  const std::string stem = absl::StrCat("fig_", FileStem(experiment));
  std::vector<std::string> listed;
  // Trial 0 of the run with the smallest seed having the trajectories.
  for (const RunData* r : runs) {
    absl::StatusOr<std::vector<store::Trajectory>> all = reader.GetTrajectories(r->run.run_id);
    if (!all.ok()) {
      out.Note(absl::StrCat("Trajectories of run ", r->run.run_id,
                            " could not be read: ", all.status().message()));
      continue;
    }
    std::vector<std::string> svgs;
    std::vector<std::string> names;
    bool any = false;
    for (const char* v : {"baseline", "co_safe"}) {
      absl::StatusOr<std::optional<report::CoSafeTrajectoryFigure>> f =
          CoSafeTrialFigure(*all, v, 0, CoSafeFieldSize(r->params), CoSafeDt(r->params));
      if (!f.ok()) {
        out.Note(absl::StrCat("Trial 0 (", v, ") of run ", r->run.run_id,
                              " not drawn: ", f.status().message()));
        continue;
      }
      if (!f->has_value()) continue;
      any = true;
      (*f)->title = absl::StrCat(
          experiment, ", seed ", r->run.seed,
          ", trial 0: ", std::string(v) == "baseline" ? "(a) baseline ego" : "(b) co-safe ego");
      absl::StatusOr<std::string> svg = report::RenderCoSafeTrajectories(**f);
      if (!svg.ok()) {
        out.Note(absl::StrCat("Trial 0 (", v, ") of run ", r->run.run_id,
                              " not drawn: ", svg.status().message()));
        continue;
      }
      const std::string name = absl::StrCat(stem, "_trajectories_", v, ".svg");
      (*files)[name] = report::StandaloneSvg(*svg);
      names.push_back(name);
      svgs.push_back(*std::move(svg));
    }
    if (!any) continue;
    if (!svgs.empty()) {
      out.html.AddFigureGroup(
          std::move(svgs),
          absl::StrCat("Trial 0 of run ", r->run.run_id, " (seed ", r->run.seed,
                       "), rebuilt from its trajectories co_safe/scenario, "
                       "co_safe/<v>/joint and "
                       "co_safe/<v>/solo/<i>: (a) the baseline ego, (b) the co-safe "
                       "ego. Solid: "
                       "every agent's path with the others present; dashed green: "
                       "alone; circles "
                       "of radius D_s at a few instants (thesis Figs. 2.6, 2.7, 2.9)."));
      listed.insert(listed.end(), names.begin(), names.end());
    }
    break;
  }
  // Per-agent bars of the seed means.
  if (baseline.seeds > 0 && co_safe.seeds > 0) {
    const size_t n = std::min(baseline.agent_dtw.size(), co_safe.agent_dtw.size());
    std::vector<std::string> svgs;
    for (const char* what : {"dtw", "toc"}) {
      const bool dtw = std::string(what) == "dtw";
      std::vector<double> b = Means(dtw ? baseline.agent_dtw : baseline.agent_toc);
      std::vector<double> c = Means(dtw ? co_safe.agent_dtw : co_safe.agent_toc);
      std::vector<double> be = Stds(dtw ? baseline.agent_dtw : baseline.agent_toc);
      std::vector<double> ce = Stds(dtw ? co_safe.agent_dtw : co_safe.agent_toc);
      b.resize(n);
      c.resize(n);
      be.resize(n);
      ce.resize(n);
      const bool errors = baseline.seeds > 1 || co_safe.seeds > 1;
      report::CoSafeBarFigure f = CoSafeBars(
          what,
          absl::StrCat(dtw ? "(a) DTW" : "(b) Time of completion", " per agent, ", experiment), b,
          c, errors ? be : std::vector<double>{}, errors ? ce : std::vector<double>{});
      absl::StatusOr<std::string> svg = report::RenderCoSafeBars(f);
      if (!svg.ok()) {
        out.Note(absl::StrCat("The ", what, " bars of ", experiment,
                              " not drawn: ", svg.status().message()));
        continue;
      }
      const std::string name = absl::StrCat(stem, "_", what, ".svg");
      (*files)[name] = report::StandaloneSvg(*svg);
      listed.push_back(name);
      svgs.push_back(*std::move(svg));
    }
    if (!svgs.empty()) {
      out.html.AddFigureGroup(
          std::move(svgs),
          absl::StrCat(
              "Per-agent (a) DTW and (b) time of completion of ", experiment, ": means over ",
              co_safe.seeds, co_safe.seeds == 1 ? " seed" : " seeds",
              " of each run's mean over its trials",
              baseline.seeds > 1 || co_safe.seeds > 1 ? ", std over seeds as error bars" : "",
              "; the change of each group above it (thesis Figs. 2.8, 2.10)."));
    }
  }
  if (!listed.empty()) {
    absl::StrAppend(&out.markdown, "Figures (rebuilt from the data, also in index.html): ",
                    absl::StrJoin(listed, ", "), "\n\n");
  }
}

void AddExperiment(const Stem* stem, const Group& group, services::MetricsReader& reader,
                   SectionOutput& out, std::map<std::string, std::string>* files) {
  std::vector<const RunData*> runs;
  std::vector<std::string> without;
  for (const RunData& r : group.runs) {
    if (r.result.co_safe.present) {
      runs.push_back(&r);
    } else {
      without.push_back(absl::StrCat(r.run.run_id, " (seed ", r.run.seed, ")"));
    }
  }
  int num_agents = 0;
  std::set<int> counts;
  for (const RunData* r : runs) {
    if (r->result.num_agents > 0) counts.insert(r->result.num_agents);
  }
  if (counts.size() == 1) num_agents = *counts.begin();
  std::string agents_text = counts.empty() ? "agents unknown"
                            : counts.size() == 1
                                ? absl::StrCat(num_agents, " agents")
                                : absl::StrCat(absl::StrJoin(counts, "/"), " agents (mixed)");
  out.SubHeading(absl::StrCat(group.experiment, ": ", agents_text, ", ", runs.size(),
                              runs.size() == 1 ? " seed" : " seeds",
                              runs.empty() ? "" : absl::StrCat(" (", SeedList(runs), ")")));
  if (!without.empty()) {
    out.Note(absl::StrCat("Without co-safe results (cosafe/co_safe/total_dtw_mean), left out: ",
                          absl::StrJoin(without, ", "), "."));
  }
  if (runs.empty()) return;

  const VariantSummary baseline = Summarise(runs, true);
  const VariantSummary co_safe = Summarise(runs, false);
  const double dtw_reduction = Reduction(MeanOf(baseline.dtw), MeanOf(co_safe.dtw));
  const double toc_reduction = Reduction(MeanOf(baseline.toc), MeanOf(co_safe.toc));
  std::optional<CoSafeThesisReduction> thesis;
  std::string beyond = kBeyond;
  if (stem != nullptr && stem->num_agents > 0) {
    const bool matches = counts.empty() || (counts.size() == 1 && num_agents == stem->num_agents);
    if (matches) {
      thesis = ThesisReduction(stem->num_agents);
    } else {
      beyond = absl::StrCat(kBeyond, " (", agents_text, ")");
    }
  }
  std::vector<std::vector<std::string>> rows = {
      VariantRow("Baseline", baseline),
      VariantRow("Co-safe", co_safe),
      {"Change, measured", ChangeText(dtw_reduction), ChangeText(toc_reduction), "", "", "", ""}};
  if (thesis.has_value()) {
    rows.push_back({absl::StrCat("Thesis, ", thesis->figure), ChangeText(thesis->dtw_percent),
                    ChangeText(thesis->toc_percent), "", "", "", ""});
  } else {
    rows.push_back({"Thesis", beyond, beyond, "", "", "", ""});
  }
  out.AddTable(absl::StrCat(group.experiment,
                            ": totals over agents, mean \xC2\xB1 std over "
                            "seeds of each run's mean over "
                            "its trials; collisions summed and minimum "
                            "separation the smallest over seeds"),
               {"Ego", "Total DTW [m]", "Total ToC [s]", "Success rate", "Collision events",
                "Min separation [m]", "Seeds"},
               std::move(rows));

  // Training time and trials.
  std::vector<double> train, trials;
  for (const RunData* r : runs) {
    if (std::isfinite(r->result.train_seconds)) train.push_back(r->result.train_seconds);
    if (std::isfinite(r->result.co_safe.trials)) trials.push_back(r->result.co_safe.trials);
  }
  std::string facts = absl::StrCat(
      "Reductions are 100 (baseline \xE2\x88\x92 co-safe) / baseline of the "
      "seed means. Training "
      "time (time/train_seconds): ",
      train.empty() ? kNoData : absl::StrCat(MeanStdCell(SeedSummary(train), 1), " s per run"),
      ".");
  if (!trials.empty()) {
    const auto [lo, hi] = std::minmax_element(trials.begin(), trials.end());
    absl::StrAppend(&facts, " Trials per seed: ",
                    *lo == *hi ? Fixed(*lo, 0) : absl::StrCat(Fixed(*lo, 0), "-", Fixed(*hi, 0)),
                    " (the thesis: ", kThesisTrials, ").");
  }
  out.Paragraph(facts);

  // Per agent.
  const size_t n = std::max(baseline.agent_dtw.size(), co_safe.agent_dtw.size());
  if (n > 0) {
    std::vector<std::vector<std::string>> agent_rows;
    const std::vector<double> bd = Means(baseline.agent_dtw), cd = Means(co_safe.agent_dtw);
    const std::vector<double> bt = Means(baseline.agent_toc), ct = Means(co_safe.agent_toc);
    auto at = [](const std::vector<double>& v, size_t i) { return i < v.size() ? v[i] : kNaN; };
    for (size_t i = 0; i < n; ++i) {
      agent_rows.push_back({i == 0 ? "0 (ego)" : absl::StrCat(i), Fixed(at(bd, i), kTotalDigits),
                            Fixed(at(cd, i), kTotalDigits),
                            ChangeText(Reduction(at(bd, i), at(cd, i))),
                            Fixed(at(bt, i), kTotalDigits), Fixed(at(ct, i), kTotalDigits),
                            ChangeText(Reduction(at(bt, i), at(ct, i)))});
    }
    out.AddTable(absl::StrCat(group.experiment, ": per agent, means over seeds"),
                 {"Agent", "DTW baseline [m]", "DTW co-safe [m]", "DTW change", "ToC baseline [s]",
                  "ToC co-safe [s]", "ToC change"},
                 std::move(agent_rows));
  }

  // Per seed.
  std::vector<std::vector<std::string>> seed_rows;
  for (const RunData* r : runs) {
    const CoSafeRunResult& x = r->result;
    seed_rows.push_back(
        {absl::StrCat(r->run.seed), r->run.run_id, Fixed(x.baseline.total_dtw_mean, kTotalDigits),
         Fixed(x.co_safe.total_dtw_mean, kTotalDigits), ChangeText(x.dtw_reduction_percent),
         Fixed(x.baseline.total_toc_s_mean, kTotalDigits),
         Fixed(x.co_safe.total_toc_s_mean, kTotalDigits), ChangeText(x.toc_reduction_percent),
         absl::StrCat(Fixed(x.baseline.collision_events, 0), " / ",
                      Fixed(x.co_safe.collision_events, 0)),
         Fixed(x.train_seconds, 1)});
  }
  out.AddTable(
      absl::StrCat(group.experiment, ": per seed"),
      {"Seed", "Run", "DTW baseline [m]", "DTW co-safe [m]", "DTW change", "ToC baseline [s]",
       "ToC co-safe [s]", "ToC change", "Collisions (baseline / co-safe)", "Train [s]"},
      std::move(seed_rows));
  AddFigures(group.experiment, runs, baseline, co_safe, reader, out, files);
}

const store::Trajectory* FindTrajectory(const std::vector<store::Trajectory>& all,
                                        const std::string& name, int64_t episode) {
  for (const store::Trajectory& t : all) {
    if (t.name == name && t.episode == episode) return &t;
  }
  return nullptr;
}

}  // namespace

CoSafeRunResult CoSafeResultFromMetrics(const std::map<std::string, double>& latest) {
  CoSafeRunResult r;
  r.baseline = VariantOf(latest, "baseline");
  r.co_safe = VariantOf(latest, "co_safe");
  r.dtw_reduction_percent = Find(latest, "cosafe/dtw_reduction_percent")
                                .value_or(r.baseline.present ? Reduction(r.baseline.total_dtw_mean,
                                                                         r.co_safe.total_dtw_mean)
                                                             : kNaN);
  r.toc_reduction_percent =
      Find(latest, "cosafe/toc_reduction_percent")
          .value_or(r.baseline.present
                        ? Reduction(r.baseline.total_toc_s_mean, r.co_safe.total_toc_s_mean)
                        : kNaN);
  if (std::optional<double> n = Find(latest, "env/num_agents"); n.has_value() && *n >= 1) {
    r.num_agents = static_cast<int>(std::lround(*n));
  } else {
    r.num_agents =
        static_cast<int>(std::max(r.co_safe.agent_dtw.size(), r.baseline.agent_dtw.size()));
  }
  r.train_seconds = Get(latest, "time/train_seconds");
  r.eval_seconds = Get(latest, "time/eval_seconds");
  return r;
}

bool IsCoSafeRun(const std::map<std::string, std::string>& tags,
                 const std::map<std::string, double>& latest) {
  auto it = tags.find("recipe");
  if (it != tags.end() && it->second == "co_safe") return true;
  return latest.count("cosafe/co_safe/total_dtw_mean") > 0;
}

std::string ChangeText(double reduction_percent) {
  if (!std::isfinite(reduction_percent)) return kNone;
  char buf[64];
  const double change = -reduction_percent;
  std::snprintf(buf, sizeof buf, "%.1f %%", std::fabs(change));
  // A change that rounds to 0.0 has no sign.
  if (std::fabs(change) < 0.05) return buf;
  return absl::StrCat(change < 0 ? "\xE2\x88\x92" : "+", buf);
}

double CoSafeFieldSize(const std::map<std::string, std::string>& params) {
  auto it = params.find("environment.multi_agent.field_size");
  double v = 0;
  if (it != params.end() && absl::SimpleAtod(it->second, &v) && std::isfinite(v) && v > 0) return v;
  return 20.0;
}

double CoSafeDt(const std::map<std::string, std::string>& params) {
  auto it = params.find("environment.multi_agent.dt");
  double v = 0;
  if (it != params.end() && absl::SimpleAtod(it->second, &v) && std::isfinite(v) && v > 0) return v;
  return 0.05;
}

absl::StatusOr<std::optional<report::CoSafeTrajectoryFigure>> CoSafeTrialFigure(
    const std::vector<store::Trajectory>& trajectories, const std::string& variant, int64_t episode,
    double field_size, double dt) {
  using Result = std::optional<report::CoSafeTrajectoryFigure>;
  const store::Trajectory* scenario = FindTrajectory(trajectories, "co_safe/scenario", episode);
  const std::string joint_name = absl::StrCat("co_safe/", variant, "/joint");
  const store::Trajectory* joint = FindTrajectory(trajectories, joint_name, episode);
  if (scenario == nullptr || joint == nullptr) return Result();
  const std::string where = absl::StrCat(" (episode ", episode, ")");
  // 6 values per agent, 7 with a_max_i (runs since the heterogeneous setting).
  if ((scenario->frame_dim != 6 && scenario->frame_dim != 7) || scenario->frame_count() < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("co_safe/scenario", where, " has frame_dim ", scenario->frame_dim, " and ",
                     scenario->frame_count(), " frames, expected 6 or 7 and >= 1"));
  }
  const int64_t n = scenario->frame_count();
  if (joint->frame_dim != 2 * n || joint->frame_count() < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        joint_name, where, " has frame_dim ", joint->frame_dim, " and ", joint->frame_count(),
        " frames, expected ", 2 * n, " (2 per agent of co_safe/scenario) and >= 1"));
  }
  report::CoSafeTrajectoryFigure f;
  f.field_size = field_size;
  f.dt = dt;
  f.joint.resize(static_cast<size_t>(n));
  for (int64_t k = 0; k < joint->frame_count(); ++k) {
    const size_t base = static_cast<size_t>(k * joint->frame_dim);
    for (int64_t i = 0; i < n; ++i) {
      const size_t at = base + static_cast<size_t>(2 * i);
      f.joint[static_cast<size_t>(i)].emplace_back(joint->frames[at], joint->frames[at + 1]);
    }
  }
  bool any_solo = false;
  std::vector<std::vector<Eigen::Vector2d>> solo(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) {
    const std::string name = absl::StrCat("co_safe/", variant, "/solo/", i);
    const store::Trajectory* s = FindTrajectory(trajectories, name, episode);
    if (s == nullptr) continue;
    if (s->frame_dim != 2) {
      return absl::InvalidArgumentError(
          absl::StrCat(name, where, " has frame_dim ", s->frame_dim, ", expected 2"));
    }
    for (int64_t k = 0; k < s->frame_count(); ++k) {
      solo[static_cast<size_t>(i)].emplace_back(s->frames[static_cast<size_t>(2 * k)],
                                                s->frames[static_cast<size_t>(2 * k + 1)]);
    }
    any_solo = any_solo || s->frame_count() > 0;
  }
  if (any_solo) f.solo = std::move(solo);
  for (int64_t i = 0; i < n; ++i) {
    const size_t base = static_cast<size_t>(6 * i);
    f.goals.emplace_back(scenario->frames[base + 2], scenario->frames[base + 3]);
    f.d_s.push_back(scenario->frames[base + 4]);
  }
  COSAFE_RETURN_IF_ERROR(report::ValidateCoSafeTrajectoryFigure(f));
  return Result(std::move(f));
}

report::CoSafeBarFigure CoSafeBars(const std::string& what, const std::string& title,
                                   const std::vector<double>& baseline,
                                   const std::vector<double>& co_safe,
                                   const std::vector<double>& baseline_err,
                                   const std::vector<double>& co_safe_err) {
  report::CoSafeBarFigure f;
  f.title = title;
  f.agents = AgentLabels(std::max(baseline.size(), co_safe.size()));
  f.baseline = baseline;
  f.co_safe = co_safe;
  f.y_label = what == "dtw" ? "DTW (m)" : "time of completion (s)";
  f.baseline_err = baseline_err;
  f.co_safe_err = co_safe_err;
  return f;
}


// Eq. 2.4's approximation against j's own constraint and the choice of
// epsilon (Figs. 2.3-2.4): computed from the world itself (no training, no
// store), the default MeasureEq24Error set-up (3 agents, PD ego, 20 rollouts,
// seed 1).
void AddEq24Section(SectionOutput& out, std::map<std::string, std::string>* files) {
  out.Heading("Eq. 2.4's approximation and the threshold epsilon (thesis Figs. 2.3-2.4)");
  const experiment::ApproxErrorOptions options;
  absl::StatusOr<experiment::ApproxErrorResult> r = experiment::MeasureEq24Error(options);
  if (!r.ok()) {
    out.Note(absl::StrCat("Not measured: ", r.status().message()));
    return;
  }
  std::vector<std::vector<std::string>> rows;
  for (const auto& [label, stats] :
       {std::pair<const char*, const experiment::Eq24ErrorStats*>{
            "eq. 2.4 as written (one step behind)", &r->thesis},
        {"same transition (what r_co-safe uses)", &r->same_transition}}) {
    rows.push_back({label, Fixed(stats->mean_abs_error, 4), Fixed(stats->max_mean_abs_error, 4),
                    Fixed(stats->max_abs_error, 3), absl::StrCat(stats->samples)});
  }
  rows.push_back({"thesis bound", "", "0.001", "0.02", ""});
  out.AddTable(absl::StrCat("|approximation - truth| over ", options.rollouts,
                            " rollouts of 3 agents with a PD ego (seed ", options.seed, ")"),
               {"pairing", "mean |e|", "max over neighbours of mean |e|", "max |e|", "samples"},
               rows);
  out.Paragraph(
      "The truth is neighbour j's own discrete CBF condition with its applied action and the "
      "ego at constant velocity (j's model). The bound is missed in h units: j's model does not "
      "see the ego's acceleration (2 m/s^2 x 0.05 s per step), and eq. 2.4 lags one step; both "
      "shrink with dt (libs/experiment/co_safe_approx.h).");
  std::vector<std::string> svgs;
  report::Eq24SeriesFigure series;
  for (const experiment::Eq24Series& s : r->series) {
    report::Eq24Panel panel;
    panel.label = absl::StrCat("Agent ", s.neighbour, " w.r.t. the ego (alpha ", Fixed(s.alpha, 2),
                               ")");
    panel.step.assign(s.step.begin(), s.step.end());
    panel.truth = s.truth;
    panel.approx = s.approx;
    series.panels.push_back(std::move(panel));
  }
  report::EpsilonSweepFigure sweep;
  for (const experiment::EpsilonDecisionRates& e : r->thesis.rates) {
    sweep.epsilon.push_back(e.epsilon);
    sweep.false_positive_rate.push_back(e.false_positive_rate);
    sweep.false_negative_rate.push_back(e.false_negative_rate);
    sweep.mismatch_rate.push_back(e.mismatch_rate);
  }
  for (const auto& [name, svg] :
       {std::pair<const char*, absl::StatusOr<std::string>>{
            "fig_2_3_eq24_series.svg", report::RenderEq24SeriesFigure(series)},
        {"fig_2_4_epsilon.svg", report::RenderEpsilonSweepFigure(sweep)}}) {
    if (!svg.ok()) {
      out.Note(absl::StrCat(name, " not drawn: ", svg.status().message()));
      continue;
    }
    (*files)[name] = report::StandaloneSvg(*svg);
    svgs.push_back(*svg);
  }
  if (!svgs.empty()) {
    out.html.AddFigureGroup(std::move(svgs),
                            "Fig. 2.3: truth (blue) and eq. 2.4 (red) over the rollout with the "
                            "most active steps, epsilon dashed. Fig. 2.4: decisions of r_co-safe "
                            "against the truth per epsilon; 0.1 is marked.");
    out.Paragraph("Figures: fig_2_3_eq24_series.svg, fig_2_4_epsilon.svg");
  }
}

absl::StatusOr<Chapter2Report> RenderChapter2Report(services::MetricsReader& reader) {
  COSAFE_ASSIGN_OR_RETURN(const Groups groups, LoadGroups(reader));
  Chapter2Report out;
  report::ReportBuilder html("Chapter 2: co-safe multi-agent RL, thesis results recomputed");
  html.SetSubtitle(
      "Total DTW and time of completion of the baseline and the "
      "co-safe ego (\xC2\xA7"
      "2.5.2, "
      "Figs. 2.6-2.10) from the metrics store (newest finished "
      "run per experiment and seed; "
      "latest metric values)");
  html.SetFooter(absl::StrCat("cosafe report --chapter 2; source: ", reader.source()));
  out.chapter2_md =
      "# Chapter 2: co-safe multi-agent RL, thesis results recomputed\n\n"
      "Newest finished run per experiment and seed; changes are of the seed "
      "means "
      "(\xE2\x88\x92"
      "64.1 % is the thesis's 64.1 % reduction).\n";
  SectionOutput o{html, out.chapter2_md};
  for (size_t s = 0; s <= std::size(kStems); ++s) {
    auto it = groups.find(s);
    if (s == std::size(kStems)) {
      if (it == groups.end()) break;
      o.Heading(kOtherHeading);
    } else {
      o.Heading(kStems[s].heading);
      if (it == groups.end()) {
        o.Note(absl::StrCat("Skipped: no finished runs of experiments ", kStems[s].name,
                            "[_suffix]."));
        continue;
      }
    }
    for (const Group& g : it->second) {
      AddExperiment(s < std::size(kStems) ? &kStems[s] : nullptr, g, reader, o, &out.figures);
    }
  }
  AddEq24Section(o, &out.figures);
  out.index_html = html.Render();
  return out;
}

absl::StatusOr<Chapter2Report> RenderChapter2Report(store::MetricsStore& store) {
  services::StoreMetricsReader reader(&store);
  return RenderChapter2Report(reader);
}

absl::StatusOr<std::string> WriteChapter2Report(services::MetricsReader& reader,
                                                const std::string& out_dir) {
  COSAFE_ASSIGN_OR_RETURN(const Chapter2Report r, RenderChapter2Report(reader));
  COSAFE_RETURN_IF_ERROR(CreateReportDirectory(out_dir));
  const std::filesystem::path dir(out_dir);
  COSAFE_RETURN_IF_ERROR(
      report::WriteFileAtomically((dir / "chapter2.md").string(), r.chapter2_md));
  for (const auto& [name, svg] : r.figures) {
    COSAFE_RETURN_IF_ERROR(report::WriteFileAtomically((dir / name).string(), svg));
  }
  std::vector<std::filesystem::path> stale;
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator(dir, ec)) {
    const std::string name = entry.path().filename().string();
    if (absl::StartsWith(name, "fig_") && absl::EndsWith(name, ".svg") &&
        r.figures.count(name) == 0) {
      stale.push_back(entry.path());
    }
  }
  for (const std::filesystem::path& p : stale) std::filesystem::remove(p, ec);
  const std::string index = (dir / "index.html").string();
  COSAFE_RETURN_IF_ERROR(report::WriteFileAtomically(index, r.index_html));
  return index;
}

absl::StatusOr<std::string> WriteChapter2Report(store::MetricsStore& store,
                                                const std::string& out_dir) {
  services::StoreMetricsReader reader(&store);
  return WriteChapter2Report(reader, out_dir);
}

}  // namespace cosafe::cli
