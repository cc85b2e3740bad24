// Safety of the PD-CBF agents over randomised episodes (500 with 2 agents,
// 500 with 4 agents whose segments all cross per setting), every agent CBF-
// filtered (the ego too: filter_ego, action = its PD nominal), D_s in [2, 5]
// m and alpha in [0.1, 1] drawn per agent unless a setting fixes them.
// Episodes end when all agents have reached their goals (or at 400 steps).
//
// What holds, measured on these seeds (Release, the safety library of this
// revision). Thesis filter (responsibility 1, eq. 2.2):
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
// - Homogeneous pair (D_s = 5, alpha = 0.1 for both): -0.148 m, 51 of 500
//   episodes below -0.05 m: both agents spend the same allowance (the
//   drift is double-counted, cbf_qp_filter.h); with alpha in [0.1, 1]
//   -0.061 m; 4 homogeneous agents (D_s = 5, alpha in [0.1, 1]) -0.097 m, 3
//   episodes below -0.05 m. Recorded.
// Shared responsibility 0.5 (neighbour_responsibility):
// - homogeneous pair, alpha = 0.1: -0.0065 m; alpha in [0.1, 1]: -0.002 m;
//   4 homogeneous agents (D_s = 5, alpha in [0.1, 1]): -0.010 m. Asserted:
//   >= -0.02 m, no episode below -0.05 m.
// - 2 agents, random D_s and alpha: +0.0016 m to min(D_s) (asserted >= -0.02
//   m); to max(D_s) -1.44 m (recorded).
// - 4 agents, random D_s and alpha: not improved, -0.48 m, 4 of 500
//   episodes below -0.05 m. Every such episode has an infeasible QP in the
//   breaching pair: a larger-D_s agent inside its own D_s (w.r.t. a
//   smaller-D_s neighbour) cannot recover within the box, the QP's single
//   shared slack then relaxes all its rows, and it pushes into a third
//   agent, whose share-1/2 row assumes it does its half. Asserted as a
//   regression bound: >= -0.55 m, at most 5 % of episodes below -0.05 m.
// Per-agent a_max (beyond the thesis), 4 agents, 200 episodes on the seeds
// of the 4-agent rows, worst margin to min(D_s) / episodes below -5 cm /
// worst margin to max(D_s) / truncated / infeasible QPs:
//   setting              responsibility 1                0.5
//   a_max 2 (all)        -0.440 / 2 / -1.22 / 13 / 4048  -0.481 / 3 / -1.33 / 20 / 2545
//   a_max 3 (all)        -0.360 / 2 / -1.18 /  6 / 2482  -0.239 / 2 / -1.22 /  8 / 1712
//   a_max_i ~ U[1, 3]    -0.244 / 3 / -1.80 / 29 / 10521 -0.118 / 2 / -1.73 / 38 / 6958
// The smaller-D_s margin is no worse with mixed braking, but the larger D_s
// of a pair is breached further and the slow agents' tighter boxes make
// their QPs infeasible 2.6-2.7x as often (more episodes run out of time).
// Asserted as regression bounds on the U[1, 3] row: >= -0.3 m (responsibility
// 1) and >= -0.15 m (0.5), at most 5 % of the episodes below -0.05 m.
#include <algorithm>
#include <cmath>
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

// One setting: the agent count and the options that differ from the default.
struct Setting {
  int num_agents = 2;
  bool all_pairs_cross = false;
  double responsibility = 1.0;
  double d_s_min = 2.0, d_s_max = 5.0;
  double alpha_min = 0.1, alpha_max = 1.0;
  double a_max = 2.0, a_max_min = 0.0, a_max_max = 0.0;  // 0 = a_max
  int episodes = kEpisodesPerSize;
};

