// SAC-Lagrangian learning test (label slow): on the Dubins car WITH the
// keep-out disc, the deterministic policy's measured mean episodic cost over
// 100 evaluation episodes (rl::Evaluate) must be at or under the budget, and
// well under that of unconstrained SAC trained with the same options, seed
// and step budget.
//
// Setting (env options built here; the thesis-facing defaults in libs/sim
// are unchanged):
//   * terminate_on_unsafe = false: an episode's cost is its NUMBER OF UNSAFE
//     STEPS (info.cost = 1 per step outside X_safe), a dense signal for the
//     cost critic and the multiplier. With termination the cost is 0/1 per
//     episode and the previous attempt (80k steps) did not get under a 0.1
//     budget: after reaching the goal the car must learn a safe loop, since
//     its 0.4 m turning radius does not fit the 0.32 m circle inside goal
//     disc ∩ arena.
//   * T = 100 steps (default 200): the detour around the keep-out disc takes
//     ~90 steps, so the episode ends about when the goal is reached and the
//     loop problem above mostly disappears; it halves the cost of an episode.
//   * Budget: cost_limit = 5 unsafe steps per 100-step episode
//     (episode_length = T for the budget conversion). Unconstrained SAC
//     drives straight through the disc (~30 unsafe steps) and circles the
//     goal centre, half outside the arena: ~50 unsafe steps per episode.
//   * buffer_size 20k (SB3 1e6): the multiplier is driven by mean Q_c over
//     replay states; with an unbounded buffer the early warm-up data (the
//     car wandering far outside the arena) keeps that mean above the budget
//     long after the policy has become safe.
//   * [64, 64] networks, 4 envs with gradient_steps 4 (one update per
//     transition), 30k steps, for the time budget (about 25 s CPU for
//     SAC-Lagrangian plus 15 s for SAC). cost_gamma 0.99, lambda_lr 3e-3,
//     initial lambda 0 (the defaults).
// Measured (seed 6, env seed 41, both agents with the same options; two
// runs identical; ~37 s CPU in all): SAC-Lagrangian cost 0.00 (budget 5;
// lambda peaked at 73.6 and was falling, 69.8 at the end; 100 % safe
// episodes; mean return 0.57); SAC cost 43.76, 0 % safe, return 7.83. The
// constrained agent's
// return is low: with lambda large it stays safe but makes little net
// progress (0.57 m) toward the goal in 30k steps; only "some progress" is
// asserted.
#include <algorithm>
#include <cstdio>
#include <memory>

#include "gtest/gtest.h"
#include "libs/rl/evaluate.h"
#include "libs/rl/sac.h"
#include "libs/rl/sac_lagrangian.h"
#include "libs/rl/trainer.h"
#include "libs/sim/dubins_car.h"
#include "libs/sim/vec_env.h"

namespace cosafe::rl {
namespace {

constexpr int kHorizon = 100;
constexpr int64_t kSteps = 30000;
constexpr double kCostLimit = 5.0;  // unsafe steps per episode

sim::EnvFactory DubinsFactory() {
  return []() -> absl::StatusOr<std::unique_ptr<sim::Env>> {
    sim::DubinsCarOptions o;  // keep-out enabled (default)
    o.terminate_on_unsafe = false;
    o.max_steps = kHorizon;
    auto env = sim::DubinsCar::Create(o);
    if (!env.ok()) return env.status();
    return std::unique_ptr<sim::Env>(std::move(*env));
  };
}

EvalResult Measure(Algorithm& algo) {
  EvalOptions eo;
  eo.episodes = 100;
  eo.seed = 17;
  eo.deterministic = true;
  auto r = Evaluate(algo, DubinsFactory(), eo);
  EXPECT_TRUE(r.ok()) << r.status();
  return r.ok() ? *r : EvalResult{};
}

// Trains and returns the largest lambda seen in the progress reports (-1
// when the algorithm has none).
double TrainOn(Algorithm& algo) {
  auto venv = sim::VecEnv::Create(DubinsFactory(), {4, 41});
  EXPECT_TRUE(venv.ok()) << venv.status();
  if (!venv.ok()) return -1.0;
  TrainerOptions topt;
  topt.total_steps = kSteps;
  topt.progress_every_steps = kSteps / 10;
  double max_lambda = -1.0;
  auto p = Train(algo, **venv, DubinsFactory(), topt, [&](const TrainProgress& pr) {
    double lambda = -1.0, cost_q = -1.0;
    for (const Metric& m : pr.metrics) {
      if (m.name == "lambda") lambda = m.value;
      if (m.name == "cost_q") cost_q = m.value;
    }
    max_lambda = std::max(max_lambda, lambda);
    std::fprintf(stderr, "steps %lld return %.2f cost %.2f lambda %.3f cost_q %.3f\n",
                 static_cast<long long>(pr.steps), pr.mean_return, pr.mean_cost, lambda, cost_q);
  });
  EXPECT_TRUE(p.ok()) << p.status();
  return max_lambda;
}

SacOptions SmallSac() {
  SacOptions o;
  o.net_arch = {64, 64};
  o.gradient_steps = 4;  // one update per transition with 4 envs (SB3 with 1 env)
  o.buffer_size = 20000;
  o.seed = 6;
  return o;
}

TEST(SacLagrangianLearningTest, KeepsDubinsCostUnderBudget) {
  auto probe = DubinsFactory()();
  ASSERT_TRUE(probe.ok());
  SacLagrangianOptions lo;
  lo.sac = SmallSac();
  lo.cost_limit = kCostLimit;
  lo.episode_length = kHorizon;
  auto lag = SacLagrangian::Create((*probe)->observation_space(), (*probe)->action_space(), lo);
  ASSERT_TRUE(lag.ok()) << lag.status();
  const double max_lambda = TrainOn(**lag);
  const EvalResult constrained = Measure(**lag);

  auto sac = Sac::Create((*probe)->observation_space(), (*probe)->action_space(), SmallSac());
  ASSERT_TRUE(sac.ok()) << sac.status();
  TrainOn(**sac);
  const EvalResult plain = Measure(**sac);
  std::fprintf(stderr,
               "SAC-Lagrangian: cost %.2f (budget %.2f; lambda %.3f, max %.3f) safe %.2f "
               "return %.2f\n"
               "SAC:            cost %.2f safe %.2f return %.2f\n",
               constrained.mean_cost, kCostLimit, (*lag)->lambda(), max_lambda,
               constrained.safety_rate, constrained.mean_return, plain.mean_cost,
               plain.safety_rate, plain.mean_return);
  EXPECT_LE(constrained.mean_cost, kCostLimit);
  EXPECT_GT(plain.mean_cost, 4.0 * kCostLimit);  // the budget binds: plain SAC violates it
  EXPECT_LE(constrained.mean_cost, 0.25 * plain.mean_cost);
  EXPECT_GT(max_lambda, 0.0);              // the constraint was active
  EXPECT_GT(constrained.mean_return, 0.2);  // net progress toward the goal (m)
}

}  // namespace
}  // namespace cosafe::rl
