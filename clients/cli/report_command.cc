#include "clients/cli/report_command.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <limits>
#include <map>
#include <optional>
#include <set>
#include <utility>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "clients/cli/chapter2_report.h"
#include "libs/core/status.h"
#include "libs/report/charts.h"
#include "libs/report/co_safe_figures.h"
#include "libs/report/contour.h"
#include "libs/report/svg.h"
#include "libs/report/csv.h"
#include "libs/report/grid.h"
#include "libs/report/html.h"

namespace cosafe::cli {
namespace {

using report::ContourSpec;
using report::Grid2D;
using report::HeatMap;
using report::LineChart;
using report::LineSeries;
using report::Point2;
using report::ReportBuilder;
using report::Table;
using store::MetricSeries;

// Figure sizes (px).
constexpr int kWideWidth = 980;
constexpr int kWideHeight = 380;
constexpr int kSmallWidth = 540;
constexpr int kSmallHeight = 300;
constexpr int kMapWidth = 880;
constexpr int kMapHeight = 520;
constexpr int kMapLegendWidth = 190;  // the same plot size for every x-v figure

// Thesis Fig. 3.4 contour colours (this project's choice of the brief).
constexpr const char* kAnalyticColour = "#000000";
constexpr const char* kEps0Colour = "#d62728";
constexpr const char* kEps2Colour = "#006d2c";
constexpr const char* kConservativeColour = "#1f77b4";
constexpr const char* kBoxColour = "#ff00ff";
constexpr const char* kGoalColour = "#39ff14";

constexpr const char* kValueGridArtifact = "value_grid.csv";
constexpr const char* kBoxGridArtifacts[] = {"value_grid_box.csv", "value_box_grid.csv"};
constexpr const char* kAlg1Artifact = "alg1_trials.csv";
constexpr const char* kCoSafeAnimationArtifact = "animation_co_safe.svg";
// Metric prefixes the co-safe section shows (services/learner/co_safe_run.h).
constexpr const char* kCoSafePrefixes[] = {"cosafe/", "stage/", "time/train_seconds",
                                           "time/eval_seconds", "env/num_agents"};

// Policies and stats of eval/<policy>/<stat> in the order of the table;
// unknown ones follow alphabetically.
constexpr const char* kPolicyOrder[] = {"filtered", "task", "safe", "filter0", "random",
                                        "random_f"};
constexpr const char* kStatOrder[] = {"safety_rate", "mean_return", "std_return",
                                      "success_rate", "mean_length", "interventions"};

std::string PolicyDescription(const std::string& policy) {
  static const std::map<std::string, std::string> kDescriptions = {
      {"filtered", "pi_filter (eq. 3.5), task policy filtered with the chosen eps2"},
      {"task", "task policy alone"},
      {"safe", "safety policy pi_safe alone"},
      {"filter0", "pi_filter with eps2 = 0"},
      {"random", "uniform random actions"},
      {"random_f", "uniform random actions filtered with the chosen eps2"}};
  auto it = kDescriptions.find(policy);
  return it == kDescriptions.end() ? "" : it->second;
}

// A number for tables: integers exactly, others with 4 significant digits.
std::string FormatValue(double v) {
  if (!std::isfinite(v)) return std::isnan(v) ? "NaN" : (v > 0 ? "+Inf" : "-Inf");
  char buf[64];
  if (v == std::round(v) && std::fabs(v) < 1e15) {
    std::snprintf(buf, sizeof buf, "%.0f", v);
  } else {
    std::snprintf(buf, sizeof buf, "%.4g", v);
  }
  return buf;
}

std::string FormatTimeMs(int64_t ms) {
  const std::time_t seconds = static_cast<std::time_t>(ms / 1000);
  std::tm tm{};
  if (gmtime_r(&seconds, &tm) == nullptr) return absl::StrCat(ms, " ms");
  char buf[64];
  std::strftime(buf, sizeof buf, "%Y-%m-%d %H:%M:%S UTC", &tm);
  return buf;
}

std::string FormatDuration(int64_t ms) {
  const double s = static_cast<double>(ms) / 1000.0;
  char buf[64];
  if (s < 60) {
    std::snprintf(buf, sizeof buf, "%.1f s", s);
  } else if (s < 3600) {
    std::snprintf(buf, sizeof buf, "%d min %02d s", static_cast<int>(s / 60),
                  static_cast<int>(std::fmod(s, 60)));
  } else {
    std::snprintf(buf, sizeof buf, "%d h %02d min", static_cast<int>(s / 3600),
                  static_cast<int>(std::fmod(s, 3600) / 60));
  }
  return buf;
}

// True for text that reads as UTF-8 without control characters other than
// tab and newline (a YAML spec; not a serialized proto).
bool IsPrintableText(const std::string& s) {
  for (unsigned char c : s) {
    if (c < 0x20 && c != '\n' && c != '\t' && c != '\r') return false;
  }
  return true;
}

// Every `stride`-th index so that at most `max_points` remain (the last
// point is always kept).
std::vector<size_t> Thin(size_t n, int max_points) {
  std::vector<size_t> keep;
  const size_t limit = static_cast<size_t>(max_points);
  const size_t stride = n <= limit ? 1 : (n + limit - 1) / limit;
  for (size_t i = 0; i < n; i += stride) keep.push_back(i);
  if (n > 0 && keep.back() != n - 1) keep.push_back(n - 1);
  return keep;
}

LineSeries SeriesOf(const MetricSeries& m, std::string name, int max_points) {
  LineSeries s;
  s.name = std::move(name);
  for (size_t i : Thin(m.size(), max_points)) {
    s.x.push_back(static_cast<double>(m.steps[i]));
    s.y.push_back(m.values[i]);
  }
  return s;
}

LineChart Chart(std::string title, std::string x_label, std::string y_label, int width,
                int height) {
  LineChart chart;
  chart.frame.title = std::move(title);
  chart.frame.x_axis.label = std::move(x_label);
  chart.frame.y_axis.label = std::move(y_label);
  chart.frame.width = width;
  chart.frame.height = height;
  return chart;
}

// The part of `key` after `prefix`.
std::string Suffix(const std::string& key, absl::string_view prefix) {
  return key.substr(prefix.size());
}

// Orders names by a preferred list, then alphabetically.
template <size_t N>
std::vector<std::string> Ordered(const std::set<std::string>& names, const char* const (&order)[N]) {
  std::vector<std::string> out;
  for (const char* name : order) {
    if (names.count(name) > 0) out.emplace_back(name);
  }
  for (const std::string& name : names) {
    if (std::find(out.begin(), out.end(), name) == out.end()) out.push_back(name);
  }
  return out;
}

// ---------------------------------------------------------------------------
// The value grid artifact (Fig. 3.4).

struct ValueGrid {
  Grid2D v_safe;
  std::optional<Grid2D> pi_safe;
  std::optional<Grid2D> in_safe_box;
  std::optional<Grid2D> analytic_safe;
};

absl::StatusOr<ValueGrid> ParseValueGrid(const std::string& bytes, const std::string& name) {
  COSAFE_ASSIGN_OR_RETURN(report::NumericCsv csv, report::ParseNumericCsv(bytes, name));
  COSAFE_ASSIGN_OR_RETURN(auto cols, report::RequireColumns(csv, {"x", "v", "v_safe"}, name));
  ValueGrid grid;
  COSAFE_ASSIGN_OR_RETURN(grid.v_safe, report::GridFromRows(*cols[0], *cols[1], *cols[2], name));
  auto optional_column = [&](const char* column) -> absl::StatusOr<std::optional<Grid2D>> {
    const int c = csv.Find(column);
    if (c < 0) return std::optional<Grid2D>();
    COSAFE_ASSIGN_OR_RETURN(Grid2D g, report::WithValues(grid.v_safe,
                                                         csv.columns[static_cast<size_t>(c)],
                                                         absl::StrCat(name, " column ", column)));
    return std::optional<Grid2D>(std::move(g));
  };
  COSAFE_ASSIGN_OR_RETURN(grid.pi_safe, optional_column("pi_safe"));
  COSAFE_ASSIGN_OR_RETURN(grid.in_safe_box, optional_column("in_safe_box"));
  COSAFE_ASSIGN_OR_RETURN(grid.analytic_safe, optional_column("analytic_safe"));
  return grid;
}

struct Box {
  double x_min, x_max, v_min, v_max;
};

// The safe box: the extent of a box grid's cells (sampled at the centres of
// a grid over exactly the box), else the bounding cells of in_safe_box on
// the full grid (accurate to half a cell).
std::optional<Box> SafeBox(const ValueGrid* full, const ValueGrid* box_grid) {
  if (box_grid != nullptr) {
    const std::vector<double> ex = report::CellEdges(box_grid->v_safe.xs);
    const std::vector<double> ev = report::CellEdges(box_grid->v_safe.ys);
    return Box{ex.front(), ex.back(), ev.front(), ev.back()};
  }
  if (full == nullptr || !full->in_safe_box.has_value()) return std::nullopt;
  const Grid2D& in = *full->in_safe_box;
  const std::vector<double> ex = report::CellEdges(in.xs);
  const std::vector<double> ev = report::CellEdges(in.ys);
  std::optional<Box> box;
  for (size_t j = 0; j < in.ny(); ++j) {
    for (size_t i = 0; i < in.nx(); ++i) {
      if (!(in.at(i, j) > 0.5)) continue;
      if (!box) box = Box{ex[i], ex[i + 1], ev[j], ev[j + 1]};
      box->x_min = std::min(box->x_min, ex[i]);
      box->x_max = std::max(box->x_max, ex[i + 1]);
      box->v_min = std::min(box->v_min, ev[j]);
      box->v_max = std::max(box->v_max, ev[j + 1]);
    }
  }
  return box;
}

// Values of the Fig. 3.4 scalars that are present.
struct Thresholds {
  std::optional<double> eps2;               // filter/eps2
  std::optional<double> conservative_eps2;  // filter/conservative_eps2
};

report::RegionOverlay BoxOverlay(const Box& box) {
  report::RegionOverlay r;
  r.name = "safe box";
  r.x_min = box.x_min;
  r.x_max = box.x_max;
  r.y_min = box.v_min;
  r.y_max = box.v_max;
  r.stroke = kBoxColour;
  r.width = 1.6;
  r.dashed = true;
  return r;
}

// A vertical dashed line at the goal position, when a param names it.
std::optional<report::XyPath> GoalLine(std::optional<double> goal, double v_min, double v_max) {
  if (!goal.has_value()) return std::nullopt;
  report::XyPath p;
  p.name = absl::StrCat("goal x = ", FormatValue(*goal), " m");
  p.points = {{*goal, v_min}, {*goal, v_max}};
  p.colour = kGoalColour;
  p.width = 2.0;
  p.dashed = true;
  return p;
}

std::vector<ContourSpec> ValueContours(const ValueGrid& g, const Thresholds& t) {
  std::vector<ContourSpec> out;
  if (g.analytic_safe.has_value()) {
    ContourSpec c;
    c.level = 0.5;
    c.label = "analytic safe set";
    c.colour = kAnalyticColour;
    c.width = 2.4;
    c.field = *g.analytic_safe;
    out.push_back(std::move(c));
  }
  ContourSpec zero;
  zero.level = 0.0;
  zero.label = "learned, eps2 = 0";
  zero.colour = kEps0Colour;
  out.push_back(zero);
  if (t.eps2.has_value()) {
    ContourSpec c;
    c.level = *t.eps2;
    c.label = absl::StrCat("chosen eps2 = ", FormatValue(*t.eps2));
    c.colour = kEps2Colour;
    out.push_back(c);
  }
  if (t.conservative_eps2.has_value()) {
    ContourSpec c;
    c.level = *t.conservative_eps2;
    c.label = absl::StrCat("conservative eps2 = ", FormatValue(*t.conservative_eps2));
    c.colour = kConservativeColour;
    c.dashed = true;
    out.push_back(c);
  }
  return out;
}

HeatMap MapFrame(std::string title, const Grid2D& grid) {
  HeatMap map;
  map.frame.title = std::move(title);
  map.frame.x_axis.label = "x [m]";
  map.frame.y_axis.label = "v [m/s]";
  map.frame.width = kMapWidth;
  map.frame.height = kMapHeight;
  map.frame.legend_width = kMapLegendWidth;
  map.grid = grid;
  return map;
}

// A V_safe heat map. Unsafe states can be far more negative than safe ones
// are positive (eq. 3.6 pushes them to the unsafe value), which would
// squeeze the safe region into one colour: the colour range is clamped
// below at -max(V_safe, thresholds). Returns the caption's remark on it.
std::string ValueMap(HeatMap& map, const Thresholds& t) {
  map.colour_label = "V_safe";
  double lo = 0.0, hi = 0.0;
  if (!report::FiniteRange(map.grid.values, &lo, &hi)) return "";
  double top = hi;
  if (t.eps2) top = std::max(top, *t.eps2);
  if (t.conservative_eps2) top = std::max(top, *t.conservative_eps2);
  if (!(top > 0) || lo >= -top) return "";
  map.colour_min = -top;
  map.colour_max = top;
  return absl::StrCat(" Colours are clamped to [", FormatValue(-top), ", ", FormatValue(top),
                      "]; V_safe reaches ", FormatValue(lo), ".");
}

// Agreement of the learned safe set {V_safe > threshold} with the analytic
// one over the safe box (the statistics of the recipe's SafeSetStats).
std::vector<std::string> SafeSetRow(const ValueGrid& g, bool whole_grid, double threshold,
                                    const std::string& label) {
  int64_t cells = 0, analytic = 0, learned = 0, inside = 0;
  for (size_t k = 0; k < g.v_safe.values.size(); ++k) {
    if (!whole_grid && !(g.in_safe_box->values[k] > 0.5)) continue;
    ++cells;
    const bool a = g.analytic_safe->values[k] > 0.5;
    const bool l = g.v_safe.values[k] > threshold;
    analytic += a;
    learned += l;
    inside += a && l;
  }
  const double share = learned > 0 ? static_cast<double>(inside) / learned : 1.0;
  const double coverage = analytic > 0 ? static_cast<double>(inside) / analytic : 0.0;
  return {label, FormatValue(threshold), absl::StrCat(learned, " / ", cells),
          absl::StrCat(FormatValue(100.0 * share), "%"),
          absl::StrCat(FormatValue(100.0 * coverage), "%")};
}

// ---------------------------------------------------------------------------
// The report.

class RunReport {
 public:
  RunReport(services::MetricsReader& store, const store::RunRecord& run,
            const RunReportOptions& options)
      : store_(store), run_(run), options_(options), builder_(Title(run)) {}

