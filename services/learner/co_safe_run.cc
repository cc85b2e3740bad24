#include "services/learner/co_safe_run.h"

#include <chrono>
#include <cmath>
#include <limits>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/nn/checkpoint.h"
#include "libs/report/co_safe_figures.h"
#include "services/learner/point_buffer.h"

namespace cosafe::services {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

void AddEval(const std::string& v, const experiment::CoSafeEvalResult& e, int64_t step,
             PointBuffer* points) {
  const std::string p = absl::StrCat("cosafe/", v, "/");
  points->Add(p + "total_dtw_mean", step, e.mean_total_dtw);
  points->Add(p + "total_dtw_std", step, e.std_total_dtw);
  points->Add(p + "total_toc_s_mean", step, e.mean_total_toc_s);
  points->Add(p + "total_toc_s_std", step, e.std_total_toc_s);
  points->Add(p + "success_rate", step, e.success_rate);
  points->Add(p + "collision_events", step, static_cast<double>(e.collision_events));
  points->Add(p + "min_separation", step, e.min_separation);
  points->Add(p + "min_margin", step, e.min_margin);
  points->Add(p + "min_margin_both", step, e.min_margin_both);
  points->Add(p + "trials", step, static_cast<double>(e.trials.size()));
  for (size_t i = 0; i < e.mean_dtw.size(); ++i) {
    points->Add(absl::StrCat(p, "agent/", i, "/dtw"), step, e.mean_dtw[i]);
  }
  for (size_t i = 0; i < e.mean_toc_s.size(); ++i) {
    points->Add(absl::StrCat(p, "agent/", i, "/toc_s"), step, e.mean_toc_s[i]);
  }
}

store::Trajectory PathTrajectory(std::string name, int64_t episode,
                                 const std::vector<std::vector<Eigen::Vector2d>>& per_agent) {
  store::Trajectory t;
  t.name = std::move(name);
  t.episode = episode;
  t.frame_dim = 2 * static_cast<int64_t>(per_agent.size());
  size_t steps = 0;
  for (const auto& path : per_agent) steps = std::max(steps, path.size());
  t.frames.reserve(steps * per_agent.size() * 2);
  for (size_t k = 0; k < steps; ++k) {
    for (const auto& path : per_agent) {
      // Every joint path has the same length; a shorter one holds its end.
      const Eigen::Vector2d& p = path.empty() ? Eigen::Vector2d::Zero().eval()
                                              : path[std::min(k, path.size() - 1)];
      t.frames.push_back(p.x());
      t.frames.push_back(p.y());
    }
  }
  return t;
}

absl::Status StoreTrials(MetricsClient& metrics, const std::string& run_id, const std::string& v,
                         const experiment::CoSafeEvalResult& e, int max_trials, bool scenarios) {
  const size_t n = std::min(e.trials.size(), static_cast<size_t>(std::max(max_trials, 0)));
  for (size_t k = 0; k < n; ++k) {
    const experiment::CoSafeTrial& trial = e.trials[k];
    const int64_t episode = static_cast<int64_t>(k);
    if (scenarios) {
      store::Trajectory s;
      s.name = "co_safe/scenario";
      s.episode = episode;
      s.frame_dim = 7;
      for (const sim::AgentSpec& a : trial.scenario.agents) {
        s.frames.insert(s.frames.end(), {a.start.x(), a.start.y(), a.goal.x(), a.goal.y(), a.d_s,
                                         a.alpha, a.a_max});
      }
      COSAFE_RETURN_IF_ERROR(metrics.PutTrajectory(run_id, s));
    }
    COSAFE_RETURN_IF_ERROR(metrics.PutTrajectory(
        run_id, PathTrajectory(absl::StrCat("co_safe/", v, "/joint"), episode, trial.joint)));
    for (size_t i = 0; i < trial.solo.size(); ++i) {
      COSAFE_RETURN_IF_ERROR(metrics.PutTrajectory(
          run_id, PathTrajectory(absl::StrCat("co_safe/", v, "/solo/", i), episode,
                                 {trial.solo[i]})));
    }
  }
  return absl::OkStatus();
}

report::CoSafeTrajectoryFigure FigureOf(const std::string& title,
                                        const experiment::CoSafeRecipeOptions& options,
                                        const experiment::CoSafeTrial& trial) {
  report::CoSafeTrajectoryFigure f;
  f.title = title;
  f.field_size = options.world.field_size;
  f.dt = options.world.dt;
  f.joint = trial.joint;
  f.solo = trial.solo;
  for (const sim::AgentSpec& a : trial.scenario.agents) {
    f.goals.push_back(a.goal);
    f.d_s.push_back(a.d_s);
  }
  return f;
}

absl::Status PutSvg(MetricsClient& metrics, const std::string& run_id, const std::string& name,
                    const absl::StatusOr<std::string>& svg) {
  if (!svg.ok()) return core::Annotate(svg.status(), name);
  return metrics.PutArtifact(run_id, name, "image/svg+xml", *svg);
}

}  // namespace

