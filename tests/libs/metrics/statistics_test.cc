#include "libs/metrics/statistics.h"

#include <cmath>
#include <limits>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace cosafe::metrics {
namespace {

TEST(StatisticsTest, MeanAndSampleStdHandValues) {
  // 2, 4, 4, 4, 5, 5, 7, 9: mean 5, squared deviations sum 32,
  // sample variance 32 / 7, std = sqrt(32/7) = 2.1380899352994 (population would be 2).
  const std::vector<double> v = {2, 4, 4, 4, 5, 5, 7, 9};
  const MeanStd s = *MeanAndStd(v);
  EXPECT_DOUBLE_EQ(s.mean, 5.0);
  EXPECT_NEAR(s.std, 2.1380899352994, 1e-12);
  EXPECT_EQ(s.count, 8);
}

TEST(StatisticsTest, SingleValueHasZeroStd) {
  const std::vector<double> v = {3.5};
  const MeanStd s = *MeanAndStd(v);
  EXPECT_EQ(s.mean, 3.5);
  EXPECT_EQ(s.std, 0.0);
}

TEST(StatisticsTest, RejectsEmptyAndNonFinite) {
  EXPECT_EQ(MeanAndStd(std::vector<double>{}).status().code(),
            absl::StatusCode::kInvalidArgument);
  const std::vector<double> v = {1.0, std::numeric_limits<double>::infinity()};
  EXPECT_THAT(MeanAndStd(v).status().message(), ::testing::HasSubstr("values[1]"));
  EXPECT_FALSE(MeanStdOverSeeds({}).ok());
  EXPECT_THAT(MeanStdOverSeeds({{1.0}, {}}).status().message(), ::testing::HasSubstr("seed 1"));
}

TEST(StatisticsTest, OverSeedsAveragesPerSeedFirst) {
  // Seed means: (1+3)/2 = 2, 4, (6+6+9)/3 = 7 -> mean 13/3 = 4.3333333,
  // deviations -2.3333, -0.3333, 2.6667, squares sum 5.4444+0.1111+7.1111 = 12.6667,
  // sample variance 6.3333, std 2.5166114784236.
  const MeanStd s = *MeanStdOverSeeds({{1, 3}, {4}, {6, 6, 9}});
  EXPECT_NEAR(s.mean, 13.0 / 3.0, 1e-12);
  EXPECT_NEAR(s.std, 2.5166114784236, 1e-12);
  EXPECT_EQ(s.count, 3);
}

TEST(StatisticsTest, Format) {
  EXPECT_EQ(FormatMeanStd({46.376, 20.3712, 10}), "46.38 \xC2\xB1 20.37");
  EXPECT_EQ(FormatMeanStd({1.0, 0.0, 1}, 3), "1.000 \xC2\xB1 0.000");
}

TEST(StatisticsTest, RunningStatsMatchesBatchAndTracksExtremes) {
  RunningStats r;
  EXPECT_EQ(r.std(), 0.0);
  for (double x : {2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0}) r.Add(x);
  EXPECT_DOUBLE_EQ(r.mean(), 5.0);
  EXPECT_NEAR(r.std(), 2.1380899352994, 1e-12);
  EXPECT_EQ(r.min(), 2.0);
  EXPECT_EQ(r.max(), 9.0);
  // Large offset: Welford stays accurate where sum-of-squares would not.
  RunningStats big;
  for (double x : {1e9 + 1, 1e9 + 2, 1e9 + 3}) big.Add(x);
  EXPECT_NEAR(big.std(), 1.0, 1e-6);
}

TEST(StatisticsTest, EpisodeReturnTracker) {
  EpisodeReturnTracker tracker(2);
  // env 0: 1 + 2 (ends) then 5 (ends); env 1: 0.5 + 0.5 + 0.5 (ends).
  tracker.Add(0, 1.0, false);
  tracker.Add(1, 0.5, false);
  tracker.Add(0, 2.0, true);
  tracker.Add(1, 0.5, false);
  tracker.Add(0, 5.0, true);
  tracker.Add(1, 0.5, true);
  EXPECT_EQ(tracker.returns(), (std::vector<double>{3.0, 5.0, 1.5}));
  EXPECT_EQ(tracker.lengths(), (std::vector<int64_t>{2, 1, 3}));
  // mean 9.5 / 3 = 3.1666667
  EXPECT_NEAR(tracker.ReturnStats().mean(), 9.5 / 3.0, 1e-12);
  tracker.ClearFinished();
  EXPECT_TRUE(tracker.returns().empty());
}

}  // namespace
}  // namespace cosafe::metrics
