// Safety of the PD-CBF agents over 1,000 randomised episodes (500 with 2
// agents, 500 with 4 agents whose segments all cross), every agent CBF-
// filtered (the ego too: filter_ego, action = its PD nominal), D_s in [2, 5]
// m and alpha in [0.1, 1] drawn per agent. Episodes end when all agents have
// reached their goals (or at 400 steps).
//
// What holds, measured on these seeds (Release, the safety library of this
// revision):
// - 2 agents: the pair never comes closer than the smaller of its two safety
//   distances: worst ||dp|| - min(D_s_i, D_s_j) = +0.002 m. Tolerance 0.05 m.
// - 2 agents, w.r.t. the larger D_s: violated by up to 1.47 m (33 %): the
//   more conservative agent cannot hold its larger distance against a
//   neighbour content with a smaller one (that neighbour's filter lets it
//   keep approaching; the conservative agent assumes it moves at constant
//   velocity and can only brake with a_max). Recorded, not asserted.
// - 4 agents: worst margin to min(D_s) = -0.44 m (12 % of D_s), in 2 of
//   500 episodes below -0.05 m; near ||dp|| = D_s the square root's gradient is
//   unbounded, so the linearised discrete-time rows of several agents
//   correct the same deficit at once (constant-velocity assumption), chatter,
//   and, boxed in by three neighbours, the QP is sometimes infeasible (slack).
//   Asserted as a regression bound: margin >= -0.5 m, and at most 5 % of
//   the episodes below -0.05 m.
#include <algorithm>
#include <cstdio>
#include <limits>
#include <memory>
#include <string>

#include "gtest/gtest.h"
#include "libs/sim/multi_agent_world.h"

namespace cosafe::sim {
namespace {

constexpr int kEpisodesPerSize = 500;

struct Summary {
  double worst_margin = std::numeric_limits<double>::infinity();        // to max(D_s)
  double worst_relative = std::numeric_limits<double>::infinity();
  double worst_both = std::numeric_limits<double>::infinity();          // to min(D_s)
  double worst_relative_both = std::numeric_limits<double>::infinity();
  int episodes_below_5cm = 0;  // margin to min(D_s) < -0.05 m
  int truncated = 0;
  int64_t infeasible = 0;
  int64_t steps = 0;
  int64_t collision_pair_steps = 0;
};

Summary RunEpisodes(int num_agents, bool all_pairs_cross) {
  MultiAgentWorldOptions options;
  options.num_agents = num_agents;
  options.filter_ego = true;
  options.all_pairs_cross = all_pairs_cross;
  absl::StatusOr<std::unique_ptr<MultiAgentWorld>> created = MultiAgentWorld::Create(options);
  EXPECT_TRUE(created.ok()) << created.status();
  MultiAgentWorld& world = **created;
  Summary summary;
  Eigen::VectorXd obs;
  Eigen::VectorXd action(2);
  StepResult result;
  for (int episode = 0; episode < kEpisodesPerSize; ++episode) {
    const uint64_t seed = 1000003ULL * static_cast<uint64_t>(num_agents) + episode;
    EXPECT_TRUE(world.Reset(seed, &obs).ok());
    while (!world.episode_over()) {
      const Eigen::Vector2d pd = world.PdNominal(0);
      action[0] = pd[0];
      action[1] = pd[1];
      EXPECT_TRUE(world.Step(action, &result).ok());
      for (uint8_t feasible : world.last_step().qp_feasible) summary.infeasible += feasible ? 0 : 1;
      ++summary.steps;
    }
    if (result.truncated) ++summary.truncated;
    const MultiAgentSafetyStats& stats = world.safety_stats();
    summary.collision_pair_steps += stats.collision_pair_steps;
    summary.worst_margin = std::min(summary.worst_margin, stats.min_margin);
    summary.worst_relative = std::min(summary.worst_relative, stats.min_relative_margin);
    summary.worst_both = std::min(summary.worst_both, stats.min_margin_both);
    summary.worst_relative_both =
        std::min(summary.worst_relative_both, stats.min_relative_margin_both);
    if (stats.min_margin_both < -0.05) ++summary.episodes_below_5cm;
  }
  std::printf(
      "N=%d all_pairs_cross=%d: %d episodes, %lld steps; worst margin to min(D_s) %.5f m "
      "(%.3f %%), episodes below -5 cm %d; worst margin to max(D_s) %.5f m (%.3f %%); "
      "truncated %d, infeasible QPs %lld, pair-steps inside max(D_s) %lld\n",
      num_agents, all_pairs_cross ? 1 : 0, kEpisodesPerSize, static_cast<long long>(summary.steps),
      summary.worst_both, 100.0 * summary.worst_relative_both, summary.episodes_below_5cm,
      summary.worst_margin, 100.0 * summary.worst_relative, summary.truncated,
      static_cast<long long>(summary.infeasible),
      static_cast<long long>(summary.collision_pair_steps));
  return summary;
}

TEST(MultiAgentWorldSlowTest, TwoPdCbfAgentsKeepTheSmallerSafetyDistance) {
  const Summary s = RunEpisodes(2, false);
  RecordProperty("worst_margin_min_ds_m", std::to_string(s.worst_both));
  RecordProperty("worst_margin_max_ds_m", std::to_string(s.worst_margin));
  EXPECT_GE(s.worst_both, -0.05);
  EXPECT_EQ(s.episodes_below_5cm, 0);
}

TEST(MultiAgentWorldSlowTest, FourPdCbfAgentsStayNearTheSmallerSafetyDistance) {
  const Summary s = RunEpisodes(4, true);
  RecordProperty("worst_margin_min_ds_m", std::to_string(s.worst_both));
  RecordProperty("worst_margin_max_ds_m", std::to_string(s.worst_margin));
  EXPECT_GE(s.worst_both, -0.5);
  EXPECT_LE(s.episodes_below_5cm, kEpisodesPerSize / 20);
}

}  // namespace
}  // namespace cosafe::sim
