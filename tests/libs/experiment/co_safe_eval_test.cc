// The §2.5.1 evaluation: trial wiring against a hand-run world, DTW and ToC
// against independent computations from the returned paths, aggregates,
// determinism, seeded scenarios, safety counts, comparison and the table.
#include "libs/experiment/co_safe_eval.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/metrics/dtw.h"

namespace cosafe::experiment {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

sim::AgentSpec Spec(double sx, double sy, double gx, double gy, double d_s, double alpha) {
  sim::AgentSpec a;
  a.start = {sx, sy};
  a.goal = {gx, gy};
  a.d_s = d_s;
  a.alpha = alpha;
  return a;
}

// Two agents 16 m apart moving in parallel: their filters never act.
sim::Scenario Parallel() {
  sim::Scenario s;
  s.agents = {Spec(2, 2, 2, 12, 2.0, 0.5), Spec(18, 2, 18, 16, 3.0, 0.3)};
  return s;
}

// Two agents whose straight paths cross at the field centre at the same time.
sim::Scenario Crossing() {
  sim::Scenario s;
  s.agents = {Spec(2, 10, 18, 10, 3.0, 0.5), Spec(10, 2, 10, 18, 3.0, 0.5)};
  return s;
}

// First index with ||p - g|| < r, or -1 (independent of the world).
int FirstInside(const std::vector<Eigen::Vector2d>& path, const Eigen::Vector2d& g, double r) {
  for (size_t k = 0; k < path.size(); ++k) {
    if ((path[k] - g).norm() < r) return static_cast<int>(k);
  }
  return -1;
}

// Pair entries into ||dp|| < max(D_s_i, D_s_j) over the joint paths.
int64_t CountEntries(const CoSafeTrial& t) {
  int64_t events = 0;
  const size_t n = t.joint.size();
  for (size_t i = 0; i < n; ++i) {
    for (size_t j = i + 1; j < n; ++j) {
      const double d = std::max(t.scenario.agents[i].d_s, t.scenario.agents[j].d_s);
      bool prev = false;
      for (size_t k = 0; k < t.joint[i].size(); ++k) {
        const bool inside = (t.joint[i][k] - t.joint[j][k]).norm() < d;
        if (inside && !prev) ++events;
        prev = inside;
      }
    }
  }
  return events;
}

double MinSeparation(const CoSafeTrial& t) {
  double best = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < t.joint.size(); ++i) {
    for (size_t j = i + 1; j < t.joint.size(); ++j) {
      for (size_t k = 0; k < t.joint[i].size(); ++k) {
        best = std::min(best, (t.joint[i][k] - t.joint[j][k]).norm());
      }
    }
  }
  return best;
}

// Checks ToC, reached, DTW and totals of one trial against the paths.
void ExpectTrialConsistent(const CoSafeTrial& t, const CoSafeEvalOptions& o) {
  const size_t n = t.joint.size();
  ASSERT_EQ(t.scenario.agents.size(), n);
  double total_dtw = 0, total_toc = 0;
  for (size_t i = 0; i < n; ++i) {
    ASSERT_EQ(t.joint[i].size(), static_cast<size_t>(t.steps) + 1) << "agent " << i;
    const int goal = FirstInside(t.joint[i], t.scenario.agents[i].goal, o.world.goal_radius);
    EXPECT_EQ(t.goal_step[i], goal) << "agent " << i;
    EXPECT_EQ(t.reached[i], goal >= 0 ? 1 : 0) << "agent " << i;
    EXPECT_EQ(t.toc_s[i], goal >= 0 ? goal * o.world.dt : o.world.max_steps * o.world.dt);
    EXPECT_EQ(t.joint[i].front(), t.scenario.agents[i].start);
    if (o.solo_reference) {
      const size_t used =
          o.dtw_until_goal && goal >= 0 ? static_cast<size_t>(goal) + 1 : t.joint[i].size();
      const std::vector<Eigen::Vector2d> cut(t.joint[i].begin(), t.joint[i].begin() + used);
      auto d = metrics::Dtw(std::span<const Eigen::Vector2d>(cut),
                            std::span<const Eigen::Vector2d>(t.solo[i]));
      ASSERT_TRUE(d.ok());
      EXPECT_EQ(t.dtw[i], *d) << "agent " << i;
    }
    total_dtw += t.dtw[i];
    total_toc += t.toc_s[i];
  }
  if (o.solo_reference) {
    EXPECT_DOUBLE_EQ(t.total_dtw, total_dtw);
  }
  EXPECT_DOUBLE_EQ(t.total_toc_s, total_toc);
  EXPECT_EQ(t.collision_events, CountEntries(t));
  EXPECT_NEAR(t.min_separation, MinSeparation(t), 1e-12);
}

