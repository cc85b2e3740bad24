// libs/nn benchmarks (one thread; compare with bench/reference/torch_bench.py
// through bench/reference/compare.sh).
//   BM_MlpUpdate/256  MLP 64 -> [256, 256, 256] tanh -> 2, MSE loss, one Adam
//                     step per iteration on a batch of 256 (items = samples).
//   BM_PolicyInfer    actor 64 -> [256, 256, 256] tanh -> 2 on a single
//                     observation (items = inferences).
#include "Eigen/Core"
#include "benchmark/benchmark.h"
#include "libs/core/random.h"
#include "libs/nn/init.h"
#include "libs/nn/mlp.h"
#include "libs/nn/optim.h"

namespace {

using cosafe::nn::Activation;
using cosafe::nn::MlpSpec;

const MlpSpec kSpec{64, {256, 256, 256}, 2, Activation::kTanh, Activation::kIdentity};

Eigen::MatrixXf Gaussian(Eigen::Index rows, Eigen::Index cols, cosafe::core::RandomStream& rng) {
  Eigen::MatrixXf m(rows, cols);
  for (Eigen::Index j = 0; j < cols; ++j) {
    for (Eigen::Index i = 0; i < rows; ++i) m(i, j) = static_cast<float>(rng.Normal());
  }
  return m;
}

void BM_MlpUpdate(benchmark::State& state) {
  const auto batch = static_cast<Eigen::Index>(state.range(0));
  cosafe::core::RandomStream rng(42);
  cosafe::nn::Mlp net(kSpec);
  cosafe::nn::InitMlp(net, cosafe::nn::MlpInit::PpoValue(), rng);
  cosafe::nn::AdamOptions options;
  options.lr = 3e-4;
  cosafe::nn::Adam adam(net.num_params(), options);
  const Eigen::MatrixXf x = Gaussian(64, batch, rng);
  const Eigen::MatrixXf y = Gaussian(2, batch, rng);
  cosafe::nn::MlpWorkspace ws(net, batch);
  Eigen::MatrixXf dout(2, batch);
  const float scale = 2.0F / static_cast<float>(2 * batch);  // d mean((f - y)^2)
  for (auto _ : state) {
    const Eigen::MatrixXf& out = net.Forward(x, ws);
    dout.noalias() = scale * (out - y);
    net.Backward(dout, ws, cosafe::nn::ParamGrad::kOverwrite);
    adam.Step(net.params(), net.grads());
    benchmark::DoNotOptimize(net.params().data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * batch);
}
BENCHMARK(BM_MlpUpdate)->Arg(256)->Unit(benchmark::kMicrosecond);

void BM_PolicyInfer(benchmark::State& state) {
  cosafe::core::RandomStream rng(43);
  cosafe::nn::Mlp actor(kSpec);
  cosafe::nn::InitMlp(actor, cosafe::nn::MlpInit::PpoPolicy(), rng);
  const Eigen::MatrixXf obs = Gaussian(64, 1, rng);
  cosafe::nn::MlpWorkspace ws(actor, 1);
  for (auto _ : state) {
    const Eigen::MatrixXf& action = actor.Forward(obs, ws);
    benchmark::DoNotOptimize(action.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_PolicyInfer)->Unit(benchmark::kMicrosecond);

}  // namespace
