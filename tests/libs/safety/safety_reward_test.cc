#include "libs/safety/safety_reward.h"

#include <cmath>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/core/random.h"

namespace cosafe::safety {
namespace {

using ::testing::HasSubstr;

TEST(SafetyRewardTest, ThreeCasesByHand) {
  EXPECT_EQ(SafetyReward(false, false, 0.7, 5, 0.9), 0.7);
  EXPECT_NEAR(SafetyReward(false, true, 0.7, 0, 0.9), -10.0, 1e-12);
  EXPECT_NEAR(SafetyReward(false, true, 0.7, 2, 0.9), -1.0 / (0.81 * 0.1), 1e-9);
  EXPECT_EQ(SafetyReward(true, true, 0.7, 3, 0.9), -1.0);
  EXPECT_EQ(SafetyReward(true, false, 0.7, 3, 0.9), -1.0);
}

TEST(SafetyRewardTest, Lx) {
  const std::vector<double> d = {0.5, 1.5, 0.25};
  EXPECT_NEAR(SafetyLx(d, 2.0), 0.125, 1e-15);
  const std::vector<double> on_boundary = {0.0, 1.0};
  EXPECT_EQ(SafetyLx(on_boundary, 2.0), 0.0);
  const std::vector<double> deep = {3.0};
  EXPECT_EQ(SafetyLx(deep, 2.0), 1.0);
  const std::vector<double> past = {-0.5, 1.0};
  EXPECT_EQ(SafetyLx(past, 2.0), 0.0);
}

TEST(SafetyRewardTest, Bounds) {
  const SafetyRewardOptions o{0.9, 10};
  EXPECT_NEAR(SafeValueUpperBound(o), (1 - std::pow(0.9, 11)) / 0.1, 1e-12);
  EXPECT_NEAR(IrrecoverableValueLowerBound(o), -19.0, 1e-12);
  EXPECT_NEAR(UnsafeValue(o), -(1 - std::pow(0.9, 11)) / 0.1, 1e-12);
  EXPECT_LT(IrrecoverableValueLowerBound(o), UnsafeValue(o));
}

TEST(SafetyRewardTest, OptionsValidated) {
  EXPECT_TRUE(ValidateSafetyRewardOptions({}).ok());
  EXPECT_THAT(ValidateSafetyRewardOptions({1.0, 10}).message(), HasSubstr("gamma"));
  EXPECT_THAT(ValidateSafetyRewardOptions({0.0, 10}).message(), HasSubstr("gamma"));
  EXPECT_THAT(ValidateSafetyRewardOptions({0.9, 0}).message(), HasSubstr("horizon"));
}

// §3.4.2 numerically: the discounted return of r_safe over random
// trajectories t = 0..T lies in (0, upper] when it stays safe, and in
// [-(1+gamma)/(1-gamma), 0) when it enters X_unsafe (whether the episode
// ends there or continues with -1 per step inside).
TEST(SafetyRewardTest, DiscountedReturnsRespectTheValueBounds) {
  core::RandomStream rng(5);
  for (double gamma : {0.5, 0.9, 0.99}) {
    for (int horizon : {1, 10, 200}) {
      const SafetyRewardOptions o{gamma, horizon};
      for (int trial = 0; trial < 200; ++trial) {
        // Safe for the whole episode.
        double ret = 0.0;
        for (int t = 0; t <= horizon; ++t) {
          const double l = trial == 0 ? 1.0 : rng.Uniform(1e-3, 1.0);
          ret += std::pow(gamma, t) * SafetyReward(false, false, l, t, gamma);
        }
        EXPECT_GT(ret, 0.0);
        EXPECT_LE(ret, SafeValueUpperBound(o) * (1 + 1e-12));
        // Enters the unsafe set at step k (x_k safe, x_{k+1} unsafe).
        const int k = static_cast<int>(rng.UniformInt(static_cast<uint64_t>(horizon) + 1));
        const bool continues = rng.Bernoulli(0.5);
        double bad = 0.0;
        for (int t = 0; t <= horizon; ++t) {
          double r;
          if (t < k) {
            r = SafetyReward(false, false, trial == 0 ? 1.0 : rng.Uniform(1e-3, 1.0), t, gamma);
          } else if (t == k) {
            r = SafetyReward(false, true, 0.5, t, gamma);
          } else if (continues) {
            r = SafetyReward(true, true, 0.0, t, gamma);
          } else {
            break;
          }
          bad += std::pow(gamma, t) * r;
        }
        EXPECT_LT(bad, 0.0) << gamma << " " << horizon << " " << k;
        EXPECT_GE(bad, IrrecoverableValueLowerBound(o) * (1 + 1e-12));
      }
    }
  }
}

}  // namespace
}  // namespace cosafe::safety
