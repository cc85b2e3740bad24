// Faults of the distributed cluster (issue 9): deploy/local/cosafe-local-cluster
// starts one process per service inside this test's loopback-only network
// namespace; during a training run submitted over gRPC one service is
// killed with SIGKILL and started again (`restart NAME`), or the whole
// cluster is stopped with SIGTERM.
//
//  * env-sim (alone, or one of two), safety-filter, metrics-store killed:
//    the run continues and FINISHES; its training metrics have a point at
//    every logging step from the first to the last and its training
//    episodes are numbered without a gap (nothing lost; the store's keys (run, key, step) and
//    (run, phase, episode) make a resent write replace, never duplicate).
//  * learner killed: the restarted learner marks the run it left RUNNING as
//    FAILED with the reason, keeps what was stored, and the cluster runs the
//    next experiment to the end.
//  * SIGTERM: every process exits 0, the running run is CANCELLED with its
//    reason, the database passes integrity_check with no WAL left behind,
//    and no shared-memory segment is left in /dev/shm.
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <string>
#include <thread>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/store/metrics_store.h"
#include "tests/support/run_command.h"
#include "libs/store/sqlite.h"

namespace {

using ::testing::HasSubstr;

using Result = cosafe::testing::CommandResult;

Result Shell(const std::string& command) { return cosafe::testing::RunCommand(command); }

std::string Launcher() { return std::string(COSAFE_SOURCE_DIR) + "/deploy/local/cosafe-local-cluster"; }
std::string Quickstart() { return std::string(COSAFE_SOURCE_DIR) + "/examples/quickstart.yaml"; }

std::string ReadFile(const std::filesystem::path& p) {
  return cosafe::testing::ReadTextFile(p.string());
}

// The DDS shared-memory segments and locks in /dev/shm (Fast DDS
// fastrtps_* / sem.fastrtps_* / fast_datasharing*, Cyclone/iceoryx iceoryx*
// and cyclone*). /dev/shm is shared with tests running beside this one, so
// only names of this kind count.
std::set<std::string> ShmEntries() {
  std::set<std::string> names;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator("/dev/shm", ec)) {
    const std::string name = e.path().filename().string();
    for (const char* prefix : {"fastrtps", "sem.fastrtps", "fast_datasharing", "iceoryx", "cyclone"}) {
      if (name.rfind(prefix, 0) == 0) names.insert(name);
    }
  }
  return names;
}

// What the store holds of one run, and whether anything is missing.
struct StoredRun {
  cosafe::store::RunRecord record;
  int64_t train_points = 0;      // train/mean_return points
  int64_t first_train_step = -1;
  int64_t last_train_step = -1;
  std::string metric_gaps;       // "" = a point at every logging step
  int64_t train_episodes = 0;
  std::string episode_gaps;      // "" = episodes 0..n-1
  double env_sim_restarts = 0.0;
};

constexpr int64_t kMetricsEvery = 1000;  // LearnerOptions::metrics_every_steps (default)

StoredRun ReadRun(const std::string& db, const std::string& run_id) {
  StoredRun out;
  cosafe::store::StoreOptions read_only;
  read_only.read_only = true;
  auto store = cosafe::store::MetricsStore::Open(db, read_only);
  EXPECT_TRUE(store.ok()) << store.status();
  if (!store.ok()) return out;
  auto run = (*store)->GetRun(run_id);
  EXPECT_TRUE(run.ok()) << run.status();
  if (!run.ok()) return out;
  out.record = *run;
  auto series = (*store)->QueryMetrics(run_id, "train/mean_return");
  if (series.ok() && !series->steps.empty()) {
    out.train_points = static_cast<int64_t>(series->steps.size());
    out.first_train_step = series->steps.front();
    out.last_train_step = series->steps.back();
    for (size_t i = 1; i < series->steps.size(); ++i) {
      // Logged at the first vector step at or past each multiple of 1000.
      if (series->steps[i] / kMetricsEvery != series->steps[i - 1] / kMetricsEvery + 1) {
        absl::StrAppend(&out.metric_gaps, series->steps[i - 1], "->", series->steps[i], " ");
      }
    }
  }
  auto episodes = (*store)->GetEpisodes(run_id, cosafe::store::EpisodePhase::kTrain);
  if (episodes.ok()) {
    out.train_episodes = static_cast<int64_t>(episodes->size());
    for (size_t i = 0; i < episodes->size(); ++i) {
      if ((*episodes)[i].episode != static_cast<int64_t>(i)) {
        absl::StrAppend(&out.episode_gaps, "#", i, " is ", (*episodes)[i].episode, " ");
        break;
      }
    }
  }
  auto restarts = (*store)->LatestMetric(run_id, "pipeline/env_sim_restarts");
  if (restarts.ok()) out.env_sim_restarts = restarts->value;
  return out;
}

