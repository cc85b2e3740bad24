// SAC-Lagrangian (the "LR" baseline of thesis Table 3.1): SAC (sac.h) plus a
// cost critic and a learned Lagrange multiplier lambda >= 0 that enforces an
// expected-cost budget, in the style of Ha et al. 2020 / OpenAI
// safety-starter-agents' SAC-Lagrangian.
//
//   cost critics  n_cost_critics x Q_c(s, a) with targets (Polyak tau):
//                 y_c = c + cost_gamma (1 - done) max_i Q_c,targ_i(s', a'),
//                 a' ~ pi(s') (the sample of the reward target), no entropy
//                 term; loss 0.5 sum_i mean (Q_c,i - y_c)^2. With twin cost
//                 critics the max (pessimistic) is used everywhere.
//   budget        cost_limit is an expected cost PER EPISODE (undiscounted
//                 sum of info.cost over an episode of episode_length steps).
//                 It is turned into a per-step discounted budget on Q_c as
//                 safety-starter-agents does:
//                   d = cost_limit (1 - cost_gamma^T) / ((1 - cost_gamma) T),
//                 i.e. the discounted cost-to-go of spending the budget
//                 uniformly over the episode.
//   actor loss    mean(alpha log pi - min_i Q_i(s, a~) + lambda Q_c(s, a~)).
//   multiplier    lambda <- clip(lambda - Adam_lr(-(mean Q_c(s, a~) - d)),
//                 0, lambda_max): projected gradient ascent on
//                 lambda (E[Q_c] - d) (lambda before the step is used in the
//                 actor loss, like alpha).
// Costs come from StepInfo::cost via the replay buffer (store_cost).
// The checkpoint adds "cost_critic_i", "cost_critic_target_i" and "lambda".
#pragma once

#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/rl/sac.h"

namespace cosafe::rl {

struct SacLagrangianOptions {
  SacOptions sac;               // the SAC part; defaults SB3's SAC (see sac.h)
  double cost_limit = 1.0;      // expected cost per episode, >= 0; default 1
  int episode_length = 200;     // T used to convert cost_limit (above), >= 1; default 200 (Dubins)
  double cost_gamma = 0.99;     // discount of the cost critic, in [0, 1); default 0.99 (= gamma)
  int n_cost_critics = 1;       // cost critics (max over them), in [1, 16]; default 1
  double lambda_lr = 3e-3;      // Adam lr of lambda, > 0; default 3e-3 (no SB3 counterpart)
  double initial_lambda = 0.0;  // lambda at start, >= 0; default 0
  double lambda_max = 1000.0;   // upper clip of lambda, > 0; default 1000
};

// InvalidArgument naming the field.
absl::Status ValidateSacLagrangianOptions(const SacLagrangianOptions& options);

// The per-step discounted budget d on E[Q_c] for these options.
double DiscountedCostBudget(const SacLagrangianOptions& options);

class SacLagrangian : public Sac {
 public:
  static absl::StatusOr<std::unique_ptr<SacLagrangian>> Create(
      const sim::Space& obs_space, const sim::Space& action_space,
      const SacLagrangianOptions& options);

  std::string name() const override { return "sac_lagrangian"; }
  const SacLagrangianOptions& lagrangian_options() const { return options_; }
  double lambda() const { return Sac::lambda(); }
  double cost_budget_q() const { return DiscountedCostBudget(options_); }
  // mean max_i Q_c(s, a~) over the latest batch.
  double mean_cost_q() const { return last_mean_cost_q(); }
  using Sac::cost_critic;

 private:
  SacLagrangian(const sim::Space& obs_space, const sim::Space& action_space,
                const SacLagrangianOptions& options);
  SacLagrangianOptions options_;
};

}  // namespace cosafe::rl
