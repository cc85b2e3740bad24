// TransitionJoiner: shards' batches joined column-wise per step, checked
// against the columns each shard sent; order, gaps and shapes enforced.
#include "services/learner/transition_joiner.h"

#include <gtest/gtest.h>

#include <string>

namespace cosafe::services {
namespace {

// A batch of env_id `k`, step `step`, whose values encode (k, step, column).
transport::TransitionBatch Batch(uint32_t k, uint64_t step, int n) {
  transport::TransitionBatch b;
  b.run_id = std::string("run-") + std::to_string(k);
  b.env_id = k;
  b.step = step;
  b.policy_version = 10 + k;
  b.Resize(n, 2, 1);
  for (int c = 0; c < n; ++c) {
    const double v = 1000.0 * k + 10.0 * static_cast<double>(step) + c;
    b.obs.col(c).setConstant(v);
    b.next_obs.col(c).setConstant(v + 0.5);
    b.action(0, c) = -v;
    b.reward(c) = v;
    b.cost(c) = v / 2;
    b.signed_distance(c) = v / 4;
    b.terminated[static_cast<size_t>(c)] = (c + k) % 2;
    b.unsafe[static_cast<size_t>(c)] = k == 1;
    b.truncated[static_cast<size_t>(c)] = (c + k + 1) % 2;
    b.intervened[static_cast<size_t>(c)] = static_cast<uint8_t>(c % 2);
  }
  return b;
}

TEST(SplitEnvsTest, SplitsEvenlyFirstShardsGetTheRemainder) {
  EXPECT_EQ(*SplitEnvs(4, 1), (std::vector<int>{4}));
  EXPECT_EQ(*SplitEnvs(4, 2), (std::vector<int>{2, 2}));
  EXPECT_EQ(*SplitEnvs(5, 3), (std::vector<int>{2, 2, 1}));
  EXPECT_EQ(SplitEnvs(2, 3).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SplitEnvs(2, 0).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(TransitionJoinerTest, OneShardPassesThrough) {
  auto j = TransitionJoiner::Create({3});
  ASSERT_TRUE(j.ok());
  EXPECT_FALSE(j->Pop().has_value());
  ASSERT_TRUE(j->Push(Batch(0, 0, 3)).ok());
  auto out = j->Pop();
  ASSERT_TRUE(out.has_value());
  EXPECT_EQ(out->num_envs(), 3);
  EXPECT_EQ(out->reward(2), 2.0);
  EXPECT_EQ(out->policy_version, 10u);
}

TEST(TransitionJoinerTest, JoinsShardsInEnvIdOrderWhenEveryShardArrived) {
  auto j = TransitionJoiner::Create({2, 1});
  ASSERT_TRUE(j.ok());
  EXPECT_EQ(j->num_envs(), 3);
  // Shard 1 runs two steps ahead; nothing pops until shard 0 catches up.
  ASSERT_TRUE(j->Push(Batch(1, 0, 1)).ok());
  ASSERT_TRUE(j->Push(Batch(1, 1, 1)).ok());
  EXPECT_FALSE(j->Pop().has_value());
  ASSERT_TRUE(j->Push(Batch(0, 0, 2)).ok());
  auto s0 = j->Pop();
  ASSERT_TRUE(s0.has_value());
  EXPECT_FALSE(j->Pop().has_value());
  ASSERT_TRUE(j->Push(Batch(0, 1, 2)).ok());
  auto s1 = j->Pop();
  ASSERT_TRUE(s1.has_value());
  for (const auto* out : {&*s0, &*s1}) {
    ASSERT_EQ(out->num_envs(), 3);
    const uint64_t step = out->step;
    // Columns 0, 1 from shard 0; column 2 is shard 1's column 0.
    const int shard_of[] = {0, 0, 1};
    const int col_of[] = {0, 1, 0};
    for (int c = 0; c < 3; ++c) {
      const transport::TransitionBatch ref =
          Batch(static_cast<uint32_t>(shard_of[c]), step, shard_of[c] == 0 ? 2 : 1);
      const int rc = col_of[c];
      EXPECT_EQ(out->obs.col(c), ref.obs.col(rc));
      EXPECT_EQ(out->next_obs.col(c), ref.next_obs.col(rc));
      EXPECT_EQ(out->action(0, c), ref.action(0, rc));
      EXPECT_EQ(out->reward(c), ref.reward(rc));
      EXPECT_EQ(out->cost(c), ref.cost(rc));
      EXPECT_EQ(out->signed_distance(c), ref.signed_distance(rc));
      EXPECT_EQ(out->terminated[c], ref.terminated[rc]);
      EXPECT_EQ(out->unsafe[c], ref.unsafe[rc]);
      EXPECT_EQ(out->truncated[c], ref.truncated[rc]);
      EXPECT_EQ(out->intervened[c], ref.intervened[rc]);
    }
    EXPECT_EQ(out->policy_version, 10u);  // the oldest of the shards'
    EXPECT_TRUE(out->Validate().ok()) << out->Validate();
  }
  EXPECT_EQ(s0->step, 0u);
  EXPECT_EQ(s1->step, 1u);
}

TEST(TransitionJoinerTest, RefusesGapsWrongShapesAndUnknownShards) {
  auto j = TransitionJoiner::Create({2, 2}, 2);
  ASSERT_TRUE(j.ok());
  EXPECT_EQ(j->Push(Batch(2, 0, 2)).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(j->Push(Batch(0, 0, 3)).code(), absl::StatusCode::kInvalidArgument);
  const absl::Status gap = j->Push(Batch(0, 1, 2));
  EXPECT_EQ(gap.code(), absl::StatusCode::kDataLoss);
  EXPECT_NE(gap.message().find("expected step 0"), std::string::npos) << gap;
  ASSERT_TRUE(j->Push(Batch(0, 0, 2)).ok());
  ASSERT_TRUE(j->Push(Batch(0, 1, 2)).ok());
  EXPECT_EQ(j->Push(Batch(0, 2, 2)).code(), absl::StatusCode::kResourceExhausted);
  transport::TransitionBatch wide = Batch(1, 0, 2);
  wide.Resize(2, 3, 1);  // obs_dim 3, unlike shard 0's 2
  const absl::Status shape = j->Push(wide);
  EXPECT_EQ(shape.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(shape.message().find("obs_dim 3"), std::string::npos) << shape;
  EXPECT_EQ(j->lagging_shard(), 1u);
  EXPECT_EQ(TransitionJoiner::Create({}).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(TransitionJoiner::Create({1, 0}).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace cosafe::services
