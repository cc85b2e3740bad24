#include "libs/safety/pairwise_cbf.h"

#include <algorithm>
#include <cmath>

namespace cosafe::safety {

double PairwiseCbf(const AgentState2D& i, const AgentState2D& j, const SafetyModel& model) {
  const Eigen::Vector2d dp = i.p - j.p;
  const Eigen::Vector2d dv = i.v - j.v;
  const double r = std::max(dp.norm(), kMinSeparation);
  const double e = r - model.d_s;
  const double root = e >= 0.0 ? std::sqrt(model.a_max * e) : -std::sqrt(-model.a_max * e);
  return dp.dot(dv) / r + root;
}

Eigen::Vector4d PairwiseCbfGradient(const AgentState2D& i, const AgentState2D& j,
                                    const SafetyModel& model) {
  const Eigen::Vector2d dp = i.p - j.p;
  const Eigen::Vector2d dv = i.v - j.v;
  const double r = std::max(dp.norm(), kMinSeparation);
  const Eigen::Vector2d u = dp / r;
  // d(u . dv)/d dp = (dv - (u . dv) u) / r; d(+-sqrt(a |r - D|))/d dp =
  // a / (2 sqrt(a |r - D|)) u on both branches (|r - D| floored at
  // kMinSeparation so the gradient stays finite on the boundary).
  const double e = std::max(std::abs(r - model.d_s), kMinSeparation);
  const double droot = model.a_max / (2.0 * std::sqrt(model.a_max * e));
  // Below kMinSeparation r is the constant floor, so h is linear in dp.
  const Eigen::Vector2d grad_p = dp.norm() >= kMinSeparation
                                     ? Eigen::Vector2d((dv - u.dot(dv) * u) / r + droot * u)
                                     : Eigen::Vector2d(dv / r);
  Eigen::Vector4d g;
  g << grad_p, u;
  return g;
}

AgentState2D StepDoubleIntegrator(const AgentState2D& s, const Eigen::Vector2d& a, double dt) {
  AgentState2D out;
  out.p = s.p + dt * s.v + (0.5 * dt * dt) * a;
  out.v = s.v + dt * a;
  return out;
}

double DiscreteCbfCondition(const AgentState2D& i, const AgentState2D& j, const SafetyModel& model,
                            double alpha, double dt, const Eigen::Vector2d& a) {
  const AgentState2D i_next = StepDoubleIntegrator(i, a, dt);
  const AgentState2D j_next = StepDoubleIntegrator(j, Eigen::Vector2d::Zero(), dt);
  return PairwiseCbf(i_next, j_next, model) - (1.0 - alpha) * PairwiseCbf(i, j, model);
}

HalfPlane LinearisedCbfConstraint(const AgentState2D& i, const AgentState2D& j,
                                  const SafetyModel& model, double alpha, double dt,
                                  const Eigen::Vector2d& a_lin) {
  const AgentState2D i_next = StepDoubleIntegrator(i, a_lin, dt);
  const AgentState2D j_next = StepDoubleIntegrator(j, Eigen::Vector2d::Zero(), dt);
  const double h_next = PairwiseCbf(i_next, j_next, model);
  const Eigen::Vector4d grad = PairwiseCbfGradient(i_next, j_next, model);
  // Chain rule: dp'/da = dt^2/2 I, dv'/da = dt I.
  HalfPlane row;
  row.g = (0.5 * dt * dt) * grad.head<2>() + dt * grad.tail<2>();
  row.b = (1.0 - alpha) * PairwiseCbf(i, j, model) - h_next + row.g.dot(a_lin);
  return row;
}

}  // namespace cosafe::safety
