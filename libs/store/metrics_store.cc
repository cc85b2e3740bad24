#include "libs/store/metrics_store.h"

#include <unistd.h>

#include <array>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstring>
#include <random>
#include <utility>

#include "absl/container/flat_hash_map.h"
#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/store/schema.h"

namespace cosafe::store {

static_assert(std::endian::native == std::endian::little,
              "trajectory frames are stored as little-endian float64; add a byte swap for this "
              "platform");

namespace {

constexpr std::array<uint32_t, 256> MakeCrcTable() {
  std::array<uint32_t, 256> table{};
  for (uint32_t i = 0; i < 256; ++i) {
    uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1U) != 0 ? 0xEDB88320U ^ (c >> 1) : c >> 1;
    table[i] = c;
  }
  return table;
}
constexpr std::array<uint32_t, 256> kCrcTable = MakeCrcTable();

absl::Status ValidateKey(absl::string_view what, absl::string_view key) {
  if (key.empty()) return absl::InvalidArgumentError(absl::StrCat(what, " is empty"));
  if (key.size() > kMaxKeyBytes) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, " is ", key.size(), " bytes long; the limit is ", kMaxKeyBytes));
  }
  return absl::OkStatus();
}

absl::Status ValidateValue(absl::string_view what, absl::string_view value) {
  if (value.size() > kMaxValueBytes) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, " is ", value.size(), " bytes long; the limit is ", kMaxValueBytes));
  }
  return absl::OkStatus();
}

int64_t SystemNowMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

uint64_t RandomSeed() {
  std::random_device device;
  const uint64_t a = (static_cast<uint64_t>(device()) << 32) ^ device();
  const auto clock =
      static_cast<uint64_t>(std::chrono::high_resolution_clock::now().time_since_epoch().count());
  return core::DeriveSeed(a ^ clock, static_cast<uint64_t>(::getpid()));
}

void AppendHex(uint64_t v, std::string* out) {
  static constexpr char kHex[] = "0123456789abcdef";
  for (int shift = 60; shift >= 0; shift -= 4) out->push_back(kHex[(v >> shift) & 0xFU]);
}

}  // namespace

uint32_t Crc32(absl::string_view bytes) {
  uint32_t c = 0xFFFFFFFFU;
  for (char ch : bytes) c = kCrcTable[(c ^ static_cast<uint8_t>(ch)) & 0xFFU] ^ (c >> 8);
  return c ^ 0xFFFFFFFFU;
}

absl::string_view RunStatusName(RunStatus status) {
  switch (status) {
    case RunStatus::kRunning: return "RUNNING";
    case RunStatus::kFinished: return "FINISHED";
    case RunStatus::kFailed: return "FAILED";
    case RunStatus::kCancelled: return "CANCELLED";
  }
  return "RUNNING";
}

absl::StatusOr<RunStatus> ParseRunStatus(absl::string_view name) {
  for (RunStatus s :
       {RunStatus::kRunning, RunStatus::kFinished, RunStatus::kFailed, RunStatus::kCancelled}) {
    if (name == RunStatusName(s)) return s;
  }
  return absl::InvalidArgumentError(absl::StrCat(
      "unknown run status '", name, "' (expected RUNNING, FINISHED, FAILED or CANCELLED)"));
}

bool IsTerminal(RunStatus status) { return status != RunStatus::kRunning; }

absl::string_view EpisodePhaseName(EpisodePhase phase) {
  return phase == EpisodePhase::kEval ? "eval" : "train";
}

absl::StatusOr<EpisodePhase> ParseEpisodePhase(absl::string_view name) {
  if (name == "train") return EpisodePhase::kTrain;
  if (name == "eval") return EpisodePhase::kEval;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown episode phase '", name, "' (expected train or eval)"));
}

// Every statement the store runs, prepared once at open.
struct MetricsStore::Statements {
  Statement insert_experiment, find_experiment, list_experiments, experiment_exists;
  Statement insert_run, set_status, get_run, list_runs, run_exists;
  Statement get_param, insert_param, list_params, upsert_tag, list_tags;
  Statement find_series, insert_series, upsert_metric, query_metric, list_keys, latest_metric;
  Statement upsert_episode, list_episodes;
  Statement upsert_trajectory, get_trajectory, list_trajectories;
  Statement upsert_artifact, get_artifact, list_artifacts;

