// Faults of the metrics store as its clients see them (issue 9):
// - the store's server stopped and started again on the same port and
//   database (in process), and the cosafe-metrics-store binary killed with
//   SIGKILL and started again, while a GrpcMetricsClient streams metric
//   points and episodes: afterwards every point and episode is in the
//   database exactly once, a checkpoint artifact committed before the kill
//   and one sent while the store was down are both there, and the client
//   reports nothing undelivered;
// - a read-only database (opened read-only, and a write-protected 0444
//   file served by the binary as an unprivileged user) and a full disk
//   (SQLite max_page_count, as tests/libs/store/store_fault_test.cc): the
//   client gets an error naming the cause, the store keeps everything it
//   had and still answers queries, and the client reports exactly how many
//   points it could not deliver once its (small) budget ran out.
// The measured downtimes and retry counts are printed for
// docs/RELIABILITY_METRICS.md.
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <future>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/metrics_store/grpc_metrics_client.h"
#include "services/metrics_store/metrics_reader.h"
#include "tests/libs/store/store_test_util.h"
#include "tests/services/metrics_store/metrics_store_fault_util.h"

extern char** environ;

namespace cosafe::services {
namespace {

using ::testing::HasSubstr;
using fault_test::CheckExactlyOnce;
using fault_test::Points;
using fault_test::RestartableStore;
using fault_test::UnusedPort;
using Clock = std::chrono::steady_clock;

double MsBetween(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

GrpcMetricsClientOptions ClientOptions(const std::string& target, int64_t budget_ms) {
  GrpcMetricsClientOptions o;
  o.target = target;
  o.call_deadline_ms = 5000;
  o.initial_retry_backoff_ms = 50;
  o.max_retry_backoff_ms = 500;
  o.max_reconnect_backoff_ms = 200;
  o.retry_budget_ms = budget_ms;
  return o;
}

// Streams batches of two keys ("loss", "cost"; `per_batch` steps each) and
// one episode per batch, every `period`, until stopped; remembers how many
// steps of each key and how many episodes it enqueued.
class Streamer {
 public:
  Streamer(GrpcMetricsClient* client, std::string run, int64_t per_batch,
           std::chrono::milliseconds period)
      : client_(client), run_(std::move(run)), per_batch_(per_batch), period_(period) {
    thread_ = std::thread([this] { Loop(); });
  }
  ~Streamer() { Stop(); }
  void Stop() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
  }
  int64_t steps() const { return steps_; }
  int64_t episodes() const { return episodes_; }
  int64_t refused() const { return refused_; }

 private:
  void Loop() {
    while (!stop_) {
      std::vector<store::MetricPoint> points = Points("loss", steps_, per_batch_);
      for (store::MetricPoint& p : Points("cost", steps_, per_batch_)) points.push_back(p);
      if (client_->LogMetricsAsync(run_, std::move(points)).ok()) {
        steps_ += per_batch_;
      } else {
        ++refused_;
      }
      store::EpisodeRecord e;
      e.episode = episodes_;
      e.step = steps_;
      e.episode_return = static_cast<double>(episodes_);
      e.length = per_batch_;
      if (client_->LogEpisodesAsync(run_, {e}).ok()) ++episodes_;
      std::this_thread::sleep_for(period_);
    }
  }

  GrpcMetricsClient* const client_;
  const std::string run_;
  const int64_t per_batch_;
  const std::chrono::milliseconds period_;
  std::atomic<bool> stop_{false};
  std::atomic<int64_t> steps_{0};
  std::atomic<int64_t> episodes_{0};
  std::atomic<int64_t> refused_{0};
  std::thread thread_;
};

// "" when the run has exactly episodes 0..n-1 once each.
std::string CheckEpisodes(store::MetricsStore& store, const std::string& run, int64_t n) {
  auto episodes = store.GetEpisodes(run, store::EpisodePhase::kTrain);
  if (!episodes.ok()) return episodes.status().ToString();
  if (static_cast<int64_t>(episodes->size()) != n) {
    return absl::StrCat(episodes->size(), " episodes, expected ", n);
  }
  for (int64_t i = 0; i < n; ++i) {
    if ((*episodes)[static_cast<size_t>(i)].episode != i) return absl::StrCat("episode ", i, " missing");
  }
  return "";
}

// Waits until the client has had `n` more points acknowledged than `from`.
bool WaitForProgress(GrpcMetricsClient& client, int64_t from, int64_t n,
                     std::chrono::seconds timeout) {
  const auto deadline = Clock::now() + timeout;
  while (Clock::now() < deadline) {
    if (client.delivery_stats().points_sent >= from + n) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return false;
}

TEST(MetricsStoreFaultTest, StreamingSurvivesAnInProcessRestartExactlyOnce) {
  store::testing::TempDir dir;
  RestartableStore server(dir.File("restart.db"), UnusedPort());
  ASSERT_TRUE(server.Start().ok());
  auto client = GrpcMetricsClient::Create(ClientOptions(server.address(), 60000));
  ASSERT_TRUE(client.ok()) << client.status();
  auto run = (*client)->CreateRun("fault", "restart", "", 1);
  ASSERT_TRUE(run.ok()) << run.status();

  Streamer streamer(client->get(), *run, 50, std::chrono::milliseconds(5));
  ASSERT_TRUE(WaitForProgress(**client, 0, 2000, std::chrono::seconds(20)));
  const auto down = Clock::now();
  server.Stop();  // server and service: the database is closed
  std::this_thread::sleep_for(std::chrono::milliseconds(1000));
  ASSERT_TRUE(server.Start().ok());
  const auto up = Clock::now();
  const int64_t before = (*client)->delivery_stats().points_sent;
  ASSERT_TRUE(WaitForProgress(**client, before, 1, std::chrono::seconds(20)));
  const auto resumed = Clock::now();
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  streamer.Stop();
  EXPECT_TRUE((*client)->Flush().ok());

  const DeliveryStats stats = (*client)->delivery_stats();
  EXPECT_EQ(stats.points_undelivered, 0);
  EXPECT_EQ(stats.episodes_undelivered, 0);
  EXPECT_EQ(stats.points_sent, 2 * streamer.steps());
  EXPECT_EQ(stats.episodes_sent, streamer.episodes());
  EXPECT_GT(stats.retries, 0);
  EXPECT_EQ(streamer.refused(), 0);
  EXPECT_EQ(CheckExactlyOnce(server.store(), *run,
                             {{"loss", streamer.steps()}, {"cost", streamer.steps()}}),
            "");
  EXPECT_EQ(CheckEpisodes(server.store(), *run, streamer.episodes()), "");
  std::printf("[metrics-store fault] in-process restart: down %.0f ms, first delivery %.0f ms "
              "after the restart, %lld points + %lld episodes, %lld retries, 0 undelivered\n",
              MsBetween(down, up), MsBetween(up, resumed),
              static_cast<long long>(stats.points_sent),
              static_cast<long long>(stats.episodes_sent), static_cast<long long>(stats.retries));
}

// The cosafe-metrics-store binary as a child process.
class StoreProcess {
 public:
  // Starts the binary on `db` and `port`, as `uid` when >= 0.
  bool Start(const std::string& db, int port, const std::string& log, int uid = -1) {
    const std::string listen = "127.0.0.1:" + std::to_string(port);
    std::vector<std::string> args = {COSAFE_METRICS_STORE_BIN, "--db", db, "--listen", listen};
    std::vector<char*> argv;
    for (std::string& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    if (uid >= 0) {
      // fork + exec: setuid between them (the child runs nothing else).
      pid_ = ::fork();
      if (pid_ == 0) {
        const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0666);
        if (fd >= 0) {
          ::dup2(fd, 1);
          ::dup2(fd, 2);
        }
        if (::setgid(static_cast<gid_t>(uid)) != 0 || ::setuid(static_cast<uid_t>(uid)) != 0) {
          ::_exit(90);
        }
        ::execv(argv[0], argv.data());
        ::_exit(91);
      }
      return pid_ > 0;
    }
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 1, log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    posix_spawn_file_actions_adddup2(&actions, 1, 2);
    const int rc = ::posix_spawn(&pid_, argv[0], &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    return rc == 0;
  }
  // SIGKILL (no chance to flush or close anything) and reap.
  void Kill() { Signal(SIGKILL); }
  void Terminate() { Signal(SIGTERM); }
  ~StoreProcess() { Kill(); }

 private:
  void Signal(int signal) {
    if (pid_ <= 0) return;
    ::kill(pid_, signal);
    int status = 0;
    ::waitpid(pid_, &status, 0);
    pid_ = -1;
  }
  pid_t pid_ = -1;
};

TEST(MetricsStoreFaultTest, StreamingSurvivesKillDashNineOfTheBinaryExactlyOnce) {
  store::testing::TempDir dir;
  const std::string db = dir.File("kill.db");
  const std::string log = dir.File("store.log");
  const int port = UnusedPort();
  StoreProcess process;
  ASSERT_TRUE(process.Start(db, port, log));
  auto client = GrpcMetricsClient::Create(ClientOptions("127.0.0.1:" + std::to_string(port), 60000));
  ASSERT_TRUE(client.ok()) << client.status();
  auto run = (*client)->CreateRun("fault", "kill", "", 1);  // waits for the binary to listen
  ASSERT_TRUE(run.ok()) << run.status();

  Streamer streamer(client->get(), *run, 50, std::chrono::milliseconds(5));
  ASSERT_TRUE(WaitForProgress(**client, 0, 2000, std::chrono::seconds(20)));
  // A checkpoint committed before the kill, and one sent while the store is down.
  const std::string ckpt1(64 << 10, 'a');
  const std::string ckpt2(96 << 10, 'b');
  ASSERT_TRUE((*client)->PutArtifact(*run, "ckpt-1", "application/octet-stream", ckpt1).ok());
  const auto killed = Clock::now();
  process.Kill();
  auto late_ckpt = std::async(std::launch::async, [&] {
    return (*client)->PutArtifact(*run, "ckpt-2", "application/octet-stream", ckpt2);
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  const int64_t before = (*client)->delivery_stats().points_sent;
  ASSERT_TRUE(process.Start(db, port, log));
  const auto restarted = Clock::now();
  ASSERT_TRUE(WaitForProgress(**client, before, 1, std::chrono::seconds(30)));
  const auto resumed = Clock::now();
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  streamer.Stop();
  EXPECT_TRUE((*client)->Flush().ok());
  EXPECT_TRUE(late_ckpt.get().ok());
  const DeliveryStats stats = (*client)->delivery_stats();
  process.Terminate();

  EXPECT_EQ(stats.points_undelivered, 0);
  EXPECT_EQ(stats.episodes_undelivered, 0);
  EXPECT_EQ(stats.points_sent, 2 * streamer.steps());
  EXPECT_GT(stats.retries, 0);
  auto store = store::MetricsStore::Open(db);
  ASSERT_TRUE(store.ok()) << store.status();
  EXPECT_EQ(CheckExactlyOnce(**store, *run,
                             {{"loss", streamer.steps()}, {"cost", streamer.steps()}}),
            "");
  EXPECT_EQ(CheckEpisodes(**store, *run, streamer.episodes()), "");
  auto artifacts = (*store)->ListArtifacts(*run);
  ASSERT_TRUE(artifacts.ok());
  EXPECT_EQ(artifacts->size(), 2U);
  EXPECT_EQ((*store)->GetArtifact(*run, "ckpt-1")->bytes, ckpt1);
  EXPECT_EQ((*store)->GetArtifact(*run, "ckpt-2")->bytes, ckpt2);
  std::printf("[metrics-store fault] kill -9: down %.0f ms (kill to restart), first delivery "
              "%.0f ms after the restart, %lld points + %lld episodes, %lld retries, "
              "0 undelivered\n",
              MsBetween(killed, restarted), MsBetween(restarted, resumed),
              static_cast<long long>(stats.points_sent),
              static_cast<long long>(stats.episodes_sent), static_cast<long long>(stats.retries));
}

// Waits until a server answers on `address` (a binary that was just started).
bool WaitForServing(const std::string& address) {
  auto reader = GrpcMetricsReader::Create(address, 1000);
  if (!reader.ok()) return false;
  const auto deadline = Clock::now() + std::chrono::seconds(20);
  while (Clock::now() < deadline) {
    if ((*reader)->ListExperiments().ok()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return false;
}

// Writes 1000 "loss" points through a client and returns the run.
std::string Populate(const std::string& address) {
  auto client = GrpcMetricsClient::Create(ClientOptions(address, 5000));
  EXPECT_TRUE(client.ok());
  if (!client.ok()) return "";
  auto run = (*client)->CreateRun("fault", "kept", "", 1);
  EXPECT_TRUE(run.ok()) << run.status();
  if (!run.ok()) return "";
  for (int b = 0; b < 10; ++b) EXPECT_TRUE((*client)->LogMetricsAsync(*run, Points("loss", b * 100, 100)).ok());
  EXPECT_TRUE((*client)->Flush().ok());
  return *run;
}

// The earlier points are still served over gRPC, the way the CLI reads them.
void ExpectKeptAndQueryable(const std::string& address, const std::string& run) {
  auto reader = GrpcMetricsReader::Create(address, 5000);
  ASSERT_TRUE(reader.ok());
  store::StepRange range;
  range.min_step = 100;
  range.max_step = 199;
  auto part = (*reader)->QueryMetrics(run, "loss", range);
  ASSERT_TRUE(part.ok()) << part.status();
  EXPECT_EQ(part->size(), 100U);
  auto all = (*reader)->QueryMetrics(run, "loss", {});
  ASSERT_TRUE(all.ok()) << all.status();
  EXPECT_EQ(all->size(), 1000U);
  auto latest = (*reader)->LatestMetric(run, "loss");
  ASSERT_TRUE(latest.ok()) << latest.status();
  EXPECT_EQ(latest->step, 999);
}

// Sends 3 batches of 100 points to a store that refuses them; the client
// retries within its 600 ms budget, then reports exactly those 300 points.
void ExpectRefusedAndCounted(const std::string& address, const std::string& run,
                             absl::StatusCode code, const std::string& cause) {
  auto client = GrpcMetricsClient::Create(ClientOptions(address, 600));
  ASSERT_TRUE(client.ok());
  for (int b = 0; b < 3; ++b) {
    ASSERT_TRUE((*client)->LogMetricsAsync(run, Points("late", b * 100, 100)).ok());
  }
  const auto start = Clock::now();
  const absl::Status flushed = (*client)->Flush();
  const double took = MsBetween(start, Clock::now());
  EXPECT_EQ(flushed.code(), code) << flushed;
  EXPECT_THAT(flushed.message(), HasSubstr(cause));
  EXPECT_THAT(flushed.message(), HasSubstr("300 points and 0 episodes could not be delivered"));
  EXPECT_LT(took, 5000);
  const DeliveryStats stats = (*client)->delivery_stats();
  EXPECT_EQ(stats.points_sent, 0);
  EXPECT_EQ(stats.points_undelivered, 300);
  EXPECT_GT(stats.retries, 0);
  EXPECT_THAT(std::string(stats.last_error.message()), HasSubstr(cause));
  std::printf("[metrics-store fault] %s: 300 points undelivered after %lld retries in %.0f ms; "
              "error: %s\n",
              cause.c_str(), static_cast<long long>(stats.retries), took,
              flushed.ToString().c_str());
}

TEST(MetricsStoreFaultTest, AReadOnlyStoreRefusesClearlyKeepsItsDataAndTheClientCounts) {
  store::testing::TempDir dir;
  const std::string db = dir.File("ro.db");
  RestartableStore server(db, UnusedPort());
  ASSERT_TRUE(server.Start().ok());
  const std::string run = Populate(server.address());
  ASSERT_FALSE(run.empty());
  server.Stop();
  server.store_options().read_only = true;
  ASSERT_TRUE(server.Start().ok());
  ExpectRefusedAndCounted(server.address(), run, absl::StatusCode::kFailedPrecondition,
                          "read-only");
  ExpectKeptAndQueryable(server.address(), run);
  EXPECT_EQ(server.store().QueryMetrics(run, "late")->size(), 0U);
}

TEST(MetricsStoreFaultTest, AWriteProtectedDatabaseFileServedByTheBinaryRefusesWrites) {
  store::testing::TempDir dir;
  const std::string db = dir.File("protected.db");
  std::string run;
  {
    RestartableStore server(db, UnusedPort());
    ASSERT_TRUE(server.Start().ok());
    run = Populate(server.address());
    ASSERT_FALSE(run.empty());
  }
  // The service's directory stays writable; only the file is protected.
  // Root ignores file modes, so the binary runs as nobody (65534).
  ASSERT_EQ(::chmod(dir.path().c_str(), 0777), 0);
  ASSERT_EQ(::chmod(db.c_str(), 0444), 0);
  std::error_code ec;
  for (const char* suffix : {"-wal", "-shm"}) std::filesystem::remove(db + suffix, ec);
  const int port = UnusedPort();
  StoreProcess process;
  ASSERT_TRUE(process.Start(db, port, dir.File("store.log"), ::geteuid() == 0 ? 65534 : -1));
  const std::string address = "127.0.0.1:" + std::to_string(port);
  ASSERT_TRUE(WaitForServing(address)) << "see " << dir.File("store.log");
  ExpectRefusedAndCounted(address, run, absl::StatusCode::kFailedPrecondition, "read-only");
  ExpectKeptAndQueryable(address, run);
  process.Terminate();
  ::chmod(db.c_str(), 0644);
}

TEST(MetricsStoreFaultTest, AFullDiskRefusesClearlyKeepsItsDataAndTheClientCounts) {
  store::testing::TempDir dir;
  const std::string db = dir.File("full.db");
  RestartableStore server(db, UnusedPort());
  ASSERT_TRUE(server.Start().ok());
  const std::string run = Populate(server.address());
  ASSERT_FALSE(run.empty());
  server.Stop();
  int64_t pages = 0;
  {
    auto file = store::Database::Open(db);
    ASSERT_TRUE(file.ok());
    pages = file->PragmaInt("page_count").value();
  }
  // Room for a page or two, not for 100000 points.
  server.store_options().max_page_count = pages + 2;
  ASSERT_TRUE(server.Start().ok());
  auto client = GrpcMetricsClient::Create(ClientOptions(server.address(), 600));
  ASSERT_TRUE(client.ok());
  ASSERT_TRUE((*client)->LogMetricsAsync(run, Points("big", 0, 100000)).ok());
  const absl::Status flushed = (*client)->Flush();
  EXPECT_EQ(flushed.code(), absl::StatusCode::kResourceExhausted) << flushed;
  EXPECT_THAT(flushed.message(), HasSubstr("full"));
  EXPECT_THAT(flushed.message(), HasSubstr("100000 points and 0 episodes could not be delivered"));
  const DeliveryStats stats = (*client)->delivery_stats();
  EXPECT_EQ(stats.points_undelivered, 100000);
  EXPECT_EQ(stats.points_sent, 0);
  EXPECT_GT(stats.retries, 0);
  std::printf("[metrics-store fault] full disk: 100000 points undelivered after %lld retries; "
              "error: %s\n",
              static_cast<long long>(stats.retries), flushed.ToString().c_str());
  ExpectKeptAndQueryable(server.address(), run);
  EXPECT_EQ(server.store().QueryMetrics(run, "big")->size(), 0U);
  // Still serving writes that fit.
  ASSERT_TRUE((*client)->LogMetricsAsync(run, Points("small", 0, 3)).ok());
  EXPECT_TRUE((*client)->Flush().ok());
  EXPECT_EQ(server.store().QueryMetrics(run, "small")->size(), 3U);
}

}  // namespace
}  // namespace cosafe::services
