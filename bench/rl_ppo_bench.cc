// libs/rl PPO benchmark (one thread; PyTorch reference:
// bench/reference/torch_ppo_bench.py).
//   BM_PpoMinibatchUpdate  separate actor and critic 64 -> [256, 256, 256]
//                          tanh, action dim 2 (state-independent log-std),
//                          clipped surrogate + value loss + entropy bonus,
//                          advantage normalisation, joint grad-norm clip 0.5,
//                          one Adam step on actor, critic and log-std;
//                          minibatch 64 (items = samples). This is exactly
//                          Ppo::TrainMinibatch, the inner step of Ppo::Step.
#include <memory>

#include "Eigen/Core"
#include "benchmark/benchmark.h"
#include "libs/core/random.h"
#include "libs/rl/ppo.h"
#include "libs/sim/space.h"

namespace {

void BM_PpoMinibatchUpdate(benchmark::State& state) {
  constexpr int kObs = 64, kAct = 2, kBatch = 64;
  cosafe::rl::PpoOptions o;
  o.policy_hidden = {256, 256, 256};
  o.value_hidden = {256, 256, 256};
  o.ent_coef = 0.01;  // exercise the entropy term (SB3 default is 0)
  o.seed = 7;
  const cosafe::sim::Space obs_space = cosafe::sim::Space::Box(
      Eigen::VectorXd::Constant(kObs, -10.0), Eigen::VectorXd::Constant(kObs, 10.0));
  const cosafe::sim::Space act_space = cosafe::sim::Space::Box(
      Eigen::VectorXd::Constant(kAct, -1.0), Eigen::VectorXd::Constant(kAct, 1.0));
  auto ppo = cosafe::rl::Ppo::Create(obs_space, act_space, o).value();
  cosafe::core::RandomStream rng(11);
  cosafe::rl::PpoMinibatch mb;
  mb.Resize(kObs, kAct, kBatch);
  for (Eigen::Index k = 0; k < kBatch; ++k) {
    for (int i = 0; i < kObs; ++i) mb.observations(i, k) = static_cast<float>(rng.Normal());
    for (int i = 0; i < kAct; ++i) mb.actions(i, k) = static_cast<float>(rng.Normal());
    mb.old_log_probs(k) = static_cast<float>(-2.0 + 0.3 * rng.Normal());
    mb.advantages(k) = static_cast<float>(rng.Normal());
    mb.returns(k) = static_cast<float>(rng.Normal());
    mb.old_values(k) = static_cast<float>(rng.Normal());
  }
  for (auto _ : state) {
    const cosafe::rl::PpoLossStats s = ppo->TrainMinibatch(mb);
    benchmark::DoNotOptimize(s.loss);
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * kBatch);
}
BENCHMARK(BM_PpoMinibatchUpdate)->Unit(benchmark::kMicrosecond);

}  // namespace
