#include "clients/cli/query_commands.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <map>
#include <optional>
#include <set>
#include <system_error>
#include <utility>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "clients/cli/table.h"
#include "libs/core/status.h"

namespace cosafe::cli {
namespace {

using services::MetricsReader;
using store::MetricsStore;
using store::RunRecord;

// Runs listed in an error about an ambiguous or unknown prefix.
constexpr size_t kMaxCandidates = 10;

int64_t NowOr(int64_t now_ms) {
  if (now_ms != 0) return now_ms;
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::string ShortId(absl::string_view run_id) {
  return std::string(run_id.substr(0, kShortRunId));
}

// Wall time of a run: to its end, or to now while it runs.
std::string RunDuration(const RunRecord& run, int64_t now_ms) {
  if (run.end_time_ms.has_value()) return FormatDurationMs(*run.end_time_ms - run.start_time_ms);
  if (run.status == store::RunStatus::kRunning) {
    return FormatDurationMs(now_ms - run.start_time_ms);
  }
  return "-";
}

std::string StatusText(const RunRecord& run) {
  std::string s(store::RunStatusName(run.status));
  if (!run.status_reason.empty()) absl::StrAppend(&s, " (", run.status_reason, ")");
  return s;
}

// "  <id>  <experiment>/<name>  <status>  started <time>" lines for errors.
std::string CandidateLines(const std::vector<RunRecord>& runs) {
  std::string out;
  const size_t shown = std::min(runs.size(), kMaxCandidates);
  for (size_t i = 0; i < shown; ++i) {
    const RunRecord& r = runs[i];
    absl::StrAppend(&out, "\n  ", r.run_id, "  ", r.experiment_name, "/", r.name, "  ",
                    store::RunStatusName(r.status), "  started ",
                    FormatLocalTime(r.start_time_ms));
  }
  if (runs.size() > shown) absl::StrAppend(&out, "\n  ... and ", runs.size() - shown, " more");
  return out;
}

// The latest value of `key`, or nullopt when the run has none.
absl::StatusOr<std::optional<double>> LatestValue(MetricsReader& store, absl::string_view run_id,
                                                  absl::string_view key) {
  auto point = store.LatestMetric(run_id, key);
  if (point.ok()) return std::optional<double>(point->value);
  if (absl::IsNotFound(point.status())) return std::optional<double>();
  return point.status();
}

// eval/* first, then the rest, each part sorted.
void SortEvalFirst(std::vector<std::string>* keys) {
  std::sort(keys->begin(), keys->end(), [](const std::string& a, const std::string& b) {
    const bool ea = absl::StartsWith(a, "eval/");
    const bool eb = absl::StartsWith(b, "eval/");
    if (ea != eb) return ea;
    return a < b;
  });
}

std::vector<std::string> Deduplicated(const std::vector<std::string>& keys) {
  std::vector<std::string> out;
  std::set<std::string> seen;
  for (const std::string& k : keys) {
    if (seen.insert(k).second) out.push_back(k);
  }
  return out;
}

void WriteSection(std::ostream& out, absl::string_view title, const Table& table,
                  absl::string_view empty_text) {
  out << "\n" << title << "\n";
  if (table.num_rows() == 0) {
    out << "  " << empty_text << "\n";
  } else {
    out << table.Render();
  }
}

void AppendCsvRows(const store::MetricSeries& series, std::ostream& out) {
  const std::string key = CsvField(series.key);
  for (size_t i = 0; i < series.size(); ++i) {
    out << key << ',' << series.steps[i] << ',' << series.timestamps_ms[i] << ','
        << FormatExactValue(series.values[i]) << '\n';
  }
}

}  // namespace

absl::StatusOr<std::unique_ptr<MetricsStore>> OpenStoreForQuery(const std::string& db_path) {
  if (db_path.empty()) return absl::InvalidArgumentError("--db: the database path is empty");
  std::error_code ec;
  const auto status = std::filesystem::status(db_path, ec);
  if (!std::filesystem::exists(status)) {
    return absl::NotFoundError(absl::StrCat(
        "metrics database '", db_path,
        "' does not exist (`cosafe run FILE.yaml` creates it; pass --db PATH for another one)"));
  }
  if (std::filesystem::is_directory(status)) {
    return absl::InvalidArgumentError(
        absl::StrCat("--db '", db_path, "' is a directory, not a metrics database file"));
  }
  store::StoreOptions options;
  options.read_only = true;
  return MetricsStore::Open(db_path, options);
}

absl::StatusOr<std::unique_ptr<MetricsReader>> OpenServerForQuery(const std::string& server,
                                                                  int64_t deadline_ms) {
  auto reader = services::GrpcMetricsReader::Create(server, deadline_ms);
  if (!reader.ok()) return core::Annotate(reader.status(), "--server");
  return std::unique_ptr<MetricsReader>(std::move(*reader));
}

absl::StatusOr<std::string> ResolveRunId(MetricsReader& store, absl::string_view id_or_prefix) {
  const std::string prefix = absl::AsciiStrToLower(absl::StripAsciiWhitespace(id_or_prefix));
  if (prefix.size() < kMinRunPrefix) {
    return absl::InvalidArgumentError(
        absl::StrCat("run id '", id_or_prefix, "' is too short: give the id or a prefix of at least ",
                     kMinRunPrefix, " characters (see `cosafe runs`)"));
  }
  if (auto exact = store.GetRun(prefix); exact.ok()) return exact->run_id;
  COSAFE_ASSIGN_OR_RETURN(std::vector<RunRecord> all, store.ListRuns({}));
  std::vector<RunRecord> matches;
  for (RunRecord& r : all) {
    if (absl::StartsWith(r.run_id, prefix)) matches.push_back(r);
  }
  if (matches.size() == 1) return matches.front().run_id;
  if (matches.size() > 1) {
    return absl::InvalidArgumentError(absl::StrCat("run id prefix '", prefix, "' is ambiguous: ",
                                                   matches.size(), " runs match; give more characters:",
                                                   CandidateLines(matches)));
  }
  if (all.empty()) {
    return absl::NotFoundError(absl::StrCat("no run '", prefix, "': the metrics database '",
                                            store.source(), "' has no runs"));
  }
  return absl::NotFoundError(absl::StrCat("no run id starts with '", prefix, "' in '",
                                          store.source(), "'; the newest runs are:",
                                          CandidateLines(all)));
}

absl::Status RunsCommand(MetricsReader& store, const RunsArgs& args, std::ostream& out) {
  store::RunFilter filter;
  if (args.limit < 0) {
    return absl::InvalidArgumentError(absl::StrCat("--limit must be >= 0, got ", args.limit));
  }
  filter.limit = args.limit;
  if (!args.status.empty()) {
    auto status = store::ParseRunStatus(absl::AsciiStrToUpper(args.status));
    if (!status.ok()) return core::Annotate(status.status(), "--status");
    filter.status = *status;
  }
  if (!args.experiment.empty()) {
    auto experiment = store.GetExperiment(args.experiment);
    if (absl::IsNotFound(experiment.status())) {
      COSAFE_ASSIGN_OR_RETURN(std::vector<store::ExperimentRecord> known, store.ListExperiments());
      std::vector<std::string> names;
      for (const auto& e : known) names.push_back(e.name);
      return absl::NotFoundError(absl::StrCat(
          "--experiment: no experiment '", args.experiment, "' in '", store.source(), "'",
          names.empty() ? std::string(" (it has none)")
                        : absl::StrCat("; known: ", absl::StrJoin(names, ", "))));
    }
    if (!experiment.ok()) return experiment.status();
    filter.experiment_id = experiment->experiment_id;
  }
  COSAFE_ASSIGN_OR_RETURN(std::vector<RunRecord> runs, store.ListRuns(filter));
  if (runs.empty()) {
    const bool filtered = filter.status.has_value() || filter.experiment_id.has_value();
    out << (filtered ? "no runs match" : "no runs") << " in '" << store.source() << "'\n";
    return absl::OkStatus();
  }

  std::vector<std::optional<double>> safety(runs.size());
  std::vector<std::optional<double>> ret(runs.size());
  bool any_safety = false;
  bool any_return = false;
  for (size_t i = 0; i < runs.size(); ++i) {
    COSAFE_ASSIGN_OR_RETURN(safety[i], LatestValue(store, runs[i].run_id, kSafetyRateKey));
    COSAFE_ASSIGN_OR_RETURN(ret[i], LatestValue(store, runs[i].run_id, kMeanReturnKey));
    any_safety = any_safety || safety[i].has_value();
    any_return = any_return || ret[i].has_value();
  }

  std::vector<std::string> headers = {"run",     "experiment", "name", "status",
                                      "started", "duration",   "seed"};
  if (any_safety) headers.push_back("safety_rate");
  if (any_return) headers.push_back("mean_return");
  Table table(headers);
  for (size_t c = 5; c < headers.size(); ++c) table.SetAlign(c, Align::kRight);
  const int64_t now = NowOr(args.now_ms);
  for (size_t i = 0; i < runs.size(); ++i) {
    const RunRecord& r = runs[i];
    std::vector<std::string> row = {ShortId(r.run_id),
                                    r.experiment_name,
                                    r.name,
                                    std::string(store::RunStatusName(r.status)),
                                    FormatLocalTime(r.start_time_ms),
                                    RunDuration(r, now),
                                    absl::StrCat(r.seed)};
    if (any_safety) row.push_back(safety[i] ? FormatValue(*safety[i]) : "-");
    if (any_return) row.push_back(ret[i] ? FormatValue(*ret[i]) : "-");
    table.AddRow(std::move(row));
  }
  out << table.Render();
  return absl::OkStatus();
}

absl::Status ShowCommand(MetricsReader& store, const ShowArgs& args, std::ostream& out) {
  COSAFE_ASSIGN_OR_RETURN(const std::string run_id, ResolveRunId(store, args.run));
  COSAFE_ASSIGN_OR_RETURN(const RunRecord run, store.GetRun(run_id));
  COSAFE_ASSIGN_OR_RETURN(const auto params, store.GetParams(run_id));
  COSAFE_ASSIGN_OR_RETURN(const auto tags, store.GetTags(run_id));
  COSAFE_ASSIGN_OR_RETURN(const auto series, store.QueryRunMetrics(run_id));
  COSAFE_ASSIGN_OR_RETURN(const auto artifacts, store.ListArtifacts(run_id));

  std::vector<std::pair<std::string, std::string>> record = {
      {"run", run.run_id},
      {"experiment", absl::StrCat(run.experiment_name, " (id ", run.experiment_id, ")")},
      {"name", run.name},
      {"status", StatusText(run)},
      {"started", FormatLocalTime(run.start_time_ms)},
      {"ended", run.end_time_ms ? FormatLocalTime(*run.end_time_ms) : "-"},
      {"duration", RunDuration(run, NowOr(args.now_ms))},
      {"seed", absl::StrCat(run.seed)},
      {"spec", run.spec.empty() ? "-" : FormatBytes(static_cast<int64_t>(run.spec.size()))},
  };
  out << RenderKeyValues(record);

  Table param_table({"key", "value"});
  param_table.set_max_cell_width(100);
  for (const auto& [k, v] : params) param_table.AddRow({k, v});
  WriteSection(out, absl::StrCat("params (", params.size(), ")"), param_table, "(none)");

  Table tag_table({"key", "value"});
  tag_table.set_max_cell_width(100);
  for (const auto& [k, v] : tags) tag_table.AddRow({k, v});
  WriteSection(out, absl::StrCat("tags (", tags.size(), ")"), tag_table, "(none)");

  Table metric_table({"key", "count", "last step", "last value"});
  for (size_t c = 1; c < 4; ++c) metric_table.SetAlign(c, Align::kRight);
  for (const auto& s : series) {
    if (s.size() == 0) continue;
    metric_table.AddRow({s.key, absl::StrCat(s.size()), absl::StrCat(s.steps.back()),
                         FormatValue(s.values.back())});
  }
  WriteSection(out, absl::StrCat("metrics (", metric_table.num_rows(), " keys)"), metric_table,
               "(none)");

  Table episode_table({"phase", "episodes", "mean return", "mean cost", "mean length",
                       "violation rate", "success rate"});
  for (size_t c = 1; c < 7; ++c) episode_table.SetAlign(c, Align::kRight);
  for (store::EpisodePhase phase : {store::EpisodePhase::kTrain, store::EpisodePhase::kEval}) {
    COSAFE_ASSIGN_OR_RETURN(const auto episodes, store.GetEpisodes(run_id, phase));
    if (episodes.empty()) continue;
    double ret = 0, cost = 0, length = 0, violated = 0, success = 0;
    for (const auto& e : episodes) {
      ret += e.episode_return;
      cost += e.cost;
      length += static_cast<double>(e.length);
      violated += e.violated ? 1.0 : 0.0;
      success += e.success ? 1.0 : 0.0;
    }
    const double n = static_cast<double>(episodes.size());
    episode_table.AddRow({std::string(store::EpisodePhaseName(phase)),
                          absl::StrCat(episodes.size()), FormatValue(ret / n),
                          FormatValue(cost / n), FormatValue(length / n),
                          FormatPercent(violated / n), FormatPercent(success / n)});
  }
  WriteSection(out, "episodes", episode_table, "(none)");

  Table artifact_table({"name", "mime", "size", "created"});
  artifact_table.SetAlign(2, Align::kRight);
  for (const auto& a : artifacts) {
    artifact_table.AddRow({a.name, a.mime, FormatBytes(a.size), FormatLocalTime(a.created_ms)});
  }
  WriteSection(out, absl::StrCat("artifacts (", artifacts.size(), ")"), artifact_table, "(none)");
  return absl::OkStatus();
}

absl::Status MetricsCommand(MetricsReader& store, const MetricsArgs& args, std::ostream& out) {
  COSAFE_ASSIGN_OR_RETURN(const std::string run_id, ResolveRunId(store, args.run));
  std::vector<store::MetricSeries> series;
  if (args.keys.empty()) {
    COSAFE_ASSIGN_OR_RETURN(series, store.QueryRunMetrics(run_id));
  } else {
    for (const std::string& key : Deduplicated(args.keys)) {
      COSAFE_ASSIGN_OR_RETURN(store::MetricSeries s, store.QueryMetrics(run_id, key, {}));
      if (s.size() == 0) {
        COSAFE_ASSIGN_OR_RETURN(const auto known, store.MetricKeys(run_id));
        return absl::NotFoundError(absl::StrCat(
            "--key: run ", ShortId(run_id), " has no metric '", key, "'",
            known.empty() ? std::string(" (it has no metrics)")
                          : absl::StrCat("; its keys: ", absl::StrJoin(known, ", "))));
      }
      s.key = key;
      series.push_back(std::move(s));
    }
  }

  if (args.csv) {
    out << "key,step,timestamp_ms,value\n";
    for (const auto& s : series) AppendCsvRows(s, out);
    return absl::OkStatus();
  }
  if (series.empty()) {
    out << "run " << ShortId(run_id) << " has no metrics\n";
    return absl::OkStatus();
  }

  if (args.keys.empty()) {
    Table table({"key", "count", "first step", "last step", "last", "min", "max"});
    for (size_t c = 1; c < 7; ++c) table.SetAlign(c, Align::kRight);
    for (const auto& s : series) {
      if (s.size() == 0) continue;
      const auto [lo, hi] = std::minmax_element(s.values.begin(), s.values.end());
      table.AddRow({s.key, absl::StrCat(s.size()), absl::StrCat(s.steps.front()),
                    absl::StrCat(s.steps.back()), FormatValue(s.values.back()), FormatValue(*lo),
                    FormatValue(*hi)});
    }
    out << table.Render();
    return absl::OkStatus();
  }

  if (series.size() == 1) {
    const auto& s = series.front();
    Table table({"step", "time", s.key});
    table.SetAlign(0, Align::kRight);
    table.SetAlign(2, Align::kRight);
    for (size_t i = 0; i < s.size(); ++i) {
      table.AddRow({absl::StrCat(s.steps[i]), FormatLocalTime(s.timestamps_ms[i]),
                    FormatValue(s.values[i])});
    }
    out << table.Render();
    return absl::OkStatus();
  }

  // Several keys: one row per step, one column per key.
  std::map<int64_t, std::vector<std::optional<double>>> by_step;
  for (size_t k = 0; k < series.size(); ++k) {
    for (size_t i = 0; i < series[k].size(); ++i) {
      auto& row = by_step[series[k].steps[i]];
      row.resize(series.size());
      row[k] = series[k].values[i];
    }
  }
  std::vector<std::string> headers = {"step"};
  for (const auto& s : series) headers.push_back(s.key);
  Table table(headers);
  for (size_t c = 0; c < headers.size(); ++c) table.SetAlign(c, Align::kRight);
  for (auto& [step, values] : by_step) {
    values.resize(series.size());
    std::vector<std::string> row = {absl::StrCat(step)};
    for (const auto& v : values) row.push_back(v ? FormatValue(*v) : "-");
    table.AddRow(std::move(row));
  }
  out << table.Render();
  return absl::OkStatus();
}

absl::Status CompareCommand(MetricsReader& store, const CompareArgs& args, std::ostream& out) {
  if (args.runs.size() < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("compare needs at least 2 runs, got ", args.runs.size()));
  }
  const size_t n = args.runs.size();
  std::vector<RunRecord> runs;
  std::vector<std::map<std::string, std::string>> params;
  std::vector<std::set<std::string>> keys;
  for (const std::string& arg : args.runs) {
    COSAFE_ASSIGN_OR_RETURN(const std::string id, ResolveRunId(store, arg));
    COSAFE_ASSIGN_OR_RETURN(RunRecord run, store.GetRun(id));
    COSAFE_ASSIGN_OR_RETURN(auto p, store.GetParams(id));
    COSAFE_ASSIGN_OR_RETURN(const auto k, store.MetricKeys(id));
    runs.push_back(std::move(run));
    params.push_back(std::move(p));
    keys.emplace_back(k.begin(), k.end());
  }