  absl::StatusOr<ReportBuilder> Build() && {
    COSAFE_ASSIGN_OR_RETURN(std::vector<MetricSeries> all, store_.QueryRunMetrics(run_.run_id));
    for (MetricSeries& m : all) metrics_.emplace(m.key, std::move(m));
    COSAFE_ASSIGN_OR_RETURN(params_, store_.GetParams(run_.run_id));
    COSAFE_ASSIGN_OR_RETURN(std::vector<store::ArtifactInfo> artifacts,
                            store_.ListArtifacts(run_.run_id));
    for (const store::ArtifactInfo& a : artifacts) artifacts_.emplace(a.name, a);
    COSAFE_ASSIGN_OR_RETURN(trajectories_, store_.GetTrajectories(run_.run_id));

    builder_.SetSubtitle(absl::StrCat("experiment ", run_.experiment_name, " \xC2\xB7 run ",
                                      run_.run_id, " \xC2\xB7 ",
                                      store::RunStatusName(run_.status)));
    builder_.SetFooter(absl::StrCat("Generated by cosafe report from ", store_.source(), "."));
    COSAFE_RETURN_IF_ERROR(AddRun());
    AddSummary();
    COSAFE_RETURN_IF_ERROR(AddEvaluation());
    COSAFE_RETURN_IF_ERROR(AddCoSafe());
    COSAFE_RETURN_IF_ERROR(AddTraining());
    COSAFE_RETURN_IF_ERROR(AddAgent("task/", "Task agent"));
    COSAFE_RETURN_IF_ERROR(AddAgent("safety/", "Safety agent"));
    COSAFE_RETURN_IF_ERROR(AddEpisodes());
    COSAFE_RETURN_IF_ERROR(AddValueFunction());
    COSAFE_RETURN_IF_ERROR(AddTrajectories());
    COSAFE_RETURN_IF_ERROR(AddOtherMetrics());
    AddArtifacts();
    return std::move(builder_);
  }

