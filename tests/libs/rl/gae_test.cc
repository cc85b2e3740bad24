// GAE(lambda) against a hand-computed 5-step trajectory with a termination
// and a (pre-bootstrapped) truncation.
#include "libs/rl/gae.h"

#include "gtest/gtest.h"

namespace cosafe::rl {
namespace {

// gamma = 0.9, lambda = 0.8 (gamma * lambda = 0.72), one trajectory:
//   t        0    1    2    3     4
//   r        1    2    3    13    5     (r_3 = 4 + gamma * V(final) = 4 + 0.9 * 10)
//   V        0.5  1.0  1.5  2.0   2.5
//   done     0    1    0    1     0     (t = 1 terminated, t = 3 truncated)
//   last V = 3 (observation after t = 4)
// By hand, backwards:
//   d4 = 5 + 0.9*3 - 2.5 = 5.2           A4 = 5.2
//   d3 = 13 - 2 = 11 (done)              A3 = 11
//   d2 = 3 + 0.9*2 - 1.5 = 3.3           A2 = 3.3 + 0.72*11 = 11.22
//   d1 = 2 - 1 = 1 (done)                A1 = 1
//   d0 = 1 + 0.9*1 - 0.5 = 1.4           A0 = 1.4 + 0.72*1 = 2.12
//   returns = A + V = 2.62, 2.0, 12.72, 13.0, 7.7
TEST(GaeTest, HandComputedTrajectoryWithDoneAndTruncation) {
  Eigen::MatrixXd rewards(2, 5), values(2, 5), dones(2, 5);
  rewards.row(0) << 1, 2, 3, 13, 5;
  values.row(0) << 0.5, 1.0, 1.5, 2.0, 2.5;
  dones.row(0) << 0, 1, 0, 1, 0;
  // A second instance that must not leak into the first: constant reward 1,
  // V = 0, no dones, last V = 0 -> A_t = sum_k (gamma lambda)^k ... with
  // delta_t = 1 except the last, which is 1 too.
  rewards.row(1).setOnes();
  values.row(1).setZero();
  dones.row(1).setZero();
  Eigen::VectorXd last(2);
  last << 3.0, 0.0;
  Eigen::MatrixXd adv, ret;
  ComputeGae(rewards, values, dones, last, 0.9, 0.8, &adv, &ret);
  const double expected_adv[5] = {2.12, 1.0, 11.22, 11.0, 5.2};
  const double expected_ret[5] = {2.62, 2.0, 12.72, 13.0, 7.7};
  for (int t = 0; t < 5; ++t) {
    EXPECT_NEAR(adv(0, t), expected_adv[t], 1e-12) << "t=" << t;
    EXPECT_NEAR(ret(0, t), expected_ret[t], 1e-12) << "t=" << t;
  }
  // Instance 1: A4 = 1, A3 = 1 + 0.72, A2 = 1 + 0.72 + 0.72^2, ...
  double a = 0.0;
  for (int t = 4; t >= 0; --t) {
    a = 1.0 + 0.72 * a;
    EXPECT_NEAR(adv(1, t), a, 1e-12) << "t=" << t;
    EXPECT_NEAR(ret(1, t), a, 1e-12);
  }
}

TEST(GaeTest, LambdaOneIsDiscountedMonteCarloAndLambdaZeroIsTd) {
  Eigen::MatrixXd rewards(1, 3), values(1, 3), dones = Eigen::MatrixXd::Zero(1, 3);
  rewards << 1, 2, 3;
  values << 0.3, -0.2, 0.7;
  Eigen::VectorXd last(1);
  last << 4.0;
  Eigen::MatrixXd adv, ret;
  ComputeGae(rewards, values, dones, last, 0.5, 1.0, &adv, &ret);
  // returns = discounted reward-to-go bootstrapped with last V.
  EXPECT_NEAR(ret(0, 2), 3 + 0.5 * 4, 1e-12);
  EXPECT_NEAR(ret(0, 1), 2 + 0.5 * 5, 1e-12);
  EXPECT_NEAR(ret(0, 0), 1 + 0.5 * 4.5, 1e-12);
  ComputeGae(rewards, values, dones, last, 0.5, 0.0, &adv, &ret);
  EXPECT_NEAR(adv(0, 0), 1 + 0.5 * -0.2 - 0.3, 1e-12);
  EXPECT_NEAR(adv(0, 1), 2 + 0.5 * 0.7 + 0.2, 1e-12);
  EXPECT_NEAR(adv(0, 2), 3 + 0.5 * 4 - 0.7, 1e-12);
}

}  // namespace
}  // namespace cosafe::rl