  std::vector<std::string> headers = {""};
  for (const auto& r : runs) headers.push_back(ShortId(r.run_id));
  Table table(headers);
  for (size_t c = 1; c <= n; ++c) table.SetAlign(c, Align::kRight);
  auto add_row = [&](std::string label, auto cell) {
    std::vector<std::string> row = {std::move(label)};
    for (size_t i = 0; i < n; ++i) row.push_back(cell(i));
    table.AddRow(std::move(row));
  };
  add_row("experiment", [&](size_t i) { return runs[i].experiment_name; });
  add_row("name", [&](size_t i) { return runs[i].name; });
  add_row("status", [&](size_t i) { return std::string(store::RunStatusName(runs[i].status)); });
  add_row("seed", [&](size_t i) { return absl::StrCat(runs[i].seed); });
  add_row("duration", [&](size_t i) { return RunDuration(runs[i], NowOr(0)); });

  // Params whose value is not the same in every run (missing counts as
  // different).
  std::set<std::string> param_keys;
  for (const auto& p : params) {
    for (const auto& [k, v] : p) param_keys.insert(k);
  }
  std::vector<std::string> differing;
  for (const std::string& k : param_keys) {
    std::optional<std::string> first;
    bool differs = false;
    for (size_t i = 0; i < n; ++i) {
      auto it = params[i].find(k);
      std::optional<std::string> v =
          it == params[i].end() ? std::nullopt : std::optional<std::string>(it->second);
      if (i == 0) {
        first = v;
      } else if (v != first) {
        differs = true;
      }
    }
    if (differs) differing.push_back(k);
  }
  table.AddRow({});
  table.AddRow({absl::StrCat("params that differ (", differing.size(), " of ", param_keys.size(),
                             ")")});
  for (const std::string& k : differing) {
    add_row(k, [&](size_t i) {
      auto it = params[i].find(k);
      return it == params[i].end() ? std::string("-") : it->second;
    });
  }