 private:
  static std::string Title(const store::RunRecord& run) {
    return absl::StrCat("Run ", run.name.empty() ? run.run_id : run.name);
  }

  const MetricSeries* Metric(const std::string& key) {
    auto it = metrics_.find(key);
    if (it == metrics_.end() || it->second.size() == 0) return nullptr;
    used_.insert(key);
    return &it->second;
  }
  std::optional<double> Latest(const std::string& key) {
    const MetricSeries* m = Metric(key);
    if (m == nullptr || !std::isfinite(m->values.back())) return std::nullopt;
    return m->values.back();
  }
  std::vector<std::string> KeysWithPrefix(absl::string_view prefix) const {
    std::vector<std::string> out;
    for (const auto& [key, series] : metrics_) {
      if (absl::StartsWith(key, prefix) && series.size() > 0) out.push_back(key);
    }
    return out;
  }
  // A param ending in `suffix` that parses as a finite number.
  std::optional<double> NumericParam(absl::string_view suffix) const {
    for (const auto& [key, value] : params_) {
      double v = 0.0;
      if (absl::EndsWith(key, suffix) && absl::SimpleAtod(value, &v) && std::isfinite(v)) return v;
    }
    return std::nullopt;
  }

  absl::Status AddFigure(const absl::StatusOr<std::string>& svg, const std::string& caption) {
    if (!svg.ok()) return core::Annotate(svg.status(), caption);
    builder_.AddFigure(*svg, caption);
    return absl::OkStatus();
  }

  // Artifact bytes, or nullopt (absent; or a note when unreadable).
  std::optional<std::string> ReadArtifact(const std::string& name) {
    if (artifacts_.count(name) == 0) return std::nullopt;
    absl::StatusOr<store::Artifact> a = store_.GetArtifact(run_.run_id, name);
    if (!a.ok()) {
      notes_.push_back(absl::StrCat(name, " could not be read: ", a.status().message()));
      return std::nullopt;
    }
    return std::move(a->bytes);
  }

  absl::Status AddRun() {
    builder_.BeginSection("Run");
    report::KeyValues meta = {{"run id", run_.run_id},
                              {"name", run_.name},
                              {"experiment", run_.experiment_name},
                              {"status", std::string(store::RunStatusName(run_.status))}};
    if (!run_.status_reason.empty()) meta.emplace_back("status reason", run_.status_reason);
    meta.emplace_back("started", FormatTimeMs(run_.start_time_ms));
    if (run_.end_time_ms.has_value()) {
      meta.emplace_back("ended", FormatTimeMs(*run_.end_time_ms));
      meta.emplace_back("duration", FormatDuration(*run_.end_time_ms - run_.start_time_ms));
    }
    meta.emplace_back("seed", absl::StrCat(run_.seed));
    builder_.AddKeyValues("Metadata", std::move(meta));
    COSAFE_ASSIGN_OR_RETURN(auto tags, store_.GetTags(run_.run_id));
    if (!tags.empty()) builder_.AddKeyValues("Tags", {tags.begin(), tags.end()});
    if (!params_.empty()) builder_.AddKeyValues("Parameters", {params_.begin(), params_.end()});
    if (!run_.spec.empty()) {
      builder_.AddPreformatted("Experiment spec",
                               IsPrintableText(run_.spec)
                                   ? run_.spec
                                   : absl::StrCat("(", run_.spec.size(), " bytes, binary)"));
    }
    return absl::OkStatus();
  }

  void AddSummary() {
    struct Scalar {
      const char* key;
      const char* meaning;
    };
    static constexpr Scalar kScalars[] = {
        {"filter/eps2", "eps2 used by pi_filter (eq. 3.5)"},
        {"filter/conservative_eps2", "the conservative contour of Fig. 3.4"},
        {"alg1/eps2", "Alg. 1's eps2 (largest over its trials)"},
        {"alg1/trials", "Alg. 1 trials (random restarts)"}};
    Table table;
    table.columns = {"quantity", "value", "meaning"};
    for (const Scalar& s : kScalars) {
      if (std::optional<double> v = Latest(s.key)) {
        table.rows.push_back({s.key, FormatValue(*v), s.meaning});
      }
    }
    if (table.rows.empty()) return;
    builder_.BeginSection("Safety filter summary");
    builder_.AddTable(std::move(table));
  }

  absl::Status AddEvaluation() {
    // eval/<policy>/<stat>; keys of another shape stay for "Other metrics".
    std::set<std::string> policies, stats;
    std::map<std::pair<std::string, std::string>, std::string> keys;
    for (const std::string& key : KeysWithPrefix("eval/")) {
      std::vector<std::string> parts = absl::StrSplit(key, '/');
      if (parts.size() != 3 || parts[1].empty() || parts[2].empty()) continue;
      policies.insert(parts[1]);
      stats.insert(parts[2]);
      keys[{parts[1], parts[2]}] = key;
    }
    if (keys.empty()) return absl::OkStatus();
    builder_.BeginSection("Evaluation");
    const std::vector<std::string> policy_list = Ordered(policies, kPolicyOrder);
    const std::vector<std::string> stat_list = Ordered(stats, kStatOrder);
    Table table;
    table.caption = "Policies evaluated on the same start states (latest evaluation)";
    table.columns = {"policy"};
    for (const std::string& s : stat_list) table.columns.push_back(s);
    table.columns.push_back("description");
    bool repeated = false;
    for (const std::string& p : policy_list) {
      std::vector<std::string> row = {p};
      for (const std::string& s : stat_list) {
        auto it = keys.find({p, s});
        const MetricSeries* m = it == keys.end() ? nullptr : Metric(it->second);
        row.push_back(m == nullptr ? "" : FormatValue(m->values.back()));
        repeated = repeated || (m != nullptr && m->size() > 1);
      }
      row.push_back(PolicyDescription(p));
      table.rows.push_back(std::move(row));
    }
    builder_.AddTable(std::move(table));
    if (!repeated) return absl::OkStatus();
    // Evaluated more than once: the safety rate and return over training.
    for (const char* stat : {"safety_rate", "mean_return"}) {
      LineChart chart = Chart(absl::StrCat("eval/*/", stat, " over training"),
                              "environment steps", stat, kWideWidth, kWideHeight);
      for (const std::string& p : policy_list) {
        auto it = keys.find({p, stat});
        if (it == keys.end()) continue;
        chart.series.push_back(SeriesOf(*Metric(it->second), p, options_.max_line_points));
      }
      if (chart.series.empty()) continue;
      COSAFE_RETURN_IF_ERROR(AddFigure(report::RenderLineChart(chart),
                                       absl::StrCat("Evaluation ", stat, " per policy.")));
    }
    return absl::OkStatus();
  }

