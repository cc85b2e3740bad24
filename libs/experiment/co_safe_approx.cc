#include "libs/experiment/co_safe_approx.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/random.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"

namespace cosafe::experiment {
namespace {

// Running sums of one pairing.
class StatsAccumulator {
 public:
  StatsAccumulator(const std::vector<double>& epsilons, double active_tolerance, int conditions)
      : active_tolerance_(active_tolerance),
        condition_sum_abs_(static_cast<size_t>(conditions), 0.0),
        condition_samples_(static_cast<size_t>(conditions), 0) {
    stats_.rates.resize(epsilons.size());
    for (size_t i = 0; i < epsilons.size(); ++i) stats_.rates[i].epsilon = epsilons[i];
  }

  // A sample of condition `c` (the neighbour's slot) of the current rollout.
  void Add(size_t c, double truth, double approx) {
    const double e = approx - truth;
    const bool active = truth < active_tolerance_;
    ++stats_.samples;
    sum_abs_ += std::abs(e);
    sum_signed_ += e;
    condition_sum_abs_[c] += std::abs(e);
    ++condition_samples_[c];
    stats_.max_abs_error = std::max(stats_.max_abs_error, std::abs(e));
    if (active) {
      ++stats_.active_samples;
      sum_abs_active_ += std::abs(e);
    }
    for (EpsilonDecisionRates& r : stats_.rates) {
      const bool penalised = approx < r.epsilon;
      if (penalised && !active) ++r.false_positives;
      if (!penalised && active) ++r.false_negatives;
    }
  }

  // Closes the rollout's (rollout, neighbour) conditions.
  void EndRollout() {
    for (size_t c = 0; c < condition_sum_abs_.size(); ++c) {
      if (condition_samples_[c] > 0) {
        stats_.max_mean_abs_error =
            std::max(stats_.max_mean_abs_error,
                     condition_sum_abs_[c] / static_cast<double>(condition_samples_[c]));
      }
      condition_sum_abs_[c] = 0.0;
      condition_samples_[c] = 0;
    }
  }

  Eq24ErrorStats Finish() {
    const auto n = static_cast<double>(stats_.samples);
    const auto active = static_cast<double>(stats_.active_samples);
    const double inactive = n - active;
    if (stats_.samples > 0) {
      stats_.mean_abs_error = sum_abs_ / n;
      stats_.mean_signed_error = sum_signed_ / n;
    }
    if (stats_.active_samples > 0) stats_.mean_abs_error_active = sum_abs_active_ / active;
    for (EpsilonDecisionRates& r : stats_.rates) {
      const auto fp = static_cast<double>(r.false_positives);
      const auto fn = static_cast<double>(r.false_negatives);
      r.false_positive_rate = inactive > 0.0 ? fp / inactive : 0.0;
      r.false_negative_rate = active > 0.0 ? fn / active : 0.0;
      r.mismatch_rate = n > 0.0 ? (fp + fn) / n : 0.0;
    }
    return std::move(stats_);
  }

 private:
  double active_tolerance_;
  Eq24ErrorStats stats_;
  double sum_abs_ = 0.0;
  double sum_signed_ = 0.0;
  double sum_abs_active_ = 0.0;
  std::vector<double> condition_sum_abs_;
  std::vector<int64_t> condition_samples_;
};

}  // namespace

absl::Status ValidateApproxErrorOptions(const ApproxErrorOptions& options) {
  if (options.world.num_agents < 2) {
    return absl::InvalidArgumentError(absl::StrCat(
        "world.num_agents must be >= 2 (a neighbour is needed), got ", options.world.num_agents));
  }
  if (options.rollouts < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("rollouts must be >= 1, got ", options.rollouts));
  }
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("ego_noise", options.ego_noise));
  if (options.ego_noise_hold < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("ego_noise_hold must be >= 1, got ", options.ego_noise_hold));
  }
  if (options.epsilons.empty()) {
    return absl::InvalidArgumentError("epsilons must have at least one entry");
  }
  COSAFE_RETURN_IF_ERROR(core::RequireAllFinite("epsilons", options.epsilons));
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("active_tolerance", options.active_tolerance));
  if (options.figure_rollout < -1 || options.figure_rollout >= options.rollouts) {
    return absl::InvalidArgumentError(absl::StrCat("figure_rollout must be -1 or in [0, ",
                                                   options.rollouts, "), got ",
                                                   options.figure_rollout));
  }
  return absl::OkStatus();
}

const Eq24ErrorStats& StatsFor(const ApproxErrorResult& result, Eq24Pairing pairing) {
  return pairing == Eq24Pairing::kThesis ? result.thesis : result.same_transition;
}

