// DQN learning test (label slow): hold a target bend angle on the simulated
// SMA soft limb with the thesis's discrete moves plus "all coils off".
//
// Task: SoftLimb with include_off_action (Discrete(5)), target angle
// (10°, 10°) (upper-right quadrant, inside the 30° safe disc), episodes of
// 100 decisions (10 s), not terminated on unsafe states; reward -||theta - target|| / 30° per decision.
// Pass: the greedy policy's mean distance to the target over 20 evaluation
// episodes is below half of both a uniform random policy's and the
// all-coils-off policy's (which sits at ||target|| = 14.1°).
//
// Deviations from SB3's DQN defaults, for a 40k-step budget: learning_rate
// 1e-3 (1e-4), buffer 50k (1e6), learning_starts 1000 (100), batch 64 (32),
// gamma 0.95 (0.99; a 2 s horizon suffices to hold an angle),
// train_freq 1 (4), target_update_interval 500 (10000),
// exploration_fraction 0.3 (0.1), final eps 0.02 (0.05).
#include <cmath>
#include <cstdio>
#include <functional>
#include <memory>

#include "gtest/gtest.h"
#include "libs/rl/dqn.h"
#include "libs/rl/trainer.h"
#include "libs/sim/soft_limb.h"
#include "libs/sim/vec_env.h"

namespace cosafe::rl {
namespace {

sim::SoftLimbOptions LimbOptions() {
  sim::SoftLimbOptions o;
  o.include_off_action = true;
  o.target_theta_deg = {10.0, 10.0};
  o.max_steps = 100;
  // Without this the per-step penalty makes ending the episode early (by
  // entering the unsafe set) the best strategy.
  o.terminate_on_unsafe = false;
  return o;
}

sim::EnvFactory LimbFactory() {
  return []() -> absl::StatusOr<std::unique_ptr<sim::Env>> {
    auto env = sim::SoftLimb::Create(LimbOptions());
    if (!env.ok()) return env.status();
    return std::unique_ptr<sim::Env>(std::move(*env));
  };
}

// Mean over all decisions of ||theta - target|| (degrees) for a policy.
double MeanDistance(const std::function<int(const Eigen::VectorXd&)>& policy, int episodes,
                    uint64_t seed) {
  auto env = sim::SoftLimb::Create(LimbOptions());
  EXPECT_TRUE(env.ok());
  Eigen::VectorXd obs, action(1);
  sim::StepResult step;
  double sum = 0.0;
  int64_t n = 0;
  for (int k = 0; k < episodes; ++k) {
    EXPECT_TRUE((*env)->Reset(core::DeriveSeed(seed, static_cast<uint64_t>(k)), &obs).ok());
    for (;;) {
      action(0) = policy(obs);
      EXPECT_TRUE((*env)->Step(action, &step).ok());
      const Eigen::VectorXd s = (*env)->State();
      sum += std::hypot(s(0) - 10.0, s(1) - 10.0);
      ++n;
      obs = step.observation;
      if (step.terminated || step.truncated) break;
    }
  }
  return sum / static_cast<double>(n);
}

TEST(DqnLearningTest, HoldsTargetAngleOnSoftLimb) {
  auto probe = sim::SoftLimb::Create(LimbOptions());
  ASSERT_TRUE(probe.ok());
  DqnOptions o;
  o.learning_rate = 1e-3;
  o.buffer_size = 50000;
  o.learning_starts = 1000;
  o.batch_size = 64;
  o.gamma = 0.95;
  o.train_freq = 1;
  o.target_update_interval = 500;
  o.exploration_fraction = 0.3;
  o.exploration_final_eps = 0.02;
  o.seed = 3;
  auto dqn = Dqn::Create((*probe)->observation_space(), (*probe)->action_space(), o);
  ASSERT_TRUE(dqn.ok()) << dqn.status();
  auto venv = sim::VecEnv::Create(LimbFactory(), {2, 21});
  ASSERT_TRUE(venv.ok());
  TrainerOptions topt;
  topt.total_steps = 40000;
  topt.progress_every_steps = 8000;
  auto progress = Train(**dqn, **venv, LimbFactory(), topt, [](const TrainProgress& p) {
    std::fprintf(stderr, "steps %lld return %.3f unsafe %.2f eps %.3f sps %.0f\n",
                 static_cast<long long>(p.steps), p.mean_return, p.unsafe_rate,
                 p.metrics.empty() ? 0.0 : p.metrics[3].value, p.steps_per_second);
  });
  ASSERT_TRUE(progress.ok()) << progress.status();

  Eigen::MatrixXd obs_m, act;
  Dqn& algo = **dqn;
  const double learned = MeanDistance(
      [&](const Eigen::VectorXd& obs) {
        obs_m = obs;
        EXPECT_TRUE(algo.Act(obs_m, true, &act).ok());
        return static_cast<int>(act(0, 0));
      },
      20, 5);
  core::RandomStream rng(77);
  const double random = MeanDistance(
      [&](const Eigen::VectorXd&) { return static_cast<int>(rng.UniformInt(5)); }, 20, 5);
  const double off = MeanDistance([](const Eigen::VectorXd&) { return 4; }, 20, 5);
  std::fprintf(stderr, "mean distance to target: dqn %.2f deg, random %.2f, off %.2f\n", learned,
               random, off);
  EXPECT_LT(learned, 0.5 * random);
  EXPECT_LT(learned, 0.5 * off);
}

}  // namespace
}  // namespace cosafe::rl
