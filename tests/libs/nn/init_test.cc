// Initialisers: orthogonality with gains, variance of Xavier/He, SB3 PPO
// presets, determinism given the seed.
#include "libs/nn/init.h"

#include <cmath>

#include "gtest/gtest.h"

namespace cosafe::nn {
namespace {

TEST(InitTest, OrthogonalRowsOrColumnsScaledByGain) {
  core::RandomStream rng(1);
  for (auto [rows, cols] : {std::pair{8, 8}, std::pair{4, 16}, std::pair{16, 4}, std::pair{1, 5}}) {
    Eigen::MatrixXd w(rows, cols);
    const double gain = 1.7;
    InitOrthogonal<double>(w, gain, rng);
    // The short side is orthonormal times the gain.
    const Eigen::MatrixXd gram = rows <= cols ? Eigen::MatrixXd(w * w.transpose())
                                              : Eigen::MatrixXd(w.transpose() * w);
    const Eigen::MatrixXd expected =
        gain * gain * Eigen::MatrixXd::Identity(gram.rows(), gram.cols());
    EXPECT_LT((gram - expected).cwiseAbs().maxCoeff(), 1e-12) << rows << "x" << cols;
  }
  Eigen::MatrixXf wf(64, 256);
  InitOrthogonal<float>(wf, std::sqrt(2.0), rng);
  const Eigen::MatrixXf gram = wf * wf.transpose();
  EXPECT_LT((gram - 2.0F * Eigen::MatrixXf::Identity(64, 64)).cwiseAbs().maxCoeff(), 1e-4F);
}

TEST(InitTest, XavierAndHeHaveTheirVariance) {
  core::RandomStream rng(2);
  Eigen::MatrixXd w(200, 300);
  InitXavierUniform<double>(w, 1.0, rng);
  // U(-a, a), a = sqrt(6 / 500): variance a^2 / 3 = 2 / 500.
  EXPECT_NEAR((w.array().square()).mean(), 2.0 / 500, 2e-4);
  EXPECT_LE(w.cwiseAbs().maxCoeff(), std::sqrt(6.0 / 500));
  InitHeNormal<double>(w, std::sqrt(2.0), rng);
  EXPECT_NEAR((w.array().square()).mean(), 2.0 / 300, 2e-4);
  InitHeUniform<double>(w, std::sqrt(2.0), rng);
  EXPECT_NEAR((w.array().square()).mean(), 2.0 / 300, 2e-4);
}

TEST(InitTest, PpoPresetAndDeterminism) {
  MlpSpec spec{6, {32, 32}, 2, Activation::kTanh, Activation::kIdentity};
  Mlp a(spec), b(spec);
  core::RandomStream r1 = core::RandomStream::ForStream(77, 3);
  core::RandomStream r2 = core::RandomStream::ForStream(77, 3);
  InitMlp(a, MlpInit::PpoPolicy(), r1);
  InitMlp(b, MlpInit::PpoPolicy(), r2);
  EXPECT_EQ(a.params(), b.params());
  // Output layer 2x32 with gain 0.01: W W^T = 1e-4 I.
  const Eigen::MatrixXf w = a.weight(2);
  EXPECT_LT((w * w.transpose() - 1e-4F * Eigen::MatrixXf::Identity(2, 2)).cwiseAbs().maxCoeff(),
            1e-8F);
  const Eigen::MatrixXf h = a.weight(1);
  EXPECT_LT((h * h.transpose() - 2.0F * Eigen::MatrixXf::Identity(32, 32)).cwiseAbs().maxCoeff(),
            1e-4F);
  EXPECT_EQ(a.bias(0).cwiseAbs().maxCoeff(), 0.0F);

  Mlp t(spec);
  InitMlp(t, MlpInit::TorchDefault(), r1);
  EXPECT_LE(t.weight(0).cwiseAbs().maxCoeff(), 1.0F / std::sqrt(6.0F));
  EXPECT_GT(t.bias(0).cwiseAbs().maxCoeff(), 0.0F);
}

}  // namespace
}  // namespace cosafe::nn
