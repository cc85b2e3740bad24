#include "libs/safety/cbf_qp_filter.h"

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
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
  // NaN fails both comparisons.
  if (!(options.responsibility > 0.0 && options.responsibility <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("responsibility must be in (0, 1], got ", options.responsibility));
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
  const double share = options_.responsibility;
  for (const AgentState2D& other : others) {
    HalfPlane row = LinearisedCbfConstraint(self, other, model, alpha, options_.dt, a_nom);
    row.b *= share;  // exact no-op for the default share 1
    rows_.push_back(row);
  }
  return Solve(a_nom);
}

Qp2Solution CbfQpFilter::Filter(const AgentState2D& self, const SafetyModel& model, double alpha,
                                std::span<const AgentState2D> others,
                                const Eigen::Vector2d& a_nom,
                                std::span<const double> responsibility) {
  COSAFE_CHECK(others.size() <= 60, "CbfQpFilter: {} neighbours, at most 60", others.size());
  COSAFE_CHECK(responsibility.size() == others.size(),
               "CbfQpFilter: {} responsibilities for {} neighbours", responsibility.size(),
               others.size());
  rows_.clear();
  for (size_t k = 0; k < others.size(); ++k) {
    const double share = responsibility[k];
    COSAFE_CHECK(share > 0.0 && share <= 1.0, "CbfQpFilter: responsibility[{}] = {} not in (0, 1]",
                 k, share);
    HalfPlane row = LinearisedCbfConstraint(self, others[k], model, alpha, options_.dt, a_nom);
    row.b *= share;
    rows_.push_back(row);
  }
  return Solve(a_nom);
}

Qp2Solution CbfQpFilter::Solve(const Eigen::Vector2d& a_nom) {
  Qp2Problem problem;
  problem.a_nom = a_nom;
  problem.constraints = rows_;
  problem.lo = Eigen::Vector2d::Constant(-options_.a_box);
  problem.hi = Eigen::Vector2d::Constant(options_.a_box);
  problem.slack_weight = options_.slack_weight;
  return SolveQp2(problem);
}

}  // namespace cosafe::safety
