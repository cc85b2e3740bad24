#include "libs/sim/multi_agent_world.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <memory>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "libs/safety/cbf_qp_filter.h"
#include "libs/safety/pairwise_cbf.h"
#include "tests/support/alloc_counter.h"

namespace cosafe::sim {
namespace {

using ::testing::HasSubstr;

constexpr double kTol = 1e-12;

std::unique_ptr<MultiAgentWorld> MakeWorld(const MultiAgentWorldOptions& options) {
  absl::StatusOr<std::unique_ptr<MultiAgentWorld>> world = MultiAgentWorld::Create(options);
  EXPECT_TRUE(world.ok()) << world.status();
  return std::move(world).value();
}

AgentSpec Spec(Eigen::Vector2d start, Eigen::Vector2d goal, double d_s, double alpha,
               Eigen::Vector2d velocity = Eigen::Vector2d::Zero()) {
  AgentSpec spec;
  spec.start = start;
  spec.goal = goal;
  spec.velocity = velocity;
  spec.d_s = d_s;
  spec.alpha = alpha;
  return spec;
}

Eigen::VectorXd Action(double ax, double ay) {
  Eigen::VectorXd a(2);
  a << ax, ay;
  return a;
}

Eigen::VectorXd PdAction(const MultiAgentWorld& world) {
  const Eigen::Vector2d pd = world.PdNominal(0);
  return Action(pd[0], pd[1]);
}

// Every element in [0, 1] (a plain loop: GCC 12 -march=native warns
// spuriously on Eigen's vectorised minCoeff here).
bool InUnitBox(const Eigen::VectorXd& x) {
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    if (!(x[i] >= 0.0 && x[i] <= 1.0)) return false;
  }
  return true;
}

double Cross(const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  return a.x() * b.y() - a.y() * b.x();
}

// Proper-or-touching intersection of [a, b] and [c, d] (non-collinear case).
bool Intersect(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& c,
               const Eigen::Vector2d& d) {
  return Cross(b - a, c - a) * Cross(b - a, d - a) <= 0.0 &&
         Cross(d - c, a - c) * Cross(d - c, b - c) <= 0.0;
}

TEST(MultiAgentWorldTest, OneStepByHand) {
  MultiAgentWorldOptions options;  // dt 0.05, a_max 2, k_p 1, k_d 2.5
  auto world = MakeWorld(options);
  Scenario scenario;
  scenario.agents = {Spec({2, 2}, {18, 2}, 2.0, 0.5),
                     Spec({18, 18}, {2, 18}, 2.0, 0.5, {0.0, -1.0})};
  Eigen::VectorXd obs;
  ASSERT_TRUE(world->ResetToScenario(scenario, &obs).ok());
  StepResult result;
  ASSERT_TRUE(world->Step(Action(1.0, -0.5), &result).ok());
  // Ego: p' = p + v dt + a dt^2/2 = (2 + 0.00125, 2 - 0.000625); v' = a dt = (0.05, -0.025).
  const auto& ego = world->agent_state(0);
  EXPECT_NEAR(ego.p.x(), 2.00125, kTol);
  EXPECT_NEAR(ego.p.y(), 1.999375, kTol);
  EXPECT_NEAR(ego.v.x(), 0.05, kTol);
  EXPECT_NEAR(ego.v.y(), -0.025, kTol);
  // Neighbour (22.6 m away, its CBF row inactive): a_nom = k_p (g - p) - k_d v
  // = (-16, 0) - 2.5 (0, -1) = (-16, 2.5), scaled by 2/16 -> (-2, 0.3125).
  // p' = (18 - 0.0025, 18 - 0.05 + 0.3125 * 0.00125) = (17.9975, 17.950390625),
  // v' = (-0.1, -1 + 0.015625) = (-0.1, -0.984375).
  EXPECT_NEAR(world->applied_action(1).x(), -2.0, 1e-9);
  EXPECT_NEAR(world->applied_action(1).y(), 0.3125, 1e-9);
  const auto& nb = world->agent_state(1);
  EXPECT_NEAR(nb.p.x(), 17.9975, 1e-9);
  EXPECT_NEAR(nb.p.y(), 17.950390625, 1e-9);
  EXPECT_NEAR(nb.v.x(), -0.1, 1e-9);
  EXPECT_NEAR(nb.v.y(), -0.984375, 1e-9);
  EXPECT_FALSE(result.info.action_clipped);
  EXPECT_FALSE(result.info.unsafe);
  EXPECT_EQ(world->step_count(), 1);
  ASSERT_EQ(world->trajectory(1).size(), 2u);
  EXPECT_EQ(world->trajectory(1)[1], nb.p);
}

TEST(MultiAgentWorldTest, ObservationLayoutAndNormalisation) {
  MultiAgentWorldOptions options;
  options.num_agents = 3;  // m = 2 by default
  auto world = MakeWorld(options);
  ASSERT_EQ(world->num_observed(), 2);
  ASSERT_EQ(world->frame_dim(), 8 + 2 * 9);
  ASSERT_EQ(world->observation_dim(), 3 * 26);
  Scenario scenario;
  scenario.agents = {Spec({2, 2}, {18, 6}, 3.5, 0.3, {4.0, -2.0}),
                     Spec({14, 2}, {4, 16}, 4.5, 0.7),   // B, 12 m away
                     Spec({2, 12}, {20, 0}, 2.0, 0.9)};  // A, 10 m away: nearest
  Eigen::VectorXd obs;
  ASSERT_TRUE(world->ResetToScenario(scenario, &obs).ok());
  ASSERT_EQ(obs.size(), world->observation_dim());
  EXPECT_TRUE(InUnitBox(obs));
  const Eigen::VectorXd f = obs.tail(world->frame_dim());
  // Ego: p / 20, (v + 8) / 16, g / 20, h_e, alpha_e.
  EXPECT_NEAR(f[0], 0.1, kTol);
  EXPECT_NEAR(f[1], 0.1, kTol);
  EXPECT_NEAR(f[2], 0.75, kTol);
  EXPECT_NEAR(f[3], 0.375, kTol);
  EXPECT_NEAR(f[4], 0.9, kTol);
  EXPECT_NEAR(f[5], 0.3, kTol);
  // h_e = min over j with the ego's model: vs B, dp = (-12, 0), dv = (4, -2):
  // -48/12 + sqrt(2 (12 - 3.5)) = -4 + sqrt(17); vs A: 20/10 + sqrt(13).
  EXPECT_NEAR(f[6], (-4.0 + std::sqrt(17.0) + 10.0) / 25.0, kTol);
  EXPECT_NEAR(f[7], 0.3, kTol);
  // Slot 0 = A (nearest): h_A with A's model: dp = (0, 10), dv = (-4, 2):
  // 20/10 + sqrt(2 (10 - 2)) = 6 -> (6 + 10) / 25 = 0.64.
  const int s0 = 8;
  EXPECT_NEAR(f[s0 + 0], 0.1, kTol);
  EXPECT_NEAR(f[s0 + 1], 0.6, kTol);
  EXPECT_NEAR(f[s0 + 2], 0.5, kTol);
  EXPECT_NEAR(f[s0 + 3], 0.5, kTol);
  EXPECT_NEAR(f[s0 + 4], 1.0, kTol);
  EXPECT_NEAR(f[s0 + 5], 0.0, kTol);
  EXPECT_NEAR(f[s0 + 6], 0.64, kTol);
  EXPECT_NEAR(f[s0 + 7], 0.9, kTol);
  EXPECT_EQ(f[s0 + 8], 1.0);
  // Slot 1 = B: dp = (12, 0), dv = (-4, 2): -4 + sqrt(2 (12 - 4.5)) = -4 + sqrt(15).
  const int s1 = 17;
  EXPECT_NEAR(f[s1 + 0], 0.7, kTol);
  EXPECT_NEAR(f[s1 + 1], 0.1, kTol);
  EXPECT_NEAR(f[s1 + 6], (-4.0 + std::sqrt(15.0) + 10.0) / 25.0, kTol);
  EXPECT_NEAR(f[s1 + 7], 0.7, kTol);
  EXPECT_EQ(f[s1 + 8], 1.0);
  // Reset fills every stacked frame with the first one.
  EXPECT_EQ(obs.head(26), f);
  EXPECT_EQ(obs.segment(26, 26), f);
}

TEST(MultiAgentWorldTest, ObservationClipsOutOfRangeValues) {
  MultiAgentWorldOptions options;
  options.num_agents = 2;
  auto world = MakeWorld(options);
  Scenario scenario;
  scenario.agents = {Spec({10, 10}, {0, 0}, 2.0, 0.5, {30.0, -30.0}),
                     Spec({10, 20}, {20, 20}, 2.0, 0.5)};
  Eigen::VectorXd obs;
  ASSERT_TRUE(world->ResetToScenario(scenario, &obs).ok());
  const Eigen::VectorXd f = obs.tail(world->frame_dim());
  EXPECT_EQ(f[2], 1.0);  // v_x = 30 > 8
  EXPECT_EQ(f[3], 0.0);  // v_y = -30 < -8
  EXPECT_TRUE(InUnitBox(obs));
}

TEST(MultiAgentWorldTest, FrameStackShiftsOldestFirst) {
  MultiAgentWorldOptions options;
  auto world = MakeWorld(options);
  Scenario scenario;
  scenario.agents = {Spec({0, 10}, {20, 10}, 2.0, 0.5), Spec({10, 0}, {10, 20}, 2.0, 0.5)};
  Eigen::VectorXd obs0;
  ASSERT_TRUE(world->ResetToScenario(scenario, &obs0).ok());
  const int f = world->frame_dim();
  StepResult r1, r2;
  ASSERT_TRUE(world->Step(Action(2, 0), &r1).ok());
  ASSERT_TRUE(world->Step(Action(2, 0), &r2).ok());
  const Eigen::VectorXd frame0 = obs0.tail(f);
  const Eigen::VectorXd frame1 = r1.observation.tail(f);
  const Eigen::VectorXd frame2 = r2.observation.tail(f);
  EXPECT_NE(frame0, frame1);
  EXPECT_NE(frame1, frame2);
  EXPECT_EQ(r1.observation.head(f), frame0);
  EXPECT_EQ(r1.observation.segment(f, f), frame0);
  EXPECT_EQ(r2.observation.head(f), frame0);
  EXPECT_EQ(r2.observation.segment(f, f), frame1);
  // The ego's x position grows by v dt + a dt^2 / 2 each step.
  EXPECT_NEAR(frame1[0] * 20.0, 0.0025, kTol);
  EXPECT_NEAR(frame2[0] * 20.0, 0.01, kTol);
}

TEST(MultiAgentWorldTest, SoloObservationZeroPadsWithMask) {
  MultiAgentWorldOptions options;
  options.num_agents = 3;  // m = 2, but solo there are no neighbours
  Scenario scenario;
  scenario.agents = {Spec({0, 10}, {20, 10}, 2.0, 0.5), Spec({10, 0}, {10, 20}, 3.0, 0.5),
                     Spec({20, 5}, {0, 5}, 4.0, 0.5)};
  int calls = 0;
  bool padded = true;
  bool in_range = true;
  EgoPolicy policy = [&](const Eigen::VectorXd& obs) {
    ++calls;
    if (obs.size() != 3 * 26) {
      padded = false;
      return Action(0, 0);
    }
    for (int frame = 0; frame < 3; ++frame) {
      const Eigen::VectorXd slots = obs.segment(frame * 26 + 8, 18);
      padded = padded && slots.isZero(0.0);
      // h_e without neighbours is obs_h_max -> 1.
      padded = padded && obs[frame * 26 + 6] == 1.0;
    }
    in_range = in_range && InUnitBox(obs);
    return Action(2, 0);
  };
  absl::StatusOr<SoloTrajectory> solo = MultiAgentWorld::SimulateSolo(options, scenario, 0, policy);
  ASSERT_TRUE(solo.ok()) << solo.status();
  EXPECT_GT(calls, 0);
  EXPECT_TRUE(padded);
  EXPECT_TRUE(in_range);
}

TEST(MultiAgentWorldTest, OptionErrorsNameTheField) {
  auto expect_error = [](MultiAgentWorldOptions o, const char* field) {
    absl::StatusOr<std::unique_ptr<MultiAgentWorld>> world = MultiAgentWorld::Create(o);
    ASSERT_FALSE(world.ok()) << field;
    EXPECT_EQ(world.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(world.status().message(), HasSubstr(field));
  };
  MultiAgentWorldOptions o;
  {
    auto b = o;
    b.d_s_min = 5.0;
    b.d_s_max = 2.0;
    expect_error(b, "d_s_min");
  }
  {
    auto b = o;
    b.alpha_max = 1.5;
    expect_error(b, "alpha_max");
  }
  {
    auto b = o;
    b.alpha_min = -0.1;
    expect_error(b, "alpha_min");
  }
  {
    auto b = o;
    b.num_agents = 3;
    b.num_observed = 3;
    expect_error(b, "num_observed");
  }
  {
    auto b = o;
    b.num_agents = 0;
    expect_error(b, "num_agents");
  }
  {
    auto b = o;
    b.dt = 0.0;
    expect_error(b, "dt");
  }
  {
    auto b = o;
    b.obs_h_min = 15.0;
    expect_error(b, "obs_h_min");
  }
  {
    auto b = o;
    b.frame_stack = 0;
    expect_error(b, "frame_stack");
  }
  {
    auto b = o;
    b.co_safe_epsilon = std::numeric_limits<double>::quiet_NaN();
    expect_error(b, "co_safe_epsilon");
  }
  {
    auto b = o;
    b.alpha_estimator.forgetting = 0.0;
    expect_error(b, "alpha_estimator.forgetting");
  }
  {
    auto b = o;
    b.alpha_estimator.prior_alpha = 1.5;
    expect_error(b, "alpha_estimator.prior_alpha");
  }
  // Equal bounds fix the value; defaults are valid.
  auto fixed = o;
  fixed.d_s_min = fixed.d_s_max = 3.0;
  fixed.alpha_min = fixed.alpha_max = 0.4;
  auto world = MakeWorld(fixed);
  const Scenario s = world->SampleScenario(7);
  for (const AgentSpec& a : s.agents) {
    EXPECT_EQ(a.d_s, 3.0);
    EXPECT_EQ(a.alpha, 0.4);
  }
  EXPECT_TRUE(MultiAgentWorld::Create(o).ok());
  o.num_agents = 5;
  EXPECT_EQ(MakeWorld(o)->num_observed(), 3);
  o.num_agents = 4;
  EXPECT_EQ(MakeWorld(o)->num_observed(), 3);
  o.num_agents = 2;
  EXPECT_EQ(MakeWorld(o)->num_observed(), 1);
}

TEST(MultiAgentWorldTest, ScenarioErrorsNameTheField) {
  auto world = MakeWorld(MultiAgentWorldOptions{});
  Scenario scenario;
  scenario.agents = {Spec({0, 10}, {20, 10}, 2.0, 0.5), Spec({10, 0}, {10, 20}, -1.0, 0.5)};
  Eigen::VectorXd obs;
  absl::Status s = world->ResetToScenario(scenario, &obs);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("scenario.agents[1].d_s"));
  scenario.agents[1].d_s = 2.0;
  scenario.agents[0].goal.x() = 21.0;
  EXPECT_THAT(world->ResetToScenario(scenario, &obs).message(),
              HasSubstr("scenario.agents[0].goal[0]"));
  scenario.agents.pop_back();
  EXPECT_FALSE(world->ResetToScenario(scenario, &obs).ok());
}

TEST(MultiAgentWorldTest, SeedsReproduceEpisodesBitForBit) {
  MultiAgentWorldOptions options;
  options.num_agents = 4;
  auto a = MakeWorld(options);
  auto b = MakeWorld(options);
  auto c = MakeWorld(options);
  Eigen::VectorXd oa, ob, oc;
  ASSERT_TRUE(a->Reset(1234, &oa).ok());
  ASSERT_TRUE(b->Reset(1234, &ob).ok());
  ASSERT_TRUE(c->Reset(1235, &oc).ok());
  EXPECT_EQ(oa, ob);
  EXPECT_NE(oa, oc);
  StepResult ra, rb;
  for (int t = 0; t < 400 && !a->episode_over(); ++t) {
    const Eigen::VectorXd action = Action(std::sin(0.1 * t), std::cos(0.07 * t));
    ASSERT_TRUE(a->Step(action, &ra).ok());
    ASSERT_TRUE(b->Step(action, &rb).ok());
    ASSERT_EQ(ra.observation, rb.observation) << t;
    ASSERT_EQ(ra.reward, rb.reward) << t;
    ASSERT_EQ(ra.terminated, rb.terminated);
    ASSERT_EQ(ra.truncated, rb.truncated);
    ASSERT_EQ(ra.info.signed_distance, rb.info.signed_distance);
  }
  EXPECT_EQ(a->State(), b->State());
}

TEST(MultiAgentWorldTest, LonePdAgentReachesGoalWithoutOvershoot) {
  MultiAgentWorldOptions options;
  options.num_agents = 1;
  auto world = MakeWorld(options);
  int worst = 0;
  for (uint64_t seed = 0; seed < 100; ++seed) {
    Scenario scenario = world->SampleScenario(seed);
    if (seed == 0) scenario.agents[0] = Spec({0, 0}, {20, 20}, 2.0, 0.5);  // the longest travel
    Eigen::VectorXd obs;
    ASSERT_TRUE(world->ResetToScenario(scenario, &obs).ok());
    const Eigen::Vector2d start = scenario.agents[0].start;
    const Eigen::Vector2d goal = scenario.agents[0].goal;
    const double length = (goal - start).norm();
    const Eigen::Vector2d dir = (goal - start) / length;
    StepResult r;
    double max_progress = 0.0;
    double max_off_line = 0.0;
    while (!world->episode_over()) {
      ASSERT_TRUE(world->Step(PdAction(*world), &r).ok());
      const Eigen::Vector2d d = world->agent_state(0).p - start;
      max_progress = std::max(max_progress, d.dot(dir));
      max_off_line = std::max(max_off_line, std::abs(Cross(dir, d)));
    }
    EXPECT_TRUE(r.terminated) << seed;
    EXPECT_GE(world->goal_step(0), 1) << seed;
    EXPECT_LT(world->goal_step(0), 250) << seed;
    worst = std::max(worst, world->goal_step(0));
    EXPECT_LE(max_progress, length + 1e-9) << "overshoot, seed " << seed;
    EXPECT_LT(max_off_line, 1e-9) << "left the straight segment, seed " << seed;
  }
  // Over the full horizon (a goal disc too small to end the episode) the
  // agent settles on the goal without passing it.
  options.goal_radius = 1e-9;
  Scenario scenario;
  scenario.agents = {Spec({0, 3}, {20, 3}, 2.0, 0.5)};
  auto hold = MakeWorld(options);
  Eigen::VectorXd obs;
  ASSERT_TRUE(hold->ResetToScenario(scenario, &obs).ok());
  StepResult r;
  double max_x = 0.0;
  while (!hold->episode_over()) {
    ASSERT_TRUE(hold->Step(PdAction(*hold), &r).ok());
    max_x = std::max(max_x, hold->agent_state(0).p.x());
  }
  EXPECT_TRUE(r.truncated);
  EXPECT_EQ(hold->step_count(), 400);
  EXPECT_LE(max_x, 20.0);
  EXPECT_NEAR(hold->agent_state(0).p.x(), 20.0, 5e-3);  // over-damped tail
  RecordProperty("worst_goal_step", worst);
}

TEST(MultiAgentWorldTest, RandomisedSegmentsCrossAndStartsSeparate) {
  for (bool all_pairs : {false, true}) {
    MultiAgentWorldOptions options;
    options.num_agents = 4;
    options.all_pairs_cross = all_pairs;
    auto world = MakeWorld(options);
    for (uint64_t seed = 0; seed < 300; ++seed) {
      const Scenario s = world->SampleScenario(seed);
      ASSERT_EQ(s.agents.size(), 4u);
      for (size_t i = 0; i < 4; ++i) {
        const AgentSpec& a = s.agents[i];
        EXPECT_GE(a.d_s, 2.0);
        EXPECT_LE(a.d_s, 5.0);
        EXPECT_GE(a.alpha, 0.1);
        EXPECT_LE(a.alpha, 1.0);
        // On the border.
        const bool border = a.start.x() == 0 || a.start.x() == 20 || a.start.y() == 0 ||
                            a.start.y() == 20;
        EXPECT_TRUE(border) << seed;
        for (size_t j = 0; j < i; ++j) {
          const AgentSpec& b = s.agents[j];
          EXPECT_GT((a.start - b.start).norm(), std::max(a.d_s, b.d_s)) << seed;
          if (j == 0 || all_pairs) {
            EXPECT_TRUE(Intersect(a.start, a.goal, b.start, b.goal))
                << "seed " << seed << " agents " << i << "," << j;
          }
        }
      }
    }
  }
}

TEST(MultiAgentWorldTest, ProgressRewardByHand) {
  MultiAgentWorldOptions options;
  options.num_agents = 1;
  options.lambda_progress = 10.0;
  auto world = MakeWorld(options);
  Scenario scenario;
  scenario.agents = {Spec({0, 10}, {20, 10}, 2.0, 0.5, {1.0, 0.0})};
  Eigen::VectorXd obs;
  ASSERT_TRUE(world->ResetToScenario(scenario, &obs).ok());
  StepResult r;
  ASSERT_TRUE(world->Step(Action(0, 0), &r).ok());
  // d: 20 -> 19.95, r_prog = 10 * 0.05 = 0.5.
  EXPECT_NEAR(world->last_step().r_prog, 0.5, 1e-12);
  EXPECT_NEAR(r.reward, 0.5, 1e-12);
  // Moving away is penalised: x' = 0.05 + 0.05 - 0.0025 -> d from 19.95 to 19.9025.
  ASSERT_TRUE(world->Step(Action(-2, 0), &r).ok());
  EXPECT_NEAR(r.reward, 10.0 * (19.95 - 19.9025), 1e-9);
}

TEST(MultiAgentWorldTest, SafetyRewardIsNonPositiveAndSignalsClosing) {
  MultiAgentWorldOptions options;
  auto world = MakeWorld(options);
  // Head-on: ego (alpha_e = 0) accelerates towards a parked neighbour 6 m
  // away, so its own h decreases: the condition h1 - h0 >= 0 is violated.
  Scenario scenario;
  scenario.agents = {Spec({5, 10}, {20, 10}, 2.0, 0.0, {2.0, 0.0}),
                     Spec({11, 10}, {11, 10}, 2.0, 0.5)};
  Eigen::VectorXd obs;
  ASSERT_TRUE(world->ResetToScenario(scenario, &obs).ok());
  // h0 = -2 + sqrt(2 (6 - 2)) = 0.83 > 0.
  const double h0 = safety::PairwiseCbf(world->agent_state(0), world->agent_state(1),
                                        safety::SafetyModel{2.0, 2.0});
  EXPECT_NEAR(h0, -2.0 + std::sqrt(8.0), kTol);
  StepResult r;
  ASSERT_TRUE(world->Step(Action(2, 0), &r).ok());
  const auto& d = world->last_step();
  const double h1 = safety::PairwiseCbf(world->agent_state(0), world->agent_state(1),
                                        safety::SafetyModel{2.0, 2.0});
  EXPECT_NEAR(d.h_ego[0], h1, kTol);
  EXPECT_NEAR(d.ego_condition[0], h1 - h0, kTol);  // alpha_e = 0
  EXPECT_LT(d.ego_condition[0], 0.0);
  EXPECT_NEAR(d.r_safe, d.ego_condition[0], kTol);
  EXPECT_LT(d.r_safe, 0.0);
  EXPECT_NEAR(r.reward, d.r_prog + d.r_safe + d.r_co_safe, kTol);
  // Far apart and still: the condition holds, r_safe = 0.
  scenario.agents = {Spec({0, 0}, {0, 0}, 2.0, 0.5), Spec({20, 20}, {20, 20}, 2.0, 0.5)};
  ASSERT_TRUE(world->ResetToScenario(scenario, &obs).ok());
  ASSERT_TRUE(world->Step(Action(0, 0), &r).ok());
  EXPECT_GT(world->last_step().ego_condition[0], 0.0);
  EXPECT_EQ(world->last_step().r_safe, 0.0);
}

TEST(MultiAgentWorldTest, CoSafeRewardCountsNeighbours) {
  MultiAgentWorldOptions options;
  options.num_agents = 3;
  auto world = MakeWorld(options);
  // Ego at the centre accelerates diagonally towards A (above) and B (left),
  // both parked at their goals. With alpha_j = 0 the eq. 2.4 value is
  // h_j(x1) - h_j(x0) < 0 < epsilon; with alpha_j = 1 it is h_j(x1) > 0.1.
  auto run = [&](double alpha_a, double alpha_b) {
    Scenario scenario;
    scenario.agents = {Spec({10, 10}, {10, 10}, 2.0, 0.5), Spec({10, 16}, {10, 16}, 2.0, alpha_a),
                       Spec({4, 10}, {4, 10}, 2.0, alpha_b)};
    Eigen::VectorXd obs;
    EXPECT_TRUE(world->ResetToScenario(scenario, &obs).ok());
    const double ha0 = world->last_step().h_neighbour[0];
    StepResult r;
    EXPECT_TRUE(world->Step(Action(-2, 2), &r).ok());
    const auto& d = world->last_step();
    EXPECT_NEAR(d.cbf_condition_approx[0], d.h_neighbour[0] - (1 - alpha_a) * ha0, kTol);
    const double expected = world->options().use_safety_rewards
                                ? d.r_prog + d.r_safe + d.r_co_safe
                                : d.r_prog;
    EXPECT_NEAR(r.reward, expected, kTol);
    return d.r_co_safe;
  };
  EXPECT_EQ(run(0.0, 0.0), -2.0);
  EXPECT_EQ(run(0.0, 1.0), -1.0);
  EXPECT_EQ(run(1.0, 1.0), 0.0);
  // The ground truth is j's own condition with the ego at constant velocity:
  // j parked, ego at rest at x_k -> h_j unchanged, condition = alpha_j h_j.
  run(0.5, 0.5);
  const auto& d = world->last_step();
  const double h_a0 = std::sqrt(2.0 * (6.0 - 2.0));
  EXPECT_NEAR(d.cbf_condition_true[0], 0.5 * h_a0, 1e-9);
  // Stage 1: only r_prog.
  options.use_safety_rewards = false;
  world = MakeWorld(options);
  run(0.0, 0.0);
  EXPECT_EQ(world->last_step().r_co_safe, -2.0);
}

TEST(MultiAgentWorldTest, StageOneRewardIsProgressOnly) {
  MultiAgentWorldOptions options;
  options.num_agents = 3;
  options.use_safety_rewards = false;
  auto world = MakeWorld(options);
  Scenario scenario;
  scenario.agents = {Spec({10, 10}, {10, 10}, 2.0, 0.5), Spec({10, 16}, {10, 16}, 2.0, 0.0),
                     Spec({4, 10}, {4, 10}, 2.0, 0.0)};
  Eigen::VectorXd obs;
  ASSERT_TRUE(world->ResetToScenario(scenario, &obs).ok());
  StepResult r;
  ASSERT_TRUE(world->Step(Action(-2, 2), &r).ok());
  EXPECT_EQ(world->last_step().r_co_safe, -2.0);
  EXPECT_EQ(r.reward, world->last_step().r_prog);
}

TEST(MultiAgentWorldTest, BadActionsRejectedStateUnchanged) {
  MultiAgentWorldOptions options;
  options.num_agents = 3;
  auto world = MakeWorld(options);
  StepResult r;
  EXPECT_EQ(world->Step(Action(0, 0), &r).code(), absl::StatusCode::kFailedPrecondition);
  Eigen::VectorXd obs;
  ASSERT_TRUE(world->Reset(5, &obs).ok());
  ASSERT_TRUE(world->Step(Action(1, 1), &r).ok());
  const Eigen::VectorXd before = world->State();
  Eigen::VectorXd wrong(3);
  wrong << 0, 0, 0;
  EXPECT_EQ(world->Step(wrong, &r).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(world->Step(Action(std::nan(""), 0), &r).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(world->Step(Action(0, std::numeric_limits<double>::infinity()), &r).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(world->State(), before);
  EXPECT_EQ(world->step_count(), 1);
  EXPECT_EQ(world->trajectory(0).size(), 2u);
  // Out-of-range actions are clipped and reported.
  ASSERT_TRUE(world->Step(Action(5, -1), &r).ok());
  EXPECT_TRUE(r.info.action_clipped);
  EXPECT_DOUBLE_EQ(r.info.action_clip_amount, 3.0);
  EXPECT_EQ(world->applied_action(0).x(), 2.0);
  EXPECT_EQ(world->applied_action(0).y(), -1.0);
}

TEST(MultiAgentWorldTest, SoloModeEqualsOneAgentWorld) {
  MultiAgentWorldOptions options;
  options.num_agents = 3;
  auto world = MakeWorld(options);
  const Scenario scenario = world->SampleScenario(99);
  MultiAgentWorldOptions one = options;
  one.num_agents = 1;
  auto lone = MakeWorld(one);
  for (int agent = 0; agent < 3; ++agent) {
    // Agent 0 follows a fixed policy, the others their PD controller.
    EgoPolicy policy = [](const Eigen::VectorXd&) { return Action(1.5, -0.25); };
    absl::StatusOr<SoloTrajectory> solo =
        MultiAgentWorld::SimulateSolo(options, scenario, agent, policy);
    ASSERT_TRUE(solo.ok()) << solo.status();
    Scenario single;
    single.agents = {scenario.agents[static_cast<size_t>(agent)]};
    Eigen::VectorXd obs;
    ASSERT_TRUE(lone->ResetToScenario(single, &obs).ok());
    StepResult r;
    while (!lone->episode_over()) {
      ASSERT_TRUE(lone->Step(agent == 0 ? Action(1.5, -0.25) : PdAction(*lone), &r).ok());
    }
    const auto expected = lone->trajectory(0);
    ASSERT_EQ(solo->positions.size(), expected.size()) << agent;
    for (size_t t = 0; t < expected.size(); ++t) ASSERT_EQ(solo->positions[t], expected[t]) << t;
    EXPECT_EQ(solo->goal_step, lone->goal_step(0));
    if (agent > 0) {
      EXPECT_GT(solo->goal_step, 0);
    }
  }
  EXPECT_FALSE(MultiAgentWorld::SimulateSolo(options, scenario, 3).ok());
}

TEST(MultiAgentWorldTest, EpisodeEndsWhenAllReachedAndRejectsFurtherSteps) {
  MultiAgentWorldOptions options;
  options.num_agents = 2;
  options.filter_ego = true;
  auto world = MakeWorld(options);
  Eigen::VectorXd obs;
  ASSERT_TRUE(world->Reset(3, &obs).ok());
  StepResult r;
  while (!world->episode_over()) ASSERT_TRUE(world->Step(PdAction(*world), &r).ok());
  EXPECT_TRUE(r.terminated);
  EXPECT_FALSE(r.truncated);
  EXPECT_GE(world->goal_step(0), 1);
  EXPECT_GE(world->goal_step(1), 1);
  EXPECT_EQ(std::max(world->goal_step(0), world->goal_step(1)), world->step_count());
  EXPECT_EQ(world->Step(Action(0, 0), &r).code(), absl::StatusCode::kFailedPrecondition);

  // Truncation at max_steps when the goal is out of reach in time.
  options.max_steps = 10;
  world = MakeWorld(options);
  ASSERT_TRUE(world->Reset(3, &obs).ok());
  int steps = 0;
  while (!world->episode_over()) {
    ASSERT_TRUE(world->Step(Action(0, 0), &r).ok());
    ++steps;
  }
  EXPECT_EQ(steps, 10);
  EXPECT_TRUE(r.truncated);
  EXPECT_FALSE(r.terminated);
}

TEST(MultiAgentWorldTest, UnsafeInfoAndStatistics) {
  MultiAgentWorldOptions options;
  auto world = MakeWorld(options);
  // Ego (D_s 2) 2.5 m from a neighbour with D_s 4: inside the neighbour's
  // distance (a collision of the pair) but outside min(2, 4): not unsafe.
  Scenario scenario;
  scenario.agents = {Spec({10, 10}, {10, 10}, 2.0, 0.5), Spec({12.5, 10}, {12.5, 10}, 4.0, 0.5)};
  Eigen::VectorXd obs;
  ASSERT_TRUE(world->ResetToScenario(scenario, &obs).ok());
  StepResult r;
  ASSERT_TRUE(world->Step(Action(0, 0), &r).ok());
  EXPECT_FALSE(r.info.unsafe);
  EXPECT_EQ(r.info.cost, 0.0);
  EXPECT_GT(r.info.signed_distance, 0.0);
  EXPECT_LT(r.info.signed_distance, 0.6);  // 2.5 m - 2 m, the neighbour backs off a little
  EXPECT_GE(world->safety_stats().collision_pair_steps, 2);
  EXPECT_EQ(world->safety_stats().collision_events, 1);
  EXPECT_LT(world->safety_stats().min_margin, 0.0);
  // 1.5 m apart: inside both -> unsafe, cost 1.
  scenario.agents[1].start = {11.5, 10};
  scenario.agents[1].goal = {11.5, 10};
  ASSERT_TRUE(world->ResetToScenario(scenario, &obs).ok());
  ASSERT_TRUE(world->Step(Action(0, 0), &r).ok());
  EXPECT_TRUE(r.info.unsafe);
  EXPECT_EQ(r.info.cost, 1.0);
  EXPECT_LE(r.info.signed_distance, 0.0);
  EXPECT_EQ(world->safety_stats().ego_unsafe_steps, 1);
  EXPECT_LE(world->safety_stats().min_separation, 1.5 + 1e-9);
}

TEST(MultiAgentWorldTest, SetStateRestartsTheClock) {
  MultiAgentWorldOptions options;
  auto world = MakeWorld(options);
  Eigen::VectorXd obs;
  EXPECT_EQ(world->SetState(Eigen::VectorXd::Zero(8), &obs).code(),
            absl::StatusCode::kFailedPrecondition);
  ASSERT_TRUE(world->Reset(11, &obs).ok());
  StepResult r;
  ASSERT_TRUE(world->Step(Action(1, 0), &r).ok());
  Eigen::VectorXd state(8);
  state << 1, 2, 0.5, 0, 15, 16, 0, -0.5;
  ASSERT_TRUE(world->SetState(state, &obs).ok());
  EXPECT_EQ(world->State(), state);
  EXPECT_EQ(world->step_count(), 0);
  EXPECT_NEAR(obs[0], 0.05, kTol);
  EXPECT_EQ(world->SetState(Eigen::VectorXd::Zero(7), &obs).code(),
            absl::StatusCode::kInvalidArgument);
  state[3] = std::nan("");
  EXPECT_EQ(world->SetState(state, &obs).code(), absl::StatusCode::kInvalidArgument);
}

// Steps the PD ego through episodes, resetting with fresh seeds, and
// expects no allocation after the first step.
void ExpectSteadyStateAllocatesNothing(const MultiAgentWorldOptions& options) {
  auto world = MakeWorld(options);
  Eigen::VectorXd obs;
  ASSERT_TRUE(world->Reset(0, &obs).ok());
  Eigen::VectorXd action = Action(0, 0);
  StepResult r;
  ASSERT_TRUE(world->Step(action, &r).ok());  // sizes r.observation
  uint64_t seed = 1;
  int episodes = 0;
  const int64_t allocations = cosafe::testing::CountAllocations([&] {
    for (int t = 0; t < 2000; ++t) {
      const Eigen::Vector2d pd = world->PdNominal(0);
      action[0] = pd[0];
      action[1] = pd[1];
      if (!world->Step(action, &r).ok()) break;
      if (r.terminated || r.truncated) {
        if (!world->Reset(seed++, &r.observation).ok()) break;
        ++episodes;
      }
    }
  });
  EXPECT_EQ(allocations, 0);
  EXPECT_GT(episodes, 2);
  // The counter works.
  Eigen::VectorXd fresh;
  EXPECT_GT(cosafe::testing::CountAllocations([&] { fresh = Eigen::VectorXd::Zero(100); }), 0);
  EXPECT_EQ(fresh.size(), 100);
}

class MultiAgentWorldAllocationTest : public ::testing::TestWithParam<AlphaSource> {};

TEST_P(MultiAgentWorldAllocationTest, SteadyStateStepAndResetAllocateNothing) {
  if (!cosafe::testing::AllocationCountingAvailable()) {
    GTEST_SKIP() << cosafe::testing::kAllocationCountingUnavailable;
  }
  MultiAgentWorldOptions options;
  options.num_agents = 4;
  options.filter_ego = true;
  options.alpha_source = GetParam();
  ExpectSteadyStateAllocatesNothing(options);
}

// Per-agent a_max (a new model and box per agent and episode), the ego
// unfiltered (the per-row shares path).
TEST(MultiAgentWorldHeterogeneousAllocationTest, SteadyStateStepAndResetAllocateNothing) {
  if (!cosafe::testing::AllocationCountingAvailable()) {
    GTEST_SKIP() << cosafe::testing::kAllocationCountingUnavailable;
  }
  for (bool filter_ego : {true, false}) {
    SCOPED_TRACE(filter_ego);
    MultiAgentWorldOptions options;
    options.num_agents = 4;
    options.filter_ego = filter_ego;
    options.a_max = 3.0;
    options.a_max_min = 1.0;
    options.neighbour_responsibility = 0.5;
    ExpectSteadyStateAllocatesNothing(options);
  }
}

INSTANTIATE_TEST_SUITE_P(AlphaSources, MultiAgentWorldAllocationTest,
                         ::testing::Values(AlphaSource::kKnown, AlphaSource::kEstimated),
                         [](const ::testing::TestParamInfo<AlphaSource>& param_info) {
                           return param_info.param == AlphaSource::kKnown ? "Known" : "Estimated";
                         });

// A crossing in which the neighbour's filter against the unfiltered PD ego
// becomes active: both start at rest 10 m from the common centre.
Scenario CrossingScenario(double alpha_j) {
  Scenario scenario;
  scenario.agents = {Spec({0, 10}, {20, 10}, 2.0, 0.5), Spec({10, 0}, {10, 20}, 3.0, alpha_j)};
  return scenario;
}

// Eq. 2.1 in closed form over h_0..h_n with forgetting rho, ridge lambda and
// prior alpha_0, clamped to [0, 1] (independent of the estimator class).
double RidgeAlpha(const std::vector<double>& h, double lambda, double alpha0, double rho) {
  double num = lambda * alpha0;
  double den = lambda;
  const size_t n = h.size() - 1;
  for (size_t k = 0; k < n; ++k) {
    const double w = std::pow(rho, static_cast<double>(n - 1 - k));
    num += w * h[k] * (h[k] - h[k + 1]);
    den += w * h[k] * h[k];
  }
  return std::clamp(num / den, 0.0, 1.0);
}

TEST(MultiAgentWorldTest, KnownAlphaSourceObservesTheTrueAlpha) {
  MultiAgentWorldOptions options;
  options.num_agents = 3;
  auto world = MakeWorld(options);
  Eigen::VectorXd obs;
  ASSERT_TRUE(world->Reset(5, &obs).ok());
  ASSERT_EQ(world->observed_alpha().size(), 2u);
  StepResult r;
  for (int t = 0; t < 30; ++t) ASSERT_TRUE(world->Step(PdAction(*world), &r).ok());
  for (int j = 1; j < 3; ++j) {
    EXPECT_EQ(world->observed_alpha()[static_cast<size_t>(j - 1)],
              world->scenario().agents[static_cast<size_t>(j)].alpha);
  }
}

TEST(MultiAgentWorldTest, EstimatedAlphaIsTheRidgeEstimateInTheObservation) {
  for (AlphaFit fit : {AlphaFit::kAbsolute, AlphaFit::kRelative}) {
    SCOPED_TRACE(fit == AlphaFit::kAbsolute ? "absolute" : "relative");
    MultiAgentWorldOptions options;
    options.alpha_source = AlphaSource::kEstimated;
    options.alpha_estimator = {.ridge = 0.01, .prior_alpha = 0.4, .forgetting = 0.8};
    options.alpha_fit = fit;
    auto world = MakeWorld(options);
    Eigen::VectorXd obs;
    ASSERT_TRUE(world->ResetToScenario(CrossingScenario(0.3), &obs).ok());
    const int slot_alpha = MultiAgentWorld::kEgoFeatures + 7;
    // Before any pair: the prior, in every stacked frame.
    EXPECT_EQ(world->observed_alpha()[0], 0.4);
    for (int f = 0; f < 3; ++f) EXPECT_EQ(obs[f * world->frame_dim() + slot_alpha], 0.4);
    std::vector<double> h = {world->last_step().h_neighbour[0]};
    // kRelative feeds (1, h_{k+1} / h_k): the same closed form over the
    // sequence 1, r_0 with one pair per ratio.
    double sum_hd = 0.0;
    double sum_hh = 0.0;
    StepResult r;
    for (int t = 0; t < 120; ++t) {
      ASSERT_TRUE(world->Step(PdAction(*world), &r).ok());
      h.push_back(world->last_step().h_neighbour[0]);
      const double h_k = h[h.size() - 2];
      const double ratio = h.back() / h_k;
      if (std::abs(h_k) >= 1e-3) {  // alpha_fit_min_abs_h
        sum_hd = 0.8 * sum_hd + (1.0 - ratio);
        sum_hh = 0.8 * sum_hh + 1.0;
      }
      const double expected = fit == AlphaFit::kAbsolute
                                  ? RidgeAlpha(h, 0.01, 0.4, 0.8)
                                  : std::clamp((0.004 + sum_hd) / (0.01 + sum_hh), 0.0, 1.0);
      ASSERT_NEAR(world->observed_alpha()[0], expected, 1e-9) << "step " << t;
      ASSERT_EQ(r.observation[2 * world->frame_dim() + slot_alpha], world->observed_alpha()[0]);
    }
    // The reward's eq. 2.4 value keeps the true alpha.
    EXPECT_NEAR(world->last_step().cbf_condition_approx[0], h[120] - 0.7 * h[119], 1e-12);
    // A new episode forgets the previous one's pairs.
    ASSERT_TRUE(world->ResetToScenario(CrossingScenario(0.3), &obs).ok());
    EXPECT_EQ(world->observed_alpha()[0], 0.4);
    EXPECT_EQ(obs[2 * world->frame_dim() + slot_alpha], 0.4);
    ASSERT_TRUE(world->Step(PdAction(*world), &r).ok());
    const double h1 = world->last_step().h_neighbour[0];
    const double first = fit == AlphaFit::kAbsolute
                             ? RidgeAlpha({h[0], h1}, 0.01, 0.4, 0.8)
                             : (0.01 * 0.4 + 1.0 - h1 / h[0]) / 1.01;
    EXPECT_NEAR(world->observed_alpha()[0], first, 1e-12);
  }
}

// Per-alpha statistics of the estimate while j's row w.r.t. the ego is
// binding (|c_k| < 1e-3) for more than `warmup` consecutive steps.
struct EstimateErrors {
  int binding = 0;     // binding steps
  int counted = 0;     // binding steps after the warm-up
  double worst = 0.0;  // max |alpha_hat - alpha| over the counted steps
  double mean = 0.0;   // mean alpha_hat - alpha over the counted steps
};

EstimateErrors RunCrossing(const MultiAgentWorldOptions& options, double alpha,
                           bool constant_velocity_ego, int warmup) {
  auto world = MakeWorld(options);
  Scenario scenario = CrossingScenario(alpha);
  if (constant_velocity_ego) scenario.agents[0].velocity = {1.5, 0.0};
  Eigen::VectorXd obs;
  EXPECT_TRUE(world->ResetToScenario(scenario, &obs).ok());
  StepResult r;
  EstimateErrors e;
  int run = 0;
  double sum = 0.0;
  while (!world->episode_over()) {
    EXPECT_TRUE(world->Step(constant_velocity_ego ? Action(0, 0) : PdAction(*world), &r).ok());
    const bool binding = std::abs(world->last_step().cbf_condition_true[0]) < 1e-3;
    run = binding ? run + 1 : 0;
    e.binding += binding ? 1 : 0;
    if (run > warmup) {
      const double error = world->observed_alpha()[0] - alpha;
      e.worst = std::max(e.worst, std::abs(error));
      sum += error;
      ++e.counted;
    }
  }
  if (e.counted > 0) e.mean = sum / e.counted;
  return e;
}

TEST(MultiAgentWorldTest, EstimatedAlphaConvergesWhileTheNeighboursConstraintIsActive) {
  // The ego crosses at constant velocity (j's model, eq. 2.2), so while j's
  // row is binding h_j(x_{k+1}) = (1 - alpha_j) h_j(x_k) and the default
  // kRelative fit converges. Measured worst |alpha_hat - alpha| after 10
  // binding steps: 0.0012 / 0.0049 / 0.078 (alpha 0.8 decays h below
  // alpha_fit_min_abs_h = 1e-4 within a few steps, which freezes the fit).
  MultiAgentWorldOptions options;
  options.alpha_source = AlphaSource::kEstimated;
  const double alphas[] = {0.2, 0.5, 0.8};
  const double bounds[] = {0.002, 0.006, 0.09};
  for (int i = 0; i < 3; ++i) {
    SCOPED_TRACE(alphas[i]);
    const EstimateErrors e = RunCrossing(options, alphas[i], /*constant_velocity_ego=*/true, 10);
    EXPECT_GE(e.counted, 10);
    EXPECT_LE(e.worst, bounds[i]);
    // Eq. 2.1 as written (kAbsolute) weighs the binding pairs by h_k^2 ~ 0:
    // it stays far off (measured 0.44 for alpha 0.5 with rho 0.9).
    MultiAgentWorldOptions absolute = options;
    absolute.alpha_fit = AlphaFit::kAbsolute;
    absolute.alpha_estimator.forgetting = 0.9;
    const EstimateErrors a = RunCrossing(absolute, alphas[i], true, 10);
    EXPECT_LT(a.mean, -0.1);
    // An accelerating (PD) ego breaks j's constant-velocity model: the fit
    // is biased low (measured mean -0.16 / -0.46 / -0.74).
    const EstimateErrors p = RunCrossing(options, alphas[i], /*constant_velocity_ego=*/false, 10);
    EXPECT_GE(p.counted, 10);
    EXPECT_LT(p.mean, -0.1);
  }
}

TEST(MultiAgentWorldTest, SpacesAndName) {
  MultiAgentWorldOptions options;
  options.num_agents = 4;
  auto world = MakeWorld(options);
  EXPECT_EQ(world->name(), "multi_agent_world");
  EXPECT_EQ(world->action_space().dim(), 2);
  EXPECT_EQ(world->action_space().high[0], 2.0);
  EXPECT_EQ(world->observation_space().dim(), 3 * (8 + 3 * 9));
  absl::StatusOr<Eigen::VectorXd> obs = world->Reset(1);
  ASSERT_TRUE(obs.ok());
  EXPECT_EQ(obs->size(), world->observation_space().dim());
}

// ---------------------------------------------------------------- per-agent a_max

TEST(MultiAgentWorldTest, PerAgentAMaxIsSampledInRangeAndReproducible) {
  MultiAgentWorldOptions homogeneous;
  homogeneous.num_agents = 4;
  homogeneous.a_max = 3.0;
  MultiAgentWorldOptions heterogeneous = homogeneous;
  heterogeneous.a_max_min = 1.0;  // a_max_max = 0: a_max = 3
  auto same = MakeWorld(homogeneous);
  auto world = MakeWorld(heterogeneous);
  auto again = MakeWorld(heterogeneous);
  double lo = std::numeric_limits<double>::infinity();
  double hi = -lo;
  for (uint64_t seed = 0; seed < 200; ++seed) {
    const Scenario h = same->SampleScenario(seed);
    const Scenario s = world->SampleScenario(seed);
    const Scenario t = again->SampleScenario(seed);
    // Independently: uniform in [1, 3) from the documented derived stream.
    core::RandomStream stream = core::RandomStream::ForStream(seed, MultiAgentWorld::kAMaxStream);
    for (size_t i = 0; i < 4; ++i) {
      const AgentSpec& a = s.agents[i];
      EXPECT_EQ(h.agents[i].a_max, 3.0);
      EXPECT_EQ(a.a_max, 1.0 + 2.0 * stream.Uniform01()) << seed;
      EXPECT_GE(a.a_max, 1.0);
      EXPECT_LT(a.a_max, 3.0);
      EXPECT_EQ(a.a_max, t.agents[i].a_max);
      lo = std::min(lo, a.a_max);
      hi = std::max(hi, a.a_max);
      // The a_max range does not shift the other draws (paired scenarios).
      EXPECT_EQ(a.start, h.agents[i].start) << seed;
      EXPECT_EQ(a.goal, h.agents[i].goal) << seed;
      EXPECT_EQ(a.d_s, h.agents[i].d_s) << seed;
      EXPECT_EQ(a.alpha, h.agents[i].alpha) << seed;
    }
  }
  EXPECT_LT(lo, 1.05);
  EXPECT_GT(hi, 2.95);
  // Reset uses the sampled values: models and PD saturation per agent.
  Eigen::VectorXd obs;
  ASSERT_TRUE(world->Reset(17, &obs).ok());
  const Scenario expected = world->SampleScenario(17);
  for (int i = 0; i < 4; ++i) {
    const double a_max = expected.agents[static_cast<size_t>(i)].a_max;
    EXPECT_EQ(world->scenario().agents[static_cast<size_t>(i)].a_max, a_max);
    // Every agent starts on the border, >= 20 m from its goal: saturated.
    EXPECT_NEAR(world->PdNominal(i).cwiseAbs().maxCoeff(), a_max, 1e-12) << i;
  }
  // Equal bounds fix the value.
  heterogeneous.a_max_min = heterogeneous.a_max_max = 1.5;
  for (const AgentSpec& a : MakeWorld(heterogeneous)->SampleScenario(3).agents) {
    EXPECT_EQ(a.a_max, 1.5);
  }
}

// The explicit homogeneous range equals the default (0, 0) bit for bit.
TEST(MultiAgentWorldTest, ExplicitHomogeneousAMaxRangeEqualsTheDefault) {
  MultiAgentWorldOptions options;
  options.num_agents = 4;
  options.filter_ego = true;
  MultiAgentWorldOptions explicit_range = options;
  explicit_range.a_max_min = explicit_range.a_max_max = options.a_max;
  auto a = MakeWorld(options);
  auto b = MakeWorld(explicit_range);
  for (uint64_t seed : {4u, 5u}) {
    Eigen::VectorXd oa, ob;
    ASSERT_TRUE(a->Reset(seed, &oa).ok());
    ASSERT_TRUE(b->Reset(seed, &ob).ok());
    ASSERT_EQ(oa, ob);
    StepResult ra, rb;
    while (!a->episode_over()) {
      ASSERT_TRUE(a->Step(PdAction(*a), &ra).ok());
      ASSERT_TRUE(b->Step(PdAction(*b), &rb).ok());
      ASSERT_EQ(ra.observation, rb.observation);
      ASSERT_EQ(ra.reward, rb.reward);
    }
    EXPECT_TRUE(b->episode_over());
    EXPECT_EQ(a->State(), b->State());
  }
}

// Three agents with a_max 1 (ego), 0.5 and 3 in a 3 m/s^2 world: a head-on
// encounter of the two slow agents. Every step, each filtered agent's action
// equals safety::CbfQpFilter built independently with that agent's box and
// model {D_s_i, a_max_i} (the same QP, so bit-identical), stays in its own
// box, and the h values use the owner's model.
TEST(MultiAgentWorldTest, EachAgentFiltersWithItsOwnAMax) {
  struct Variant {
    bool filter_ego;
    double responsibility;
  };
  for (const Variant variant : {Variant{true, 1.0}, Variant{false, 0.5}}) {
    SCOPED_TRACE(variant.filter_ego ? "filtered ego" : "unfiltered ego, shares 0.5");
    MultiAgentWorldOptions options;
    options.num_agents = 3;
    options.a_max = 3.0;
    options.filter_ego = variant.filter_ego;
    options.neighbour_responsibility = variant.responsibility;
    auto world = MakeWorld(options);
    Scenario scenario;
    scenario.agents = {Spec({2, 10}, {18, 10}, 2.0, 0.3, {2.0, 0.0}),
                       Spec({18, 10.3}, {2, 10.3}, 2.5, 0.2, {-1.5, 0.0}),
                       Spec({2, 1}, {18, 1}, 2.0, 0.5)};
    const double a_max[] = {1.0, 0.5, 3.0};
    for (size_t i = 0; i < 3; ++i) scenario.agents[i].a_max = a_max[i];
    Eigen::VectorXd obs;
    ASSERT_TRUE(world->ResetToScenario(scenario, &obs).ok());
    // The slow agent's PD nominal saturates at its own bound.
    EXPECT_NEAR(world->PdNominal(1).cwiseAbs().maxCoeff(), 0.5, 1e-15);
    int slow_active = 0;     // steps where the 0.5 agent's filter changed its action
    int model_mattered = 0;  // steps where the world's a_max = 3 would have given another action
    StepResult r;
    for (int t = 0; t < 200 && !world->episode_over(); ++t) {
      std::vector<safety::AgentState2D> states;
      std::vector<Eigen::Vector2d> nominal;
      for (int i = 0; i < 3; ++i) {
        states.push_back(world->agent_state(i));
        nominal.push_back(world->PdNominal(i));
      }
      // The unfiltered ego asks for more than its bound: clipped to +-1.
      const Eigen::Vector2d asked = variant.filter_ego ? nominal[0] : 2.5 * nominal[0];
      ASSERT_TRUE(world->Step(Action(asked.x(), asked.y()), &r).ok());
      if (!variant.filter_ego) {
        const Eigen::Vector2d clipped = asked.cwiseMax(-1.0).cwiseMin(1.0);
        EXPECT_EQ(world->applied_action(0), clipped);
        EXPECT_EQ(r.info.action_clipped, clipped != asked);
        EXPECT_DOUBLE_EQ(r.info.action_clip_amount, (clipped - asked).cwiseAbs().maxCoeff());
      }
      for (int i = 0; i < 3; ++i) {
        const auto ui = static_cast<size_t>(i);
        EXPECT_LE(world->applied_action(i).cwiseAbs().maxCoeff(), a_max[ui]) << i << " " << t;
        if (i == 0 && !variant.filter_ego) continue;
        std::vector<safety::AgentState2D> others;
        std::vector<double> shares;
        for (int j = 0; j < 3; ++j) {
          if (j == i) continue;
          others.push_back(states[static_cast<size_t>(j)]);
          shares.push_back(j == 0 && !variant.filter_ego ? 1.0 : variant.responsibility);
        }
        auto filter_with = [&](double bound) {
          safety::CbfQpFilter filter =
              safety::CbfQpFilter::Create({.dt = 0.05, .a_box = bound, .max_neighbours = 2})
                  .value();
          const safety::SafetyModel model{scenario.agents[ui].d_s, bound};
          return filter.Filter(states[ui], model, scenario.agents[ui].alpha, others, nominal[ui],
                               shares).a;
        };
        EXPECT_EQ(world->applied_action(i), filter_with(a_max[ui])) << i << " " << t;
        if (world->applied_action(i) != filter_with(options.a_max)) ++model_mattered;
        if (i == 1 && world->applied_action(1) != nominal[1]) ++slow_active;
      }
      // h of the ego with its model, h_j with neighbour j's.
      const safety::AgentState2D& ego = world->agent_state(0);
      double h_e = options.obs_h_max;
      for (int j = 1; j < 3; ++j) {
        const auto uj = static_cast<size_t>(j);
        const safety::AgentState2D& other = world->agent_state(j);
        const double h_ej = safety::PairwiseCbf(ego, other, {2.0, 1.0});
        EXPECT_EQ(world->last_step().h_ego[uj - 1], h_ej);
        EXPECT_EQ(world->last_step().h_neighbour[uj - 1],
                  safety::PairwiseCbf(other, ego, {scenario.agents[uj].d_s, a_max[uj]}));
        h_e = std::min(h_e, h_ej);
      }
      const double h_slot = r.observation[2 * world->frame_dim() + 6];
      EXPECT_NEAR(h_slot, std::clamp((h_e + 10.0) / 25.0, 0.0, 1.0), 1e-15);
    }
    EXPECT_GT(slow_active, 5);
    EXPECT_GT(model_mattered, 5);
    // Alone, the slow agent still keeps to its bound: p_{k+1} - 2 p_k + p_{k-1}
    // = (a_k + a_{k-1}) dt^2 / 2 for piecewise-constant acceleration.
    absl::StatusOr<SoloTrajectory> solo = MultiAgentWorld::SimulateSolo(options, scenario, 1);
    ASSERT_TRUE(solo.ok()) << solo.status();
    double peak = 0.0;
    for (size_t k = 1; k + 1 < solo->positions.size(); ++k) {
      const Eigen::Vector2d d2 =
          solo->positions[k + 1] - 2.0 * solo->positions[k] + solo->positions[k - 1];
      peak = std::max(peak, d2.cwiseAbs().maxCoeff() / (0.05 * 0.05));
    }
    EXPECT_LE(peak, 0.5 + 1e-6);
    EXPECT_GT(peak, 0.49);
  }
}

TEST(MultiAgentWorldTest, AMaxRangeErrorsNameTheField) {
  auto expect_error = [](MultiAgentWorldOptions o, const char* field) {
    absl::StatusOr<std::unique_ptr<MultiAgentWorld>> world = MultiAgentWorld::Create(o);
    ASSERT_FALSE(world.ok()) << field;
    EXPECT_EQ(world.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(world.status().message(), HasSubstr(field));
  };
  MultiAgentWorldOptions o;
  o.a_max = 3.0;
  {
    auto b = o;
    b.a_max_min = -1.0;
    expect_error(b, "a_max_min");
  }
  {
    auto b = o;
    b.a_max_max = std::numeric_limits<double>::quiet_NaN();
    expect_error(b, "a_max_max");
  }
  {
    auto b = o;
    b.a_max_max = 3.5;  // above the action space
    expect_error(b, "a_max_max");
  }
  {
    auto b = o;
    b.a_max_min = 3.5;  // with a_max_max = 0 = a_max
    expect_error(b, "a_max_min");
  }
  {
    auto b = o;
    b.a_max_min = 2.5;
    b.a_max_max = 1.5;
    expect_error(b, "a_max_min");
  }
  o.a_max_min = 1.0;
  o.a_max_max = 3.0;
  EXPECT_TRUE(MultiAgentWorld::Create(o).ok());
}

TEST(MultiAgentWorldTest, ScenarioAMaxErrorsNameTheAgent) {
  auto world = MakeWorld(MultiAgentWorldOptions{});  // a_max 2
  Scenario scenario;
  scenario.agents = {Spec({0, 10}, {20, 10}, 2.0, 0.5), Spec({10, 0}, {10, 20}, 2.0, 0.5)};
  Eigen::VectorXd obs;
  for (double bad : {0.0, -1.0, 2.5, std::numeric_limits<double>::quiet_NaN()}) {
    scenario.agents[1].a_max = bad;
    const absl::Status s = world->ResetToScenario(scenario, &obs);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << bad;
    EXPECT_THAT(s.message(), HasSubstr("scenario.agents[1].a_max")) << bad;
  }
  scenario.agents[1].a_max = 0.7;
  EXPECT_TRUE(world->ResetToScenario(scenario, &obs).ok());
  EXPECT_EQ(world->scenario().agents[1].a_max, 0.7);
}

}  // namespace
}  // namespace cosafe::sim
