// The pairwise double-integrator CBF of thesis §2.5.2 and the discrete-time
// CBF condition of §2.3.
//
//   h(x) = dp^T dv / ||dp|| + sqrt(a_max (||dp|| - D_s)),
//   dp = p_i - p_j, dv = v_i - v_j,
//
// evaluated with agent i's safety model (D_s, a_max). Below the safety
// distance the square root is continued as -sqrt(a_max (D_s - ||dp||)), so h
// stays finite and negative inside the unsafe set; ||dp|| is floored at
// kMinSeparation to keep the direction defined.
//
// Discrete-time condition (§2.3): h(f(x, a)) - (1 - alpha) h(x) >= 0 with
// the double integrator (eq. 2.5) discretised exactly for piecewise-constant
// acceleration, p' = p + dt v + dt^2/2 a, v' = v + dt a, and neighbour j
// moving at constant velocity (eq. 2.2). h(f(x, a)) is not affine in a, so
// the constraint is linearised about a_lin (the caller passes 0 or a_nom):
//   h(f(x,a_lin)) + dh/da|a_lin (a - a_lin) - (1 - alpha) h(x) >= 0.
#pragma once

#include "Eigen/Core"
#include "libs/safety/qp2.h"

namespace cosafe::safety {

inline constexpr double kMinSeparation = 1e-6;  // m, floor on ||dp||

struct AgentState2D {
  Eigen::Vector2d p = Eigen::Vector2d::Zero();  // position, m
  Eigen::Vector2d v = Eigen::Vector2d::Zero();  // velocity, m/s
};

struct SafetyModel {
  double d_s = 2.0;    // minimum safe distance D_s, m, > 0
  double a_max = 2.0;  // maximum braking deceleration, m/s^2, > 0
};

// h of agent i with respect to j, with i's model.
double PairwiseCbf(const AgentState2D& i, const AgentState2D& j, const SafetyModel& model);

// Gradient of h with respect to agent i's state, ordered (p_x, p_y, v_x,
// v_y). The gradient with respect to j's state is its negative.
Eigen::Vector4d PairwiseCbfGradient(const AgentState2D& i, const AgentState2D& j,
                                    const SafetyModel& model);

// One step of the double integrator (eq. 2.5) under acceleration a.
AgentState2D StepDoubleIntegrator(const AgentState2D& s, const Eigen::Vector2d& a, double dt);

// The exact discrete-time CBF condition value h(f(x, a)) - (1 - alpha) h(x)
// with j under constant velocity (eq. 2.2).
double DiscreteCbfCondition(const AgentState2D& i, const AgentState2D& j, const SafetyModel& model,
                            double alpha, double dt, const Eigen::Vector2d& a);

// The eq. 2.4 approximation of the condition from two consecutive h values:
// h_k - (1 - alpha) h_{k-1}.
inline double ApproximateCbfCondition(double h_k, double h_k_minus_1, double alpha) {
  return h_k - (1.0 - alpha) * h_k_minus_1;
}

// The linearised discrete-time condition as a half-plane g . a >= b on
// agent i's acceleration (see the header comment).
HalfPlane LinearisedCbfConstraint(const AgentState2D& i, const AgentState2D& j,
                                  const SafetyModel& model, double alpha, double dt,
                                  const Eigen::Vector2d& a_lin);

}  // namespace cosafe::safety
