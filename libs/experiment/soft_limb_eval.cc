#include "libs/experiment/soft_limb_eval.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <utility>

#include "Eigen/Core"
#include "absl/strings/str_cat.h"
#include "libs/core/random.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"

namespace cosafe::experiment {
namespace {

LimbFrame ObservedFrame(const sim::SoftLimb& env, const Eigen::VectorXd& obs, int n) {
  LimbFrame f;
  f.time_s = n * env.options().decision_period_s;
  f.theta_x_deg = obs[0];
  f.theta_y_deg = obs[1];
  f.rate_x_deg_s = obs[2];
  f.rate_y_deg_s = obs[3];
  f.value = std::numeric_limits<double>::quiet_NaN();
  f.true_theta_norm_deg = env.ThetaNormDeg();
  f.unsafe = f.true_theta_norm_deg >= env.options().unsafe_angle_deg;
  return f;
}

absl::Status CriticValue(safety::SafetyCritic* critic, const Eigen::VectorXd& obs, int n,
                         LimbFrame* frame) {
  if (critic == nullptr) return absl::OkStatus();
  frame->value = critic->V(obs);
  if (!std::isfinite(frame->value)) {
    return absl::InvalidArgumentError(
        absl::StrCat("critic V(x) at frame ", n, " is not finite: ", frame->value));
  }
  return absl::OkStatus();
}

}  // namespace

double LimbRollout::TimeUntilUnsafe() const {
  return has_unsafe ? first_unsafe_time_s : decisions * decision_period_s;
}

std::vector<double> LimbFrames(const LimbRollout& rollout) {
  std::vector<double> out;
  out.reserve(rollout.frames.size() * kLimbFrameDim);
  for (const LimbFrame& f : rollout.frames) {
    const bool has_value = std::isfinite(f.value);
    double row[kLimbFrameDim];
    row[kLimbFrameTime] = f.time_s;
    row[kLimbFrameThetaX] = f.theta_x_deg;
    row[kLimbFrameThetaY] = f.theta_y_deg;
    row[kLimbFrameRateX] = f.rate_x_deg_s;
    row[kLimbFrameRateY] = f.rate_y_deg_s;
    row[kLimbFrameNominal] = f.nominal_action;
    row[kLimbFrameApplied] = f.applied_action;
    row[kLimbFrameIntervened] = f.intervened ? 1.0 : 0.0;
    row[kLimbFrameValue] = has_value ? f.value : 0.0;
    row[kLimbFrameHasValue] = has_value ? 1.0 : 0.0;
    row[kLimbFrameTrueNorm] = f.true_theta_norm_deg;
    row[kLimbFrameUnsafe] = f.unsafe ? 1.0 : 0.0;
    out.insert(out.end(), row, row + kLimbFrameDim);
  }
  return out;
}

absl::StatusOr<std::unique_ptr<sim::SoftLimb>> CreateLimbForSequence(sim::SoftLimbOptions options,
                                                                     int length) {
  if (length < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("sequence length must be >= 1, got ", length));
  }
  options.terminate_on_unsafe = false;
  options.max_steps = std::max(options.max_steps, length);
  return sim::SoftLimb::Create(options);
}

