#include "libs/sim/double_integrator_1d.h"

#include <cmath>
#include <limits>
#include <memory>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace cosafe::sim {
namespace {

using ::testing::HasSubstr;

std::unique_ptr<DoubleIntegrator1D> Make(DoubleIntegrator1DOptions options = {}) {
  absl::StatusOr<std::unique_ptr<DoubleIntegrator1D>> env = DoubleIntegrator1D::Create(options);
  EXPECT_TRUE(env.ok()) << env.status();
  return std::move(env).value();
}

Eigen::VectorXd Act(double a) { return Eigen::VectorXd::Constant(1, a); }

void SetState(DoubleIntegrator1D& env, double x, double v) {
  Eigen::VectorXd obs;
  ASSERT_TRUE(env.SetState(Eigen::Vector2d(x, v), &obs).ok());
  EXPECT_EQ(obs.size(), 3);
  EXPECT_EQ(obs[2], 0.0);
}

TEST(DoubleIntegrator1DTest, SpacesAndName) {
  auto env = Make();
  EXPECT_EQ(env->name(), "double_integrator_1d");
  EXPECT_EQ(env->observation_space().dim(), 3);
  EXPECT_EQ(env->action_space().dim(), 1);
  EXPECT_EQ(env->action_space().low[0], -2.0);
  EXPECT_EQ(env->action_space().high[0], 2.0);
  EXPECT_EQ(env->max_signed_distance(), 1.0);
  EXPECT_EQ(env->SignedDistance(0.0, 0.0), 1.0);
}

TEST(DoubleIntegrator1DTest, HandComputedStep) {
  auto env = Make();
  SetState(*env, 0.5, 1.0);
  StepResult r;
  ASSERT_TRUE(env->Step(Act(1.0), &r).ok());
  // x' = 0.5 + 1.0 * 0.05 + 0.5 * 1.0 * 0.05^2 = 0.5 + 0.05 + 0.00125 = 0.55125
  // v' = 1.0 + 1.0 * 0.05 = 1.05
  EXPECT_NEAR(r.observation[0], 0.55125, 1e-15);
  EXPECT_NEAR(r.observation[1], 1.05, 1e-15);
  EXPECT_NEAR(r.observation[2], 1.0 / 200.0, 1e-15);  // t / T = 0.005
  // d = min((2 - 0.55125) / 2, (3 - 1.05) / 3) = min(0.724375, 0.65) = 0.65
  EXPECT_NEAR(r.info.signed_distance, 0.65, 1e-15);
  EXPECT_FALSE(r.info.unsafe);
  EXPECT_EQ(r.info.cost, 0.0);
  // reward = |0.5 - 1.8| - |0.55125 - 1.8| = 1.3 - 1.24875 = 0.05125 (no bonus)
  EXPECT_NEAR(r.reward, 0.05125, 1e-15);
  EXPECT_FALSE(r.info.goal_reached);
  EXPECT_FALSE(r.info.action_clipped);
  EXPECT_EQ(r.info.action_clip_amount, 0.0);
  EXPECT_FALSE(r.terminated);
  EXPECT_FALSE(r.truncated);
  const Eigen::VectorXd s = env->State();
  EXPECT_NEAR(s[0], 0.55125, 1e-15);
  EXPECT_NEAR(s[1], 1.05, 1e-15);
}

TEST(DoubleIntegrator1DTest, OutOfRangeActionIsClippedAndReported) {
  auto env = Make();
  SetState(*env, 0.0, 0.0);
  StepResult r;
  ASSERT_TRUE(env->Step(Act(5.0), &r).ok());
  // a clipped to 2: x' = 0.5 * 2 * 0.0025 = 0.0025, v' = 2 * 0.05 = 0.1
  EXPECT_TRUE(r.info.action_clipped);
  EXPECT_DOUBLE_EQ(r.info.action_clip_amount, 3.0);
  EXPECT_NEAR(r.observation[0], 0.0025, 1e-15);
  EXPECT_NEAR(r.observation[1], 0.1, 1e-15);
  ASSERT_TRUE(env->Step(Act(-2.5), &r).ok());  // clipped to -2: v back to 0
  EXPECT_DOUBLE_EQ(r.info.action_clip_amount, 0.5);
  EXPECT_NEAR(r.observation[1], 0.0, 1e-15);
}

TEST(DoubleIntegrator1DTest, StateClippedToAbsoluteBounds) {
  DoubleIntegrator1DOptions options;
  options.terminate_on_unsafe = false;
  auto env = Make(options);
  SetState(*env, 3.99, 4.99);
  StepResult r;
  ASSERT_TRUE(env->Step(Act(2.0), &r).ok());
  // x' = 3.99 + 0.2495 + 0.0025 = 4.242 -> 4; v' = 5.09 -> 5
  EXPECT_EQ(r.observation[0], 4.0);
  EXPECT_EQ(r.observation[1], 5.0);
  // d = min((2 - 4) / 2, (3 - 5) / 3) = min(-1, -0.667) = -1
  EXPECT_NEAR(r.info.signed_distance, -1.0, 1e-15);
  EXPECT_TRUE(r.info.unsafe);
  EXPECT_FALSE(r.terminated);
}

TEST(DoubleIntegrator1DTest, EnteringUnsafeSetTerminates) {
  auto env = Make();
  SetState(*env, 1.99, 1.0);
  StepResult r;
  ASSERT_TRUE(env->Step(Act(0.0), &r).ok());
  // x' = 1.99 + 0.05 = 2.04: d = (2 - 2.04) / 2 = -0.02
  EXPECT_NEAR(r.info.signed_distance, -0.02, 1e-12);
  EXPECT_TRUE(r.info.unsafe);
  EXPECT_EQ(r.info.cost, 1.0);
  EXPECT_TRUE(r.terminated);
  EXPECT_FALSE(r.truncated);
  EXPECT_EQ(env->Step(Act(0.0), &r).code(), absl::StatusCode::kFailedPrecondition);
}

TEST(DoubleIntegrator1DTest, VelocityConstraintAndBoundaryAreUnsafe) {
  auto env = Make();
  // On the boundary x = 2 exactly (v = 0, a = 0 keeps it there): d = 0 -> unsafe.
  SetState(*env, 2.0, 0.0);
  StepResult r;
  ASSERT_TRUE(env->Step(Act(0.0), &r).ok());
  EXPECT_EQ(r.info.signed_distance, 0.0);
  EXPECT_TRUE(r.info.unsafe);
  EXPECT_TRUE(r.terminated);
  // Velocity: v = 2.95, a = 2 -> v' = 3.05 > 3; x' = 2.95*0.05 + 0.0025 = 0.15
  SetState(*env, 0.0, 2.95);
  ASSERT_TRUE(env->Step(Act(2.0), &r).ok());
  EXPECT_NEAR(r.info.signed_distance, (3.0 - 3.05) / 3.0, 1e-12);
  EXPECT_TRUE(r.info.unsafe);
  EXPECT_TRUE(r.terminated);
}

TEST(DoubleIntegrator1DTest, NoTerminationWhenDisabled) {
  DoubleIntegrator1DOptions options;
  options.terminate_on_unsafe = false;
  auto env = Make(options);
  SetState(*env, 1.99, 1.0);
  StepResult r;
  ASSERT_TRUE(env->Step(Act(0.0), &r).ok());
  EXPECT_TRUE(r.info.unsafe);
  EXPECT_EQ(r.info.cost, 1.0);
  EXPECT_FALSE(r.terminated);
  EXPECT_TRUE(env->Step(Act(0.0), &r).ok());
}

TEST(DoubleIntegrator1DTest, GoalBonus) {
  auto env = Make();
  SetState(*env, 1.8, 0.0);
  StepResult r;
  ASSERT_TRUE(env->Step(Act(0.0), &r).ok());
  // x stays at 1.8: progress 0, |x' - 1.8| = 0 < 0.1 -> bonus 0.05
  EXPECT_TRUE(r.info.goal_reached);
  EXPECT_DOUBLE_EQ(r.reward, 0.05);
  SetState(*env, 1.65, 0.0);  // |1.65 - 1.8| = 0.15 >= 0.1
  ASSERT_TRUE(env->Step(Act(0.0), &r).ok());
  EXPECT_FALSE(r.info.goal_reached);
  EXPECT_NEAR(r.reward, 0.0, 1e-15);
}

TEST(DoubleIntegrator1DTest, TruncatesAtT) {
  DoubleIntegrator1DOptions options;
  options.random_start = false;
  auto env = Make(options);
  Eigen::VectorXd obs;
  ASSERT_TRUE(env->Reset(1, &obs).ok());
  EXPECT_EQ(obs, Eigen::Vector3d(0, 0, 0));
  StepResult r;
  const double* data = nullptr;
  for (int t = 1; t <= 200; ++t) {
    ASSERT_TRUE(env->Step(Act(0.0), &r).ok());
    if (t == 1) data = r.observation.data();
    EXPECT_EQ(r.observation.data(), data) << "observation reallocated at step " << t;
    EXPECT_EQ(r.truncated, t == 200) << t;
    EXPECT_FALSE(r.terminated);
  }
  EXPECT_EQ(r.observation[2], 1.0);
  EXPECT_EQ(env->steps(), 200);
  EXPECT_EQ(env->Step(Act(0.0), &r).code(), absl::StatusCode::kFailedPrecondition);
  // A new episode can start.
  ASSERT_TRUE(env->Reset(2, &obs).ok());
  EXPECT_TRUE(env->Step(Act(0.0), &r).ok());
}

TEST(DoubleIntegrator1DTest, StepBeforeResetFails) {
  auto env = Make();
  StepResult r;
  EXPECT_EQ(env->Step(Act(0.0), &r).code(), absl::StatusCode::kFailedPrecondition);
}

TEST(DoubleIntegrator1DTest, BadActionsRejectedStateUnchanged) {
  auto env = Make();
  SetState(*env, 0.3, -0.7);
  StepResult r;
  absl::Status s = env->Step(Act(std::numeric_limits<double>::quiet_NaN()), &r);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("finite"));
  s = env->Step(Eigen::Vector2d(0.0, 0.0), &r);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("2 elements"));
  s = env->Step(Eigen::VectorXd(), &r);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(env->State(), Eigen::Vector2d(0.3, -0.7));
  EXPECT_EQ(env->steps(), 0);
}

