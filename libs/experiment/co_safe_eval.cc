#include "libs/experiment/co_safe_eval.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <memory>
#include <span>
#include <tuple>
#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/metrics/dtw.h"
#include "libs/metrics/statistics.h"

namespace cosafe::experiment {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

sim::MultiAgentWorldOptions EvaluationWorld(const CoSafeEvalOptions& o) {
  sim::MultiAgentWorldOptions w = o.world;
  w.filter_ego = true;
  w.episode_end = sim::EpisodeEnd::kAllAgentsReached;
  return w;
}

absl::StatusOr<CoSafeTrial> RunTrial(sim::MultiAgentWorld& world, const CoSafeEvalOptions& options,
                                     const sim::Scenario& scenario, const sim::EgoPolicy& ego,
                                     metrics::DtwScratch* scratch) {
  Eigen::VectorXd observation;
  COSAFE_RETURN_IF_ERROR(world.ResetToScenario(scenario, &observation));
  sim::StepResult step;
  Eigen::VectorXd action(2);
  while (!world.episode_over()) {
    if (ego) {
      action = ego(observation);
      if (action.size() != 2 || !action.allFinite()) {
        return absl::InvalidArgumentError(
            absl::StrCat("step ", world.step_count(), ": ego policy must return 2 finite values, got ",
                         action.size(), action.size() == 2 ? " with a non-finite one" : ""));
      }
    } else {
      const Eigen::Vector2d pd = world.PdNominal(0);
      action[0] = pd[0];
      action[1] = pd[1];
    }
    if (absl::Status st = world.Step(action, &step); !st.ok()) {
      return core::Annotate(st, absl::StrCat("step ", world.step_count()));
    }
    observation = step.observation;
  }

  const sim::MultiAgentWorldOptions& wo = world.options();
  const int n = world.num_agents();
  const double horizon = wo.max_steps * wo.dt;
  CoSafeTrial t;
  t.scenario = scenario;
  t.steps = world.step_count();
  for (int i = 0; i < n; ++i) {
    const auto path = world.trajectory(i);
    t.joint.emplace_back(path.begin(), path.end());
    const int goal = world.goal_step(i);
    t.goal_step.push_back(goal);
    t.reached.push_back(goal >= 0 ? 1 : 0);
    t.toc_s.push_back(goal >= 0 ? goal * wo.dt : horizon);
    double dtw = kNaN;
    int solo_goal = -1;
    if (options.solo_reference) {
      COSAFE_ASSIGN_OR_RETURN(
          sim::SoloTrajectory solo,
          sim::MultiAgentWorld::SimulateSolo(
              wo, scenario, i,
              i == 0 && options.ego_solo == EgoSoloReference::kPolicy ? ego : nullptr));
      const size_t used =
          options.dtw_until_goal && goal >= 0 ? static_cast<size_t>(goal) + 1 : path.size();
      COSAFE_ASSIGN_OR_RETURN(
          dtw, metrics::Dtw(path.first(used), std::span<const Eigen::Vector2d>(solo.positions),
                            metrics::DtwOptions{}, scratch));
      solo_goal = solo.goal_step;
      t.solo.push_back(std::move(solo.positions));
    }
    t.dtw.push_back(dtw);
    t.solo_goal_step.push_back(solo_goal);
    t.total_dtw += dtw;
    t.total_toc_s += t.toc_s.back();
  }
  const sim::MultiAgentSafetyStats& s = world.safety_stats();
  t.collision_events = s.collision_events;
  t.min_separation = s.min_separation;
  t.min_margin = s.min_margin;
  t.min_margin_both = s.min_margin_both;
  return t;
}

// Mean and sample std, NaN for values that are not all finite.
std::pair<double, double> MeanStdOrNaN(const std::vector<double>& v) {
  absl::StatusOr<metrics::MeanStd> m = metrics::MeanAndStd(v);
  if (!m.ok()) return {kNaN, kNaN};
  return {m->mean, m->std};
}

absl::StatusOr<CoSafeEvalResult> Evaluate(const CoSafeEvalOptions& options,
                                          const std::vector<sim::Scenario>& scenarios,
                                          const std::vector<uint64_t>& seeds,
                                          const sim::EgoPolicy& ego, const char* label) {
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::MultiAgentWorld> world,
                          sim::MultiAgentWorld::Create(EvaluationWorld(options)));
  metrics::DtwScratch scratch;
  CoSafeEvalResult r;
  const auto n = static_cast<size_t>(world->num_agents());
  r.mean_dtw.assign(n, 0.0);
  r.mean_toc_s.assign(n, 0.0);
  r.min_separation = r.min_margin = r.min_margin_both = sim::MultiAgentSafetyStats::kInf;
  std::vector<double> total_dtw, total_toc;
  int successes = 0;
  for (size_t k = 0; k < scenarios.size(); ++k) {
    absl::StatusOr<CoSafeTrial> trial = RunTrial(*world, options, scenarios[k], ego, &scratch);
    if (!trial.ok()) return core::Annotate(trial.status(), absl::StrCat(label, "[", k, "]"));
    trial->scenario_seed = seeds[k];
    for (size_t i = 0; i < n; ++i) {
      r.mean_dtw[i] += trial->dtw[i];
      r.mean_toc_s[i] += trial->toc_s[i];
    }
    total_dtw.push_back(trial->total_dtw);
    total_toc.push_back(trial->total_toc_s);
    r.collision_events += trial->collision_events;
    r.min_separation = std::min(r.min_separation, trial->min_separation);
    r.min_margin = std::min(r.min_margin, trial->min_margin);
    r.min_margin_both = std::min(r.min_margin_both, trial->min_margin_both);
    if (std::all_of(trial->reached.begin(), trial->reached.end(), [](uint8_t b) { return b; })) {
      ++successes;
    }
    r.trials.push_back(*std::move(trial));
  }
  const auto count = static_cast<double>(scenarios.size());
  for (size_t i = 0; i < n; ++i) {
    r.mean_dtw[i] /= count;
    r.mean_toc_s[i] /= count;
  }
  std::tie(r.mean_total_dtw, r.std_total_dtw) = MeanStdOrNaN(total_dtw);
  std::tie(r.mean_total_toc_s, r.std_total_toc_s) = MeanStdOrNaN(total_toc);
  r.success_rate = successes / count;
  return r;
}

