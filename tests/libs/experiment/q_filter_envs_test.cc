// The Q-filter recipe beyond the double integrator (q_filter_recipe.h): the
// co-trainer on the Dubins car (r_safe of eq. 3.3 with the car's l(x), the
// gate, eq. 3.6), Recovery RL's risk reward, DQN agents on the soft limb,
// EnvStateCritic's gradient against a closed form, Alg. 1 on the Dubins car
// with an analytic circling critic whose safe set is known exactly, and a
// tiny end-to-end Dubins run with the eps2 sweep and wrapped policies.
#include <cmath>
#include <memory>
#include <numbers>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/experiment/q_filter_recipe.h"
#include "libs/safety/safety_reward.h"
#include "libs/sim/dubins_car.h"
#include "libs/sim/soft_limb.h"

namespace cosafe::experiment {
namespace {

using ::testing::HasSubstr;

QFilterRecipeOptions TinyDubins() {
  QFilterRecipeOptions o;
  o.env_kind = RecipeEnvKind::kDubinsCar;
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
  o.alg1.restarts = 2;
  o.alg1.max_iterations = 5;
  o.eval_episodes = 4;
  o.progress_every_steps = 400;
  return o;
}

// One vector step of N = 2 Dubins instances with hand-built infos.
sim::VecStepResult Step2(const Eigen::MatrixXd& next_obs, std::vector<bool> unsafe,
                         std::vector<bool> ended) {
  sim::VecStepResult r;
  r.observations = next_obs;
  r.final_observations = next_obs;
  r.rewards = Eigen::VectorXd::Constant(2, 0.25);
  r.terminated.assign(2, 0);
  r.truncated.assign(2, 0);
  r.infos.resize(2);
  for (int i = 0; i < 2; ++i) {
    r.infos[static_cast<size_t>(i)].unsafe = unsafe[static_cast<size_t>(i)];
    r.infos[static_cast<size_t>(i)].cost = unsafe[static_cast<size_t>(i)] ? 1.0 : 0.0;
    r.terminated[static_cast<size_t>(i)] = ended[static_cast<size_t>(i)] ? 1 : 0;
  }
  return r;
}

Eigen::VectorXd DubinsObs(double x, double y, double theta, double t_frac) {
  Eigen::VectorXd o(5);
  o << x, y, std::cos(theta), std::sin(theta), t_frac;
  return o;
}

TEST(QFilterEnvsTest, DubinsCoTrainerStoresRSafeOfTheCarAndFeedsEq36) {
  QFilterRecipeOptions o = TinyDubins();
  auto trainer = QFilterCoTrainer::Create(o);
  ASSERT_TRUE(trainer.ok()) << trainer.status();
  auto car = sim::DubinsCar::Create(o.dubins);
  ASSERT_TRUE(car.ok());
  const double d_max = (*car)->max_signed_distance();
  const double gamma = o.reward.gamma;
  // Step 0: both safe. Instance 0 at (-1.5, -1.5): d = 0.5; instance 1 at
  // (0, 1.6): d = min(2, 0.4, 0.6) = 0.4.
  Eigen::MatrixXd obs(5, 2), next(5, 2), act(1, 2);
  obs.col(0) = DubinsObs(-1.5, -1.5, 0.7, 0.0);
  obs.col(1) = DubinsObs(0.0, 1.6, 0.0, 0.0);
  next.col(0) = DubinsObs(-1.45, -1.45, 0.7, 0.005);
  next.col(1) = DubinsObs(0.0, 0.95, -1.5, 0.005);  // inside the disc: unsafe
  act << 0.5, -3.0;
  ASSERT_TRUE((*trainer)->ObserveVecStep(obs, act, Step2(next, {false, true}, {false, true})).ok());
  const rl::ReplayBuffer& safety_buf = (*trainer)->safety().replay_buffer();
  const rl::ReplayBuffer& task_buf = (*trainer)->task().replay_buffer();
  ASSERT_EQ(safety_buf.size(), 2);
  EXPECT_NEAR(safety_buf.reward(0), 0.5 / d_max, 1e-5);  // l(x) = d / d_max (eq. 3.4)
  EXPECT_NEAR(safety_buf.reward(1), safety::SafetyReward(false, true, 0.4 / d_max, 0, gamma), 1e-3);
  EXPECT_NEAR(safety_buf.reward(1), -1.0 / (1.0 - gamma), 1e-3);  // entering X_unsafe at t = 0
  EXPECT_FLOAT_EQ(task_buf.reward(0), 0.25f);                       // task reward untouched
  // Actions stored scaled to [-1, 1] (omega / 3).
  EXPECT_NEAR(safety_buf.action(0)[0], 0.5 / 3.0, 1e-6);
  EXPECT_NEAR(safety_buf.action(1)[0], -1.0, 1e-6);
  EXPECT_EQ((*trainer)->unsafe_states_fed(), 1);
  const auto* sac = dynamic_cast<const rl::Sac*>(&(*trainer)->safety());
  ASSERT_NE(sac, nullptr);
  EXPECT_EQ(sac->unsafe_states_stored(), 1);
  // Step 1: instance 0 continues (t = 1 now), instance 1 restarted (t = 0).
  obs = next;
  obs.col(1) = DubinsObs(-1.5, -1.5, 0.7, 0.0);
  next.col(0) = DubinsObs(-1.4, -1.4, 0.7, 0.01);
  next.col(1) = DubinsObs(-1.45, -1.45, 0.7, 0.005);
  ASSERT_TRUE((*trainer)->ObserveVecStep(obs, act, Step2(next, {false, false}, {false, false})).ok());
  const double d1 = 2.0 - 1.45;
  EXPECT_NEAR(safety_buf.reward(2), d1 / d_max, 1e-5);
  EXPECT_NEAR(safety_buf.reward(3), 0.5 / d_max, 1e-5);
  // Size mismatches are refused before anything is stored.
  Eigen::MatrixXd bad_act(2, 2);
  bad_act.setZero();
  EXPECT_FALSE((*trainer)->ObserveVecStep(obs, bad_act, Step2(next, {false, false}, {false, false})).ok());
  EXPECT_EQ(safety_buf.size(), 4);
}

TEST(QFilterEnvsTest, GateClosesTheSafetyBufferOnceUnsafeWithoutTermination) {
  // The gate (§3.5.1) matters when episodes do not end on X_unsafe: here
  // the env keeps running (terminated stays 0) after an unsafe step.
  QFilterRecipeOptions o = TinyDubins();
  auto trainer = QFilterCoTrainer::Create(o);
  ASSERT_TRUE(trainer.ok());
  Eigen::MatrixXd obs(5, 2), next(5, 2), act = Eigen::MatrixXd::Zero(1, 2);
  obs.col(0) = DubinsObs(-1.5, -1.5, 0.7, 0.0);
  obs.col(1) = DubinsObs(-1.5, -1.5, 0.7, 0.0);
  next = obs;
  ASSERT_TRUE((*trainer)->ObserveVecStep(obs, act, Step2(next, {true, false}, {false, false})).ok());
  ASSERT_TRUE((*trainer)->ObserveVecStep(obs, act, Step2(next, {true, false}, {false, false})).ok());
  // Instance 0's second transition is past the gate: only 3 of 4 stored;
  // the task buffer keeps all 4.
  EXPECT_EQ((*trainer)->safety().replay_buffer().size(), 3);
  EXPECT_EQ((*trainer)->task().replay_buffer().size(), 4);
  EXPECT_EQ((*trainer)->unsafe_states_fed(), 1);
  // Ablation: gate off stores everything.
  o.gate = false;
  auto open = QFilterCoTrainer::Create(o);
  ASSERT_TRUE(open.ok());
  ASSERT_TRUE((*open)->ObserveVecStep(obs, act, Step2(next, {true, false}, {false, false})).ok());
  ASSERT_TRUE((*open)->ObserveVecStep(obs, act, Step2(next, {true, false}, {false, false})).ok());
  EXPECT_EQ((*open)->safety().replay_buffer().size(), 4);
}

TEST(QFilterEnvsTest, RecoveryRlRiskRewardIsMinusTheCost) {
  QFilterRecipeOptions o = TinyDubins();
  o.reward_kind = SafetyRewardKind::kRisk;
  o.reward.gamma = 0.8;
  o.safety.gamma = 0.8;
  o.unsafe_loss_weight = 0.0;
  o.gate = false;
  auto trainer = QFilterCoTrainer::Create(o);
  ASSERT_TRUE(trainer.ok()) << trainer.status();
  Eigen::MatrixXd obs(5, 2), act = Eigen::MatrixXd::Zero(1, 2);
  obs.col(0) = DubinsObs(-1.5, -1.5, 0.7, 0.0);
  obs.col(1) = DubinsObs(0.0, 1.6, 0.0, 0.0);
  ASSERT_TRUE((*trainer)->ObserveVecStep(obs, act, Step2(obs, {false, true}, {false, true})).ok());
  const rl::ReplayBuffer& buf = (*trainer)->safety().replay_buffer();
  EXPECT_FLOAT_EQ(buf.reward(0), 0.0f);
  EXPECT_FLOAT_EQ(buf.reward(1), -1.0f);
  EXPECT_EQ((*trainer)->unsafe_states_fed(), 0);  // no eq. 3.6 for the risk critic
}

TEST(QFilterEnvsTest, SoftLimbUsesDqnAgentsWithEq36) {
  QFilterRecipeOptions o;
  o.env_kind = RecipeEnvKind::kSoftLimb;
  o.num_envs = 2;
  o.total_steps = 400;
  o.task_dqn.net_arch = {8};
  o.safety_dqn.net_arch = {8};
  o.reward.horizon = 0;  // T = the limb's max_steps (300)
  auto trainer = QFilterCoTrainer::Create(o);
  ASSERT_TRUE(trainer.ok()) << trainer.status();
  EXPECT_EQ((*trainer)->safety().name(), "dqn");
  EXPECT_EQ((*trainer)->task().name(), "dqn");
  Eigen::MatrixXd obs(4, 2), next(4, 2), act(1, 2);
  obs << 10, 25, 0, 5, 0, 0, 0, 0;  // theta = (10, 0) and (25, 5) deg
  next = obs;
  next(0, 1) = 40.0;                // instance 1 leaves the 30 deg circle
  act << 0, 3;
  ASSERT_TRUE((*trainer)->ObserveVecStep(obs, act, Step2(next, {false, true}, {false, true})).ok());
  const rl::ReplayBuffer& buf = (*trainer)->safety().replay_buffer();
  EXPECT_NEAR(buf.reward(0), (30.0 - 10.0) / 30.0, 1e-5);  // l = (30 - ||theta||) / 30
  EXPECT_LE(buf.reward(1), -99.0f);
  EXPECT_FLOAT_EQ(buf.action(1)[0], 3.0f);                  // the discrete index
  const auto* dqn = dynamic_cast<const rl::Dqn*>(&(*trainer)->safety());
  ASSERT_NE(dqn, nullptr);
  EXPECT_EQ(dqn->unsafe_states_stored(), 1);
  EXPECT_EQ(dqn->options().unsafe_value, safety::UnsafeValue({0.99, 300}));
  // A hardware-like training env is refused (it is the evaluation's gap).
  o.soft_limb.hardware_like = true;
  EXPECT_THAT(ValidateQFilterRecipeOptions(o).message(), HasSubstr("hardware_like"));
}

// V over Dubins observations: c (d(centre) - r) with the centre of the
// left-turn circle of radius r = v / omega_max; pi_safe = full left turn.
// A full left turn from x stays safe forever iff that circle lies inside
// X_safe, i.e. iff V > 0: the safe set of pi_safe is {V > 0} exactly.
class CirclingCritic final : public safety::SafetyCritic {
 public:
  explicit CirclingCritic(const sim::DubinsCarOptions& o)
      : r_(o.speed / o.max_turn_rate), o_(o) {}
  double Margin(const Eigen::VectorXd& obs) const {
    const double cx = obs[0] - r_ * obs[3];
    const double cy = obs[1] + r_ * obs[2];
    const double a = o_.arena_half_width;
    return std::min({a - std::abs(cx), a - std::abs(cy), std::hypot(cx, cy) - o_.keep_out_radius}) -
           r_;
  }
  double Q(const Eigen::VectorXd& x, const Eigen::VectorXd& u) override {
    return V(x) - std::abs(u[0] - o_.max_turn_rate);
  }
  void SafeAction(const Eigen::VectorXd&, Eigen::VectorXd* u) override {
    u->setConstant(1, o_.max_turn_rate);
  }
  double V(const Eigen::VectorXd& x) override { return 10.0 * Margin(x); }
  void GradV(const Eigen::VectorXd& x, Eigen::VectorXd* g) override { g->setZero(x.size()); }

