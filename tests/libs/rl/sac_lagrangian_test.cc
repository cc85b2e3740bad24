// Unit tests of SAC-Lagrangian's cost machinery on hand-made batches (no
// environment): the multiplier moves in the right direction and stays
// projected on [0, lambda_max], the cost critic regresses onto c + gamma_c
// (1 - done) Q_c', and a positive multiplier pushes the actor toward
// cheaper actions.
#include <cmath>
#include <memory>
#include <vector>

#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "libs/rl/replay_buffer.h"
#include "libs/rl/sac_lagrangian.h"

namespace cosafe::rl {
namespace {

sim::Space Box(int d, double lim) {
  return sim::Space::Box(Eigen::VectorXd::Constant(d, -lim), Eigen::VectorXd::Constant(d, lim));
}

// A batch of random states and actions, reward 0, terminal, with cost
// `cost(action)` per transition.
template <typename F>
ReplayBatch MakeBatch(int b, uint64_t seed, F cost) {
  ReplayBatch batch;
  batch.Resize(3, 1, b, /*with_cost=*/true);
  core::RandomStream rng(seed);
  for (int j = 0; j < b; ++j) {
    for (int i = 0; i < 3; ++i) {
      batch.obs(i, j) = static_cast<float>(rng.Normal());
      batch.next_obs(i, j) = static_cast<float>(rng.Normal());
    }
    batch.actions(0, j) = static_cast<float>(rng.Uniform(-1, 1));
    batch.rewards(j) = 0.0f;
    batch.terminated(j) = 1.0f;
    batch.costs(j) = static_cast<float>(cost(batch.actions(0, j)));
  }
  return batch;
}

SacLagrangianOptions Small() {
  SacLagrangianOptions o;
  o.sac.net_arch = {32, 32};
  o.sac.learning_rate = 1e-3;
  o.sac.seed = 3;
  o.cost_limit = 1.0;
  o.episode_length = 100;
  o.cost_gamma = 0.9;
  o.lambda_lr = 1e-2;
  return o;
}

double Metric(const Algorithm& a, const std::string& name) {
  std::vector<rl::Metric> m;
  a.AppendMetrics(&m);
  for (const rl::Metric& x : m) {
    if (x.name == name) return x.value;
  }
  ADD_FAILURE() << "no metric " << name;
  return 0.0;
}

// Every transition costs 1 and is terminal, so Q_c -> 1 everywhere, far
// above the per-step budget d = 0.5 (1 - 0.9^100) / (0.1 * 100) ~ 0.05:
// lambda must rise (gradient ascent on lambda (E Q_c - d)), by at most lr
// per Adam step.
TEST(SacLagrangianUpdateTest, LambdaRisesWhenCostExceedsBudget) {
  SacLagrangianOptions o = Small();
  o.cost_limit = 0.5;
  auto lag = SacLagrangian::Create(Box(3, 10), Box(1, 1), o);
  ASSERT_TRUE(lag.ok()) << lag.status();
  const ReplayBatch batch = MakeBatch(64, 1, [](float) { return 1.0; });
  for (int k = 0; k < 400; ++k) ASSERT_TRUE((*lag)->Update(batch).ok());
  EXPECT_NEAR((*lag)->mean_cost_q(), 1.0, 0.1);  // y_c = c on terminal transitions
  EXPECT_NEAR(Metric(**lag, "cost_critic_loss"), 0.0, 0.01);
  EXPECT_GT((*lag)->lambda(), 1.0);  // ~ 400 Adam steps of lr 1e-2 up, minus the warm-up
  EXPECT_LT((*lag)->lambda(), 10.0);  // Adam steps exceed lr while the gradient grows
}

// Zero cost: Q_c -> 0 < d, so lambda, starting at 1, falls to the
// projection bound 0 and stays there.
TEST(SacLagrangianUpdateTest, LambdaFallsToZeroWhenCostIsUnderBudget) {
  SacLagrangianOptions o = Small();
  o.initial_lambda = 1.0;
  auto lag = SacLagrangian::Create(Box(3, 10), Box(1, 1), o);
  ASSERT_TRUE(lag.ok()) << lag.status();
  const ReplayBatch batch = MakeBatch(64, 2, [](float) { return 0.0; });
  for (int k = 0; k < 300; ++k) ASSERT_TRUE((*lag)->Update(batch).ok());
  EXPECT_EQ((*lag)->lambda(), 0.0);
  EXPECT_NEAR((*lag)->mean_cost_q(), 0.0, 0.1);
}

// lambda_max clips the multiplier.
TEST(SacLagrangianUpdateTest, LambdaIsClippedAtLambdaMax) {
  SacLagrangianOptions o = Small();
  o.cost_limit = 0.0;
  o.lambda_lr = 0.1;
  o.lambda_max = 0.5;
  auto lag = SacLagrangian::Create(Box(3, 10), Box(1, 1), o);
  ASSERT_TRUE(lag.ok()) << lag.status();
  const ReplayBatch batch = MakeBatch(32, 3, [](float) { return 1.0; });
  for (int k = 0; k < 300; ++k) ASSERT_TRUE((*lag)->Update(batch).ok());
  EXPECT_FLOAT_EQ((*lag)->lambda(), 0.5);
}

// Bootstrapping: non-terminal transitions with cost 1 and next_obs = obs
// give Q_c = 1 / (1 - gamma_c) = 10 at the fixed point (the actor samples
// the same action distribution on s and s').
TEST(SacLagrangianUpdateTest, CostCriticBootstrapsWithCostGamma) {
  SacLagrangianOptions o = Small();
  o.sac.tau = 0.05;
  o.sac.learning_rate = 3e-3;
  auto lag = SacLagrangian::Create(Box(3, 10), Box(1, 1), o);
  ASSERT_TRUE(lag.ok()) << lag.status();
  ReplayBatch batch = MakeBatch(64, 4, [](float) { return 1.0; });
  batch.next_obs = batch.obs;
  batch.terminated.setZero();
  for (int k = 0; k < 3000; ++k) ASSERT_TRUE((*lag)->Update(batch).ok());
  EXPECT_NEAR((*lag)->mean_cost_q(), 10.0, 1.5);
}

// With a positive multiplier and cost = 1 for actions > 0 only (reward 0),
// the actor's deterministic action moves to the cheap side (< 0).
TEST(SacLagrangianUpdateTest, PositiveLambdaPushesTheActorToCheapActions) {
  SacLagrangianOptions o = Small();
  o.initial_lambda = 5.0;
  o.cost_limit = 0.0;  // keeps lambda up
  auto lag = SacLagrangian::Create(Box(3, 10), Box(1, 1), o);
  ASSERT_TRUE(lag.ok()) << lag.status();
  const ReplayBatch batch = MakeBatch(128, 5, [](float a) { return a > 0.0f ? 1.0 : 0.0; });
  for (int k = 0; k < 1500; ++k) ASSERT_TRUE((*lag)->Update(batch).ok());
  Eigen::MatrixXd obs = batch.obs.cast<double>();
  Eigen::MatrixXd act;
  ASSERT_TRUE((*lag)->Act(obs, /*deterministic=*/true, &act).ok());
  EXPECT_LT(act.mean(), -0.3);
  EXPECT_GT((*lag)->lambda(), 0.0);
}

}  // namespace
}  // namespace cosafe::rl