void ExpectSameTrial(const CoSafeTrial& a, const CoSafeTrial& b) {
  EXPECT_EQ(a.scenario_seed, b.scenario_seed);
  EXPECT_EQ(a.joint, b.joint);
  EXPECT_EQ(a.solo, b.solo);
  EXPECT_EQ(a.dtw, b.dtw);
  EXPECT_EQ(a.toc_s, b.toc_s);
  EXPECT_EQ(a.reached, b.reached);
  EXPECT_EQ(a.collision_events, b.collision_events);
  EXPECT_EQ(a.min_separation, b.min_separation);
  EXPECT_EQ(a.min_margin, b.min_margin);
  EXPECT_EQ(a.steps, b.steps);
}

TEST(CoSafeEvalTest, ParallelAgentsFollowTheirSoloPathsWithZeroDtw) {
  CoSafeEvalOptions o;
  auto r = EvaluateCoSafeScenarios(o, {Parallel()}, nullptr);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_EQ(r->trials.size(), 1u);
  const CoSafeTrial& t = r->trials[0];
  ExpectTrialConsistent(t, o);
  for (size_t i = 0; i < 2; ++i) {
    ASSERT_GE(t.goal_step[i], 0);
    // Up to its goal step the joint path is the solo path, point for point.
    ASSERT_EQ(t.solo[i].size(), static_cast<size_t>(t.goal_step[i]) + 1);
    EXPECT_TRUE(std::equal(t.solo[i].begin(), t.solo[i].end(), t.joint[i].begin()));
    EXPECT_EQ(t.dtw[i], 0.0);
    EXPECT_EQ(t.solo_goal_step[i], t.goal_step[i]);
  }
  // The shorter travel (10 m) finishes first; the episode ends with the longer (14 m).
  EXPECT_LT(t.goal_step[0], t.goal_step[1]);
  EXPECT_EQ(t.steps, t.goal_step[1]);
  EXPECT_EQ(t.total_dtw, 0.0);
  EXPECT_EQ(t.collision_events, 0);
  EXPECT_DOUBLE_EQ(t.min_separation, 16.0);
  EXPECT_DOUBLE_EQ(t.min_margin, 13.0);
  EXPECT_DOUBLE_EQ(t.min_margin_both, 14.0);
  EXPECT_EQ(r->success_rate, 1.0);

  // Without the cut the waiting agent 0 adds its distance to the solo end point.
  o.dtw_until_goal = false;
  auto full = EvaluateCoSafeScenarios(o, {Parallel()}, nullptr);
  ASSERT_TRUE(full.ok());
  ExpectTrialConsistent(full->trials[0], o);
  EXPECT_GT(full->trials[0].dtw[0], 0.0);
  EXPECT_EQ(full->trials[0].dtw[1], 0.0);
}

