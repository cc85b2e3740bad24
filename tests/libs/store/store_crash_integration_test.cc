// Crash safety: a child process writes metric batches (one transaction
// each) in a loop and reports each commit through a pipe; the parent
// SIGKILLs it in the middle of a write, several times over the same file.
// After reopening, every batch the child reported committed is present in
// full and no batch is partial (each has 0 or N points).
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <map>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "libs/store/metrics_store.h"
#include "tests/libs/store/store_test_util.h"

namespace cosafe::store {
namespace {

using testing::TempDir;

constexpr int64_t kPointsPerBatch = 20000;

enum Kind : int32_t { kBegin = 1, kCommitted = 2, kError = 3 };
struct Message {
  int32_t kind;
  int32_t batch;
};

double ValueAt(int64_t step) { return static_cast<double>(step) * 0.5 - 3.0; }

bool WriteAll(int fd, const Message& m) {
  const char* p = reinterpret_cast<const char*>(&m);
  size_t left = sizeof(m);
  while (left > 0) {
    const ssize_t n = ::write(fd, p, left);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return false;
    p += n;
    left -= static_cast<size_t>(n);
  }
  return true;
}

// 1 = got a message, 0 = EOF, -1 = error.
int ReadMessage(int fd, Message* m) {
  char* p = reinterpret_cast<char*>(m);
  size_t got = 0;
  while (got < sizeof(*m)) {
    const ssize_t n = ::read(fd, p + got, sizeof(*m) - got);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) return -1;
    if (n == 0) return got == 0 ? 0 : -1;
    got += static_cast<size_t>(n);
  }
  return 1;
}

// The child: never returns.
[[noreturn]] void WriterChild(const std::string& path, const std::string& run, int first_batch,
                              int fd) {
  auto store = MetricsStore::Open(path);
  if (!store.ok()) {
    WriteAll(fd, {kError, -1});
    ::_exit(2);
  }
  std::vector<MetricPoint> points(static_cast<size_t>(kPointsPerBatch));
  for (int b = first_batch;; ++b) {
    for (int64_t i = 0; i < kPointsPerBatch; ++i) {
      const int64_t step = b * kPointsPerBatch + i;
      points[static_cast<size_t>(i)] = {"k", step, step, ValueAt(step)};
    }
    if (!WriteAll(fd, {kBegin, b})) ::_exit(4);
    if (!(*store)->LogMetrics(run, points).ok()) {
      WriteAll(fd, {kError, b});
      ::_exit(3);
    }
    if (!WriteAll(fd, {kCommitted, b})) ::_exit(4);
  }
}

TEST(StoreCrashIntegrationTest, KilledWriterLeavesOnlyWholeCommittedBatches) {
  TempDir dir;
  const std::string path = dir.File("crash.db");
  std::string run;
  {
    auto store = MetricsStore::Open(path);
    ASSERT_TRUE(store.ok()) << store.status();
    const int64_t exp = (*store)->CreateExperiment("crash").value();
    run = (*store)->CreateRun(exp, "r", "", 0).value();
  }

  core::RandomStream rng(2024);
  std::set<int> committed;  // reported by a child after its COMMIT returned
  int next_batch = 0;
  int kills_mid_write = 0;
  constexpr int kRounds = 5;
  for (int round = 0; round < kRounds; ++round) {
    int fds[2];
    ASSERT_EQ(::pipe(fds), 0);
    const pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      ::close(fds[0]);
      WriterChild(path, run, next_batch, fds[1]);
    }
    ::close(fds[1]);
    // Let a few batches commit, then kill at a random moment inside the
    // next write transaction.
    int commits_this_round = 0;
    int in_flight = -1;
    Message m{};
    while (true) {
      const int r = ReadMessage(fds[0], &m);
      ASSERT_EQ(r, 1) << "child ended early (round " << round << ")";
      ASSERT_NE(m.kind, kError) << "child failed writing batch " << m.batch;
      if (m.kind == kCommitted) {
        committed.insert(m.batch);
        ++commits_this_round;
      } else if (m.kind == kBegin) {
        in_flight = m.batch;
        if (commits_this_round >= 3) break;
      }
    }
    std::this_thread::sleep_for(std::chrono::microseconds(rng.UniformInt(10000)));
    ASSERT_EQ(::kill(pid, SIGKILL), 0);
    int status = 0;
    ASSERT_EQ(::waitpid(pid, &status, 0), pid);
    EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);
    // Drain what the child managed to report before it died.
    int last_begun = in_flight;
    while (ReadMessage(fds[0], &m) == 1) {
      if (m.kind == kCommitted) committed.insert(m.batch);
      if (m.kind == kBegin) last_begun = m.batch;
    }
    ::close(fds[0]);
    next_batch = last_begun + 1;

    // Reopen after every kill: the file must be consistent each time.
    auto store = MetricsStore::Open(path);
    ASSERT_TRUE(store.ok()) << store.status();
    auto series = (*store)->QueryMetrics(run, "k");
    ASSERT_TRUE(series.ok()) << series.status();
    std::map<int64_t, int64_t> per_batch;
    for (size_t i = 0; i < series->size(); ++i) {
      const int64_t step = series->steps[i];
      ASSERT_EQ(series->values[i], ValueAt(step)) << "step " << step;
      ASSERT_EQ(series->timestamps_ms[i], step);
      ++per_batch[step / kPointsPerBatch];
    }
    for (const auto& [batch, count] : per_batch) {
      EXPECT_EQ(count, kPointsPerBatch)
          << "batch " << batch << " is partial (round " << round << ")";
    }
    // The last batch begun is absent: the kill hit its transaction.
    if (per_batch.count(last_begun) == 0) ++kills_mid_write;
    for (int b : committed) {
      EXPECT_EQ(per_batch.count(b), 1U)
          << "committed batch " << b << " lost (round " << round << ")";
    }
    for (const auto& [batch, count] : per_batch) {
      // Only a reported batch or the one in flight at the kill may exist.
      EXPECT_TRUE(committed.count(static_cast<int>(batch)) == 1 || batch == last_begun)
          << "batch " << batch << " appeared from nowhere";
    }
  }
  // The kill landed inside a write transaction at least once (the in-flight
  // batch was then rolled back by recovery: checked above as "not partial").
  EXPECT_GE(kills_mid_write, 1);
  EXPECT_GE(committed.size(), static_cast<size_t>(3 * kRounds));

  auto db = Database::Open(path);
  ASSERT_TRUE(db.ok());
  auto check = Statement::Prepare(*db, "PRAGMA integrity_check");
  ASSERT_TRUE(check.ok());
  ASSERT_TRUE(check->Step().value());
  EXPECT_EQ(check->ColumnText(0), "ok");
  std::printf("crash test: %zu committed batches of %lld points, %d of %d kills mid-write\n",
              committed.size(), static_cast<long long>(kPointsPerBatch), kills_mid_write, kRounds);
}

}  // namespace
}  // namespace cosafe::store
