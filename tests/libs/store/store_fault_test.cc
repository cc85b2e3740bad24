// Faults at the storage layer (issue 9): a read-only database (opened so, or
// a write-protected file) and a full disk answer every write with a clear
// error, keep everything they had, and stay readable and usable.
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <functional>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/store/metrics_store.h"
#include "tests/libs/store/store_test_util.h"

namespace cosafe::store {
namespace {

using ::testing::HasSubstr;
using testing::TempDir;

std::vector<MetricPoint> Points(const std::string& key, int64_t first_step, int64_t n) {
  std::vector<MetricPoint> points;
  points.reserve(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) {
    points.push_back({key, first_step + i, 1000 + i, 0.5 * static_cast<double>(first_step + i)});
  }
  return points;
}

// Creates a store with one run holding 100 "loss" points and a param;
// returns the run id.
std::string Populate(const std::string& path) {
  auto store = MetricsStore::Open(path);
  EXPECT_TRUE(store.ok()) << store.status();
  if (!store.ok()) return "";
  const int64_t exp = (*store)->CreateExperiment("e").value();
  const std::string run = (*store)->CreateRun(exp, "r", "spec", 1).value();
  EXPECT_TRUE((*store)->LogMetrics(run, Points("loss", 0, 100)).ok());
  EXPECT_TRUE((*store)->LogParams(run, {{"lr", "0.1"}}).ok());
  EXPECT_TRUE((*store)->PutArtifact(run, "ckpt", "", "weights").ok());
  return run;
}

// Every mutating call; each must fail FailedPrecondition on a read-only
// store. Returns a description of the first that did not, or "".
std::string CheckWritesRefused(MetricsStore& store, const std::string& run) {
  const std::vector<MetricPoint> points = Points("loss", 1000, 10);
  const std::vector<EpisodeRecord> episodes = {EpisodeRecord{}};
  const std::vector<std::pair<const char*, absl::Status>> writes = {
      {"CreateExperiment", store.CreateExperiment("new").status()},
      {"GetOrCreateExperiment", store.GetOrCreateExperiment("new2").status()},
      {"CreateRun", store.CreateRun(1, "r2", "", 0).status()},
      {"SetRunStatus", store.SetRunStatus(run, RunStatus::kFinished)},
      {"LogParams", store.LogParams(run, {{"x", "1"}})},
      {"SetTags", store.SetTags(run, {{"x", "1"}})},
      {"LogMetrics", store.LogMetrics(run, points)},
      {"LogEpisodes", store.LogEpisodes(run, episodes)},
      {"PutTrajectory", store.PutTrajectory(run, {"t", 0, 1, {1.0}})},
      {"PutArtifact", store.PutArtifact(run, "a", "", "x")},
  };
  for (const auto& [name, status] : writes) {
    if (status.code() != absl::StatusCode::kFailedPrecondition) {
      return std::string(name) + " gave " + status.ToString();
    }
    if (status.message().find("read-only") == absl::string_view::npos) {
      return std::string(name) + " message lacks 'read-only': " + std::string(status.message());
    }
  }
  return "";
}

// Everything Populate wrote is still readable; "" or the problem.
std::string CheckDataIntact(MetricsStore& store, const std::string& run) {
  auto series = store.QueryMetrics(run, "loss");
  if (!series.ok()) return series.status().ToString();
  if (series->size() != 100) return "expected 100 points, got " + std::to_string(series->size());
  for (size_t i = 0; i < 100; ++i) {
    if (series->values[i] != 0.5 * static_cast<double>(i)) return "wrong value";
  }
  auto record = store.GetRun(run);
  if (!record.ok()) return record.status().ToString();
  if (record->status != RunStatus::kRunning) return "status changed";
  auto params = store.GetParams(run);
  if (!params.ok() || params->size() != 1) return "params changed";
  auto artifact = store.GetArtifact(run, "ckpt");
  if (!artifact.ok() || artifact->bytes != "weights") return "artifact changed";
  auto runs = store.ListRuns();
  if (!runs.ok() || runs->size() != 1) return "run list changed";
  return "";
}

TEST(StoreFaultTest, ReadOnlyOpenRefusesWritesAndKeepsData) {
  TempDir dir;
  const std::string path = dir.File("ro.db");
  const std::string run = Populate(path);
  ASSERT_FALSE(run.empty());
  {
    StoreOptions options;
    options.read_only = true;
    auto store = MetricsStore::Open(path, options);
    ASSERT_TRUE(store.ok()) << store.status();
    EXPECT_TRUE((*store)->read_only());
    EXPECT_EQ(CheckDataIntact(**store, run), "");
    EXPECT_EQ(CheckWritesRefused(**store, run), "");
    EXPECT_EQ(CheckDataIntact(**store, run), "");
  }
  auto store = MetricsStore::Open(path);
  ASSERT_TRUE(store.ok());
  EXPECT_EQ(CheckDataIntact(**store, run), "");
  EXPECT_TRUE((*store)->LogMetrics(run, Points("loss", 100, 1)).ok());  // writable again
}

// Runs `body` as an unprivileged user when we are root (root ignores file
// modes); returns its exit code, or -1.
int RunUnprivileged(const std::function<int()>& body) {
  const pid_t pid = ::fork();
  if (pid < 0) return -1;
  if (pid == 0) {
    if (::geteuid() == 0) {
      if (::setgid(65534) != 0 || ::setuid(65534) != 0) ::_exit(90);
    }
    ::_exit(body());
  }
  int status = 0;
  if (::waitpid(pid, &status, 0) != pid || !WIFEXITED(status)) return -1;
  return WEXITSTATUS(status);
}

TEST(StoreFaultTest, WriteProtectedFileRefusesWritesAndKeepsData) {
  TempDir dir;
  const std::string path = dir.File("protected.db");
  const std::string run = Populate(path);
  ASSERT_FALSE(run.empty());
  // The directory stays traversable (and writable, as a service's data
  // directory would be); only the database file is write-protected.
  ASSERT_EQ(::chmod(dir.path().c_str(), 0777), 0);
  ASSERT_EQ(::chmod(path.c_str(), 0444), 0);
  const int code = RunUnprivileged([&]() -> int {
    // Asked for read-write, SQLite falls back to read-only on a 0444 file.
    auto store = MetricsStore::Open(path);
    if (!store.ok()) {
      std::fprintf(stderr, "open: %s\n", store.status().ToString().c_str());
      return 10;
    }
    if (!(*store)->read_only()) return 11;
    if (std::string p = CheckDataIntact(**store, run); !p.empty()) {
      std::fprintf(stderr, "before: %s\n", p.c_str());
      return 12;
    }
    if (std::string p = CheckWritesRefused(**store, run); !p.empty()) {
      std::fprintf(stderr, "writes: %s\n", p.c_str());
      return 13;
    }
    if (std::string p = CheckDataIntact(**store, run); !p.empty()) {
      std::fprintf(stderr, "after: %s\n", p.c_str());
      return 14;
    }
    return 0;
  });
  EXPECT_EQ(code, 0) << "see stderr of the child";
  ASSERT_EQ(::chmod(path.c_str(), 0644), 0);
  auto store = MetricsStore::Open(path);
  ASSERT_TRUE(store.ok()) << store.status();
  EXPECT_EQ(CheckDataIntact(**store, run), "");
}

TEST(StoreFaultTest, FullDiskIsResourceExhaustedAndKeepsData) {
  TempDir dir;
  const std::string path = dir.File("full.db");
  const std::string run = Populate(path);
  ASSERT_FALSE(run.empty());
  int64_t pages = 0;
  {
    auto db = Database::Open(path);
    ASSERT_TRUE(db.ok());
    pages = db->PragmaInt("page_count").value();
  }
  StoreOptions options;
  options.max_page_count = pages + 2;  // room for a little, not for 100k points
  auto store = MetricsStore::Open(path, options);
  ASSERT_TRUE(store.ok()) << store.status();

  const absl::Status big = (*store)->LogMetrics(run, Points("big", 0, 100000));
  EXPECT_EQ(big.code(), absl::StatusCode::kResourceExhausted) << big;
  EXPECT_THAT(big.message(), HasSubstr("LogMetrics"));
  EXPECT_THAT(big.message(), HasSubstr("full"));
  const absl::Status blob = (*store)->PutArtifact(run, "huge", "", std::string(1 << 20, 'x'));
  EXPECT_EQ(blob.code(), absl::StatusCode::kResourceExhausted) << blob;

  // Nothing of the failed batches, everything from before, and the
  // connection still works for reads and for writes that fit.
  EXPECT_EQ((*store)->QueryMetrics(run, "big")->size(), 0U);
  EXPECT_EQ((*store)->GetArtifact(run, "huge").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(CheckDataIntact(**store, run), "");
  EXPECT_TRUE((*store)->LogMetrics(run, Points("small", 0, 3)).ok());
  EXPECT_EQ((*store)->QueryMetrics(run, "small")->size(), 3U);
  store->reset();

  // With space back, the retried batch goes in whole.
  auto roomy = MetricsStore::Open(path);
  ASSERT_TRUE(roomy.ok());
  EXPECT_TRUE((*roomy)->LogMetrics(run, Points("big", 0, 100000)).ok());
  EXPECT_EQ((*roomy)->QueryMetrics(run, "big")->size(), 100000U);
  auto db = Database::Open(path);
  ASSERT_TRUE(db.ok());
  auto check = Statement::Prepare(*db, "PRAGMA integrity_check");
  ASSERT_TRUE(check.ok());
  ASSERT_TRUE(check->Step().value());
  EXPECT_EQ(check->ColumnText(0), "ok");
}

TEST(StoreFaultTest, LockedDatabaseIsUnavailable) {
  TempDir dir;
  const std::string path = dir.File("locked.db");
  const std::string run = Populate(path);
  ASSERT_FALSE(run.empty());
  auto holder = Database::Open(path);
  ASSERT_TRUE(holder.ok());
  auto txn = Transaction::Begin(*holder);  // another writer holds the lock
  ASSERT_TRUE(txn.ok());
  StoreOptions options;
  options.busy_timeout_ms = 100;
  auto store = MetricsStore::Open(path, options);
  ASSERT_TRUE(store.ok()) << store.status();
  const absl::Status s = (*store)->LogMetrics(run, Points("loss", 200, 5));
  EXPECT_EQ(s.code(), absl::StatusCode::kUnavailable) << s;
  EXPECT_EQ(CheckDataIntact(**store, run), "");  // reads go on
  txn->Rollback();
  EXPECT_TRUE((*store)->LogMetrics(run, Points("loss", 200, 5)).ok());  // the retry succeeds
}

}  // namespace
}  // namespace cosafe::store
