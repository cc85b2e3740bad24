#include "libs/safety/limb_command_filter.h"

#include <cmath>
#include <random>

#include "gtest/gtest.h"
#include "tests/libs/safety/limb_test_critic.h"

namespace cosafe::safety {
namespace {

TEST(LimbControl, MoveDutiesHeatTheTwoCoilsOfTheQuadrant) {
  // [up, down, left, right]; Fig. 3.6: u1 up+right, u2 up+left, u3 down+left, u4 down+right.
  EXPECT_EQ(MoveDuties(0, 1.0), (CoilDuty{1, 0, 0, 1}));
  EXPECT_EQ(MoveDuties(1, 0.5), (CoilDuty{0.5, 0, 0.5, 0}));
  EXPECT_EQ(MoveDuties(2, 1.0), (CoilDuty{0, 1, 1, 0}));
  EXPECT_EQ(MoveDuties(3, 1.0), (CoilDuty{0, 1, 0, 1}));
  EXPECT_EQ(MoveDuties(4, 1.0), (CoilDuty{}));
  for (int m = 0; m < 4; ++m) EXPECT_EQ(QuadrantOf(MoveDuties(m, 0.7)), m);
  EXPECT_EQ(QuadrantOf(CoilDuty{}), -1);
  EXPECT_EQ(QuadrantOf(CoilDuty{0.2, 0.0, 0.9, 0.1}), 1);  // mostly left, some up
}

TEST(ThetaRateEstimator, ExactOnALineAndMatchesLeastSquaresOnNoise) {
  ThetaRateEstimator est(5);
  std::array<double, 2> r{};
  for (int k = 0; k < 10; ++k) r = est.Add(20.0 * k, 3.0 + 0.4 * k, -1.0 - 0.1 * k);
  EXPECT_NEAR(r[0], 0.4 / 0.020, 1e-9);  // deg per 20 ms -> deg/s
  EXPECT_NEAR(r[1], -0.1 / 0.020, 1e-9);

  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0.0, 0.3);
  ThetaRateEstimator noisy(5);
  std::vector<double> t, x;
  for (int k = 0; k < 40; ++k) {
    t.push_back(20.0 * k + (k % 3));  // uneven device clock
    x.push_back(10.0 * std::sin(0.05 * k) + noise(rng));
    r = noisy.Add(t.back(), x.back(), 0.0);
    if (k >= 4) {
      // Independent check: the raw-sums form of the least-squares slope
      // over the last five samples (the estimator centres the data).
      double st = 0, sx = 0, stt = 0, stx = 0;
      for (int i = 0; i < 5; ++i) {
        const double ti = t[static_cast<size_t>(k - i)] / 1000.0, xi = x[static_cast<size_t>(k - i)];
        st += ti;
        sx += xi;
        stt += ti * ti;
        stx += ti * xi;
      }
      const double slope = (5 * stx - st * sx) / (5 * stt - st * st);
      EXPECT_NEAR(r[0], slope, 1e-4 * (1.0 + std::abs(slope))) << "sample " << k;
    }
  }
  // A device clock that restarts (reset) restarts the fit.
  r = noisy.Add(0.0, 1.0, 1.0);
  EXPECT_EQ(r[0], 0.0);
}

TEST(LimbCommandFilter, Eq35PassesSafeMovesAndReplacesUnsafeOnes) {
  testing::AnalyticLimbCritic critic(20.0, 5.0);
  LimbFilterOptions o;
  o.eps2 = 0.0;
  o.max_duty = 0.9;
  LimbCommandFilter filter(&critic, o);
  LimbNominal u1;
  u1.move = 0;
  // Near the origin u1 keeps ||theta + 5 dir|| = 5 < 20: passes, capped at 0.9.
  LimbDecision d = filter.Decide(Eigen::Vector4d(0, 0, 0, 0), u1, false);
  EXPECT_TRUE(d.filtered);
  EXPECT_FALSE(d.intervened);
  EXPECT_EQ(d.applied_move, 0);
  EXPECT_EQ(d.applied, (CoilDuty{0.9, 0, 0, 0.9}));
  EXPECT_NEAR(d.q, 15.0, 1e-12);
  // At theta = (14, 14) u1 gives 20 - (19.8 + 5) < 0: replaced by u3 (back to the origin).
  d = filter.Decide(Eigen::Vector4d(14, 14, 0, 0), u1, false);
  EXPECT_TRUE(d.intervened);
  EXPECT_EQ(d.applied_move, 2);
  EXPECT_EQ(d.applied, (CoilDuty{0, 0.9, 0.9, 0}));
  EXPECT_LT(d.q, 0.0);
  EXPECT_GT(d.v, d.q);
  // The same with a larger eps2: even the origin's u1 (Q = 15) is replaced.
  filter.set_eps2(16.0);
  d = filter.Decide(Eigen::Vector4d(0, 0, 0, 0), u1, false);
  EXPECT_TRUE(d.intervened);
  // Bypass (unfiltered sequence) applies the move as is.
  d = filter.Decide(Eigen::Vector4d(14, 14, 0, 0), u1, true);
  EXPECT_FALSE(d.filtered);
  EXPECT_EQ(d.applied_move, 0);
}

TEST(LimbCommandFilter, RawDutiesAreJudgedAsTheirQuadrantAndAllOffAlwaysPasses) {
  testing::AnalyticLimbCritic critic(20.0, 5.0);
  LimbCommandFilter filter(&critic, LimbFilterOptions{});
  LimbNominal raw;
  raw.duty = {0.3, 0.0, 0.0, 1.0};  // up + right: judged as u1, applied capped
  LimbDecision d = filter.Decide(Eigen::Vector4d(0, 0, 0, 0), raw, false);
  EXPECT_EQ(d.nominal_move, 0);
  EXPECT_FALSE(d.intervened);
  EXPECT_EQ(d.applied_move, -1);
  EXPECT_EQ(d.applied, (CoilDuty{0.3, 0, 0, 0.9}));
  d = filter.Decide(Eigen::Vector4d(14, 14, 0, 0), raw, false);
  EXPECT_TRUE(d.intervened);
  EXPECT_EQ(d.applied_move, 2);
  LimbNominal off;
  off.duty = {0, 0, 0, 0};
  d = filter.Decide(Eigen::Vector4d(29, 0, 0, 0), off, false);
  EXPECT_FALSE(d.filtered);
  EXPECT_EQ(d.applied, (CoilDuty{}));
}

TEST(LimbCommandFilter, WithoutACriticOnlyAllOffPasses) {
  LimbCommandFilter filter(nullptr, LimbFilterOptions{});
  LimbNominal u1;
  u1.move = 0;
  const LimbDecision d = filter.Decide(Eigen::Vector4d(0, 0, 0, 0), u1, false);
  EXPECT_TRUE(d.no_critic);
  EXPECT_EQ(d.applied, (CoilDuty{}));
}

TEST(LimbFilterOptions, RejectsOutOfRangeFieldsByName) {
  LimbFilterOptions o;
  o.max_duty = 1.5;
  EXPECT_NE(ValidateLimbFilterOptions(o).message().find("max_duty"), std::string::npos);
  o = {};
  o.discrete_duty = std::nan("");
  EXPECT_NE(ValidateLimbFilterOptions(o).message().find("discrete_duty"), std::string::npos);
  o = {};
  o.eps2 = INFINITY;
  EXPECT_NE(ValidateLimbFilterOptions(o).message().find("eps2"), std::string::npos);
  EXPECT_TRUE(ValidateLimbFilterOptions(LimbFilterOptions{}).ok());
}

}  // namespace
}  // namespace cosafe::safety
