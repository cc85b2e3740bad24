// MetricsStore: cosafe's experiment-tracking database (one SQLite file in
// WAL mode), modelled on MLflow's tracking data: experiments, runs (status,
// start/end, spec, seed), params, tags, metrics (run, key, step, timestamp,
// value), episodes, trajectories and artifacts. The schema is in schema.h;
// anyone can query the file with `sqlite3`.
//
// Semantics
// - Every write is one transaction (BEGIN IMMEDIATE ... COMMIT) with cached
//   prepared statements and bound parameters; text is stored verbatim and
//   never becomes SQL. A batch is validated as a whole before anything is
//   written, and is either committed entirely or not at all.
// - Idempotence (for clients that retry after a fault): metrics are upserted
//   on (run_id, key, step), LAST WRITE WINS (value and timestamp replaced);
//   episodes on (run_id, phase, episode), trajectories on (run_id, name,
//   episode), artifacts on (run_id, name), tags on (run_id, key): all last
//   write wins. Params are immutable as in MLflow: re-logging the same value
//   is a no-op, a different value is FailedPrecondition and nothing of the
//   batch is written.
// - Non-finite metric values, episode returns/costs and trajectory frames are
//   refused with InvalidArgument naming the record.
// - Unknown run ids give NotFound (never a crash, never a foreign-key
//   error).
// - Durability: with WAL + synchronous=NORMAL a committed transaction
//   survives a crash of the process (SIGKILL); after an OS crash or power
//   loss the most recent commits may be rolled back, never half-applied.
// - Errors: SQLITE_FULL -> ResourceExhausted, SQLITE_READONLY ->
//   FailedPrecondition, SQLITE_BUSY -> Unavailable (see sqlite.h); a failed
//   write leaves the database as it was and the store usable.
//
// Concurrency: a MetricsStore is one connection guarded by a mutex, so it is
// safe to share between threads (calls are serialised). Any number of other
// MetricsStore objects or processes may open the same file: readers never
// block and always see the last committed state; writers take turns (the
// busy timeout covers the wait).
#pragma once

#include <cstdint>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/synchronization/mutex.h"
#include "libs/core/random.h"
#include "libs/store/sqlite.h"