std::string OnlyRunId(const std::string& db) {
  cosafe::store::StoreOptions read_only;
  read_only.read_only = true;
  auto store = cosafe::store::MetricsStore::Open(db, read_only);
  if (!store.ok()) return "";
  auto runs = (*store)->ListRuns({});
  if (!runs.ok() || runs->empty()) return "";
  return runs->back().run_id;  // newest first: the oldest run
}

class ClusterFaultTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("cosafe_fault_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override {
    if (started_) {
      const Result stop = Shell(Launcher() + " stop --workdir " + dir_.string());
      std::fprintf(stderr, "%s\n", stop.output.c_str());
      EXPECT_EQ(stop.exit_code, 0) << stop.output;
    }
  }
  void Start(const std::string& flags, int base_port) {
    base_port_ = base_port;
    const Result start = Shell(Launcher() + " start --bin-dir " + COSAFE_BUILD_DIR +
                               " --workdir " + dir_.string() + " --base-port " +
                               std::to_string(base_port) + " " + flags);
    std::fprintf(stderr, "%s\n", start.output.c_str());
    ASSERT_EQ(start.exit_code, 0) << start.output;
    started_ = true;
  }
  std::string Learner() const { return "127.0.0.1:" + std::to_string(base_port_); }
  std::string Db() const { return (dir_ / "cosafe.db").string(); }
  std::string Log(const std::string& name) { return ReadFile(dir_ / "logs" / (name + ".log")); }
  std::string SubmitOut() const { return (dir_ / "submit.out").string(); }

  // `cosafe submit --watch` of the quickstart with `steps` training steps in
  // the background; returns once the run has logged two training-metric
  // points (past the random warm-up, so that there is something to lose).
  std::thread SubmitAndWaitForTraining(int64_t steps) {
    const std::string cmd = std::string(COSAFE_BINARY) + " submit " + Quickstart() +
                            " --variant quick --set budget.total_steps=" + std::to_string(steps) +
                            " --watch --server " + Learner() + " > " + SubmitOut() + " 2>&1";
    std::thread t([cmd] { (void)Shell(cmd); });
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(180);
    bool training = false;
    while (!training && std::chrono::steady_clock::now() < until) {
      const std::string id = std::filesystem::exists(Db()) ? OnlyRunId(Db()) : "";
      training = !id.empty() && ReadRun(Db(), id).train_points >= 2;
      if (!training) std::this_thread::sleep_for(std::chrono::milliseconds(500));
    }
    EXPECT_TRUE(training) << "the run did not log two training points within 180 s; the fault "
                             "would not land mid-training";
    return t;
  }
  // SIGKILL, `down_s` seconds down, started again.
  void Restart(const std::string& name, double down_s = 0.0) {
    const auto t0 = std::chrono::steady_clock::now();
    const Result restart = Shell(Launcher() + " restart " + name + " --workdir " + dir_.string() +
                                 " --down-for " + std::to_string(down_s));
    std::fprintf(stderr, "%s\nrestart of %s took %.2f s\n", restart.output.c_str(), name.c_str(),
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    EXPECT_EQ(restart.exit_code, 0) << restart.output;
  }
  // The run finished with every training point and episode stored once.
  StoredRun ExpectCompleteRun(int64_t steps) {
    const std::string id = OnlyRunId(Db());
    EXPECT_FALSE(id.empty()) << "no run in the cluster's store";
    const StoredRun run = ReadRun(Db(), id);
    EXPECT_EQ(run.record.status, cosafe::store::RunStatus::kFinished) << run.record.status_reason;
    EXPECT_EQ(run.metric_gaps, "") << "training points missing";
    EXPECT_GE(run.last_train_step, steps - kMetricsEvery);
    EXPECT_GE(run.train_points, steps / kMetricsEvery - 1);
    EXPECT_GT(run.train_episodes, 0);
    EXPECT_EQ(run.episode_gaps, "") << "training episodes missing";
    std::fprintf(stderr,
                 "run %s: %lld training points (steps %lld..%lld), %lld training episodes\n",
                 id.c_str(), static_cast<long long>(run.train_points),
                 static_cast<long long>(run.first_train_step),
                 static_cast<long long>(run.last_train_step),
                 static_cast<long long>(run.train_episodes));
    return run;
  }

  std::filesystem::path dir_;
  int base_port_ = 0;
  bool started_ = false;
};

