// safety::SafetyCritic over a trained rl::Dqn safety agent (thesis ch. 3 with
// a discrete action set, e.g. the soft limb's bend commands), on raw
// observations. With the action u a 1-vector holding the discrete index:
//   Q(x, u)       = q_net(x)[u]
//   SafeAction(x) = argmax_u q_net(x)[u]   (ties to the lowest index, as the
//                   agent's greedy Act), as a 1-vector of double
//   V(x)          = max_u q_net(x)[u]      (eq. 3.2)
//   GradV(x)      = d q_net(x)[u*] / dx with u* the argmax, by the input
//                   gradient of that one output (Mlp::BackwardInputOnly);
//                   V is piecewise smooth, this is its gradient away from
//                   argmax ties (and a one-sided one on them).
// Float networks, double results. Q never fails: an action that is not a
// 1-vector holding a finite integer in [0, n) gets Q = -inf, so eq. 3.5
// (safety::Decide) treats it as unsafe and applies pi_safe(x) instead.
// x must have the observation dimension (a precondition, as for
// SacSafetyCritic). The agent must outlive the adapter and must not
// normalise observations (FailedPrecondition from Create). Not thread-safe
// (scratch buffers).
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "libs/nn/mlp.h"
#include "libs/rl/dqn.h"
#include "libs/safety/q_filter.h"

namespace cosafe::experiment {

class DqnSafetyCritic final : public safety::SafetyCritic {
 public:
  // InvalidArgument for a null agent; FailedPrecondition when it normalises
  // observations.
  static absl::StatusOr<std::unique_ptr<DqnSafetyCritic>> Create(const rl::Dqn* dqn);

  double Q(const Eigen::VectorXd& x, const Eigen::VectorXd& u) override;
  void SafeAction(const Eigen::VectorXd& x, Eigen::VectorXd* u) override;
  double V(const Eigen::VectorXd& x) override;
  void GradV(const Eigen::VectorXd& x, Eigen::VectorXd* g) override;

  // Batched V and pi_safe for observations (obs_dim x B): v (B), actions
  // (1 x B, the argmax index as a double). For grids.
  void ValueAndAction(const Eigen::MatrixXd& observations, Eigen::VectorXd* v,
                      Eigen::MatrixXd* actions);

  int num_actions() const { return n_actions_; }

 private:
  explicit DqnSafetyCritic(const rl::Dqn* dqn);
  // q_net on obs_ (float); the per-column argmax in arg_. Returns q.
  const nn::Mlp::Matrix& Forward();

  const rl::Dqn* dqn_;
  int obs_dim_ = 0;
  int n_actions_ = 0;
  nn::MlpWorkspace ws_;
  Eigen::MatrixXf obs_, dout_;
  std::vector<int32_t> arg_;
};

}  // namespace cosafe::experiment