Summary RunEpisodes(const Setting& setting) {
  MultiAgentWorldOptions options;
  options.num_agents = setting.num_agents;
  options.filter_ego = true;
  options.all_pairs_cross = setting.all_pairs_cross;
  options.neighbour_responsibility = setting.responsibility;
  options.d_s_min = setting.d_s_min;
  options.d_s_max = setting.d_s_max;
  options.alpha_min = setting.alpha_min;
  options.alpha_max = setting.alpha_max;
  options.a_max = setting.a_max;
  options.a_max_min = setting.a_max_min;
  options.a_max_max = setting.a_max_max;
  absl::StatusOr<std::unique_ptr<MultiAgentWorld>> created = MultiAgentWorld::Create(options);
  EXPECT_TRUE(created.ok()) << created.status();
  MultiAgentWorld& world = **created;
  Summary summary;
  Eigen::VectorXd obs;
  Eigen::VectorXd action(2);
  StepResult result;
  const int num_agents = setting.num_agents;
  for (int episode = 0; episode < setting.episodes; ++episode) {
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
      "N=%d all_pairs_cross=%d responsibility=%g D_s [%g, %g] alpha [%g, %g] a_max %g [%g, %g]: "
      "%d episodes, %lld steps; worst margin to min(D_s) %.5f m (%.3f %%), episodes below -5 cm "
      "%d; worst margin to max(D_s) %.5f m (%.3f %%); truncated %d, infeasible QPs %lld, "
      "pair-steps inside max(D_s) %lld\n",
      num_agents, setting.all_pairs_cross ? 1 : 0, setting.responsibility, setting.d_s_min,
      setting.d_s_max, setting.alpha_min, setting.alpha_max, setting.a_max, setting.a_max_min,
      setting.a_max_max, setting.episodes,
      static_cast<long long>(summary.steps), summary.worst_both,
      100.0 * summary.worst_relative_both, summary.episodes_below_5cm, summary.worst_margin,
      100.0 * summary.worst_relative, summary.truncated,
      static_cast<long long>(summary.infeasible),
      static_cast<long long>(summary.collision_pair_steps));
  return summary;
}

void Record(const std::string& prefix, const Summary& s) {
  testing::Test::RecordProperty(prefix + "worst_margin_min_ds_m", std::to_string(s.worst_both));
  testing::Test::RecordProperty(prefix + "worst_margin_max_ds_m", std::to_string(s.worst_margin));
  testing::Test::RecordProperty(prefix + "episodes_below_5cm",
                                std::to_string(s.episodes_below_5cm));
}

// ---------------------------------------------------------------- thesis filter

TEST(MultiAgentWorldSlowTest, TwoPdCbfAgentsKeepTheSmallerSafetyDistance) {
  const Summary s = RunEpisodes({.num_agents = 2});
  Record("", s);
  EXPECT_GE(s.worst_both, -0.05);
  EXPECT_EQ(s.episodes_below_5cm, 0);
}

TEST(MultiAgentWorldSlowTest, FourPdCbfAgentsStayNearTheSmallerSafetyDistance) {
  const Summary s = RunEpisodes({.num_agents = 4, .all_pairs_cross = true});
  Record("", s);
  EXPECT_GE(s.worst_both, -0.5);
  EXPECT_LE(s.episodes_below_5cm, kEpisodesPerSize / 20);
}

// ---------------------------------------------------------------- shared responsibility

// The homogeneous pair where the thesis filter double-counts the drift
// (recorded), and the same pair sharing each condition (asserted).
TEST(MultiAgentWorldSlowTest, SharedResponsibilityHomogeneousPairKeepsTheSafetyDistance) {
  const Setting thesis{.num_agents = 2, .d_s_min = 5.0, .d_s_max = 5.0, .alpha_min = 0.1,
                       .alpha_max = 0.1};
  Record("thesis_", RunEpisodes(thesis));
  Setting shared = thesis;
  shared.responsibility = 0.5;
  const Summary s = RunEpisodes(shared);
  Record("", s);
  EXPECT_GE(s.worst_both, -0.02);
  EXPECT_EQ(s.episodes_below_5cm, 0);
  shared.alpha_max = 1.0;
  const Summary s_alpha = RunEpisodes(shared);
  Record("alpha_range_", s_alpha);
  EXPECT_GE(s_alpha.worst_both, -0.02);
  EXPECT_EQ(s_alpha.episodes_below_5cm, 0);
}

TEST(MultiAgentWorldSlowTest, SharedResponsibilityFourHomogeneousAgentsKeepTheSafetyDistance) {
  Setting setting{.num_agents = 4, .all_pairs_cross = true, .d_s_min = 5.0, .d_s_max = 5.0};
  Record("thesis_", RunEpisodes(setting));
  setting.responsibility = 0.5;
  const Summary s = RunEpisodes(setting);
  Record("", s);
  EXPECT_GE(s.worst_both, -0.02);
  EXPECT_EQ(s.episodes_below_5cm, 0);
}

TEST(MultiAgentWorldSlowTest, SharedResponsibilityTwoAgentsKeepTheSmallerSafetyDistance) {
  const Summary s = RunEpisodes({.num_agents = 2, .responsibility = 0.5});
  Record("", s);
  EXPECT_GE(s.worst_both, -0.02);
  EXPECT_EQ(s.episodes_below_5cm, 0);
}

