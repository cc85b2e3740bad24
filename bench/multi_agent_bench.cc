// MultiAgentWorld::Step throughput: N agents, the ego driven by its PD
// nominal (unfiltered, the training configuration), agents 1..N-1 PD-CBF
// filtered against every other agent. Items are agent-steps (N per env
// step); an episode that ends is reset with the next seed inside the loop.
#include <cstdint>
#include <memory>

#include "benchmark/benchmark.h"
#include "libs/sim/multi_agent_world.h"

namespace cosafe::sim {
namespace {

void BM_MultiAgentEnvStep(benchmark::State& state) {
  MultiAgentWorldOptions options;
  options.num_agents = static_cast<int>(state.range(0));
  absl::StatusOr<std::unique_ptr<MultiAgentWorld>> created = MultiAgentWorld::Create(options);
  if (!created.ok()) {
    state.SkipWithError(std::string(created.status().message()).c_str());
    return;
  }
  MultiAgentWorld& world = **created;
  uint64_t seed = 0;
  Eigen::VectorXd observation;
  if (!world.Reset(seed++, &observation).ok()) {
    state.SkipWithError("reset failed");
    return;
  }
  Eigen::VectorXd action(2);
  StepResult result;
  result.observation.resize(world.observation_dim());
  int64_t episodes = 0;
  for (auto _ : state) {
    const Eigen::Vector2d pd = world.PdNominal(0);
    action[0] = pd[0];
    action[1] = pd[1];
    if (!world.Step(action, &result).ok()) {
      state.SkipWithError("step failed");
      return;
    }
    if (result.terminated || result.truncated) {
      (void)world.Reset(seed++, &result.observation);
      ++episodes;
    }
    benchmark::DoNotOptimize(result.reward);
  }
  state.SetItemsProcessed(state.iterations() * options.num_agents);
  state.counters["episodes"] = static_cast<double>(episodes);
}
BENCHMARK(BM_MultiAgentEnvStep)->Arg(2)->Arg(4)->Arg(8);

}  // namespace
}  // namespace cosafe::sim
