// The steady-state off-policy update steps allocate no heap memory: the
// global allocation functions (operator new / delete and malloc & co.) are
// replaced in this binary by counting versions (tests/support/alloc_counter.h).
#include <cstdint>
#include <memory>

#include "gtest/gtest.h"
#include "libs/rl/ddpg.h"
#include "libs/rl/dqn.h"
#include "libs/rl/sac.h"
#include "libs/rl/sac_lagrangian.h"
#include "libs/rl/td3.h"
#include "tests/support/alloc_counter.h"

namespace cosafe::rl {
namespace {

sim::Space Box(int d, double lim) {
  return sim::Space::Box(Eigen::VectorXd::Constant(d, -lim), Eigen::VectorXd::Constant(d, lim));
}

void Fill(OffPolicyAlgorithm& algo, int obs_dim, int act_dim, bool discrete, bool cost) {
  core::RandomStream rng(9);
  Eigen::MatrixXd obs(obs_dim, 1), next(obs_dim, 1), act(act_dim, 1);
  Eigen::VectorXd r(1);
  for (int k = 0; k < 500; ++k) {
    for (int i = 0; i < obs_dim; ++i) {
      obs(i, 0) = rng.Normal();
      next(i, 0) = rng.Normal();
    }
    for (int i = 0; i < act_dim; ++i) {
      act(i, 0) = discrete ? static_cast<double>(rng.UniformInt(4)) : rng.Uniform(-1, 1);
    }
    r(0) = rng.Normal();
    const uint8_t done = k % 50 == 0 ? 1 : 0;
    const double c = rng.Bernoulli(0.2) ? 1.0 : 0.0;
    ASSERT_TRUE(algo.mutable_replay_buffer()
                    .Add(obs, act, r, next, {&done, 1},
                         cost ? std::span<const double>(&c, 1) : std::span<const double>())
                    .ok());
  }
}

int64_t AllocationsOver(OffPolicyAlgorithm& algo, int updates) {
  for (int k = 0; k < 3; ++k) EXPECT_TRUE(algo.TrainOnce().ok());  // sizes the scratch
  const int64_t before = cosafe::testing::AllocationCount();
  for (int k = 0; k < updates; ++k) EXPECT_TRUE(algo.TrainOnce().ok());
  return cosafe::testing::AllocationCount() - before;
}

TEST(OffPolicyAllocTest, CounterSeesAllocations) {
  if (!cosafe::testing::AllocationCountingAvailable()) {
    GTEST_SKIP() << cosafe::testing::kAllocationCountingUnavailable;
  }
  const int64_t before = cosafe::testing::AllocationCount();
  Eigen::MatrixXf* volatile p = new Eigen::MatrixXf(16, 16);
  EXPECT_GE(cosafe::testing::AllocationCount() - before, 2);  // the object and its storage
  delete p;
}

TEST(OffPolicyAllocTest, SacUpdateAllocatesNothing) {
  if (!cosafe::testing::AllocationCountingAvailable()) {
    GTEST_SKIP() << cosafe::testing::kAllocationCountingUnavailable;
  }
  SacOptions o;  // SB3 defaults: [256, 256], batch 256
  o.buffer_size = 1000;
  auto sac = Sac::Create(Box(8, 10), Box(2, 1), o);
  ASSERT_TRUE(sac.ok()) << sac.status();
  Fill(**sac, 8, 2, false, false);
  EXPECT_EQ(AllocationsOver(**sac, 10), 0);
  // Act with a fixed batch size is allocation-free too.
  Eigen::MatrixXd obs = Eigen::MatrixXd::Zero(8, 4), act;
  ASSERT_TRUE((*sac)->Act(obs, false, &act).ok());
  const int64_t before = cosafe::testing::AllocationCount();
  for (int k = 0; k < 10; ++k) ASSERT_TRUE((*sac)->Act(obs, k % 2 == 0, &act).ok());
  EXPECT_EQ(cosafe::testing::AllocationCount() - before, 0);
}

TEST(OffPolicyAllocTest, DqnUpdateAllocatesNothing) {
  if (!cosafe::testing::AllocationCountingAvailable()) {
    GTEST_SKIP() << cosafe::testing::kAllocationCountingUnavailable;
  }
  DqnOptions o;
  o.net_arch = {256, 256};
  o.batch_size = 64;
  o.buffer_size = 1000;
  auto dqn = Dqn::Create(Box(4, 10), sim::Space::Discrete(4), o);
  ASSERT_TRUE(dqn.ok()) << dqn.status();
  Fill(**dqn, 4, 1, true, false);
  EXPECT_EQ(AllocationsOver(**dqn, 10), 0);
}

TEST(OffPolicyAllocTest, Td3AndDdpgUpdatesAllocateNothing) {
  if (!cosafe::testing::AllocationCountingAvailable()) {
    GTEST_SKIP() << cosafe::testing::kAllocationCountingUnavailable;
  }
  Td3Options o;
  o.buffer_size = 1000;
  auto td3 = Td3::Create(Box(5, 10), Box(2, 1), o);
  ASSERT_TRUE(td3.ok()) << td3.status();
  Fill(**td3, 5, 2, false, false);
  EXPECT_EQ(AllocationsOver(**td3, 6), 0);
  DdpgOptions d;
  d.buffer_size = 1000;
  auto ddpg = Ddpg::Create(Box(5, 10), Box(2, 1), d);
  ASSERT_TRUE(ddpg.ok()) << ddpg.status();
  Fill(**ddpg, 5, 2, false, false);
  EXPECT_EQ(AllocationsOver(**ddpg, 6), 0);
}

TEST(OffPolicyAllocTest, SacLagrangianUpdateAllocatesNothing) {
  if (!cosafe::testing::AllocationCountingAvailable()) {
    GTEST_SKIP() << cosafe::testing::kAllocationCountingUnavailable;
  }
  SacLagrangianOptions o;
  o.sac.buffer_size = 1000;
  o.sac.net_arch = {64, 64};
  auto lag = SacLagrangian::Create(Box(5, 10), Box(1, 3), o);
  ASSERT_TRUE(lag.ok()) << lag.status();
  Fill(**lag, 5, 1, false, true);
  EXPECT_EQ(AllocationsOver(**lag, 10), 0);
}

}  // namespace
}  // namespace cosafe::rl