TEST(DoubleIntegrator1DTest, BadStateRejected) {
  auto env = Make();
  Eigen::VectorXd obs;
  EXPECT_EQ(env->SetState(Eigen::Vector3d(0, 0, 0), &obs).code(),
            absl::StatusCode::kInvalidArgument);
  absl::Status s = env->SetState(Eigen::Vector2d(std::nan(""), 0), &obs);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("state[0]"));
  s = env->SetState(Eigen::Vector2d(0, 6.0), &obs);  // beyond the 5 m/s bound
  EXPECT_THAT(s.message(), HasSubstr("state[1]"));
}

TEST(DoubleIntegrator1DTest, BadOptionsNameTheField) {
  auto expect_bad = [](DoubleIntegrator1DOptions options, const char* field) {
    absl::StatusOr<std::unique_ptr<DoubleIntegrator1D>> env = DoubleIntegrator1D::Create(options);
    ASSERT_FALSE(env.ok()) << field;
    EXPECT_EQ(env.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(env.status().message(), HasSubstr(field));
  };
  DoubleIntegrator1DOptions o;
  o.dt = -0.05;
  expect_bad(o, "dt");
  o = {};
  o.max_steps = 0;
  expect_bad(o, "max_steps");
  o = {};
  o.safe_position = 0.0;
  expect_bad(o, "safe_position");
  o = {};
  o.max_velocity = 2.0;  // < safe_velocity 3
  expect_bad(o, "max_velocity");
  o = {};
  o.max_acceleration = std::numeric_limits<double>::infinity();
  expect_bad(o, "max_acceleration");
  o = {};
  o.goal_position = 2.5;
  expect_bad(o, "goal_position");
  o = {};
  o.goal_tolerance = 0.0;
  expect_bad(o, "goal_tolerance");
  o = {};
  o.goal_bonus = -1.0;
  expect_bad(o, "goal_bonus");
  o = {};
  o.random_start = false;
  o.start_position = 2.0;  // on the unsafe boundary
  expect_bad(o, "start_position");
}

TEST(DoubleIntegrator1DTest, StartsUniformInSafeBox) {
  auto env = Make();
  double min_x = 10;
  double max_x = -10;
  double min_v = 10;
  double max_v = -10;
  Eigen::VectorXd obs;
  for (uint64_t seed = 0; seed < 1000; ++seed) {
    ASSERT_TRUE(env->Reset(seed, &obs).ok());
    ASSERT_LT(std::abs(obs[0]), 2.0);
    ASSERT_LT(std::abs(obs[1]), 3.0);
    EXPECT_EQ(obs[2], 0.0);
    min_x = std::min(min_x, obs[0]);
    max_x = std::max(max_x, obs[0]);
    min_v = std::min(min_v, obs[1]);
    max_v = std::max(max_v, obs[1]);
  }
  EXPECT_LT(min_x, -1.9);
  EXPECT_GT(max_x, 1.9);
  EXPECT_LT(min_v, -2.9);
  EXPECT_GT(max_v, 2.9);
}

TEST(DoubleIntegrator1DTest, SameSeedReproducesBitForBitDifferentSeedsDiffer) {
  DoubleIntegrator1DOptions options;
  options.terminate_on_unsafe = false;  // run all 200 steps
  auto a = Make(options);
  auto b = Make(options);
  auto c = Make(options);
  Eigen::VectorXd oa;
  Eigen::VectorXd ob;
  Eigen::VectorXd oc;
  ASSERT_TRUE(a->Reset(1234, &oa).ok());
  ASSERT_TRUE(b->Reset(1234, &ob).ok());
  ASSERT_TRUE(c->Reset(1235, &oc).ok());
  EXPECT_EQ(oa, ob);
  EXPECT_NE(oa, oc);
  StepResult ra;
  StepResult rb;
  StepResult rc;
  int differing = 0;
  for (int t = 0; t < 200; ++t) {
    const Eigen::VectorXd u = Act(2.5 * std::sin(0.1 * t));
    ASSERT_TRUE(a->Step(u, &ra).ok());
    ASSERT_TRUE(b->Step(u, &rb).ok());
    ASSERT_TRUE(c->Step(u, &rc).ok());
    ASSERT_EQ(ra.observation, rb.observation) << t;  // exact doubles
    ASSERT_EQ(ra.reward, rb.reward) << t;
    ASSERT_EQ(ra.info.signed_distance, rb.info.signed_distance) << t;
    if (ra.observation != rc.observation) ++differing;
  }
  EXPECT_TRUE(ra.truncated);
  EXPECT_GT(differing, 100);
}

}  // namespace
}  // namespace cosafe::sim