  static absl::StatusOr<std::unique_ptr<Statements>> Prepare(Database& db) {
    auto s = std::make_unique<Statements>();
    const std::pair<Statement*, const char*> all[] = {
        {&s->insert_experiment, "INSERT INTO experiments (name, created_ms) VALUES (?1, ?2)"},
        {&s->find_experiment,
         "SELECT experiment_id, name, created_ms FROM experiments WHERE name = ?1"},
        {&s->list_experiments,
         "SELECT experiment_id, name, created_ms FROM experiments ORDER BY experiment_id"},
        {&s->experiment_exists, "SELECT 1 FROM experiments WHERE experiment_id = ?1"},
        {&s->insert_run,
         "INSERT INTO runs (run_id, experiment_id, name, status, status_reason, start_time_ms, "
         "end_time_ms, spec, seed) VALUES (?1, ?2, ?3, 'RUNNING', '', ?4, NULL, ?5, ?6)"},
        {&s->set_status,
         "UPDATE runs SET status = ?2, status_reason = ?3, end_time_ms = ?4 WHERE run_id = ?1"},
        {&s->get_run,
         "SELECT r.run_id, r.experiment_id, e.name, r.name, r.status, r.status_reason, "
         "r.start_time_ms, r.end_time_ms, r.spec, r.seed FROM runs AS r JOIN experiments AS e "
         "ON e.experiment_id = r.experiment_id WHERE r.run_id = ?1"},
        {&s->list_runs,
         "SELECT r.run_id, r.experiment_id, e.name, r.name, r.status, r.status_reason, "
         "r.start_time_ms, r.end_time_ms, CASE WHEN ?4 THEN r.spec ELSE X'' END, r.seed "
         "FROM runs AS r JOIN experiments AS e ON e.experiment_id = r.experiment_id "
         "WHERE (?1 IS NULL OR r.experiment_id = ?1) AND (?2 IS NULL OR r.status = ?2) "
         "ORDER BY r.start_time_ms DESC, r.rowid DESC LIMIT ?3"},
        {&s->run_exists, "SELECT 1 FROM runs WHERE run_id = ?1"},
        {&s->get_param, "SELECT value FROM params WHERE run_id = ?1 AND key = ?2"},
        {&s->insert_param,
         "INSERT INTO params (run_id, key, value) VALUES (?1, ?2, ?3) "
         "ON CONFLICT (run_id, key) DO NOTHING"},
        {&s->list_params, "SELECT key, value FROM params WHERE run_id = ?1 ORDER BY key"},
        {&s->upsert_tag,
         "INSERT INTO tags (run_id, key, value) VALUES (?1, ?2, ?3) "
         "ON CONFLICT (run_id, key) DO UPDATE SET value = excluded.value"},
        {&s->list_tags, "SELECT key, value FROM tags WHERE run_id = ?1 ORDER BY key"},
        {&s->find_series, "SELECT series_id FROM metric_series WHERE run_id = ?1 AND key = ?2"},
        {&s->insert_series, "INSERT INTO metric_series (run_id, key) VALUES (?1, ?2)"},
        {&s->upsert_metric,
         "INSERT INTO metric_points (series_id, step, timestamp_ms, value) "
         "VALUES (?1, ?2, ?3, ?4) ON CONFLICT (series_id, step) DO UPDATE SET "
         "timestamp_ms = excluded.timestamp_ms, value = excluded.value"},
        {&s->query_metric,
         "SELECT step, timestamp_ms, value FROM metric_points WHERE series_id = ?1 "
         "AND step >= ?2 AND step <= ?3 ORDER BY step"},
        {&s->list_keys, "SELECT key FROM metric_series WHERE run_id = ?1 ORDER BY key"},
        {&s->latest_metric,
         "SELECT step, timestamp_ms, value FROM metric_points WHERE series_id = ?1 "
         "ORDER BY step DESC LIMIT 1"},
        {&s->upsert_episode,
         "INSERT INTO episodes (run_id, phase, episode, step, episode_return, cost, length, "
         "violated, success) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9) "
         "ON CONFLICT (run_id, phase, episode) DO UPDATE SET step = excluded.step, "
         "episode_return = excluded.episode_return, cost = excluded.cost, "
         "length = excluded.length, violated = excluded.violated, success = excluded.success"},
        {&s->list_episodes,
         "SELECT episode, step, episode_return, cost, length, violated, success FROM episodes "
         "WHERE run_id = ?1 AND phase = ?2 ORDER BY episode"},
        {&s->upsert_trajectory,
         "INSERT INTO trajectories (run_id, name, episode, frame_dim, frame_count, frames) "
         "VALUES (?1, ?2, ?3, ?4, ?5, ?6) ON CONFLICT (run_id, name, episode) DO UPDATE SET "
         "frame_dim = excluded.frame_dim, frame_count = excluded.frame_count, "
         "frames = excluded.frames"},
        {&s->get_trajectory,
         "SELECT name, episode, frame_dim, frame_count, frames FROM trajectories "
         "WHERE run_id = ?1 AND name = ?2 AND episode = ?3"},
        {&s->list_trajectories,
         "SELECT name, episode, frame_dim, frame_count, frames FROM trajectories "
         "WHERE run_id = ?1 ORDER BY name, episode"},
        {&s->upsert_artifact,
         "INSERT INTO artifacts (run_id, name, mime, size, crc32, created_ms, bytes) "
         "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7) ON CONFLICT (run_id, name) DO UPDATE SET "
         "mime = excluded.mime, size = excluded.size, crc32 = excluded.crc32, "
         "created_ms = excluded.created_ms, bytes = excluded.bytes"},
        {&s->get_artifact,
         "SELECT name, mime, size, crc32, created_ms, bytes FROM artifacts "
         "WHERE run_id = ?1 AND name = ?2"},
        {&s->list_artifacts,
         "SELECT name, mime, size, crc32, created_ms FROM artifacts WHERE run_id = ?1 "
         "ORDER BY name"},
    };
    for (const auto& [stmt, sql] : all) {
      COSAFE_ASSIGN_OR_RETURN(*stmt, Statement::Prepare(db, sql));
    }
    return s;
  }
};

// ----------------------------------------------------------------------------
// Open

MetricsStore::MetricsStore(std::string path, StoreOptions options, Database db)
    : path_(std::move(path)),
      options_(std::move(options)),
      db_(std::move(db)),
      id_rng_(options_.run_id_seed != 0 ? options_.run_id_seed : RandomSeed()) {}

MetricsStore::~MetricsStore() {
  absl::MutexLock lock(&mu_);
  stmts_.reset();  // finalize statements before the connection closes
}

absl::StatusOr<std::unique_ptr<MetricsStore>> MetricsStore::Open(const std::string& path,
                                                                 StoreOptions options) {
  if (path.empty() || path == ":memory:") {
    return absl::InvalidArgumentError("MetricsStore::Open needs a file path; use OpenInMemory");
  }
  return OpenImpl(path, std::move(options));
}

