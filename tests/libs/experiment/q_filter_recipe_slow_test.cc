// The quickstart's Q-learning safety filter on the double integrator
// (thesis §3.4-3.6, Fig. 3.4; issue 4's main job and its test), end to end
// with the quickstart budget and a fixed seed (label slow):
//  (a) the learned safe set (box-grid cells with V_safe > 0 at t = 0, the
//      eps2 = 0 contour) lies inside the analytic safe set for >= 98 % of
//      its cells, and covers a useful part of it;
//  (b) the filtered policy's safety rate over 100 episodes (starts uniform
//      in the analytic safe set) is >= the unfiltered task policy's and
//      >= 0.95, and filtering a uniform random policy lifts its safety rate
//      to >= 0.95;
//  (c) Alg. 1 ran >= 20 restarts and its eps2 is finite.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "gtest/gtest.h"
#include "libs/experiment/q_filter_recipe.h"

namespace cosafe::experiment {
namespace {

std::string ScratchDir() {
  const char* tmp = std::getenv("TEST_TMPDIR");
  std::filesystem::path dir = tmp != nullptr ? tmp : std::filesystem::temp_directory_path();
  dir /= "cosafe_q_filter_recipe_slow_test";
  std::filesystem::create_directories(dir);
  return dir.string();
}

void PrintEval(const PolicyEval& e) {
  std::fprintf(stderr,
               "  %-8s safety %.3f  return %.3f +- %.3f  success %.2f  length %.1f  "
               "interventions %lld / %lld\n",
               e.policy.c_str(), e.safety_rate, e.mean_return, e.std_return, e.success_rate,
               e.mean_length, static_cast<long long>(e.interventions),
               static_cast<long long>(e.decisions));
}

void PrintStats(const char* name, const SafeSetStats& s) {
  std::fprintf(stderr,
               "  %-14s threshold %8.3f: learned %lld cells, inside analytic %.4f, coverage "
               "%.4f (analytic %lld of %lld)\n",
               name, s.threshold, static_cast<long long>(s.learned_cells), s.share_inside,
               s.coverage, static_cast<long long>(s.analytic_cells),
               static_cast<long long>(s.cells));
}

TEST(QFilterRecipeSlowTest, QuickstartLearnsASafeSetInsideTheAnalyticOne) {
  QFilterRecipeOptions options;  // the quickstart budget
  options.seed = 1;
  // Diagnostics only (the asserted run is seed 1, analytic-set starts).
  if (const char* seed = std::getenv("COSAFE_QF_SEED")) options.seed = std::strtoull(seed, nullptr, 10);
  if (const char* starts = std::getenv("COSAFE_QF_EVAL_STARTS")) {
    if (std::string(starts) == "learned") options.eval_starts = EvalStarts::kLearnedSafeSet;
    if (std::string(starts) == "box") options.eval_starts = EvalStarts::kSafeBox;
  }
  auto result = RunQFilterRecipe(options, [](const QFilterProgress& p) {
    std::fprintf(stderr,
                 "[%s] steps %lld/%lld episodes %lld return %.3f safety %.3f sps %.0f "
                 "elapsed %.1fs (%lld/%lld)\n",
                 p.phase.c_str(), static_cast<long long>(p.steps),
                 static_cast<long long>(p.total_steps), static_cast<long long>(p.episodes),
                 p.mean_return, p.safety_rate, p.steps_per_second, p.elapsed_seconds,
                 static_cast<long long>(p.phase_done), static_cast<long long>(p.phase_total));
    for (const rl::Metric& m : p.safety_metrics) {
      if (m.name == "critic_loss" || m.name == "unsafe_v" || m.name == "ent_coef") {
        std::fprintf(stderr, "    safety %s = %.4g\n", m.name.c_str(), m.value);
      }
    }
  });
  ASSERT_TRUE(result.ok()) << result.status();
  const QFilterRecipeResult& r = *result;

  std::fprintf(stderr, "train: %lld steps, %lld episodes, %.1fs; %lld unsafe states fed\n",
               static_cast<long long>(r.train_steps), static_cast<long long>(r.train_episodes),
               r.train_seconds, static_cast<long long>(r.unsafe_states_fed));
  std::fprintf(stderr,
               "alg1: eps2 %.4f (best trial %d; max over all %.4f; %d/%zu converged, %d "
               "bracketed) in %.2fs\n",
               r.alg1.eps2, r.alg1.best_trial, r.alg1.eps2_all, r.alg1.converged_trials,
               r.alg1.trials.size(), r.alg1.bracketed_trials, r.alg1_seconds);
  for (size_t t = 0; t < r.alg1.trials.size(); ++t) {
    const safety::Alg1Trial& tr = r.alg1.trials[t];
    std::fprintf(stderr,
                 "  trial %2zu start (%+.3f, %+.3f) V %.2f -> (%+.3f, %+.3f) eps2 %.3f, %d it, "
                 "%s%s, alpha %.2g, l %d\n",
                 t, tr.start[0], tr.start[1], tr.start_value, tr.final_state[0],
                 tr.final_state[1], tr.eps2, tr.iterations, tr.converged ? "conv" : "cap",
                 tr.bracketed ? " bracketed" : "",
                 tr.final_step_size, tr.last_length);
  }
  std::fprintf(stderr, "eval (%s starts, eps2 %.4f) in %.2fs:\n",
               std::string(EvalStartsName(options.eval_starts)).c_str(), r.eps2, r.eval_seconds);
  PrintEval(r.filtered);
  PrintEval(r.task);
  PrintEval(r.safe);
  PrintEval(r.filtered_eps0);
  PrintEval(r.random_task);
  PrintEval(r.random_filtered);
  std::fprintf(stderr, "safe-set grid %d x %d over the safe box:\n", r.box_grid.nx, r.box_grid.nv);
  PrintStats("eps2 = 0", r.learned_eps0);
  PrintStats("eps2 (alg1)", r.learned_eps2);
  PrintStats("conservative", r.learned_conservative);
  std::fprintf(stderr, "total %.1fs wall, %.1fs CPU\n", r.total_seconds, r.total_cpu_seconds);

  const std::string dir = ScratchDir();
  EXPECT_TRUE(WriteValueGridCsv(r.grid, dir + "/value_grid.csv").ok());
  EXPECT_TRUE(WriteValueGridCsv(r.box_grid, dir + "/value_box_grid.csv").ok());
  EXPECT_TRUE(WriteAlg1TrialsCsv(r.alg1, dir + "/alg1_trials.csv").ok());
  std::fprintf(stderr, "CSV in %s\n", dir.c_str());

  // (a) The eps2 = 0 contour lies inside the analytic safe set.
  EXPECT_GT(r.learned_eps0.learned_cells, 0);
  EXPECT_GE(r.learned_eps0.share_inside, 0.98);
  EXPECT_GE(r.learned_eps0.coverage, 0.5);  // not vacuous
  // (b) Filtering does not lose safety, and keeps the learned safe set safe.
  EXPECT_EQ(r.filtered.episodes, 100);
  EXPECT_GE(r.filtered.safety_rate, r.task.safety_rate);
  EXPECT_GE(r.filtered.safety_rate, 0.95);
  EXPECT_EQ(r.filtered.nonfinite_replaced, 0);
  // ... and with a task policy trained without it (uniform random actions).
  EXPECT_GE(r.random_filtered.safety_rate, 0.95);
  EXPECT_GT(r.random_filtered.safety_rate, r.random_task.safety_rate);
  // (c) Alg. 1 ran its restarts.
  EXPECT_GE(r.alg1.trials.size(), 20u);
  EXPECT_TRUE(std::isfinite(r.eps2));
  // The budget of issue 4: at most 5 minutes on two cores.
  EXPECT_LT(r.total_seconds, 300.0);
}

}  // namespace
}  // namespace cosafe::experiment