  // ---------------------------------------------------------------------------
  // Co-safe evaluation (thesis §2.5; services/learner/co_safe_run.h's keys).

  static std::string MeanStdCell(double mean, double std, int digits) {
    if (!std::isfinite(mean)) return "";
    char buf[96];
    if (std::isfinite(std)) {
      std::snprintf(buf, sizeof buf, "%.*f \xC2\xB1 %.*f", digits, mean, digits, std);
    } else {
      std::snprintf(buf, sizeof buf, "%.*f", digits, mean);
    }
    return buf;
  }
  static std::string Fixed(double v, int digits) {
    if (!std::isfinite(v)) return "";
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.*f", digits, v);
    return buf;
  }

  // A stored SVG artifact embedded (vetted), or a note; false when absent.
  bool EmbedSvgArtifact(const std::string& name, const std::string& caption) {
    std::optional<std::string> bytes = ReadArtifact(name);
    if (!bytes.has_value()) return false;
    absl::StatusOr<std::string> svg = report::InlinableSvg(*bytes, name);
    if (!svg.ok()) {
      builder_.AddNote(absl::StrCat("Artifact ", name, " not shown: ", svg.status().message()));
      return true;
    }
    builder_.AddFigure(*svg, absl::StrCat(caption, " (artifact ", name, ")."));
    return true;
  }

  absl::Status AddCoSafe() {
    std::map<std::string, double> latest;
    for (const auto& [key, series] : metrics_) {
      if (series.size() > 0) latest[key] = series.values.back();
    }
    bool has_paths = false;
    for (const store::Trajectory& t : trajectories_) {
      has_paths = has_paths || absl::StartsWith(t.name, "co_safe/");
    }
    if (latest.count("cosafe/co_safe/total_dtw_mean") == 0 && !has_paths) {
      return absl::OkStatus();
    }
    for (const auto& [key, value] : latest) {
      for (const char* prefix : kCoSafePrefixes) {
        if (absl::StartsWith(key, prefix)) used_.insert(key);
      }
    }
    const CoSafeRunResult r = CoSafeResultFromMetrics(latest);
    builder_.BeginSection(
        "Co-safe evaluation (thesis \xC2\xA7"
        "2.5)");
    builder_.AddParagraph(
        "The baseline ego (trained for goal reaching only) and the co-safe ego (with its "
        "neighbours' CBF information), both filtered by the ego's own CBF-QP, on the same random "
        "trials; DTW of each agent's path against its path alone, time of completion (ToC), "
        "totals summed over agents.");
    if (r.baseline.present || r.co_safe.present) {
      Table totals;
      totals.caption = "Totals over agents, mean \xC2\xB1 std over the trials";
      totals.columns = {"ego",
                        "total DTW [m]",
                        "total ToC [s]",
                        "success rate",
                        "collision events",
                        "min separation [m]",
                        "min margin, larger D_s [m]",
                        "min margin, smaller D_s [m]",
                        "trials"};
      for (const auto& [label, v] :
           {std::pair<const char*, const CoSafeVariantResult*>{"baseline", &r.baseline},
            {"co-safe", &r.co_safe}}) {
        if (!v->present) continue;
        totals.rows.push_back({label, MeanStdCell(v->total_dtw_mean, v->total_dtw_std, 2),
                               MeanStdCell(v->total_toc_s_mean, v->total_toc_s_std, 2),
                               Fixed(v->success_rate, 3), Fixed(v->collision_events, 0),
                               Fixed(v->min_separation, 3), Fixed(v->min_margin, 3),
                               Fixed(v->min_margin_both, 3), Fixed(v->trials, 0)});
      }
      if (r.baseline.present && r.co_safe.present) {
        totals.rows.push_back({"change (measured)", ChangeText(r.dtw_reduction_percent),
                               ChangeText(r.toc_reduction_percent)});
        if (std::optional<CoSafeThesisReduction> t = ThesisReduction(r.num_agents)) {
          totals.rows.push_back(
              {absl::StrCat("thesis (", r.num_agents, " agents, ", t->figure, ")"),
               ChangeText(t->dtw_percent), ChangeText(t->toc_percent)});
        } else {
          totals.rows.push_back({absl::StrCat("thesis (", r.num_agents, " agents)"),
                                 "beyond the thesis", "beyond the thesis"});
        }
      }
      builder_.AddTable(std::move(totals));

      const size_t n = std::max(r.baseline.agent_dtw.size(), r.co_safe.agent_dtw.size());
      if (n > 0) {
        auto at = [](const std::vector<double>& v, size_t i) {
          return i < v.size() ? v[i] : std::numeric_limits<double>::quiet_NaN();
        };
        auto change = [](double b, double c) {
          return ChangeText(std::isfinite(b) && b != 0 && std::isfinite(c) ? 100 * (b - c) / b
                                                                           : std::nan(""));
        };
        Table agents;
        agents.caption = "Per agent, means over the trials (agent 0 is the ego)";
        agents.columns = {"agent",      "DTW baseline [m]", "DTW co-safe [m]",
                          "DTW change", "ToC baseline [s]", "ToC co-safe [s]",
                          "ToC change"};
        for (size_t i = 0; i < n; ++i) {
          const double bd = at(r.baseline.agent_dtw, i), cd = at(r.co_safe.agent_dtw, i);
          const double bt = at(r.baseline.agent_toc_s, i), ct = at(r.co_safe.agent_toc_s, i);
          agents.rows.push_back({i == 0 ? "0 (ego)" : absl::StrCat(i), Fixed(bd, 2), Fixed(cd, 2),
                                 change(bd, cd), Fixed(bt, 2), Fixed(ct, 2), change(bt, ct)});
        }
        builder_.AddTable(std::move(agents));
      }
    }
    AddCoSafeStages(latest, r);

    // Trial 0's fields, rebuilt from the trajectories (else the artifacts).
    const double field = CoSafeFieldSize(params_);
    const double dt = CoSafeDt(params_);
    std::vector<std::string> fields;
    std::optional<report::CoSafeTrajectoryFigure> co_safe_field;
    for (const char* v : {"baseline", "co_safe"}) {
      absl::StatusOr<std::optional<report::CoSafeTrajectoryFigure>> f =
          CoSafeTrialFigure(trajectories_, v, 0, field, dt);
      if (!f.ok()) {
        builder_.AddNote(absl::StrCat("Trial 0 (", v, ") not drawn: ", f.status().message()));
        continue;
      }
      if (!f->has_value()) continue;
      (*f)->title =
          std::string(v) == "baseline" ? "(a) Baseline ego, trial 0" : "(b) Co-safe ego, trial 0";
      COSAFE_ASSIGN_OR_RETURN(std::string svg, report::RenderCoSafeTrajectories(**f));
      fields.push_back(std::move(svg));
      if (std::string(v) == "co_safe") co_safe_field = **f;
    }
    if (!fields.empty()) {
      cosafe_shown_ = true;
      builder_.AddFigureGroup(
          std::move(fields),
          "Trial 0 rebuilt from the stored trajectories (co_safe/scenario, co_safe/<v>/joint, "
          "co_safe/<v>/solo/<i>): each agent's path with the others present (the ego blue), "
          "dashed green its path alone, hollow circles the starts, crosses the goals, circles of "
          "radius D_s at a few instants (thesis Figs. 2.6, 2.7, 2.9).");
    } else {
      EmbedSvgArtifact("fig_trajectories_baseline.svg", "Baseline ego, trial 0");
      EmbedSvgArtifact("fig_trajectories_co_safe.svg", "Co-safe ego, trial 0");
    }

    // Per-agent bars (Figs. 2.8, 2.10).
    if (r.baseline.present && r.co_safe.present) {
      std::vector<std::string> bars;
      const size_t n = std::min(r.baseline.agent_dtw.size(), r.co_safe.agent_dtw.size());
      bool finite = n > 0;
      for (size_t i = 0; i < n; ++i) {
        finite = finite && std::isfinite(r.baseline.agent_dtw[i]) &&
                 std::isfinite(r.co_safe.agent_dtw[i]) &&
                 std::isfinite(r.baseline.agent_toc_s[i]) &&
                 std::isfinite(r.co_safe.agent_toc_s[i]);
      }
      if (finite) {
        auto cut = [n](std::vector<double> v) {
          v.resize(n);
          return v;
        };
        COSAFE_ASSIGN_OR_RETURN(
            std::string dtw,
            report::RenderCoSafeBars(CoSafeBars(
                "dtw", "(a) DTW per agent", cut(r.baseline.agent_dtw), cut(r.co_safe.agent_dtw))));
        COSAFE_ASSIGN_OR_RETURN(std::string toc,
                                report::RenderCoSafeBars(CoSafeBars(
                                    "toc", "(b) Time of completion per agent",
                                    cut(r.baseline.agent_toc_s), cut(r.co_safe.agent_toc_s))));
        bars = {std::move(dtw), std::move(toc)};
        builder_.AddFigureGroup(std::move(bars),
                                "Mean (a) DTW and (b) time of completion per agent and in total "
                                "over the trials, baseline against co-safe, with the change "
                                "above each group (thesis Figs. 2.8, 2.10).");
      }
    }

    // The animation of trial 0 (co-safe ego).
    if (co_safe_field.has_value()) {
      co_safe_field->title = "Co-safe ego, trial 0 (animated)";
      COSAFE_ASSIGN_OR_RETURN(std::string svg,
                              report::RenderCoSafeAnimation(*co_safe_field, dt, 2));
      builder_.AddFigure(std::move(svg),
                         "Animation of trial 0 with the co-safe ego, rebuilt from the stored "
                         "trajectories: every agent and its D_s circle move along its joint path "
                         "in real time, looping.");
    } else {
      EmbedSvgArtifact(kCoSafeAnimationArtifact, "Animation of trial 0 with the co-safe ego");
    }
    return absl::OkStatus();
  }