constexpr int64_t kSteps = 12000;

TEST_F(ClusterFaultTest, KilledEnvSimIsStartedAgainAndTheRunFinishes) {
  Start("--transport fastdds", 53051);
  std::thread submit = SubmitAndWaitForTraining(kSteps);
  Restart("env-sim-0", 3.0);  // the learner finds it down, then idle
  submit.join();
  const std::string out = ReadFile(SubmitOut());
  std::fprintf(stderr, "%s\n", out.c_str());
  EXPECT_THAT(out, HasSubstr("RUN_STATUS_FINISHED")) << Log("learner");
  EXPECT_THAT(Log("learner"), HasSubstr("lost the run; started again at step"));
  const StoredRun run = ExpectCompleteRun(kSteps);
  EXPECT_GE(run.env_sim_restarts, 1.0);
}

// One of two env-sims dies while the other keeps stepping (its batches keep
// arriving, so only the joined steps stop): the dead one is still found and
// started again.
TEST_F(ClusterFaultTest, OneOfTwoEnvSimsKilledIsStartedAgainAndTheRunFinishes) {
  Start("--transport fastdds --env-sims 2", 53551);
  std::thread submit = SubmitAndWaitForTraining(kSteps);
  Restart("env-sim-1", 3.0);
  submit.join();
  const std::string out = ReadFile(SubmitOut());
  std::fprintf(stderr, "%s\n", out.c_str());
  EXPECT_THAT(out, HasSubstr("RUN_STATUS_FINISHED")) << Log("learner");
  EXPECT_THAT(Log("learner"), HasSubstr("env-sim env_id 1 lost the run; started again at step"));
  const StoredRun run = ExpectCompleteRun(kSteps);
  EXPECT_GE(run.env_sim_restarts, 1.0);
}

TEST_F(ClusterFaultTest, KilledSafetyFilterIsConfiguredAgainAndTheRunFinishes) {
  Start("--transport cyclonedds", 53151);
  std::thread submit = SubmitAndWaitForTraining(kSteps);
  Restart("safety-filter");
  submit.join();
  const std::string out = ReadFile(SubmitOut());
  std::fprintf(stderr, "%s\n", out.c_str());
  EXPECT_THAT(out, HasSubstr("RUN_STATUS_FINISHED")) << Log("learner");
  EXPECT_THAT(Log("learner"), HasSubstr("the safety filter at"));
  ExpectCompleteRun(kSteps);
}

TEST_F(ClusterFaultTest, KilledMetricsStoreLosesNoPoint) {
  Start("--transport fastdds", 53251);
  std::thread submit = SubmitAndWaitForTraining(kSteps);
  // Down for longer than two training-metric intervals (1000 steps at
  // ~300 steps/s): the learner's writes in between must be retried.
  Restart("metrics-store", 8.0);
  submit.join();
  const std::string out = ReadFile(SubmitOut());
  std::fprintf(stderr, "%s\n", out.c_str());
  EXPECT_THAT(out, HasSubstr("RUN_STATUS_FINISHED")) << Log("learner");
  ExpectCompleteRun(kSteps);
}

