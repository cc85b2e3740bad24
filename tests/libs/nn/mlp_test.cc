// MLP forward against a naive evaluation, and backward (parameter and input
// gradients) against central finite differences in double precision, for
// every activation, several shapes and batch sizes.
#include "libs/nn/mlp.h"

#include <cmath>
#include <cstring>
#include <tuple>

#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "libs/nn/init.h"
#include "libs/nn/optim.h"

namespace cosafe::nn {
namespace {

using MatD = Eigen::MatrixXd;

MatD RandomMatrix(Eigen::Index rows, Eigen::Index cols, core::RandomStream& rng) {
  MatD m(rows, cols);
  for (Eigen::Index j = 0; j < cols; ++j) {
    for (Eigen::Index i = 0; i < rows; ++i) m(i, j) = rng.Normal();
  }
  return m;
}

double Act(Activation a, double z) {
  switch (a) {
    case Activation::kIdentity:
      return z;
    case Activation::kTanh:
      return std::tanh(z);
    case Activation::kRelu:
      return z > 0 ? z : 0;
  }
  return 0;
}

// Reference forward with plain loops.
MatD NaiveForward(const MlpT<double>& net, const MatD& x) {
  MatD a = x;
  for (int l = 0; l < net.num_layers(); ++l) {
    MatD z(net.layer_out(l), a.cols());
    for (Eigen::Index b = 0; b < a.cols(); ++b) {
      for (int o = 0; o < net.layer_out(l); ++o) {
        double s = net.bias(l)(o);
        for (int i = 0; i < net.layer_in(l); ++i) s += net.weight(l)(o, i) * a(i, b);
        z(o, b) = Act(net.layer_activation(l), s);
      }
    }
    a = z;
  }
  return a;
}

// Loss = sum(C .* f(x)) for a fixed random C: d loss / d output = C.
double Loss(const MlpT<double>& net, const MatD& x, const MatD& c) {
  MlpWorkspaceT<double> ws;
  return (net.Forward(x, ws).array() * c.array()).sum();
}

struct Case {
  Activation hidden;
  Activation output;
  int in;
  std::vector<int> widths;
  int out;
  int batch;
};

class MlpGradientTest : public ::testing::TestWithParam<Case> {};

TEST_P(MlpGradientTest, MatchesCentralFiniteDifferences) {
  const Case& c = GetParam();
  MlpSpec spec{c.in, c.widths, c.out, c.hidden, c.output};
  MlpT<double> net(spec);
  core::RandomStream rng(1234);
  InitMlp(net, {InitScheme::kXavierUniform, 1.0, 1.0}, rng);
  // Non-zero biases so every bias gradient is exercised.
  for (int l = 0; l < net.num_layers(); ++l) {
    for (Eigen::Index i = 0; i < net.bias(l).size(); ++i) net.bias(l)(i) = 0.1 * rng.Normal();
  }
  const MatD x = RandomMatrix(c.in, c.batch, rng);
  const MatD cw = RandomMatrix(c.out, c.batch, rng);

  MlpWorkspaceT<double> ws;
  const MatD y = net.Forward(x, ws);
  EXPECT_LT((y - NaiveForward(net, x)).cwiseAbs().maxCoeff(), 1e-12);
  net.Backward(cw, ws, ParamGrad::kOverwrite, /*want_input_grad=*/true);
  const Eigen::VectorXd analytic = net.grads();
  const MatD input_grad = ws.input_grad();

  // ReLU kinks: a central difference straddling a kink would be off by
  // O(1). With h = 1e-6 and pre-activations of order 1 the chance per entry
  // is ~1e-6, and the seeds are fixed, so no entry is skipped.
  const double h = 1e-6;
  int checked = 0;
  for (Eigen::Index k = 0; k < net.num_params(); ++k) {
    const double saved = net.params()(k);
    net.params()(k) = saved + h;
    const double lp = Loss(net, x, cw);
    net.params()(k) = saved - h;
    const double lm = Loss(net, x, cw);
    net.params()(k) = saved;
    const double numeric = (lp - lm) / (2 * h);
    EXPECT_NEAR(analytic(k), numeric, 1e-6 * std::max(1.0, std::abs(numeric)))
        << "parameter " << k;
    ++checked;
  }
  EXPECT_EQ(checked, net.num_params());
  MatD xp = x;
  for (Eigen::Index j = 0; j < x.cols(); ++j) {
    for (Eigen::Index i = 0; i < x.rows(); ++i) {
      xp(i, j) = x(i, j) + h;
      const double lp = Loss(net, xp, cw);
      xp(i, j) = x(i, j) - h;
      const double lm = Loss(net, xp, cw);
      xp(i, j) = x(i, j);
      const double numeric = (lp - lm) / (2 * h);
      EXPECT_NEAR(input_grad(i, j), numeric, 1e-6 * std::max(1.0, std::abs(numeric)))
          << "input (" << i << ", " << j << ")";
    }
  }
}

INSTANTIATE_TEST_SUITE_P(
    Shapes, MlpGradientTest,
    ::testing::Values(Case{Activation::kTanh, Activation::kIdentity, 3, {5, 4}, 2, 1},
                      Case{Activation::kTanh, Activation::kTanh, 4, {6}, 3, 7},
                      Case{Activation::kRelu, Activation::kIdentity, 3, {8, 8}, 2, 5},
                      Case{Activation::kRelu, Activation::kRelu, 5, {7}, 4, 3},
                      Case{Activation::kIdentity, Activation::kIdentity, 4, {3, 5}, 2, 6},
                      Case{Activation::kIdentity, Activation::kTanh, 2, {}, 3, 4},
                      Case{Activation::kTanh, Activation::kIdentity, 6, {16, 16, 16}, 1, 9}));

TEST(MlpTest, LayoutIsWeightThenBiasPerLayer) {
  MlpSpec spec{3, {4}, 2, Activation::kTanh, Activation::kIdentity};
  Mlp net(spec);
  EXPECT_EQ(net.num_params(), 3 * 4 + 4 + 4 * 2 + 2);
  EXPECT_EQ(MlpParameterCount(spec), net.num_params());
  EXPECT_EQ(net.weight_offset(0), 0);
  EXPECT_EQ(net.bias_offset(0), 12);
  EXPECT_EQ(net.weight_offset(1), 16);
  EXPECT_EQ(net.bias_offset(1), 24);
  net.weight(0)(1, 2) = 7.0F;  // column-major: offset 2 * 4 + 1
  EXPECT_EQ(net.params()(9), 7.0F);
  net.bias(1)(1) = 3.0F;
  EXPECT_EQ(net.params()(25), 3.0F);
}

TEST(MlpTest, AccumulateAddsAndSkipLeavesGradsAlone) {
  MlpSpec spec{3, {4}, 2, Activation::kTanh, Activation::kIdentity};
  MlpT<double> net(spec);
  core::RandomStream rng(7);
  InitMlp(net, MlpInit{}, rng);
  const MatD x1 = RandomMatrix(3, 5, rng);
  const MatD x2 = RandomMatrix(3, 5, rng);
  const MatD g = RandomMatrix(2, 5, rng);
  MlpWorkspaceT<double> ws1;
  MlpWorkspaceT<double> ws2;
  net.Forward(x1, ws1);
  net.Forward(x2, ws2);  // two coexisting passes
  net.Backward(g, ws1, ParamGrad::kOverwrite);
  const Eigen::VectorXd g1 = net.grads();
  net.Backward(g, ws2, ParamGrad::kOverwrite);
  const Eigen::VectorXd g2 = net.grads();
  net.Backward(g, ws1, ParamGrad::kAccumulate);
  EXPECT_LT((net.grads() - (g1 + g2)).cwiseAbs().maxCoeff(), 1e-12);
  const Eigen::VectorXd before = net.grads();
  net.Backward(g, ws1, ParamGrad::kSkip, true);
  EXPECT_EQ(net.grads(), before);
  const MatD in_grad = ws1.input_grad();
  net.BackwardInputOnly(g, ws1);
  EXPECT_EQ(ws1.input_grad(), in_grad);
  EXPECT_GT(in_grad.cwiseAbs().maxCoeff(), 0.0);
}

TEST(MlpTest, FloatMatchesDouble) {
  MlpSpec spec{8, {32, 32}, 3, Activation::kTanh, Activation::kIdentity};
  MlpT<double> nd(spec);
  core::RandomStream rng(3);
  InitMlp(nd, MlpInit{}, rng);
  Mlp nf(spec);
  nf.params() = nd.params().cast<float>();
  const MatD x = RandomMatrix(8, 10, rng);
  MlpWorkspaceT<double> wd;
  MlpWorkspace wf;
  const MatD yd = nd.Forward(x, wd);
  const Eigen::MatrixXf yf = nf.Forward(x.cast<float>(), wf);
  EXPECT_LT((yf.cast<double>() - yd).cwiseAbs().maxCoeff(), 1e-5);
}

TEST(MlpTest, BlockOfColumnsBindsAsInput) {
  MlpSpec spec{4, {8}, 2, Activation::kRelu, Activation::kIdentity};
  Mlp net(spec);
  core::RandomStream rng(5);
  InitMlp(net, MlpInit{}, rng);
  Eigen::MatrixXf all = RandomMatrix(4, 10, rng).cast<float>();
  MlpWorkspace a;
  MlpWorkspace b;
  const Eigen::MatrixXf ya = net.Forward(all.middleCols(3, 4), a);
  const Eigen::MatrixXf sub = all.middleCols(3, 4);
  EXPECT_EQ(ya, net.Forward(sub, b));
}

// Same seed, same steps -> bit-identical parameters (one thread).
TEST(MlpTest, TrainingIsDeterministicGivenTheSeed) {
  auto train = [](uint64_t seed) {
    MlpSpec spec{5, {32, 32}, 2, Activation::kTanh, Activation::kIdentity};
    Mlp net(spec);
    core::RandomStream rng = core::RandomStream::ForStream(seed, 1);
    InitMlp(net, MlpInit::PpoValue(), rng);
    Adam adam(net.num_params(), {});
    MlpWorkspace ws;
    for (int step = 0; step < 10; ++step) {
      const Eigen::MatrixXf x = RandomMatrix(5, 16, rng).cast<float>();
      const Eigen::MatrixXf& y = net.Forward(x, ws);
      const Eigen::MatrixXf g = y / 16.0F;
      net.Backward(g, ws);
      ClipGradNorm<float>(net.grads(), 0.5);
      adam.Step(net.params(), net.grads());
    }
    return Eigen::VectorXf(net.params());
  };
  const Eigen::VectorXf a = train(2024);
  const Eigen::VectorXf b = train(2024);
  const Eigen::VectorXf c = train(2025);
  EXPECT_EQ(std::memcmp(a.data(), b.data(), sizeof(float) * static_cast<size_t>(a.size())), 0);
  EXPECT_NE(a, c);
}

TEST(MlpTest, CreateRejectsBadSpecs) {
  EXPECT_FALSE(Mlp::Create({0, {4}, 2}).ok());
  EXPECT_FALSE(Mlp::Create({3, {4, 0}, 2}).ok());
  EXPECT_FALSE(Mlp::Create({3, {4}, 0}).ok());
  const auto ok = Mlp::Create({3, {}, 2});
  ASSERT_TRUE(ok.ok());
  EXPECT_EQ(ok->num_layers(), 1);
  EXPECT_EQ(MlpSpecDebugString({64, {256, 256}, 2}), "64 -> [256, 256] tanh -> 2 identity");
  EXPECT_EQ(*ParseActivation("relu"), Activation::kRelu);
  EXPECT_FALSE(ParseActivation("gelu").ok());
}

}  // namespace
}  // namespace cosafe::nn
