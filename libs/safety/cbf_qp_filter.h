// The CBF-QP safety filter of §2.3 for a planar double-integrator agent:
//
//   a = argmin ||a - a_nom||^2  s.t.  h_j(f(x, a)) - (1 - alpha) h_j(x) >= 0
//                                     for every neighbour j,  |a_k| <= a_box,
//
// with each condition linearised about a_lin = a_nom (pairwise_cbf.h) and
// solved exactly by SolveQp2 (slack relaxation when infeasible). Keeps its
// constraint scratch, so the steady state allocates nothing.
#pragma once

#include <span>
#include <vector>

#include "absl/status/statusor.h"
#include "libs/safety/pairwise_cbf.h"
#include "libs/safety/qp2.h"

namespace cosafe::safety {

struct CbfQpFilterOptions {
  double dt = 0.05;           // control period, s, > 0
  double a_box = 2.0;         // per-axis acceleration bound, m/s^2, > 0
  double slack_weight = 1e6;  // penalty on the relaxation slack, > 0
  int max_neighbours = 16;    // capacity reserved up front, >= 1, <= 60
};

class CbfQpFilter {
 public:
  // InvalidArgument naming the field for bad options.
  static absl::StatusOr<CbfQpFilter> Create(const CbfQpFilterOptions& options);

  // Filters a_nom for agent `self` (with its model and decay rate alpha in
  // [0, 1]) against `others`. Inputs must be finite.
  Qp2Solution Filter(const AgentState2D& self, const SafetyModel& model, double alpha,
                     std::span<const AgentState2D> others, const Eigen::Vector2d& a_nom);

  const CbfQpFilterOptions& options() const { return options_; }

 private:
  explicit CbfQpFilter(const CbfQpFilterOptions& options);
  CbfQpFilterOptions options_;
  std::vector<HalfPlane> rows_;
};

}  // namespace cosafe::safety
