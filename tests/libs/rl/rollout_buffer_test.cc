#include "libs/rl/rollout_buffer.h"

#include "gtest/gtest.h"
#include "libs/rl/gae.h"

namespace cosafe::rl {
namespace {

TEST(RolloutBufferTest, LayoutIsTimeMajorColumnsAndMatchesGae) {
  const int t_len = 3, n = 2, obs_dim = 2, act_dim = 1;
  RolloutBuffer buf(t_len, n, obs_dim, act_dim);
  EXPECT_EQ(buf.capacity(), 6);
  EXPECT_FALSE(buf.full());
  for (int t = 0; t < t_len; ++t) {
    Eigen::MatrixXf obs(obs_dim, n), act(act_dim, n);
    Eigen::VectorXd r(n), d(n), v(n), lp(n);
    for (int i = 0; i < n; ++i) {
      obs(0, i) = static_cast<float>(10 * t + i);
      obs(1, i) = -static_cast<float>(10 * t + i);
      act(0, i) = static_cast<float>(100 + 10 * t + i);
      r(i) = t + 0.5 * i;
      d(i) = (t == 1 && i == 0) ? 1.0 : 0.0;
      v(i) = 0.1 * t - 0.2 * i;
      lp(i) = -1.0 - t - i;
    }
    buf.Add(obs, act, r, d, v, lp);
  }
  EXPECT_TRUE(buf.full());
  for (int t = 0; t < t_len; ++t) {
    for (int i = 0; i < n; ++i) {
      const int c = t * n + i;
      EXPECT_EQ(buf.observations()(0, c), static_cast<float>(10 * t + i));
      EXPECT_EQ(buf.observations()(1, c), -static_cast<float>(10 * t + i));
      EXPECT_EQ(buf.actions()(0, c), static_cast<float>(100 + 10 * t + i));
      EXPECT_EQ(buf.log_probs()(i, t), -1.0 - t - i);
      EXPECT_EQ(buf.log_probs().data()[c], -1.0 - t - i);  // same flat index
    }
  }
  Eigen::VectorXd last(n);
  last << 0.7, -0.4;
  buf.ComputeReturnsAndAdvantages(last, 0.99, 0.95);
  Eigen::MatrixXd adv, ret;
  ComputeGae(buf.rewards(), buf.values(), buf.dones(), last, 0.99, 0.95, &adv, &ret);
  EXPECT_EQ(buf.advantages(), adv);
  EXPECT_EQ(buf.returns(), ret);
  // The done at (i = 0, t = 1) cuts the bootstrap: A(0, 1) = r - V.
  EXPECT_DOUBLE_EQ(buf.advantages()(0, 1), buf.rewards()(0, 1) - buf.values()(0, 1));

  buf.Reset();
  EXPECT_EQ(buf.pos(), 0);
  EXPECT_FALSE(buf.full());
}

TEST(RolloutBufferDeathTest, AddingToAFullBufferIsABug) {
  RolloutBuffer buf(1, 1, 1, 1);
  Eigen::MatrixXf o = Eigen::MatrixXf::Zero(1, 1);
  Eigen::VectorXd s = Eigen::VectorXd::Zero(1);
  buf.Add(o, o, s, s, s, s);
  EXPECT_DEATH(buf.Add(o, o, s, s, s, s), "full");
}

}  // namespace
}  // namespace cosafe::rl
