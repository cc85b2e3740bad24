// Environment step throughput: the double integrator and the Dubins car
// alone, and a VecEnv of N double integrators (items = env steps).
#include <cmath>
#include <memory>

#include "Eigen/Core"
#include "benchmark/benchmark.h"
#include "libs/sim/double_integrator_1d.h"
#include "libs/sim/dubins_car.h"
#include "libs/sim/vec_env.h"

namespace {

template <typename EnvT>
void StepLoop(benchmark::State& state, EnvT& env, double amplitude) {
  Eigen::VectorXd obs;
  uint64_t seed = 0;
  if (!env.Reset(seed, &obs).ok()) state.SkipWithError("reset failed");
  cosafe::sim::StepResult result;
  Eigen::VectorXd action(1);
  int t = 0;
  for (auto _ : state) {
    action[0] = amplitude * std::sin(0.1 * t++);
    if (!env.Step(action, &result).ok()) {
      state.SkipWithError("step failed");
      break;
    }
    if (result.terminated || result.truncated) {
      if (!env.Reset(++seed, &obs).ok()) state.SkipWithError("reset failed");
    }
    benchmark::DoNotOptimize(result.reward);
  }
  state.SetItemsProcessed(state.iterations());
}

void BM_DoubleIntegrator1DStep(benchmark::State& state) {
  auto env = cosafe::sim::DoubleIntegrator1D::Create({}).value();
  StepLoop(state, *env, 2.0);
}
BENCHMARK(BM_DoubleIntegrator1DStep);

void BM_DubinsCarStep(benchmark::State& state) {
  auto env = cosafe::sim::DubinsCar::Create({}).value();
  StepLoop(state, *env, 3.0);
}
BENCHMARK(BM_DubinsCarStep);

void BM_VecEnvDoubleIntegrator(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  auto vec = cosafe::sim::VecEnv::Create(
                 []() -> absl::StatusOr<std::unique_ptr<cosafe::sim::Env>> {
                   auto env = cosafe::sim::DoubleIntegrator1D::Create({});
                   if (!env.ok()) return env.status();
                   return std::unique_ptr<cosafe::sim::Env>(std::move(env).value());
                 },
                 {.num_envs = n, .seed = 1})
                 .value();
  Eigen::MatrixXd obs;
  if (!vec->Reset(&obs).ok()) state.SkipWithError("reset failed");
  cosafe::sim::VecStepResult result;
  const Eigen::MatrixXd actions = Eigen::MatrixXd::Constant(1, n, 0.5);
  for (auto _ : state) {
    if (!vec->Step(actions, &result).ok()) {
      state.SkipWithError("step failed");
      break;
    }
    benchmark::DoNotOptimize(result.rewards.data());
  }
  state.SetItemsProcessed(state.iterations() * n);
}
BENCHMARK(BM_VecEnvDoubleIntegrator)->Arg(16);

}  // namespace
