#include "libs/rl/gae.h"

#include "libs/core/check.h"

namespace cosafe::rl {

void ComputeGae(const Eigen::MatrixXd& rewards, const Eigen::MatrixXd& values,
                const Eigen::MatrixXd& dones, const Eigen::VectorXd& last_values, double gamma,
                double lambda, Eigen::MatrixXd* advantages, Eigen::MatrixXd* returns) {
  const Eigen::Index n = rewards.rows();
  const Eigen::Index t_len = rewards.cols();
  COSAFE_CHECK(values.rows() == n && values.cols() == t_len, "values shape");
  COSAFE_CHECK(dones.rows() == n && dones.cols() == t_len, "dones shape");
  COSAFE_CHECK(last_values.size() == n, "last_values size");
  COSAFE_CHECK(advantages != nullptr && returns != nullptr, "null output");
  advantages->resize(n, t_len);
  returns->resize(n, t_len);
  for (Eigen::Index i = 0; i < n; ++i) {
    double next_adv = 0.0;
    for (Eigen::Index t = t_len - 1; t >= 0; --t) {
      const double next_value = t + 1 < t_len ? values(i, t + 1) : last_values(i);
      const double not_done = 1.0 - dones(i, t);
      const double delta = rewards(i, t) + gamma * next_value * not_done - values(i, t);
      next_adv = delta + gamma * lambda * not_done * next_adv;
      (*advantages)(i, t) = next_adv;
    }
  }
  returns->noalias() = *advantages + values;
}

}  // namespace cosafe::rl