absl::StatusOr<std::unique_ptr<MetricsStore>> MetricsStore::OpenInMemory(StoreOptions options) {
  options.read_only = false;
  return OpenImpl(":memory:", std::move(options));
}

absl::StatusOr<std::unique_ptr<MetricsStore>> MetricsStore::OpenImpl(const std::string& path,
                                                                     StoreOptions options) {
  const std::string op = absl::StrCat("opening metrics store '", path, "'");
  DatabaseOptions db_options;
  db_options.read_only = options.read_only;
  db_options.busy_timeout_ms = options.busy_timeout_ms;
  auto db = Database::Open(path, db_options);
  if (!db.ok()) return core::Annotate(db.status(), op);
  if (options.max_page_count > 0) {
    COSAFE_RETURN_IF_ERROR(core::Annotate(
        db->Exec(absl::StrCat("PRAGMA max_page_count = ", options.max_page_count).c_str(),
                 "setting max_page_count"),
        op));
  }
  COSAFE_RETURN_IF_ERROR(core::Annotate(Migrate(*db), op));
  auto stmts = Statements::Prepare(*db);
  if (!stmts.ok()) return core::Annotate(stmts.status(), op);
  std::unique_ptr<MetricsStore> store(new MetricsStore(path, std::move(options), std::move(*db)));
  absl::MutexLock lock(&store->mu_);
  store->stmts_ = std::move(*stmts);
  return store;
}

bool MetricsStore::read_only() const {
  absl::MutexLock lock(&mu_);
  return db_.read_only();
}

absl::StatusOr<int64_t> MetricsStore::SchemaVersion() {
  absl::MutexLock lock(&mu_);
  return db_.PragmaInt("user_version");
}

int64_t MetricsStore::Now() const { return options_.now_ms ? options_.now_ms() : SystemNowMs(); }

std::string MetricsStore::NewRunId() {
  std::string id;
  id.reserve(32);
  AppendHex(id_rng_.NextU64(), &id);
  AppendHex(id_rng_.NextU64(), &id);
  return id;
}

absl::Status MetricsStore::WritableOr(absl::string_view op) const {
  if (!db_.read_only()) return absl::OkStatus();
  return absl::FailedPreconditionError(
      absl::StrCat(op, ": metrics store '", path_,
                   "' is read-only (opened read-only or the "
                   "file is write-protected); nothing was written"));
}

absl::Status MetricsStore::RequireRun(absl::string_view run_id) {
  Statement& s = stmts_->run_exists;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, run_id));
  COSAFE_ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row) return absl::NotFoundError(absl::StrCat("run '", run_id, "' not found"));
  return absl::OkStatus();
}

// ----------------------------------------------------------------------------
// Experiments

absl::StatusOr<int64_t> MetricsStore::FindExperiment(absl::string_view name) {
  Statement& s = stmts_->find_experiment;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, name));
  COSAFE_ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row) return absl::NotFoundError(absl::StrCat("experiment '", name, "' not found"));
  return s.ColumnInt64(0);
}

absl::StatusOr<int64_t> MetricsStore::InsertExperiment(absl::string_view name) {
  Statement& s = stmts_->insert_experiment;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, name));
  COSAFE_RETURN_IF_ERROR(s.BindInt64(2, Now()));
  absl::Status status = s.Run();
  if (status.code() == absl::StatusCode::kAlreadyExists) {
    return absl::AlreadyExistsError(absl::StrCat("experiment '", name, "' already exists"));
  }
  COSAFE_RETURN_IF_ERROR(core::Annotate(status, "creating experiment"));
  return db_.last_insert_rowid();
}

absl::StatusOr<int64_t> MetricsStore::CreateExperiment(absl::string_view name) {
  COSAFE_RETURN_IF_ERROR(ValidateKey("experiment name", name));
  absl::MutexLock lock(&mu_);
  COSAFE_RETURN_IF_ERROR(WritableOr("CreateExperiment"));
  return InsertExperiment(name);
}

absl::StatusOr<int64_t> MetricsStore::GetOrCreateExperiment(absl::string_view name) {
  COSAFE_RETURN_IF_ERROR(ValidateKey("experiment name", name));
  absl::MutexLock lock(&mu_);
  auto found = FindExperiment(name);
  if (found.ok() || found.status().code() != absl::StatusCode::kNotFound) return found;
  COSAFE_RETURN_IF_ERROR(WritableOr("GetOrCreateExperiment"));
  auto created = InsertExperiment(name);
  // Another process may have created it between our lookup and insert.
  if (created.status().code() == absl::StatusCode::kAlreadyExists) return FindExperiment(name);
  return created;
}

absl::StatusOr<ExperimentRecord> MetricsStore::GetExperiment(absl::string_view name) {
  absl::MutexLock lock(&mu_);
  Statement& s = stmts_->find_experiment;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, name));
  COSAFE_ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row) return absl::NotFoundError(absl::StrCat("experiment '", name, "' not found"));
  return ExperimentRecord{s.ColumnInt64(0), std::string(s.ColumnText(1)), s.ColumnInt64(2)};
}

absl::StatusOr<std::vector<ExperimentRecord>> MetricsStore::ListExperiments() {
  absl::MutexLock lock(&mu_);
  Statement& s = stmts_->list_experiments;
  ScopedReset reset(s);
  std::vector<ExperimentRecord> out;
  while (true) {
    COSAFE_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) break;
    out.push_back({s.ColumnInt64(0), std::string(s.ColumnText(1)), s.ColumnInt64(2)});
  }
  return out;
}

