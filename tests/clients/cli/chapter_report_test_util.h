// Test helpers of `cosafe report --chapter 2` and `--chapter 3`
// (chapter2_report_test.cc, chapter3_report_test.cc), kept in one place
// because both tests fill a temp-file store the way the learner does and
// read the reports the same way: an independent mean ± sample std text, the
// markdown row of a label, the built `cosafe` binary's exit code, and a
// fixture with the store, AddRun (metrics at step 100, superseded ones at
// step 1, tags, a status) and `cosafe report --chapter N` on it.
#pragma once

#include <sys/wait.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "gtest/gtest.h"
#include "libs/store/metrics_store.h"
#include "tests/libs/report/report_test_util.h"

namespace cosafe::cli::testing {

using Metrics = std::map<std::string, double>;

// Mean ± sample std (n - 1) written out here, independent of
// metrics::MeanAndStd, formatted as the report's cells.
inline std::string MeanStdText(const std::vector<double>& v, int digits) {
  double sum = 0.0;
  for (double x : v) sum += x;
  const double mean = sum / static_cast<double>(v.size());
  double ss = 0.0;
  for (double x : v) ss += (x - mean) * (x - mean);
  const double sd = v.size() > 1 ? std::sqrt(ss / static_cast<double>(v.size() - 1)) : 0.0;
  char buf[96];
  std::snprintf(buf, sizeof buf, "%.*f \xC2\xB1 %.*f", digits, mean, digits, sd);
  return buf;
}

// The markdown row whose first cell is `label` ("" if none).
inline std::string Row(const std::string& markdown, const std::string& label) {
  for (absl::string_view line : absl::StrSplit(markdown, '\n')) {
    if (absl::StartsWith(line, absl::StrCat("| ", label, " |"))) return std::string(line);
  }
  return "";
}

#ifdef COSAFE_CLI_BINARY
// Exit code of `cosafe ARGS` with stdout and stderr in files of `dir`.
inline int RunCli(const report::testing::TempDir& dir, const std::string& args) {
  const std::string cmd = absl::StrCat("'", COSAFE_CLI_BINARY, "' ", args, " >'",
                                       dir.File("out.txt"), "' 2>'", dir.File("err.txt"), "'");
  const int status = std::system(cmd.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}
#endif

// A fresh store file in a test-unique directory, its clock advancing 1 s a
// write, run ids from `run_id_seed`.
class ChapterReportStoreTest : public ::testing::Test {
 protected:
  explicit ChapterReportStoreTest(uint64_t run_id_seed) : run_id_seed_(run_id_seed) {}

  void SetUp() override {
    store::StoreOptions options;
    options.run_id_seed = run_id_seed_;
    options.now_ms = [this] { return clock_ms_ += 1000; };
    auto opened = store::MetricsStore::Open(db_path(), options);
    ASSERT_TRUE(opened.ok()) << opened.status();
    store_ = std::move(*opened);
  }

  std::string db_path() const { return dir_.File("cosafe.db"); }

  // A run of `experiment` with `metrics` at step 100 (and, for each key in
  // `earlier`, an older point at step 1 that must not count), `tags` and
  // `status`.
  std::string AddRun(const std::string& experiment, uint64_t seed, store::RunStatus status,
                     const Metrics& metrics, const Metrics& earlier = {},
                     const std::map<std::string, std::string>& tags = {}) {
    auto exp = store_->GetOrCreateExperiment(experiment);
    EXPECT_TRUE(exp.ok()) << exp.status();
    auto run = store_->CreateRun(*exp, "r", "", seed);
    EXPECT_TRUE(run.ok()) << run.status();
    std::vector<store::MetricPoint> points;
    for (const auto& [key, value] : earlier) points.push_back({key, 1, 0, value});
    for (const auto& [key, value] : metrics) points.push_back({key, 100, 0, value});
    EXPECT_TRUE(store_->LogMetrics(*run, points).ok());
    if (!tags.empty()) {
      EXPECT_TRUE(store_->SetTags(*run, tags).ok());
    }
    EXPECT_TRUE(store_->SetRunStatus(*run, status).ok());
    return *run;
  }

#ifdef COSAFE_CLI_BINARY
  // Exit code of `cosafe report --chapter N -o OUT --db <the store>`; the
  // store is closed first (the CLI opens the file read-only).
  int RunChapterCli(int chapter, const std::string& out) {
    store_.reset();
    return RunCli(
        dir_, absl::StrCat("report --chapter ", chapter, " -o '", out, "' --db '", db_path(), "'"));
  }
#endif

  int64_t clock_ms_ = 1'700'000'000'000;
  report::testing::TempDir dir_;
  std::unique_ptr<store::MetricsStore> store_;

 private:
  uint64_t run_id_seed_;
};

}  // namespace cosafe::cli::testing
