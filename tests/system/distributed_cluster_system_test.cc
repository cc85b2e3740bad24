// Distributed mode end to end: deploy/local/cosafe-local-cluster starts the
// cluster as plain processes (metrics store, learner, policy server, safety
// filter, env-sims; each its own process, loopback DDS profile, gRPC on
// 127.0.0.1) inside this test's loopback-only network namespace, and the
// quickstart is submitted over gRPC with `cosafe submit --server`.
//
//  * Mixed vendors, two env-sims: env-sims, filter and learner on Fast DDS,
//    the policy server on Cyclone DDS; the run finishes and stores the same
//    metric keys and artifacts as the same experiment run embedded
//    (`cosafe run`), and both env-sims stepped it.
//  * Cyclone DDS only: the policy server is killed (SIGKILL) mid-run and
//    started again on its port; the learner configures it again, it picks
//    up the newest weights from the transient-local PolicyUpdate topic, and
//    the run finishes.
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <thread>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/store/metrics_store.h"

namespace {

using ::testing::HasSubstr;

struct Result {
  int exit_code = -1;
  std::string output;
};

Result Shell(const std::string& command) {
  Result r;
  FILE* pipe = popen((command + " 2>&1").c_str(), "r");
  if (pipe == nullptr) return r;
  std::array<char, 4096> buf{};
  size_t n = 0;
  while ((n = fread(buf.data(), 1, buf.size(), pipe)) > 0) r.output.append(buf.data(), n);
  const int status = pclose(pipe);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

std::string Launcher() { return std::string(COSAFE_SOURCE_DIR) + "/deploy/local/cosafe-local-cluster"; }

std::string ReadFile(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// The metric keys and artifact names of the only run in `db`.
struct RunKinds {
  std::string run_id;
  std::string status;
  std::set<std::string> keys;
  std::set<std::string> artifacts;
  double filtered_safety = -1.0;
};

RunKinds KindsOf(const std::string& db) {
  RunKinds k;
  auto store = cosafe::store::MetricsStore::Open(db);
  if (!store.ok()) return k;
  auto runs = (*store)->ListRuns({});
  if (!runs.ok() || runs->empty()) return k;
  k.run_id = runs->front().run_id;
  k.status = std::string(cosafe::store::RunStatusName(runs->front().status));
  auto keys = (*store)->MetricKeys(k.run_id);
  if (keys.ok()) k.keys.insert(keys->begin(), keys->end());
  auto artifacts = (*store)->ListArtifacts(k.run_id);
  if (artifacts.ok()) {
    for (const auto& a : *artifacts) k.artifacts.insert(a.name);
  }
  auto p = (*store)->LatestMetric(k.run_id, "eval/filtered/safety_rate");
  if (p.ok()) k.filtered_safety = p->value;
  return k;
}

class DistributedClusterTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("cosafe_distributed_" + std::to_string(::getpid()) + "_" +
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
  // Starts the cluster; returns the learner's address.
  std::string Start(const std::string& flags, int base_port) {
    const Result start = Shell(Launcher() + " start --bin-dir " + COSAFE_BUILD_DIR +
                               " --workdir " + dir_.string() + " --base-port " +
                               std::to_string(base_port) + " " + flags);
    std::fprintf(stderr, "%s\n", start.output.c_str());
    EXPECT_EQ(start.exit_code, 0) << start.output;
    started_ = start.exit_code == 0;
    return "127.0.0.1:" + std::to_string(base_port);
  }
  std::string Log(const std::string& name) { return ReadFile(dir_ / "logs" / (name + ".log")); }

  std::filesystem::path dir_;
  bool started_ = false;
};

TEST_F(DistributedClusterTest, MixedVendorsTwoEnvSimsStoreWhatEmbeddedStores) {
  const std::string learner = Start("--transport mixed --env-sims 2", 51051);
  ASSERT_TRUE(started_);
  const std::string experiment = std::string(COSAFE_SOURCE_DIR) + "/examples/quickstart.yaml";
  const auto t0 = std::chrono::steady_clock::now();
  const Result submit = Shell(std::string(COSAFE_BINARY) + " submit " + experiment +
                              " --variant quick --watch --server " + learner);
  const double distributed_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::fprintf(stderr, "%s\n", submit.output.c_str());
  ASSERT_EQ(submit.exit_code, 0) << submit.output << Log("learner");
  EXPECT_THAT(submit.output, HasSubstr("RUN_STATUS_FINISHED"));

  // The same experiment embedded, for the kinds of results.
  const std::string embedded_db = (dir_ / "embedded.db").string();
  const auto t1 = std::chrono::steady_clock::now();
  const Result run = Shell(std::string(COSAFE_BINARY) + " run " + experiment +
                           " --variant quick --no-report --db " + embedded_db);
  const double embedded_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
  ASSERT_EQ(run.exit_code, 0) << run.output;
  std::fprintf(stderr, "quick variant: distributed %.1f s, embedded %.1f s\n", distributed_s,
               embedded_s);

  const RunKinds remote = KindsOf((dir_ / "cosafe.db").string());
  const RunKinds local = KindsOf(embedded_db);
  ASSERT_FALSE(remote.run_id.empty()) << "no run in the cluster's metrics store";
  EXPECT_EQ(remote.status, "FINISHED");
  EXPECT_EQ(remote.keys, local.keys);
  EXPECT_EQ(remote.artifacts, local.artifacts);
  EXPECT_GT(remote.keys.size(), 20u);
  EXPECT_TRUE(remote.artifacts.count("value_grid.csv"));
  EXPECT_GE(remote.filtered_safety, 0.0);

  // The CLI reads the same run from the remote store.
  const Result show =
      Shell(std::string(COSAFE_BINARY) + " show " + remote.run_id + " --server 127.0.0.1:51052");
  EXPECT_EQ(show.exit_code, 0) << show.output;
  EXPECT_THAT(show.output, HasSubstr("eval/filtered/safety_rate"));

  // Both env-sims stepped the run: the learner logs each one's transitions
  // when it stops the run (3000 steps of 4 envs split 2 + 2).
  const std::string learner_log = Log("learner");
  EXPECT_THAT(learner_log, HasSubstr("2 env-sim(s)"));
  for (int k = 0; k < 2; ++k) {
    const std::regex stepped("env_id " + std::to_string(k) + " at [0-9.:]+ stepped ([0-9]+) transitions");
    std::smatch m;
    ASSERT_TRUE(std::regex_search(learner_log, m, stepped)) << learner_log;
    EXPECT_GE(std::stoll(m[1].str()), 1500) << "env_id " << k;
  }
}

TEST_F(DistributedClusterTest, KilledPolicyServerIsRestartedAndTheRunContinues) {
  const std::string learner = Start("--transport cyclonedds", 52051);
  ASSERT_TRUE(started_);
  const std::string experiment = std::string(COSAFE_SOURCE_DIR) + "/examples/quickstart.yaml";
  const std::string submit_out = (dir_ / "submit.out").string();
  // A longer run, followed in the background.
  const std::string submit_cmd = std::string(COSAFE_BINARY) + " submit " + experiment +
                                 " --variant quick --set budget.total_steps=12000 --watch "
                                 "--server " + learner + " > " + submit_out + " 2>&1";
  std::thread submit([&] { (void)Shell(submit_cmd); });
  // Wait until training runs (the learner publishes weights as it trains).
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (std::chrono::steady_clock::now() < until &&
         ReadFile(submit_out).find("train") == std::string::npos) {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  std::this_thread::sleep_for(std::chrono::seconds(2));
  const Result restart =
      Shell(Launcher() + " restart policy-server --workdir " + dir_.string());
  std::fprintf(stderr, "%s\n", restart.output.c_str());
  EXPECT_EQ(restart.exit_code, 0) << restart.output;
  submit.join();
  const std::string out = ReadFile(submit_out);
  std::fprintf(stderr, "%s\n", out.c_str());
  EXPECT_THAT(out, HasSubstr("RUN_STATUS_FINISHED")) << Log("learner");
  EXPECT_THAT(Log("learner"), HasSubstr("configured again"));
  const RunKinds remote = KindsOf((dir_ / "cosafe.db").string());
  EXPECT_EQ(remote.status, "FINISHED");
}

}  // namespace