double Reduction(double base, double other) {
  if (!std::isfinite(base) || base == 0.0) return kNaN;
  return 100.0 * (base - other) / base;
}

std::string Fixed(double value, int digits) {
  if (std::isnan(value)) return "—";
  if (std::isinf(value)) return value > 0 ? "∞" : "−∞";
  char buffer[64];
  std::snprintf(buffer, sizeof buffer, "%.*f", digits, value);
  return buffer;
}

std::string Percent(double value) { return std::isnan(value) ? "—" : Fixed(value, 1) + " %"; }

std::string MeanStd(double mean, double std, int digits) {
  if (std::isnan(mean)) return "—";
  return absl::StrCat(Fixed(mean, digits), " ± ", Fixed(std, digits));
}

double At(const std::vector<double>& v, size_t i) { return i < v.size() ? v[i] : kNaN; }

}  // namespace

absl::Status ValidateCoSafeEvalOptions(const CoSafeEvalOptions& o) {
  if (o.trials < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("CoSafeEvalOptions.trials must be >= 1, got ", o.trials));
  }
  absl::StatusOr<std::unique_ptr<sim::MultiAgentWorld>> world =
      sim::MultiAgentWorld::Create(EvaluationWorld(o));
  return core::Annotate(world.status(), "CoSafeEvalOptions.world");
}

absl::StatusOr<CoSafeEvalResult> EvaluateCoSafe(const CoSafeEvalOptions& options,
                                                const sim::EgoPolicy& ego) {
  COSAFE_RETURN_IF_ERROR(ValidateCoSafeEvalOptions(options));
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::MultiAgentWorld> world,
                          sim::MultiAgentWorld::Create(EvaluationWorld(options)));
  std::vector<sim::Scenario> scenarios;
  std::vector<uint64_t> seeds;
  for (int k = 0; k < options.trials; ++k) {
    seeds.push_back(options.seed + static_cast<uint64_t>(k));
    scenarios.push_back(world->SampleScenario(seeds.back()));
  }
  return Evaluate(options, scenarios, seeds, ego, "trial");
}

absl::StatusOr<CoSafeEvalResult> EvaluateCoSafeScenarios(
    const CoSafeEvalOptions& options, const std::vector<sim::Scenario>& scenarios,
    const sim::EgoPolicy& ego) {
  COSAFE_RETURN_IF_ERROR(ValidateCoSafeEvalOptions(options));
  if (scenarios.empty()) return absl::InvalidArgumentError("scenarios must not be empty");
  return Evaluate(options, scenarios, std::vector<uint64_t>(scenarios.size(), 0), ego, "scenarios");
}

