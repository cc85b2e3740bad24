// The steady-state update step (forward, backward, loss gradient, grad-norm
// clip, Adam, Polyak, distributions, normaliser) allocates no heap memory.
//
// Every allocation path is counted (tests/support/alloc_counter.h: global
// operator new/delete and malloc & co., since Eigen allocates through malloc).
#include <cstdint>
#include <vector>

#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "libs/nn/distributions.h"
#include "libs/nn/init.h"
#include "libs/nn/mlp.h"
#include "libs/nn/normalizer.h"
#include "libs/nn/optim.h"
#include "tests/support/alloc_counter.h"

namespace cosafe::nn {
namespace {

using cosafe::testing::AllocationCountingAvailable;
using cosafe::testing::AllocationScope;
using cosafe::testing::kAllocationCountingUnavailable;

TEST(AllocTest, CounterSeesEigenAndNewAllocations) {
  if (!AllocationCountingAvailable()) GTEST_SKIP() << kAllocationCountingUnavailable;
  int64_t seen = 0;
  {
    const AllocationScope c;
    Eigen::MatrixXf m(100, 100);
    auto* v = new std::vector<int>(10);
    delete v;
    seen = c.count();
    m(0, 0) = 1.0F;
  }
  EXPECT_GE(seen, 3);
}

// One MlpUpdate-style step plus every distribution and normaliser call the
// RL algorithms make per update.
TEST(AllocTest, SteadyStateUpdateAllocatesNothing) {
  if (!AllocationCountingAvailable()) GTEST_SKIP() << kAllocationCountingUnavailable;
  const MlpSpec spec{64, {256, 256, 256}, 2, Activation::kTanh, Activation::kIdentity};
  Mlp net(spec);
  Mlp target(spec);
  core::RandomStream rng(1);
  InitMlp(net, MlpInit::PpoPolicy(), rng);
  target.params() = net.params();
  Adam adam(net.num_params(), {});
  const int batch = 256;
  Eigen::MatrixXf x(64, batch);
  for (Eigen::Index j = 0; j < batch; ++j) {
    for (Eigen::Index i = 0; i < 64; ++i) x(i, j) = static_cast<float>(rng.Normal());
  }
  const Eigen::MatrixXf y = Eigen::MatrixXf::Random(2, batch);
  MlpWorkspace ws;
  MlpWorkspace ws1;
  Eigen::MatrixXf dout(2, batch);
  Eigen::VectorXf obs1 = x.col(0);

  Eigen::VectorXf log_std = Eigen::VectorXf::Constant(2, -0.5F);
  Eigen::VectorXf dlog_std = Eigen::VectorXf::Zero(2);
  Eigen::MatrixXf actions, dmean, eps, u, sq_a, sq_dmean, sq_dls, logp_m, probs, dlogits;
  Eigen::RowVectorXf logp, w = Eigen::RowVectorXf::Constant(batch, 1.0F / batch), ent;
  std::vector<int32_t> disc(batch);
  RunningMeanStd rms(64);
  Eigen::MatrixXf xn;

  auto step = [&] {
    rms.Update(x);
    rms.Normalize(x, &xn);
    const Eigen::MatrixXf& out = net.Forward(xn, ws);
    dout.noalias() = (out - y) * (2.0F / batch);
    net.Backward(dout, ws, ParamGrad::kOverwrite, /*want_input_grad=*/true);
    ClipGradNorm<float>({AsSpan(net.grads()), AsSpan(dlog_std)}, 0.5);
    adam.Step(net.params(), net.grads());
    PolyakUpdate<float>(net.params(), target.params(), 0.005);
    net.Forward(obs1, ws1);  // single-observation inference

    DiagGaussian::Sample(out, log_std, rng, &actions);
    DiagGaussian::LogProb(out, log_std, actions, &logp);
    DiagGaussian::LogProbBackward(out, log_std, actions, w, &dmean, &dlog_std);
    SquashedGaussian::Sample(out, out, rng, &eps, &u, &sq_a, &logp);
    SquashedGaussian::Backward(out, eps, sq_a, out, w, &sq_dmean, &sq_dls);
    Categorical::LogSoftmax(out, &logp_m, &probs);
    Categorical::Sample(probs, rng, disc);
    Categorical::LogProb(logp_m, disc, &logp);
    Categorical::Entropy(logp_m, &ent);
    Categorical::Backward(logp_m, disc, w, w, &dlogits);
    EpsilonGreedy::Select<float>(out, 0.1, rng, disc);
  };
  step();  // warm-up sizes every buffer
  const AllocationScope c;
  for (int i = 0; i < 5; ++i) step();
  EXPECT_EQ(c.count(), 0);
}

}  // namespace
}  // namespace cosafe::nn
