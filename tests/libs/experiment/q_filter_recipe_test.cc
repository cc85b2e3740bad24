// Fast checks of the Q-filter recipe's plumbing (the learning result is the
// slow test's job): option validation, a tiny end-to-end run, the adapters'
// gradient against finite differences, and the CSV writers.
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/experiment/q_filter_recipe.h"

namespace cosafe::experiment {
namespace {

using ::testing::HasSubstr;

QFilterRecipeOptions Tiny() {
  QFilterRecipeOptions o;
  o.total_steps = 1200;
  o.num_envs = 2;
  o.task.net_arch = {16, 16};
  o.safety.net_arch = {16, 16};
  o.task.learning_starts = 200;
  o.safety.learning_starts = 200;
  o.task.batch_size = 32;
  o.safety.batch_size = 32;
  o.task.gradient_steps = 1;
  o.safety.gradient_steps = 1;
  o.alg1.restarts = 3;
  o.alg1.max_iterations = 10;
  o.eval_episodes = 5;
  o.eval_starts = EvalStarts::kSafeBox;
  o.grid_nx = 9;
  o.grid_nv = 11;
  o.box_grid_nx = 8;
  o.box_grid_nv = 6;
  o.progress_every_steps = 400;
  return o;
}

TEST(QFilterRecipeTest, ValidationNamesTheField) {
  EXPECT_TRUE(ValidateQFilterRecipeOptions(QFilterRecipeOptions{}).ok());
  QFilterRecipeOptions o;
  o.env.terminate_on_unsafe = false;
  EXPECT_THAT(ValidateQFilterRecipeOptions(o).message(), HasSubstr("terminate_on_unsafe"));
  o = QFilterRecipeOptions{};
  o.num_envs = 0;
  EXPECT_THAT(ValidateQFilterRecipeOptions(o).message(), HasSubstr("num_envs"));
  o = QFilterRecipeOptions{};
  o.safety.gamma = 0.95;
  EXPECT_THAT(ValidateQFilterRecipeOptions(o).message(), HasSubstr("reward.gamma"));
  o = QFilterRecipeOptions{};
  o.task.batch_size = 0;
  EXPECT_THAT(ValidateQFilterRecipeOptions(o).message(), HasSubstr("task.batch_size"));
  o = QFilterRecipeOptions{};
  o.behaviour_safety_mix = 1.5;
  EXPECT_THAT(ValidateQFilterRecipeOptions(o).message(), HasSubstr("behaviour_safety_mix"));
  o = QFilterRecipeOptions{};
  o.alg1.restarts = 0;
  EXPECT_THAT(ValidateQFilterRecipeOptions(o).message(), HasSubstr("alg1.restarts"));
  o = QFilterRecipeOptions{};
  o.eps2_override = INFINITY;
  EXPECT_THAT(ValidateQFilterRecipeOptions(o).message(), HasSubstr("eps2_override"));
  o = QFilterRecipeOptions{};
  o.run_alg1 = false;
  EXPECT_THAT(ValidateQFilterRecipeOptions(o).message(), HasSubstr("run_alg1"));
  o = QFilterRecipeOptions{};
  o.grid_nx = 1;
  EXPECT_THAT(ValidateQFilterRecipeOptions(o).message(), HasSubstr("grid_nx"));
  o = QFilterRecipeOptions{};
  o.safety.normalize_observations = true;
  EXPECT_THAT(ValidateQFilterRecipeOptions(o).message(), HasSubstr("normalize_observations"));
  o = QFilterRecipeOptions{};
  o.env.dt = -1;
  EXPECT_THAT(ValidateQFilterRecipeOptions(o).message(), HasSubstr("env.dt"));
}

TEST(QFilterRecipeTest, TinyRunProducesEveryPiece) {
  QFilterRecipeOptions o = Tiny();
  o.eps2_override = 0.0;  // the tiny critic has no V > 0 region for Alg. 1
  o.run_alg1 = false;
  int reports = 0;
  bool saw_train = false, saw_done = false;
  auto r = RunQFilterRecipe(o, [&](const QFilterProgress& p) {
    ++reports;
    saw_train |= p.phase == "train";
    saw_done |= p.phase == "done";
    EXPECT_EQ(p.total_steps, 1200);
  });
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(saw_train);
  EXPECT_TRUE(saw_done);
  EXPECT_GE(reports, 4);
  EXPECT_GE(r->train_steps, 1200);
  EXPECT_GT(r->train_episodes, 0);
  EXPECT_GT(r->unsafe_states_fed, 0);  // random behaviour crashes often
  const auto* safety_sac = dynamic_cast<const rl::Sac*>(r->safety_agent.get());
  ASSERT_NE(safety_sac, nullptr);
  EXPECT_EQ(safety_sac->unsafe_states_stored(), r->unsafe_states_fed);
  // Terminating envs: the gate never closes, both buffers hold every transition.
  EXPECT_EQ(r->safety_transitions, r->task_agent->replay_buffer().total_added());
  EXPECT_TRUE(r->alg1.trials.empty());
  EXPECT_EQ(r->eps2, 0.0);
  EXPECT_EQ(r->filtered.episodes, 5);
  EXPECT_EQ(r->task.episodes, 5);
  EXPECT_EQ(r->filtered.returns.size(), 5u);
  EXPECT_GT(r->filtered.decisions, 0);
  EXPECT_EQ(r->grid.value.size(), 99u);
  EXPECT_EQ(r->box_grid.value.size(), 48u);
  EXPECT_EQ(r->learned_eps0.cells, 48);
  EXPECT_GT(r->learned_eps0.analytic_cells, 0);
  // Safety rewards: the safety buffer's entering transitions carry
  // -1 / (gamma^t (1 - gamma)) <= -100, the others l(x) in [0, 1].
  const rl::ReplayBuffer& buf = r->safety_agent->replay_buffer();
  int penalties = 0;
  for (int64_t i = 0; i < buf.size(); ++i) {
    if (buf.terminated(i)) {
      EXPECT_LE(buf.reward(i), -100.0f + 1e-3f);
      ++penalties;
    } else {
      EXPECT_GE(buf.reward(i), 0.0f);
      EXPECT_LE(buf.reward(i), 1.0f);
    }
  }
  EXPECT_EQ(penalties, r->unsafe_states_fed);
  // The task buffer keeps the env's reward.
  EXPECT_NE(r->task_agent->replay_buffer().reward(0), buf.reward(0));

  // Same seed, same run.
  auto again = RunQFilterRecipe(o, nullptr);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->box_grid.value, r->box_grid.value);
  EXPECT_EQ(again->filtered.returns, r->filtered.returns);
}

TEST(QFilterRecipeTest, SacCriticGradientMatchesFiniteDifferences) {
  sim::DoubleIntegrator1DOptions env;
  auto probe = sim::DoubleIntegrator1D::Create(env);
  ASSERT_TRUE(probe.ok());
  rl::SacOptions so;
  so.net_arch = {32, 32};
  so.activation = nn::Activation::kTanh;  // smooth, so central differences are exact-ish
  so.seed = 3;
  auto sac = rl::Sac::Create((*probe)->observation_space(), (*probe)->action_space(), so);
  ASSERT_TRUE(sac.ok());
  auto critic = SacSafetyCritic::Create(sac->get());
  ASSERT_TRUE(critic.ok());
  StateAtTimeCritic at0(critic->get(), 0.0);
  for (const Eigen::VectorXd& s : {Eigen::VectorXd(Eigen::Vector2d(0.3, -1.2)),
                                   Eigen::VectorXd(Eigen::Vector2d(-1.5, 2.0))}) {
    Eigen::VectorXd g;
    at0.GradV(s, &g);
    ASSERT_EQ(g.size(), 2);
    for (int k = 0; k < 2; ++k) {
      const double h = 1e-2;
      Eigen::VectorXd sp = s, sm = s;
      sp[k] += h;
      sm[k] -= h;
      const double fd = (at0.V(sp) - at0.V(sm)) / (2 * h);
      EXPECT_NEAR(g[k], fd, 1e-3 + 1e-2 * std::abs(fd)) << "state " << s.transpose() << " k " << k;
    }
    // V = Q(x, pi_safe(x)).
    Eigen::VectorXd u;
    at0.SafeAction(s, &u);
    EXPECT_NEAR(at0.V(s), at0.Q(s, u), 1e-5);
    EXPECT_LE(std::abs(u[0]), 2.0);
  }
}

TEST(QFilterRecipeTest, CsvWriters) {
  ValueGrid g;
  g.nx = 2;
  g.nv = 1;
  g.xs = {-1, 1};
  g.vs = {0.5};
  g.value = {3.5, -2};
  g.action = {1, -1};
  g.in_safe_box = {1, 1};
  g.analytic_safe = {1, 0};
  g.discrete_safe = {1, 0};
  const std::string dir = ::testing::TempDir();
  const std::string path = dir + "/grid.csv";
  ASSERT_TRUE(WriteValueGridCsv(g, path).ok());
  std::ifstream in(path);
  std::string header, row1, row2;
  std::getline(in, header);
  std::getline(in, row1);
  std::getline(in, row2);
  EXPECT_EQ(header, "x,v,v_safe,pi_safe,in_safe_box,analytic_safe,discrete_safe");
  EXPECT_EQ(row1, "-1,0.5,3.5,1,1,1,1");
  EXPECT_EQ(row2, "1,0.5,-2,-1,1,0,0");
  const SafeSetStats s = ComputeSafeSetStats(g, 0.0);
  EXPECT_EQ(s.learned_cells, 1);
  EXPECT_EQ(s.learned_inside, 1);
  EXPECT_DOUBLE_EQ(s.share_inside, 1.0);
  EXPECT_DOUBLE_EQ(s.coverage, 1.0);
  EXPECT_DOUBLE_EQ(ComputeSafeSetStats(g, -5.0).share_inside, 0.5);

  safety::Eps2Result e;
  safety::Alg1Trial t;
  t.start = Eigen::Vector2d(0.1, 0.2);
  t.final_state = Eigen::Vector2d(0.3, 0.4);
  t.eps2 = 1.5;
  e.trials.push_back(t);
  ASSERT_TRUE(WriteAlg1TrialsCsv(e, dir + "/alg1.csv").ok());
  EXPECT_FALSE(WriteValueGridCsv(g, "/nonexistent-dir/x.csv").ok());
}

}  // namespace
}  // namespace cosafe::experiment
