#include "libs/metrics/safety_rate.h"

#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace cosafe::metrics {
namespace {

TEST(SafetyRateTest, HandCase) {
  const std::vector<EpisodeSafety> episodes = {
      {200, false},  // safe
      {200, true},   // violated (e.g. with terminate_on_unsafe off)
      {37, true},    // terminated on entering the unsafe set
      {200, false},  // safe
      {150, false},  // cut short without violation: not "reaching T"
  };
  // 2 safe of 5.
  EXPECT_DOUBLE_EQ(*SafetyRate(episodes, 200), 0.4);
  EXPECT_TRUE(EpisodeIsSafe(episodes[0], 200));
  EXPECT_FALSE(EpisodeIsSafe(episodes[4], 200));
  // With T = 150 the last one also counts: 3 / 5.
  EXPECT_DOUBLE_EQ(*SafetyRate(episodes, 150), 0.6);
}

TEST(SafetyRateTest, RejectsEmptyAndBadT) {
  EXPECT_EQ(SafetyRate({}, 200).status().code(), absl::StatusCode::kInvalidArgument);
  const std::vector<EpisodeSafety> one = {{1, false}};
  EXPECT_THAT(SafetyRate(one, 0).status().message(), ::testing::HasSubstr("max_steps"));
}

TEST(SafetyRateTest, TrackerAccumulates) {
  EpisodeSafetyTracker tracker;
  for (int t = 0; t < 10; ++t) tracker.Record(t == 4);
  EXPECT_EQ(tracker.episode().length, 10);
  EXPECT_TRUE(tracker.episode().violated);
  tracker.Reset();
  tracker.Record(false);
  EXPECT_EQ(tracker.episode().length, 1);
  EXPECT_FALSE(tracker.episode().violated);
}

}  // namespace
}  // namespace cosafe::metrics