  std::vector<std::string> metric_keys;
  size_t not_shared = 0;
  if (!args.keys.empty()) {
    for (const std::string& k : Deduplicated(args.keys)) {
      const bool anywhere = std::any_of(keys.begin(), keys.end(),
                                        [&](const std::set<std::string>& s) { return s.count(k); });
      if (!anywhere) {
        return absl::NotFoundError(
            absl::StrCat("--key: none of the ", n, " runs has a metric '", k, "'"));
      }
      metric_keys.push_back(k);
    }
  } else {
    std::set<std::string> all;
    for (const auto& s : keys) all.insert(s.begin(), s.end());
    for (const std::string& k : all) {
      const bool everywhere = std::all_of(
          keys.begin(), keys.end(), [&](const std::set<std::string>& s) { return s.count(k); });
      if (everywhere) {
        metric_keys.push_back(k);
      } else {
        ++not_shared;
      }
    }
  }
  SortEvalFirst(&metric_keys);
  table.AddRow({});
  table.AddRow({absl::StrCat("metrics, latest value (", metric_keys.size(), ")")});
  for (const std::string& k : metric_keys) {
    std::vector<std::string> row = {k};
    for (size_t i = 0; i < n; ++i) {
      COSAFE_ASSIGN_OR_RETURN(const auto v, LatestValue(store, runs[i].run_id, k));
      row.push_back(v ? FormatValue(*v) : "-");
    }
    table.AddRow(std::move(row));
  }
  out << table.Render();
  if (not_shared > 0) {
    out << not_shared << " metric key" << (not_shared == 1 ? " is" : "s are")
        << " not in every run and not shown (name them with --key)\n";
  }
  return absl::OkStatus();
}

}  // namespace cosafe::cli
