// Schema migrations: an empty file reaches the current version, reopening is
// a no-op, newer or foreign files are refused untouched, a failing step
// leaves the last complete version.
#include "libs/store/schema.h"

#include <array>
#include <set>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/store/metrics_store.h"
#include "tests/libs/store/store_test_util.h"

namespace cosafe::store {
namespace {

using ::testing::HasSubstr;
using testing::TempDir;

std::set<std::string> Tables(Database& db) {
  std::set<std::string> names;
  auto stmt = Statement::Prepare(
      db, "SELECT name FROM sqlite_schema WHERE type = 'table' ORDER BY name", false);
  EXPECT_TRUE(stmt.ok());
  while (stmt.ok()) {
    auto row = stmt->Step();
    if (!row.ok() || !*row) break;
    names.emplace(stmt->ColumnText(0));
  }
  return names;
}

std::string SchemaText(Database& db) {
  std::string out;
  auto stmt = Statement::Prepare(db, "SELECT sql FROM sqlite_schema ORDER BY name", false);
  while (stmt.ok()) {
    auto row = stmt->Step();
    if (!row.ok() || !*row) break;
    out += std::string(stmt->ColumnText(0)) + ";\n";
  }
  return out;
}

TEST(SchemaTest, EmptyFileMigratesToCurrentVersion) {
  TempDir dir;
  auto db = Database::Open(dir.File("m.db"));
  ASSERT_TRUE(db.ok());
  EXPECT_EQ(db->PragmaInt("user_version").value(), 0);
  ASSERT_TRUE(Migrate(*db).ok());
  EXPECT_GE(CurrentSchemaVersion(), 1);
  EXPECT_EQ(db->PragmaInt("user_version").value(), CurrentSchemaVersion());
  EXPECT_EQ(db->PragmaInt("application_id").value(), kApplicationId);
  const std::set<std::string> expected = {"experiments",  "runs",          "params",
                                          "tags",         "episodes",      "artifacts",
                                          "trajectories", "metric_series", "metric_points"};
  EXPECT_EQ(Tables(*db), expected);
  // Points are clustered on (series, step); `metrics` is the logical view.
  EXPECT_THAT(SchemaText(*db), HasSubstr("PRIMARY KEY (series_id, step)\n) WITHOUT ROWID"));
  EXPECT_THAT(SchemaText(*db), HasSubstr("CREATE VIEW metrics (run_id, key, step"));
}

TEST(SchemaTest, ReopeningIsANoOp) {
  TempDir dir;
  const std::string path = dir.File("m.db");
  std::string run_id;
  {
    auto store = MetricsStore::Open(path);
    ASSERT_TRUE(store.ok()) << store.status();
    auto exp = (*store)->CreateExperiment("e");
    ASSERT_TRUE(exp.ok());
    auto run = (*store)->CreateRun(*exp, "r", "spec", 1);
    ASSERT_TRUE(run.ok());
    run_id = *run;
  }
  std::string before;
  {
    auto db = Database::Open(path);
    ASSERT_TRUE(db.ok());
    before = SchemaText(*db);
  }
  for (int i = 0; i < 3; ++i) {
    auto store = MetricsStore::Open(path);
    ASSERT_TRUE(store.ok()) << store.status();
    EXPECT_EQ((*store)->SchemaVersion().value(), CurrentSchemaVersion());
    EXPECT_TRUE((*store)->GetRun(run_id).ok());
  }
  auto db = Database::Open(path);
  ASSERT_TRUE(db.ok());
  EXPECT_EQ(SchemaText(*db), before);
  EXPECT_TRUE(Migrate(*db).ok());
  EXPECT_EQ(SchemaText(*db), before);
}

TEST(SchemaTest, NewerVersionIsRefusedAndLeftAlone) {
  TempDir dir;
  const std::string path = dir.File("new.db");
  {
    auto store = MetricsStore::Open(path);
    ASSERT_TRUE(store.ok());
  }
  const int64_t future = CurrentSchemaVersion() + 5;
  {
    auto db = Database::Open(path);
    ASSERT_TRUE(db.ok());
    ASSERT_TRUE(db->Exec(("PRAGMA user_version = " + std::to_string(future)).c_str(), "bump").ok());
  }
  auto store = MetricsStore::Open(path);
  ASSERT_FALSE(store.ok());
  EXPECT_EQ(store.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(store.status().message(), HasSubstr("newer than this build supports"));
  EXPECT_THAT(store.status().message(), HasSubstr(std::to_string(future)));
  EXPECT_THAT(store.status().message(), HasSubstr(path));
  auto db = Database::Open(path);
  ASSERT_TRUE(db.ok());
  EXPECT_EQ(db->PragmaInt("user_version").value(), future);
}

TEST(SchemaTest, ForeignDatabasesAreRefused) {
  TempDir dir;
  {
    const std::string path = dir.File("other_app.db");
    auto db = Database::Open(path);
    ASSERT_TRUE(db.ok());
    ASSERT_TRUE(db->Exec("PRAGMA application_id = 1234", "set").ok());
    const absl::Status s = Migrate(*db);
    EXPECT_EQ(s.code(), absl::StatusCode::kFailedPrecondition);
    EXPECT_THAT(s.message(), HasSubstr("not a cosafe metrics store"));
  }
  {
    const std::string path = dir.File("tables.db");
    auto db = Database::Open(path);
    ASSERT_TRUE(db.ok());
    ASSERT_TRUE(db->Exec("CREATE TABLE mine (x)", "create").ok());
    const absl::Status s = Migrate(*db);
    EXPECT_EQ(s.code(), absl::StatusCode::kFailedPrecondition);
    EXPECT_THAT(s.message(), HasSubstr("1 tables already exist"));
    EXPECT_EQ(Tables(*db), std::set<std::string>{"mine"});
  }
}

TEST(SchemaTest, FailingStepRollsBackToLastCompleteVersion) {
  TempDir dir;
  auto db = Database::Open(dir.File("steps.db"));
  ASSERT_TRUE(db.ok());
  const std::array<Migration, 3> steps = {{
      {"one", "CREATE TABLE a (x INTEGER)"},
      {"two", "CREATE TABLE b (x INTEGER); INSERT INTO a VALUES (1)"},
      {"three (broken)", "CREATE TABLE c (x INTEGER); INSERT INTO nowhere VALUES (1)"},
  }};
  const absl::Status s = Migrate(*db, steps);
  ASSERT_FALSE(s.ok());
  EXPECT_THAT(s.message(), HasSubstr("migrating schema 2 -> 3 (three (broken))"));
  EXPECT_THAT(s.message(), HasSubstr("nowhere"));
  EXPECT_EQ(db->PragmaInt("user_version").value(), 2);
  EXPECT_EQ(Tables(*db), (std::set<std::string>{"a", "b"}));
  // Fixing step three and migrating again applies only step three.
  const std::array<Migration, 3> fixed = {{steps[0], steps[1], {"three", "CREATE TABLE c (x)"}}};
  ASSERT_TRUE(Migrate(*db, fixed).ok());
  EXPECT_EQ(db->PragmaInt("user_version").value(), 3);
  EXPECT_EQ(Tables(*db), (std::set<std::string>{"a", "b", "c"}));
  auto count = Statement::Prepare(*db, "SELECT count(*) FROM a");
  ASSERT_TRUE(count.ok());
  ASSERT_TRUE(count->Step().value());
  EXPECT_EQ(count->ColumnInt64(0), 1);  // step two ran once
}

TEST(SchemaTest, ReadOnlyOldFileIsRefusedClearly) {
  TempDir dir;
  const std::string path = dir.File("old.db");
  {
    auto db = Database::Open(path);
    ASSERT_TRUE(db.ok());
  }
  StoreOptions options;
  options.read_only = true;
  auto store = MetricsStore::Open(path, options);
  ASSERT_FALSE(store.ok());
  EXPECT_EQ(store.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(store.status().message(), HasSubstr("read-only"));
}

}  // namespace
}  // namespace cosafe::store
