// BM_SoftLimbStep: one decision (0.1 s: 5 sensor samples x 2 RK4 substeps)
// of the nominal soft limb, discrete actions cycling through the diamond
// sequence, resetting when an episode ends. Items = env steps.
#include <memory>
#include <vector>

#include "benchmark/benchmark.h"
#include "libs/sim/soft_limb.h"

namespace cosafe::sim {
namespace {

void BM_SoftLimbStep(benchmark::State& state) {
  SoftLimbOptions options;
  options.terminate_on_unsafe = false;
  options.hardware_like = state.range(0) != 0;
  auto env = std::move(SoftLimb::Create(options)).value();
  const std::vector<int> sequence = DiamondSequence(options.decision_period_s);
  Eigen::VectorXd observation(SoftLimb::kObsDim);
  Eigen::VectorXd action(1);
  StepResult result;
  result.observation.resize(SoftLimb::kObsDim);
  uint64_t seed = 0;
  if (!env->Reset(seed, &observation).ok()) state.SkipWithError("reset failed");
  size_t n = 0;
  for (auto _ : state) {
    action[0] = sequence[n++ % sequence.size()];
    if (!env->Step(action, &result).ok()) {
      state.SkipWithError("step failed");
      break;
    }
    if (result.terminated || result.truncated) (void)env->Reset(++seed, &observation);
    benchmark::DoNotOptimize(result.observation.data());
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()));
}
BENCHMARK(BM_SoftLimbStep)->Arg(0)->Arg(1)->ArgName("hardware_like");

}  // namespace
}  // namespace cosafe::sim
