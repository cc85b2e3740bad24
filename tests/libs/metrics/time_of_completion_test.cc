#include "libs/metrics/time_of_completion.h"

#include <limits>
#include <optional>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace cosafe::metrics {
namespace {

using ::testing::HasSubstr;

TEST(TimeOfCompletionTest, FirstEntryCounts) {
  // Distances to the goal (2, 0): 2, 1, 0.4, 0.6, 0.1 -> first < 0.5 at k = 2.
  Eigen::Matrix2Xd t(2, 5);
  t << 0, 1, 1.6, 1.4, 1.9,  //
      0, 0, 0, 0, 0;
  const Eigen::Vector2d goal(2, 0);
  EXPECT_EQ(*FirstGoalIndex(t, goal, 0.5), std::optional<int64_t>(2));
  // ToC = 2 steps × 0.05 s = 0.1 s (leaving the disc afterwards does not matter).
  EXPECT_DOUBLE_EQ(TimeOfCompletion(t, goal, 0.5, 0.05)->value(), 0.1);
  // A tighter radius: only k = 4 (distance 0.1) qualifies -> 0.2 s.
  EXPECT_DOUBLE_EQ(TimeOfCompletion(t, goal, 0.2, 0.05)->value(), 0.2);
}

TEST(TimeOfCompletionTest, BoundaryIsNotReachedAndStartCanCount) {
  Eigen::Matrix2Xd t(2, 2);
  t << 0, 0.5,  //
      0, 0;
  // Strict inequality: distance exactly 0.5 from (1, 0) is not inside.
  EXPECT_FALSE(TimeOfCompletion(t, Eigen::Vector2d(1, 0), 0.5, 0.05)->has_value());
  // Starting inside the disc: ToC = 0.
  EXPECT_DOUBLE_EQ(TimeOfCompletion(t, Eigen::Vector2d(0.1, 0), 0.5, 0.05)->value(), 0.0);
}

TEST(TimeOfCompletionTest, NeverReachedIsNullopt) {
  Eigen::Matrix2Xd t = Eigen::Matrix2Xd::Zero(2, 10);
  EXPECT_FALSE(TimeOfCompletion(t, Eigen::Vector2d(5, 5), 0.5, 0.05)->has_value());
  EXPECT_FALSE(FirstGoalIndex(Eigen::Matrix2Xd(2, 0), Eigen::Vector2d(0, 0), 0.5)->has_value());
}

TEST(TimeOfCompletionTest, RejectsBadArguments) {
  Eigen::Matrix2Xd t = Eigen::Matrix2Xd::Zero(2, 3);
  absl::StatusOr<std::optional<double>> r = TimeOfCompletion(t, Eigen::Vector2d(1, 1), 0.0, 0.05);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr("radius"));
  r = TimeOfCompletion(t, Eigen::Vector2d(1, 1), 0.5, -1.0);
  EXPECT_THAT(r.status().message(), HasSubstr("dt"));
  t(0, 1) = std::numeric_limits<double>::quiet_NaN();
  r = TimeOfCompletion(t, Eigen::Vector2d(1, 1), 0.5, 0.05);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(TimeOfCompletionTest, TotalCountsUnreachedAsGiven) {
  const std::vector<std::optional<double>> times = {1.5, std::nullopt, 2.25};
  // 1.5 + 20 (unreached = 400 steps × 0.05 s) + 2.25 = 23.75
  EXPECT_DOUBLE_EQ(*TotalTimeOfCompletion(times, 20.0), 23.75);
  EXPECT_FALSE(TotalTimeOfCompletion(times, -1.0).ok());
  const std::vector<std::optional<double>> bad = {-0.5};
  EXPECT_FALSE(TotalTimeOfCompletion(bad, 20.0).ok());
}

}  // namespace
}  // namespace cosafe::metrics