namespace {

absl::Status StoreUnflushed(MetricsClient& metrics, const std::string& run_id,
                            const experiment::CoSafeRecipeOptions& options,
                            const experiment::CoSafeRecipeResult& result, int max_trials) {
  const int64_t step = result.train_steps;
  PointBuffer points;
  AddEval("co_safe", result.co_safe, step, &points);
  if (result.has_baseline) {
    AddEval("baseline", result.baseline, step, &points);
    points.Add("cosafe/dtw_reduction_percent", step, result.comparison.dtw_reduction_percent);
    points.Add("cosafe/toc_reduction_percent", step, result.comparison.toc_reduction_percent);
  }
  for (size_t k = 0; k < result.stages.size(); ++k) {
    const experiment::CoSafeStageSummary& s = result.stages[k];
    const std::string p = absl::StrCat("stage/", k, "/");
    points.Add(p + "steps", step, static_cast<double>(s.steps));
    points.Add(p + "seconds", step, s.seconds);
    points.Add(p + "final_mean_return", step, s.final_mean_return);
    points.Add(p + "final_success_rate", step, s.final_success_rate);
    points.Add(p + "final_unsafe_rate", step, s.final_unsafe_rate);
  }
  points.Add("time/train_seconds", step, result.train_seconds);
  points.Add("time/eval_seconds", step, result.eval_seconds);
  points.Add("env/num_agents", step, options.world.num_agents);
  COSAFE_RETURN_IF_ERROR(metrics.LogMetricsAsync(run_id, points.Take()));

  COSAFE_RETURN_IF_ERROR(
      StoreTrials(metrics, run_id, "co_safe", result.co_safe, max_trials, /*scenarios=*/true));
  if (result.has_baseline) {
    COSAFE_RETURN_IF_ERROR(StoreTrials(metrics, run_id, "baseline", result.baseline, max_trials,
                                       /*scenarios=*/false));
  }

  const int n = options.world.num_agents;
  if (result.has_baseline) {
    const std::optional<experiment::CoSafeThesisReduction> thesis =
        experiment::ThesisReduction(n);
    COSAFE_RETURN_IF_ERROR(metrics.PutArtifact(
        run_id, "co_safe_table.md", "text/markdown",
        experiment::CoSafeTableMarkdown(absl::StrCat(n, " agents"), result.baseline,
                                        result.co_safe, thesis ? thesis->dtw_percent : kNaN,
                                        thesis ? thesis->toc_percent : kNaN)));
    std::vector<std::string> agents;
    for (int i = 0; i < n; ++i) agents.push_back(i == 0 ? "ego" : absl::StrCat("agent ", i));
    report::CoSafeBarFigure dtw{absl::StrCat("DTW per agent, ", n, " agents"), agents,
                                result.baseline.mean_dtw, result.co_safe.mean_dtw, "DTW (m)"};
    COSAFE_RETURN_IF_ERROR(PutSvg(metrics, run_id, "fig_dtw.svg", report::RenderCoSafeBars(dtw)));
    report::CoSafeBarFigure toc{absl::StrCat("Time of completion per agent, ", n, " agents"),
                                agents, result.baseline.mean_toc_s, result.co_safe.mean_toc_s,
                                "time of completion (s)"};
    COSAFE_RETURN_IF_ERROR(PutSvg(metrics, run_id, "fig_toc.svg", report::RenderCoSafeBars(toc)));
    if (!result.baseline.trials.empty()) {
      COSAFE_RETURN_IF_ERROR(PutSvg(
          metrics, run_id, "fig_trajectories_baseline.svg",
          report::RenderCoSafeTrajectories(
              FigureOf("Baseline ego (goal reaching, CBF-QP filtered), trial 0", options,
                       result.baseline.trials.front()))));
    }
  }
  if (!result.co_safe.trials.empty()) {
    const report::CoSafeTrajectoryFigure f =
        FigureOf("Co-safe ego (CBF-QP filtered), trial 0", options, result.co_safe.trials.front());
    COSAFE_RETURN_IF_ERROR(PutSvg(metrics, run_id, "fig_trajectories_co_safe.svg",
                                  report::RenderCoSafeTrajectories(f)));
    COSAFE_RETURN_IF_ERROR(PutSvg(metrics, run_id, "animation_co_safe.svg",
                                  report::RenderCoSafeAnimation(f, options.world.dt, 2)));
  }

  nn::ckpt_pb::Checkpoint ego = nn::NewCheckpoint(result.ego->name(), step);
  COSAFE_RETURN_IF_ERROR(result.ego->SaveCheckpoint(&ego));
  COSAFE_RETURN_IF_ERROR(metrics.PutArtifact(run_id, "checkpoints/ego.ckpt",
                                             "application/x-cosafe-checkpoint",
                                             nn::EncodeCheckpoint(ego)));
  if (result.has_baseline) {
    COSAFE_RETURN_IF_ERROR(metrics.PutArtifact(run_id, "checkpoints/baseline.ckpt",
                                               "application/x-cosafe-checkpoint",
                                               nn::EncodeCheckpoint(result.baseline_checkpoint)));
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status StoreCoSafeResult(MetricsClient& metrics, const std::string& run_id,
                               const experiment::CoSafeRecipeOptions& options,
                               const experiment::CoSafeRecipeResult& result, int max_trials) {
  // The metric points already queued are flushed even when a later write fails.
  const absl::Status stored = StoreUnflushed(metrics, run_id, options, result, max_trials);
  const absl::Status flushed = metrics.Flush();
  return stored.ok() ? flushed : stored;
}

}  // namespace cosafe::services
