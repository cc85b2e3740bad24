#include "libs/rl/rollout_buffer.h"

#include "libs/core/check.h"
#include "libs/rl/gae.h"

namespace cosafe::rl {

RolloutBuffer::RolloutBuffer(int n_steps, int num_envs, int obs_dim, int act_dim)
    : n_steps_(n_steps),
      num_envs_(num_envs),
      observations_(Eigen::MatrixXf::Zero(obs_dim, static_cast<Eigen::Index>(n_steps) * num_envs)),
      actions_(Eigen::MatrixXf::Zero(act_dim, static_cast<Eigen::Index>(n_steps) * num_envs)),
      rewards_(Eigen::MatrixXd::Zero(num_envs, n_steps)),
      dones_(Eigen::MatrixXd::Zero(num_envs, n_steps)),
      values_(Eigen::MatrixXd::Zero(num_envs, n_steps)),
      log_probs_(Eigen::MatrixXd::Zero(num_envs, n_steps)),
      advantages_(Eigen::MatrixXd::Zero(num_envs, n_steps)),
      returns_(Eigen::MatrixXd::Zero(num_envs, n_steps)) {
  COSAFE_CHECK(n_steps >= 1 && num_envs >= 1 && obs_dim >= 1 && act_dim >= 1,
               "bad RolloutBuffer shape");
}

void RolloutBuffer::Add(const Eigen::Ref<const Eigen::MatrixXf>& obs,
                        const Eigen::Ref<const Eigen::MatrixXf>& actions,
                        const Eigen::Ref<const Eigen::VectorXd>& rewards,
                        const Eigen::Ref<const Eigen::VectorXd>& dones,
                        const Eigen::Ref<const Eigen::VectorXd>& values,
                        const Eigen::Ref<const Eigen::VectorXd>& log_probs) {
  COSAFE_CHECK(pos_ < n_steps_, "RolloutBuffer is full");
  COSAFE_CHECK(obs.rows() == observations_.rows() && obs.cols() == num_envs_, "obs shape");
  COSAFE_CHECK(actions.rows() == actions_.rows() && actions.cols() == num_envs_, "actions shape");
  COSAFE_CHECK(rewards.size() == num_envs_ && dones.size() == num_envs_ &&
                   values.size() == num_envs_ && log_probs.size() == num_envs_,
               "scalar shapes");
  const Eigen::Index c0 = static_cast<Eigen::Index>(pos_) * num_envs_;
  observations_.middleCols(c0, num_envs_) = obs;
  actions_.middleCols(c0, num_envs_) = actions;
  rewards_.col(pos_) = rewards;
  dones_.col(pos_) = dones;
  values_.col(pos_) = values;
  log_probs_.col(pos_) = log_probs;
  ++pos_;
}

void RolloutBuffer::ComputeReturnsAndAdvantages(const Eigen::VectorXd& last_values, double gamma,
                                                double lambda) {
  COSAFE_CHECK(full(), "RolloutBuffer not full");
  ComputeGae(rewards_, values_, dones_, last_values, gamma, lambda, &advantages_, &returns_);
}

}  // namespace cosafe::rl
