// CBF-QP solver throughput: random feasible 2-variable QPs with N CBF rows
// plus the action box, drawn once into a pool so the loop measures SolveQp2
// alone. Items = solves.
#include <vector>

#include "benchmark/benchmark.h"
#include "libs/core/random.h"
#include "libs/safety/qp2.h"

namespace cosafe::safety {
namespace {

struct QpPool {
  std::vector<HalfPlane> rows;  // pool_size * n rows
  std::vector<Eigen::Vector2d> a_nom;
};

// Rows pass through the neighbourhood of a point inside the box (so every
// problem is feasible); a_nom is drawn over a wider square, so a typical
// problem has one or two active rows, like a busy CBF-QP filter.
QpPool MakePool(int n, int pool_size) {
  core::RandomStream rng(42);
  QpPool pool;
  for (int k = 0; k < pool_size; ++k) {
    const Eigen::Vector2d inside(rng.Uniform(-1.5, 1.5), rng.Uniform(-1.5, 1.5));
    for (int i = 0; i < n; ++i) {
      HalfPlane r;
      r.g = Eigen::Vector2d(rng.Normal(), rng.Normal());
      r.b = r.g.dot(inside) - rng.Uniform(0.0, 1.0);
      pool.rows.push_back(r);
    }
    pool.a_nom.emplace_back(rng.Uniform(-3.0, 3.0), rng.Uniform(-3.0, 3.0));
  }
  return pool;
}

void BM_CbfQp(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  constexpr int kPool = 1024;
  const QpPool pool = MakePool(n, kPool);
  Qp2Problem problem;
  problem.lo = Eigen::Vector2d::Constant(-2.0);
  problem.hi = Eigen::Vector2d::Constant(2.0);
  int k = 0;
  for (auto _ : state) {
    problem.a_nom = pool.a_nom[static_cast<size_t>(k)];
    problem.constraints = std::span<const HalfPlane>(
        pool.rows.data() + static_cast<size_t>(k) * static_cast<size_t>(n), static_cast<size_t>(n));
    Qp2Solution sol = SolveQp2(problem);
    benchmark::DoNotOptimize(sol);
    k = (k + 1) & (kPool - 1);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_CbfQp)->Arg(4)->Arg(8);

}  // namespace
}  // namespace cosafe::safety