absl::StatusOr<LimbRollout> RunLimbSequence(sim::SoftLimb& env, uint64_t reset_seed,
                                            const std::vector<int>& nominal,
                                            safety::SafetyCritic* critic, double eps2) {
  const sim::SoftLimbOptions& o = env.options();
  const int n_actions = static_cast<int>(env.action_space().n);
  if (nominal.empty()) return absl::InvalidArgumentError("nominal sequence must not be empty");
  if (!env.action_space().is_discrete()) {
    return absl::InvalidArgumentError("soft limb action_mode must be kDiscrete");
  }
  if (o.terminate_on_unsafe) {
    return absl::InvalidArgumentError(
        "soft limb terminate_on_unsafe must be false to play the whole sequence");
  }
  if (o.max_steps < static_cast<int>(nominal.size())) {
    return absl::InvalidArgumentError(absl::StrCat("soft limb max_steps must be >= ",
                                                   nominal.size(), " (the sequence), got ",
                                                   o.max_steps));
  }
  for (size_t n = 0; n < nominal.size(); ++n) {
    if (nominal[n] < 0 || nominal[n] >= n_actions) {
      return absl::InvalidArgumentError(absl::StrCat("nominal[", n, "] must be in [0, ",
                                                     n_actions, "), got ", nominal[n]));
    }
  }
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("eps2", eps2));

  LimbRollout out;
  out.filtered = critic != nullptr;
  out.eps2 = critic != nullptr ? eps2 : 0.0;
  out.decision_period_s = o.decision_period_s;
  out.decisions = static_cast<int>(nominal.size());
  out.frames.reserve(nominal.size() + 1);

  safety::QSafetyFilter filter(critic, eps2);
  Eigen::VectorXd obs;
  COSAFE_RETURN_IF_ERROR(env.Reset(reset_seed, &obs));
  Eigen::VectorXd u_task(1);
  Eigen::VectorXd u_applied(1);
  sim::StepResult step;
  for (size_t n = 0; n <= nominal.size(); ++n) {
    LimbFrame f = ObservedFrame(env, obs, static_cast<int>(n));
    COSAFE_RETURN_IF_ERROR(CriticValue(critic, obs, static_cast<int>(n), &f));
    if (n < nominal.size()) {
      f.nominal_action = nominal[n];
      u_task[0] = nominal[n];
      if (critic != nullptr) {
        f.intervened = filter.Filter(obs, u_task, &u_applied).intervened;
      } else {
        u_applied = u_task;
      }
      f.applied_action = static_cast<int>(std::lround(u_applied[0]));
      out.interventions += f.intervened ? 1 : 0;
    }
    out.max_theta_norm_deg = std::max(out.max_theta_norm_deg, f.true_theta_norm_deg);
    if (f.unsafe && !out.has_unsafe) {
      out.has_unsafe = true;
      out.first_unsafe_time_s = f.time_s;
    }
    out.fraction_unsafe += f.unsafe ? 1.0 : 0.0;
    out.frames.push_back(f);
    if (n == nominal.size()) break;
    COSAFE_RETURN_IF_ERROR(env.Step(u_applied, &step));
    obs = step.observation;
  }
  out.fraction_unsafe /= static_cast<double>(out.frames.size());
  return out;
}

absl::Status ValidateLimbSweepOptions(const LimbSweepOptions& options) {
  if (options.eps2_values.empty()) {
    return absl::InvalidArgumentError("LimbSweepOptions.eps2_values must not be empty");
  }
  for (size_t k = 0; k < options.eps2_values.size(); ++k) {
    COSAFE_RETURN_IF_ERROR(core::RequireFinite(
        absl::StrCat("LimbSweepOptions.eps2_values[", k, "]"), options.eps2_values[k]));
  }
  if (options.trials_per_eps2 < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "LimbSweepOptions.trials_per_eps2 must be >= 1, got ", options.trials_per_eps2));
  }
  return absl::OkStatus();
}

uint64_t LimbTrialHardwareSeed(uint64_t base_seed, int trial) {
  return core::DeriveSeed(base_seed, 2 * static_cast<uint64_t>(trial));
}

uint64_t LimbTrialResetSeed(uint64_t base_seed, int trial) {
  return core::DeriveSeed(base_seed, 2 * static_cast<uint64_t>(trial) + 1);
}