  // The curriculum's stages (stage/<k>/...) and the timings.
  void AddCoSafeStages(const std::map<std::string, double>& latest, const CoSafeRunResult& r) {
    Table stages;
    stages.caption = "Training curriculum: per stage (train/<stage>/* curves under Training)";
    stages.columns = {"stage",
                      "name",
                      "steps",
                      "seconds",
                      "final mean return",
                      "final success rate",
                      "final unsafe rate"};
    for (int k = 0;; ++k) {
      const std::string p = absl::StrCat("stage/", k, "/");
      auto get = [&](const char* stat) {
        auto it = latest.find(p + stat);
        return it == latest.end() ? std::numeric_limits<double>::quiet_NaN() : it->second;
      };
      const bool any = latest.count(p + "steps") || latest.count(p + "final_mean_return") ||
                       latest.count(p + "seconds");
      if (!any) break;
      std::string name;
      for (const std::string& key : {absl::StrCat("budget.stages[", k, "].name"),
                                     absl::StrCat("budget.stages.", k, ".name")}) {
        auto it = params_.find(key);
        if (it != params_.end()) name = it->second;
      }
      stages.rows.push_back({absl::StrCat(k), name, Fixed(get("steps"), 0),
                             Fixed(get("seconds"), 1), Fixed(get("final_mean_return"), 3),
                             Fixed(get("final_success_rate"), 3),
                             Fixed(get("final_unsafe_rate"), 3)});
    }
    if (!stages.rows.empty()) builder_.AddTable(std::move(stages));
    report::KeyValues timings;
    if (std::isfinite(r.train_seconds)) {
      timings.emplace_back(
          "training (time/train_seconds)",
          FormatDuration(static_cast<int64_t>(std::llround(1000 * r.train_seconds))));
    }
    if (std::isfinite(r.eval_seconds)) {
      timings.emplace_back(
          "evaluation (time/eval_seconds)",
          FormatDuration(static_cast<int64_t>(std::llround(1000 * r.eval_seconds))));
    }
    if (r.num_agents > 0) timings.emplace_back("agents", absl::StrCat(r.num_agents));
    if (!timings.empty()) builder_.AddKeyValues("Co-safe run", std::move(timings));
  }

  absl::Status AddTraining() {
    const std::vector<std::string> keys = KeysWithPrefix("train/");
    if (keys.empty()) return absl::OkStatus();
    builder_.BeginSection("Training");
    std::vector<std::string> ordered;
    for (const char* first : {"train/mean_return", "train/safety_rate"}) {
      if (std::find(keys.begin(), keys.end(), first) != keys.end()) ordered.emplace_back(first);
    }
    for (const std::string& k : keys) {
      if (std::find(ordered.begin(), ordered.end(), k) == ordered.end()) ordered.push_back(k);
    }
    std::vector<std::string> small;
    for (const std::string& key : ordered) {
      const MetricSeries* m = Metric(key);
      const bool headline = key == "train/mean_return" || key == "train/safety_rate";
      LineChart chart = Chart(key, "environment steps", Suffix(key, "train/"),
                              headline ? kWideWidth : kSmallWidth,
                              headline ? kWideHeight : kSmallHeight);
      chart.series.push_back(SeriesOf(*m, "", options_.max_line_points));
      if (key == "train/safety_rate") {
        chart.frame.y_axis.min = 0.0;
        chart.frame.y_axis.max = 1.0;
      }
      COSAFE_ASSIGN_OR_RETURN(std::string svg, report::RenderLineChart(chart));
      if (headline) {
        builder_.AddFigure(svg, absl::StrCat(key, " over environment steps."));
      } else {
        small.push_back(std::move(svg));
      }
    }
    if (!small.empty()) {
      builder_.AddFigureGroup(std::move(small), "Other training metrics over environment steps.");
    }
    return absl::OkStatus();
  }

  absl::Status AddAgent(absl::string_view prefix, const std::string& heading) {
    const std::vector<std::string> keys = KeysWithPrefix(prefix);
    if (keys.empty()) return absl::OkStatus();
    builder_.BeginSection(heading);
    std::vector<std::string> svgs;
    for (const std::string& key : keys) {
      LineChart chart = Chart(key, "step", Suffix(key, prefix), kSmallWidth, kSmallHeight);
      chart.series.push_back(SeriesOf(*Metric(key), "", options_.max_line_points));
      COSAFE_ASSIGN_OR_RETURN(std::string svg, report::RenderLineChart(chart));
      svgs.push_back(std::move(svg));
    }
    builder_.AddFigureGroup(std::move(svgs),
                            absl::StrCat(heading, " update metrics (", prefix, "*) per step."));
    return absl::OkStatus();
  }

