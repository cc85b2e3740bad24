// Generalised Advantage Estimation, GAE(lambda) (Schulman et al. 2016), with
// SB3's RolloutBuffer.compute_returns_and_advantage semantics.
//
// Layout: N x T matrices (row = env instance, column = time step), so that
// element (i, t) sits at flat index t * N + i, the same order as the rollout
// buffer's observation columns.
//
// dones(i, t) = 1 when the episode of instance i ended at step t
// (terminated OR truncated); the value after a done is not bootstrapped.
// Truncation is handled before GAE: the rollout adds gamma * V(final_obs)
// to the reward of a truncated (not terminated) step, as SB3 does, so GAE
// treats it as a done.
//
//   next_value(i, t) = t < T-1 ? values(i, t+1) : last_values(i)
//   delta(i, t)      = r(i, t) + gamma * next_value * (1 - done(i, t)) - values(i, t)
//   A(i, t)          = delta + gamma * lambda * (1 - done(i, t)) * A(i, t+1)
//   returns          = A + values        (the value-function target)
#pragma once

#include "Eigen/Core"

namespace cosafe::rl {

// All inputs N x T except last_values (N); outputs resized to N x T
// (allocation-free when already that shape). COSAFE_CHECKs the shapes.
void ComputeGae(const Eigen::MatrixXd& rewards, const Eigen::MatrixXd& values,
                const Eigen::MatrixXd& dones, const Eigen::VectorXd& last_values, double gamma,
                double lambda, Eigen::MatrixXd* advantages, Eigen::MatrixXd* returns);

}  // namespace cosafe::rl
