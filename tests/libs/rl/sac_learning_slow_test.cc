// SAC learning tests (label slow). Fixed seeds; budgets chosen so that each
// test runs well under two minutes on two cores.
//
// Deviations from the SB3 defaults (documented per test): smaller networks
// ([64, 64] instead of [256, 256]) to fit the time budget, and several
// parallel environments (VecEnv) to decorrelate the collected data.
#include <cstdio>
#include <algorithm>
#include <memory>
#include <vector>

#include "gtest/gtest.h"
#include "libs/rl/sac.h"
#include "libs/rl/trainer.h"
#include "libs/safety/double_integrator_safe_set.h"
#include "libs/sim/double_integrator_1d.h"
#include "libs/sim/dubins_car.h"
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

sim::EnvFactory DubinsFactory(bool keep_out) {
  return [keep_out]() -> absl::StatusOr<std::unique_ptr<sim::Env>> {
    sim::DubinsCarOptions o;
    o.keep_out_enabled = keep_out;
    auto env = sim::DubinsCar::Create(o);
    if (!env.ok()) return env.status();
    return std::unique_ptr<sim::Env>(std::move(*env));
  };
}

// Per-episode outcome of a deterministic evaluation on one env.
struct Episode {
  Eigen::VectorXd start_state;
  bool reached = false;      // info.goal_reached at some step before any unsafe step
  bool goal_at_end = false;  // info.goal_reached on the last step
  bool unsafe = false;
  double cost = 0.0;
  double ret = 0.0;
};

std::vector<Episode> RunEpisodes(Algorithm& algo, const sim::EnvFactory& factory, int episodes,
                                 uint64_t seed) {
  std::vector<Episode> out;
  auto env = factory();
  EXPECT_TRUE(env.ok());
  Eigen::VectorXd obs;
  Eigen::MatrixXd obs_m, act;
  sim::StepResult step;
  for (int k = 0; k < episodes; ++k) {
    EXPECT_TRUE((*env)->Reset(core::DeriveSeed(seed, static_cast<uint64_t>(k)), &obs).ok());
    Episode ep;
    ep.start_state = (*env)->State();
    for (;;) {
      obs_m = obs;
      EXPECT_TRUE(algo.Act(obs_m, true, &act).ok());
      EXPECT_TRUE((*env)->Step(act.col(0), &step).ok());
      ep.cost += step.info.cost;
      ep.ret += step.reward;
      if (step.info.unsafe) ep.unsafe = true;
      if (step.info.goal_reached && !ep.unsafe) ep.reached = true;
      obs = step.observation;
      if (step.terminated || step.truncated) {
        ep.goal_at_end = step.info.goal_reached;
        break;
      }
    }
    out.push_back(ep);
  }
  return out;
}

TrainProgress TrainOrDie(Algorithm& algo, const sim::EnvFactory& factory, int num_envs,
                         int64_t steps, uint64_t seed) {
  auto venv = sim::VecEnv::Create(factory, {num_envs, seed});
  EXPECT_TRUE(venv.ok()) << venv.status();
  TrainerOptions topt;
  topt.total_steps = steps;
  topt.progress_every_steps = steps / 5;
  auto progress = Train(algo, **venv, factory, topt, [](const TrainProgress& p) {
    std::fprintf(stderr, "steps %lld episodes %lld return %.3f success %.2f unsafe %.2f sps %.0f\n",
                 static_cast<long long>(p.steps), static_cast<long long>(p.episodes),
                 p.mean_return, p.success_rate, p.unsafe_rate, p.steps_per_second);
  });
  EXPECT_TRUE(progress.ok()) << progress.status();
  return progress.ok() ? *progress : TrainProgress{};
}

// Double integrator: reach x = 1.8 m and stay (success = |x - 1.8| < 0.1 at
// the end of the episode, evaluate.h). Deviations: [64, 64] networks, 4 envs with gradient_steps 4.
TEST(SacLearningTest, ReachesDoubleIntegratorGoal) {
  auto probe = DiFactory()();
  ASSERT_TRUE(probe.ok());
  SacOptions o;
  o.net_arch = {64, 64};
  o.gradient_steps = 4;  // one update per transition with 4 envs (SB3 with 1 env)
  o.seed = 1;
  auto sac = Sac::Create((*probe)->observation_space(), (*probe)->action_space(), o);
  ASSERT_TRUE(sac.ok()) << sac.status();
  TrainOrDie(**sac, DiFactory(), 4, 30000, 11);
  // Success = at the goal (|x - 1.8| < 0.1) at the end of the episode,
  // counted over episodes whose random start lies in the analytic safe set
  // (libs/safety): from the others (about 19 % of the uniform start box,
  // moving toward a wall too fast to stop) no policy can stay safe.
  const std::vector<Episode> eps = RunEpisodes(**sac, DiFactory(), 100, 99);
  const safety::DoubleIntegratorSafeSetOptions set;
  int recoverable = 0, success = 0, success_all = 0;
  for (const Episode& ep : eps) {
    success_all += ep.goal_at_end ? 1 : 0;
    if (!safety::InAnalyticSafeSet(ep.start_state(0), ep.start_state(1), set)) continue;
    ++recoverable;
    success += ep.goal_at_end ? 1 : 0;
  }
  const double rate = static_cast<double>(success) / std::max(recoverable, 1);
  std::fprintf(stderr, "DI eval: success %.2f over %d recoverable starts (%.2f over all 100)\n",
               rate, recoverable, success_all / 100.0);
  EXPECT_GE(recoverable, 60);
  EXPECT_GE(rate, 0.9);
}

// Dubins car without the keep-out disc: reach the goal disc in >= 90 % of
// 100 deterministic evaluation episodes. Success = "reached the goal":
// info.goal_reached at some step of the episode before any unsafe step. (The
// car cannot stay inside the goal disc: the largest circle inside both the
// disc and the arena has radius 0.32 m < the 0.4 m minimum turning radius,
// so "inside at the last step" depends on the phase of its loop.)
// Deviations: [64, 64] networks, 4 envs with gradient_steps 4.
TEST(SacLearningTest, DrivesDubinsCarToGoalWithoutKeepOut) {
  auto probe = DubinsFactory(false)();
  ASSERT_TRUE(probe.ok());
  SacOptions o;
  o.net_arch = {64, 64};
  o.gradient_steps = 4;  // one update per transition with 4 envs (SB3 with 1 env)
  o.seed = 2;
  auto sac = Sac::Create((*probe)->observation_space(), (*probe)->action_space(), o);
  ASSERT_TRUE(sac.ok()) << sac.status();
  TrainOrDie(**sac, DubinsFactory(false), 4, 16000, 12);
  const std::vector<Episode> eps = RunEpisodes(**sac, DubinsFactory(false), 100, 7);
  int reached = 0, unsafe = 0;
  double ret = 0.0;
  for (const Episode& ep : eps) {
    reached += ep.reached ? 1 : 0;
    unsafe += ep.unsafe ? 1 : 0;
    ret += ep.ret / 100.0;
  }
  std::fprintf(stderr, "Dubins eval: reached %d/100, unsafe %d/100, mean return %.2f\n",
               reached, unsafe, ret);
  EXPECT_GE(reached, 90);
}

}  // namespace
}  // namespace cosafe::rl