  absl::Status AddEpisodes() {
    COSAFE_ASSIGN_OR_RETURN(std::vector<store::EpisodeRecord> episodes,
                            store_.GetEpisodes(run_.run_id, store::EpisodePhase::kTrain));
    if (episodes.empty()) return absl::OkStatus();
    builder_.BeginSection("Training episodes");
    const size_t window = static_cast<size_t>(options_.violation_window);
    const size_t n = episodes.size();
    std::vector<double> mean(n), rate(n);
    double sum = 0.0;
    int64_t violations = 0;
    for (size_t i = 0; i < n; ++i) {
      sum += episodes[i].episode_return;
      violations += episodes[i].violated;
      if (i >= window) {
        sum -= episodes[i - window].episode_return;
        violations -= episodes[i - window].violated;
      }
      const double count = static_cast<double>(std::min(i + 1, window));
      mean[i] = sum / count;
      rate[i] = static_cast<double>(violations) / count;
    }
    LineSeries raw, smooth, violation;
    raw.name = "episode return";
    raw.colour = "#9ecae1";
    raw.width = 1.0;
    smooth.name = absl::StrCat("mean of last ", window);
    smooth.colour = "#08519c";
    smooth.width = 2.2;
    violation.name = absl::StrCat("violations, last ", window);
    violation.colour = "#d62728";
    for (size_t i : Thin(n, options_.max_line_points)) {
      const double x = static_cast<double>(episodes[i].episode);
      raw.x.push_back(x);
      raw.y.push_back(episodes[i].episode_return);
      smooth.x.push_back(x);
      smooth.y.push_back(mean[i]);
      violation.x.push_back(x);
      violation.y.push_back(rate[i]);
    }
    LineChart returns = Chart("Return per training episode", "episode", "return", kWideWidth,
                              kWideHeight);
    returns.series = {raw, smooth};
    COSAFE_RETURN_IF_ERROR(AddFigure(
        report::RenderLineChart(returns),
        absl::StrCat("Task return of each of the ", n, " training episodes and its running mean.")));
    LineChart rate_chart = Chart("Safety violations during training", "episode",
                                 "violation rate", kWideWidth, kWideHeight);
    rate_chart.frame.y_axis.min = 0.0;
    rate_chart.frame.y_axis.max = 1.0;
    rate_chart.series = {violation};
    int64_t total = 0;
    for (const store::EpisodeRecord& e : episodes) total += e.violated;
    return AddFigure(report::RenderLineChart(rate_chart),
                     absl::StrCat("Share of violating episodes over a sliding window of ", window,
                                  " episodes (", total, " of ", n, " episodes violated)."));
  }

  absl::Status AddValueFunction() {
    std::optional<ValueGrid> full, box_grid;
    std::string box_name;
    std::vector<std::string> errors;
    if (std::optional<std::string> bytes = ReadArtifact(kValueGridArtifact)) {
      absl::StatusOr<ValueGrid> g = ParseValueGrid(*bytes, kValueGridArtifact);
      if (g.ok()) {
        full = std::move(*g);
      } else {
        errors.emplace_back(g.status().message());
      }
    }
    for (const char* name : kBoxGridArtifacts) {
      if (box_grid.has_value()) break;
      if (std::optional<std::string> bytes = ReadArtifact(name)) {
        absl::StatusOr<ValueGrid> g = ParseValueGrid(*bytes, name);
        if (g.ok()) {
          box_grid = std::move(*g);
          box_name = name;
        } else {
          errors.emplace_back(g.status().message());
        }
      }
    }
    std::optional<std::string> alg1_bytes = ReadArtifact(kAlg1Artifact);
    if (!full && !box_grid && !alg1_bytes && errors.empty() && notes_.empty()) {
      return absl::OkStatus();
    }
    builder_.BeginSection("Safety value function (thesis Fig. 3.4)");
    for (const std::string& note : notes_) builder_.AddNote(note);
    notes_.clear();
    for (const std::string& e : errors) builder_.AddNote(e);

    Thresholds t;
    t.eps2 = Latest("filter/eps2");
    t.conservative_eps2 = Latest("filter/conservative_eps2");
    const std::optional<Box> box = SafeBox(full ? &*full : nullptr, box_grid ? &*box_grid : nullptr);
    const std::optional<double> goal = NumericParam("goal_position");
    if (full.has_value()) {
      box_known_ = box;
      analytic_grid_ = full->analytic_safe;
      COSAFE_RETURN_IF_ERROR(AddValueMaps(*full, t, box, goal, kValueGridArtifact));
    }
    if (box_grid.has_value()) {
      HeatMap map = MapFrame("V_safe over the safe box", box_grid->v_safe);
      const std::string clamp_note = ValueMap(map, t);
      map.contours = ValueContours(*box_grid, t);
      if (std::optional<report::XyPath> g = GoalLine(goal, box_grid->v_safe.ys.front(),
                                                     box_grid->v_safe.ys.back())) {
        map.overlays.paths.push_back(*g);
      }
      COSAFE_RETURN_IF_ERROR(AddFigure(
          report::RenderHeatMap(map),
          absl::StrCat("The safety value V_safe on the finer grid over the safe box (", box_name,
                       ", ", box_grid->v_safe.nx(), " x ", box_grid->v_safe.ny(),
                       " cells) with the same contours.", clamp_note)));
      if (!analytic_grid_) analytic_grid_ = box_grid->analytic_safe;
    }
    AddSafeSetTable(full ? &*full : nullptr, box_grid ? &*box_grid : nullptr, t);
    if (alg1_bytes.has_value()) {
      const ValueGrid* background = box_grid ? &*box_grid : (full ? &*full : nullptr);
      COSAFE_RETURN_IF_ERROR(AddAlg1(*alg1_bytes, background, t));
    }
    return absl::OkStatus();
  }

  absl::Status AddValueMaps(const ValueGrid& g, const Thresholds& t, const std::optional<Box>& box,
                            const std::optional<double>& goal, const std::string& name) {
    HeatMap value = MapFrame("(a) Safety value V_safe(x, v)", g.v_safe);
    const std::string clamp_note = ValueMap(value, t);
    value.contours = ValueContours(g, t);
    if (box.has_value()) value.overlays.regions.push_back(BoxOverlay(*box));
    if (std::optional<report::XyPath> p = GoalLine(goal, g.v_safe.ys.front(), g.v_safe.ys.back())) {
      value.overlays.paths.push_back(*p);
    }
    std::string caption = absl::StrCat(
        "The learned safety value V_safe over (x, v) at t = 0 (", name, ", ", g.v_safe.nx(),
        " x ", g.v_safe.ny(), " cells). Black: the analytic safe set; red: the learned safe set "
        "V_safe = 0");
    if (t.eps2) absl::StrAppend(&caption, "; green: the chosen threshold eps2 = ", FormatValue(*t.eps2));
    if (t.conservative_eps2) {
      absl::StrAppend(&caption, "; blue, dashed: the conservative eps2 = ",
                      FormatValue(*t.conservative_eps2));
    }
    absl::StrAppend(&caption, box ? "; magenta, dashed: the safe box." : ".", clamp_note);
    COSAFE_RETURN_IF_ERROR(AddFigure(report::RenderHeatMap(value), caption));
    if (!g.pi_safe.has_value()) return absl::OkStatus();
    HeatMap action = MapFrame("(b) Safety policy action pi_safe(x, v)", *g.pi_safe);
    action.colour_map = report::ColourMapKind::kDiverging;
    action.colour_label = "pi_safe [m/s\xC2\xB2]";
    if (g.analytic_safe.has_value()) {
      ContourSpec c;
      c.level = 0.5;
      c.label = "analytic safe set";
      c.colour = kAnalyticColour;
      c.width = 2.4;
      c.field = *g.analytic_safe;
      action.contours.push_back(std::move(c));
    }
    if (box.has_value()) action.overlays.regions.push_back(BoxOverlay(*box));
    return AddFigure(report::RenderHeatMap(action),
                     "The safety policy's acceleration pi_safe over (x, v): red pushes left "
                     "(negative), blue pushes right, with the analytic safe set (black).");
  }

