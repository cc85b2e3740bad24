// cosafe-demo: the project's main job until the experiment runner lands.
//
// 1. Multi-agent world (thesis §2.5): random trials in which every agent,
//    the ego included, is a PD-CBF agent; per agent the DTW against its solo
//    path and the time of completion (§2.5.1), the minimum separation and
//    collisions. Writes the first trial's trajectories as an SVG like
//    Figs. 2.6/2.9.
// 2. Soft limb (§3.7.2): the unfiltered diamond sequence and how far it
//    leaves the 30° circle.
// 3. Double integrator (§3.6.1.1): the share of the safe box from which
//    braking keeps the system safe (the analytic safe set).
#include <cmath>
#include <cstdio>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/status/status.h"
#include "apps/svg_plot.h"
#include "libs/core/logging.h"
#include "libs/core/status.h"
#include "libs/metrics/dtw.h"
#include "libs/metrics/statistics.h"
#include "libs/safety/double_integrator_safe_set.h"
#include "libs/sim/multi_agent_world.h"
#include "libs/sim/soft_limb.h"

namespace cosafe::apps {
namespace {

struct DemoOptions {
  int agents = 4;             // agents per trial, ego included
  int trials = 20;            // random trials (thesis: 20)
  uint64_t seed = 1;          // run seed
  std::string svg = "cosafe-demo-trajectories.svg";  // picture of trial 0; empty: none
};

const char* const kColours[] = {"#1f77b4", "#ff7f0e", "#d62728", "#9467bd",
                                "#8c564b", "#e377c2", "#17becf", "#bcbd22"};

absl::Status WriteTrialSvg(const sim::MultiAgentWorld& world, const std::string& path,
                           const std::vector<std::vector<Eigen::Vector2d>>& solo) {
  SvgFigure figure;
  figure.world_max = world.options().field_size;
  figure.title = absl::StrCat("trial 0: ", world.num_agents(),
                              " PD-CBF agents; dashed = solo path; circles of radius D_s/2 at the closest approach");
  // Closest approach step over all pairs, for the safety circles.
  const int steps = world.step_count();
  int closest = 0;
  double closest_distance = INFINITY;
  for (int k = 0; k <= steps; ++k) {
    for (int i = 0; i < world.num_agents(); ++i) {
      for (int j = i + 1; j < world.num_agents(); ++j) {
        const double d = (world.trajectory(i)[static_cast<size_t>(k)] -
                          world.trajectory(j)[static_cast<size_t>(k)]).norm();
        if (d < closest_distance) {
          closest_distance = d;
          closest = k;
        }
      }
    }
  }
  for (int i = 0; i < world.num_agents(); ++i) {
    const std::string colour = kColours[i % 8];
    const auto traj = world.trajectory(i);
    figure.paths.push_back({std::vector<Eigen::Vector2d>(traj.begin(), traj.end()), colour, 2.0,
                            false});
    figure.paths.push_back({solo[static_cast<size_t>(i)], "#2ca02c", 1.2, true});
    const sim::AgentSpec& spec = world.scenario().agents[static_cast<size_t>(i)];
    figure.markers.push_back({spec.start, colour, false});
    figure.markers.push_back({spec.goal, colour, true});
    figure.circles.push_back({traj[static_cast<size_t>(closest)], spec.d_s / 2.0, colour, true});
    figure.legend.push_back(absl::StrCat(colour, "|agent ", i, i == 0 ? " (ego)" : "",
                                         ": D_s = ", fmt::format("{:.2f}", spec.d_s),
                                         " m, alpha = ", fmt::format("{:.2f}", spec.alpha)));
  }
  return WriteSvg(figure, path);
}

absl::Status RunMultiAgent(const DemoOptions& demo) {
  sim::MultiAgentWorldOptions options;
  options.num_agents = demo.agents;
  options.filter_ego = true;
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::MultiAgentWorld> world,
                          sim::MultiAgentWorld::Create(options));
  const auto n = static_cast<size_t>(demo.agents);
  std::vector<std::vector<double>> dtw(n), toc(n), solo_toc(n);
  std::vector<double> total_dtw, total_toc, min_margin;
  int64_t collisions = 0;
  metrics::DtwScratch scratch;
  Eigen::VectorXd observation;
  sim::StepResult step;
  const double horizon = options.max_steps * options.dt;
  std::printf("\n== Multi-agent world (thesis §2.5): %d agents, %d random trials ==\n",
              demo.agents, demo.trials);
  for (int trial = 0; trial < demo.trials; ++trial) {
    COSAFE_RETURN_IF_ERROR(world->Reset(core::DeriveSeed(demo.seed, static_cast<uint64_t>(trial)),
                                        &observation));
    do {
      const Eigen::VectorXd action = world->PdNominal(0);
      COSAFE_RETURN_IF_ERROR(world->Step(action, &step));
    } while (!step.terminated && !step.truncated);
    double trial_dtw = 0.0, trial_toc = 0.0;
    std::vector<std::vector<Eigen::Vector2d>> solo_paths;
    for (int i = 0; i < demo.agents; ++i) {
      COSAFE_ASSIGN_OR_RETURN(sim::SoloTrajectory solo,
                              sim::MultiAgentWorld::SimulateSolo(options, world->scenario(), i));
      COSAFE_ASSIGN_OR_RETURN(double d,
                              metrics::Dtw(world->trajectory(i), std::span<const Eigen::Vector2d>(
                                                                     solo.positions)));
      const int goal = world->goal_step(i);
      const double t = goal >= 0 ? goal * options.dt : horizon;
      const auto k = static_cast<size_t>(i);
      dtw[k].push_back(d);
      toc[k].push_back(t);
      solo_toc[k].push_back(solo.goal_step >= 0 ? solo.goal_step * options.dt : horizon);
      trial_dtw += d;
      trial_toc += t;
      solo_paths.push_back(std::move(solo.positions));
    }
    total_dtw.push_back(trial_dtw);
    total_toc.push_back(trial_toc);
    min_margin.push_back(world->safety_stats().min_margin_both);
    collisions += world->safety_stats().collision_events;
    if (trial == 0 && !demo.svg.empty()) {
      COSAFE_RETURN_IF_ERROR(WriteTrialSvg(*world, demo.svg, solo_paths));
    }
    std::fprintf(stderr, "\r  trial %d/%d", trial + 1, demo.trials);
  }
  std::fprintf(stderr, "\n");
  std::printf("%-8s %16s %16s %16s\n", "agent", "DTW vs solo", "ToC [s]", "solo ToC [s]");
  for (size_t i = 0; i < n; ++i) {
    COSAFE_ASSIGN_OR_RETURN(auto d, metrics::MeanAndStd(dtw[i]));
    COSAFE_ASSIGN_OR_RETURN(auto t, metrics::MeanAndStd(toc[i]));
    COSAFE_ASSIGN_OR_RETURN(auto s, metrics::MeanAndStd(solo_toc[i]));
    std::printf("%-8s %16s %16s %16s\n", i == 0 ? "0 (ego)" : std::to_string(i).c_str(),
                metrics::FormatMeanStd(d, 1).c_str(), metrics::FormatMeanStd(t, 2).c_str(),
                metrics::FormatMeanStd(s, 2).c_str());
  }
  COSAFE_ASSIGN_OR_RETURN(auto td, metrics::MeanAndStd(total_dtw));
  COSAFE_ASSIGN_OR_RETURN(auto tt, metrics::MeanAndStd(total_toc));
  COSAFE_ASSIGN_OR_RETURN(auto mm, metrics::MeanAndStd(min_margin));
  std::printf("%-8s %16s %16s\n", "total", metrics::FormatMeanStd(td, 1).c_str(),
              metrics::FormatMeanStd(tt, 2).c_str());
  double worst_margin = INFINITY;
  for (double m : min_margin) worst_margin = std::min(worst_margin, m);
  std::printf("closest approach minus min(D_s_i, D_s_j): mean %s m, worst %.3f m; "
              "pair entries below max(D_s_i, D_s_j): %lld\n",
              metrics::FormatMeanStd(mm, 3).c_str(), worst_margin,
              static_cast<long long>(collisions));
  if (!demo.svg.empty()) std::printf("trajectories of trial 0: %s\n", demo.svg.c_str());
  return absl::OkStatus();
}

absl::Status RunSoftLimbDiamond() {
  sim::SoftLimbOptions options;
  options.terminate_on_unsafe = false;
  const std::vector<int> sequence = sim::DiamondSequence(options.decision_period_s);
  options.max_steps = static_cast<int>(sequence.size());
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::SoftLimb> limb, sim::SoftLimb::Create(options));
  Eigen::VectorXd observation;
  COSAFE_RETURN_IF_ERROR(limb->Reset(7, &observation));
  sim::StepResult step;
  Eigen::VectorXd action(1);
  double max_angle = 0.0;
  int outside = 0, first_exit = -1;
  for (size_t k = 0; k < sequence.size(); ++k) {
    action[0] = sequence[k];
    COSAFE_RETURN_IF_ERROR(limb->Step(action, &step));
    max_angle = std::max(max_angle, step.observation.head<2>().norm());
    if (step.info.unsafe) {
      ++outside;
      if (first_exit < 0) first_exit = static_cast<int>(k);
    }
  }
  std::printf("\n== Soft limb (thesis §3.7.2): unfiltered diamond sequence ==\n");
  std::printf("decisions %zu (%.1f s), max ||theta|| %.1f deg (limit 30), outside the circle "
              "%.0f%% of the time, first exit at %.1f s\n",
              sequence.size(), sequence.size() * options.decision_period_s, max_angle,
              100.0 * outside / static_cast<double>(sequence.size()),
              (first_exit + 1) * options.decision_period_s);
  return absl::OkStatus();
}

