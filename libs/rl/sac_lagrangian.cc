#include "libs/rl/sac_lagrangian.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"

namespace cosafe::rl {

absl::Status ValidateSacLagrangianOptions(const SacLagrangianOptions& o) {
  COSAFE_RETURN_IF_ERROR(ValidateSacOptions(o.sac));
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("cost_limit", o.cost_limit));
  if (o.episode_length < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("episode_length must be >= 1, got ", o.episode_length));
  }
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("cost_gamma", o.cost_gamma, 0.0, 1.0));
  if (o.cost_gamma >= 1.0) return absl::InvalidArgumentError("cost_gamma must be < 1, got 1");
  if (o.n_cost_critics < 1 || o.n_cost_critics > 16) {
    return absl::InvalidArgumentError(
        absl::StrCat("n_cost_critics must be in [1, 16], got ", o.n_cost_critics));
  }
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("lambda_lr", o.lambda_lr));
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("initial_lambda", o.initial_lambda));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("lambda_max", o.lambda_max));
  return absl::OkStatus();
}

double DiscountedCostBudget(const SacLagrangianOptions& o) {
  const double t = static_cast<double>(o.episode_length);
  return o.cost_limit * (1.0 - std::pow(o.cost_gamma, t)) / ((1.0 - o.cost_gamma) * t);
}

absl::StatusOr<std::unique_ptr<SacLagrangian>> SacLagrangian::Create(
    const sim::Space& obs_space, const sim::Space& action_space,
    const SacLagrangianOptions& options) {
  COSAFE_RETURN_IF_ERROR(ValidateSacLagrangianOptions(options));
  COSAFE_RETURN_IF_ERROR(ValidateContinuousSpaces("sac_lagrangian", obs_space, action_space));
  return std::unique_ptr<SacLagrangian>(new SacLagrangian(obs_space, action_space, options));
}

SacLagrangian::SacLagrangian(const sim::Space& obs_space, const sim::Space& action_space,
                             const SacLagrangianOptions& options)
    : Sac(obs_space, action_space, options.sac,
          CostConfig{true, options.n_cost_critics, options.cost_gamma,
                     DiscountedCostBudget(options), options.lambda_lr, options.initial_lambda,
                     options.lambda_max}),
      options_(options) {}

}  // namespace cosafe::rl
