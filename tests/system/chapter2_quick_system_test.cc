// Thesis chapter 2 through the cosafe binary, as a user runs it: the
// 2-agent co-safe experiment's quick variant (`cosafe run
// examples/cosafe_2agents.yaml --variant quick`, two curriculum stages of 2M
// steps with [64, 64] networks, 20 fixed random trials), then the stored
// results. The run is in process and deterministic; what it must show:
//  * both curriculum stages trained and both egos were evaluated on the same
//    20 trials, through their CBF-QP, with the separation both agents
//    require kept (the world's documented bound for 2 agents);
//  * the co-safe ego disturbs its neighbour less than the goal-reaching
//    baseline: the neighbour's DTW against its solo path is lower (measured
//    188.4 -> 153.6 m);
//  * the results table, figures and checkpoints are stored.
// What the quick run does NOT show, and this test does not claim: a lower
// TOTAL DTW. The co-safe ego's own path is longer and it reaches its goal in
// fewer trials (measured 65 % against 95 %), see docs/RESULTS.md.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <set>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/store/metrics_store.h"
#include "tests/support/run_command.h"

namespace {

using ::testing::HasSubstr;

using Result = cosafe::testing::CommandResult;

Result RunCosafe(const std::string& args) {
  return cosafe::testing::RunCommand(std::string(COSAFE_BINARY) + " " + args);
}

TEST(Chapter2QuickSystemTest, CoSafeEgoDisturbsItsNeighbourLessThanTheBaseline) {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() /
                                    ("cosafe_chapter2_quick_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  const std::string db = (dir / "c.db").string();
  const Result run = RunCosafe(std::string("run ") + COSAFE_SOURCE_DIR +
                               "/examples/cosafe_2agents.yaml --variant quick --db " + db +
                               " --report-dir " + (dir / "report").string());
  ASSERT_EQ(run.exit_code, 0) << run.output;
  EXPECT_THAT(run.output, HasSubstr("total DTW"));

  cosafe::store::StoreOptions read_only;
  read_only.read_only = true;
  auto store = cosafe::store::MetricsStore::Open(db, read_only);
  ASSERT_TRUE(store.ok()) << store.status();
  auto runs = (*store)->ListRuns();
  ASSERT_TRUE(runs.ok());
  ASSERT_EQ(runs->size(), 1u);
  const std::string id = runs->front().run_id;
  EXPECT_EQ(runs->front().experiment_name, "cosafe_2agents_quick");
  const auto value = [&](const std::string& key) {
    auto p = (*store)->LatestMetric(id, key);
    EXPECT_TRUE(p.ok()) << key << ": " << p.status();
    return p.ok() ? p->value : std::nan("");
  };
  EXPECT_GE(value("stage/0/steps"), 2e6);
  EXPECT_GE(value("stage/1/steps"), 2e6);
  EXPECT_EQ(value("cosafe/baseline/trials"), 20.0);
  EXPECT_EQ(value("cosafe/co_safe/trials"), 20.0);

  const double base_neighbour = value("cosafe/baseline/agent/1/dtw");
  const double co_neighbour = value("cosafe/co_safe/agent/1/dtw");
  std::fprintf(stderr,
               "chapter 2 quick: neighbour DTW %.1f (baseline) -> %.1f (co-safe); total DTW %.1f "
               "-> %.1f; success %.2f -> %.2f; reduction %.1f %%\n",
               base_neighbour, co_neighbour, value("cosafe/baseline/total_dtw_mean"),
               value("cosafe/co_safe/total_dtw_mean"), value("cosafe/baseline/success_rate"),
               value("cosafe/co_safe/success_rate"), value("cosafe/dtw_reduction_percent"));
  EXPECT_LT(co_neighbour, base_neighbour);
  // Equally safe systems: the ego's CBF-QP keeps the separation both agents
  // require (min(D_s_i, D_s_j); the world's 2-agent table: >= -5 cm).
  EXPECT_GT(value("cosafe/baseline/min_margin_both"), -0.05);
  EXPECT_GT(value("cosafe/co_safe/min_margin_both"), -0.05);

  auto artifacts = (*store)->ListArtifacts(id);
  ASSERT_TRUE(artifacts.ok());
  std::set<std::string> names;
  for (const auto& a : *artifacts) names.insert(a.name);
  for (const char* name :
       {"co_safe_table.md", "fig_trajectories_baseline.svg", "fig_trajectories_co_safe.svg",
        "animation_co_safe.svg", "fig_dtw.svg", "fig_toc.svg", "checkpoints/ego.ckpt",
        "checkpoints/baseline.ckpt"}) {
    EXPECT_EQ(names.count(name), 1u) << name;
  }
  auto scenario = (*store)->GetTrajectory(id, "co_safe/scenario", 0);
  ASSERT_TRUE(scenario.ok()) << scenario.status();
  EXPECT_EQ(scenario->frame_dim, 7);
  EXPECT_EQ(scenario->frame_count(), 2);
  EXPECT_EQ(scenario->frames[6], 2.0);  // agent 0's a_max
  auto joint = (*store)->GetTrajectory(id, "co_safe/co_safe/joint", 0);
  ASSERT_TRUE(joint.ok()) << joint.status();
  EXPECT_EQ(joint->frame_dim, 4);
  EXPECT_GT(joint->frame_count(), 100);
  std::filesystem::remove_all(dir);
}

}  // namespace