void RunDoubleIntegratorSafeSet() {
  const safety::DoubleIntegratorSafeSetOptions options;
  int inside = 0, total = 0;
  for (double x = -2.0; x <= 2.0 + 1e-9; x += 0.02) {
    for (double v = -3.0; v <= 3.0 + 1e-9; v += 0.02) {
      ++total;
      if (safety::InAnalyticSafeSet(x, v, options)) ++inside;
    }
  }
  std::printf("\n== Double integrator (thesis §3.6.1.1): analytic safe set ==\n");
  std::printf("%.1f%% of the safe box |x|<=2 m, |v|<=3 m/s is recoverable under braking at "
              "2 m/s^2; the rest is X_irrec\n",
              100.0 * inside / total);
}

}  // namespace
}  // namespace cosafe::apps

int main(int argc, char** argv) {
  cosafe::apps::DemoOptions demo;
  CLI::App app{"cosafe-demo: world simulations with their summaries"};
  app.add_option("--agents", demo.agents, "agents per multi-agent trial, ego included")
      ->check(CLI::Range(1, 8));
  app.add_option("--trials", demo.trials, "random multi-agent trials")->check(CLI::Range(1, 10000));
  app.add_option("--seed", demo.seed, "run seed");
  app.add_option("--svg", demo.svg, "SVG file for trial 0's trajectories (empty: none)");
  CLI11_PARSE(app, argc, argv);
  absl::Status status = cosafe::apps::RunMultiAgent(demo);
  if (status.ok()) status = cosafe::apps::RunSoftLimbDiamond();
  if (!status.ok()) {
    std::fprintf(stderr, "cosafe-demo: %s\n", status.ToString().c_str());
    return 1;
  }
  cosafe::apps::RunDoubleIntegratorSafeSet();
  return 0;
}