// ----------------------------------------------------------------------------
// Runs

namespace {

// Columns: run_id, experiment_id, experiment name, name, status, reason,
// start, end, spec, seed.
absl::StatusOr<RunRecord> ReadRun(const Statement& s) {
  RunRecord r;
  r.run_id = std::string(s.ColumnText(0));
  r.experiment_id = s.ColumnInt64(1);
  r.experiment_name = std::string(s.ColumnText(2));
  r.name = std::string(s.ColumnText(3));
  COSAFE_ASSIGN_OR_RETURN(r.status, ParseRunStatus(s.ColumnText(4)));
  r.status_reason = std::string(s.ColumnText(5));
  r.start_time_ms = s.ColumnInt64(6);
  if (!s.ColumnIsNull(7)) r.end_time_ms = s.ColumnInt64(7);
  r.spec = std::string(s.ColumnBlob(8));
  r.seed = std::bit_cast<uint64_t>(s.ColumnInt64(9));
  return r;
}

}  // namespace

absl::StatusOr<std::string> MetricsStore::CreateRun(int64_t experiment_id, absl::string_view name,
                                                    absl::string_view spec, uint64_t seed) {
  if (name.size() > kMaxKeyBytes) COSAFE_RETURN_IF_ERROR(ValidateKey("run name", name));
  absl::MutexLock lock(&mu_);
  COSAFE_RETURN_IF_ERROR(WritableOr("CreateRun"));
  COSAFE_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_));
  {
    Statement& s = stmts_->experiment_exists;
    ScopedReset reset(s);
    COSAFE_RETURN_IF_ERROR(s.BindInt64(1, experiment_id));
    COSAFE_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) return absl::NotFoundError(absl::StrCat("experiment ", experiment_id, " not found"));
  }
  Statement& s = stmts_->insert_run;
  for (int attempt = 0;; ++attempt) {
    std::string run_id = NewRunId();
    ScopedReset reset(s);
    COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, run_id));
    COSAFE_RETURN_IF_ERROR(s.BindInt64(2, experiment_id));
    COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(3, name));
    COSAFE_RETURN_IF_ERROR(s.BindInt64(4, Now()));
    COSAFE_RETURN_IF_ERROR(s.BindBlobNoCopy(5, spec));
    COSAFE_RETURN_IF_ERROR(s.BindInt64(6, std::bit_cast<int64_t>(seed)));
    absl::Status status = s.Run();
    // A colliding id (same generator seed in another process): draw again.
    if (status.code() == absl::StatusCode::kAlreadyExists && attempt < 16) continue;
    COSAFE_RETURN_IF_ERROR(core::Annotate(status, "CreateRun"));
    COSAFE_RETURN_IF_ERROR(core::Annotate(txn.Commit(), "CreateRun"));
    return run_id;
  }
}

absl::Status MetricsStore::SetRunStatus(absl::string_view run_id, RunStatus status,
                                        absl::string_view reason) {
  COSAFE_RETURN_IF_ERROR(ValidateValue("status reason", reason));
  absl::MutexLock lock(&mu_);
  COSAFE_RETURN_IF_ERROR(WritableOr("SetRunStatus"));
  Statement& s = stmts_->set_status;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, run_id));
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(2, RunStatusName(status)));
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(3, reason));
  if (IsTerminal(status)) {
    COSAFE_RETURN_IF_ERROR(s.BindInt64(4, Now()));
  } else {
    COSAFE_RETURN_IF_ERROR(s.BindNull(4));
  }
  COSAFE_RETURN_IF_ERROR(core::Annotate(s.Run(), "SetRunStatus"));
  if (db_.changes() == 0) return absl::NotFoundError(absl::StrCat("run '", run_id, "' not found"));
  return absl::OkStatus();
}

absl::StatusOr<RunRecord> MetricsStore::GetRun(absl::string_view run_id) {
  absl::MutexLock lock(&mu_);
  Statement& s = stmts_->get_run;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, run_id));
  COSAFE_ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row) return absl::NotFoundError(absl::StrCat("run '", run_id, "' not found"));
  return ReadRun(s);
}

absl::StatusOr<std::vector<RunRecord>> MetricsStore::ListRuns(const RunFilter& filter) {
  absl::MutexLock lock(&mu_);
  Statement& s = stmts_->list_runs;
  ScopedReset reset(s);
  if (filter.experiment_id.has_value()) {
    COSAFE_RETURN_IF_ERROR(s.BindInt64(1, *filter.experiment_id));
  }
  if (filter.status.has_value()) {
    COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(2, RunStatusName(*filter.status)));
  }
  COSAFE_RETURN_IF_ERROR(s.BindInt64(3, filter.limit > 0 ? filter.limit : -1));
  COSAFE_RETURN_IF_ERROR(s.BindInt64(4, filter.include_spec ? 1 : 0));
  std::vector<RunRecord> out;
  while (true) {
    COSAFE_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) break;
    COSAFE_ASSIGN_OR_RETURN(RunRecord r, ReadRun(s));
    out.push_back(std::move(r));
  }
  return out;
}

// ----------------------------------------------------------------------------
// Params and tags

