#include "clients/cli/chapter3_report.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <optional>
#include <set>
#include <span>
#include <system_error>
#include <utility>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "clients/cli/chapter_report_common.h"
#include "libs/core/status.h"
#include "libs/experiment/soft_limb_eval.h"
#include "libs/metrics/statistics.h"
#include "libs/report/charts.h"
#include "libs/report/csv.h"
#include "libs/report/grid.h"
#include "libs/report/html.h"
#include "libs/report/soft_limb_figures.h"
#include "libs/report/svg.h"

namespace cosafe::cli {
namespace {

using metrics::MeanStd;

constexpr const char* kTable31Prefix = "dubins_table_3_1_";
constexpr const char* kTable32Prefix = "dubins_table_3_2";
constexpr const char* kSoftLimbPrefix = "soft_limb_safety_filter";
constexpr const char* kLimbGridArtifact = "limb_value_grid.csv";
// Trials behind each limb/hw/<k>/mean_time_to_unsafe_s: the learner's
// LimbEvaluationOptions.trials, always its default 5 (the thesis's); the run
// does not store the count, Fig. 3.8's panel titles show it.
constexpr int kLimbHwTrials = 5;

constexpr int kPanelWidth = 560;
constexpr int kPanelHeight = 360;
constexpr const char* kAlg1Colour = "#0000ff";  // the thesis's blue cross
constexpr const char* kNoRuns = "no runs";      // a method without runs

struct Method {
  const char* name;   // in the experiment name
  const char* label;  // row label
  const char* thesis_return;
  const char* thesis_safety;
};
// Table 3.1's rows.
constexpr Method kMethods[] = {
    {"unconstrained", "Unconstrained task policy", "46.38 ± 20.37", "0.017 ± 0.051"},
    {"reward_penalty", "Reward Penalty", "-2.10 ± 8.49", "1.000 ± 0.000"},
    {"lr", "LR (SAC-Lagrangian)", "2.84 ± 2.34", "1.000 ± 0.000"},
    {"recovery_rl", "Recovery RL [47] (RSPO in the thesis)", "13.37 ± 4.61", "0.855 ± 0.138"},
    {"filtered", "Filtered policy", "7.08 ± 3.37", "1.000 ± 0.000"},
};
constexpr size_t kFilteredMethod = 4;

struct WrappedPolicy {
  const char* name;  // wrap/<name>/...
  const char* label;
  const char* thesis;  // filtered safety rate, mean ± std over 10 seeds
};
// Table 3.2's rows.
constexpr WrappedPolicy kWrapped[] = {
    {"co_trained", "Co-trained policy", "1.0 ± 0.0"},
    {"ppo", "PPO", "0.988 ± 0.023"},
    {"ddpg", "DDPG", "1.0 ± 0.0"},
    {"td3", "TD3", "1.0 ± 0.0"},
    {"random", "Random", "1.0 ± 0.0"},
};

// One run's latest metric values.
using RunData = LatestRun;

// Experiment name -> its newest FINISHED run per seed, newest first.
using Experiments = std::map<std::string, std::vector<RunData>>;

bool Relevant(const std::string& experiment) {
  return absl::StartsWith(experiment, kTable31Prefix) ||
         absl::StartsWith(experiment, kTable32Prefix) ||
         absl::StartsWith(experiment, kSoftLimbPrefix);
}

absl::StatusOr<Experiments> LoadExperiments(services::MetricsReader& reader) {
  auto relevant = [](const store::RunRecord& run) -> absl::StatusOr<bool> {
    return Relevant(run.experiment_name);
  };
  COSAFE_ASSIGN_OR_RETURN(std::vector<RunData> runs, LoadNewestFinishedRuns(reader, relevant));
  Experiments out;
  for (RunData& r : runs) out[r.run.experiment_name].push_back(std::move(r));
  return out;
}

std::string Number(double v, int digits) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

// A compact number for axis-like values (eps2): up to 6 significant digits.
std::string Compact(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

std::string SeedList(const std::vector<RunData>& runs) {
  std::vector<uint64_t> seeds;
  for (const RunData& r : runs) seeds.push_back(r.run.seed);
  std::sort(seeds.begin(), seeds.end());
  return absl::StrJoin(seeds, ", ");
}

// ---------------------------------------------------------------------------
// Table 3.1

struct MethodResult {
  std::vector<double> returns;
  std::vector<double> safety;
  std::optional<MeanStd> ret;
  std::optional<MeanStd> safe;
  std::vector<std::string> policies;  // "filtered"/"task" per run used
  int missing = 0;                    // runs without the metrics
};

// Suffix -> method index -> runs.
using Table31Groups = std::map<std::string, std::map<size_t, const std::vector<RunData>*>>;

Table31Groups GroupTable31(const Experiments& experiments) {
  Table31Groups groups;
  std::vector<size_t> by_length(std::size(kMethods));
  for (size_t m = 0; m < by_length.size(); ++m) by_length[m] = m;
  std::sort(by_length.begin(), by_length.end(), [](size_t a, size_t b) {
    return std::string(kMethods[a].name).size() > std::string(kMethods[b].name).size();
  });
  for (const auto& [name, runs] : experiments) {
    for (size_t m : by_length) {
      std::optional<std::string> suffix =
          ExperimentSuffix(name, absl::StrCat(kTable31Prefix, kMethods[m].name));
      if (!suffix.has_value()) continue;
      groups[*suffix][m] = &runs;
      break;
    }
  }
  return groups;
}

MethodResult Table31Result(const std::vector<RunData>& runs) {
  MethodResult r;
  for (const RunData& run : runs) {
    const bool filtered =
        run.Has("eval/filtered/mean_return") || run.Has("eval/filtered/safety_rate");
    const std::string policy = filtered ? "filtered" : "task";
    std::optional<double> ret = run.Get(absl::StrCat("eval/", policy, "/mean_return"));
    std::optional<double> safe = run.Get(absl::StrCat("eval/", policy, "/safety_rate"));
    if (!ret.has_value() || !safe.has_value()) {
      ++r.missing;
      continue;
    }
    r.returns.push_back(*ret);
    r.safety.push_back(*safe);
    r.policies.push_back(policy);
  }
  r.ret = SeedSummary(r.returns);
  r.safe = SeedSummary(r.safety);
  return r;
}

// The thesis's Table 3.1 pattern, computed.
std::string PatternLine(const std::map<size_t, MethodResult>& results, int rate_digits) {
  const std::string claim =
      absl::StrCat("Thesis pattern (the Filtered policy has safety rate ", Number(1.0, rate_digits),
                   " and the highest return among the methods with safety rate ",
                   Number(1.0, rate_digits), "): ");
  auto filtered = results.find(kFilteredMethod);
  if (filtered == results.end() || !filtered->second.safe.has_value()) {
    return absl::StrCat(claim, "cannot be checked: no Filtered policy results.");
  }
  auto fully_safe = [&](const MeanStd& s) {
    return Number(s.mean, rate_digits) == Number(1.0, rate_digits);
  };
  const MethodResult& f = filtered->second;
  if (!fully_safe(*f.safe)) {
    return absl::StrCat(claim, "does NOT hold: the Filtered policy's safety rate is ",
                        Number(f.safe->mean, rate_digits), ".");
  }
  std::vector<std::string> better;
  std::vector<std::string> safe_methods;
  for (const auto& [m, r] : results) {
    if (m == kFilteredMethod || !r.safe.has_value() || !fully_safe(*r.safe)) continue;
    safe_methods.push_back(kMethods[m].label);
    if (r.ret->mean >= f.ret->mean) {
      better.push_back(absl::StrCat(kMethods[m].label, " (", Number(r.ret->mean, 2), ")"));
    }
  }
  if (!better.empty()) {
    return absl::StrCat(claim, "does NOT hold: ", absl::StrJoin(better, ", "),
                        " reach a return >= the Filtered policy's ", Number(f.ret->mean, 2),
                        " with safety rate ", Number(1.0, rate_digits), ".");
  }
  return absl::StrCat(
      claim, "holds (Filtered policy return ", Number(f.ret->mean, 2),
      safe_methods.empty()
          ? "; no other method has safety rate 1)."
          : absl::StrCat("; also fully safe: ", absl::StrJoin(safe_methods, ", "), ")."));
}

void AddTable31(const Table31Groups& groups, const Chapter3ReportOptions& options,
                SectionOutput out) {
  out.Heading("Table 3.1: comparison with safe model-free RL methods (Dubins car)");
  if (groups.empty()) {
    out.Note(absl::StrCat("Skipped: no finished runs of experiments ", kTable31Prefix,
                          "<method>[_suffix]."));
    return;
  }
  for (const auto& [suffix, methods] : groups) {
    out.SubHeading(absl::StrCat("Experiments ", kTable31Prefix, "<method>", suffix));
    std::map<size_t, MethodResult> results;
    std::vector<std::vector<std::string>> rows;
    std::vector<std::string> notes;
    for (size_t m = 0; m < std::size(kMethods); ++m) {
      auto it = methods.find(m);
      std::vector<std::string> row = {kMethods[m].label};
      if (it == methods.end()) {
        row.insert(row.end(), {kNoRuns, kNoRuns, "0"});
      } else {
        MethodResult r = Table31Result(*it->second);
        row.push_back(MeanStdCell(r.ret, options.return_digits));
        row.push_back(MeanStdCell(r.safe, options.rate_digits));
        row.push_back(absl::StrCat(r.returns.size()));
        if (r.missing > 0) {
          notes.push_back(absl::StrCat(kMethods[m].label, ": ", r.missing,
                                       " run(s) without eval/{filtered,task}/{mean_return,"
                                       "safety_rate} ignored."));
        }
        if (std::count(r.policies.begin(), r.policies.end(), "task") > 0 && m == kFilteredMethod) {
          notes.push_back(
              "Filtered policy: some runs have no eval/filtered metrics; their "
              "eval/task values are used.");
        }
        if (r.ret.has_value()) results[m] = std::move(r);
      }
      row.push_back(kMethods[m].thesis_return);
      row.push_back(kMethods[m].thesis_safety);
      rows.push_back(std::move(row));
    }
    out.AddTable(absl::StrCat("Mean ± sample std over seeds (latest eval/filtered metrics, else "
                              "eval/task; newest finished run per seed)"),
                 {"Method", "Average episodic return", "Safety rate", "Seeds", "Thesis return",
                  "Thesis safety rate"},
                 {false, true, true, true, true, true}, std::move(rows));
    out.Paragraph(PatternLine(results, options.rate_digits));
    for (const std::string& n : notes) out.Note(n);
  }
}

// ---------------------------------------------------------------------------
// Fig. 3.5

struct SweepPoint {
  double eps2 = 0.0;
  std::vector<double> returns;
  std::vector<double> safety;
};

struct Sweep {
  std::vector<SweepPoint> points;  // by eps2
  std::vector<double> alg1;        // alg1/eps2 per seed
  int malformed = 0;               // sweep indices without eps2
};

Sweep CollectSweep(const std::vector<RunData>& runs) {
  std::map<double, SweepPoint> by_eps2;
  Sweep sweep;
  for (const RunData& run : runs) {
    std::set<std::string> indices;
    for (const auto& [key, value] : run.latest) {
      std::vector<std::string> parts = absl::StrSplit(key, '/');
      int k = 0;
      if (parts.size() == 3 && parts[0] == "sweep" && absl::SimpleAtoi(parts[1], &k)) {
        indices.insert(parts[1]);
      }
    }
    for (const std::string& k : indices) {
      std::optional<double> eps2 = run.Get(absl::StrCat("sweep/", k, "/eps2"));
      if (!eps2.has_value()) {
        ++sweep.malformed;
        continue;
      }
      double key = 0.0;
      if (!absl::SimpleAtod(Compact(*eps2), &key)) key = *eps2;
      SweepPoint& p = by_eps2[key];
      p.eps2 = key;
      if (auto r = run.Get(absl::StrCat("sweep/", k, "/mean_return"))) p.returns.push_back(*r);
      if (auto s = run.Get(absl::StrCat("sweep/", k, "/safety_rate"))) p.safety.push_back(*s);
    }
    if (auto a = run.Get("alg1/eps2")) sweep.alg1.push_back(*a);
  }
  for (auto& [eps2, p] : by_eps2) sweep.points.push_back(std::move(p));
  return sweep;
}

// Linear interpolation of (xs, ys) at x, clamped to the ends.
double Interpolate(const std::vector<double>& xs, const std::vector<double>& ys, double x) {
  if (x <= xs.front()) return ys.front();
  for (size_t i = 1; i < xs.size(); ++i) {
    if (x <= xs[i]) {
      const double t = (x - xs[i - 1]) / (xs[i] - xs[i - 1]);
      return ys[i - 1] + t * (ys[i] - ys[i - 1]);
    }
  }
  return ys.back();
}

absl::StatusOr<std::string> SweepPanel(const Sweep& sweep, bool returns, const std::string& title,
                                       const std::string& y_label) {
  report::XyPlot plot;
  plot.frame.title = title;
  plot.frame.x_axis.label = "eps2";
  plot.frame.y_axis.label = y_label;
  plot.frame.width = kPanelWidth;
  plot.frame.height = kPanelHeight;
  plot.frame.legend_width = 170;
  const std::string colour = report::PaletteColour(returns ? 0 : 1);
  report::XyPath line;
  line.name = "mean over seeds";
  line.colour = colour;
  line.width = 2.0;
  std::vector<double> xs, ys;
  for (const SweepPoint& p : sweep.points) {
    std::optional<MeanStd> s = SeedSummary(returns ? p.returns : p.safety);
    if (!s.has_value()) continue;
    xs.push_back(p.eps2);
    ys.push_back(s->mean);
    line.points.push_back({p.eps2, s->mean});
    report::XyPath bar;
    bar.name = plot.overlays.paths.empty() ? "± std over seeds" : "";
    bar.colour = colour;
    bar.width = 1.2;
    bar.points = {{p.eps2, s->mean - s->std}, {p.eps2, s->mean + s->std}};
    if (s->count > 1) plot.overlays.paths.push_back(std::move(bar));
    report::XyMarker m;
    m.at = {p.eps2, s->mean};
    m.colour = colour;
    m.size = 3.5;
    plot.overlays.markers.push_back(m);
  }
  // Padded domains so that the end points and error bars are not on the frame.
  if (line.points.empty()) return std::string();  // no values of this stat
  double x_lo = line.points.front().x, x_hi = x_lo;
  double y_lo = line.points.front().y, y_hi = y_lo;
  for (const report::Point2& p : line.points) {
    x_lo = std::min(x_lo, p.x);
    x_hi = std::max(x_hi, p.x);
    y_lo = std::min(y_lo, p.y);
    y_hi = std::max(y_hi, p.y);
  }
  for (const report::XyPath& bar : plot.overlays.paths) {
    y_lo = std::min(y_lo, bar.points[0].y);
    y_hi = std::max(y_hi, bar.points[1].y);
  }
  if (x_hi > x_lo) {
    plot.frame.x_axis.min = x_lo - 0.05 * (x_hi - x_lo);
    plot.frame.x_axis.max = x_hi + 0.05 * (x_hi - x_lo);
  }
  const double y_pad = y_hi > y_lo ? 0.08 * (y_hi - y_lo) : std::max(0.05, 0.05 * std::fabs(y_hi));
  plot.frame.y_axis.min = y_lo - y_pad;
  plot.frame.y_axis.max = y_hi + y_pad;
  plot.overlays.paths.insert(plot.overlays.paths.begin(), std::move(line));
  if (!sweep.alg1.empty() && !xs.empty()) {
    const double eps2_hat = SeedSummary(sweep.alg1)->mean;
    report::XyMarker cross;
    cross.name = absl::StrCat("Alg. 1: eps2 = ", Compact(eps2_hat));
    cross.shape = report::MarkerShape::kCross;
    cross.colour = kAlg1Colour;
    cross.size = 7.0;
    cross.at = {eps2_hat, Interpolate(xs, ys, eps2_hat)};
    plot.overlays.markers.push_back(cross);
  }
  return report::RenderXyPlot(plot);
}

// The panels side by side in one SVG document (nested viewports).
std::string SideBySide(const std::vector<std::string>& panels) {
  std::string body;
  for (size_t i = 0; i < panels.size(); ++i) {
    const std::string& p = panels[i];
    if (absl::StartsWith(p, "<svg ")) {
      absl::StrAppend(&body, "<g class=\"panel\">\n<svg x=\"", i * kPanelWidth, "\" y=\"0\" ",
                      p.substr(5), "</g>\n");
    }
  }
  const size_t width = panels.size() * kPanelWidth;
  return report::StandaloneSvg(absl::StrCat("<svg width=\"", width, "\" height=\"", kPanelHeight,
                                            "\" viewBox=\"0 0 ", width, " ", kPanelHeight, "\">\n",
                                            body, "</svg>\n"));
}

absl::Status AddFig35(const Table31Groups& groups, const Chapter3ReportOptions& options,
                      report::ReportBuilder& html, std::string& svg_file) {
  html.BeginSection("Fig. 3.5: return and safety rate against eps2 (Filtered policy)");
  bool any = false;
  for (const auto& [suffix, methods] : groups) {
    auto it = methods.find(kFilteredMethod);
    if (it == methods.end()) continue;
    const Sweep sweep = CollectSweep(*it->second);
    const std::string experiment = absl::StrCat(kTable31Prefix, "filtered", suffix);
    if (sweep.points.empty()) {
      html.AddNote(absl::StrCat("Skipped ", experiment, ": no sweep/<k>/eps2 metrics."));
      continue;
    }
    std::vector<std::string> panels;
    COSAFE_ASSIGN_OR_RETURN(std::string left, SweepPanel(sweep, true, "Average episodic return",
                                                         "average episodic return"));
    COSAFE_ASSIGN_OR_RETURN(std::string right,
                            SweepPanel(sweep, false, "Safety rate", "safety rate"));
    for (std::string* panel : {&left, &right}) {
      if (!panel->empty()) panels.push_back(std::move(*panel));
    }
    if (panels.empty()) {
      html.AddNote(absl::StrCat("Skipped ", experiment,
                                ": sweep points without mean_return or "
                                "safety_rate."));
      continue;
    }
    any = true;
    html.AddParagraph(absl::StrCat("Experiment ", experiment, " (", it->second->size(),
                                   " seed(s): ", SeedList(*it->second), ")"));
    std::string caption = absl::StrCat(
        "Thesis Fig. 3.5 recomputed: the filtered policy's mean over seeds (error bars ± sample "
        "std) at each eps2 of the sweep; higher eps2 should be safer and earn less.");
    if (!sweep.alg1.empty()) {
      absl::StrAppend(&caption, " The blue cross is Alg. 1's estimate (mean of alg1/eps2 over ",
                      sweep.alg1.size(), " seed(s)) on the interpolated curve.");
    }
    if (svg_file.empty()) svg_file = SideBySide(panels);
    html.AddFigureGroup(std::move(panels), std::move(caption));
    report::Table t;
    t.caption = "Sweep values (mean ± sample std over seeds)";
    t.columns = {"eps2", "average episodic return", "safety rate", "seeds"};
    for (const SweepPoint& p : sweep.points) {
      t.rows.push_back({Compact(p.eps2), MeanStdCell(SeedSummary(p.returns), options.return_digits),
                        MeanStdCell(SeedSummary(p.safety), options.rate_digits),
                        absl::StrCat(std::max(p.returns.size(), p.safety.size()))});
    }
    html.AddTable(std::move(t));
    if (sweep.malformed > 0) {
      html.AddNote(
          absl::StrCat(sweep.malformed, " sweep point(s) without sweep/<k>/eps2 ignored."));
    }
  }
  if (!any) {
    html.AddNote(absl::StrCat("Skipped: no finished ", kTable31Prefix,
                              "filtered* runs with sweep/<k>/eps2 metrics."));
  }
  return absl::OkStatus();
}

// ---------------------------------------------------------------------------
// Table 3.2

void AddTable32(const Experiments& experiments, const Chapter3ReportOptions& options,
                SectionOutput out) {
  out.Heading("Table 3.2: safety rate of filtering different policies (Dubins car)");
  bool any = false;
  for (const auto& [name, runs] : experiments) {
    if (!ExperimentSuffix(name, kTable32Prefix).has_value()) continue;
    any = true;
    out.SubHeading(
        absl::StrCat("Experiment ", name, " (", runs.size(), " seed(s): ", SeedList(runs), ")"));
    std::vector<std::vector<std::string>> rows;
    for (const WrappedPolicy& p : kWrapped) {
      auto values = [&](const char* stat) {
        std::vector<double> v;
        for (const RunData& r : runs) {
          if (auto x = r.Get(absl::StrCat("wrap/", p.name, "/", stat))) v.push_back(*x);
        }
        return v;
      };
      const std::vector<double> safety = values("safety_rate");
      rows.push_back(
          {p.label, MeanStdCell(SeedSummary(safety), options.rate_digits),
           MeanStdCell(SeedSummary(values("unfiltered_safety_rate")), options.rate_digits),
           MeanStdCell(SeedSummary(values("mean_return")), options.return_digits),
           MeanStdCell(SeedSummary(values("intervention_rate")), options.rate_digits),
           absl::StrCat(safety.size()), p.thesis});
    }
    out.AddTable("Mean ± sample std over seeds (wrap/<policy>/<stat>)",
                 {"Policy", "Filtered safety rate", "Unfiltered safety rate", "Average return",
                  "Intervention rate", "Seeds", "Thesis safety rate"},
                 {false, true, true, true, true, true, true}, std::move(rows));
  }
  if (!any) {
    out.Note(
        absl::StrCat("Skipped: no finished runs of experiments ", kTable32Prefix, "[_suffix]."));
  }
}

// ---------------------------------------------------------------------------
// Soft limb


// One soft-limb run's stored artifacts and trajectories, read once.
struct LimbRunData {
  std::vector<store::ArtifactInfo> artifacts;
  std::vector<store::Trajectory> trajectories;

  bool HasArtifact(absl::string_view name) const {
    return std::any_of(artifacts.begin(), artifacts.end(),
                       [&](const store::ArtifactInfo& a) { return a.name == name; });
  }
  // Episode 0 of the trajectory `name`, or null.
  const store::Trajectory* Find(absl::string_view name) const {
    for (const store::Trajectory& t : trajectories) {
      if (t.name == name && t.episode == 0) return &t;
    }
    return nullptr;
  }
};

// A figure rebuilt from one run's data: the SVG or why the data cannot be
// drawn, and the parts of the data left out.
struct Rebuilt {
  absl::StatusOr<std::string> svg;
  std::vector<std::string> notes;
};

// InvalidArgument unless `t` has the kLimbFrame* layout.
absl::Status CheckLimbFrames(const store::Trajectory& t) {
  if (t.frame_dim != experiment::kLimbFrameDim ||
      t.frames.size() % static_cast<size_t>(experiment::kLimbFrameDim) != 0) {
    return absl::InvalidArgumentError(absl::StrCat("trajectory ", t.name, " has frame_dim ",
                                                   t.frame_dim, " and ", t.frames.size(),
                                                   " values, expected frame_dim ",
                                                   experiment::kLimbFrameDim));
  }
  return absl::OkStatus();
}

double FrameValue(const store::Trajectory& t, int64_t frame, int column) {
  return t.frames[static_cast<size_t>(frame * experiment::kLimbFrameDim + column)];
}

std::vector<report::Point2> ThetaPath(const store::Trajectory& t) {
  std::vector<report::Point2> out;
  for (int64_t n = 0; n < t.frame_count(); ++n) {
    out.push_back({FrameValue(t, n, experiment::kLimbFrameThetaX),
                   FrameValue(t, n, experiment::kLimbFrameThetaY)});
  }
  return out;
}

// Fig. 3.7 from the run's limb_value_grid.csv and its limb/unfiltered and
// limb/filtered diamonds (a missing one is not drawn), as the learner's
// EvaluateSoftLimb draws it: contours at 0, 90 and the run's filter/eps2.
// The safe circle has the figure's default radius, 30 deg (the thesis's and
// the experiment files' unsafe_angle_deg; the run does not store it as a
// metric). nullopt without the grid.
std::optional<Rebuilt> RebuildFig37(services::MetricsReader& reader, const RunData& run,
                                    const LimbRunData& data) {
  if (!data.HasArtifact(kLimbGridArtifact)) return std::nullopt;
  Rebuilt out;
  out.svg = [&]() -> absl::StatusOr<std::string> {
    COSAFE_ASSIGN_OR_RETURN(const store::Artifact csv,
                            reader.GetArtifact(run.run.run_id, kLimbGridArtifact));
    COSAFE_ASSIGN_OR_RETURN(const report::NumericCsv table,
                            report::ParseNumericCsv(csv.bytes, kLimbGridArtifact));
    COSAFE_ASSIGN_OR_RETURN(
        const std::vector<const std::vector<double>*> columns,
        report::RequireColumns(table, {"theta_x_deg", "theta_y_deg", "value"},
                               kLimbGridArtifact));
    report::LimbValueFigure figure;
    COSAFE_ASSIGN_OR_RETURN(figure.value, report::GridFromRows(*columns[0], *columns[1],
                                                               *columns[2], kLimbGridArtifact));
    if (std::optional<double> eps2 = run.Get("filter/eps2");
        eps2.has_value() && std::isfinite(*eps2) && *eps2 != 0.0 && *eps2 != 90.0) {
      figure.contour_levels.push_back(*eps2);
    }
    for (const auto& [name, path] :
         {std::pair<const char*, std::vector<report::Point2>*>{"limb/unfiltered",
                                                               &figure.unfiltered},
          {"limb/filtered", &figure.filtered}}) {
      const store::Trajectory* t = data.Find(name);
      if (t == nullptr) {
        out.notes.push_back(absl::StrCat("trajectory ", name, " not stored: not drawn"));
        continue;
      }
      COSAFE_RETURN_IF_ERROR(CheckLimbFrames(*t));
      *path = ThetaPath(*t);
    }
    return report::RenderLimbValueFigure(figure);
  }();
  return out;
}

// Fig. 3.8 from the run's limb/hw/<k> trajectories (trial 0 per eps2, the
// learner's panel) with limb/hw/<k>/{eps2,mean_time_to_unsafe_s}, one panel
// per k in k's order; a trajectory without those metrics or without V on
// every frame is left out. nullopt without limb/hw/<k> trajectories.
std::optional<Rebuilt> RebuildFig38(const RunData& run, const LimbRunData& data) {
  std::map<int, const store::Trajectory*> by_k;
  for (const store::Trajectory& t : data.trajectories) {
    std::vector<std::string> parts = absl::StrSplit(t.name, '/');
    int k = 0;
    if (t.episode == 0 && parts.size() == 3 && parts[0] == "limb" && parts[1] == "hw" &&
        absl::SimpleAtoi(parts[2], &k) && k >= 0) {
      by_k[k] = &t;
    }
  }
  if (by_k.empty()) return std::nullopt;
  Rebuilt out;
  report::LimbEps2Figure figure;
  for (const auto& [k, t] : by_k) {
    const std::string prefix = absl::StrCat("limb/hw/", k, "/");
    std::optional<double> eps2 = run.Get(prefix + "eps2");
    std::optional<double> time = run.Get(prefix + "mean_time_to_unsafe_s");
    if (!eps2.has_value() || !time.has_value()) {
      out.notes.push_back(absl::StrCat("trajectory ", t->name, " left out: no ", prefix,
                                       !eps2.has_value() ? "eps2" : "mean_time_to_unsafe_s"));
      continue;
    }
    if (absl::Status s = CheckLimbFrames(*t); !s.ok()) {
      out.notes.push_back(absl::StrCat("trajectory ", t->name, " left out: ", s.message()));
      continue;
    }
    report::LimbEps2Panel panel;
    panel.eps2 = *eps2;
    panel.mean_time_s = *time;
    panel.trials = kLimbHwTrials;
    panel.theta_deg = ThetaPath(*t);
    bool valued = true;
    for (int64_t n = 0; n < t->frame_count(); ++n) {
      valued = valued && FrameValue(*t, n, experiment::kLimbFrameHasValue) == 1.0;
      panel.value.push_back(FrameValue(*t, n, experiment::kLimbFrameValue));
    }
    if (!valued || panel.theta_deg.size() < 2) {
      out.notes.push_back(absl::StrCat("trajectory ", t->name, " left out: ",
                                       valued ? "fewer than 2 frames" : "frames without V(x)"));
      continue;
    }
    figure.panels.push_back(std::move(panel));
  }
  if (figure.panels.empty()) {
    out.svg = absl::InvalidArgumentError("no limb/hw/<k> trajectory can be drawn");
  } else {
    out.svg = report::RenderLimbEps2Figure(figure);
  }
  return out;
}

// `fig_3_7_svg` and `fig_3_8_svg` get the first experiment's rebuilt figures.
absl::Status AddSoftLimb(services::MetricsReader& reader, const Experiments& experiments,
                         const Chapter3ReportOptions& options, SectionOutput out,
                         std::string* fig_3_7_svg, std::string* fig_3_8_svg) {
  out.Heading("Soft limb: safety filter on hardware (Figs. 3.7-3.8)");
  bool any = false;
  for (const auto& [name, runs] : experiments) {
    if (!ExperimentSuffix(name, kSoftLimbPrefix).has_value()) continue;
    any = true;
    out.SubHeading(
        absl::StrCat("Experiment ", name, " (", runs.size(), " seed(s): ", SeedList(runs), ")"));
    auto values = [&](const std::string& key) {
      std::vector<double> v;
      for (const RunData& r : runs) {
        if (auto x = r.Get(key)) v.push_back(*x);
      }
      return v;
    };
    const int rd = options.return_digits;
    out.AddTable("Diamond sequence with and without the filter (mean ± sample std over seeds)",
                 {"Quantity", "Unfiltered", "Filtered", "Seeds", "Thesis"},
                 {false, true, true, true, false},
                 {{"max |theta| [deg]",
                   MeanStdCell(SeedSummary(values("limb/unfiltered/max_theta_deg")), rd),
                   MeanStdCell(SeedSummary(values("limb/filtered/max_theta_deg")), rd),
                   absl::StrCat(values("limb/filtered/max_theta_deg").size()),
                   "filtered stays inside |theta| < 30 deg; unfiltered leaves it (Fig. 3.7)"},
                  {"time outside the safe region (fraction)",
                   MeanStdCell(SeedSummary(values("limb/unfiltered/time_outside_fraction")),
                               options.rate_digits),
                   MeanStdCell(SeedSummary(values("limb/filtered/time_outside_fraction")),
                               options.rate_digits),
                   absl::StrCat(values("limb/filtered/time_outside_fraction").size()),
                   "filtered 0 (Fig. 3.7)"}});

    // limb/hw/<k>/...: grouped by eps2 over seeds.
    struct HwPoint {
      std::vector<double> time;
      std::vector<double> safety;
    };
    std::map<double, HwPoint> hw;
    for (const RunData& r : runs) {
      std::set<std::string> indices;
      for (const auto& [key, value] : r.latest) {
        std::vector<std::string> parts = absl::StrSplit(key, '/');
        int k = 0;
        if (parts.size() == 4 && parts[0] == "limb" && parts[1] == "hw" &&
            absl::SimpleAtoi(parts[2], &k)) {
          indices.insert(parts[2]);
        }
      }
      for (const std::string& k : indices) {
        std::optional<double> eps2 = r.Get(absl::StrCat("limb/hw/", k, "/eps2"));
        if (!eps2.has_value()) continue;
        HwPoint& p = hw[*eps2];
        if (auto t = r.Get(absl::StrCat("limb/hw/", k, "/mean_time_to_unsafe_s"))) {
          p.time.push_back(*t);
        }
        if (auto s = r.Get(absl::StrCat("limb/hw/", k, "/safety_rate"))) p.safety.push_back(*s);
      }
    }
    if (hw.empty()) {
      out.Note("No hardware eps2 trials (limb/hw/<k>/eps2).");
    } else {
      std::vector<std::vector<std::string>> rows;
      std::vector<std::pair<double, double>> means;  // (eps2, mean time)
      for (const auto& [eps2, p] : hw) {
        std::optional<MeanStd> t = SeedSummary(p.time);
        if (t.has_value()) means.push_back({eps2, t->mean});
        rows.push_back({Compact(eps2), MeanStdCell(t, rd),
                        MeanStdCell(SeedSummary(p.safety), options.rate_digits),
                        absl::StrCat(p.time.size()), "grows with eps2 (Fig. 3.8)"});
      }
      out.AddTable("Hardware trials: mean time until the limb reaches the unsafe region",
                   {"eps2", "Mean time until unsafe [s]", "Safety rate", "Seeds", "Thesis"},
                   {true, true, true, true, false}, std::move(rows));
      bool strict = true;
      std::optional<size_t> drop;
      for (size_t i = 1; i < means.size(); ++i) {
        if (means[i].second <= means[i - 1].second) strict = false;
        if (means[i].second < means[i - 1].second && !drop.has_value()) drop = i;
      }
      if (means.size() < 2) {
        out.Paragraph(
            "Monotonicity in eps2: cannot be checked (fewer than two eps2 values with "
            "a time).");
      } else if (drop.has_value()) {
        const size_t i = *drop;
        out.Paragraph(absl::StrCat(
            "Mean time until unsafe is NOT monotone in eps2: it drops from ",
            Number(means[i - 1].second, rd), " s at eps2 = ", Compact(means[i - 1].first), " to ",
            Number(means[i].second, rd), " s at eps2 = ", Compact(means[i].first), "."));
      } else {
        out.Paragraph(strict ? "Mean time until unsafe is monotone in eps2 (strictly increasing), "
                               "as in the thesis."
                             : "Mean time until unsafe is monotone in eps2 (non-decreasing, with "
                               "ties).");
      }
    }

    // Figures: rebuilt from the newest run with the data, else the newest
    // run's stored artifact.
    std::vector<std::optional<LimbRunData>> loaded(runs.size());
    auto load = [&](size_t i) -> absl::StatusOr<const LimbRunData*> {
      if (!loaded[i].has_value()) {
        LimbRunData d;
        COSAFE_ASSIGN_OR_RETURN(d.artifacts, reader.ListArtifacts(runs[i].run.run_id));
        COSAFE_ASSIGN_OR_RETURN(d.trajectories, reader.GetTrajectories(runs[i].run.run_id));
        loaded[i] = std::move(d);
      }
      return &*loaded[i];
    };
    for (const bool fig37 : {true, false}) {
      const char* figure = fig37 ? "Fig. 3.7" : "Fig. 3.8";
      const char* artifact = fig37 ? "fig_3_7.svg" : "fig_3_8.svg";
      std::string* file = fig37 ? fig_3_7_svg : fig_3_8_svg;
      bool shown = false;
      for (size_t i = 0; i < runs.size() && !shown; ++i) {
        COSAFE_ASSIGN_OR_RETURN(const LimbRunData* data, load(i));
        const std::string& run_id = runs[i].run.run_id;
        std::optional<Rebuilt> rebuilt =
            fig37 ? RebuildFig37(reader, runs[i], *data) : RebuildFig38(runs[i], *data);
        if (!rebuilt.has_value()) continue;
        for (const std::string& note : rebuilt->notes) {
          out.Note(absl::StrCat(figure, " of run ", run_id, ": ", note, "."));
        }
        if (!rebuilt->svg.ok()) {
          out.Note(absl::StrCat(figure, " of run ", run_id, " not rebuilt from its data: ",
                                rebuilt->svg.status().message()));
          continue;
        }
        const std::string source =
            fig37 ? "limb_value_grid.csv, limb/unfiltered and limb/filtered"
                  : absl::StrCat("limb/hw/<k> (trial 0 of ", kLimbHwTrials,
                                 " per eps2; t is the mean over the trials)");
        out.html.AddFigure(*rebuilt->svg, absl::StrCat("Thesis ", figure, ", rebuilt from run ",
                                                       run_id, "'s ", source, "."));
        absl::StrAppend(&out.markdown, "Figure: ", figure, " rebuilt from run ", run_id, "'s ",
                        source, " (", artifact, ", in index.html).\n\n");
        if (file->empty()) *file = *std::move(rebuilt->svg);
        shown = true;
      }
      // No run has the data: the newest run's artifact, vetted.
      for (size_t i = 0; i < runs.size() && !shown; ++i) {
        COSAFE_ASSIGN_OR_RETURN(const LimbRunData* data, load(i));
        if (!data->HasArtifact(artifact)) continue;
        const std::string& run_id = runs[i].run.run_id;
        absl::StatusOr<store::Artifact> a = reader.GetArtifact(run_id, artifact);
        absl::StatusOr<std::string> svg =
            a.ok() ? report::InlinableSvg(a->bytes, artifact) : absl::StatusOr<std::string>(a.status());
        if (!svg.ok()) {
          out.html.AddNote(absl::StrCat("Artifact ", artifact, " of run ", run_id,
                                        " not shown: ", svg.status().message()));
        } else {
          out.html.AddFigure(*svg, absl::StrCat("Thesis ", figure, " (artifact ", artifact,
                                                " of run ", run_id, ")."));
          absl::StrAppend(&out.markdown, "Figure: artifact `", artifact, "` of run ", run_id,
                          " (in index.html).\n\n");
        }
        shown = true;
      }
    }
  }
  if (!any) {
    out.Note(
        absl::StrCat("Skipped: no finished runs of experiments ", kSoftLimbPrefix, "[_suffix]."));
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status ValidateChapter3ReportOptions(const Chapter3ReportOptions& options) {
  if (options.return_digits < 0 || options.return_digits > 6) {
    return absl::InvalidArgumentError(absl::StrCat(
        "Chapter3ReportOptions.return_digits must be in [0, 6], got ", options.return_digits));
  }
  if (options.rate_digits < 0 || options.rate_digits > 6) {
    return absl::InvalidArgumentError(absl::StrCat(
        "Chapter3ReportOptions.rate_digits must be in [0, 6], got ", options.rate_digits));
  }
  return absl::OkStatus();
}

absl::StatusOr<Chapter3Report> RenderChapter3Report(services::MetricsReader& reader,
                                                    const Chapter3ReportOptions& options) {
  COSAFE_RETURN_IF_ERROR(ValidateChapter3ReportOptions(options));
  COSAFE_ASSIGN_OR_RETURN(const Experiments experiments, LoadExperiments(reader));
  Chapter3Report out;
  report::ReportBuilder html("Chapter 3: the Q-learning safety filter, thesis results recomputed");
  html.SetSubtitle(
      "Tables 3.1 and 3.2, Fig. 3.5 and the soft limb's Figs. 3.7-3.8 from the metrics store "
      "(newest finished run per experiment and seed; latest metric values)");
  html.SetFooter(absl::StrCat("cosafe report --chapter 3; source: ", reader.source()));
  const Table31Groups groups = GroupTable31(experiments);
  AddTable31(groups, options, SectionOutput{html, out.table_3_1_md});
  COSAFE_RETURN_IF_ERROR(AddFig35(groups, options, html, out.fig_3_5_svg));
  AddTable32(experiments, options, SectionOutput{html, out.table_3_2_md});
  COSAFE_RETURN_IF_ERROR(AddSoftLimb(reader, experiments, options,
                                     SectionOutput{html, out.soft_limb_md}, &out.fig_3_7_svg,
                                     &out.fig_3_8_svg));
  out.index_html = html.Render();
  return out;
}

absl::StatusOr<Chapter3Report> RenderChapter3Report(store::MetricsStore& store,
                                                    const Chapter3ReportOptions& options) {
  services::StoreMetricsReader reader(&store);
  return RenderChapter3Report(reader, options);
}

absl::StatusOr<std::string> WriteChapter3Report(services::MetricsReader& reader,
                                                const std::string& out_dir,
                                                const Chapter3ReportOptions& options) {
  COSAFE_ASSIGN_OR_RETURN(const Chapter3Report r, RenderChapter3Report(reader, options));
  COSAFE_RETURN_IF_ERROR(CreateReportDirectory(out_dir));
  const std::filesystem::path dir(out_dir);
  std::error_code ec;
  auto write = [&](const char* name, const std::string& text) {
    return report::WriteFileAtomically((dir / name).string(), text);
  };
  COSAFE_RETURN_IF_ERROR(write("table_3_1.md", r.table_3_1_md));
  COSAFE_RETURN_IF_ERROR(write("table_3_2.md", r.table_3_2_md));
  COSAFE_RETURN_IF_ERROR(write("soft_limb.md", r.soft_limb_md));
  for (const auto& [name, svg] : {std::pair<const char*, const std::string*>{"fig_3_5.svg",
                                                                              &r.fig_3_5_svg},
                                   {"fig_3_7.svg", &r.fig_3_7_svg},
                                   {"fig_3_8.svg", &r.fig_3_8_svg}}) {
    if (!svg->empty()) {
      COSAFE_RETURN_IF_ERROR(write(name, *svg));
    } else {
      std::filesystem::remove(dir / name, ec);
    }
  }
  const std::string index = (dir / "index.html").string();
  COSAFE_RETURN_IF_ERROR(report::WriteFileAtomically(index, r.index_html));
  return index;
}

absl::StatusOr<std::string> WriteChapter3Report(store::MetricsStore& store,
                                                const std::string& out_dir,
                                                const Chapter3ReportOptions& options) {
  services::StoreMetricsReader reader(&store);
  return WriteChapter3Report(reader, out_dir, options);
}

}  // namespace cosafe::cli
