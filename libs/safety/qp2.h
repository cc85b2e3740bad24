// An exact dense QP solver for two decision variables, the shape of every
// CBF-QP in the thesis (a planar acceleration a = (a_x, a_y)):
//
//   minimise   ||a - a_nom||^2
//   subject to g_i . a >= b_i   for every constraint i  (CBF constraints)
//              lo <= a <= hi                              (action box)
//
// Solved by an active-set method, exact for two variables. When the CBF
// constraints and the box have no common point the solver applies the
// documented relaxation: the box stays hard and one shared slack s >= 0 is
// added to every CBF row (g_i . a + s >= b_i) with the penalty
// slack_weight * s^2, i.e. the least-violating action closest to a_nom.
// The result is always finite for finite inputs.
#pragma once

#include <cstdint>
#include <span>

#include "Eigen/Core"
#include "absl/status/statusor.h"

namespace cosafe::safety {

// One linear inequality g . a >= b on the 2-D decision variable.
struct HalfPlane {
  Eigen::Vector2d g = Eigen::Vector2d::Zero();
  double b = 0.0;
};

struct Qp2Problem {
  Eigen::Vector2d a_nom = Eigen::Vector2d::Zero();  // nominal action
  std::span<const HalfPlane> constraints;           // CBF rows; at most 60
  Eigen::Vector2d lo = Eigen::Vector2d::Constant(-1.0);  // box lower bound, lo <= hi
  Eigen::Vector2d hi = Eigen::Vector2d::Constant(1.0);   // box upper bound
  double slack_weight = 1e6;  // penalty on the shared slack when infeasible, > 0
};

struct Qp2Solution {
  Eigen::Vector2d a = Eigen::Vector2d::Zero();  // the optimal action
  bool feasible = true;     // false: the slack relaxation was used
  double slack = 0.0;       // the slack s >= 0 (0 when feasible)
  uint64_t active_mask = 0; // bit i: CBF row i active (tight) at the optimum
  uint8_t box_active = 0;   // bits 0..3: a_x = lo_x, a_x = hi_x, a_y = lo_y, a_y = hi_y
  double objective = 0.0;   // ||a - a_nom||^2 (+ slack_weight * s^2 if relaxed)
};

// Solves the problem; inputs must be finite (hot-path entry; see
// SolveQp2Checked for untrusted input). Allocates nothing.
Qp2Solution SolveQp2(const Qp2Problem& problem);

// Validates the problem (finite entries, lo <= hi, slack_weight > 0, at most
// 60 constraints), then solves it. InvalidArgument names the field.
absl::StatusOr<Qp2Solution> SolveQp2Checked(const Qp2Problem& problem);

}  // namespace cosafe::safety
