// Readers and one writer at once (WAL): a second connection reads while a
// write transaction is open, never blocks, and always sees a committed
// state: whole batches, never part of one.
#include <atomic>
#include <chrono>
#include <string>
#include <thread>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/store/metrics_store.h"
#include "tests/libs/store/store_test_util.h"

namespace cosafe::store {
namespace {

using testing::TempDir;

constexpr int64_t kBatch = 2000;

double ValueAt(int64_t step) { return 0.25 * static_cast<double>(step) + 1.0; }

// Checks that `series` is exactly batches [0, n) of kBatch points each;
// returns n, or -1 (with a test failure) when it is not.
int64_t WholeBatches(const MetricSeries& series) {
  const auto size = static_cast<int64_t>(series.size());
  if (size % kBatch != 0) {
    ADD_FAILURE() << "saw " << size << " points: a partial batch of " << size % kBatch;
    return -1;
  }
  for (int64_t i = 0; i < size; ++i) {
    if (series.steps[static_cast<size_t>(i)] != i ||
        series.values[static_cast<size_t>(i)] != ValueAt(i)) {
      ADD_FAILURE() << "point " << i << " is wrong";
      return -1;
    }
  }
  return size / kBatch;
}

std::string MakeRun(const std::string& path) {
  auto store = MetricsStore::Open(path);
  EXPECT_TRUE(store.ok()) << store.status();
  if (!store.ok()) return "";
  const int64_t exp = (*store)->CreateExperiment("e").value();
  return (*store)->CreateRun(exp, "r", "", 0).value();
}

TEST(StoreConcurrencyTest, ReaderSeesCommittedStateWhileWriteTransactionIsOpen) {
  TempDir dir;
  const std::string path = dir.File("c.db");
  const std::string run = MakeRun(path);
  ASSERT_FALSE(run.empty());
  auto reader = MetricsStore::Open(path);
  ASSERT_TRUE(reader.ok());

  constexpr int kBatches = 12;
  std::atomic<int> committed{0};       // batches whose COMMIT returned
  std::atomic<int> commit_started{0};  // batches whose COMMIT was issued
  std::atomic<bool> in_txn{false};
  std::atomic<bool> failed{false};
  std::thread writer([&] {
    auto db = Database::Open(path);
    if (!db.ok()) {
      failed = true;
      return;
    }
    auto insert = Statement::Prepare(
        *db,
        "INSERT INTO metrics (run_id, key, step, timestamp_ms, value) VALUES (?1, 'k', ?2, 0, ?3)");
    if (!insert.ok()) {
      failed = true;
      return;
    }
    for (int b = 0; b < kBatches; ++b) {
      auto txn = Transaction::Begin(*db);
      if (!txn.ok()) {
        failed = true;
        return;
      }
      in_txn = true;
      for (int64_t i = 0; i < kBatch; ++i) {
        const int64_t step = b * kBatch + i;
        insert->Reset();
        if (!insert->BindText(1, run).ok() || !insert->BindInt64(2, step).ok() ||
            !insert->BindDouble(3, ValueAt(step)).ok() || !insert->Run().ok()) {
          failed = true;
          return;
        }
        // Keep the transaction open long enough for many reads.
        if (i % 200 == 0) std::this_thread::sleep_for(std::chrono::milliseconds(2));
      }
      in_txn = false;
      commit_started = b + 1;
      if (!txn->Commit().ok()) {
        failed = true;
        return;
      }
      committed = b + 1;
    }
  });

  int reads = 0;
  int reads_inside_txn = 0;
  int64_t last = 0;
  while (committed.load() < kBatches && !failed.load()) {
    const int before = committed.load();
    const bool txn_before = in_txn.load();
    const auto t0 = std::chrono::steady_clock::now();
    auto series = (*reader)->QueryMetrics(run, "k");
    const auto elapsed = std::chrono::steady_clock::now() - t0;
    const bool txn_after = in_txn.load();
    const int after = commit_started.load();
    ASSERT_TRUE(series.ok()) << series.status();
    const int64_t batches = WholeBatches(*series);
    ASSERT_GE(batches, 0);
    EXPECT_GE(batches, before);
    EXPECT_LE(batches, after);
    EXPECT_GE(batches, last) << "went backwards";
    last = batches;
    // A read never waits for the writer's lock.
    EXPECT_LT(elapsed, std::chrono::milliseconds(1000));
    ++reads;
    if (txn_before && txn_after && before == after) ++reads_inside_txn;
  }
  writer.join();
  ASSERT_FALSE(failed.load());
  EXPECT_GT(reads_inside_txn, 10) << "of " << reads << " reads";
  auto final_series = (*reader)->QueryMetrics(run, "k");
  ASSERT_TRUE(final_series.ok());
  EXPECT_EQ(WholeBatches(*final_series), kBatches);
}

TEST(StoreConcurrencyTest, StoreWriterAndTwoStoreReaders) {
  TempDir dir;
  const std::string path = dir.File("c2.db");
  const std::string run = MakeRun(path);
  ASSERT_FALSE(run.empty());

  constexpr int kBatches = 30;
  std::atomic<bool> done{false};
  std::atomic<int> committed{0};
  std::thread writer([&] {
    auto store = MetricsStore::Open(path);
    ASSERT_TRUE(store.ok());
    std::vector<MetricPoint> points(static_cast<size_t>(kBatch));
    for (int b = 0; b < kBatches; ++b) {
      for (int64_t i = 0; i < kBatch; ++i) {
        const int64_t step = b * kBatch + i;
        points[static_cast<size_t>(i)] = {"k", step, step, ValueAt(step)};
      }
      const absl::Status s = (*store)->LogMetrics(run, points);
      EXPECT_TRUE(s.ok()) << s;
      if (!s.ok()) break;
      committed = b + 1;
    }
    done = true;
  });
  std::vector<int> reads(2, 0);
  std::vector<std::thread> readers;
  for (int r = 0; r < 2; ++r) {
    readers.emplace_back([&, r] {
      auto store = MetricsStore::Open(path);
      ASSERT_TRUE(store.ok());
      int64_t last = 0;
      while (!done.load()) {
        const int before = committed.load();
        auto series = (*store)->QueryMetrics(run, "k");
        ASSERT_TRUE(series.ok()) << series.status();
        const int64_t batches = WholeBatches(*series);
        ASSERT_GE(batches, 0);
        EXPECT_GE(batches, before);
        EXPECT_GE(batches, last);
        last = batches;
        auto latest = (*store)->LatestMetric(run, "k");
        if (latest.ok()) {
          EXPECT_EQ((latest->step + 1) % kBatch, 0);
        }
        ++reads[static_cast<size_t>(r)];
      }
    });
  }
  writer.join();
  for (auto& t : readers) t.join();
  EXPECT_GT(reads[0], 0);
  EXPECT_GT(reads[1], 0);
  auto store = MetricsStore::Open(path);
  ASSERT_TRUE(store.ok());
  EXPECT_EQ(WholeBatches((*store)->QueryMetrics(run, "k").value()), kBatches);
}

}  // namespace
}  // namespace cosafe::store