CoSafeComparison CompareCoSafe(const CoSafeEvalResult& baseline, const CoSafeEvalResult& co_safe) {
  return {Reduction(baseline.mean_total_dtw, co_safe.mean_total_dtw),
          Reduction(baseline.mean_total_toc_s, co_safe.mean_total_toc_s)};
}

std::string CoSafeTableMarkdown(const std::string& title, const CoSafeEvalResult& baseline,
                                const CoSafeEvalResult& co_safe, double thesis_dtw_percent,
                                double thesis_toc_percent) {
  const size_t n = std::max(baseline.mean_dtw.size(), co_safe.mean_dtw.size());
  std::string out = absl::StrCat("### ", title, "\n\n");
  out +=
      "| agent | DTW baseline [m] | DTW co-safe [m] | DTW reduction | ToC baseline [s] | "
      "ToC co-safe [s] | ToC reduction |\n"
      "|---|---:|---:|---:|---:|---:|---:|\n";
  for (size_t i = 0; i < n; ++i) {
    const double bd = At(baseline.mean_dtw, i), cd = At(co_safe.mean_dtw, i);
    const double bt = At(baseline.mean_toc_s, i), ct = At(co_safe.mean_toc_s, i);
    absl::StrAppend(&out, "| ", i, i == 0 ? " (ego)" : "", " | ", Fixed(bd, 1), " | ", Fixed(cd, 1),
                    " | ", Percent(Reduction(bd, cd)), " | ", Fixed(bt, 2), " | ", Fixed(ct, 2),
                    " | ", Percent(Reduction(bt, ct)), " |\n");
  }
  const CoSafeComparison c = CompareCoSafe(baseline, co_safe);
  absl::StrAppend(&out, "| total | ", MeanStd(baseline.mean_total_dtw, baseline.std_total_dtw, 1),
                  " | ", MeanStd(co_safe.mean_total_dtw, co_safe.std_total_dtw, 1), " | ",
                  Percent(c.dtw_reduction_percent), " | ",
                  MeanStd(baseline.mean_total_toc_s, baseline.std_total_toc_s, 2), " | ",
                  MeanStd(co_safe.mean_total_toc_s, co_safe.std_total_toc_s, 2), " | ",
                  Percent(c.toc_reduction_percent), " |\n");
  if (!std::isnan(thesis_dtw_percent) || !std::isnan(thesis_toc_percent)) {
    absl::StrAppend(&out, "| thesis (total) | | | ", Percent(thesis_dtw_percent), " | | | ",
                    Percent(thesis_toc_percent), " |\n");
  }
  out += "\n| | baseline | co-safe |\n|---|---:|---:|\n";
  absl::StrAppend(&out, "| trials | ", baseline.trials.size(), " | ", co_safe.trials.size(),
                  " |\n");
  absl::StrAppend(&out, "| success rate (every agent reached its goal) | ",
                  Percent(100.0 * baseline.success_rate), " | ",
                  Percent(100.0 * co_safe.success_rate), " |\n");
  absl::StrAppend(&out, "| collision events (pair inside max(D_s_i, D_s_j)) | ",
                  baseline.collision_events, " | ", co_safe.collision_events, " |\n");
  absl::StrAppend(&out, "| min separation [m] | ", Fixed(baseline.min_separation, 3), " | ",
                  Fixed(co_safe.min_separation, 3), " |\n");
  absl::StrAppend(&out, "| min margin to max(D_s_i, D_s_j) [m] | ", Fixed(baseline.min_margin, 3),
                  " | ", Fixed(co_safe.min_margin, 3), " |\n");
  absl::StrAppend(&out, "| min margin to min(D_s_i, D_s_j) [m] | ",
                  Fixed(baseline.min_margin_both, 3), " | ", Fixed(co_safe.min_margin_both, 3),
                  " |\n");
  return out;
}

std::optional<CoSafeThesisReduction> ThesisReduction(int num_agents) {
  if (num_agents == 2) {
    return CoSafeThesisReduction{kThesisDtwReduction2Agents, kThesisTocReduction2Agents,
                                 "Fig. 2.8"};
  }
  if (num_agents == 4) {
    return CoSafeThesisReduction{kThesisDtwReduction4Agents, kThesisTocReduction4Agents,
                                 "Fig. 2.10"};
  }
  return std::nullopt;
}

}  // namespace cosafe::experiment