// Heterogeneous crowds: sharing does not remove the infeasible-QP tail
// (file comment); regression bound only.
TEST(MultiAgentWorldSlowTest, SharedResponsibilityFourAgentsStayNearTheSmallerSafetyDistance) {
  const Summary s =
      RunEpisodes({.num_agents = 4, .all_pairs_cross = true, .responsibility = 0.5});
  Record("", s);
  EXPECT_GE(s.worst_both, -0.55);
  EXPECT_LE(s.episodes_below_5cm, kEpisodesPerSize / 20);
}

// ---------------------------------------------------------------- per-agent a_max

// Heterogeneous braking (beyond the thesis): a_max_i ~ U[1, 3] m/s^2 per
// agent on top of the random D_s and alpha, 200 episodes on the seeds of the
// 4-agent rows (the same starts, goals, D_s and alpha: the a_max draws use
// their own stream), with the homogeneous a_max = 2 and 3 on those seeds
// for comparison (file comment). Regression bounds on the heterogeneous
// rows only.
TEST(MultiAgentWorldSlowTest, FourAgentsWithPerAgentAMaxStayNearTheSmallerSafetyDistance) {
  for (double responsibility : {1.0, 0.5}) {
    const std::string prefix = responsibility == 1.0 ? "thesis_" : "shared_";
    Setting setting{.num_agents = 4, .all_pairs_cross = true, .responsibility = responsibility,
                    .episodes = 200};
    Record(prefix + "a_max_2_", RunEpisodes(setting));
    setting.a_max = 3.0;
    Record(prefix + "a_max_3_", RunEpisodes(setting));
    setting.a_max_min = 1.0;
    setting.a_max_max = 3.0;
    const Summary s = RunEpisodes(setting);
    Record(prefix + "a_max_1_3_", s);
    EXPECT_GE(s.worst_both, responsibility == 1.0 ? -0.3 : -0.15);
    EXPECT_LE(s.episodes_below_5cm, setting.episodes / 20);
  }
}

// ---------------------------------------------------------------- option plumbing

TEST(MultiAgentWorldSlowTest, NeighbourResponsibilityIsValidated) {
  for (double bad : {0.0, -1.0, 1.01, std::nan("")}) {
    MultiAgentWorldOptions options;
    options.neighbour_responsibility = bad;
    const absl::StatusOr<std::unique_ptr<MultiAgentWorld>> created =
        MultiAgentWorld::Create(options);
    ASSERT_FALSE(created.ok()) << bad;
    EXPECT_EQ(created.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_NE(created.status().message().find("neighbour_responsibility"), std::string::npos)
        << created.status();
  }
}

// An unfiltered ego coasting head-on at a neighbour: the neighbour's row
// against it keeps share 1 (the ego enforces nothing), so even with
// neighbour_responsibility 0.5 the neighbour holds D_s as against any
// constant-velocity agent (sampling error ~ a_max dt^2 = 5 mm).
TEST(MultiAgentWorldSlowTest, SharedNeighbourTakesFullShareAgainstAnUnfilteredEgo) {
  for (double responsibility : {1.0, 0.5}) {
    MultiAgentWorldOptions options;
    options.neighbour_responsibility = responsibility;
    options.episode_end = EpisodeEnd::kEgoReached;
    std::unique_ptr<MultiAgentWorld> world = MultiAgentWorld::Create(options).value();
    Scenario scenario;
    scenario.agents.resize(2);
    scenario.agents[0] = {.start = {2.0, 10.0}, .goal = {19.0, 10.0}, .velocity = {1.5, 0.0},
                          .d_s = 3.0, .alpha = 0.5};
    scenario.agents[1] = {.start = {18.0, 10.05}, .goal = {2.0, 10.0}, .d_s = 3.0, .alpha = 0.3};
    Eigen::VectorXd obs;
    ASSERT_TRUE(world->ResetToScenario(scenario, &obs).ok());
    Eigen::VectorXd coast = Eigen::VectorXd::Zero(2);
    StepResult result;
    while (!world->episode_over() && world->agent_state(0).p.x() < 18.0) {
      ASSERT_TRUE(world->Step(coast, &result).ok());
    }
    EXPECT_GE(world->safety_stats().min_margin_both, -5e-3) << responsibility;
    EXPECT_LT(world->safety_stats().min_margin_both, 1.0) << responsibility;  // they interacted
  }
}

}  // namespace
}  // namespace cosafe::sim