absl::Status MetricsStore::WriteKeyValues(absl::string_view run_id,
                                          const std::map<std::string, std::string>& entries,
                                          bool immutable, absl::string_view what) {
  for (const auto& [key, value] : entries) {
    COSAFE_RETURN_IF_ERROR(ValidateKey(absl::StrCat(what, " key"), key));
    COSAFE_RETURN_IF_ERROR(ValidateValue(absl::StrCat(what, " '", key, "' value"), value));
  }
  absl::MutexLock lock(&mu_);
  const std::string op =
      absl::StrCat(immutable ? "LogParams" : "SetTags", " for run '", run_id, "'");
  COSAFE_RETURN_IF_ERROR(WritableOr(op));
  COSAFE_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_));
  COSAFE_RETURN_IF_ERROR(RequireRun(run_id));
  Statement& write = immutable ? stmts_->insert_param : stmts_->upsert_tag;
  for (const auto& [key, value] : entries) {
    if (immutable) {
      Statement& get = stmts_->get_param;
      ScopedReset reset(get);
      COSAFE_RETURN_IF_ERROR(get.BindTextNoCopy(1, run_id));
      COSAFE_RETURN_IF_ERROR(get.BindTextNoCopy(2, key));
      COSAFE_ASSIGN_OR_RETURN(bool row, get.Step());
      if (row && get.ColumnText(0) != value) {
        return absl::FailedPreconditionError(absl::StrCat(
            op, ": param '", key, "' is already '", get.ColumnText(0), "'; changing it to '", value,
            "' is not allowed (params are immutable); nothing was written"));
      }
      if (row) continue;
    }
    ScopedReset reset(write);
    COSAFE_RETURN_IF_ERROR(write.BindTextNoCopy(1, run_id));
    COSAFE_RETURN_IF_ERROR(write.BindTextNoCopy(2, key));
    COSAFE_RETURN_IF_ERROR(write.BindTextNoCopy(3, value));
    COSAFE_RETURN_IF_ERROR(core::Annotate(write.Run(), op));
  }
  return core::Annotate(txn.Commit(), op);
}

absl::StatusOr<std::map<std::string, std::string>> MetricsStore::ReadKeyValues(
    absl::string_view run_id, bool params) {
  absl::MutexLock lock(&mu_);
  COSAFE_ASSIGN_OR_RETURN(Transaction snapshot,
                          Transaction::Begin(db_, Transaction::Mode::kDeferred));
  COSAFE_RETURN_IF_ERROR(RequireRun(run_id));
  Statement& s = params ? stmts_->list_params : stmts_->list_tags;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, run_id));
  std::map<std::string, std::string> out;
  while (true) {
    COSAFE_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) break;
    out.emplace(std::string(s.ColumnText(0)), std::string(s.ColumnText(1)));
  }
  return out;
}

absl::Status MetricsStore::LogParams(absl::string_view run_id,
                                     const std::map<std::string, std::string>& params) {
  return WriteKeyValues(run_id, params, /*immutable=*/true, "param");
}

absl::StatusOr<std::map<std::string, std::string>> MetricsStore::GetParams(
    absl::string_view run_id) {
  return ReadKeyValues(run_id, /*params=*/true);
}

absl::Status MetricsStore::SetTags(absl::string_view run_id,
                                   const std::map<std::string, std::string>& tags) {
  return WriteKeyValues(run_id, tags, /*immutable=*/false, "tag");
}

absl::StatusOr<std::map<std::string, std::string>> MetricsStore::GetTags(absl::string_view run_id) {
  return ReadKeyValues(run_id, /*params=*/false);
}

// ----------------------------------------------------------------------------
// Metrics

absl::Status MetricsStore::LogMetrics(absl::string_view run_id,
                                      std::span<const MetricPoint> points) {
  // Validate the whole batch before touching the database.
  for (size_t i = 0; i < points.size(); ++i) {
    const MetricPoint& p = points[i];
    if (auto s = ValidateKey("metric key", p.key); !s.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("LogMetrics: point ", i, ": ", s.message(), "; nothing was written"));
    }
    if (!std::isfinite(p.value)) {
      return absl::InvalidArgumentError(absl::StrCat("LogMetrics: point ", i, " (key '", p.key,
                                                     "', step ", p.step, ") has non-finite value ",
                                                     p.value, "; nothing was written"));
    }
  }
  absl::MutexLock lock(&mu_);
  const std::string op =
      absl::StrCat("LogMetrics (", points.size(), " points) for run '", run_id, "'");
  COSAFE_RETURN_IF_ERROR(WritableOr(op));
  COSAFE_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_));
  COSAFE_RETURN_IF_ERROR(RequireRun(run_id));
  // Series ids of this batch's keys: looked up (or created) once per key
  // per batch, inside the transaction, so a rollback never leaves a stale id.
  absl::flat_hash_map<absl::string_view, int64_t> series_ids;
  absl::string_view bound_key;
  bool bound = false;
  Statement& s = stmts_->upsert_metric;
  ScopedReset reset(s);
  for (const MetricPoint& p : points) {
    if (!bound || p.key != bound_key) {
      auto it = series_ids.find(p.key);
      if (it == series_ids.end()) {
        COSAFE_ASSIGN_OR_RETURN(int64_t id, ResolveSeries(run_id, p.key, /*create=*/true));
        it = series_ids.emplace(p.key, id).first;
      }
      COSAFE_RETURN_IF_ERROR(s.BindInt64(1, it->second));
      bound_key = p.key;
      bound = true;
    }
    COSAFE_RETURN_IF_ERROR(s.BindInt64(2, p.step));
    COSAFE_RETURN_IF_ERROR(s.BindInt64(3, p.timestamp_ms));
    COSAFE_RETURN_IF_ERROR(s.BindDouble(4, p.value));
    COSAFE_RETURN_IF_ERROR(core::Annotate(s.Run(), op));
    s.ResetKeepBindings();
  }
  return core::Annotate(txn.Commit(), op);
}

