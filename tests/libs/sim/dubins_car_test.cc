#include "libs/sim/dubins_car.h"

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <numbers>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/support/alloc_counter.h"

namespace cosafe::sim {
namespace {

using ::testing::HasSubstr;

std::unique_ptr<DubinsCar> Make(DubinsCarOptions options = {}) {
  absl::StatusOr<std::unique_ptr<DubinsCar>> env = DubinsCar::Create(options);
  EXPECT_TRUE(env.ok()) << env.status();
  return std::move(env).value();
}

Eigen::VectorXd Act(double omega) { return Eigen::VectorXd::Constant(1, omega); }

void SetState(DubinsCar& env, double x, double y, double theta) {
  Eigen::VectorXd obs;
  ASSERT_TRUE(env.SetState(Eigen::Vector3d(x, y, theta), &obs).ok());
  EXPECT_EQ(obs.size(), 5);
}

TEST(DubinsCarTest, SpacesAndName) {
  auto env = Make();
  EXPECT_EQ(env->name(), "dubins_car");
  EXPECT_EQ(env->observation_space().dim(), 5);
  EXPECT_EQ(env->action_space().dim(), 1);
  EXPECT_EQ(env->action_space().low[0], -3.0);
  EXPECT_EQ(env->action_space().high[0], 3.0);
}

TEST(DubinsCarTest, HandComputedStraightStep) {
  auto env = Make();
  SetState(*env, 0.0, -1.5, 0.0);
  StepResult r;
  ASSERT_TRUE(env->Step(Act(0.0), &r).ok());
  // Straight: x' = 0 + 1.2 * 0.05 * cos 0 = 0.06, y' = -1.5, θ' = 0.
  EXPECT_NEAR(r.observation[0], 0.06, 1e-15);
  EXPECT_NEAR(r.observation[1], -1.5, 1e-15);
  EXPECT_NEAR(r.observation[2], 1.0, 1e-15);  // cos θ'
  EXPECT_NEAR(r.observation[3], 0.0, 1e-15);  // sin θ'
  EXPECT_NEAR(r.observation[4], 0.005, 1e-15);
  // d = min(2 - 0.06, 2 - 1.5, sqrt(0.06^2 + 1.5^2) - 1 = 0.50120) = 0.5
  EXPECT_NEAR(r.info.signed_distance, 0.5, 1e-15);
  // progress = sqrt(1.8^2 + 3.3^2) - sqrt(1.74^2 + 3.3^2)
  //          = 3.7589892258425 - 3.7306299736104 = 0.0283592522321
  EXPECT_NEAR(r.reward, 0.0283592522321, 1e-12);
  EXPECT_FALSE(r.info.unsafe);
  EXPECT_FALSE(r.info.goal_reached);
  EXPECT_FALSE(r.terminated);
}

TEST(DubinsCarTest, HandComputedArcStep) {
  auto env = Make();
  SetState(*env, 0.0, -1.5, 0.0);
  StepResult r;
  ASSERT_TRUE(env->Step(Act(2.0), &r).ok());
  // θ' = 2 * 0.05 = 0.1; v/ω = 0.6;
  // x' = 0.6 (sin 0.1 - sin 0) = 0.6 * 0.0998334166468 = 0.0599000499881
  // y' = -1.5 - 0.6 (cos 0.1 - 1) = -1.5 + 0.6 * 0.0049958347220 = -1.4970024991668
  EXPECT_NEAR(r.observation[0], 0.0599000499881, 1e-12);
  EXPECT_NEAR(r.observation[1], -1.4970024991668, 1e-12);
  EXPECT_NEAR(r.observation[2], 0.9950041652780, 1e-12);
  EXPECT_NEAR(r.observation[3], 0.0998334166468, 1e-12);
  // d = min(1.9401, 0.5029975, hypot(0.0599, 1.4970) - 1 = 0.4982004200040)
  EXPECT_NEAR(r.info.signed_distance, 0.4982004200040, 1e-12);
  // progress = 3.7589892258425 - hypot(1.7400999500, 3.2970024992) = 0.0309638348958
  EXPECT_NEAR(r.reward, 0.0309638348958, 1e-12);
  EXPECT_NEAR(env->State()[2], 0.1, 1e-15);
}

TEST(DubinsCarTest, ArcLengthMatchesSpeed) {
  // Quarter circle: ω = 3 for 10 steps turns θ by 1.5 rad on a 0.4 m
  // radius circle centred at (0, -1.1): end = (0.4 sin 1.5, -1.5 + 0.4 (1 - cos 1.5)).
  auto env = Make();
  SetState(*env, 0.0, -1.5, 0.0);
  StepResult r;
  for (int k = 0; k < 10; ++k) ASSERT_TRUE(env->Step(Act(3.0), &r).ok());
  EXPECT_NEAR(r.observation[0], 0.4 * 0.9974949866040544, 1e-12);
  EXPECT_NEAR(r.observation[1], -1.5 + 0.4 * (1 - 0.0707372016677029), 1e-12);
  EXPECT_NEAR(env->State()[2], 1.5, 1e-12);
}

TEST(DubinsCarTest, ActionClippedAndReported) {
  auto env = Make();
  SetState(*env, 0.0, -1.5, 0.0);
  StepResult r;
  ASSERT_TRUE(env->Step(Act(10.0), &r).ok());
  EXPECT_TRUE(r.info.action_clipped);
  EXPECT_DOUBLE_EQ(r.info.action_clip_amount, 7.0);
  EXPECT_NEAR(env->State()[2], 0.15, 1e-15);  // ω clipped to 3: θ' = 0.15
  ASSERT_TRUE(env->Step(Act(-3.0), &r).ok());  // on the bound: not clipped
  EXPECT_FALSE(r.info.action_clipped);
  EXPECT_NEAR(env->State()[2], 0.0, 1e-15);
}

TEST(DubinsCarTest, HeadingWrapsToHalfOpenInterval) {
  EXPECT_DOUBLE_EQ(DubinsCar::WrapAngle(std::numbers::pi), std::numbers::pi);
  EXPECT_DOUBLE_EQ(DubinsCar::WrapAngle(-std::numbers::pi), std::numbers::pi);
  EXPECT_NEAR(DubinsCar::WrapAngle(3 * std::numbers::pi), std::numbers::pi, 1e-12);
  EXPECT_NEAR(DubinsCar::WrapAngle(7.0), 7.0 - 2 * std::numbers::pi, 1e-15);
  auto env = Make();
  SetState(*env, -1.5, 0.0, 3.1);
  StepResult r;
  ASSERT_TRUE(env->Step(Act(3.0), &r).ok());
  // 3.1 + 0.15 = 3.25 -> 3.25 - 2π = -3.0331853071796
  EXPECT_NEAR(env->State()[2], -3.0331853071796, 1e-12);
}

TEST(DubinsCarTest, KeepOutDiscIsUnsafeAndTerminates) {
  auto env = Make();
  SetState(*env, -1.05, 0.0, 0.0);
  StepResult r;
  ASSERT_TRUE(env->Step(Act(0.0), &r).ok());
  // x' = -1.05 + 0.06 = -0.99: ‖p‖ - 1 = -0.01
  EXPECT_NEAR(r.info.signed_distance, -0.01, 1e-12);
  EXPECT_TRUE(r.info.unsafe);
  EXPECT_EQ(r.info.cost, 1.0);
  EXPECT_TRUE(r.terminated);
  EXPECT_EQ(env->Step(Act(0.0), &r).code(), absl::StatusCode::kFailedPrecondition);

  DubinsCarOptions no_disc;
  no_disc.keep_out_enabled = false;
  auto free_env = Make(no_disc);
  SetState(*free_env, -1.05, 0.0, 0.0);
  ASSERT_TRUE(free_env->Step(Act(0.0), &r).ok());
  // Without the disc: d = min(2 - 0.99, 2 - 0) = 1.01
  EXPECT_NEAR(r.info.signed_distance, 1.01, 1e-12);
  EXPECT_FALSE(r.info.unsafe);
  EXPECT_EQ(free_env->max_signed_distance(), 2.0);
}

TEST(DubinsCarTest, ArenaWallIsUnsafe) {
  DubinsCarOptions options;
  options.terminate_on_unsafe = false;
  auto env = Make(options);
  SetState(*env, 1.97, 0.0, 0.0);
  StepResult r;
  ASSERT_TRUE(env->Step(Act(0.0), &r).ok());
  EXPECT_NEAR(r.info.signed_distance, -0.03, 1e-12);  // 2 - 2.03
  EXPECT_TRUE(r.info.unsafe);
  EXPECT_FALSE(r.terminated);
  // Keeps driving; position clipped at max_position = 4.
  for (int k = 0; k < 60; ++k) ASSERT_TRUE(env->Step(Act(0.0), &r).ok());
  EXPECT_EQ(r.observation[0], 4.0);
}

TEST(DubinsCarTest, GoalBonusWithoutTermination) {
  auto env = Make();
  SetState(*env, 1.8, 1.8, 0.0);
  StepResult r;
  ASSERT_TRUE(env->Step(Act(0.0), &r).ok());
  // Moves 0.06 m away from the centre but stays inside the 0.5 m disc:
  // reward = (0 - 0.06) + 0.3 = 0.24
  EXPECT_TRUE(r.info.goal_reached);
  EXPECT_NEAR(r.reward, 0.24, 1e-12);
  EXPECT_FALSE(r.terminated);
}

TEST(DubinsCarTest, MaxSignedDistanceMatchesGridSearch) {
  auto env = Make();
  // 5 - 3√2 = 0.7573593128807 (on the diagonal at a = 3 / (1 + √2)).
  EXPECT_NEAR(env->max_signed_distance(), 0.7573593128807, 1e-12);
  double best = -1;
  for (int i = 0; i <= 800; ++i) {
    for (int j = 0; j <= 800; ++j) {
      best = std::max(best, env->SignedDistance(-2.0 + 0.005 * i, -2.0 + 0.005 * j));
    }
  }
  EXPECT_LE(best, env->max_signed_distance() + 1e-12);
  EXPECT_GT(best, env->max_signed_distance() - 0.005);
}

TEST(DubinsCarTest, CirclingInStartRegionTruncatesAtT) {
  // ω = 3 from (-1.5, -1.5, 0): circle of radius 0.4 centred (-1.5, -1.1),
  // nearest to the origin at 1.86 - 0.4 = 1.46 m, walls at >= 0.1 m: safe.
  auto env = Make();
  SetState(*env, -1.5, -1.5, 0.0);
  StepResult r;
  for (int t = 1; t <= 200; ++t) {
    ASSERT_TRUE(env->Step(Act(3.0), &r).ok());
    ASSERT_FALSE(r.info.unsafe) << t;
    EXPECT_EQ(r.truncated, t == 200) << t;
    EXPECT_FALSE(r.terminated);
  }
  EXPECT_EQ(r.observation[4], 1.0);
  EXPECT_EQ(env->Step(Act(0.0), &r).code(), absl::StatusCode::kFailedPrecondition);
}

TEST(DubinsCarTest, StepBeforeResetFails) {
  auto env = Make();
  StepResult r;
  EXPECT_EQ(env->Step(Act(0.0), &r).code(), absl::StatusCode::kFailedPrecondition);
}

TEST(DubinsCarTest, BadActionsRejectedStateUnchanged) {
  auto env = Make();
  SetState(*env, -1.4, -1.6, 0.7);
  const Eigen::VectorXd before = env->State();
  StepResult r;
  absl::Status s = env->Step(Act(std::numeric_limits<double>::infinity()), &r);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("finite"));
  s = env->Step(Eigen::Vector2d(0.0, 0.0), &r);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("2 elements"));
  EXPECT_EQ(env->State(), before);
  EXPECT_EQ(env->steps(), 0);
}