absl::StatusOr<ApproxErrorResult> MeasureEq24Error(const ApproxErrorOptions& options,
                                                   const sim::EgoPolicy& ego) {
  COSAFE_RETURN_IF_ERROR(ValidateApproxErrorOptions(options));
  absl::StatusOr<std::unique_ptr<sim::MultiAgentWorld>> created =
      sim::MultiAgentWorld::Create(options.world);
  if (!created.ok()) return core::Annotate(created.status(), "world");
  sim::MultiAgentWorld& world = **created;
  const int neighbours = options.world.num_agents - 1;
  const double a_max = options.world.a_max;

  StatsAccumulator thesis(options.epsilons, options.active_tolerance, neighbours);
  StatsAccumulator same(options.epsilons, options.active_tolerance, neighbours);
  ApproxErrorResult result;
  int64_t best_active = -1;
  int64_t total_active = 0;
  AlphaEstimateStats alpha_stats;
  double alpha_abs = 0.0;
  double alpha_signed = 0.0;
  double alpha_abs_active = 0.0;
  std::vector<Eq24Series> series(static_cast<size_t>(neighbours));
  std::vector<double> previous_realised(static_cast<size_t>(neighbours));
  Eigen::VectorXd observation;
  Eigen::VectorXd action(2);
  Eigen::Vector2d noise = Eigen::Vector2d::Zero();
  sim::StepResult step;

  for (int r = 0; r < options.rollouts; ++r) {
    const auto stream = static_cast<uint64_t>(2 * r);
    COSAFE_RETURN_IF_ERROR(
        core::Annotate(world.Reset(core::DeriveSeed(options.seed, stream), &observation),
                       absl::StrCat("rollout ", r, " reset")));
    core::RandomStream rng(core::DeriveSeed(options.seed, stream + 1));
    for (int j = 1; j <= neighbours; ++j) {
      Eq24Series& s = series[static_cast<size_t>(j - 1)];
      s = Eq24Series{};
      s.rollout = r;
      s.neighbour = j;
      s.alpha = world.scenario().agents[static_cast<size_t>(j)].alpha;
    }
    int64_t active = 0;
    for (int k = 0; !world.episode_over(); ++k) {
      if (ego) {
        const Eigen::VectorXd a = ego(observation);
        if (a.size() != 2 || !a.allFinite()) {
          return absl::InvalidArgumentError(absl::StrCat(
              "ego policy must return a finite 2-vector, got size ", a.size(), " at rollout ", r,
              " step ", k));
        }
        action = a;
      } else {
        const Eigen::Vector2d pd = world.PdNominal(0);
        action[0] = pd[0];
        action[1] = pd[1];
      }
      if (options.ego_noise > 0.0) {
        if (k % options.ego_noise_hold == 0) {
          noise = {rng.Uniform(-options.ego_noise, options.ego_noise),
                   rng.Uniform(-options.ego_noise, options.ego_noise)};
        }
        for (int i = 0; i < 2; ++i) action[i] = std::clamp(action[i] + noise[i], -a_max, a_max);
      }
      for (int i = 0; i < 2; ++i) action[i] = std::clamp(action[i], -a_max, a_max);
      // h_j(x_k), before the step overwrites the diagnostics.
      for (int j = 1; j <= neighbours; ++j) {
        series[static_cast<size_t>(j - 1)].h.push_back(
            world.last_step().h_neighbour[static_cast<size_t>(j - 1)]);
      }
      COSAFE_RETURN_IF_ERROR(core::Annotate(world.Step(action, &step),
                                            absl::StrCat("rollout ", r, " step ", k)));
      ++result.steps;
      observation = step.observation;
      const sim::MultiAgentStepDiagnostics& d = world.last_step();
      for (int j = 1; j <= neighbours; ++j) {
        const auto idx = static_cast<size_t>(j - 1);
        const double truth = d.cbf_condition_true[idx];
        const double realised = d.cbf_condition_approx[idx];
        Eq24Series& s = series[idx];
        if (k >= 1) {
          thesis.Add(idx, truth, previous_realised[idx]);
          same.Add(idx, truth, realised);
          if (truth < options.active_tolerance) ++active;
          s.step.push_back(k);
          s.truth.push_back(truth);
          s.approx.push_back(previous_realised[idx]);
          s.approx_same.push_back(realised);
          const double alpha_error = world.observed_alpha()[idx] - s.alpha;
          s.observed_alpha.push_back(world.observed_alpha()[idx]);
          ++alpha_stats.samples;
          alpha_abs += std::abs(alpha_error);
          alpha_signed += alpha_error;
          if (truth < options.active_tolerance) alpha_abs_active += std::abs(alpha_error);
        } else {
          s.h.clear();  // h is kept for the steps k >= 1 only
        }
        previous_realised[idx] = realised;
      }
    }
    total_active += active;
    thesis.EndRollout();
    same.EndRollout();
    const bool wanted = options.figure_rollout == -1 ? active > best_active
                                                     : r == options.figure_rollout;
    if (wanted) {
      best_active = active;
      result.figure_rollout = r;
      result.series = series;
    }
  }
  if (alpha_stats.samples > 0) {
    alpha_stats.mean_abs_error = alpha_abs / static_cast<double>(alpha_stats.samples);
    alpha_stats.mean_error = alpha_signed / static_cast<double>(alpha_stats.samples);
  }
  if (total_active > 0) {
    alpha_stats.mean_abs_error_active = alpha_abs_active / static_cast<double>(total_active);
  }
  result.alpha_estimate = alpha_stats;
  result.thesis = thesis.Finish();
  result.same_transition = same.Finish();
  return result;
}

}  // namespace cosafe::experiment
