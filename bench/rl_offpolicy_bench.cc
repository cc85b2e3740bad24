// Off-policy update benchmarks (one thread), the shapes of issue 3:
//   BM_SacUpdate  obs 8, action 2, actor and twin critics [256, 256] relu,
//                 Polyak tau 0.005, automatic entropy tuning, batch 256;
//   BM_DqnUpdate  obs 4, 4 actions, [256, 256] relu, batch 64, Double DQN
//                 with Huber loss (and SB3's grad-norm clip 10).
// Each iteration is one full gradient step including the minibatch draw
// from a replay buffer pre-filled with 10,000 random transitions
// (items = updates). bench/reference/torch_offpolicy_bench.py runs the same
// cases in PyTorch.
#include <memory>

#include "benchmark/benchmark.h"
#include "libs/core/random.h"
#include "libs/rl/dqn.h"
#include "libs/rl/sac.h"
#include "libs/sim/space.h"

namespace cosafe::rl {
namespace {

constexpr int kFill = 10000;

void FillBuffer(ReplayBuffer& buf, int obs_dim, bool discrete, int n_actions, uint64_t seed) {
  core::RandomStream rng(seed);
  const int act_dim = buf.options().action_dim;
  Eigen::MatrixXd obs(obs_dim, 1), next(obs_dim, 1), act(act_dim, 1);
  Eigen::VectorXd r(1);
  for (int k = 0; k < kFill; ++k) {
    for (int i = 0; i < obs_dim; ++i) {
      obs(i, 0) = rng.Normal();
      next(i, 0) = rng.Normal();
    }
    for (int i = 0; i < act_dim; ++i) {
      act(i, 0) = discrete ? static_cast<double>(rng.UniformInt(static_cast<uint64_t>(n_actions)))
                           : rng.Uniform(-1.0, 1.0);
    }
    r(0) = rng.Normal();
    const uint8_t done = rng.Bernoulli(0.01) ? 1 : 0;
    (void)buf.Add(obs, act, r, next, {&done, 1});
  }
}

void BM_SacUpdate(benchmark::State& state) {
  const sim::Space obs = sim::Space::Box(Eigen::VectorXd::Constant(8, -10.0),
                                         Eigen::VectorXd::Constant(8, 10.0));
  const sim::Space act =
      sim::Space::Box(Eigen::VectorXd::Constant(2, -1.0), Eigen::VectorXd::Constant(2, 1.0));
  SacOptions o;  // SB3 defaults: [256, 256] relu, batch 256, tau 0.005, auto entropy
  o.buffer_size = kFill;
  auto sac = Sac::Create(obs, act, o);
  if (!sac.ok()) {
    state.SkipWithError(sac.status().ToString().c_str());
    return;
  }
  FillBuffer((*sac)->mutable_replay_buffer(), 8, false, 0, 1);
  for (int k = 0; k < 3; ++k) (void)(*sac)->TrainOnce();  // size the scratch
  for (auto _ : state) {
    absl::Status s = (*sac)->TrainOnce();
    benchmark::DoNotOptimize(s);
  }
  state.SetItemsProcessed(state.iterations());
  state.counters["alpha"] = (*sac)->alpha();
}
BENCHMARK(BM_SacUpdate)->Unit(benchmark::kMillisecond);

void BM_DqnUpdate(benchmark::State& state) {
  const sim::Space obs = sim::Space::Box(Eigen::VectorXd::Constant(4, -10.0),
                                         Eigen::VectorXd::Constant(4, 10.0));
  const sim::Space act = sim::Space::Discrete(4);
  DqnOptions o;
  o.net_arch = {256, 256};
  o.batch_size = 64;
  o.buffer_size = kFill;
  auto dqn = Dqn::Create(obs, act, o);
  if (!dqn.ok()) {
    state.SkipWithError(dqn.status().ToString().c_str());
    return;
  }
  FillBuffer((*dqn)->mutable_replay_buffer(), 4, true, 4, 2);
  for (int k = 0; k < 3; ++k) (void)(*dqn)->TrainOnce();
  for (auto _ : state) {
    absl::Status s = (*dqn)->TrainOnce();
    benchmark::DoNotOptimize(s);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_DqnUpdate)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace cosafe::rl
