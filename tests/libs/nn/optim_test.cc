// Adam against a hand-computed sequence; gradient clipping and Polyak
// averaging on hand values.
#include "libs/nn/optim.h"

#include <cmath>
#include <utility>

#include "gtest/gtest.h"

namespace cosafe::nn {
namespace {

TEST(AdamTest, MatchesHandComputedSequence) {
  // lr 0.1, beta1 0.9, beta2 0.999, eps 1e-8 (PyTorch semantics).
  AdamOptions opt;
  opt.lr = 0.1;
  AdamT<double> adam(3, opt);
  Eigen::VectorXd p(3);
  p << 1.0, -2.0, 0.5;
  Eigen::VectorXd g(3);

  // Step 1, g = (0.5, -1, 0): m = 0.1 g, v = 0.001 g^2; bias-corrected
  // m_hat = g, v_hat = g^2, so each moving entry moves by lr * sign(g)
  // (up to eps): p = (0.9, -1.9, 0.5). A zero gradient moves nothing.
  g << 0.5, -1.0, 0.0;
  adam.Step(p, g);
  EXPECT_NEAR(p(0), 0.9, 1e-8);
  EXPECT_NEAR(p(1), -1.9, 1e-8);
  EXPECT_EQ(p(2), 0.5);

  // Step 2, g = (-0.25, 2, 0.1); bc1 = 1 - 0.81 = 0.19, bc2 = 1 - 0.998001 = 0.001999.
  //  entry 0: m = 0.9*0.05 + 0.1*(-0.25) = 0.02; v = 0.999*0.00025 + 0.001*0.0625 = 0.00031225
  //           m_hat = 0.105263158, sqrt(v_hat) = sqrt(0.156203102) = 0.395225381
  //           p = 0.9 - 0.1*0.105263158/0.395225381 = 0.9 - 0.026633701 = 0.873366299
  //  entry 1: m = 0.9*(-0.1) + 0.1*2 = 0.11; v = 0.999*0.001 + 0.001*4 = 0.004999
  //           m_hat = 0.578947368, sqrt(v_hat) = sqrt(2.500750375) = 1.581376098
  //           p = -1.9 - 0.1*0.578947368/1.581376098 = -1.936610353
  //  entry 2: m = 0.01; v = 1e-5; m_hat = 0.052631579, sqrt(v_hat) = 0.070728380
  //           p = 0.5 - 0.074413672 = 0.425586328
  g << -0.25, 2.0, 0.1;
  adam.Step(p, g);
  EXPECT_NEAR(p(0), 0.873366299, 1e-8);
  EXPECT_NEAR(p(1), -1.936610353, 1e-8);
  EXPECT_NEAR(p(2), 0.425586328, 1e-8);

  // Step 3, g = (1, 1, -0.1); bc1 = 0.271, bc2 = 0.002997001.
  //  entry 0: m = 0.9*0.02 + 0.1 = 0.118; v = 0.999*0.00031225 + 0.001 = 0.00131193775
  //           p = 0.873366299 - 0.1*(0.118/0.271)/sqrt(0.00131193775/0.002997001)
  //             = 0.873366299 - 0.065811159 = 0.807555140
  g << 1.0, 1.0, -0.1;
  adam.Step(p, g);
  EXPECT_NEAR(p(0), 0.807555140, 1e-8);
  EXPECT_NEAR(p(1), -1.988534435, 1e-8);
  EXPECT_NEAR(p(2), 0.430104552, 1e-8);
  EXPECT_EQ(adam.step_count(), 3);
  EXPECT_NEAR(adam.first_moment()(0), 0.118, 1e-12);
  EXPECT_NEAR(adam.second_moment()(0), 0.00131193775, 1e-12);
}

TEST(AdamTest, FloatAgreesWithDouble) {
  AdamT<float> af(2, {});
  AdamT<double> ad(2, {});
  Eigen::VectorXf pf(2);
  pf << 0.3F, -0.7F;
  Eigen::VectorXd pd = pf.cast<double>();
  for (int t = 0; t < 20; ++t) {
    Eigen::VectorXd g(2);
    g << std::sin(t), std::cos(0.5 * t);
    af.Step(pf, g.cast<float>());
    ad.Step(pd, g);
  }
  EXPECT_NEAR(pf(0), pd(0), 1e-5);
  EXPECT_NEAR(pf(1), pd(1), 1e-5);
}

TEST(AdamTest, RejectsBadOptions) {
  AdamOptions o;
  o.beta1 = 1.0;
  EXPECT_FALSE(ValidateAdamOptions(o).ok());
  o = {};
  o.eps = 0.0;
  EXPECT_FALSE(ValidateAdamOptions(o).ok());
  o = {};
  o.lr = -1.0;
  EXPECT_FALSE(ValidateAdamOptions(o).ok());
  EXPECT_TRUE(ValidateAdamOptions({}).ok());
}

TEST(ClipGradNormTest, ClipsJointlyAndReturnsPreClipNorm) {
  // Joint norm of (3, 4) and (12) = sqrt(9 + 16 + 144) = 13.
  Eigen::VectorXf a(2);
  a << 3.0F, 4.0F;
  Eigen::VectorXf b(1);
  b << 12.0F;
  const double norm = ClipGradNorm<float>({AsSpan(a), AsSpan(b)}, 1.3);
  EXPECT_NEAR(norm, 13.0, 1e-6);
  // Scale 1.3 / (13 + 1e-6) ~= 0.1: (0.3, 0.4), (1.2).
  EXPECT_NEAR(a(0), 0.3, 1e-6);
  EXPECT_NEAR(a(1), 0.4, 1e-6);
  EXPECT_NEAR(b(0), 1.2, 1e-6);
  EXPECT_NEAR(GlobalNorm<float>({AsSpan(std::as_const(a)), AsSpan(std::as_const(b))}), 1.3, 1e-5);
}

TEST(ClipGradNormTest, LeavesSmallGradientsAlone) {
  Eigen::VectorXd g(2);
  g << 0.3, -0.4;  // norm 0.5
  EXPECT_NEAR(ClipGradNorm<double>(g, 0.5), 0.5, 1e-15);  // coef 0.5 / 0.500001 < 1: scaled
  EXPECT_NEAR(g(0), 0.3 * 0.5 / 0.500001, 1e-12);
  Eigen::VectorXd h(2);
  h << 0.3, -0.4;
  EXPECT_NEAR(ClipGradNorm<double>(h, 1.0), 0.5, 1e-15);
  EXPECT_EQ(h(0), 0.3);
  EXPECT_EQ(h(1), -0.4);
}

TEST(PolyakTest, HandValues) {
  Eigen::VectorXd online(3);
  online << 1.0, 2.0, -4.0;
  Eigen::VectorXd target(3);
  target << 0.0, 2.0, 4.0;
  PolyakUpdate<double>(online, target, 0.25);
  // 0.25 * online + 0.75 * target.
  EXPECT_DOUBLE_EQ(target(0), 0.25);
  EXPECT_DOUBLE_EQ(target(1), 2.0);
  EXPECT_DOUBLE_EQ(target(2), 2.0);
  PolyakUpdate<double>(online, target, 1.0);
  EXPECT_EQ(target, online);
}

}  // namespace
}  // namespace cosafe::nn