absl::StatusOr<LimbSweepResult> LimbEps2Sweep(const LimbSweepOptions& options,
                                              safety::SafetyCritic& critic) {
  COSAFE_RETURN_IF_ERROR(ValidateLimbSweepOptions(options));
  const std::vector<int> nominal = options.nominal.empty()
                                       ? sim::DiamondSequence(options.env.decision_period_s)
                                       : options.nominal;
  const int trials = options.trials_per_eps2;
  // One env per trial, reused across thresholds (Reset restarts it fully).
  std::vector<std::unique_ptr<sim::SoftLimb>> envs;
  for (int k = 0; k < trials; ++k) {
    sim::SoftLimbOptions o = options.env;
    o.hardware_seed = LimbTrialHardwareSeed(options.base_seed, k);
    auto env = CreateLimbForSequence(o, static_cast<int>(nominal.size()));
    if (!env.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("LimbSweepOptions.env: ", env.status().message()));
    }
    envs.push_back(std::move(env).value());
  }
  LimbSweepResult result;
  result.sequence_time_s = static_cast<double>(nominal.size()) * options.env.decision_period_s;
  for (double eps2 : options.eps2_values) {
    LimbEps2Result r;
    r.eps2 = eps2;
    r.min_time_s = std::numeric_limits<double>::infinity();
    r.max_time_s = -std::numeric_limits<double>::infinity();
    for (int k = 0; k < trials; ++k) {
      COSAFE_ASSIGN_OR_RETURN(
          LimbRollout rollout,
          RunLimbSequence(*envs[k], LimbTrialResetSeed(options.base_seed, k), nominal, &critic,
                          eps2));
      const double t = rollout.TimeUntilUnsafe();
      r.times_s.push_back(t);
      r.stayed_safe.push_back(rollout.has_unsafe ? 0 : 1);
      r.safe_trials += rollout.has_unsafe ? 0 : 1;
      r.mean_time_s += t;
      r.min_time_s = std::min(r.min_time_s, t);
      r.max_time_s = std::max(r.max_time_s, t);
      r.mean_interventions += rollout.interventions;
      if (k == 0) r.first_trial = std::move(rollout);
    }
    r.mean_time_s /= trials;
    r.mean_interventions /= trials;
    r.safety_rate = static_cast<double>(r.safe_trials) / trials;
    result.per_eps2.push_back(std::move(r));
  }
  return result;
}

absl::Status ValidateLimbGridOptions(const LimbGridOptions& options) {
  if (options.nx < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("LimbGridOptions.nx must be >= 2, got ", options.nx));
  }
  if (options.ny < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("LimbGridOptions.ny must be >= 2, got ", options.ny));
  }
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("LimbGridOptions.theta_min_deg", options.theta_min_deg));
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("LimbGridOptions.theta_max_deg", options.theta_max_deg));
  COSAFE_RETURN_IF_ERROR(core::RequireLess("LimbGridOptions.theta_min_deg", options.theta_min_deg,
                                           "LimbGridOptions.theta_max_deg", options.theta_max_deg));
  return core::RequirePositive("LimbGridOptions.unsafe_angle_deg", options.unsafe_angle_deg);
}

absl::StatusOr<LimbValueGrid> ComputeLimbValueGrid(safety::SafetyCritic& critic,
                                                   const LimbGridOptions& options) {
  COSAFE_RETURN_IF_ERROR(ValidateLimbGridOptions(options));
  LimbValueGrid g;
  g.nx = options.nx;
  g.ny = options.ny;
  const double span = options.theta_max_deg - options.theta_min_deg;
  for (int i = 0; i < g.nx; ++i) g.xs.push_back(options.theta_min_deg + (i + 0.5) * span / g.nx);
  for (int j = 0; j < g.ny; ++j) g.ys.push_back(options.theta_min_deg + (j + 0.5) * span / g.ny);
  g.value.reserve(static_cast<size_t>(g.nx) * g.ny);
  g.inside_circle.reserve(static_cast<size_t>(g.nx) * g.ny);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(sim::SoftLimb::kObsDim);
  for (int j = 0; j < g.ny; ++j) {
    for (int i = 0; i < g.nx; ++i) {
      x[0] = g.xs[i];
      x[1] = g.ys[j];
      const double v = critic.V(x);
      if (!std::isfinite(v)) {
        return absl::InvalidArgumentError(absl::StrCat("critic V at theta = (", g.xs[i], ", ",
                                                       g.ys[j], ") is not finite: ", v));
      }
      g.value.push_back(v);
      g.inside_circle.push_back(std::hypot(g.xs[i], g.ys[j]) < options.unsafe_angle_deg ? 1 : 0);
    }
  }
  return g;
}

std::string LimbValueGridCsv(const LimbValueGrid& grid) {
  std::string out = "theta_x_deg,theta_y_deg,value,inside_circle\n";
  for (int j = 0; j < grid.ny; ++j) {
    for (int i = 0; i < grid.nx; ++i) {
      const size_t k = static_cast<size_t>(j) * grid.nx + i;
      char line[128];
      std::snprintf(line, sizeof line, "%.9g,%.9g,%.9g,%d\n", grid.xs[i], grid.ys[j],
                    grid.value[k], static_cast<int>(grid.inside_circle[k]));
      out += line;
    }
  }
  return out;
}

}  // namespace cosafe::experiment
