#include "libs/rl/replay_buffer.h"

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <vector>

#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "tests/support/alloc_counter.h"

namespace cosafe::rl {
namespace {

ReplayBuffer MakeBuffer(int64_t capacity, bool cost = false) {
  auto b = ReplayBuffer::Create({capacity, 2, 1, cost});
  EXPECT_TRUE(b.ok()) << b.status();
  return std::move(*b);
}

// Adds one transition whose every field encodes `v`.
void AddOne(ReplayBuffer& buf, double v, bool terminal = false, uint8_t gate = 1) {
  Eigen::MatrixXd obs(2, 1), next(2, 1), act(1, 1);
  obs << v, -v;
  next << v + 0.5, -v - 0.5;
  act << 10 * v;
  Eigen::VectorXd r(1);
  r << 100 * v;
  const uint8_t t = terminal ? 1 : 0;
  const uint8_t g = gate;
  ASSERT_TRUE(buf.Add(obs, act, r, next, {&t, 1}, {}, {&g, 1}).ok());
}

TEST(ReplayBufferTest, ValidatesOptions) {
  EXPECT_EQ(ReplayBuffer::Create({0, 2, 1, false}).status().code(),
            absl::StatusCode::kInvalidArgument);
  auto s = ReplayBuffer::Create({10, 0, 1, false}).status();
  EXPECT_NE(s.message().find("obs_dim"), std::string::npos);
  s = ReplayBuffer::Create({10, 2, 0, false}).status();
  EXPECT_NE(s.message().find("action_dim"), std::string::npos);
}

TEST(ReplayBufferTest, StoresFieldsAndOverwritesCircularly) {
  ReplayBuffer buf = MakeBuffer(3);
  EXPECT_TRUE(buf.empty());
  AddOne(buf, 1.0);
  AddOne(buf, 2.0, /*terminal=*/true);
  EXPECT_EQ(buf.size(), 2);
  EXPECT_FLOAT_EQ(buf.obs(1)(0), 2.0f);
  EXPECT_FLOAT_EQ(buf.next_obs(1)(1), -2.5f);
  EXPECT_FLOAT_EQ(buf.action(1)(0), 20.0f);
  EXPECT_FLOAT_EQ(buf.reward(1), 200.0f);
  EXPECT_TRUE(buf.terminated(1));
  EXPECT_FALSE(buf.terminated(0));
  AddOne(buf, 3.0);
  AddOne(buf, 4.0);  // overwrites slot 0 (the oldest)
  EXPECT_EQ(buf.size(), 3);
  EXPECT_EQ(buf.position(), 1);
  EXPECT_EQ(buf.total_added(), 4);
  EXPECT_FLOAT_EQ(buf.obs(0)(0), 4.0f);
  EXPECT_FLOAT_EQ(buf.obs(1)(0), 2.0f);
  EXPECT_FLOAT_EQ(buf.obs(2)(0), 3.0f);
  AddOne(buf, 5.0);
  EXPECT_FLOAT_EQ(buf.obs(1)(0), 5.0f);
  EXPECT_FALSE(buf.terminated(1));  // the overwrite replaced the flag too
}

TEST(ReplayBufferTest, GatedOffSamplesAreNotStored) {
  ReplayBuffer buf = MakeBuffer(10);
  Eigen::MatrixXd obs(2, 4), next(2, 4), act(1, 4);
  for (int j = 0; j < 4; ++j) {
    obs.col(j) << j, j;
    next.col(j) << j, j;
    act(0, j) = j;
  }
  Eigen::VectorXd r = Eigen::VectorXd::LinSpaced(4, 0, 3);
  const std::vector<uint8_t> term(4, 0);
  const std::vector<uint8_t> gate = {1, 0, 0, 1};
  ASSERT_TRUE(buf.Add(obs, act, r, next, term, {}, gate).ok());
  ASSERT_EQ(buf.size(), 2);
  EXPECT_FLOAT_EQ(buf.obs(0)(0), 0.0f);
  EXPECT_FLOAT_EQ(buf.obs(1)(0), 3.0f);
  // Wrong gate length is refused and stores nothing.
  const std::vector<uint8_t> bad_gate = {1, 1};
  EXPECT_EQ(buf.Add(obs, act, r, next, term, {}, bad_gate).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(buf.size(), 2);
}

TEST(ReplayBufferTest, RejectsShapeMismatchNonFiniteAndMissingCost) {
  ReplayBuffer buf = MakeBuffer(10, /*cost=*/true);
  Eigen::MatrixXd obs = Eigen::MatrixXd::Zero(2, 1), act = Eigen::MatrixXd::Zero(1, 1);
  Eigen::VectorXd r = Eigen::VectorXd::Zero(1);
  const uint8_t t = 0;
  EXPECT_EQ(buf.Add(obs, act, r, obs, {&t, 1}).code(), absl::StatusCode::kInvalidArgument);
  const double c = 1.0;
  ASSERT_TRUE(buf.Add(obs, act, r, obs, {&t, 1}, {&c, 1}).ok());
  EXPECT_FLOAT_EQ(buf.cost(0), 1.0f);
  Eigen::MatrixXd bad_obs = Eigen::MatrixXd::Zero(3, 1);
  EXPECT_EQ(buf.Add(bad_obs, act, r, bad_obs, {&t, 1}, {&c, 1}).code(),
            absl::StatusCode::kInvalidArgument);
  r(0) = std::nan("");
  EXPECT_EQ(buf.Add(obs, act, r, obs, {&t, 1}, {&c, 1}).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(buf.size(), 1);
}

TEST(ReplayBufferTest, AddVecStepUsesFinalObservationAndKeepsTruncationNonTerminal) {
  ReplayBuffer buf = MakeBuffer(10, /*cost=*/true);
  sim::VecStepResult step;
  step.observations = Eigen::MatrixXd::Constant(2, 3, 7.0);      // after auto-reset
  step.final_observations = Eigen::MatrixXd::Constant(2, 3, -1.0);
  step.final_observations.col(1) << 5.0, 5.0;
  step.final_observations.col(2) << 6.0, 6.0;
  step.rewards = Eigen::VectorXd::Constant(3, 1.0);
  step.terminated = {0, 1, 0};
  step.truncated = {0, 0, 1};
  step.infos.resize(3);
  step.infos[1].cost = 1.0;
  const Eigen::MatrixXd obs = Eigen::MatrixXd::Zero(2, 3);
  const Eigen::MatrixXd act = Eigen::MatrixXd::Zero(1, 3);
  ASSERT_TRUE(buf.AddVecStep(obs, act, step).ok());
  ASSERT_EQ(buf.size(), 3);
  EXPECT_FLOAT_EQ(buf.next_obs(0)(0), 7.0f);  // running: next observation
  EXPECT_FLOAT_EQ(buf.next_obs(1)(0), 5.0f);  // terminated: final observation
  EXPECT_FLOAT_EQ(buf.next_obs(2)(0), 6.0f);  // truncated: final observation
  EXPECT_FALSE(buf.terminated(0));
  EXPECT_TRUE(buf.terminated(1));
  EXPECT_FALSE(buf.terminated(2));  // truncation is not terminal
  EXPECT_FLOAT_EQ(buf.cost(1), 1.0f);
  EXPECT_FLOAT_EQ(buf.cost(0), 0.0f);
  // A reward override (safety agent) and a gate.
  Eigen::VectorXd r_safe = Eigen::VectorXd::Constant(3, -2.0);
  const std::vector<uint8_t> gate = {0, 1, 0};
  ASSERT_TRUE(buf.AddVecStep(obs, act, step, &r_safe, gate).ok());
  ASSERT_EQ(buf.size(), 4);
  EXPECT_FLOAT_EQ(buf.reward(3), -2.0f);
  EXPECT_FLOAT_EQ(buf.next_obs(3)(0), 5.0f);
}

TEST(ReplayBufferTest, GatedEpisodeTrackerClosesAfterUnsafeUntilEpisodeEnds) {
  GatedEpisodeTracker tracker(2);
  sim::VecStepResult step;
  step.terminated = {0, 0};
  step.truncated = {0, 0};
  step.infos.resize(2);
  // Step 1: env 0 enters the unsafe set (that transition is still stored).
  step.infos[0].unsafe = true;
  auto g = tracker.Update(step);
  EXPECT_EQ(g[0], 1);
  EXPECT_EQ(g[1], 1);
  // Step 2: env 0 stays unsafe -> gated off; env 1 still open.
  g = tracker.Update(step);
  EXPECT_EQ(g[0], 0);
  EXPECT_EQ(g[1], 1);
  // Step 3: env 0 back to safe but same episode: still closed; episode ends.
  step.infos[0].unsafe = false;
  step.truncated = {1, 0};
  g = tracker.Update(step);
  EXPECT_EQ(g[0], 0);
  // Step 4: a new episode: open again.
  step.truncated = {0, 0};
  g = tracker.Update(step);
  EXPECT_EQ(g[0], 1);
  EXPECT_EQ(g[1], 1);
}

TEST(ReplayBufferTest, SamplingIsUniformOverStoredTransitions) {
  constexpr int kN = 10;
  ReplayBuffer buf = MakeBuffer(kN);
  for (int i = 0; i < 25; ++i) AddOne(buf, i);  // wraps around twice
  ASSERT_EQ(buf.size(), kN);
  core::RandomStream rng(123);
  ReplayBatch batch;
  std::vector<int> counts(kN, 0);
  constexpr int kBatch = 100, kRounds = 400;  // 40000 draws
  for (int r = 0; r < kRounds; ++r) {
    ASSERT_TRUE(buf.Sample(kBatch, rng, &batch).ok());
    for (int b = 0; b < kBatch; ++b) {
      const int64_t i = batch.indices[static_cast<size_t>(b)];
      ++counts[static_cast<size_t>(i)];
      // The batch column is the stored transition.
      ASSERT_FLOAT_EQ(batch.obs(0, b), buf.obs(i)(0));
      ASSERT_FLOAT_EQ(batch.rewards(b), buf.reward(i));
      ASSERT_FLOAT_EQ(batch.next_obs(1, b), buf.next_obs(i)(1));
    }
  }
  // Chi-square goodness of fit, 9 dof: 99.9 % quantile is 27.88.
  const double expected = kBatch * kRounds / static_cast<double>(kN);
  double chi2 = 0.0;
  for (int c : counts) chi2 += (c - expected) * (c - expected) / expected;
  EXPECT_LT(chi2, 27.88);
  // Only the latest 10 values (15..24) are present.
  for (int i = 0; i < kN; ++i) EXPECT_GE(buf.obs(i)(0), 15.0f);
}

TEST(ReplayBufferTest, SampleRefusesEmptyAndBadBatch) {
  ReplayBuffer buf = MakeBuffer(4);
  core::RandomStream rng(1);
  ReplayBatch batch;
  EXPECT_EQ(buf.Sample(8, rng, &batch).code(), absl::StatusCode::kFailedPrecondition);
  AddOne(buf, 1.0);
  EXPECT_EQ(buf.Sample(0, rng, &batch).code(), absl::StatusCode::kInvalidArgument);
}

TEST(ReplayBufferTest, SampleAndAddAllocateNothingInSteadyState) {
  if (!cosafe::testing::AllocationCountingAvailable()) {
    GTEST_SKIP() << cosafe::testing::kAllocationCountingUnavailable;
  }
  ReplayBuffer buf = MakeBuffer(1000, /*cost=*/true);
  core::RandomStream rng(5);
  Eigen::MatrixXd obs = Eigen::MatrixXd::Ones(2, 4), act = Eigen::MatrixXd::Ones(1, 4);
  Eigen::VectorXd r = Eigen::VectorXd::Ones(4);
  const std::vector<uint8_t> term(4, 0), gate(4, 1);
  const std::vector<double> cost(4, 0.5);
  ASSERT_TRUE(buf.Add(obs, act, r, obs, term, cost, gate).ok());
  ReplayBatch batch;
  ASSERT_TRUE(buf.Sample(64, rng, &batch).ok());  // sizes the batch
  const int64_t before = cosafe::testing::AllocationCount();
  for (int k = 0; k < 100; ++k) {
    ASSERT_TRUE(buf.Add(obs, act, r, obs, term, cost, gate).ok());
    ASSERT_TRUE(buf.Sample(64, rng, &batch).ok());
  }
  EXPECT_EQ(cosafe::testing::AllocationCount() - before, 0);
  EXPECT_EQ(batch.costs.size(), 64);
}

}  // namespace
}  // namespace cosafe::rl
