// The metrics store's schema and its migrations.
//
// The schema version lives in PRAGMA user_version. kMigrations is the ordered
// list of steps; step i (0-based) takes a database from version i to i + 1.
// Migrate() applies every missing step, each in its own BEGIN IMMEDIATE
// transaction that also sets user_version, so a crash or a failing step
// leaves the file at the last complete version. A file whose user_version is
// higher than this build knows is refused (FailedPrecondition) and left
// untouched; so is an SQLite file that is not a cosafe store
// (application_id differs, or version 0 with foreign tables in it).
//
// Tables (see schema.cc for the full DDL; all time stamps are milliseconds
// since the Unix epoch, UTC, as in MLflow):
//   experiments(experiment_id, name UNIQUE, created_ms)
//   runs(run_id TEXT PK, experiment_id, name, status, status_reason,
//        start_time_ms, end_time_ms NULL while running, spec BLOB, seed)
//   params(run_id, key, value)                  PK (run_id, key)
//   tags(run_id, key, value)                    PK (run_id, key)
//   metrics(run_id, key, step, timestamp_ms, value)   a VIEW (insertable) over
//     metric_series(series_id, run_id, key)     UNIQUE (run_id, key)
//     metric_points(series_id, step, timestamp_ms, value)
//                                               PK (series_id, step), WITHOUT ROWID
//   episodes(run_id, phase, episode, step, episode_return, cost, length,
//            violated, success)                 PK (run_id, phase, episode)
//   trajectories(run_id, name, episode, frame_dim, frame_count, frames BLOB)
//                                               PK (run_id, name, episode)
//   artifacts(run_id, name, mime, size, crc32, created_ms, bytes BLOB)
//                                               PK (run_id, name)
#pragma once

#include <cstdint>
#include <span>

#include "absl/status/status.h"
#include "libs/store/sqlite.h"

namespace cosafe::store {

struct Migration {
  const char* description;
  const char* sql;  // fixed DDL, one or more statements
};

// PRAGMA application_id of a cosafe metrics store ("CoSF").
inline constexpr int64_t kApplicationId = 0x436F5346;

// The steps of this build, oldest first.
std::span<const Migration> Migrations();
// The schema version this build writes: Migrations().size().
int64_t CurrentSchemaVersion();

// Brings `db` to version migrations.size() by applying the missing steps.
// Fails without changing anything when the file is newer than
// migrations.size(), belongs to another application, or (read-only
// connection) needs a migration.
absl::Status Migrate(Database& db, std::span<const Migration> migrations = Migrations());

}  // namespace cosafe::store