absl::StatusOr<int64_t> MetricsStore::ResolveSeries(absl::string_view run_id, absl::string_view key,
                                                    bool create) {
  {
    Statement& s = stmts_->find_series;
    ScopedReset reset(s);
    COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, run_id));
    COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(2, key));
    COSAFE_ASSIGN_OR_RETURN(bool row, s.Step());
    if (row) return s.ColumnInt64(0);
  }
  if (!create) return -1;
  Statement& s = stmts_->insert_series;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, run_id));
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(2, key));
  COSAFE_RETURN_IF_ERROR(core::Annotate(s.Run(), "creating a metric series"));
  return db_.last_insert_rowid();
}

absl::StatusOr<std::vector<std::string>> MetricsStore::MetricKeysLocked(absl::string_view run_id) {
  COSAFE_RETURN_IF_ERROR(RequireRun(run_id));
  std::vector<std::string> keys;
  Statement& s = stmts_->list_keys;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, run_id));
  while (true) {
    COSAFE_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) break;
    keys.emplace_back(s.ColumnText(0));
  }
  return keys;
}

absl::StatusOr<std::vector<std::string>> MetricsStore::MetricKeys(absl::string_view run_id) {
  absl::MutexLock lock(&mu_);
  COSAFE_ASSIGN_OR_RETURN(Transaction snapshot,
                          Transaction::Begin(db_, Transaction::Mode::kDeferred));
  return MetricKeysLocked(run_id);
}

absl::StatusOr<MetricSeries> MetricsStore::QueryMetricsLocked(absl::string_view run_id,
                                                              absl::string_view key,
                                                              StepRange range) {
  MetricSeries series;
  series.key = std::string(key);
  COSAFE_ASSIGN_OR_RETURN(int64_t series_id, ResolveSeries(run_id, key, /*create=*/false));
  if (series_id < 0) return series;
  Statement& s = stmts_->query_metric;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindInt64(1, series_id));
  COSAFE_RETURN_IF_ERROR(s.BindInt64(2, range.min_step));
  COSAFE_RETURN_IF_ERROR(s.BindInt64(3, range.max_step));
  while (true) {
    COSAFE_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) break;
    series.steps.push_back(s.ColumnInt64(0));
    series.timestamps_ms.push_back(s.ColumnInt64(1));
    series.values.push_back(s.ColumnDouble(2));
  }
  return series;
}

absl::StatusOr<MetricSeries> MetricsStore::QueryMetrics(absl::string_view run_id,
                                                        absl::string_view key, StepRange range) {
  absl::MutexLock lock(&mu_);
  COSAFE_ASSIGN_OR_RETURN(Transaction snapshot,
                          Transaction::Begin(db_, Transaction::Mode::kDeferred));
  COSAFE_RETURN_IF_ERROR(RequireRun(run_id));
  return QueryMetricsLocked(run_id, key, range);
}

absl::StatusOr<std::vector<MetricSeries>> MetricsStore::QueryRunMetrics(absl::string_view run_id) {
  absl::MutexLock lock(&mu_);
  COSAFE_ASSIGN_OR_RETURN(Transaction snapshot,
                          Transaction::Begin(db_, Transaction::Mode::kDeferred));
  COSAFE_ASSIGN_OR_RETURN(std::vector<std::string> keys, MetricKeysLocked(run_id));
  std::vector<MetricSeries> out;
  out.reserve(keys.size());
  for (const std::string& key : keys) {
    COSAFE_ASSIGN_OR_RETURN(MetricSeries series, QueryMetricsLocked(run_id, key, {}));
    out.push_back(std::move(series));
  }
  return out;
}

absl::StatusOr<MetricPoint> MetricsStore::LatestMetric(absl::string_view run_id,
                                                       absl::string_view key) {
  absl::MutexLock lock(&mu_);
  COSAFE_ASSIGN_OR_RETURN(Transaction snapshot,
                          Transaction::Begin(db_, Transaction::Mode::kDeferred));
  COSAFE_RETURN_IF_ERROR(RequireRun(run_id));
  COSAFE_ASSIGN_OR_RETURN(int64_t series_id, ResolveSeries(run_id, key, /*create=*/false));
  Statement& s = stmts_->latest_metric;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindInt64(1, series_id));
  COSAFE_ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row) {
    return absl::NotFoundError(absl::StrCat("run '", run_id, "' has no metric '", key, "'"));
  }
  return MetricPoint{std::string(key), s.ColumnInt64(0), s.ColumnInt64(1), s.ColumnDouble(2)};
}

// ----------------------------------------------------------------------------
// Episodes