TEST_F(ClusterFaultTest, KilledLearnerLeavesItsRunFailedWithTheReason) {
  Start("--transport fastdds", 53351);
  std::thread submit = SubmitAndWaitForTraining(kSteps);
  Restart("learner");
  submit.join();  // the watch stream broke with the learner
  const std::string id = OnlyRunId(Db());
  ASSERT_FALSE(id.empty());
  const StoredRun orphan = ReadRun(Db(), id);
  EXPECT_EQ(orphan.record.status, cosafe::store::RunStatus::kFailed);
  EXPECT_THAT(orphan.record.status_reason, HasSubstr("stopped while the run was RUNNING"));
  EXPECT_GT(orphan.train_points, 0) << "what was stored before the crash is kept";
  EXPECT_EQ(orphan.metric_gaps, "");
  EXPECT_THAT(Log("learner"), HasSubstr("marked FAILED"));

  // The cluster (its services released the orphan) runs the next one.
  const Result next = Shell(std::string(COSAFE_BINARY) + " submit " + Quickstart() +
                            " --variant quick --watch --server " + Learner());
  std::fprintf(stderr, "%s\n", next.output.c_str());
  EXPECT_EQ(next.exit_code, 0) << next.output << Log("learner");
  EXPECT_THAT(next.output, HasSubstr("RUN_STATUS_FINISHED"));
}

TEST_F(ClusterFaultTest, SigtermStopsEveryServiceCleanly) {
  const std::set<std::string> shm_before = ShmEntries();
  Start("--transport mixed", 53451);
  std::thread submit = SubmitAndWaitForTraining(kSteps);
  const auto t0 = std::chrono::steady_clock::now();
  const Result stop = Shell(Launcher() + " stop --workdir " + dir_.string());
  const double stop_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  started_ = false;
  std::fprintf(stderr, "%s\nstop took %.2f s\n", stop.output.c_str(), stop_s);
  EXPECT_EQ(stop.exit_code, 0) << stop.output;
  EXPECT_THAT(stop.output, HasSubstr("stopped cleanly"));
  submit.join();
  // The metrics store checkpointed and removed its WAL when it closed (checked
  // before this test opens the file: a reader creates one again).
  EXPECT_FALSE(std::filesystem::exists(Db() + "-wal")) << "the WAL was not checkpointed";

  // The run's true status, with the metrics flushed before it.
  const std::string id = OnlyRunId(Db());
  ASSERT_FALSE(id.empty());
  const StoredRun run = ReadRun(Db(), id);
  EXPECT_EQ(run.record.status, cosafe::store::RunStatus::kCancelled) << run.record.status_reason;
  EXPECT_FALSE(run.record.status_reason.empty());
  EXPECT_GT(run.train_points, 0);
  EXPECT_EQ(run.metric_gaps, "");

  // SQLite closed properly: the file is consistent.
  cosafe::store::DatabaseOptions read_only;
  read_only.read_only = true;
  auto db = cosafe::store::Database::Open(Db(), read_only);
  ASSERT_TRUE(db.ok()) << db.status();
  auto check = cosafe::store::Statement::Prepare(*db, "PRAGMA integrity_check", "integrity");
  ASSERT_TRUE(check.ok()) << check.status();
  ASSERT_TRUE(check->Step().value_or(false));
  EXPECT_EQ(check->ColumnText(0), "ok");

  // DDS closed its entities: nothing new in /dev/shm.
  std::set<std::string> left;
  for (const std::string& name : ShmEntries()) {
    if (!shm_before.count(name)) left.insert(name);
  }
  EXPECT_TRUE(left.empty()) << "left in /dev/shm: " << *left.begin();
}

}  // namespace
