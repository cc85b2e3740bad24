// TD3 and DDPG learning tests (label slow): reach the double integrator's
// goal. Success = at the goal (|x - 1.8| < 0.1) at the end of the episode,
// over 100 deterministic episodes whose random start lies in the analytic
// safe set (from the others no policy can stay safe).
//
// Deviations from SB3 defaults, for the time budget: [64, 64] networks
// ([400, 300]), 4 envs with gradient_steps 4 (one update per transition, as
// SB3 with one env), 30k steps. Exploration noise 0.1 (SB3: none).
#include <algorithm>
#include <cstdio>
#include <memory>

#include "gtest/gtest.h"
#include "libs/rl/ddpg.h"
#include "libs/rl/td3.h"
#include "libs/rl/trainer.h"
#include "libs/safety/double_integrator_safe_set.h"
#include "libs/sim/double_integrator_1d.h"
#include "libs/sim/vec_env.h"

namespace cosafe::rl {
namespace {

sim::EnvFactory DiFactory() {
  return []() -> absl::StatusOr<std::unique_ptr<sim::Env>> {
    auto env = sim::DoubleIntegrator1D::Create(sim::DoubleIntegrator1DOptions{});
    if (!env.ok()) return env.status();
    return std::unique_ptr<sim::Env>(std::move(*env));
  };
}

// Success rate over recoverable starts (see the file comment).
double RecoverableSuccess(Algorithm& algo) {
  auto env = DiFactory()();
  EXPECT_TRUE(env.ok());
  const safety::DoubleIntegratorSafeSetOptions set;
  Eigen::VectorXd obs;
  Eigen::MatrixXd obs_m, act;
  sim::StepResult step;
  int recoverable = 0, success = 0;
  for (int k = 0; k < 100; ++k) {
    EXPECT_TRUE((*env)->Reset(core::DeriveSeed(99, static_cast<uint64_t>(k)), &obs).ok());
    const Eigen::VectorXd s0 = (*env)->State();
    for (;;) {
      obs_m = obs;
      EXPECT_TRUE(algo.Act(obs_m, true, &act).ok());
      EXPECT_TRUE((*env)->Step(act.col(0), &step).ok());
      obs = step.observation;
      if (step.terminated || step.truncated) break;
    }
    if (!safety::InAnalyticSafeSet(s0(0), s0(1), set)) continue;
    ++recoverable;
    success += step.info.goal_reached ? 1 : 0;
  }
  EXPECT_GE(recoverable, 60);
  return static_cast<double>(success) / std::max(recoverable, 1);
}

void Train30k(Algorithm& algo, uint64_t seed) {
  auto venv = sim::VecEnv::Create(DiFactory(), {4, seed});
  ASSERT_TRUE(venv.ok());
  TrainerOptions topt;
  topt.total_steps = 30000;
  topt.progress_every_steps = 10000;
  auto p = Train(algo, **venv, DiFactory(), topt, [](const TrainProgress& pr) {
    std::fprintf(stderr, "steps %lld return %.3f success %.2f unsafe %.2f\n",
                 static_cast<long long>(pr.steps), pr.mean_return, pr.success_rate,
                 pr.unsafe_rate);
  });
  ASSERT_TRUE(p.ok()) << p.status();
}

TEST(Td3LearningTest, ReachesDoubleIntegratorGoal) {
  auto probe = DiFactory()();
  ASSERT_TRUE(probe.ok());
  Td3Options o;
  o.net_arch = {64, 64};
  o.gradient_steps = 4;
  o.seed = 4;
  auto td3 = Td3::Create((*probe)->observation_space(), (*probe)->action_space(), o);
  ASSERT_TRUE(td3.ok()) << td3.status();
  Train30k(**td3, 31);
  const double rate = RecoverableSuccess(**td3);
  std::fprintf(stderr, "TD3 DI success over recoverable starts: %.2f\n", rate);
  EXPECT_GE(rate, 0.9);
}

TEST(DdpgLearningTest, ReachesDoubleIntegratorGoal) {
  auto probe = DiFactory()();
  ASSERT_TRUE(probe.ok());
  DdpgOptions o;
  o.net_arch = {64, 64};
  o.gradient_steps = 4;
  o.seed = 5;
  auto ddpg = Ddpg::Create((*probe)->observation_space(), (*probe)->action_space(), o);
  ASSERT_TRUE(ddpg.ok()) << ddpg.status();
  Train30k(**ddpg, 32);
  const double rate = RecoverableSuccess(**ddpg);
  std::fprintf(stderr, "DDPG DI success over recoverable starts: %.2f\n", rate);
  EXPECT_GE(rate, 0.9);
}

}  // namespace
}  // namespace cosafe::rl