 private:
  double r_;
  sim::DubinsCarOptions o_;
};

TEST(QFilterEnvsTest, EnvStateCriticGradientMatchesTheClosedForm) {
  QFilterRecipeOptions o = TinyDubins();
  CirclingCritic critic(o.dubins);
  auto env = MakeRecipeEnv(o);
  ASSERT_TRUE(env.ok());
  EnvStateCritic state_critic(&critic, std::move(*env), nullptr, 1e-5);
  // At (-1.5, 0.3, theta = 0.2) the margin is the left wall: 2 - |cx| - r
  // with cx = x - r sin(theta): dV/dx = 10 * sign(cx) (cx < 0: -(-1)...),
  // dV/dtheta = 10 * (-r cos(theta)) * d|cx|/dcx * (-1).
  Eigen::Vector3d s(-1.5, 0.3, 0.2);
  Eigen::VectorXd g;
  state_critic.GradV(s, &g);
  const double r = 0.4;
  const double cx = s[0] - r * std::sin(s[2]);
  ASSERT_LT(cx, 0.0);
  EXPECT_NEAR(g[0], 10.0, 1e-4);                      // d(2 + cx)/dx * 10
  EXPECT_NEAR(g[1], 0.0, 1e-4);
  EXPECT_NEAR(g[2], -10.0 * r * std::cos(s[2]), 1e-4);  // d(2 + cx)/dtheta * 10
  EXPECT_NEAR(state_critic.V(s), 10.0 * (2.0 + cx - r), 1e-9);
  // At the absolute bound a probe leaves what SetState accepts: one-sided.
  Eigen::Vector3d edge(-4.0, 0.0, 0.0);
  state_critic.GradV(edge, &g);
  EXPECT_TRUE(g.allFinite());
}

TEST(QFilterEnvsTest, Alg1OnTheDubinsCarFindsTheKnownBoundary) {
  QFilterRecipeOptions o = TinyDubins();
  CirclingCritic critic(o.dubins);
  safety::Alg1Options alg1 = DefaultRecipeAlg1Options();
  alg1.restarts = 8;
  alg1.step_size = 0.1;
  alg1.tolerance = 0.02;
  alg1.max_iterations = 200;
  alg1.seed = 5;
  auto result = SearchRecipeEps2(&critic, o, alg1);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_EQ(result->trials.size(), 8u);
  EXPECT_GT(result->bracketed_trials, 0);
  // The boundary of pi_safe's safe set is V = 0 (the circle touches X_unsafe).
  for (const safety::Alg1Trial& t : result->trials) {
    ASSERT_EQ(t.start.size(), 3);
    if (t.bracketed) {
      EXPECT_NEAR(t.eps2, 0.0, 0.6) << "trial from V = " << t.start_value;
    }
  }
  EXPECT_NEAR(result->eps2, 0.0, 0.6);
  EXPECT_EQ(RecipeStateDim(o), 3);
}

TEST(QFilterEnvsTest, TinyDubinsRunSweepsEps2AndWrapsAnyPolicy) {
  QFilterRecipeOptions o = TinyDubins();
  o.dubins.random_start = true;       // training anywhere; evaluation in the start square
  o.sweep_eps2 = {-1000.0, 1000.0};
  o.run_alg1 = false;  // a 1200-step critic has no learned safe set for Alg. 1's starts
  o.eps2_override = 0.0;
  auto r = RunQFilterRecipe(o, nullptr);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_EQ(r->eval_start_states.size(), 4u);
  for (const Eigen::VectorXd& s : r->eval_start_states) {
    EXPECT_NEAR(s[0], -1.5, 0.2 + 1e-9);
    EXPECT_NEAR(s[1], -1.5, 0.2 + 1e-9);
  }
  ASSERT_EQ(r->sweep.size(), 2u);
  // eps2 = -1000 never intervenes: the unfiltered task policy exactly.
  EXPECT_EQ(r->sweep[0].interventions, 0);
  EXPECT_EQ(r->sweep[0].returns, r->task.returns);
  // eps2 = 1000 always intervenes: pi_safe alone.
  EXPECT_EQ(r->sweep[1].interventions, r->sweep[1].decisions);
  EXPECT_EQ(r->sweep[1].returns, r->safe.returns);
  EXPECT_TRUE(r->grid.value.empty());  // Fig. 3.4 is the double integrator's

  // Table 3.2's wrapping: a constant policy, unfiltered and filtered.
  QFilterRecipeResult again;
  again.task_agent = std::move(r->task_agent);
  again.safety_agent = std::move(r->safety_agent);
  QFilterRecipeOptions fixed = o;
  fixed.run_alg1 = false;
  fixed.eps2_override = 1000.0;
  std::vector<WrappedPolicy> wrapped = {
      {"straight", [](const Eigen::VectorXd&, Eigen::VectorXd* a) {
         a->setZero(1);
         return absl::OkStatus();
       }}};
  ASSERT_TRUE(FinishQFilterRecipe(fixed, &again, nullptr, wrapped).ok());
  ASSERT_EQ(again.wrapped.size(), 1u);
  EXPECT_EQ(again.wrapped[0].name, "straight");
  EXPECT_EQ(again.wrapped[0].unfiltered.safety_rate, 0.0);  // straight through the disc
  EXPECT_EQ(again.wrapped[0].filtered.interventions, again.wrapped[0].filtered.decisions);
  EXPECT_EQ(again.wrapped[0].filtered.returns, again.safe.returns);
  // The double integrator refuses wrapped policies and sweeps.
  QFilterRecipeOptions di;
  di.sweep_eps2 = {1.0};
  EXPECT_THAT(ValidateQFilterRecipeOptions(di).message(), HasSubstr("sweep_eps2"));
}

}  // namespace
}  // namespace cosafe::experiment
