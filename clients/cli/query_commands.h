// The read-only commands of the cosafe CLI: `runs`, `show`, `metrics` and
// `compare`, over a MetricsReader (services/metrics_store/metrics_reader.h):
// a local SQLite store (--db) or a remote metrics store (--server); the
// output is the same for both, except where a message names the source.
//
// Each command is a function (reader, args, out) -> Status so tests call it
// without a process; clients/cli/main.cc only parses the command line, opens
// the source with OpenStoreForQuery or OpenServerForQuery and maps the
// Status to an exit code.
//
// Runs are named by their id or a unique prefix of it (at least
// kMinRunPrefix characters, any case): ResolveRunId. Errors name what was
// asked and the candidates: an ambiguous prefix is InvalidArgument listing
// the matching runs; an unknown one is NotFound listing the newest runs.
#pragma once

#include <cstdint>
#include <memory>
#include <ostream>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "libs/store/metrics_store.h"
#include "services/metrics_store/metrics_reader.h"

namespace cosafe::cli {

// Shortest run-id prefix accepted on the command line.
inline constexpr size_t kMinRunPrefix = 6;
// Characters of a run id shown in tables.
inline constexpr size_t kShortRunId = 12;

// The key results shown by `cosafe runs` when a run has them.
inline constexpr absl::string_view kSafetyRateKey = "eval/filtered/safety_rate";
inline constexpr absl::string_view kMeanReturnKey = "eval/filtered/mean_return";

// Opens the store at `db_path` read-only (StoreOptions.read_only): a missing
// file is NotFound and is never created; a file that is not a cosafe store
// fails with the path named.
absl::StatusOr<std::unique_ptr<store::MetricsStore>> OpenStoreForQuery(const std::string& db_path);

// Deadline of each call to a metrics store given with --server, ms.
inline constexpr int64_t kServerDeadlineMs = 10000;

// A reader of the metrics store serving cosafe.metrics.v1 at `server`
// (HOST:PORT); InvalidArgument naming --server for a malformed address.
// Nothing is sent until the first command's call, which is Unavailable
// quickly when nothing listens there.
absl::StatusOr<std::unique_ptr<services::MetricsReader>> OpenServerForQuery(
    const std::string& server, int64_t deadline_ms = kServerDeadlineMs);

// The full id of the run whose id is `id_or_prefix` or starts with it.
absl::StatusOr<std::string> ResolveRunId(services::MetricsReader& store,
                                         absl::string_view id_or_prefix);

// `cosafe runs`: newest first.
struct RunsArgs {
  std::string experiment;  // only this experiment (by name); "" = all
  std::string status;      // only this status (RUNNING, FINISHED, FAILED, CANCELLED; any case); "" = all
  int64_t limit = 0;       // at most this many runs (>= 0); 0 = all
  int64_t now_ms = 0;      // "now" for the duration of running runs (ms since epoch); 0 = system clock
};
absl::Status RunsCommand(services::MetricsReader& store, const RunsArgs& args, std::ostream& out);

// `cosafe show RUN`: the record, params, tags, metric keys (count, last
// step, last value), episodes per phase (count, mean return, mean cost,
// violation and success rates) and artifacts.
struct ShowArgs {
  std::string run;     // id or unique prefix
  int64_t now_ms = 0;  // as RunsArgs::now_ms
};
absl::Status ShowCommand(services::MetricsReader& store, const ShowArgs& args, std::ostream& out);

// `cosafe metrics RUN`: without keys, one summary row per key (count,
// first/last step, last value, min, max); with keys, their points (one key:
// step, time, value; several: one row per step, one column per key). With
// csv, rows "key,step,timestamp_ms,value" (values in shortest round-trip
// form) under that header, for the given keys or every key.
struct MetricsArgs {
  std::string run;                // id or unique prefix
  std::vector<std::string> keys;  // "" = every key
  bool csv = false;
};
absl::Status MetricsCommand(services::MetricsReader& store, const MetricsArgs& args,
                            std::ostream& out);

// `cosafe compare RUN RUN...`: one column per run; rows: name, status, seed,
// then the params whose values differ (or are missing from some run), then
// the latest value of each metric key, eval/* first. Keys default to those
// every run has.
struct CompareArgs {
  std::vector<std::string> runs;  // ids or unique prefixes; at least 2
  std::vector<std::string> keys;  // "" = the keys shared by all runs
};
absl::Status CompareCommand(services::MetricsReader& store, const CompareArgs& args,
                            std::ostream& out);

}  // namespace cosafe::cli