absl::Status MetricsStore::LogEpisodes(absl::string_view run_id,
                                       std::span<const EpisodeRecord> episodes) {
  for (size_t i = 0; i < episodes.size(); ++i) {
    const EpisodeRecord& e = episodes[i];
    if (!std::isfinite(e.episode_return) || !std::isfinite(e.cost)) {
      return absl::InvalidArgumentError(
          absl::StrCat("LogEpisodes: record ", i, " (", EpisodePhaseName(e.phase), " episode ",
                       e.episode, ") has a non-finite return ", e.episode_return, " or cost ",
                       e.cost, "; nothing was written"));
    }
    if (e.length < 0 || e.episode < 0) {
      return absl::InvalidArgumentError(absl::StrCat(
          "LogEpisodes: record ", i, " (", EpisodePhaseName(e.phase), " episode ", e.episode,
          ") has a negative episode index or length ", e.length, "; nothing was written"));
    }
  }
  absl::MutexLock lock(&mu_);
  const std::string op =
      absl::StrCat("LogEpisodes (", episodes.size(), " records) for run '", run_id, "'");
  COSAFE_RETURN_IF_ERROR(WritableOr(op));
  COSAFE_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_));
  COSAFE_RETURN_IF_ERROR(RequireRun(run_id));
  Statement& s = stmts_->upsert_episode;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, run_id));
  for (const EpisodeRecord& e : episodes) {
    COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(2, EpisodePhaseName(e.phase)));
    COSAFE_RETURN_IF_ERROR(s.BindInt64(3, e.episode));
    COSAFE_RETURN_IF_ERROR(s.BindInt64(4, e.step));
    COSAFE_RETURN_IF_ERROR(s.BindDouble(5, e.episode_return));
    COSAFE_RETURN_IF_ERROR(s.BindDouble(6, e.cost));
    COSAFE_RETURN_IF_ERROR(s.BindInt64(7, e.length));
    COSAFE_RETURN_IF_ERROR(s.BindInt64(8, e.violated ? 1 : 0));
    COSAFE_RETURN_IF_ERROR(s.BindInt64(9, e.success ? 1 : 0));
    COSAFE_RETURN_IF_ERROR(core::Annotate(s.Run(), op));
    s.ResetKeepBindings();
  }
  return core::Annotate(txn.Commit(), op);
}

absl::StatusOr<std::vector<EpisodeRecord>> MetricsStore::GetEpisodes(absl::string_view run_id,
                                                                     EpisodePhase phase) {
  absl::MutexLock lock(&mu_);
  COSAFE_ASSIGN_OR_RETURN(Transaction snapshot,
                          Transaction::Begin(db_, Transaction::Mode::kDeferred));
  COSAFE_RETURN_IF_ERROR(RequireRun(run_id));
  Statement& s = stmts_->list_episodes;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, run_id));
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(2, EpisodePhaseName(phase)));
  std::vector<EpisodeRecord> out;
  while (true) {
    COSAFE_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) break;
    EpisodeRecord e;
    e.phase = phase;
    e.episode = s.ColumnInt64(0);
    e.step = s.ColumnInt64(1);
    e.episode_return = s.ColumnDouble(2);
    e.cost = s.ColumnDouble(3);
    e.length = s.ColumnInt64(4);
    e.violated = s.ColumnInt64(5) != 0;
    e.success = s.ColumnInt64(6) != 0;
    out.push_back(e);
  }
  return out;
}

// ----------------------------------------------------------------------------
// Trajectories

namespace {

// Columns: name, episode, frame_dim, frame_count, frames.
absl::StatusOr<Trajectory> ReadTrajectory(const Statement& s, absl::string_view run_id) {
  Trajectory t;
  t.name = std::string(s.ColumnText(0));
  t.episode = s.ColumnInt64(1);
  t.frame_dim = s.ColumnInt64(2);
  const int64_t count = s.ColumnInt64(3);
  const absl::string_view blob = s.ColumnBlob(4);
  if (t.frame_dim <= 0 || count < 0 ||
      blob.size() != static_cast<size_t>(count) * static_cast<size_t>(t.frame_dim) * 8U) {
    return absl::DataLossError(absl::StrCat(
        "trajectory '", t.name, "' episode ", t.episode, " of run '", run_id,
        "' is damaged: ", blob.size(), " bytes for ", count, " frames of dimension ", t.frame_dim));
  }
  t.frames.resize(blob.size() / 8U);
  if (!blob.empty()) std::memcpy(t.frames.data(), blob.data(), blob.size());
  return t;
}

}  // namespace

absl::Status MetricsStore::PutTrajectory(absl::string_view run_id, const Trajectory& trajectory) {
  COSAFE_RETURN_IF_ERROR(ValidateKey("trajectory name", trajectory.name));
  const std::string what =
      absl::StrCat("PutTrajectory '", trajectory.name, "' episode ", trajectory.episode);
  if (trajectory.frame_dim <= 0 ||
      trajectory.frames.size() % static_cast<size_t>(trajectory.frame_dim) != 0) {
    return absl::InvalidArgumentError(absl::StrCat(what, ": ", trajectory.frames.size(),
                                                   " values do not form frames of dimension ",
                                                   trajectory.frame_dim));
  }
  for (size_t i = 0; i < trajectory.frames.size(); ++i) {
    if (!std::isfinite(trajectory.frames[i])) {
      return absl::InvalidArgumentError(absl::StrCat(
          what, ": value ", i, " (frame ", i / static_cast<size_t>(trajectory.frame_dim),
          ") is non-finite ", trajectory.frames[i], "; nothing was written"));
    }
  }
  absl::MutexLock lock(&mu_);
  const std::string op = absl::StrCat(what, " for run '", run_id, "'");
  COSAFE_RETURN_IF_ERROR(WritableOr(op));
  COSAFE_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_));
  COSAFE_RETURN_IF_ERROR(RequireRun(run_id));
  Statement& s = stmts_->upsert_trajectory;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, run_id));
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(2, trajectory.name));
  COSAFE_RETURN_IF_ERROR(s.BindInt64(3, trajectory.episode));
  COSAFE_RETURN_IF_ERROR(s.BindInt64(4, trajectory.frame_dim));
  COSAFE_RETURN_IF_ERROR(s.BindInt64(5, trajectory.frame_count()));
  COSAFE_RETURN_IF_ERROR(
      s.BindBlobNoCopy(6, absl::string_view(reinterpret_cast<const char*>(trajectory.frames.data()),
                                            trajectory.frames.size() * sizeof(double))));
  COSAFE_RETURN_IF_ERROR(core::Annotate(s.Run(), op));
  return core::Annotate(txn.Commit(), op);
}

