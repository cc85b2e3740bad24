#include "libs/store/schema.h"

#include <array>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"

namespace cosafe::store {
namespace {

// Version 1: the MLflow-like tracking model.
//
// Design notes:
// - metrics, logically (run_id, key, step, timestamp_ms, value) with key
//   (run_id, key, step), is stored normalised: metric_series gives each
//   (run_id, key) an integer series_id, and metric_points(series_id, step,
//   timestamp_ms, value) is WITHOUT ROWID, clustered on (series_id, step).
//   A point row is ~25 bytes instead of ~75 with the 32-hex-digit run id and
//   the key repeated in every row, so inserts touch a third of the pages and
//   a series is one contiguous B-tree range (a million points = a sequential
//   scan). The view `metrics` presents the logical table, and an INSTEAD OF
//   INSERT trigger on it performs the same upsert as the store, so
//   `sqlite3` users can read and write `metrics` as if it were the table.
// - trajectories store one row per (run, name, episode) with the frames as
//   one BLOB of frame_count * frame_dim little-endian IEEE float64 values,
//   frame-major (frame 0's frame_dim values, then frame 1's, ...). One row
//   per point would cost ~40 bytes of row overhead per float and a B-tree
//   insert each; a trajectory is always read whole.
// - artifacts keep size and CRC-32 (IEEE, as zlib.crc32) beside the bytes so
//   a reader can detect a damaged blob.
// - Child tables reference runs(run_id) ON DELETE CASCADE, so deleting a run
//   row removes everything it owns.
constexpr const char* kSchemaV1 = R"sql(
CREATE TABLE experiments (
  experiment_id INTEGER PRIMARY KEY,
  name          TEXT    NOT NULL UNIQUE,
  created_ms    INTEGER NOT NULL
);
CREATE TABLE runs (
  run_id        TEXT    NOT NULL PRIMARY KEY,
  experiment_id INTEGER NOT NULL REFERENCES experiments(experiment_id),
  name          TEXT    NOT NULL,
  status        TEXT    NOT NULL
                CHECK (status IN ('RUNNING', 'FINISHED', 'FAILED', 'CANCELLED')),
  status_reason TEXT    NOT NULL DEFAULT '',
  start_time_ms INTEGER NOT NULL,
  end_time_ms   INTEGER,
  spec          BLOB    NOT NULL,
  seed          INTEGER NOT NULL
);
CREATE INDEX runs_by_experiment ON runs (experiment_id, start_time_ms DESC);
CREATE INDEX runs_by_status ON runs (status, start_time_ms DESC);
CREATE INDEX runs_by_start ON runs (start_time_ms DESC);
CREATE TABLE params (
  run_id TEXT NOT NULL REFERENCES runs(run_id) ON DELETE CASCADE,
  key    TEXT NOT NULL,
  value  TEXT NOT NULL,
  PRIMARY KEY (run_id, key)
) WITHOUT ROWID;
CREATE TABLE tags (
  run_id TEXT NOT NULL REFERENCES runs(run_id) ON DELETE CASCADE,
  key    TEXT NOT NULL,
  value  TEXT NOT NULL,
  PRIMARY KEY (run_id, key)
) WITHOUT ROWID;
CREATE TABLE metric_series (
  series_id INTEGER PRIMARY KEY,
  run_id    TEXT    NOT NULL REFERENCES runs(run_id) ON DELETE CASCADE,
  key       TEXT    NOT NULL,
  UNIQUE (run_id, key)
);
CREATE TABLE metric_points (
  series_id    INTEGER NOT NULL REFERENCES metric_series(series_id) ON DELETE CASCADE,
  step         INTEGER NOT NULL,
  timestamp_ms INTEGER NOT NULL,
  value        REAL    NOT NULL,
  PRIMARY KEY (series_id, step)
) WITHOUT ROWID;
CREATE VIEW metrics (run_id, key, step, timestamp_ms, value) AS
  SELECT s.run_id, s.key, p.step, p.timestamp_ms, p.value
  FROM metric_points AS p JOIN metric_series AS s ON s.series_id = p.series_id;
CREATE TRIGGER metrics_insert INSTEAD OF INSERT ON metrics
BEGIN
  INSERT INTO metric_series (run_id, key) VALUES (NEW.run_id, NEW.key)
    ON CONFLICT (run_id, key) DO NOTHING;
  INSERT INTO metric_points (series_id, step, timestamp_ms, value)
    VALUES ((SELECT series_id FROM metric_series WHERE run_id = NEW.run_id AND key = NEW.key),
            NEW.step, NEW.timestamp_ms, NEW.value)
    ON CONFLICT (series_id, step) DO UPDATE SET timestamp_ms = excluded.timestamp_ms,
                                                value = excluded.value;
END;
CREATE TABLE episodes (
  run_id         TEXT    NOT NULL REFERENCES runs(run_id) ON DELETE CASCADE,
  phase          TEXT    NOT NULL CHECK (phase IN ('train', 'eval')),
  episode        INTEGER NOT NULL,
  step           INTEGER NOT NULL,
  episode_return REAL    NOT NULL,
  cost           REAL    NOT NULL,
  length         INTEGER NOT NULL,
  violated       INTEGER NOT NULL CHECK (violated IN (0, 1)),
  success        INTEGER NOT NULL CHECK (success IN (0, 1)),
  PRIMARY KEY (run_id, phase, episode)
) WITHOUT ROWID;
CREATE TABLE trajectories (
  run_id      TEXT    NOT NULL REFERENCES runs(run_id) ON DELETE CASCADE,
  name        TEXT    NOT NULL,
  episode     INTEGER NOT NULL,
  frame_dim   INTEGER NOT NULL CHECK (frame_dim > 0),
  frame_count INTEGER NOT NULL CHECK (frame_count >= 0),
  frames      BLOB    NOT NULL CHECK (length(frames) = 8 * frame_dim * frame_count),
  PRIMARY KEY (run_id, name, episode)
);
CREATE TABLE artifacts (
  run_id     TEXT    NOT NULL REFERENCES runs(run_id) ON DELETE CASCADE,
  name       TEXT    NOT NULL,
  mime       TEXT    NOT NULL,
  size       INTEGER NOT NULL,
  crc32      INTEGER NOT NULL,
  created_ms INTEGER NOT NULL,
  bytes      BLOB    NOT NULL,
  PRIMARY KEY (run_id, name)
);
)sql";

constexpr std::array<Migration, 1> kMigrations = {{
    {"initial schema: experiments, runs, params, tags, metrics, episodes, trajectories, "
     "artifacts",
     kSchemaV1},
}};

absl::StatusOr<int64_t> ForeignTableCount(Database& db) {
  COSAFE_ASSIGN_OR_RETURN(
      Statement stmt,
      Statement::Prepare(db,
                         "SELECT count(*) FROM sqlite_schema WHERE name NOT LIKE 'sqlite\\_%' "
                         "ESCAPE '\\'",
                         false));
  COSAFE_ASSIGN_OR_RETURN(bool row, stmt.Step());
  return row ? stmt.ColumnInt64(0) : 0;
}

// Checks the header fields of an opened file; returns its user_version.
absl::StatusOr<int64_t> CheckedVersion(Database& db, int64_t latest) {
  COSAFE_ASSIGN_OR_RETURN(int64_t version, db.PragmaInt("user_version"));
  COSAFE_ASSIGN_OR_RETURN(int64_t app_id, db.PragmaInt("application_id"));
  if (app_id != 0 && app_id != kApplicationId) {
    return absl::FailedPreconditionError(absl::StrCat(
        "not a cosafe metrics store: application_id is ", app_id, ", expected ", kApplicationId));
  }
  if (version > latest) {
    return absl::FailedPreconditionError(absl::StrCat("metrics store schema version ", version,
                                                      " is newer than this build supports (",
                                                      latest, "); open it with a newer cosafe"));
  }
  if (version < 0) {
    return absl::FailedPreconditionError(
        absl::StrCat("metrics store has an invalid schema version ", version));
  }
  if (version == 0) {
    COSAFE_ASSIGN_OR_RETURN(int64_t tables, ForeignTableCount(db));
    if (tables > 0) {
      return absl::FailedPreconditionError(absl::StrCat(
          "not a cosafe metrics store: schema version 0 but ", tables, " tables already exist"));
    }
  }
  return version;
}

}  // namespace