namespace cosafe::store {

enum class RunStatus { kRunning, kFinished, kFailed, kCancelled };
// "RUNNING", "FINISHED", "FAILED", "CANCELLED".
absl::string_view RunStatusName(RunStatus status);
absl::StatusOr<RunStatus> ParseRunStatus(absl::string_view name);
bool IsTerminal(RunStatus status);

enum class EpisodePhase { kTrain, kEval };
// "train", "eval".
absl::string_view EpisodePhaseName(EpisodePhase phase);
absl::StatusOr<EpisodePhase> ParseEpisodePhase(absl::string_view name);

struct ExperimentRecord {
  int64_t experiment_id = 0;
  std::string name;
  int64_t created_ms = 0;
};

struct RunRecord {
  std::string run_id;
  int64_t experiment_id = 0;
  std::string experiment_name;
  std::string name;
  RunStatus status = RunStatus::kRunning;
  std::string status_reason;
  int64_t start_time_ms = 0;
  std::optional<int64_t> end_time_ms;  // set on a terminal status
  std::string spec;                    // serialized bytes or YAML text, verbatim
  uint64_t seed = 0;                   // stored as the int64 with the same bits
};

struct MetricPoint {
  std::string key;
  int64_t step = 0;
  int64_t timestamp_ms = 0;
  double value = 0.0;
};

// One key's points in column form (what plots and the CLI consume), ordered
// by step.
struct MetricSeries {
  std::string key;
  std::vector<int64_t> steps;
  std::vector<int64_t> timestamps_ms;
  std::vector<double> values;
  size_t size() const { return steps.size(); }
};

// Inclusive step range; the default is every step.
struct StepRange {
  int64_t min_step = std::numeric_limits<int64_t>::min();
  int64_t max_step = std::numeric_limits<int64_t>::max();
};

struct EpisodeRecord {
  EpisodePhase phase = EpisodePhase::kTrain;
  int64_t episode = 0;  // index within the phase; the upsert key
  int64_t step = 0;     // global environment step at the episode's end
  double episode_return = 0.0;
  double cost = 0.0;
  int64_t length = 0;
  bool violated = false;
  bool success = false;
};

// frames: frame_count() frames of frame_dim float64 values each, frame-major.
struct Trajectory {
  std::string name;
  int64_t episode = 0;
  int64_t frame_dim = 0;
  std::vector<double> frames;
  int64_t frame_count() const {
    return frame_dim > 0 ? static_cast<int64_t>(frames.size()) / frame_dim : 0;
  }
};

struct ArtifactInfo {
  std::string name;
  std::string mime;
  int64_t size = 0;
  uint32_t crc32 = 0;  // CRC-32/IEEE (zlib.crc32) of the bytes
  int64_t created_ms = 0;
};

struct Artifact {
  ArtifactInfo info;
  std::string bytes;
};

struct RunFilter {
  std::optional<int64_t> experiment_id;
  std::optional<RunStatus> status;
  int64_t limit = 0;          // 0 = no limit
  bool include_spec = false;  // ListRuns leaves RunRecord::spec empty unless set
};

struct StoreOptions {
  // Open without write access: every write fails FailedPrecondition, the
  // schema must already be current.
  bool read_only = false;
  int busy_timeout_ms = 5000;
  // Seed of the run-id generator; 0 draws one from std::random_device, the
  // clock and the process id. Ids are 32 lowercase hex digits (128 bits).
  uint64_t run_id_seed = 0;
  // Milliseconds since the epoch; defaults to the system clock.
  std::function<int64_t()> now_ms;
  // PRAGMA max_page_count when > 0: caps the file size in pages (4096 bytes
  // each), which is how tests simulate a full disk (SQLITE_FULL).
  int64_t max_page_count = 0;
};

// Limits on caller-supplied text (bytes).
inline constexpr size_t kMaxKeyBytes = 250;      // metric/param/tag keys, names
inline constexpr size_t kMaxValueBytes = 65536;  // param and tag values

// CRC-32/IEEE (polynomial 0xEDB88320, as zlib.crc32 and PNG).
uint32_t Crc32(absl::string_view bytes);

class MetricsStore {
 public:
  // Opens or creates the store at `path` and migrates it to the current
  // schema.
  static absl::StatusOr<std::unique_ptr<MetricsStore>> Open(const std::string& path,
                                                            StoreOptions options = {});
  // A private in-memory store (tests, dry runs).
  static absl::StatusOr<std::unique_ptr<MetricsStore>> OpenInMemory(StoreOptions options = {});

  ~MetricsStore();
  MetricsStore(const MetricsStore&) = delete;
  MetricsStore& operator=(const MetricsStore&) = delete;

  // ---- experiments
  // AlreadyExists if the name is taken.
  absl::StatusOr<int64_t> CreateExperiment(absl::string_view name);
  absl::StatusOr<int64_t> GetOrCreateExperiment(absl::string_view name);
  absl::StatusOr<ExperimentRecord> GetExperiment(absl::string_view name);
  absl::StatusOr<std::vector<ExperimentRecord>> ListExperiments();

  // ---- runs
  // Creates a RUNNING run started now; returns its new run id.
  absl::StatusOr<std::string> CreateRun(int64_t experiment_id, absl::string_view name,
                                        absl::string_view spec, uint64_t seed);
  // Terminal statuses set end_time_ms to now; RUNNING clears it (resume).
  absl::Status SetRunStatus(absl::string_view run_id, RunStatus status,
                            absl::string_view reason = "");
  absl::StatusOr<RunRecord> GetRun(absl::string_view run_id);
  // Newest first (start time, then creation order).
  absl::StatusOr<std::vector<RunRecord>> ListRuns(const RunFilter& filter = {});