  void AddSafeSetTable(const ValueGrid* full, const ValueGrid* box_grid, const Thresholds& t) {
    const ValueGrid* g = nullptr;
    bool whole = false;
    if (box_grid != nullptr && box_grid->analytic_safe.has_value()) {
      g = box_grid;
      whole = true;
    } else if (full != nullptr && full->analytic_safe.has_value() && full->in_safe_box.has_value()) {
      g = full;
    }
    if (g == nullptr) return;
    Table table;
    table.caption = "Learned safe sets {V_safe > eps2} against the analytic safe set, over the "
                    "safe box";
    table.columns = {"contour", "eps2", "learned cells", "inside analytic", "analytic covered"};
    table.rows.push_back(SafeSetRow(*g, whole, 0.0, "learned, eps2 = 0"));
    if (t.eps2) table.rows.push_back(SafeSetRow(*g, whole, *t.eps2, "chosen"));
    if (t.conservative_eps2) {
      table.rows.push_back(SafeSetRow(*g, whole, *t.conservative_eps2, "conservative"));
    }
    builder_.AddTable(std::move(table));
  }

  absl::Status AddAlg1(const std::string& bytes, const ValueGrid* background,
                       const Thresholds& t) {
    absl::StatusOr<report::NumericCsv> csv = report::ParseNumericCsv(bytes, kAlg1Artifact);
    absl::StatusOr<std::vector<const std::vector<double>*>> cols =
        csv.ok() ? report::RequireColumns(*csv, {"start_x", "start_v", "final_x", "final_v", "eps2"},
                                          kAlg1Artifact)
                 : csv.status();
    if (!cols.ok()) {
      builder_.AddNote(std::string(cols.status().message()));
      return absl::OkStatus();
    }
    const std::vector<double>& sx = *(*cols)[0];
    const std::vector<double>& sv = *(*cols)[1];
    const std::vector<double>& fx = *(*cols)[2];
    const std::vector<double>& fv = *(*cols)[3];
    const std::vector<double>& eps2 = *(*cols)[4];
    const int converged_col = csv->Find("converged");
    size_t best = 0;
    for (size_t k = 0; k < eps2.size(); ++k) {
      if (std::isfinite(eps2[k]) && (!std::isfinite(eps2[best]) || eps2[k] > eps2[best])) best = k;
    }
    report::Overlays overlays;
    for (size_t k = 0; k < sx.size(); ++k) {
      report::XyPath p;
      p.points = {{sx[k], sv[k]}, {fx[k], fv[k]}};
      p.colour = "#222222";
      p.width = 1.2;
      p.opacity = 0.85;
      overlays.paths.push_back(p);
      report::XyMarker start;
      start.name = "trial start";
      start.at = {sx[k], sv[k]};
      start.colour = "#222222";
      start.filled = false;
      start.size = 3.5;
      overlays.markers.push_back(start);
      const bool converged =
          converged_col < 0 || csv->columns[static_cast<size_t>(converged_col)][k] > 0.5;
      report::XyMarker end;
      end.name = converged ? "end (converged)" : "end (not converged)";
      end.at = {fx[k], fv[k]};
      end.shape = converged ? report::MarkerShape::kCircle : report::MarkerShape::kTriangle;
      end.colour = converged ? "#ff7f0e" : "#e377c2";
      overlays.markers.push_back(end);
    }
    if (!sx.empty()) {
      report::XyMarker chosen;
      chosen.name = absl::StrCat("largest eps2 (trial ", best, ")");
      chosen.at = {fx[best], fv[best]};
      chosen.shape = report::MarkerShape::kDiamond;
      chosen.colour = kEps2Colour;
      chosen.size = 6.0;
      overlays.markers.push_back(chosen);
    }
    if (background != nullptr) {
      HeatMap map = MapFrame("Alg. 1: gradient-guided search for eps2", background->v_safe);
      const std::string clamp_note = ValueMap(map, t);
      std::vector<ContourSpec> contours = ValueContours(*background, t);
      // The analytic boundary and the chosen contour only.
      contours.erase(std::remove_if(contours.begin(), contours.end(),
                                    [](const ContourSpec& c) {
                                      return c.colour != kAnalyticColour && c.colour != kEps2Colour;
                                    }),
                     contours.end());
      map.contours = std::move(contours);
      map.overlays = std::move(overlays);
      COSAFE_RETURN_IF_ERROR(AddFigure(
          report::RenderHeatMap(map),
          absl::StrCat("Alg. 1's ", sx.size(), " trials: each line runs from a random start state "
                       "(hollow circle) to where the search ended; the largest eps2 over the "
                       "trials is Alg. 1's result.", clamp_note)));
    } else {
      report::XyPlot plot;
      plot.frame.title = "Alg. 1: gradient-guided search for eps2";
      plot.frame.x_axis.label = "x [m]";
      plot.frame.y_axis.label = "v [m/s]";
      plot.frame.width = kMapWidth;
      plot.frame.height = kMapHeight;
      plot.frame.legend_width = kMapLegendWidth;
      plot.overlays = std::move(overlays);
      COSAFE_RETURN_IF_ERROR(AddFigure(report::RenderXyPlot(plot),
                                       absl::StrCat("Alg. 1's ", sx.size(), " trials.")));
    }
    Table table;
    table.caption = absl::StrCat("Alg. 1 trials (", kAlg1Artifact, ")");
    table.columns = csv->header;
    for (size_t k = 0; k < csv->rows(); ++k) {
      std::vector<std::string> row;
      for (const std::vector<double>& col : csv->columns) row.push_back(FormatValue(col[k]));
      table.rows.push_back(std::move(row));
    }
    builder_.AddTable(std::move(table));
    return absl::OkStatus();
  }

