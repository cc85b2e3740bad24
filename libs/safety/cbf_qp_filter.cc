#include "libs/safety/cbf_qp_filter.h"

#include "absl/status/status.h"
#include "libs/core/check.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"

namespace cosafe::safety {

absl::StatusOr<CbfQpFilter> CbfQpFilter::Create(const CbfQpFilterOptions& options) {
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("dt", options.dt));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("a_box", options.a_box));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("slack_weight", options.slack_weight));
  if (options.max_neighbours < 1 || options.max_neighbours > 60) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_neighbours must be in [1, 60], got ", options.max_neighbours));
  }
  return CbfQpFilter(options);
}

CbfQpFilter::CbfQpFilter(const CbfQpFilterOptions& options) : options_(options) {
  rows_.reserve(static_cast<size_t>(options.max_neighbours));
}

Qp2Solution CbfQpFilter::Filter(const AgentState2D& self, const SafetyModel& model, double alpha,
                                std::span<const AgentState2D> others,
                                const Eigen::Vector2d& a_nom) {
  COSAFE_CHECK(others.size() <= 60, "CbfQpFilter: {} neighbours, at most 60", others.size());
  rows_.clear();
  for (const AgentState2D& other : others) {
    rows_.push_back(LinearisedCbfConstraint(self, other, model, alpha, options_.dt, a_nom));
  }
  Qp2Problem problem;
  problem.a_nom = a_nom;
  problem.constraints = rows_;
  problem.lo = Eigen::Vector2d::Constant(-options_.a_box);
  problem.hi = Eigen::Vector2d::Constant(options_.a_box);
  problem.slack_weight = options_.slack_weight;
  return SolveQp2(problem);
}

}  // namespace cosafe::safety