TEST(CoSafeEvalTest, CrossingTrialMatchesAHandRunWorldAndIndependentMetrics) {
  CoSafeEvalOptions o;
  o.world.filter_ego = false;                          // forced true
  o.world.episode_end = sim::EpisodeEnd::kEgoReached;  // forced kAllAgentsReached
  auto r = EvaluateCoSafeScenarios(o, {Crossing()}, nullptr);
  ASSERT_TRUE(r.ok()) << r.status();
  const CoSafeTrial& t = r->trials[0];

  sim::MultiAgentWorldOptions wo;
  wo.filter_ego = true;
  auto world = sim::MultiAgentWorld::Create(wo);
  ASSERT_TRUE(world.ok());
  Eigen::VectorXd obs;
  ASSERT_TRUE((*world)->ResetToScenario(Crossing(), &obs).ok());
  sim::StepResult step;
  while (!(*world)->episode_over()) {
    const Eigen::Vector2d a = (*world)->PdNominal(0);
    Eigen::VectorXd action(2);
    action << a[0], a[1];
    ASSERT_TRUE((*world)->Step(action, &step).ok());
  }
  ASSERT_EQ(t.steps, (*world)->step_count());
  for (int i = 0; i < 2; ++i) {
    const auto path = (*world)->trajectory(i);
    EXPECT_TRUE(std::equal(path.begin(), path.end(), t.joint[static_cast<size_t>(i)].begin(),
                           t.joint[static_cast<size_t>(i)].end()));
    auto solo = sim::MultiAgentWorld::SimulateSolo(wo, Crossing(), i);
    ASSERT_TRUE(solo.ok());
    EXPECT_EQ(solo->positions, t.solo[static_cast<size_t>(i)]);
  }
  EXPECT_EQ(t.collision_events, (*world)->safety_stats().collision_events);
  EXPECT_EQ(t.min_margin_both, (*world)->safety_stats().min_margin_both);
  ExpectTrialConsistent(t, o);
  // The encounter bends at least one path away from its straight solo path.
  EXPECT_GT(t.total_dtw, 1.0);
  EXPECT_GT(t.min_margin_both, -0.05);
}

TEST(CoSafeEvalTest, EgoPolicyDrivesTheJointAndTheSoloRunOfAgentZero) {
  CoSafeEvalOptions o;
  o.world.max_steps = 100;
  o.ego_solo = EgoSoloReference::kPolicy;
  int calls = 0;
  // The ego stands still: it never reaches its goal, the neighbour does.
  const sim::EgoPolicy stand = [&calls](const Eigen::VectorXd& obs) {
    EXPECT_EQ(obs.size(), 3 * (8 + 9));
    ++calls;
    return Eigen::VectorXd(Eigen::VectorXd::Zero(2));
  };
  auto r = EvaluateCoSafeScenarios(o, {Parallel()}, stand);
  ASSERT_TRUE(r.ok()) << r.status();
  const CoSafeTrial& t = r->trials[0];
  ExpectTrialConsistent(t, o);
  EXPECT_EQ(t.steps, 100);
  EXPECT_EQ(t.reached[0], 0);
  EXPECT_EQ(t.reached[1], 0);  // 14 m need more than 100 steps
  EXPECT_DOUBLE_EQ(t.toc_s[0], 100 * 0.05);
  EXPECT_EQ(t.solo[0].size(), 101u);
  for (const Eigen::Vector2d& p : t.solo[0]) EXPECT_EQ(p, Eigen::Vector2d(2, 2));
  EXPECT_EQ(t.dtw[0], 0.0);
  EXPECT_EQ(calls, 100 + 100);  // joint run + agent 0's solo run
  EXPECT_EQ(r->success_rate, 0.0);

  // The default reference: the ego's PD nominal alone, whatever the policy.
  o.ego_solo = EgoSoloReference::kPd;
  calls = 0;
  auto pd = EvaluateCoSafeScenarios(o, {Parallel()}, stand);
  ASSERT_TRUE(pd.ok()) << pd.status();
  EXPECT_EQ(calls, 100);  // the joint run only
  sim::MultiAgentWorldOptions wo = o.world;
  wo.filter_ego = true;
  auto solo = sim::MultiAgentWorld::SimulateSolo(wo, Parallel(), 0);
  ASSERT_TRUE(solo.ok());
  EXPECT_EQ(pd->trials[0].solo[0], solo->positions);
  EXPECT_GT(pd->trials[0].dtw[0], 1.0);  // standing still is far from the straight path
  EXPECT_EQ(pd->trials[0].joint, t.joint);
}

