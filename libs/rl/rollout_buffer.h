// On-policy rollout storage for PPO (SB3 RolloutBuffer): n_steps x N
// transitions of N env instances, plus GAE(lambda) advantages and returns.
//
// Layout: transition (t, i) (time t, instance i) is column t * N + i of the
// observation / action matrices, and element (i, t) of the N x T scalar
// matrices (rewards, dones, values, log_probs, advantages, returns), which
// is the same flat index. Observations and actions are float32 (network
// inputs); scalars are double (GAE is accumulated in double).
//
// The stored action is the raw (unclipped) policy sample; the reward of a
// truncated step already includes gamma * V(final observation) (the
// caller adds it, see gae.h). All storage is allocated at construction:
// Add and ComputeReturnsAndAdvantages never allocate.
#pragma once

#include <cstdint>

#include "Eigen/Core"

namespace cosafe::rl {

class RolloutBuffer {
 public:
  RolloutBuffer(int n_steps, int num_envs, int obs_dim, int act_dim);

  int n_steps() const { return n_steps_; }
  int num_envs() const { return num_envs_; }
  int obs_dim() const { return static_cast<int>(observations_.rows()); }
  int act_dim() const { return static_cast<int>(actions_.rows()); }
  // Transitions held when full (n_steps * N).
  int64_t capacity() const { return static_cast<int64_t>(n_steps_) * num_envs_; }
  int pos() const { return pos_; }  // vector steps added since Reset
  bool full() const { return pos_ == n_steps_; }

  void Reset() { pos_ = 0; }

  // Appends one vector step: obs (obs_dim x N), actions (act_dim x N),
  // rewards / dones / values / log_probs (N each). COSAFE_CHECKs shapes
  // and that the buffer is not full.
  void Add(const Eigen::Ref<const Eigen::MatrixXf>& obs,
           const Eigen::Ref<const Eigen::MatrixXf>& actions,
           const Eigen::Ref<const Eigen::VectorXd>& rewards,
           const Eigen::Ref<const Eigen::VectorXd>& dones,
           const Eigen::Ref<const Eigen::VectorXd>& values,
           const Eigen::Ref<const Eigen::VectorXd>& log_probs);

  // GAE over the full buffer; last_values = V(observation after the last
  // step) per instance. COSAFE_CHECKs that the buffer is full.
  void ComputeReturnsAndAdvantages(const Eigen::VectorXd& last_values, double gamma,
                                   double lambda);

  const Eigen::MatrixXf& observations() const { return observations_; }  // obs_dim x T*N
  const Eigen::MatrixXf& actions() const { return actions_; }            // act_dim x T*N
  const Eigen::MatrixXd& rewards() const { return rewards_; }            // N x T
  const Eigen::MatrixXd& dones() const { return dones_; }
  const Eigen::MatrixXd& values() const { return values_; }
  const Eigen::MatrixXd& log_probs() const { return log_probs_; }
  const Eigen::MatrixXd& advantages() const { return advantages_; }
  const Eigen::MatrixXd& returns() const { return returns_; }

 private:
  int n_steps_;
  int num_envs_;
  int pos_ = 0;
  Eigen::MatrixXf observations_;
  Eigen::MatrixXf actions_;
  Eigen::MatrixXd rewards_;
  Eigen::MatrixXd dones_;
  Eigen::MatrixXd values_;
  Eigen::MatrixXd log_probs_;
  Eigen::MatrixXd advantages_;
  Eigen::MatrixXd returns_;
};

}  // namespace cosafe::rl
