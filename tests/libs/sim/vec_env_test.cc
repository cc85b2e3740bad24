#include "libs/sim/vec_env.h"

#include <cmath>
#include <cstdlib>
#include <limits>
#include <memory>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "libs/sim/double_integrator_1d.h"
#include "tests/support/alloc_counter.h"

namespace cosafe::sim {
namespace {

using ::testing::HasSubstr;

EnvFactory DiFactory(DoubleIntegrator1DOptions options) {
  return [options]() -> absl::StatusOr<std::unique_ptr<Env>> {
    absl::StatusOr<std::unique_ptr<DoubleIntegrator1D>> env = DoubleIntegrator1D::Create(options);
    if (!env.ok()) return env.status();
    return std::unique_ptr<Env>(std::move(env).value());
  };
}

std::unique_ptr<VecEnv> MakeVec(int n, uint64_t seed, DoubleIntegrator1DOptions options = {}) {
  absl::StatusOr<std::unique_ptr<VecEnv>> vec =
      VecEnv::Create(DiFactory(options), VecEnvOptions{.num_envs = n, .seed = seed});
  EXPECT_TRUE(vec.ok()) << vec.status();
  return std::move(vec).value();
}

TEST(VecEnvTest, CreateRejectsBadOptions) {
  absl::StatusOr<std::unique_ptr<VecEnv>> vec =
      VecEnv::Create(DiFactory({}), VecEnvOptions{.num_envs = 0});
  EXPECT_EQ(vec.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(vec.status().message(), HasSubstr("num_envs"));
  vec = VecEnv::Create(EnvFactory(), VecEnvOptions{});
  EXPECT_EQ(vec.status().code(), absl::StatusCode::kInvalidArgument);
  DoubleIntegrator1DOptions bad;
  bad.dt = -1;
  vec = VecEnv::Create(DiFactory(bad), VecEnvOptions{.num_envs = 2});
  EXPECT_EQ(vec.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(vec.status().message(), HasSubstr("env[0]"));
}

TEST(VecEnvTest, StepBeforeResetIsFailedPrecondition) {
  auto vec = MakeVec(2, 1);
  VecStepResult r;
  EXPECT_EQ(vec->Step(Eigen::MatrixXd::Zero(1, 2), &r).code(),
            absl::StatusCode::kFailedPrecondition);
}

TEST(VecEnvTest, ResetUsesPerInstanceStreams) {
  auto vec = MakeVec(3, 77);
  Eigen::MatrixXd obs;
  ASSERT_TRUE(vec->Reset(&obs).ok());
  ASSERT_EQ(obs.rows(), 3);
  ASSERT_EQ(obs.cols(), 3);
  // Instance i's first episode seed is the first draw of stream (77, i).
  auto single = DoubleIntegrator1D::Create({}).value();
  for (int i = 0; i < 3; ++i) {
    core::RandomStream stream = core::RandomStream::ForStream(77, static_cast<uint64_t>(i));
    const Eigen::VectorXd expected = single->Reset(stream.NextU64()).value();
    EXPECT_EQ(obs.col(i), expected) << i;
  }
  EXPECT_NE(obs.col(0), obs.col(1));
}

TEST(VecEnvTest, AutoResetKeepsTerminalObservation) {
  DoubleIntegrator1DOptions options;
  options.max_steps = 3;
  auto vec = MakeVec(2, 5, options);
  Eigen::MatrixXd obs;
  ASSERT_TRUE(vec->Reset(&obs).ok());
  VecStepResult r;
  const Eigen::MatrixXd zero = Eigen::MatrixXd::Zero(1, 2);
  ASSERT_TRUE(vec->Step(zero, &r).ok());
  ASSERT_TRUE(vec->Step(zero, &r).ok());
  EXPECT_EQ(r.truncated, (std::vector<uint8_t>{0, 0}));
  const Eigen::MatrixXd before_last = r.observations;
  ASSERT_TRUE(vec->Step(zero, &r).ok());
  EXPECT_EQ(r.truncated, (std::vector<uint8_t>{1, 1}));
  EXPECT_EQ(r.terminated, (std::vector<uint8_t>{0, 0}));
  EXPECT_EQ(vec->episodes_finished(), 2);
  auto single = DoubleIntegrator1D::Create(options).value();
  for (int i = 0; i < 2; ++i) {
    // Terminal observation: t / T = 3 / 3, position advanced by v dt from the
    // previous step (a = 0).
    EXPECT_EQ(r.final_observations(2, i), 1.0);
    EXPECT_EQ(r.final_observations(1, i), before_last(1, i));
    EXPECT_DOUBLE_EQ(r.final_observations(0, i), before_last(0, i) + 0.05 * before_last(1, i));
    // observations holds a fresh episode, seeded by the stream's second draw.
    core::RandomStream stream = core::RandomStream::ForStream(5, static_cast<uint64_t>(i));
    stream.NextU64();
    const Eigen::VectorXd fresh = single->Reset(stream.NextU64()).value();
    EXPECT_EQ(r.observations.col(i), fresh) << i;
    EXPECT_EQ(r.observations(2, i), 0.0);
  }
  // The fresh episode steps normally.
  ASSERT_TRUE(vec->Step(zero, &r).ok());
  EXPECT_EQ(r.observations(2, 0), 1.0 / 3.0);
}

TEST(VecEnvTest, TerminationAutoResets) {
  DoubleIntegrator1DOptions options;
  options.random_start = false;
  options.start_position = 1.99;
  options.start_velocity = 2.0;  // x' = 1.99 + 0.1 > 2: unsafe in one step
  auto vec = MakeVec(1, 3, options);
  Eigen::MatrixXd obs;
  ASSERT_TRUE(vec->Reset(&obs).ok());
  VecStepResult r;
  ASSERT_TRUE(vec->Step(Eigen::MatrixXd::Zero(1, 1), &r).ok());
  EXPECT_EQ(r.terminated[0], 1);
  EXPECT_TRUE(r.infos[0].unsafe);
  EXPECT_GT(r.final_observations(0, 0), 2.0);
  EXPECT_EQ(r.observations.col(0), Eigen::Vector3d(1.99, 2.0, 0.0));
}

TEST(VecEnvTest, InstanceEpisodesIndependentOfN) {
  DoubleIntegrator1DOptions options;
  options.max_steps = 50;  // several episodes (and some terminations) in 400 steps
  auto one = MakeVec(1, 2024, options);
  auto four = MakeVec(4, 2024, options);
  Eigen::MatrixXd o1;
  Eigen::MatrixXd o4;
  ASSERT_TRUE(one->Reset(&o1).ok());
  ASSERT_TRUE(four->Reset(&o4).ok());
  ASSERT_EQ(o1.col(0), o4.col(0));
  VecStepResult r1;
  VecStepResult r4;
  Eigen::MatrixXd a1(1, 1);
  Eigen::MatrixXd a4(1, 4);
  for (int t = 0; t < 400; ++t) {
    a1(0, 0) = 2.0 * std::sin(0.3 * t);
    a4 << a1(0, 0), -1.0, 0.5, 2.0 * std::cos(0.2 * t);
    ASSERT_TRUE(one->Step(a1, &r1).ok());
    ASSERT_TRUE(four->Step(a4, &r4).ok());
    ASSERT_EQ(r1.observations.col(0), r4.observations.col(0)) << t;
    ASSERT_EQ(r1.rewards[0], r4.rewards[0]) << t;
    ASSERT_EQ(r1.terminated[0], r4.terminated[0]) << t;
    ASSERT_EQ(r1.truncated[0], r4.truncated[0]) << t;
    if (r1.terminated[0] || r1.truncated[0]) {
      ASSERT_EQ(r1.final_observations.col(0), r4.final_observations.col(0)) << t;
    }
  }
  EXPECT_GE(one->episodes_finished(), 8);
  // Same run seed, same N: bit-for-bit again; another run seed differs.
  auto again = MakeVec(4, 2024, options);
  auto other = MakeVec(4, 2025, options);
  Eigen::MatrixXd oa;
  Eigen::MatrixXd ob;
  ASSERT_TRUE(again->Reset(&oa).ok());
  ASSERT_TRUE(other->Reset(&ob).ok());
  EXPECT_EQ(oa, o4);
  EXPECT_NE(ob, o4);
}

TEST(VecEnvTest, BadColumnRejectsWholeBatch) {
  auto vec = MakeVec(3, 9);
  Eigen::MatrixXd obs;
  ASSERT_TRUE(vec->Reset(&obs).ok());
  std::vector<Eigen::VectorXd> before;
  for (int i = 0; i < 3; ++i) before.push_back(vec->env(i).State());
  Eigen::MatrixXd actions(1, 3);
  actions << 1.0, std::numeric_limits<double>::quiet_NaN(), -1.0;
  VecStepResult r;
  absl::Status s = vec->Step(actions, &r);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("env[1]"));
  for (int i = 0; i < 3; ++i) EXPECT_EQ(vec->env(i).State(), before[static_cast<size_t>(i)]) << i;
  // Wrong shape is rejected too.
  s = vec->Step(Eigen::MatrixXd::Zero(1, 2), &r);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("1 x 3"));
  s = vec->Step(Eigen::MatrixXd::Zero(2, 3), &r);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  for (int i = 0; i < 3; ++i) EXPECT_EQ(vec->env(i).State(), before[static_cast<size_t>(i)]) << i;
  // A good batch still works afterwards.
  EXPECT_TRUE(vec->Step(Eigen::MatrixXd::Zero(1, 3), &r).ok());
}

TEST(VecEnvTest, OutputsAreReusedWithoutReallocation) {
  auto vec = MakeVec(4, 1);
  Eigen::MatrixXd obs;
  ASSERT_TRUE(vec->Reset(&obs).ok());
  VecStepResult r;
  const Eigen::MatrixXd zero = Eigen::MatrixXd::Zero(1, 4);
  ASSERT_TRUE(vec->Step(zero, &r).ok());
  const double* obs_data = r.observations.data();
  const double* final_data = r.final_observations.data();
  const StepInfo* info_data = r.infos.data();
  for (int t = 0; t < 300; ++t) ASSERT_TRUE(vec->Step(zero, &r).ok());
  EXPECT_EQ(r.observations.data(), obs_data);
  EXPECT_EQ(r.final_observations.data(), final_data);
  EXPECT_EQ(r.infos.data(), info_data);
}

TEST(VecEnvTest, SteadyStateStepAllocatesNothing) {
  if (!cosafe::testing::AllocationCountingAvailable()) {
    GTEST_SKIP() << cosafe::testing::kAllocationCountingUnavailable;
  }
  DoubleIntegrator1DOptions options;
  options.max_steps = 20;  // auto-resets inside the measured window
  auto vec = MakeVec(16, 3, options);
  Eigen::MatrixXd obs;
  ASSERT_TRUE(vec->Reset(&obs).ok());
  VecStepResult r;
  Eigen::MatrixXd actions = Eigen::MatrixXd::Constant(1, 16, 3.0);  // clipped, some unsafe
  ASSERT_TRUE(vec->Step(actions, &r).ok());  // warm-up sizes the outputs
  bool ok = true;
  const int64_t allocations = cosafe::testing::CountAllocations([&] {
    for (int t = 0; t < 500; ++t) ok = ok && vec->Step(actions, &r).ok();
  });
  EXPECT_TRUE(ok);
  EXPECT_EQ(allocations, 0);
  EXPECT_GT(vec->episodes_finished(), 16 * 10);
}

}  // namespace
}  // namespace cosafe::sim
