#include "libs/safety/decay_rate_estimator.h"

#include <limits>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/core/random.h"

namespace cosafe::safety {
namespace {

using ::testing::HasSubstr;

class DecayRateRecovery : public ::testing::TestWithParam<double> {};

TEST_P(DecayRateRecovery, RecoversAlphaFromNoisyPairs) {
  const double alpha = GetParam();
  core::RandomStream rng(1234);
  auto est = DecayRateEstimator::Create({}).value();
  for (int k = 0; k < 400; ++k) {
    const double h = rng.Uniform(0.2, 4.0);
    est.AddPair(h, (1.0 - alpha) * h + rng.Normal(0.0, 0.05));
  }
  EXPECT_NEAR(est.Estimate(), alpha, 0.01);
  EXPECT_EQ(est.num_pairs(), 400);
}

TEST_P(DecayRateRecovery, RecoversAlphaFromNoisySequences) {
  const double alpha = GetParam();
  core::RandomStream rng(99);
  auto est = DecayRateEstimator::Create({}).value();
  // Several episodes of an active constraint, h decaying toward 0 with noise.
  for (int episode = 0; episode < 20; ++episode) {
    double h = rng.Uniform(2.0, 6.0);
    for (int k = 0; k < 15; ++k) {
      est.Observe(h);
      h = (1.0 - alpha) * h + rng.Normal(0.0, 0.02);
    }
    est.EndSequence();
  }
  EXPECT_NEAR(est.Estimate(), alpha, 0.02);
}

INSTANTIATE_TEST_SUITE_P(Alphas, DecayRateRecovery, ::testing::Values(0.3, 0.7));

TEST(DecayRateEstimatorTest, BatchFormAndPrior) {
  const std::vector<double> h = {4.0, 2.0, 1.0, 0.5};
  DecayRateEstimatorOptions o;
  o.ridge = 0.0;
  EXPECT_NEAR(EstimateDecayRate(h, o).value(), 0.5, 1e-12);
  o.ridge = 1e6;
  o.prior_alpha = 0.9;
  EXPECT_NEAR(EstimateDecayRate(h, o).value(), 0.9, 1e-4);
  // No data: the prior. Clamped to [0, 1] for a growing h.
  auto est = DecayRateEstimator::Create(o).value();
  EXPECT_EQ(est.Estimate(), 0.9);
  o.ridge = 0.0;
  const std::vector<double> growing = {1.0, 2.0, 4.0};
  EXPECT_EQ(EstimateDecayRate(growing, o).value(), 0.0);
  const std::vector<double> flips = {1.0, -1.0, 1.0};
  EXPECT_EQ(EstimateDecayRate(flips, o).value(), 1.0);
}

TEST(DecayRateEstimatorTest, ForgettingTracksAChange) {
  DecayRateEstimatorOptions o;
  o.forgetting = 0.9;
  auto est = DecayRateEstimator::Create(o).value();
  for (int k = 0; k < 200; ++k) est.AddPair(1.0, 0.8);  // alpha 0.2
  for (int k = 0; k < 100; ++k) est.AddPair(1.0, 0.4);  // alpha 0.6
  EXPECT_NEAR(est.Estimate(), 0.6, 1e-3);
  o.forgetting = 1.0;
  auto flat = DecayRateEstimator::Create(o).value();
  for (int k = 0; k < 200; ++k) flat.AddPair(1.0, 0.8);
  for (int k = 0; k < 100; ++k) flat.AddPair(1.0, 0.4);
  EXPECT_NEAR(flat.Estimate(), (200 * 0.2 + 100 * 0.6) / 300.0, 1e-3);
  flat.Reset();
  EXPECT_EQ(flat.num_pairs(), 0);
  EXPECT_EQ(flat.Estimate(), o.prior_alpha);
}

TEST(DecayRateEstimatorTest, BadOptionsRejected) {
  const auto message = [](DecayRateEstimatorOptions o) {
    return std::string(DecayRateEstimator::Create(o).status().message());
  };
  DecayRateEstimatorOptions o;
  o.ridge = -1.0;
  EXPECT_THAT(message(o), HasSubstr("ridge"));
  o = {};
  o.prior_alpha = 1.5;
  EXPECT_THAT(message(o), HasSubstr("prior_alpha"));
  o = {};
  o.forgetting = 0.0;
  EXPECT_THAT(message(o), HasSubstr("forgetting"));
  o.forgetting = 1.1;
  EXPECT_THAT(message(o), HasSubstr("forgetting"));
  o.forgetting = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(message(o), HasSubstr("forgetting"));
  const std::vector<double> bad = {1.0, std::numeric_limits<double>::infinity()};
  EXPECT_THAT(std::string(EstimateDecayRate(bad, {}).status().message()), HasSubstr("h[1]"));
}

}  // namespace
}  // namespace cosafe::safety