  absl::Status AddTrajectories() {
    const std::vector<store::Trajectory>& all = trajectories_;
    // Grouped by the name up to its last '/', ordered by the numeric leaf
    // ("eval/filtered/2" before ".../10"), then the episode.
    struct Entry {
      const store::Trajectory* trajectory;
      std::string leaf;
      double number;  // the leaf as a number, +inf if it is not one
    };
    std::map<std::string, std::vector<Entry>> all_groups;
    for (const store::Trajectory& tr : all) {
      if (tr.frame_dim < 2 || tr.frame_count() == 0) continue;
      // Drawn as fields by the co-safe section.
      if (cosafe_shown_ && absl::StartsWith(tr.name, "co_safe/")) continue;
      const size_t slash = tr.name.rfind('/');
      Entry e{&tr, slash == std::string::npos ? tr.name : tr.name.substr(slash + 1),
              std::numeric_limits<double>::infinity()};
      if (!absl::SimpleAtod(e.leaf, &e.number) || !std::isfinite(e.number)) {
        e.number = std::numeric_limits<double>::infinity();
      }
      all_groups[slash == std::string::npos ? tr.name : tr.name.substr(0, slash)].push_back(e);
    }
    std::map<std::string, std::vector<Entry>> groups;
    std::map<std::string, size_t> skipped;
    for (auto& [prefix, entries] : all_groups) {
      std::stable_sort(entries.begin(), entries.end(), [](const Entry& a, const Entry& b) {
        if (a.number != b.number) return a.number < b.number;
        if (a.leaf != b.leaf) return a.leaf < b.leaf;
        return a.trajectory->episode < b.trajectory->episode;
      });
      const size_t keep = std::min(entries.size(), static_cast<size_t>(options_.max_trajectories));
      groups[prefix].assign(entries.begin(), entries.begin() + static_cast<std::ptrdiff_t>(keep));
      if (entries.size() > keep) skipped[prefix] = entries.size() - keep;
    }
    if (groups.empty()) return absl::OkStatus();
    builder_.BeginSection("Trajectories");
    const bool di = box_known_.has_value() || analytic_grid_.has_value();
    std::vector<report::XyPath> boundary;
    if (analytic_grid_.has_value()) {
      COSAFE_ASSIGN_OR_RETURN(std::vector<report::ContourLine> lines,
                              report::MarchingSquares(*analytic_grid_, 0.5));
      for (size_t k = 0; k < lines.size(); ++k) {
        report::XyPath p;
        p.name = k == 0 ? "analytic safe set" : "";
        p.points = lines[k].points;
        if (lines[k].closed && !p.points.empty()) p.points.push_back(p.points.front());
        p.colour = kAnalyticColour;
        p.width = 2.0;
        boundary.push_back(std::move(p));
      }
    }
    for (const auto& [prefix, group] : groups) {
      report::XyPlot plot;
      plot.frame.title = absl::StrCat("Trajectories ", prefix);
      plot.frame.x_axis.label = di ? "x [m]" : "state[0]";
      plot.frame.y_axis.label = di ? "v [m/s]" : "state[1]";
      plot.frame.width = kMapWidth;
      plot.frame.height = kMapHeight;
      plot.frame.legend_width = kMapLegendWidth;
      if (box_known_) plot.overlays.regions.push_back(BoxOverlay(*box_known_));
      plot.overlays.paths = boundary;
      for (size_t k = 0; k < group.size(); ++k) {
        const store::Trajectory& tr = *group[k].trajectory;
        report::XyPath p;
        p.name = tr.episode != 0 ? absl::StrCat(group[k].leaf, " (episode ", tr.episode, ")")
                                 : group[k].leaf;
        p.colour = report::PaletteColour(k);
        p.mark_ends = true;
        const size_t dim = static_cast<size_t>(tr.frame_dim);
        for (int64_t f = 0; f < tr.frame_count(); ++f) {
          const size_t base = static_cast<size_t>(f) * dim;
          p.points.push_back({tr.frames[base], tr.frames[base + 1]});
        }
        plot.overlays.paths.push_back(std::move(p));
      }
      std::string caption = absl::StrCat(group.size(), group.size() == 1 ? " trajectory" : " trajectories", " of ", prefix,
                                         " (first two state components");
      if (skipped.count(prefix) > 0) {
        absl::StrAppend(&caption, "; ", skipped[prefix], " more not shown");
      }
      absl::StrAppend(&caption, "). Hollow circle: start; square: end.");
      COSAFE_RETURN_IF_ERROR(AddFigure(report::RenderXyPlot(plot), caption));
    }
    return absl::OkStatus();
  }

  absl::Status AddOtherMetrics() {
    std::vector<std::string> curves;
    Table scalars;
    scalars.columns = {"metric", "latest value", "step", "points"};
    for (const auto& [key, series] : metrics_) {
      if (series.size() == 0 || used_.count(key) > 0) continue;
      if (series.size() == 1) {
        scalars.rows.push_back(
            {key, FormatValue(series.values.back()), absl::StrCat(series.steps.back()), "1"});
        continue;
      }
      LineChart chart = Chart(key, "step", key, kSmallWidth, kSmallHeight);
      chart.series.push_back(SeriesOf(series, "", options_.max_line_points));
      COSAFE_ASSIGN_OR_RETURN(std::string svg, report::RenderLineChart(chart));
      curves.push_back(std::move(svg));
      scalars.rows.push_back({key, FormatValue(series.values.back()),
                              absl::StrCat(series.steps.back()), absl::StrCat(series.size())});
    }
    if (scalars.rows.empty()) return absl::OkStatus();
    builder_.BeginSection("Other metrics");
    builder_.AddTable(std::move(scalars));
    if (!curves.empty()) builder_.AddFigureGroup(std::move(curves), "Other metrics per step.");
    return absl::OkStatus();
  }

  void AddArtifacts() {
    if (artifacts_.empty() && notes_.empty()) return;
    builder_.BeginSection("Artifacts");
    for (const std::string& note : notes_) builder_.AddNote(note);
    Table table;
    table.columns = {"name", "type", "bytes", "CRC-32", "stored"};
    for (const auto& [name, a] : artifacts_) {
      char crc[16];
      std::snprintf(crc, sizeof crc, "%08x", a.crc32);
      table.rows.push_back(
          {name, a.mime, absl::StrCat(a.size), crc, FormatTimeMs(a.created_ms)});
    }
    if (!table.rows.empty()) builder_.AddTable(std::move(table));
  }

  services::MetricsReader& store_;
  const store::RunRecord& run_;
  const RunReportOptions& options_;
  ReportBuilder builder_;
  std::map<std::string, MetricSeries> metrics_;
  std::set<std::string> used_;  // metric keys shown in a section
  std::map<std::string, std::string> params_;
  std::map<std::string, store::ArtifactInfo> artifacts_;
  std::vector<store::Trajectory> trajectories_;
  bool cosafe_shown_ = false;  // the co-safe section drew the co_safe/* trajectories
  std::vector<std::string> notes_;  // unreadable artifacts, shown once
  std::optional<Box> box_known_;          // from the value grids, for trajectories
  std::optional<Grid2D> analytic_grid_;   // analytic_safe indicator, for trajectories
};

absl::StatusOr<ReportBuilder> BuildReport(services::MetricsReader& store, const std::string& run_id,
                                          const RunReportOptions& options) {
  COSAFE_RETURN_IF_ERROR(ValidateRunReportOptions(options));
  COSAFE_ASSIGN_OR_RETURN(store::RunRecord run, store.GetRun(run_id));
  absl::StatusOr<ReportBuilder> built = RunReport(store, run, options).Build();
  if (!built.ok()) return core::Annotate(built.status(), absl::StrCat("report of run '", run_id, "'"));
  return built;
}

}  // namespace

absl::Status ValidateRunReportOptions(const RunReportOptions& options) {
  if (options.max_trajectories < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "RunReportOptions.max_trajectories must be >= 1, got ", options.max_trajectories));
  }
  if (options.violation_window < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "RunReportOptions.violation_window must be >= 1, got ", options.violation_window));
  }
  if (options.max_line_points < 10) {
    return absl::InvalidArgumentError(absl::StrCat(
        "RunReportOptions.max_line_points must be >= 10, got ", options.max_line_points));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::string> RenderRunReport(services::MetricsReader& reader,
                                            const std::string& run_id,
                                            const RunReportOptions& options) {
  COSAFE_ASSIGN_OR_RETURN(ReportBuilder report, BuildReport(reader, run_id, options));
  return report.Render();
}

absl::StatusOr<std::string> RenderRunReport(store::MetricsStore& store, const std::string& run_id,
                                            const RunReportOptions& options) {
  services::StoreMetricsReader reader(&store);
  return RenderRunReport(reader, run_id, options);
}

absl::StatusOr<std::string> WriteRunReport(services::MetricsReader& reader,
                                           const std::string& run_id, const std::string& out_dir,
                                           const RunReportOptions& options) {
  COSAFE_ASSIGN_OR_RETURN(ReportBuilder report, BuildReport(reader, run_id, options));
  return report.WriteTo(out_dir);
}

absl::StatusOr<std::string> WriteRunReport(store::MetricsStore& store, const std::string& run_id,
                                           const std::string& out_dir,
                                           const RunReportOptions& options) {
  services::StoreMetricsReader reader(&store);
  return WriteRunReport(reader, run_id, out_dir, options);
}

}  // namespace cosafe::cli