TEST(CoSafeEvalTest, SeededTrialsUseSampleScenarioAndRepeatBitIdentically) {
  CoSafeEvalOptions o;
  o.trials = 5;
  o.seed = 77;
  auto a = EvaluateCoSafe(o, nullptr);
  auto b = EvaluateCoSafe(o, nullptr);
  ASSERT_TRUE(a.ok()) << a.status();
  ASSERT_TRUE(b.ok());
  sim::MultiAgentWorldOptions wo;
  wo.filter_ego = true;
  auto world = sim::MultiAgentWorld::Create(wo);
  ASSERT_TRUE(world.ok());
  ASSERT_EQ(a->trials.size(), 5u);
  for (size_t k = 0; k < 5; ++k) {
    const CoSafeTrial& t = a->trials[k];
    EXPECT_EQ(t.scenario_seed, 77 + k);
    const sim::Scenario s = (*world)->SampleScenario(77 + k);
    ASSERT_EQ(t.scenario.agents.size(), s.agents.size());
    for (size_t i = 0; i < s.agents.size(); ++i) {
      EXPECT_EQ(t.scenario.agents[i].start, s.agents[i].start);
      EXPECT_EQ(t.scenario.agents[i].goal, s.agents[i].goal);
      EXPECT_EQ(t.scenario.agents[i].velocity, s.agents[i].velocity);
      EXPECT_EQ(t.scenario.agents[i].d_s, s.agents[i].d_s);
      EXPECT_EQ(t.scenario.agents[i].alpha, s.agents[i].alpha);
    }
    ExpectSameTrial(t, b->trials[k]);
  }
  EXPECT_EQ(a->mean_total_dtw, b->mean_total_dtw);
  EXPECT_EQ(a->std_total_toc_s, b->std_total_toc_s);
  // A different seed gives different scenarios.
  o.seed = 78;
  auto c = EvaluateCoSafe(o, nullptr);
  ASSERT_TRUE(c.ok());
  EXPECT_NE(c->trials[0].scenario.agents[0].start, a->trials[0].scenario.agents[0].start);
  EXPECT_EQ(c->trials[0].joint, a->trials[1].joint);  // seed 78 + 0 == 77 + 1
}

TEST(CoSafeEvalTest, TwentyPdTrialsKeepMinDsAndAggregateTheirTrials) {
  CoSafeEvalOptions o;  // 2 agents, random D_s in [2, 5], alpha in [0.1, 1]
  auto r = EvaluateCoSafe(o, nullptr);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_EQ(r->trials.size(), 20u);
  std::vector<double> dtw_sum(2, 0.0), toc_sum(2, 0.0), totals_dtw, totals_toc;
  int64_t events = 0;
  double min_sep = std::numeric_limits<double>::infinity(), min_margin = min_sep;
  double min_both = min_sep;
  int successes = 0;
  for (const CoSafeTrial& t : r->trials) {
    ExpectTrialConsistent(t, o);
    for (size_t i = 0; i < 2; ++i) {
      dtw_sum[i] += t.dtw[i];
      toc_sum[i] += t.toc_s[i];
    }
    totals_dtw.push_back(t.total_dtw);
    totals_toc.push_back(t.total_toc_s);
    events += t.collision_events;
    min_sep = std::min(min_sep, t.min_separation);
    min_margin = std::min(min_margin, t.min_margin);
    min_both = std::min(min_both, t.min_margin_both);
    successes += t.reached[0] && t.reached[1] ? 1 : 0;
  }
  for (size_t i = 0; i < 2; ++i) {
    EXPECT_NEAR(r->mean_dtw[i], dtw_sum[i] / 20, 1e-9);
    EXPECT_NEAR(r->mean_toc_s[i], toc_sum[i] / 20, 1e-12);
  }
  auto mean_std = [](const std::vector<double>& v) {
    double m = 0;
    for (double x : v) m += x;
    m /= static_cast<double>(v.size());
    double ss = 0;
    for (double x : v) ss += (x - m) * (x - m);
    return std::pair<double, double>(m, std::sqrt(ss / static_cast<double>(v.size() - 1)));
  };
  const auto [md, sd] = mean_std(totals_dtw);
  const auto [mt, st] = mean_std(totals_toc);
  EXPECT_NEAR(r->mean_total_dtw, md, 1e-9);
  EXPECT_NEAR(r->std_total_dtw, sd, 1e-9);
  EXPECT_NEAR(r->mean_total_toc_s, mt, 1e-12);
  EXPECT_NEAR(r->std_total_toc_s, st, 1e-9);
  EXPECT_NEAR(r->mean_total_dtw, r->mean_dtw[0] + r->mean_dtw[1], 1e-9);
  EXPECT_EQ(r->collision_events, events);
  EXPECT_EQ(r->min_separation, min_sep);
  EXPECT_EQ(r->min_margin, min_margin);
  EXPECT_EQ(r->min_margin_both, min_both);
  EXPECT_DOUBLE_EQ(r->success_rate, successes / 20.0);
  // multi_agent_world.h: with every agent filtered, 2 agents with random D_s
  // and alpha keep min(D_s_i, D_s_j) (0 of 500 episodes below -5 cm); the
  // larger D_s is not guaranteed, so collision_events is only counted.
  EXPECT_GT(r->min_margin_both, -0.05);
  EXPECT_GT(r->mean_total_dtw, 0.0);
  EXPECT_GT(r->mean_total_toc_s, 0.0);
}

