// Load of the distributed pipeline (issue 9): 8 env-sim processes with 64
// double integrators each (tests/system/data/load_eight_env_sims.yaml, 512
// instances) feed one learner over reliable Fast DDS for about 60 s
// (COSAFE_LOAD_SECONDS), in this test's loopback-only network namespace.
// A short calibration run measures the rate; the measured run's budget is
// that rate times the duration. No transition is lost: the learner's joiner
// fails the run on any gap in an env-sim's step sequence (DataLoss), the
// run FINISHES, and every env-sim stepped exactly its share of the budget
// (the learner logs each one's count when it stops the run). Steps/s are
// printed and stored (train/steps_per_second).
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/store/metrics_store.h"
#include "tests/support/run_command.h"

namespace {

using ::testing::HasSubstr;

using Result = cosafe::testing::CommandResult;

Result Shell(const std::string& command) { return cosafe::testing::RunCommand(command); }

std::string ReadFile(const std::filesystem::path& p) {
  return cosafe::testing::ReadTextFile(p.string());
}

constexpr int kEnvSims = 8;
constexpr int64_t kInstances = 512;  // 64 per env-sim

class ClusterLoadTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() / ("cosafe_load_" + std::to_string(::getpid()));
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
  static std::string Launcher() {
    return std::string(COSAFE_SOURCE_DIR) + "/deploy/local/cosafe-local-cluster";
  }
  // Submits the load experiment with `steps` and waits for it; returns the
  // CLI's output.
  Result Submit(int64_t steps, const std::string& name) {
    return Shell(std::string(COSAFE_BINARY) + " submit " + COSAFE_SOURCE_DIR +
                 "/tests/system/data/load_eight_env_sims.yaml --set budget.total_steps=" +
                 std::to_string(steps) + " --set name=" + name + " --watch --server " + learner_);
  }
  // The newest run: its id, train/steps_per_second at the end, training
  // seconds, and the longest wall-clock gap between two consecutive
  // training-metric points (a stall of the pipeline), in ms.
  struct Measured {
    std::string run_id;
    double rate = 0.0;
    double train_seconds = 0.0;
    int64_t longest_gap_ms = 0;
  };
  Measured Newest() {
    Measured m;
    cosafe::store::StoreOptions ro;
    ro.read_only = true;
    auto store = cosafe::store::MetricsStore::Open((dir_ / "cosafe.db").string(), ro);
    if (!store.ok()) return m;
    auto runs = (*store)->ListRuns({});
    if (!runs.ok() || runs->empty()) return m;
    m.run_id = runs->front().run_id;
    auto rate = (*store)->LatestMetric(m.run_id, "train/steps_per_second");
    if (rate.ok()) m.rate = rate->value;
    auto train = (*store)->LatestMetric(m.run_id, "time/train_seconds");
    if (train.ok()) m.train_seconds = train->value;
    auto series = (*store)->QueryMetrics(m.run_id, "train/steps_per_second");
    if (series.ok()) {
      for (size_t i = 1; i < series->timestamps_ms.size(); ++i) {
        m.longest_gap_ms =
            std::max(m.longest_gap_ms, series->timestamps_ms[i] - series->timestamps_ms[i - 1]);
      }
    }
    return m;
  }

  std::filesystem::path dir_;
  std::string learner_;
  bool started_ = false;
};

TEST_F(ClusterLoadTest, EightEnvSimsFeedOneLearnerWithoutLosingATransition) {
  const char* env_seconds = std::getenv("COSAFE_LOAD_SECONDS");
  const double seconds = env_seconds != nullptr ? std::atof(env_seconds) : 60.0;
  ASSERT_GT(seconds, 0.0) << "COSAFE_LOAD_SECONDS";
  const int base_port = 54051;
  const Result start = Shell(Launcher() + " start --bin-dir " + COSAFE_BUILD_DIR + " --workdir " +
                             dir_.string() + " --base-port " + std::to_string(base_port) +
                             " --transport fastdds --env-sims " + std::to_string(kEnvSims));
  std::fprintf(stderr, "%s\n", start.output.c_str());
  ASSERT_EQ(start.exit_code, 0) << start.output;
  started_ = true;
  learner_ = "127.0.0.1:" + std::to_string(base_port);

  // Calibration: 400 vector steps (past the first episode ends, at 200).
  const Result calibration = Submit(400 * kInstances, "load_calibration");
  ASSERT_EQ(calibration.exit_code, 0) << calibration.output;
  const Measured calibrated = Newest();
  ASSERT_GT(calibrated.train_seconds, 0.0);
  const double calibrated_rate = 400.0 * kInstances / calibrated.train_seconds;
  const int64_t vector_steps =
      std::max<int64_t>(200, static_cast<int64_t>(calibrated_rate * seconds / kInstances));
  const int64_t steps = vector_steps * kInstances;
  std::fprintf(stderr,
               "calibration: %.0f steps/s (longest stall %lld ms); measured run: %lld steps "
               "(%.0f s)\n",
               calibrated_rate, static_cast<long long>(calibrated.longest_gap_ms),
               static_cast<long long>(steps), seconds);

  const auto t0 = std::chrono::steady_clock::now();
  const Result run = Submit(steps, "load_measured");
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const std::string learner_log = ReadFile(dir_ / "logs" / "learner.log");
  ASSERT_EQ(run.exit_code, 0) << run.output << learner_log;
  EXPECT_THAT(run.output, HasSubstr("RUN_STATUS_FINISHED"));
  const Measured measured = Newest();
  const std::string& run_id = measured.run_id;
  ASSERT_FALSE(run_id.empty());

  // Every env-sim stepped its share: 64 instances x vector_steps.
  int64_t total = 0;
  for (int k = 0; k < kEnvSims; ++k) {
    const std::regex stepped("run " + run_id + ": env-sim env_id " + std::to_string(k) +
                             " at [0-9.:]+ stepped ([0-9]+) transitions");
    std::smatch m;
    ASSERT_TRUE(std::regex_search(learner_log, m, stepped)) << "env_id " << k << "\n" << learner_log;
    const int64_t n = std::stoll(m[1].str());
    EXPECT_EQ(n, vector_steps * (kInstances / kEnvSims)) << "env_id " << k;
    total += n;
  }
  EXPECT_EQ(total, steps);
  std::printf(
      "load: %d env-sims x %lld envs, %lld transitions, none lost; %.0f steps/s over %.1f s of "
      "training (train/steps_per_second); longest stall between two metric points %lld ms; "
      "run wall time %.1f s\n",
      kEnvSims, static_cast<long long>(kInstances / kEnvSims), static_cast<long long>(total),
      measured.rate, measured.train_seconds, static_cast<long long>(measured.longest_gap_ms), wall);
  EXPECT_GT(measured.rate, 0.0);
}

}  // namespace
