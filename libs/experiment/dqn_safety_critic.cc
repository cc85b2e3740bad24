#include "libs/experiment/dqn_safety_critic.h"

#include <cmath>
#include <limits>

#include "libs/nn/distributions.h"

namespace cosafe::experiment {

absl::StatusOr<std::unique_ptr<DqnSafetyCritic>> DqnSafetyCritic::Create(const rl::Dqn* dqn) {
  if (dqn == nullptr) return absl::InvalidArgumentError("DqnSafetyCritic: dqn is null");
  if (dqn->options().normalize_observations) {
    return absl::FailedPreconditionError(
        "DqnSafetyCritic: the safety agent must not normalise observations (GradV)");
  }
  return std::unique_ptr<DqnSafetyCritic>(new DqnSafetyCritic(dqn));
}

DqnSafetyCritic::DqnSafetyCritic(const rl::Dqn* dqn)
    : dqn_(dqn),
      obs_dim_(dqn->observation_space().dim()),
      n_actions_(static_cast<int>(dqn->action_space().n)) {}

const nn::Mlp::Matrix& DqnSafetyCritic::Forward() {
  const nn::Mlp::Matrix& q = dqn_->q_net().Forward(obs_, ws_);
  if (arg_.size() != static_cast<size_t>(q.cols())) arg_.resize(static_cast<size_t>(q.cols()));
  nn::EpsilonGreedy::Argmax<float>(q, arg_);
  return q;
}

double DqnSafetyCritic::Q(const Eigen::VectorXd& x, const Eigen::VectorXd& u) {
  constexpr double kUnsafe = -std::numeric_limits<double>::infinity();
  if (u.size() != 1 || !std::isfinite(u[0]) || u[0] < 0.0 || u[0] >= n_actions_ ||
      std::floor(u[0]) != u[0]) {
    return kUnsafe;
  }
  obs_ = x.cast<float>();
  const nn::Mlp::Matrix& q = dqn_->q_net().Forward(obs_, ws_);
  return static_cast<double>(q(static_cast<Eigen::Index>(u[0]), 0));
}

void DqnSafetyCritic::SafeAction(const Eigen::VectorXd& x, Eigen::VectorXd* u) {
  obs_ = x.cast<float>();
  Forward();
  u->resize(1);
  (*u)[0] = static_cast<double>(arg_[0]);
}

double DqnSafetyCritic::V(const Eigen::VectorXd& x) {
  obs_ = x.cast<float>();
  const nn::Mlp::Matrix& q = Forward();
  return static_cast<double>(q(arg_[0], 0));
}

void DqnSafetyCritic::GradV(const Eigen::VectorXd& x, Eigen::VectorXd* g) {
  obs_ = x.cast<float>();
  Forward();
  // dV/dx = d q(x)[u*] / dx: back-propagate the unit vector e_{u*}.
  if (dout_.rows() != n_actions_ || dout_.cols() != 1) dout_.resize(n_actions_, 1);
  dout_.setZero();
  dout_(arg_[0], 0) = 1.0f;
  dqn_->q_net().BackwardInputOnly(dout_, ws_);
  *g = ws_.input_grad().col(0).cast<double>();
}

void DqnSafetyCritic::ValueAndAction(const Eigen::MatrixXd& observations, Eigen::VectorXd* v,
                                     Eigen::MatrixXd* actions) {
  obs_ = observations.cast<float>();
  const nn::Mlp::Matrix& q = Forward();
  const Eigen::Index b = q.cols();
  v->resize(b);
  actions->resize(1, b);
  for (Eigen::Index j = 0; j < b; ++j) {
    const int32_t a = arg_[static_cast<size_t>(j)];
    (*v)[j] = static_cast<double>(q(a, j));
    (*actions)(0, j) = static_cast<double>(a);
  }
}

}  // namespace cosafe::experiment