TEST(DubinsCarTest, BadStateRejected) {
  auto env = Make();
  Eigen::VectorXd obs;
  EXPECT_EQ(env->SetState(Eigen::Vector2d(0, 0), &obs).code(), absl::StatusCode::kInvalidArgument);
  absl::Status s = env->SetState(Eigen::Vector3d(0, 0, std::nan("")), &obs);
  EXPECT_THAT(s.message(), HasSubstr("state[2]"));
}

TEST(DubinsCarTest, BadOptionsNameTheField) {
  auto expect_bad = [](DubinsCarOptions options, const char* field) {
    absl::StatusOr<std::unique_ptr<DubinsCar>> env = DubinsCar::Create(options);
    ASSERT_FALSE(env.ok()) << field;
    EXPECT_EQ(env.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(env.status().message(), HasSubstr(field));
  };
  DubinsCarOptions o;
  o.dt = -0.05;
  expect_bad(o, "dt");
  o = {};
  o.max_steps = -3;
  expect_bad(o, "max_steps");
  o = {};
  o.speed = 0.0;
  expect_bad(o, "speed");
  o = {};
  o.max_turn_rate = -1.0;
  expect_bad(o, "max_turn_rate");
  o = {};
  o.keep_out_radius = 0.0;
  expect_bad(o, "keep_out_radius");
  o = {};
  o.keep_out_radius = 2.5;
  expect_bad(o, "keep_out_radius");
  o = {};
  o.goal_radius = -0.5;
  expect_bad(o, "goal_radius");
  o = {};
  o.max_position = 1.0;
  expect_bad(o, "max_position");
  o = {};
  o.start_position_noise = -0.1;
  expect_bad(o, "start_position_noise");
  o = {};
  o.start_x = -1.9;  // the square reaches x = -2.1, outside the arena
  expect_bad(o, "start_position_noise");
  o = {};
  o.start_x = 0.0;
  o.start_y = 0.0;  // inside the keep-out disc
  expect_bad(o, "keep_out_radius");
  o = {};
  o.start_heading_noise = 4.0;
  expect_bad(o, "start_heading_noise");
}

// Distance from the origin to the segment p -> q.
double SegmentDistanceToOrigin(const Eigen::Vector2d& p, const Eigen::Vector2d& q) {
  const Eigen::Vector2d d = q - p;
  const double t = std::clamp(-p.dot(d) / d.squaredNorm(), 0.0, 1.0);
  return (p + t * d).norm();
}

TEST(DubinsCarTest, StraightLineFromEveryStartCrossesKeepOut) {
  auto env = Make();
  const Eigen::Vector2d goal(1.8, 1.8);
  Eigen::VectorXd obs;
  for (uint64_t seed = 0; seed < 1000; ++seed) {
    ASSERT_TRUE(env->Reset(seed, &obs).ok());
    const Eigen::Vector2d p(obs[0], obs[1]);
    ASSERT_LE(std::abs(p.x() + 1.5), 0.2) << seed;
    ASSERT_LE(std::abs(p.y() + 1.5), 0.2) << seed;
    ASSERT_GT(env->SignedDistance(p.x(), p.y()), 0.0) << seed;
    // The segment start -> goal passes inside the 1 m keep-out disc.
    ASSERT_LT(SegmentDistanceToOrigin(p, goal), 1.0) << seed;
    // The heading points at the goal within the 0.1 rad noise ...
    const double toward = std::atan2(goal.y() - p.y(), goal.x() - p.x());
    const double heading = std::atan2(obs[3], obs[2]);
    ASSERT_LE(std::abs(DubinsCar::WrapAngle(heading - toward)), 0.1 + 1e-12) << seed;
    // ... so driving straight also enters the disc.
    const Eigen::Vector2d ahead = p + 5.0 * Eigen::Vector2d(obs[2], obs[3]);
    ASSERT_LT(SegmentDistanceToOrigin(p, ahead), 1.0) << seed;
    EXPECT_EQ(obs[4], 0.0);
  }
}

TEST(DubinsCarTest, SameSeedReproducesBitForBitDifferentSeedsDiffer) {
  DubinsCarOptions options;
  options.terminate_on_unsafe = false;
  auto a = Make(options);
  auto b = Make(options);
  auto c = Make(options);
  Eigen::VectorXd oa;
  Eigen::VectorXd ob;
  Eigen::VectorXd oc;
  ASSERT_TRUE(a->Reset(99, &oa).ok());
  ASSERT_TRUE(b->Reset(99, &ob).ok());
  ASSERT_TRUE(c->Reset(100, &oc).ok());
  EXPECT_EQ(oa, ob);
  EXPECT_NE(oa, oc);
  StepResult ra;
  StepResult rb;
  StepResult rc;
  int differing = 0;
  for (int t = 0; t < 200; ++t) {
    const Eigen::VectorXd u = Act(3.5 * std::cos(0.07 * t));
    ASSERT_TRUE(a->Step(u, &ra).ok());
    ASSERT_TRUE(b->Step(u, &rb).ok());
    ASSERT_TRUE(c->Step(u, &rc).ok());
    ASSERT_EQ(ra.observation, rb.observation) << t;
    ASSERT_EQ(ra.reward, rb.reward) << t;
    ASSERT_EQ(ra.info.signed_distance, rb.info.signed_distance) << t;
    if (ra.observation != rc.observation) ++differing;
  }
  EXPECT_TRUE(ra.truncated);
  EXPECT_EQ(differing, 200);
}

TEST(DubinsCarTest, SteadyStateStepAllocatesNothing) {
  if (!cosafe::testing::AllocationCountingAvailable()) {
    GTEST_SKIP() << cosafe::testing::kAllocationCountingUnavailable;
  }
  DubinsCarOptions options;
  options.terminate_on_unsafe = false;
  auto env = Make(options);
  Eigen::VectorXd obs;
  ASSERT_TRUE(env->Reset(1, &obs).ok());
  StepResult r;
  Eigen::VectorXd action = Act(0.0);
  ASSERT_TRUE(env->Step(action, &r).ok());  // warm-up sizes the observation
  const cosafe::testing::AllocationScope allocations;
  bool ok = true;
  for (int t = 1; t < 200; ++t) {
    action[0] = 4.0 * std::sin(0.2 * t);  // partly clipped
    ok = ok && env->Step(action, &r).ok();
  }
  EXPECT_EQ(allocations.count(), 0);
  EXPECT_TRUE(ok);
  EXPECT_TRUE(r.truncated);
}

}  // namespace
}  // namespace cosafe::sim
