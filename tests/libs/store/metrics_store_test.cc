// MetricsStore: round trips of every record type, idempotent writes,
// all-or-nothing batches, NotFound for unknown runs, SQL-looking text stored
// verbatim.
#include "libs/store/metrics_store.h"

#include <cmath>
#include <limits>
#include <map>
#include <set>
#include <string>
#include <thread>
#include <tuple>
#include <vector>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/libs/store/store_test_util.h"

namespace cosafe::store {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;
using testing::TempDir;

// A store on a file with a controllable clock and a fixed id seed.
struct Fixture {
  TempDir dir;
  int64_t now = 1'700'000'000'000;
  std::unique_ptr<MetricsStore> store;
  int64_t experiment = 0;
  std::string run;

  explicit Fixture(uint64_t seed = 7) {
    StoreOptions options;
    options.run_id_seed = seed;
    options.now_ms = [this] { return now; };
    auto opened = MetricsStore::Open(dir.File("store.db"), options);
    EXPECT_TRUE(opened.ok()) << opened.status();
    if (!opened.ok()) return;
    store = std::move(*opened);
    experiment = store->CreateExperiment("exp").value();
    run = store->CreateRun(experiment, "run", "spec: 1\n", 42).value();
  }
  int64_t RawCount(const std::string& sql) {
    auto db = Database::Open(dir.File("store.db"));
    EXPECT_TRUE(db.ok());
    auto stmt = Statement::Prepare(*db, sql);
    EXPECT_TRUE(stmt.ok()) << stmt.status();
    EXPECT_TRUE(stmt->Step().value());
    return stmt->ColumnInt64(0);
  }
};

TEST(MetricsStoreTest, OpenInMemoryWorks) {
  auto store = MetricsStore::OpenInMemory();
  ASSERT_TRUE(store.ok()) << store.status();
  auto exp = (*store)->GetOrCreateExperiment("x");
  ASSERT_TRUE(exp.ok());
  EXPECT_TRUE((*store)->CreateRun(*exp, "r", "", 0).ok());
  EXPECT_FALSE(MetricsStore::Open(":memory:").ok());
}

TEST(MetricsStoreTest, ExperimentsRoundTrip) {
  Fixture f;
  ASSERT_NE(f.store, nullptr);
  auto again = f.store->CreateExperiment("exp");
  ASSERT_FALSE(again.ok());
  EXPECT_EQ(again.status().code(), absl::StatusCode::kAlreadyExists);
  EXPECT_THAT(again.status().message(), HasSubstr("'exp'"));
  EXPECT_EQ(f.store->GetOrCreateExperiment("exp").value(), f.experiment);
  f.now += 5;
  const int64_t other = f.store->GetOrCreateExperiment("other").value();
  EXPECT_NE(other, f.experiment);
  auto record = f.store->GetExperiment("other");
  ASSERT_TRUE(record.ok());
  EXPECT_EQ(record->experiment_id, other);
  EXPECT_EQ(record->created_ms, f.now);
  auto all = f.store->ListExperiments();
  ASSERT_TRUE(all.ok());
  ASSERT_EQ(all->size(), 2U);
  EXPECT_EQ((*all)[0].name, "exp");
  EXPECT_EQ((*all)[1].name, "other");
  EXPECT_EQ(f.store->GetExperiment("nope").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(f.store->CreateExperiment("").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(f.store->CreateRun(9999, "r", "", 0).status().code(), absl::StatusCode::kNotFound);
}

TEST(MetricsStoreTest, RunsRoundTripWithStatusAndTimes) {
  Fixture f;
  ASSERT_NE(f.store, nullptr);
  auto run = f.store->GetRun(f.run);
  ASSERT_TRUE(run.ok()) << run.status();
  EXPECT_EQ(run->run_id, f.run);
  EXPECT_EQ(run->run_id.size(), 32U);
  EXPECT_EQ(run->run_id.find_first_not_of("0123456789abcdef"), std::string::npos);
  EXPECT_EQ(run->experiment_id, f.experiment);
  EXPECT_EQ(run->experiment_name, "exp");
  EXPECT_EQ(run->name, "run");
  EXPECT_EQ(run->status, RunStatus::kRunning);
  EXPECT_EQ(run->start_time_ms, f.now);
  EXPECT_FALSE(run->end_time_ms.has_value());
  EXPECT_EQ(run->spec, "spec: 1\n");
  EXPECT_EQ(run->seed, 42U);

  f.now += 1000;
  ASSERT_TRUE(f.store->SetRunStatus(f.run, RunStatus::kFailed, "learner crashed").ok());
  run = f.store->GetRun(f.run);
  ASSERT_TRUE(run.ok());
  EXPECT_EQ(run->status, RunStatus::kFailed);
  EXPECT_EQ(run->status_reason, "learner crashed");
  EXPECT_EQ(run->end_time_ms, f.now);
  // Resuming clears the end time; finishing sets it again.
  ASSERT_TRUE(f.store->SetRunStatus(f.run, RunStatus::kRunning).ok());
  EXPECT_FALSE(f.store->GetRun(f.run)->end_time_ms.has_value());
  f.now += 1000;
  ASSERT_TRUE(f.store->SetRunStatus(f.run, RunStatus::kFinished).ok());
  run = f.store->GetRun(f.run);
  EXPECT_EQ(run->status, RunStatus::kFinished);
  EXPECT_EQ(run->end_time_ms, f.now);
  EXPECT_EQ(run->status_reason, "");

  // Binary spec bytes and the full uint64 seed range survive.
  const std::string binary_spec("\x00\xff\x10proto", 8);
  const std::string other =
      f.store->CreateRun(f.experiment, "", binary_spec, std::numeric_limits<uint64_t>::max())
          .value();
  run = f.store->GetRun(other);
  ASSERT_TRUE(run.ok());
  EXPECT_EQ(run->spec, binary_spec);
  EXPECT_EQ(run->seed, std::numeric_limits<uint64_t>::max());
}

TEST(MetricsStoreTest, StatusNamesRoundTrip) {
  for (RunStatus s :
       {RunStatus::kRunning, RunStatus::kFinished, RunStatus::kFailed, RunStatus::kCancelled}) {
    EXPECT_EQ(ParseRunStatus(RunStatusName(s)).value(), s);
  }
  EXPECT_FALSE(ParseRunStatus("running").ok());
  EXPECT_EQ(ParseEpisodePhase("eval").value(), EpisodePhase::kEval);
  EXPECT_FALSE(ParseEpisodePhase("test").ok());
}

TEST(MetricsStoreTest, RunIdsAreSeededAndDistinct) {
  Fixture a(123);
  Fixture b(123);
  Fixture c(124);
  ASSERT_NE(a.store, nullptr);
  ASSERT_NE(b.store, nullptr);
  ASSERT_NE(c.store, nullptr);
  EXPECT_EQ(a.run, b.run);
  EXPECT_NE(a.run, c.run);
  std::set<std::string> ids{a.run};
  for (int i = 0; i < 50; ++i) ids.insert(a.store->CreateRun(a.experiment, "r", "", 0).value());
  EXPECT_EQ(ids.size(), 51U);
}

TEST(MetricsStoreTest, ListRunsFiltersNewestFirst) {
  Fixture f;
  ASSERT_NE(f.store, nullptr);
  const int64_t other = f.store->CreateExperiment("other").value();
  std::vector<std::string> ids = {f.run};
  for (int i = 0; i < 4; ++i) {
    f.now += 10;
    ids.push_back(
        f.store->CreateRun(i % 2 == 0 ? other : f.experiment, absl::StrCat("r", i), "spec", 0)
            .value());
  }
  // Same start time as the previous run: creation order breaks the tie.
  ids.push_back(f.store->CreateRun(f.experiment, "tie", "spec", 0).value());
  ASSERT_TRUE(f.store->SetRunStatus(ids[1], RunStatus::kFinished).ok());

  auto all = f.store->ListRuns();
  ASSERT_TRUE(all.ok());
  std::vector<std::string> got;
  for (const RunRecord& r : *all) got.push_back(r.run_id);
  EXPECT_EQ(got, (std::vector<std::string>{ids[5], ids[4], ids[3], ids[2], ids[1], ids[0]}));
  EXPECT_TRUE((*all)[0].spec.empty());  // not requested

  RunFilter by_exp;
  by_exp.experiment_id = other;
  by_exp.include_spec = true;
  auto in_other = f.store->ListRuns(by_exp);
  ASSERT_TRUE(in_other.ok());
  ASSERT_EQ(in_other->size(), 2U);
  EXPECT_EQ((*in_other)[0].run_id, ids[3]);
  EXPECT_EQ((*in_other)[1].run_id, ids[1]);
  EXPECT_EQ((*in_other)[0].spec, "spec");

  RunFilter finished;
  finished.status = RunStatus::kFinished;
  auto done = f.store->ListRuns(finished);
  ASSERT_TRUE(done.ok());
  ASSERT_EQ(done->size(), 1U);
  EXPECT_EQ((*done)[0].run_id, ids[1]);

  RunFilter limited;
  limited.limit = 2;
  limited.status = RunStatus::kRunning;
  auto two = f.store->ListRuns(limited);
  ASSERT_TRUE(two.ok());
  ASSERT_EQ(two->size(), 2U);
  EXPECT_EQ((*two)[0].run_id, ids[5]);
  EXPECT_EQ((*two)[1].run_id, ids[4]);
}

TEST(MetricsStoreTest, ParamsAndTagsRoundTrip) {
  Fixture f;
  ASSERT_NE(f.store, nullptr);
  ASSERT_TRUE(f.store->LogParams(f.run, {{"lr", "0.001"}, {"algo", "sac"}}).ok());
  // Same value again: a no-op (retries are safe).
  ASSERT_TRUE(f.store->LogParams(f.run, {{"lr", "0.001"}, {"gamma", "0.99"}}).ok());
  auto params = f.store->GetParams(f.run);
  ASSERT_TRUE(params.ok());
  EXPECT_EQ(*params, (std::map<std::string, std::string>{
                         {"algo", "sac"}, {"gamma", "0.99"}, {"lr", "0.001"}}));
  // A changed value is refused and nothing of that batch is written.
  const absl::Status changed = f.store->LogParams(f.run, {{"batch", "256"}, {"lr", "0.1"}});
  EXPECT_EQ(changed.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(changed.message(), HasSubstr("'lr'"));
  EXPECT_EQ(f.store->GetParams(f.run)->count("batch"), 0U);

  ASSERT_TRUE(f.store->SetTags(f.run, {{"host", "a"}, {"note", ""}}).ok());
  ASSERT_TRUE(f.store->SetTags(f.run, {{"host", "b"}}).ok());  // tags: last write wins
  EXPECT_EQ(*f.store->GetTags(f.run),
            (std::map<std::string, std::string>{{"host", "b"}, {"note", ""}}));
  EXPECT_EQ(f.store->LogParams(f.run, {{"", "x"}}).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(f.store->LogParams(f.run, {{"k", std::string(kMaxValueBytes + 1, 'v')}}).code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(MetricsStoreTest, MetricsRoundTrip) {
  Fixture f;
  ASSERT_NE(f.store, nullptr);
  std::vector<MetricPoint> points;
  for (int64_t step = 0; step < 100; ++step) {
    points.push_back({"loss", step, 1000 + step, 1.0 / static_cast<double>(step + 1)});
    points.push_back({"return", step * 10, 2000 + step, -static_cast<double>(step)});
  }
  points.push_back({"a/first", -5, 1, std::numeric_limits<double>::denorm_min()});
  ASSERT_TRUE(f.store->LogMetrics(f.run, points).ok());

  auto keys = f.store->MetricKeys(f.run);
  ASSERT_TRUE(keys.ok());
  EXPECT_THAT(*keys, ElementsAre("a/first", "loss", "return"));

  auto loss = f.store->QueryMetrics(f.run, "loss");
  ASSERT_TRUE(loss.ok());
  ASSERT_EQ(loss->size(), 100U);
  EXPECT_EQ(loss->key, "loss");
  for (size_t i = 0; i < 100; ++i) {
    EXPECT_EQ(loss->steps[i], static_cast<int64_t>(i));
    EXPECT_EQ(loss->timestamps_ms[i], 1000 + static_cast<int64_t>(i));
    EXPECT_EQ(loss->values[i], 1.0 / static_cast<double>(i + 1));  // bit-exact
  }
  auto window = f.store->QueryMetrics(f.run, "return", {.min_step = 100, .max_step = 150});
  ASSERT_TRUE(window.ok());
  EXPECT_THAT(window->steps, ElementsAre(100, 110, 120, 130, 140, 150));
  EXPECT_EQ(f.store->QueryMetrics(f.run, "a/first")->values[0],
            std::numeric_limits<double>::denorm_min());
  EXPECT_EQ(f.store->QueryMetrics(f.run, "missing")->size(), 0U);

  auto latest = f.store->LatestMetric(f.run, "return");
  ASSERT_TRUE(latest.ok());
  EXPECT_EQ(latest->step, 990);
  EXPECT_EQ(latest->value, -99.0);
  EXPECT_EQ(f.store->LatestMetric(f.run, "missing").status().code(), absl::StatusCode::kNotFound);

  auto all = f.store->QueryRunMetrics(f.run);
  ASSERT_TRUE(all.ok());
  ASSERT_EQ(all->size(), 3U);
  EXPECT_EQ((*all)[1].key, "loss");
  EXPECT_EQ((*all)[1].size(), 100U);
  EXPECT_EQ((*all)[2].size(), 100U);

  // An empty batch is fine.
  EXPECT_TRUE(f.store->LogMetrics(f.run, {}).ok());
}

TEST(MetricsStoreTest, MetricWritesAreIdempotentLastWriteWins) {
  Fixture f;
  ASSERT_NE(f.store, nullptr);
  const std::vector<MetricPoint> first = {{"loss", 5, 100, 1.0}, {"loss", 6, 100, 2.0}};
  ASSERT_TRUE(f.store->LogMetrics(f.run, first).ok());
  ASSERT_TRUE(f.store->LogMetrics(f.run, first).ok());  // a retry of the same batch
  const std::vector<MetricPoint> second = {{"loss", 5, 200, 9.0}};
  ASSERT_TRUE(f.store->LogMetrics(f.run, second).ok());
  // Within one batch too: the later point wins.
  const std::vector<MetricPoint> dup = {{"acc", 1, 1, 0.1}, {"acc", 1, 2, 0.2}};
  ASSERT_TRUE(f.store->LogMetrics(f.run, dup).ok());

  auto loss = f.store->QueryMetrics(f.run, "loss");
  ASSERT_TRUE(loss.ok());
  EXPECT_THAT(loss->steps, ElementsAre(5, 6));
  EXPECT_THAT(loss->values, ElementsAre(9.0, 2.0));
  EXPECT_THAT(loss->timestamps_ms, ElementsAre(200, 100));
  EXPECT_THAT(f.store->QueryMetrics(f.run, "acc")->values, ElementsAre(0.2));
  EXPECT_EQ(f.RawCount("SELECT count(*) FROM metrics"), 3);
}

TEST(MetricsStoreTest, MetricsViewReadsAndUpsertsLikeATable) {
  Fixture f;
  ASSERT_NE(f.store, nullptr);
  const std::vector<MetricPoint> points = {{"loss", 1, 10, 1.0}, {"loss", 2, 20, 2.0}};
  ASSERT_TRUE(f.store->LogMetrics(f.run, points).ok());
  {
    // What a `sqlite3` user would type.
    auto db = Database::Open(f.dir.File("store.db"));
    ASSERT_TRUE(db.ok());
    auto insert = Statement::Prepare(
        *db,
        "INSERT INTO metrics (run_id, key, step, timestamp_ms, value) VALUES (?1, ?2, ?3, 0, ?4)");
    ASSERT_TRUE(insert.ok()) << insert.status();
    for (const auto& [key, step, value] :
         {std::tuple{"loss", 2, 20.0}, std::tuple{"loss", 3, 3.0}, std::tuple{"new", 1, 7.0}}) {
      insert->Reset();
      ASSERT_TRUE(insert->BindText(1, f.run).ok());
      ASSERT_TRUE(insert->BindText(2, key).ok());
      ASSERT_TRUE(insert->BindInt64(3, step).ok());
      ASSERT_TRUE(insert->BindDouble(4, value).ok());
      ASSERT_TRUE(insert->Run().ok()) << insert->Run();
    }
  }
  EXPECT_THAT(f.store->QueryMetrics(f.run, "loss")->values, ElementsAre(1.0, 20.0, 3.0));
  EXPECT_THAT(f.store->QueryMetrics(f.run, "new")->values, ElementsAre(7.0));
  EXPECT_EQ(f.RawCount("SELECT count(*) FROM metrics WHERE key = 'loss'"), 3);
  EXPECT_EQ(f.RawCount("SELECT count(*) FROM metric_series"), 2);
}

TEST(MetricsStoreTest, NonFiniteBatchIsRejectedWhole) {
  Fixture f;
  ASSERT_NE(f.store, nullptr);
  for (double bad : {std::nan(""), std::numeric_limits<double>::infinity(),
                     -std::numeric_limits<double>::infinity()}) {
    std::vector<MetricPoint> points;
    for (int64_t step = 0; step < 1000; ++step) points.push_back({"loss", step, 0, 1.0});
    points[700] = {"reward", 77, 0, bad};
    const absl::Status s = f.store->LogMetrics(f.run, points);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(s.message(), HasSubstr("'reward'"));
    EXPECT_THAT(s.message(), HasSubstr("step 77"));
    EXPECT_THAT(s.message(), HasSubstr("nothing was written"));
  }
  EXPECT_EQ(f.RawCount("SELECT count(*) FROM metrics"), 0);
  const std::vector<MetricPoint> empty_key = {{"ok", 1, 0, 1.0}, {"", 2, 0, 1.0}};
  EXPECT_EQ(f.store->LogMetrics(f.run, empty_key).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(f.RawCount("SELECT count(*) FROM metrics"), 0);
}

TEST(MetricsStoreTest, EpisodesRoundTrip) {
  Fixture f;
  ASSERT_NE(f.store, nullptr);
  std::vector<EpisodeRecord> train;
  for (int64_t i = 0; i < 10; ++i) {
    train.push_back({EpisodePhase::kTrain, i, 200 * (i + 1), 1.5 * static_cast<double>(i),
                     0.25 * static_cast<double>(i), 200, i % 3 == 0, i % 2 == 0});
  }
  const std::vector<EpisodeRecord> eval = {
      {EpisodePhase::kEval, 0, 2000, -3.0, 0.0, 57, false, true}};
  ASSERT_TRUE(f.store->LogEpisodes(f.run, train).ok());
  ASSERT_TRUE(f.store->LogEpisodes(f.run, eval).ok());
  // Re-logging an episode replaces it (last write wins).
  train[4].episode_return = 100.0;
  ASSERT_TRUE(f.store->LogEpisodes(f.run, std::span(train).subspan(4, 1)).ok());

  auto got = f.store->GetEpisodes(f.run, EpisodePhase::kTrain);
  ASSERT_TRUE(got.ok());
  ASSERT_EQ(got->size(), 10U);
  for (size_t i = 0; i < 10; ++i) {
    const EpisodeRecord& a = (*got)[i];
    const EpisodeRecord& b = train[i];
    EXPECT_EQ(a.phase, EpisodePhase::kTrain);
    EXPECT_EQ(a.episode, b.episode);
    EXPECT_EQ(a.step, b.step);
    EXPECT_EQ(a.episode_return, b.episode_return);
    EXPECT_EQ(a.cost, b.cost);
    EXPECT_EQ(a.length, b.length);
    EXPECT_EQ(a.violated, b.violated);
    EXPECT_EQ(a.success, b.success);
  }
  auto got_eval = f.store->GetEpisodes(f.run, EpisodePhase::kEval);
  ASSERT_TRUE(got_eval.ok());
  ASSERT_EQ(got_eval->size(), 1U);
  EXPECT_EQ((*got_eval)[0].length, 57);
  EXPECT_TRUE((*got_eval)[0].success);
  EXPECT_EQ((*got_eval)[0].phase, EpisodePhase::kEval);

  std::vector<EpisodeRecord> bad = train;
  bad[2].cost = std::nan("");
  const absl::Status s = f.store->LogEpisodes(f.run, bad);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("train episode 2"));
}

TEST(MetricsStoreTest, TrajectoriesRoundTrip) {
  Fixture f;
  ASSERT_NE(f.store, nullptr);
  Trajectory t{"states", 3, 4, {}};
  for (int i = 0; i < 4 * 250; ++i) t.frames.push_back(std::sin(0.01 * i) * 1e-300 * (i + 1));
  ASSERT_TRUE(f.store->PutTrajectory(f.run, t).ok());
  ASSERT_TRUE(f.store->PutTrajectory(f.run, {"actions", 3, 2, {1, 2, 3, 4}}).ok());
  ASSERT_TRUE(f.store->PutTrajectory(f.run, {"empty", 0, 3, {}}).ok());

  auto got = f.store->GetTrajectory(f.run, "states", 3);
  ASSERT_TRUE(got.ok()) << got.status();
  EXPECT_EQ(got->frame_dim, 4);
  EXPECT_EQ(got->frame_count(), 250);
  EXPECT_EQ(got->frames, t.frames);  // bit-exact
  EXPECT_EQ(f.RawCount("SELECT frame_count FROM trajectories WHERE name = 'states'"), 250);

  auto all = f.store->GetTrajectories(f.run);
  ASSERT_TRUE(all.ok());
  ASSERT_EQ(all->size(), 3U);
  EXPECT_EQ((*all)[0].name, "actions");
  EXPECT_EQ((*all)[0].frames, (std::vector<double>{1, 2, 3, 4}));
  EXPECT_EQ((*all)[1].name, "empty");
  EXPECT_EQ((*all)[1].frame_count(), 0);

  ASSERT_TRUE(f.store->PutTrajectory(f.run, {"actions", 3, 1, {7}}).ok());  // replaces
  EXPECT_EQ(f.store->GetTrajectory(f.run, "actions", 3)->frames, std::vector<double>{7});
  EXPECT_EQ(f.store->GetTrajectory(f.run, "actions", 4).status().code(),
            absl::StatusCode::kNotFound);
  EXPECT_EQ(f.store->PutTrajectory(f.run, {"bad", 0, 3, {1, 2}}).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(f.store->PutTrajectory(f.run, {"bad", 0, 0, {}}).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(f.store->PutTrajectory(f.run, {"bad", 0, 1, {std::nan("")}}).code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(MetricsStoreTest, ArtifactsRoundTripAndDetectDamage) {
  Fixture f;
  ASSERT_NE(f.store, nullptr);
  std::string bytes;
  for (int64_t i = 0; i < 300000; ++i) bytes.push_back(static_cast<char>(i * 7919 % 251));
  ASSERT_TRUE(
      f.store->PutArtifact(f.run, "checkpoint/step_1000", "application/x-protobuf", bytes).ok());
  ASSERT_TRUE(f.store->PutArtifact(f.run, "empty", "", "").ok());
  auto got = f.store->GetArtifact(f.run, "checkpoint/step_1000");
  ASSERT_TRUE(got.ok()) << got.status();
  EXPECT_EQ(got->bytes, bytes);
  EXPECT_EQ(got->info.mime, "application/x-protobuf");
  EXPECT_EQ(got->info.size, 300000);
  EXPECT_EQ(got->info.crc32, Crc32(bytes));
  EXPECT_EQ(got->info.created_ms, f.now);
  auto empty = f.store->GetArtifact(f.run, "empty");
  ASSERT_TRUE(empty.ok());
  EXPECT_EQ(empty->bytes, "");
  EXPECT_EQ(empty->info.mime, "application/octet-stream");

  auto list = f.store->ListArtifacts(f.run);
  ASSERT_TRUE(list.ok());
  ASSERT_EQ(list->size(), 2U);
  EXPECT_EQ((*list)[0].name, "checkpoint/step_1000");
  EXPECT_EQ((*list)[1].size, 0);

  // Overwrite keeps one row.
  ASSERT_TRUE(f.store->PutArtifact(f.run, "empty", "text/plain", "hi").ok());
  EXPECT_EQ(f.store->GetArtifact(f.run, "empty")->bytes, "hi");
  EXPECT_EQ(f.RawCount("SELECT count(*) FROM artifacts"), 2);

  // Damage the stored bytes behind the store's back: detected on read.
  {
    auto db = Database::Open(f.dir.File("store.db"));
    ASSERT_TRUE(db.ok());
    ASSERT_TRUE(
        db->Exec("UPDATE artifacts SET bytes = zeroblob(300000) WHERE name LIKE 'check%'", "damage")
            .ok());
  }
  auto damaged = f.store->GetArtifact(f.run, "checkpoint/step_1000");
  EXPECT_EQ(damaged.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(damaged.status().message(), HasSubstr("damaged"));
  EXPECT_EQ(f.store->GetArtifact(f.run, "nope").status().code(), absl::StatusCode::kNotFound);
}

TEST(MetricsStoreTest, Crc32MatchesZlib) {
  EXPECT_EQ(Crc32(""), 0U);
  EXPECT_EQ(Crc32("123456789"), 0xCBF43926U);  // the standard check value
  EXPECT_EQ(Crc32("The quick brown fox jumps over the lazy dog"), 0x414FA339U);
}

TEST(MetricsStoreTest, UnknownRunIsNotFoundEverywhere) {
  Fixture f;
  ASSERT_NE(f.store, nullptr);
  const std::string ghost = "0123456789abcdef0123456789abcdef";
  const std::vector<MetricPoint> points = {{"loss", 1, 1, 1.0}};
  const std::vector<EpisodeRecord> episodes = {EpisodeRecord{}};
  const std::vector<absl::Status> statuses = {
      f.store->SetRunStatus(ghost, RunStatus::kFinished),
      f.store->GetRun(ghost).status(),
      f.store->LogParams(ghost, {{"a", "b"}}),
      f.store->GetParams(ghost).status(),
      f.store->SetTags(ghost, {{"a", "b"}}),
      f.store->GetTags(ghost).status(),
      f.store->LogMetrics(ghost, points),
      f.store->LogMetrics(ghost, {}),
      f.store->MetricKeys(ghost).status(),
      f.store->QueryMetrics(ghost, "loss").status(),
      f.store->QueryRunMetrics(ghost).status(),
      f.store->LatestMetric(ghost, "loss").status(),
      f.store->LogEpisodes(ghost, episodes),
      f.store->GetEpisodes(ghost, EpisodePhase::kTrain).status(),
      f.store->PutTrajectory(ghost, {"t", 0, 1, {1.0}}),
      f.store->GetTrajectory(ghost, "t", 0).status(),
      f.store->GetTrajectories(ghost).status(),
      f.store->PutArtifact(ghost, "a", "", "x"),
      f.store->GetArtifact(ghost, "a").status(),
      f.store->ListArtifacts(ghost).status(),
      f.store->GetRun("").status(),
  };
  for (size_t i = 0; i < statuses.size(); ++i) {
    EXPECT_EQ(statuses[i].code(), absl::StatusCode::kNotFound) << i << ": " << statuses[i];
  }
  EXPECT_THAT(statuses[0].message(), HasSubstr(ghost));
  EXPECT_EQ(f.RawCount("SELECT count(*) FROM metrics"), 0);
  EXPECT_EQ(f.RawCount("SELECT count(*) FROM params"), 0);
}

TEST(MetricsStoreTest, SqlLookingTextIsStoredVerbatim) {
  Fixture f;
  ASSERT_NE(f.store, nullptr);
  const std::string evil = "x'); DROP TABLE runs;--";
  const std::string evil2 = "\" OR 1=1; DELETE FROM metrics; SELECT \"";
  const int64_t exp = f.store->CreateExperiment(evil).value();
  const std::string run = f.store->CreateRun(exp, evil2, evil, 0).value();
  ASSERT_TRUE(f.store->LogParams(run, {{evil, evil2}}).ok());
  ASSERT_TRUE(f.store->SetTags(run, {{evil2, evil}}).ok());
  const std::vector<MetricPoint> points = {{evil, 1, 1, 1.0}, {evil2, 1, 1, 2.0}};
  ASSERT_TRUE(f.store->LogMetrics(run, points).ok());
  ASSERT_TRUE(f.store->PutArtifact(run, evil, evil2, evil).ok());
  ASSERT_TRUE(f.store->SetRunStatus(run, RunStatus::kFailed, evil).ok());
  // The victim run of the other experiment is untouched.
  const std::vector<MetricPoint> victim = {{"loss", 1, 1, 5.0}};
  ASSERT_TRUE(f.store->LogMetrics(f.run, victim).ok());

  EXPECT_EQ(f.store->GetExperiment(evil)->experiment_id, exp);
  auto record = f.store->GetRun(run);
  ASSERT_TRUE(record.ok());
  EXPECT_EQ(record->name, evil2);
  EXPECT_EQ(record->spec, evil);
  EXPECT_EQ(record->experiment_name, evil);
  EXPECT_EQ(record->status_reason, evil);
  EXPECT_EQ(f.store->GetParams(run)->at(evil), evil2);
  EXPECT_EQ(f.store->GetTags(run)->at(evil2), evil);
  EXPECT_EQ(f.store->QueryMetrics(run, evil)->values, std::vector<double>{1.0});
  EXPECT_EQ(f.store->QueryMetrics(run, evil2)->values, std::vector<double>{2.0});
  EXPECT_EQ(f.store->GetArtifact(run, evil)->bytes, evil);
  // Looking things up by an injection string finds nothing else.
  EXPECT_EQ(f.store->GetRun(evil).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(f.store->QueryMetrics(f.run, "loss' OR '1'='1")->size(), 0U);
  // Everything else is still there.
  EXPECT_EQ(f.RawCount("SELECT count(*) FROM runs"), 2);
  EXPECT_EQ(f.RawCount("SELECT count(*) FROM metrics"), 3);
  EXPECT_EQ(f.store->QueryMetrics(f.run, "loss")->values, std::vector<double>{5.0});
  EXPECT_EQ(f.store->GetRun(f.run)->status, RunStatus::kRunning);
}

TEST(MetricsStoreTest, StoreIsSafeToShareBetweenThreads) {
  Fixture f;
  ASSERT_NE(f.store, nullptr);
  constexpr int kThreads = 4;
  constexpr int kBatches = 20;
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&f, t] {
      for (int b = 0; b < kBatches; ++b) {
        std::vector<MetricPoint> points;
        for (int i = 0; i < 50; ++i) points.push_back({absl::StrCat("k", t), b * 50 + i, 0, 1.0});
        EXPECT_TRUE(f.store->LogMetrics(f.run, points).ok());
        EXPECT_TRUE(f.store->QueryMetrics(f.run, "k0").ok());
      }
    });
  }
  for (auto& th : threads) th.join();
  EXPECT_EQ(f.RawCount("SELECT count(*) FROM metrics"), kThreads * kBatches * 50);
}

}  // namespace
}  // namespace cosafe::store
