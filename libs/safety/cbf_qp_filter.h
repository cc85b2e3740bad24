// The CBF-QP safety filter of §2.3 for a planar double-integrator agent:
//
//   a = argmin ||a - a_nom||^2  s.t.  h_j(f(x, a)) - (1 - alpha) h_j(x) >= 0
//                                     for every neighbour j,  |a_k| <= a_box,
//
// with each condition linearised about a_lin = a_nom (pairwise_cbf.h) and
// solved exactly by SolveQp2 (slack relaxation when infeasible). Keeps its
// constraint scratch, so the steady state allocates nothing.
//
// Responsibility (share of each pairwise condition). The thesis's filter
// (§2.4.2, eq. 2.2) assumes every neighbour coasts. Between two agents that
// both filter against each other that double-counts the drift. For a
// homogeneous pair (same D_s and a_max) h_ij = h_ji = h depends only on the
// relative state, and the joint next value, linearised about a_i = a_j = 0,
// is
//   h(f(x; a_i, a_j)) ~= h0 + g . a_i - g . a_j,
// h0 = h(f(x; 0, 0)) the constant-velocity drift term (both coasting, shared
// by both agents), g = dh/da_i = -dh/da_j. With R_i = (1 - alpha_i) h - h0,
// the thesis's agent i enforces g . a_i >= R_i and j enforces
// (-g) . a_j >= R_j, so the pair only guarantees
//   h' >= (1 - alpha_i) h + R_j,
// short of agent i's condition by -R_j whenever coasting alone would satisfy
// j's (R_j < 0: j spends the allowance i also spends). For h > 0 and little
// drift the pair's effective decay rate is alpha_i + alpha_j (undershooting
// h = 0 when it exceeds 1); for h < 0 with a recovering drift
// delta = h0 - h > 2 alpha |h| the pair's h keeps falling (the measured
// breaches are largest for small alpha). With responsibility rho_i, agent i
// enforces
//   g . a_i >= rho_i R_i
// (the required change scaled; the drift h0 stays whole), and for
// rho_i + rho_j = 1 the two rows add up to
//   h0 + g . (a_i - a_j) >= (1 - rho_i alpha_i - rho_j alpha_j) h,
// the full condition at the share-weighted mean decay rate (the exact
// condition of each agent when alpha_i = alpha_j; for rho = 1/2 the pair's
// rate (alpha_i + alpha_j)/2 is in [0, 1], so h >= 0 is kept to first
// order). In the row linearised about a_lin the drift is the first-order
// estimate h0 ~= h(f(x, a_lin)) - g . a_lin, so the share row is
//   g . a >= rho [(1 - alpha) h(x) - h(f(x, a_lin)) + g . a_lin] = rho b,
// b the bound of LinearisedCbfConstraint; rho = 1 is that row unchanged.
// Limits: rho < 1 is only sound against a neighbour that enforces the rest
// (1 - rho) of the same condition: against a truly coasting or unfiltered
// neighbour it enforces h' >= rho (1 - alpha) h + (1 - rho) h0 only, so pass
// rho = 1 for those rows (Filter's per-row overload). For a heterogeneous
// pair (different D_s) h_ij != h_ji and the shares add up only
// approximately. When the QP is infeasible the shared slack relaxes every
// row, whatever its share.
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
  // Share of each pairwise condition this agent enforces, in (0, 1] (see
  // the header comment): 1 = the thesis's constant-velocity filter (eq.
  // 2.2), 0.5 = reciprocal sharing between two filtered agents.
  double responsibility = 1.0;
};

class CbfQpFilter {
 public:
  // InvalidArgument naming the field for bad options.
  static absl::StatusOr<CbfQpFilter> Create(const CbfQpFilterOptions& options);

  // Filters a_nom for agent `self` (with its model and decay rate alpha in
  // [0, 1]) against `others`, every row with options().responsibility.
  // Inputs must be finite.
  Qp2Solution Filter(const AgentState2D& self, const SafetyModel& model, double alpha,
                     std::span<const AgentState2D> others, const Eigen::Vector2d& a_nom);

  // As above with the share of the row against others[k] given by
  // responsibility[k], each in (0, 1] (checked); one entry per neighbour.
  Qp2Solution Filter(const AgentState2D& self, const SafetyModel& model, double alpha,
                     std::span<const AgentState2D> others, const Eigen::Vector2d& a_nom,
                     std::span<const double> responsibility);

  const CbfQpFilterOptions& options() const { return options_; }

 private:
  explicit CbfQpFilter(const CbfQpFilterOptions& options);
  Qp2Solution Solve(const Eigen::Vector2d& a_nom);
  CbfQpFilterOptions options_;
  std::vector<HalfPlane> rows_;
};

}  // namespace cosafe::safety