absl::StatusOr<Trajectory> MetricsStore::GetTrajectory(absl::string_view run_id,
                                                       absl::string_view name, int64_t episode) {
  absl::MutexLock lock(&mu_);
  COSAFE_ASSIGN_OR_RETURN(Transaction snapshot,
                          Transaction::Begin(db_, Transaction::Mode::kDeferred));
  COSAFE_RETURN_IF_ERROR(RequireRun(run_id));
  Statement& s = stmts_->get_trajectory;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, run_id));
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(2, name));
  COSAFE_RETURN_IF_ERROR(s.BindInt64(3, episode));
  COSAFE_ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row) {
    return absl::NotFoundError(
        absl::StrCat("run '", run_id, "' has no trajectory '", name, "' for episode ", episode));
  }
  return ReadTrajectory(s, run_id);
}

absl::StatusOr<std::vector<Trajectory>> MetricsStore::GetTrajectories(absl::string_view run_id) {
  absl::MutexLock lock(&mu_);
  COSAFE_ASSIGN_OR_RETURN(Transaction snapshot,
                          Transaction::Begin(db_, Transaction::Mode::kDeferred));
  COSAFE_RETURN_IF_ERROR(RequireRun(run_id));
  Statement& s = stmts_->list_trajectories;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, run_id));
  std::vector<Trajectory> out;
  while (true) {
    COSAFE_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) break;
    COSAFE_ASSIGN_OR_RETURN(Trajectory t, ReadTrajectory(s, run_id));
    out.push_back(std::move(t));
  }
  return out;
}

// ----------------------------------------------------------------------------
// Artifacts

absl::Status MetricsStore::PutArtifact(absl::string_view run_id, absl::string_view name,
                                       absl::string_view mime, absl::string_view bytes) {
  COSAFE_RETURN_IF_ERROR(ValidateKey("artifact name", name));
  if (mime.empty()) mime = "application/octet-stream";
  COSAFE_RETURN_IF_ERROR(ValidateKey("artifact mime type", mime));
  const uint32_t crc = Crc32(bytes);
  absl::MutexLock lock(&mu_);
  const std::string op =
      absl::StrCat("PutArtifact '", name, "' (", bytes.size(), " bytes) for run '", run_id, "'");
  COSAFE_RETURN_IF_ERROR(WritableOr(op));
  COSAFE_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_));
  COSAFE_RETURN_IF_ERROR(RequireRun(run_id));
  Statement& s = stmts_->upsert_artifact;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, run_id));
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(2, name));
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(3, mime));
  COSAFE_RETURN_IF_ERROR(s.BindInt64(4, static_cast<int64_t>(bytes.size())));
  COSAFE_RETURN_IF_ERROR(s.BindInt64(5, crc));
  COSAFE_RETURN_IF_ERROR(s.BindInt64(6, Now()));
  COSAFE_RETURN_IF_ERROR(s.BindBlobNoCopy(7, bytes));
  COSAFE_RETURN_IF_ERROR(core::Annotate(s.Run(), op));
  return core::Annotate(txn.Commit(), op);
}

absl::StatusOr<Artifact> MetricsStore::GetArtifact(absl::string_view run_id,
                                                   absl::string_view name) {
  absl::MutexLock lock(&mu_);
  COSAFE_ASSIGN_OR_RETURN(Transaction snapshot,
                          Transaction::Begin(db_, Transaction::Mode::kDeferred));
  COSAFE_RETURN_IF_ERROR(RequireRun(run_id));
  Statement& s = stmts_->get_artifact;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, run_id));
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(2, name));
  COSAFE_ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row) {
    return absl::NotFoundError(absl::StrCat("run '", run_id, "' has no artifact '", name, "'"));
  }
  Artifact a;
  a.info = {std::string(s.ColumnText(0)), std::string(s.ColumnText(1)), s.ColumnInt64(2),
            static_cast<uint32_t>(s.ColumnInt64(3)), s.ColumnInt64(4)};
  a.bytes = std::string(s.ColumnBlob(5));
  const uint32_t crc = Crc32(a.bytes);
  if (static_cast<int64_t>(a.bytes.size()) != a.info.size || crc != a.info.crc32) {
    return absl::DataLossError(absl::StrCat("artifact '", name, "' of run '", run_id,
                                            "' is damaged: ", a.bytes.size(), " bytes with CRC-32 ",
                                            crc, ", recorded ", a.info.size, " bytes with CRC-32 ",
                                            a.info.crc32));
  }
  return a;
}

absl::StatusOr<std::vector<ArtifactInfo>> MetricsStore::ListArtifacts(absl::string_view run_id) {
  absl::MutexLock lock(&mu_);
  COSAFE_ASSIGN_OR_RETURN(Transaction snapshot,
                          Transaction::Begin(db_, Transaction::Mode::kDeferred));
  COSAFE_RETURN_IF_ERROR(RequireRun(run_id));
  Statement& s = stmts_->list_artifacts;
  ScopedReset reset(s);
  COSAFE_RETURN_IF_ERROR(s.BindTextNoCopy(1, run_id));
  std::vector<ArtifactInfo> out;
  while (true) {
    COSAFE_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) break;
    out.push_back({std::string(s.ColumnText(0)), std::string(s.ColumnText(1)), s.ColumnInt64(2),
                   static_cast<uint32_t>(s.ColumnInt64(3)), s.ColumnInt64(4)});
  }
  return out;
}

}  // namespace cosafe::store
