// RunningMeanStd against a two-pass mean/variance over all data seen.
#include "libs/nn/normalizer.h"

#include <cmath>

#include "gtest/gtest.h"
#include "libs/core/random.h"

namespace cosafe::nn {
namespace {

TEST(RunningMeanStdTest, MatchesTwoPassStatisticsOverBatches) {
  core::RandomStream rng(5);
  const int dim = 3;
  Eigen::MatrixXf all(dim, 0);
  RunningMeanStd rms(dim);
  for (int batch : {1, 7, 64, 3, 100}) {
    Eigen::MatrixXf x(dim, batch);
    for (int j = 0; j < batch; ++j) {
      x(0, j) = static_cast<float>(rng.Normal(5.0, 2.0));
      x(1, j) = static_cast<float>(rng.Normal(-1.0, 0.1));
      x(2, j) = static_cast<float>(rng.Uniform(0.0, 10.0));
    }
    rms.Update(x);
    Eigen::MatrixXf grown(dim, all.cols() + batch);
    grown << all, x;
    all = grown;
  }
  const double n = static_cast<double>(all.cols());
  const double c0 = 1e-4;  // SB3 initial count, with prior mean 0, var 1
  const Eigen::MatrixXd ad = all.cast<double>();
  const Eigen::VectorXd sum = ad.rowwise().sum();
  const Eigen::VectorXd mean_data = sum / n;
  // The prior (mean 0, var 1, weight c0) merged with the data by the
  // parallel formula is exactly the two-pass statistic of the union.
  const Eigen::VectorXd mean = sum / (n + c0);
  Eigen::VectorXd m2 = Eigen::VectorXd::Zero(dim);
  for (Eigen::Index j = 0; j < ad.cols(); ++j) m2.array() += (ad.col(j) - mean_data).array().square();
  const Eigen::VectorXd var =
      (Eigen::VectorXd::Constant(dim, c0) + m2 + mean_data.cwiseAbs2() * (c0 * n / (c0 + n))) /
      (n + c0);
  EXPECT_NEAR(rms.count(), n + c0, 1e-9);
  for (int i = 0; i < dim; ++i) {
    EXPECT_NEAR(rms.mean()(i), mean(i), 1e-9 * std::max(1.0, std::abs(mean(i))));
    EXPECT_NEAR(rms.var()(i), var(i), 1e-9 * std::max(1.0, var(i)));
    // And against the plain data statistics, to which the prior adds ~1e-6.
    EXPECT_NEAR(rms.mean()(i), mean_data(i), 1e-4);
  }
}

TEST(RunningMeanStdTest, NormalizeClipsAndInverts) {
  NormalizerOptions opt;
  opt.clip = 2.0;
  RunningMeanStd rms(2, opt);
  Eigen::VectorXd mean(2), var(2);
  mean << 1.0, -2.0;
  var << 4.0, 0.25;
  ASSERT_TRUE(rms.SetState(mean, var, 10.0).ok());
  Eigen::MatrixXf x(2, 2);
  x << 3.0F, 100.0F, -2.25F, -2.0F;
  Eigen::MatrixXf y;
  rms.Normalize(x, &y);
  EXPECT_NEAR(y(0, 0), 1.0F, 1e-6F);   // (3 - 1) / 2
  EXPECT_NEAR(y(0, 1), 2.0F, 1e-6F);   // clipped
  EXPECT_NEAR(y(1, 0), -0.5F, 1e-6F);  // (-2.25 + 2) / 0.5
  EXPECT_NEAR(y(1, 1), 0.0F, 1e-6F);
  Eigen::MatrixXf z;
  rms.Unnormalize(y.col(0), &z);
  EXPECT_NEAR(z(0, 0), 3.0F, 1e-5F);
  rms.NormalizeInPlace(x);
  EXPECT_EQ(x, y);
  EXPECT_FALSE(rms.SetState(mean, -var, 1.0).ok());
  EXPECT_FALSE(rms.SetState(mean, var, 0.0).ok());
  EXPECT_FALSE(rms.SetState(Eigen::VectorXd::Zero(3), var, 1.0).ok());
}

}  // namespace
}  // namespace cosafe::nn
