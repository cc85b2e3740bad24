// Metrics benchmarks. BM_Dtw/N: exact DTW between two N-point 2-D
// trajectories with a warm scratch (no allocation per call); items are DTW
// evaluations. Target for N = 400: >= 2,000 evaluations/s on one core.
#include <cmath>

#include "Eigen/Core"
#include "benchmark/benchmark.h"
#include "libs/core/random.h"
#include "libs/metrics/dtw.h"

namespace {

Eigen::Matrix2Xd Trajectory(cosafe::core::RandomStream& rng, Eigen::Index n, double phase) {
  Eigen::Matrix2Xd t(2, n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const double s = static_cast<double>(i) / static_cast<double>(n);
    t.col(i) << 10.0 * s + 0.05 * rng.Normal(), std::sin(6.0 * s + phase) + 0.05 * rng.Normal();
  }
  return t;
}

void BM_Dtw(benchmark::State& state) {
  cosafe::core::RandomStream rng(42);
  const auto n = static_cast<Eigen::Index>(state.range(0));
  const Eigen::Matrix2Xd a = Trajectory(rng, n, 0.0);
  const Eigen::Matrix2Xd b = Trajectory(rng, n, 0.7);
  cosafe::metrics::DtwScratch scratch;
  const cosafe::metrics::DtwOptions options;
  for (auto _ : state) {
    absl::StatusOr<double> d = cosafe::metrics::Dtw(a, b, options, &scratch);
    benchmark::DoNotOptimize(d);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_Dtw)->Arg(100)->Arg(400)->Arg(1000);

void BM_DtwBanded(benchmark::State& state) {
  cosafe::core::RandomStream rng(43);
  const Eigen::Matrix2Xd a = Trajectory(rng, 400, 0.0);
  const Eigen::Matrix2Xd b = Trajectory(rng, 400, 0.7);
  cosafe::metrics::DtwScratch scratch;
  const cosafe::metrics::DtwOptions options{.window = static_cast<int>(state.range(0))};
  for (auto _ : state) {
    absl::StatusOr<double> d = cosafe::metrics::Dtw(a, b, options, &scratch);
    benchmark::DoNotOptimize(d);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_DtwBanded)->Arg(40);

}  // namespace