TEST(CoSafeEvalTest, FourAgentsAndNoSoloReference) {
  CoSafeEvalOptions o;
  o.world.num_agents = 4;
  o.trials = 3;
  o.solo_reference = false;
  auto r = EvaluateCoSafe(o, nullptr);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_EQ(r->mean_dtw.size(), 4u);
  for (const CoSafeTrial& t : r->trials) {
    ExpectTrialConsistent(t, o);
    EXPECT_TRUE(t.solo.empty());
    for (double d : t.dtw) EXPECT_TRUE(std::isnan(d));
    EXPECT_TRUE(std::isnan(t.total_dtw));
  }
  EXPECT_TRUE(std::isnan(r->mean_total_dtw));
  EXPECT_TRUE(std::isnan(r->mean_dtw[2]));
  EXPECT_GT(r->mean_total_toc_s, 0.0);
  EXPECT_TRUE(std::isfinite(r->std_total_toc_s));
}

TEST(CoSafeEvalTest, InvalidInputsNameTheField) {
  CoSafeEvalOptions o;
  o.trials = 0;
  EXPECT_THAT(ValidateCoSafeEvalOptions(o).message(), HasSubstr("CoSafeEvalOptions.trials"));
  EXPECT_EQ(EvaluateCoSafe(o, nullptr).status().code(), absl::StatusCode::kInvalidArgument);
  o.trials = 1;
  EXPECT_TRUE(ValidateCoSafeEvalOptions(o).ok());
  o.world.num_agents = 0;
  const absl::Status s = ValidateCoSafeEvalOptions(o);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("CoSafeEvalOptions.world"));
  EXPECT_THAT(s.message(), HasSubstr("num_agents"));
  o.world.num_agents = 2;

  auto empty = EvaluateCoSafeScenarios(o, {}, nullptr);
  EXPECT_EQ(empty.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(empty.status().message(), HasSubstr("scenarios"));
  sim::Scenario bad = Parallel();
  bad.agents[1].d_s = -1;
  auto b = EvaluateCoSafeScenarios(o, {Parallel(), bad}, nullptr);
  EXPECT_EQ(b.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(b.status().message(), HasSubstr("scenarios[1]"));

  const sim::EgoPolicy three = [](const Eigen::VectorXd&) {
    return Eigen::VectorXd(Eigen::VectorXd::Zero(3));
  };
  auto p = EvaluateCoSafe(o, three);
  EXPECT_EQ(p.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(p.status().message(), HasSubstr("trial[0]: step 0"));
  const sim::EgoPolicy nan = [](const Eigen::VectorXd&) {
    return Eigen::VectorXd(Eigen::VectorXd::Constant(2, std::nan("")));
  };
  EXPECT_THAT(EvaluateCoSafe(o, nan).status().message(), HasSubstr("finite"));
}

CoSafeEvalResult Made(std::vector<double> dtw, std::vector<double> toc, int64_t events) {
  CoSafeEvalResult r;
  r.mean_dtw = dtw;
  r.mean_toc_s = toc;
  r.mean_total_dtw = dtw[0] + dtw[1];
  r.mean_total_toc_s = toc[0] + toc[1];
  r.std_total_dtw = 5.0;
  r.std_total_toc_s = 0.5;
  r.collision_events = events;
  r.min_separation = 2.5;
  r.min_margin = -0.25;
  r.min_margin_both = 0.002;
  r.success_rate = 1.0;
  r.trials.resize(20);
  return r;
}

TEST(CoSafeEvalTest, CompareCoSafeReductionsOfTheTotals) {
  const CoSafeEvalResult base = Made({60.0, 40.0}, {20.0, 20.0}, 3);
  const CoSafeEvalResult co = Made({20.0, 15.9}, {15.0, 15.36}, 0);
  const CoSafeComparison c = CompareCoSafe(base, co);
  EXPECT_NEAR(c.dtw_reduction_percent, 64.1, 1e-9);  // (100 - 35.9) / 100
  EXPECT_NEAR(c.toc_reduction_percent, 24.1, 1e-9);  // (40 - 30.36) / 40
  const CoSafeComparison worse = CompareCoSafe(co, base);
  EXPECT_LT(worse.dtw_reduction_percent, 0.0);
  const CoSafeEvalResult zero = Made({0.0, 0.0}, {0.0, 0.0}, 0);
  EXPECT_TRUE(std::isnan(CompareCoSafe(zero, co).dtw_reduction_percent));
  EXPECT_TRUE(std::isnan(CompareCoSafe(zero, co).toc_reduction_percent));
}

TEST(CoSafeEvalTest, MarkdownTableHasTheRows) {
  const CoSafeEvalResult base = Made({60.0, 40.0}, {20.0, 20.0}, 3);
  const CoSafeEvalResult co = Made({20.0, 15.9}, {15.0, 15.36}, 0);
  const std::string md = CoSafeTableMarkdown("Two agents", base, co, kThesisDtwReduction2Agents,
                                             kThesisTocReduction2Agents);
  EXPECT_EQ(md.rfind("### Two agents\n", 0), 0u);
  EXPECT_THAT(md, HasSubstr("| 0 (ego) | 60.0 | 20.0 | 66.7 % | 20.00 | 15.00 | 25.0 % |"));
  EXPECT_THAT(md, HasSubstr("| 1 | 40.0 | 15.9 | 60.2 % | 20.00 | 15.36 | 23.2 % |"));
  EXPECT_THAT(md, HasSubstr("| total | 100.0 ± 5.0 | 35.9 ± 5.0 | 64.1 % | 40.00 ± 0.50 | "
                            "30.36 ± 0.50 | 24.1 % |"));
  EXPECT_THAT(md, HasSubstr("| thesis (total) | | | 64.1 % | | | 24.1 % |"));
  EXPECT_THAT(md, HasSubstr("| trials | 20 | 20 |"));
  EXPECT_THAT(md, HasSubstr("| collision events (pair inside max(D_s_i, D_s_j)) | 3 | 0 |"));
  EXPECT_THAT(md, HasSubstr("| min separation [m] | 2.500 | 2.500 |"));
  EXPECT_THAT(md, HasSubstr("| success rate (every agent reached its goal) | 100.0 % | 100.0 % |"));
  // Every line of the first table has the header's 8 separators.
  const std::string first = md.substr(0, md.find("\n\n", md.find("| agent")));
  size_t lines = 0;
  for (size_t pos = first.find("\n|"); pos != std::string::npos; pos = first.find("\n|", pos + 1)) {
    const std::string line = first.substr(pos + 1, first.find('\n', pos + 1) - pos - 1);
    EXPECT_EQ(std::count(line.begin(), line.end(), '|'), 8) << line;
    ++lines;
  }
  EXPECT_EQ(lines, 2u + 2u + 2u);  // header, rule, 2 agents, total, thesis
  const std::string no_thesis = CoSafeTableMarkdown("T", base, co);
  EXPECT_THAT(no_thesis, Not(HasSubstr("thesis")));
  CoSafeEvalResult nan = co;
  nan.mean_total_dtw = std::nan("");
  nan.mean_dtw[1] = std::nan("");
  const std::string with_nan = CoSafeTableMarkdown("T", base, nan, std::nan(""), 24.1);
  EXPECT_THAT(with_nan, HasSubstr("| 1 | 40.0 | — | — |"));
  EXPECT_THAT(with_nan, HasSubstr("| thesis (total) | | | — | | | 24.1 % |"));
}

}  // namespace
}  // namespace cosafe::experiment
