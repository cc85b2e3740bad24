// The CLI's query commands (runs, show, metrics, compare) on a temp-file
// store holding two runs, opened read-only as the CLI opens it; run-id prefix
// resolution; a missing database is an error and is not created.
#include "clients/cli/query_commands.h"

#include <stdlib.h>
#include <time.h>

#include <cstdlib>
#include <filesystem>
#include <map>
#include <sstream>
#include <string>
#include <tuple>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/store/sqlite.h"
#include "tests/libs/store/store_test_util.h"

namespace cosafe::cli {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;
using store::EpisodePhase;
using store::EpisodeRecord;
using store::MetricPoint;
using store::MetricsStore;

constexpr int64_t kT0 = 1'700'000'000'000;  // 2023-11-14 22:13:20 UTC

// Lines of `text` (without the '\n').
std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> lines = absl::StrSplit(text, '\n');
  if (!lines.empty() && lines.back().empty()) lines.pop_back();
  return lines;
}

// The line of `text` that starts with `head` ("" if none).
std::string LineStartingWith(const std::string& text, const std::string& head) {
  for (const std::string& line : Lines(text)) {
    if (line.rfind(head, 0) == 0) return line;
  }
  return "";
}

// A minimal RFC 4180 reader (quoted fields with doubled quotes), independent
// of the CLI's writer.
std::vector<std::vector<std::string>> ParseCsv(const std::string& text) {
  std::vector<std::vector<std::string>> rows;
  std::vector<std::string> row;
  std::string field;
  bool quoted = false;
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (quoted) {
      if (c == '"' && i + 1 < text.size() && text[i + 1] == '"') {
        field.push_back('"');
        ++i;
      } else if (c == '"') {
        quoted = false;
      } else {
        field.push_back(c);
      }
    } else if (c == '"') {
      quoted = true;
    } else if (c == ',') {
      row.push_back(field);
      field.clear();
    } else if (c == '\n') {
      row.push_back(field);
      field.clear();
      rows.push_back(row);
      row.clear();
    } else {
      field.push_back(c);
    }
  }
  return rows;
}

class QueryCommandsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    // Local times in the output are checked in UTC.
    setenv("TZ", "UTC", 1);
    tzset();
    db_path_ = dir_.File("cosafe.db");
    {
      store::StoreOptions options;
      options.run_id_seed = 11;
      options.now_ms = [this] { return now_; };
      auto opened = MetricsStore::Open(db_path_, options);
      ASSERT_TRUE(opened.ok()) << opened.status();
      MetricsStore& s = **opened;
      const int64_t exp = s.CreateExperiment("quickstart").value();
      const int64_t other = s.CreateExperiment("dubins").value();

      now_ = kT0;
      run_a_ = s.CreateRun(exp, "lr-small", "name: quickstart\n", 7).value();
      ASSERT_TRUE(s.LogParams(run_a_, {{"env", "double_integrator"},
                                       {"algorithm.sac.learning_rate", "0.001"}})
                      .ok());
      ASSERT_TRUE(s.SetTags(run_a_, {{"host", "lab-1"}}).ok());
      points_a_ = {{"eval/filtered/safety_rate", 0, kT0 + 10, 0.5},
                   {"eval/filtered/safety_rate", 1000, kT0 + 20, 0.98},
                   {"eval/filtered/mean_return", 1000, kT0 + 20, 41.5},
                   {"train/return", 10, kT0 + 1, 0.1 + 0.2},
                   {"train/return", 20, kT0 + 2, -123.45678901234567},
                   {"train/return", 30, kT0 + 3, 1e-300},
                   {"loss,total", 30, kT0 + 3, 2.5}};
      ASSERT_TRUE(s.LogMetrics(run_a_, points_a_).ok());
      std::vector<EpisodeRecord> train = {
          {EpisodePhase::kTrain, 0, 200, 1.0, 0.0, 200, false, true},
          {EpisodePhase::kTrain, 1, 400, 2.0, 1.0, 200, true, false},
          {EpisodePhase::kTrain, 2, 600, 6.0, 2.0, 100, false, true}};
      ASSERT_TRUE(s.LogEpisodes(run_a_, train).ok());
      ASSERT_TRUE(s.PutArtifact(run_a_, "checkpoint.bin", "application/octet-stream",
                                std::string(2048, 'x'))
                      .ok());
      now_ = kT0 + 83'000;
      ASSERT_TRUE(s.SetRunStatus(run_a_, store::RunStatus::kFinished).ok());

      now_ = kT0 + 100'000;
      run_b_ = s.CreateRun(exp, "lr-large", "name: quickstart\n", 8).value();
      ASSERT_TRUE(s.LogParams(run_b_, {{"env", "double_integrator"},
                                       {"algorithm.sac.learning_rate", "0.003"},
                                       {"extra", "1"}})
                      .ok());
      std::vector<MetricPoint> points_b = {{"eval/filtered/safety_rate", 1000, kT0 + 101'000, 0.75},
                                           {"train/return", 10, kT0 + 101'000, 3.0},
                                           {"only_b", 1, kT0 + 101'000, 1.0}};
      ASSERT_TRUE(s.LogMetrics(run_b_, points_b).ok());
      std::vector<EpisodeRecord> eval = {{EpisodePhase::kEval, 0, 1000, 10.0, 0.0, 200, false, true},
                                         {EpisodePhase::kEval, 1, 1000, 20.0, 0.0, 200, true, true}};
      ASSERT_TRUE(s.LogEpisodes(run_b_, eval).ok());
      now_ = kT0 + 200'000;
      ASSERT_TRUE(s.CreateRun(other, "dubins-run", "", 1).ok());  // the newest run
    }
    // The CLI's way in: read-only.
    auto opened = OpenStoreForQuery(db_path_);
    ASSERT_TRUE(opened.ok()) << opened.status();
    store_ = std::move(*opened);
    ASSERT_TRUE(store_->read_only());
    reader_ = std::make_unique<services::StoreMetricsReader>(store_.get());
  }

  std::string Run(const std::function<absl::Status(std::ostream&)>& command) {
    std::ostringstream out;
    const absl::Status s = command(out);
    EXPECT_TRUE(s.ok()) << s;
    return out.str();
  }

  store::testing::TempDir dir_;
  std::string db_path_;
  int64_t now_ = kT0;
  std::string run_a_;
  std::string run_b_;
  std::vector<MetricPoint> points_a_;
  std::unique_ptr<MetricsStore> store_;
  std::unique_ptr<services::StoreMetricsReader> reader_;  // over store_, as the CLI reads
};

TEST_F(QueryCommandsTest, RunsListsEveryRunNewestFirstWithKeyResults) {
  RunsArgs args;
  args.now_ms = kT0 + 105'000;
  const std::string out = Run([&](std::ostream& o) { return RunsCommand(*reader_, args, o); });
  const auto lines = Lines(out);
  ASSERT_EQ(lines.size(), 5u) << out;  // header, rule, 3 runs
  EXPECT_THAT(lines[0], HasSubstr("safety_rate"));
  EXPECT_THAT(lines[0], HasSubstr("mean_return"));
  // run b (started later) before run a; the dubins run is newest of all.
  const std::string a = LineStartingWith(out, run_a_.substr(0, kShortRunId));
  const std::string b = LineStartingWith(out, run_b_.substr(0, kShortRunId));
  ASSERT_FALSE(a.empty()) << out;
  ASSERT_FALSE(b.empty()) << out;
  EXPECT_LT(out.find(b), out.find(a));
  EXPECT_THAT(a, HasSubstr("quickstart"));
  EXPECT_THAT(a, HasSubstr("lr-small"));
  EXPECT_THAT(a, HasSubstr("FINISHED"));
  EXPECT_THAT(a, HasSubstr("2023-11-14 22:13:20"));
  EXPECT_THAT(a, HasSubstr("1m23s"));
  EXPECT_THAT(a, HasSubstr(" 7 "));
  EXPECT_THAT(a, HasSubstr("0.98"));  // the latest safety rate, not the first (0.5)
  EXPECT_THAT(a, Not(HasSubstr("0.5 ")));
  EXPECT_THAT(a, HasSubstr("41.5"));
  EXPECT_THAT(b, HasSubstr("RUNNING"));
  EXPECT_THAT(b, HasSubstr("5s"));      // running: now - start
  EXPECT_THAT(b, HasSubstr("0.75"));
  EXPECT_TRUE(absl::EndsWith(b, " -")) << b;  // no mean return
  // The run id is cut to 12 characters.
  EXPECT_THAT(out, Not(HasSubstr(run_a_)));
}

TEST_F(QueryCommandsTest, RunsFilters) {
  RunsArgs args;
  args.status = "finished";
  std::string out = Run([&](std::ostream& o) { return RunsCommand(*reader_, args, o); });
  EXPECT_EQ(Lines(out).size(), 3u) << out;
  EXPECT_THAT(out, HasSubstr(run_a_.substr(0, kShortRunId)));

  args = {};
  args.experiment = "quickstart";
  out = Run([&](std::ostream& o) { return RunsCommand(*reader_, args, o); });
  EXPECT_EQ(Lines(out).size(), 4u) << out;
  EXPECT_THAT(out, Not(HasSubstr("dubins")));

  args = {};
  args.limit = 1;
  out = Run([&](std::ostream& o) { return RunsCommand(*reader_, args, o); });
  EXPECT_EQ(Lines(out).size(), 3u) << out;
  EXPECT_THAT(out, HasSubstr("dubins-run"));

  args = {};
  args.experiment = "dubins";
  args.status = "FAILED";
  out = Run([&](std::ostream& o) { return RunsCommand(*reader_, args, o); });
  EXPECT_THAT(out, HasSubstr("no runs match"));

  std::ostringstream sink;
  args = {};
  args.experiment = "quikstart";
  absl::Status s = RunsCommand(*reader_, args, sink);
  EXPECT_TRUE(absl::IsNotFound(s)) << s;
  EXPECT_THAT(s.message(), HasSubstr("quickstart"));  // lists the known experiments
  args = {};
  args.status = "DONE";
  s = RunsCommand(*reader_, args, sink);
  EXPECT_TRUE(absl::IsInvalidArgument(s)) << s;
  EXPECT_THAT(s.message(), HasSubstr("--status"));
}

TEST_F(QueryCommandsTest, ShowPrintsRecordParamsMetricsEpisodesArtifacts) {
  ShowArgs args;
  args.run = run_a_;
  const std::string out = Run([&](std::ostream& o) { return ShowCommand(*reader_, args, o); });
  EXPECT_THAT(LineStartingWith(out, "run "), HasSubstr(run_a_));
  EXPECT_THAT(LineStartingWith(out, "status "), HasSubstr("FINISHED"));
  EXPECT_THAT(LineStartingWith(out, "seed "), HasSubstr("7"));
  EXPECT_THAT(LineStartingWith(out, "duration "), HasSubstr("1m23s"));
  EXPECT_THAT(out, HasSubstr("params (2)"));
  EXPECT_THAT(LineStartingWith(out, "algorithm.sac.learning_rate"), HasSubstr("0.001"));
  EXPECT_THAT(LineStartingWith(out, "env "), HasSubstr("double_integrator"));
  EXPECT_THAT(LineStartingWith(out, "host "), HasSubstr("lab-1"));
  // Metric keys: count and last value.
  const std::string ret = LineStartingWith(out, "train/return ");
  EXPECT_THAT(ret, HasSubstr(" 3 "));
  EXPECT_THAT(ret, HasSubstr("1e-300"));
  // Episodes: mean return (1 + 2 + 6) / 3 = 3, mean cost 1, violation 1/3,
  // success 2/3.
  const std::string train = LineStartingWith(out, "train ");
  EXPECT_THAT(train, HasSubstr(" 3 "));
  EXPECT_THAT(train, HasSubstr("33.3%"));
  EXPECT_THAT(train, HasSubstr("66.7%"));
  EXPECT_THAT(train, HasSubstr("166.667"));  // mean length (200 + 200 + 100) / 3
  EXPECT_TRUE(LineStartingWith(out, "eval ").empty()) << out;
  const std::string artifact = LineStartingWith(out, "checkpoint.bin");
  EXPECT_THAT(artifact, HasSubstr("application/octet-stream"));
  EXPECT_THAT(artifact, HasSubstr("2.0 KiB"));
}

TEST_F(QueryCommandsTest, MetricsCsvParsesBackToTheExactPoints) {
  MetricsArgs args;
  args.run = run_a_.substr(0, 8);
  args.csv = true;
  const std::string out = Run([&](std::ostream& o) { return MetricsCommand(*reader_, args, o); });
  const auto rows = ParseCsv(out);
  ASSERT_EQ(rows.size(), points_a_.size() + 1) << out;
  EXPECT_EQ(rows[0], (std::vector<std::string>{"key", "step", "timestamp_ms", "value"}));
  using Point = std::tuple<std::string, int64_t, int64_t, double>;
  std::vector<Point> got;
  std::vector<Point> want;
  for (size_t i = 1; i < rows.size(); ++i) {
    ASSERT_EQ(rows[i].size(), 4u) << out;
    got.emplace_back(rows[i][0], std::stoll(rows[i][1]), std::stoll(rows[i][2]),
                     std::strtod(rows[i][3].c_str(), nullptr));
  }
  for (const auto& p : points_a_) want.emplace_back(p.key, p.step, p.timestamp_ms, p.value);
  std::sort(got.begin(), got.end());
  std::sort(want.begin(), want.end());
  EXPECT_EQ(got, want);  // bit-exact doubles

  // One key only.
  args.keys = {"train/return"};
  const auto one = ParseCsv(Run([&](std::ostream& o) { return MetricsCommand(*reader_, args, o); }));
  ASSERT_EQ(one.size(), 4u);
  EXPECT_EQ(one[2][1], "20");
  EXPECT_EQ(std::strtod(one[2][3].c_str(), nullptr), -123.45678901234567);
}

TEST_F(QueryCommandsTest, MetricsTables) {
  MetricsArgs args;
  args.run = run_a_;
  std::string out = Run([&](std::ostream& o) { return MetricsCommand(*reader_, args, o); });
  // Summary: count, first/last step, last, min, max.
  const std::string ret = LineStartingWith(out, "train/return ");
  EXPECT_THAT(ret, HasSubstr(" 3 "));
  EXPECT_THAT(ret, HasSubstr(" 10 "));
  EXPECT_THAT(ret, HasSubstr(" 30 "));
  EXPECT_THAT(ret, HasSubstr("-123.457"));  // min
  EXPECT_THAT(ret, HasSubstr("0.3"));       // max
  EXPECT_EQ(Lines(out).size(), 2u + 4u) << out;

  // Two keys: a row per step, a column per key, "-" where a key has no point.
  args.keys = {"eval/filtered/safety_rate", "train/return"};
  out = Run([&](std::ostream& o) { return MetricsCommand(*reader_, args, o); });
  EXPECT_EQ(Lines(out).size(), 2u + 5u) << out;  // steps 0, 10, 20, 30, 1000
  EXPECT_THAT(Lines(out)[0], HasSubstr("eval/filtered/safety_rate"));
  const std::string step1000 = LineStartingWith(out, "1000 ");
  EXPECT_THAT(step1000, HasSubstr("0.98"));
  EXPECT_THAT(step1000, HasSubstr("-"));

  std::ostringstream sink;
  args.keys = {"train/retrun"};
  const absl::Status s = MetricsCommand(*reader_, args, sink);
  EXPECT_TRUE(absl::IsNotFound(s)) << s;
  EXPECT_THAT(s.message(), HasSubstr("train/retrun"));
  EXPECT_THAT(s.message(), HasSubstr("train/return"));  // lists the keys
}

TEST_F(QueryCommandsTest, CompareShowsDifferingParamsAndEveryRunsValues) {
  CompareArgs args;
  args.runs = {run_a_, run_b_.substr(0, 6)};
  const std::string out = Run([&](std::ostream& o) { return CompareCommand(*reader_, args, o); });
  EXPECT_THAT(Lines(out)[0], HasSubstr(run_a_.substr(0, kShortRunId)));
  EXPECT_THAT(Lines(out)[0], HasSubstr(run_b_.substr(0, kShortRunId)));
  const std::string lr = LineStartingWith(out, "algorithm.sac.learning_rate");
  EXPECT_THAT(lr, HasSubstr("0.001"));
  EXPECT_THAT(lr, HasSubstr("0.003"));
  const std::string extra = LineStartingWith(out, "extra ");
  EXPECT_THAT(extra, HasSubstr("-"));
  EXPECT_THAT(extra, HasSubstr("1"));
  EXPECT_TRUE(LineStartingWith(out, "env ").empty()) << "equal params are not shown\n" << out;
  EXPECT_THAT(out, HasSubstr("params that differ (2 of 3)"));
  const std::string safety = LineStartingWith(out, "eval/filtered/safety_rate");
  EXPECT_THAT(safety, HasSubstr("0.98"));
  EXPECT_THAT(safety, HasSubstr("0.75"));
  const std::string ret = LineStartingWith(out, "train/return");
  EXPECT_THAT(ret, HasSubstr("1e-300"));
  EXPECT_THAT(ret, HasSubstr("3"));
  EXPECT_LT(out.find("eval/filtered/safety_rate"), out.find("train/return"));
  // Keys not in both runs are left out by default and counted.
  EXPECT_TRUE(LineStartingWith(out, "only_b").empty()) << out;
  EXPECT_TRUE(LineStartingWith(out, "eval/filtered/mean_return").empty()) << out;
  EXPECT_THAT(out, HasSubstr("3 metric keys are not in every run"));

  args.keys = {"only_b"};
  const std::string named = Run([&](std::ostream& o) { return CompareCommand(*reader_, args, o); });
  const std::string only_b = LineStartingWith(named, "only_b");
  EXPECT_THAT(only_b, HasSubstr("-"));
  EXPECT_THAT(only_b, HasSubstr("1"));
  EXPECT_TRUE(LineStartingWith(named, "train/return").empty()) << named;

  std::ostringstream sink;
  args.keys = {"nowhere"};
  EXPECT_TRUE(absl::IsNotFound(CompareCommand(*reader_, args, sink)));
  args.runs = {run_a_};
  EXPECT_TRUE(absl::IsInvalidArgument(CompareCommand(*reader_, args, sink)));
}

TEST_F(QueryCommandsTest, PrefixResolves) {
  EXPECT_EQ(ResolveRunId(*reader_, run_a_).value(), run_a_);
  EXPECT_EQ(ResolveRunId(*reader_, run_a_.substr(0, 6)).value(), run_a_);
  std::string upper = run_b_.substr(0, 10);
  for (char& c : upper) c = static_cast<char>(std::toupper(c));
  EXPECT_EQ(ResolveRunId(*reader_, upper).value(), run_b_);
  ShowArgs args;
  args.run = run_b_.substr(0, 7);
  EXPECT_THAT(Run([&](std::ostream& o) { return ShowCommand(*reader_, args, o); }),
              HasSubstr("lr-large"));
}

TEST_F(QueryCommandsTest, ShortUnknownAndAmbiguousPrefixesAreErrorsListingCandidates) {
  absl::StatusOr<std::string> r = ResolveRunId(*reader_, run_a_.substr(0, 5));
  EXPECT_TRUE(absl::IsInvalidArgument(r.status())) << r.status();
  EXPECT_THAT(r.status().message(), HasSubstr("at least 6"));

  r = ResolveRunId(*reader_, "zzzzzzzz");
  EXPECT_TRUE(absl::IsNotFound(r.status())) << r.status();
  EXPECT_THAT(r.status().message(), HasSubstr("zzzzzzzz"));
  EXPECT_THAT(r.status().message(), HasSubstr(run_a_));  // the newest runs
  EXPECT_THAT(r.status().message(), HasSubstr(run_b_));

  // Two runs whose ids share a 6-character prefix (written with SQL: ids are
  // random).
  reader_.reset();
  store_.reset();
  {
    auto db = store::Database::Open(db_path_);
    ASSERT_TRUE(db.ok()) << db.status();
    ASSERT_TRUE(db->Exec("INSERT INTO runs (run_id, experiment_id, name, status, start_time_ms, "
                         "spec, seed) SELECT 'abcdef0000000000000000000000000' || n, "
                         "experiment_id, 'twin' || n, 'FINISHED', 1, '', 0 FROM experiments, "
                         "(SELECT 1 AS n UNION SELECT 2) WHERE name = 'quickstart'",
                         "inserting twins")
                    .ok());
  }
  store_ = OpenStoreForQuery(db_path_).value();
  reader_ = std::make_unique<services::StoreMetricsReader>(store_.get());
  r = ResolveRunId(*reader_, "abcdef");
  EXPECT_TRUE(absl::IsInvalidArgument(r.status())) << r.status();
  EXPECT_THAT(r.status().message(), HasSubstr("ambiguous"));
  EXPECT_THAT(r.status().message(), HasSubstr("abcdef00000000000000000000000001"));
  EXPECT_THAT(r.status().message(), HasSubstr("abcdef00000000000000000000000002"));
  EXPECT_EQ(ResolveRunId(*reader_, "abcdef00000000000000000000000002").value(),
            "abcdef00000000000000000000000002");
  // The commands report the same error.
  ShowArgs args;
  args.run = "abcdef";
  std::ostringstream sink;
  EXPECT_TRUE(absl::IsInvalidArgument(ShowCommand(*reader_, args, sink)));
}

TEST_F(QueryCommandsTest, QueriesNeverWrite) {
  // Every write through the CLI's handle is refused.
  EXPECT_EQ(store_->SetTags(run_a_, {{"x", "y"}}).code(), absl::StatusCode::kFailedPrecondition);
  const auto size_before = std::filesystem::file_size(db_path_);
  std::ostringstream sink;
  ASSERT_TRUE(RunsCommand(*reader_, {}, sink).ok());
  ASSERT_TRUE(ShowCommand(*reader_, {run_a_, 0}, sink).ok());
  ASSERT_TRUE(MetricsCommand(*reader_, {run_a_, {}, true}, sink).ok());
  ASSERT_TRUE(CompareCommand(*reader_, {{run_a_, run_b_}, {}}, sink).ok());
  EXPECT_EQ(std::filesystem::file_size(db_path_), size_before);
}

TEST(OpenStoreForQueryTest, MissingDatabaseIsAnErrorAndIsNotCreated) {
  store::testing::TempDir dir;
  const std::string path = dir.File("cosafe.db");
  auto opened = OpenStoreForQuery(path);
  EXPECT_TRUE(absl::IsNotFound(opened.status())) << opened.status();
  EXPECT_THAT(opened.status().message(), HasSubstr(path));
  EXPECT_FALSE(std::filesystem::exists(path));

  const std::string nested = dir.File("runs/sub/cosafe.db");
  opened = OpenStoreForQuery(nested);
  EXPECT_TRUE(absl::IsNotFound(opened.status())) << opened.status();
  EXPECT_FALSE(std::filesystem::exists(dir.File("runs")));

  opened = OpenStoreForQuery(dir.path());
  EXPECT_TRUE(absl::IsInvalidArgument(opened.status())) << opened.status();
  EXPECT_TRUE(std::filesystem::is_empty(dir.path()));
}

TEST(OpenStoreForQueryTest, EmptyStoreListsNoRuns) {
  store::testing::TempDir dir;
  const std::string path = dir.File("cosafe.db");
  ASSERT_TRUE(MetricsStore::Open(path).ok());
  auto opened = OpenStoreForQuery(path);
  ASSERT_TRUE(opened.ok()) << opened.status();
  services::StoreMetricsReader reader(opened->get());
  std::ostringstream out;
  ASSERT_TRUE(RunsCommand(reader, {}, out).ok());
  EXPECT_THAT(out.str(), HasSubstr("no runs in"));
  auto r = ResolveRunId(reader, "abcdef");
  EXPECT_TRUE(absl::IsNotFound(r.status()));
  EXPECT_THAT(r.status().message(), HasSubstr("has no runs"));
}

}  // namespace
}  // namespace cosafe::cli