  // ---- params and tags
  absl::Status LogParams(absl::string_view run_id,
                         const std::map<std::string, std::string>& params);
  absl::StatusOr<std::map<std::string, std::string>> GetParams(absl::string_view run_id);
  absl::Status SetTags(absl::string_view run_id, const std::map<std::string, std::string>& tags);
  absl::StatusOr<std::map<std::string, std::string>> GetTags(absl::string_view run_id);

  // ---- metrics
  // One transaction, one prepared statement; all or nothing.
  absl::Status LogMetrics(absl::string_view run_id, std::span<const MetricPoint> points);
  // The run's metric keys, sorted.
  absl::StatusOr<std::vector<std::string>> MetricKeys(absl::string_view run_id);
  // `key`'s points with steps in `range`, by step. Empty for an unknown key.
  absl::StatusOr<MetricSeries> QueryMetrics(absl::string_view run_id, absl::string_view key,
                                            StepRange range = {});
  // Every key's series, by key.
  absl::StatusOr<std::vector<MetricSeries>> QueryRunMetrics(absl::string_view run_id);
  // The point with the highest step; NotFound if the key has none.
  absl::StatusOr<MetricPoint> LatestMetric(absl::string_view run_id, absl::string_view key);

  // ---- episodes
  absl::Status LogEpisodes(absl::string_view run_id, std::span<const EpisodeRecord> episodes);
  // The phase's episodes by episode index.
  absl::StatusOr<std::vector<EpisodeRecord>> GetEpisodes(absl::string_view run_id,
                                                         EpisodePhase phase);

  // ---- trajectories
  absl::Status PutTrajectory(absl::string_view run_id, const Trajectory& trajectory);
  absl::StatusOr<Trajectory> GetTrajectory(absl::string_view run_id, absl::string_view name,
                                           int64_t episode);
  // Every trajectory of the run, by (name, episode).
  absl::StatusOr<std::vector<Trajectory>> GetTrajectories(absl::string_view run_id);

  // ---- artifacts (checkpoints, reports, ...)
  absl::Status PutArtifact(absl::string_view run_id, absl::string_view name, absl::string_view mime,
                           absl::string_view bytes);
  // DataLoss if the stored bytes no longer match their size or CRC.
  absl::StatusOr<Artifact> GetArtifact(absl::string_view run_id, absl::string_view name);
  absl::StatusOr<std::vector<ArtifactInfo>> ListArtifacts(absl::string_view run_id);

  const std::string& path() const { return path_; }
  bool read_only() const;
  absl::StatusOr<int64_t> SchemaVersion();

 private:
  struct Statements;
  MetricsStore(std::string path, StoreOptions options, Database db);
  static absl::StatusOr<std::unique_ptr<MetricsStore>> OpenImpl(const std::string& path,
                                                                StoreOptions options);

  int64_t Now() const;
  std::string NewRunId() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status WritableOr(absl::string_view op) const;
  absl::Status RequireRun(absl::string_view run_id) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<int64_t> FindExperiment(absl::string_view name) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<int64_t> InsertExperiment(absl::string_view name)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<MetricSeries> QueryMetricsLocked(absl::string_view run_id, absl::string_view key,
                                                  StepRange range)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<std::vector<std::string>> MetricKeysLocked(absl::string_view run_id)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // The series id of (run_id, key); -1 if absent and !create.
  absl::StatusOr<int64_t> ResolveSeries(absl::string_view run_id, absl::string_view key,
                                        bool create) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status WriteKeyValues(absl::string_view run_id,
                              const std::map<std::string, std::string>& entries, bool immutable,
                              absl::string_view what);
  absl::StatusOr<std::map<std::string, std::string>> ReadKeyValues(absl::string_view run_id,
                                                                   bool params);

  const std::string path_;
  const StoreOptions options_;
  mutable absl::Mutex mu_;
  Database db_ ABSL_GUARDED_BY(mu_);
  std::unique_ptr<Statements> stmts_ ABSL_GUARDED_BY(mu_);
  core::RandomStream id_rng_ ABSL_GUARDED_BY(mu_);
};

}  // namespace cosafe::store
