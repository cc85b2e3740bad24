#include "libs/safety/q_filter.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"

namespace cosafe::safety {
namespace {

absl::Status RequireFiniteVector(absl::string_view what, const Eigen::VectorXd& v,
                                 Eigen::Index size) {
  if (v.size() != size) {
    return absl::InvalidArgumentError(
        absl::StrCat("alg1: ", what, " has ", v.size(), " elements, want ", size));
  }
  if (!v.allFinite()) {
    return absl::InvalidArgumentError(absl::StrCat("alg1: ", what, " is not finite"));
  }
  return absl::OkStatus();
}

}  // namespace

FilterDecision Decide(double q_task, double eps2) {
  // Written so that NaN falls to the safe side.
  return q_task > eps2 ? FilterDecision::kPassTask : FilterDecision::kUseSafe;
}

FilterResult QSafetyFilter::Filter(const Eigen::VectorXd& x, const Eigen::VectorXd& u_task,
                                   Eigen::VectorXd* u_out) {
  FilterResult r;
  ++decisions_;
  if (!u_task.allFinite()) {
    r.task_action_nonfinite = true;
    r.intervened = true;
    r.q_task = std::numeric_limits<double>::quiet_NaN();
    ++nonfinite_;
    ++interventions_;
    critic_->SafeAction(x, u_out);
    return r;
  }
  r.q_task = critic_->Q(x, u_task);
  if (Decide(r.q_task, eps2_) == FilterDecision::kPassTask) {
    *u_out = u_task;
    return r;
  }
  r.intervened = true;
  ++interventions_;
  critic_->SafeAction(x, u_out);
  return r;
}

absl::Status ValidateAlg1Options(const Alg1Options& o) {
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("step_size", o.step_size));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("tolerance", o.tolerance));
  if (o.max_iterations < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_iterations must be >= 1, got ", o.max_iterations));
  }
  if (o.restarts < 1) {
    return absl::InvalidArgumentError(absl::StrCat("restarts must be >= 1, got ", o.restarts));
  }
  if (o.t_max < 1) {
    return absl::InvalidArgumentError(absl::StrCat("t_max must be >= 1, got ", o.t_max));
  }
  if (o.max_start_draws < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_start_draws must be >= 1, got ", o.max_start_draws));
  }
  if (o.state_low.size() != o.state_high.size()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "state_low and state_high must have the same size, got ", o.state_low.size(), " and ",
        o.state_high.size()));
  }
  if (o.state_low.size() > 0) {
    if (!o.state_low.allFinite() || !o.state_high.allFinite()) {
      return absl::InvalidArgumentError("state_low / state_high must be finite");
    }
    if (!(o.state_low.array() <= o.state_high.array()).all()) {
      return absl::InvalidArgumentError("state_low must be <= state_high elementwise");
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<Eps2Result> SearchEps2(SafetyCritic& critic, const RolloutFn& rollout,
                                      const SampleStartFn& sample_start,
                                      const Alg1Options& options) {
  COSAFE_RETURN_IF_ERROR(ValidateAlg1Options(options));
  if (!rollout || !sample_start) {
    return absl::InvalidArgumentError("alg1: rollout and sample_start must be set");
  }
  const bool project = options.state_low.size() > 0;
  core::RandomStream rng(options.seed);
  Eps2Result result;
  result.trials.reserve(static_cast<size_t>(options.restarts));
  Eigen::VectorXd grad;
  for (int trial_index = 0; trial_index < options.restarts; ++trial_index) {
    Alg1Trial trial;
    // Line 1: a random start with V > 0 (rejection sampling).
    Eigen::VectorXd x;
    double v = 0.0;
    bool found = false;
    for (int draw = 1; draw <= options.max_start_draws; ++draw) {
      x = sample_start(rng);
      if (project) {
        COSAFE_RETURN_IF_ERROR(RequireFiniteVector("start", x, options.state_low.size()));
      } else if (!x.allFinite() || x.size() == 0) {
        return absl::InvalidArgumentError("alg1: sample_start returned an empty or non-finite state");
      }
      v = critic.V(x);
      if (v > 0.0) {
        trial.start_draws = draw;
        found = true;
        break;
      }
    }
    if (!found) {
      return absl::FailedPreconditionError(absl::StrCat(
          "alg1: no start state with V_safe > 0 in ", options.max_start_draws,
          " draws (trial ", trial_index, "): the critic has no learned safe set"));
    }
    trial.start = x;
    trial.start_value = v;
    // Lines 2-3.
    double alpha = options.step_size;
    double v_prev = -std::numeric_limits<double>::infinity();
    int l_prev = std::numeric_limits<int>::min();  // -inf: never equal to T_max
    int iterations = 0;
    bool converged = false;
    bool survived = false, failed = false;
    // Line 4.
    while (true) {
      if (!(std::abs(v - v_prev) > options.tolerance)) {
        converged = true;
        break;
      }
      if (iterations >= options.max_iterations) break;
      ++iterations;
      v_prev = v;  // line 5
      // Lines 6-7.
      absl::StatusOr<int> length = rollout(x);
      if (!length.ok()) {
        return core::Annotate(length.status(),
                              absl::StrCat("alg1 trial ", trial_index, " iteration ", iterations));
      }
      const int l = std::min(*length, options.t_max);
      trial.last_length = l;
      (l == options.t_max ? survived : failed) = true;
      critic.GradV(x, &grad);
      COSAFE_RETURN_IF_ERROR(RequireFiniteVector("grad V", grad, x.size()));
      if (options.normalize_gradient) {
        // Scalar loop (see the projection below for why not grad.norm()).
        double sq = 0.0;
        for (Eigen::Index i = 0; i < grad.size(); ++i) sq += grad[i] * grad[i];
        if (sq > 0.0) grad /= std::sqrt(sq);
      }
      if (l == options.t_max) {
        // Lines 8-12: survived, descend.
        if (l_prev != options.t_max) alpha *= 0.5;
        x -= alpha * grad;
      } else {
        // Lines 13-17: failed, ascend.
        if (l_prev == options.t_max) alpha *= 0.5;
        x += alpha * grad;
      }
      if (project) {
        // A scalar loop: Eigen's vectorised cwiseMax/Min trips GCC 12's
        // -Wmaybe-uninitialized inside the AVX-512 intrinsics.
        for (Eigen::Index i = 0; i < x.size(); ++i) {
          x[i] = std::clamp(x[i], options.state_low[i], options.state_high[i]);
        }
      }
      l_prev = l;  // line 19
      v = critic.V(x);
      if (!std::isfinite(v)) {
        return absl::InvalidArgumentError(
            absl::StrCat("alg1 trial ", trial_index, ": V_safe is not finite at the current x"));
      }
    }
    // Line 21.
    trial.final_state = x;
    trial.eps2 = v;
    trial.iterations = iterations;
    trial.converged = converged;
    trial.final_step_size = alpha;
    trial.bracketed = survived && failed;
    if (converged) ++result.converged_trials;
    if (trial.bracketed) ++result.bracketed_trials;
    result.trials.push_back(std::move(trial));
  }
  result.bracketed_only = options.max_over_bracketed_only && result.bracketed_trials > 0;
  for (size_t t = 0; t < result.trials.size(); ++t) {
    const Alg1Trial& trial = result.trials[t];
    if (t == 0 || trial.eps2 > result.eps2_all) result.eps2_all = trial.eps2;
    if (result.bracketed_only && !trial.bracketed) continue;
    if (result.best_trial < 0 || trial.eps2 > result.eps2) {
      result.eps2 = trial.eps2;
      result.best_trial = static_cast<int>(t);
    }
  }
  return result;
}

SampleStartFn UniformBoxSampler(Eigen::VectorXd low, Eigen::VectorXd high) {
  return [low = std::move(low), high = std::move(high)](core::RandomStream& rng) {
    Eigen::VectorXd x(low.size());
    for (Eigen::Index i = 0; i < low.size(); ++i) x[i] = rng.Uniform(low[i], high[i]);
    return x;
  };
}

}  // namespace cosafe::safety