std::span<const Migration> Migrations() { return kMigrations; }
int64_t CurrentSchemaVersion() { return static_cast<int64_t>(kMigrations.size()); }

absl::Status Migrate(Database& db, std::span<const Migration> migrations) {
  const auto latest = static_cast<int64_t>(migrations.size());
  COSAFE_ASSIGN_OR_RETURN(int64_t version, CheckedVersion(db, latest));
  if (version == latest) return absl::OkStatus();
  if (db.read_only()) {
    return absl::FailedPreconditionError(absl::StrCat("metrics store schema version ", version,
                                                      " needs migrating to ", latest,
                                                      " but the database is read-only"));
  }
  while (version < latest) {
    COSAFE_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db, Transaction::Mode::kImmediate));
    // Another connection may have migrated while we waited for the lock.
    COSAFE_ASSIGN_OR_RETURN(version, CheckedVersion(db, latest));
    if (version == latest) break;
    const Migration& step = migrations[static_cast<size_t>(version)];
    const std::string op = absl::StrCat("migrating schema ", version, " -> ", version + 1, " (",
                                        step.description, ")");
    COSAFE_RETURN_IF_ERROR(db.Exec(step.sql, op));
    // PRAGMA values cannot be bound; these are integers from this build.
    COSAFE_RETURN_IF_ERROR(
        db.Exec(absl::StrCat("PRAGMA user_version = ", version + 1).c_str(), op));
    COSAFE_RETURN_IF_ERROR(
        db.Exec(absl::StrCat("PRAGMA application_id = ", kApplicationId).c_str(), op));
    COSAFE_RETURN_IF_ERROR(core::Annotate(txn.Commit(), op));
    ++version;
  }
  return absl::OkStatus();
}

}  // namespace cosafe::store
