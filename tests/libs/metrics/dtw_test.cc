#include "libs/metrics/dtw.h"

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cmath>
#include <cstdlib>
#include <functional>
#include <limits>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "tests/support/alloc_counter.h"

namespace cosafe::metrics {
namespace {

using ::testing::HasSubstr;

// Reference: the textbook recursion D(i, j) = c(i, j) + min(...), memoised,
// with the band |i - j| <= w applied literally (w < 0: none).
double NaiveDtw(const Eigen::Matrix2Xd& a, const Eigen::Matrix2Xd& b, int w) {
  const Eigen::Index n = a.cols();
  const Eigen::Index m = b.cols();
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> memo(static_cast<size_t>(n * m), -1.0);
  std::function<double(Eigen::Index, Eigen::Index)> d = [&](Eigen::Index i,
                                                            Eigen::Index j) -> double {
    if (i < 0 || j < 0) return inf;
    if (w >= 0 && std::abs(i - j) > w) return inf;
    double& slot = memo[static_cast<size_t>(i * m + j)];
    if (slot >= 0.0) return slot;
    const double cost = (a.col(i) - b.col(j)).norm();
    if (i == 0 && j == 0) return slot = cost;
    return slot = cost + std::min({d(i - 1, j), d(i, j - 1), d(i - 1, j - 1)});
  };
  return d(n - 1, m - 1);
}

Eigen::Matrix2Xd RandomTrajectory(core::RandomStream& rng, Eigen::Index n) {
  Eigen::Matrix2Xd t(2, n);
  for (Eigen::Index i = 0; i < n; ++i) t.col(i) << rng.Uniform(-2, 2), rng.Uniform(-2, 2);
  return t;
}

TEST(DtwTest, HandComputedEqualLength) {
  // a = (0,0) (1,0) (2,0); b = (0,1) (1,1) (2,1): the diagonal path costs
  // 1 + 1 + 1 = 3, and any other path adds a cell of cost >= sqrt(2).
  Eigen::Matrix2Xd a(2, 3);
  Eigen::Matrix2Xd b(2, 3);
  a << 0, 1, 2, 0, 0, 0;
  b << 0, 1, 2, 1, 1, 1;
  EXPECT_DOUBLE_EQ(*Dtw(a, b), 3.0);
  EXPECT_DOUBLE_EQ(*Dtw(a, b, DtwOptions{.window = 0}), 3.0);
}

TEST(DtwTest, HandComputedTimeShiftIsCheap) {
  // a = 0 0 1 2 (x only), b = 0 1 2: warping matches a's repeated 0 with b's
  // first 0 at cost 0, so DTW = 0 although the lengths differ.
  Eigen::Matrix2Xd a(2, 4);
  Eigen::Matrix2Xd b(2, 3);
  a << 0, 0, 1, 2, 0, 0, 0, 0;
  b << 0, 1, 2, 0, 0, 0;
  EXPECT_DOUBLE_EQ(*Dtw(a, b), 0.0);
  EXPECT_DOUBLE_EQ(*Dtw(b, a), 0.0);
}

TEST(DtwTest, HandComputedSinglePointAgainstLine) {
  // a = {(0,0)}, b = (3,4) (0,0) (6,8): the only path visits every b point:
  // 5 + 0 + 10 = 15.
  Eigen::Matrix2Xd a(2, 1);
  Eigen::Matrix2Xd b(2, 3);
  a << 0, 0;
  b << 3, 0, 6, 4, 0, 8;
  EXPECT_DOUBLE_EQ(*Dtw(a, b), 15.0);
}

TEST(DtwTest, HandComputedNonTrivialPath) {
  // 1-D values a = 0 2 4, b = 0 4 (y = 0).
  // Cost matrix |a_i - b_j|:   j=0 j=1
  //                     i=0:    0   4
  //                     i=1:    2   2
  //                     i=2:    4   0
  // D: D00=0, D01=4, D10=2, D11=2+min(4,2,0)=2, D20=6, D21=0+min(2,6,2)=2.
  Eigen::Matrix2Xd a(2, 3);
  Eigen::Matrix2Xd b(2, 2);
  a << 0, 2, 4, 0, 0, 0;
  b << 0, 4, 0, 0;
  EXPECT_DOUBLE_EQ(*Dtw(a, b), 2.0);
}

TEST(DtwTest, MatchesNaiveOnRandomSmallCases) {
  core::RandomStream rng(20240601);
  DtwScratch scratch;  // reused across sizes on purpose
  for (int trial = 0; trial < 300; ++trial) {
    const auto n = static_cast<Eigen::Index>(1 + rng.UniformInt(12));
    const auto m = static_cast<Eigen::Index>(1 + rng.UniformInt(12));
    const Eigen::Matrix2Xd a = RandomTrajectory(rng, n);
    const Eigen::Matrix2Xd b = RandomTrajectory(rng, m);
    const double expected = NaiveDtw(a, b, -1);
    ASSERT_NEAR(*Dtw(a, b, {}, &scratch), expected, 1e-12 * (1 + expected))
        << "n=" << n << " m=" << m;
    // Banded: the effective window is max(w, |n - m|).
    const int w = static_cast<int>(rng.UniformInt(5));
    const int w_eff = std::max<int>(w, static_cast<int>(std::abs(n - m)));
    const double banded = NaiveDtw(a, b, w_eff);
    ASSERT_NEAR(*Dtw(a, b, DtwOptions{.window = w}, &scratch), banded, 1e-12 * (1 + banded))
        << "n=" << n << " m=" << m << " w=" << w;
  }
}

TEST(DtwTest, WideBandEqualsUnbandedAndNarrowBandIsNotBelow) {
  core::RandomStream rng(7);
  for (int trial = 0; trial < 50; ++trial) {
    const auto n = static_cast<Eigen::Index>(2 + rng.UniformInt(40));
    const auto m = static_cast<Eigen::Index>(2 + rng.UniformInt(40));
    const Eigen::Matrix2Xd a = RandomTrajectory(rng, n);
    const Eigen::Matrix2Xd b = RandomTrajectory(rng, m);
    const double unbanded = *Dtw(a, b);
    const int wide = static_cast<int>(std::max(n, m));
    EXPECT_DOUBLE_EQ(*Dtw(a, b, DtwOptions{.window = wide}), unbanded);
    for (int w : {0, 1, 3, 10}) {
      EXPECT_GE(*Dtw(a, b, DtwOptions{.window = w}), unbanded - 1e-12);
    }
  }
}

TEST(DtwTest, SymmetricAndZeroOnItself) {
  core::RandomStream rng(11);
  const Eigen::Matrix2Xd a = RandomTrajectory(rng, 57);
  const Eigen::Matrix2Xd b = RandomTrajectory(rng, 23);
  EXPECT_DOUBLE_EQ(*Dtw(a, b), *Dtw(b, a));
  EXPECT_DOUBLE_EQ(*Dtw(a, a), 0.0);
}

TEST(DtwTest, PointListOverloadAgrees) {
  std::vector<Eigen::Vector2d> a = {{0, 0}, {2, 0}, {4, 0}};
  std::vector<Eigen::Vector2d> b = {{0, 0}, {4, 0}};
  EXPECT_DOUBLE_EQ(*Dtw(std::span<const Eigen::Vector2d>(a), std::span<const Eigen::Vector2d>(b)),
                   2.0);
  DtwScratch scratch;
  EXPECT_DOUBLE_EQ(*Dtw(std::span<const Eigen::Vector2d>(b), std::span<const Eigen::Vector2d>(a),
                        DtwOptions{.window = 1}, &scratch),
                   2.0);
  const std::vector<Eigen::Vector2d> empty;
  EXPECT_FALSE(Dtw(std::span<const Eigen::Vector2d>(empty), std::span<const Eigen::Vector2d>(a)).ok());
}

TEST(DtwTest, RejectsEmptyAndNonFinite) {
  Eigen::Matrix2Xd empty(2, 0);
  Eigen::Matrix2Xd a(2, 2);
  a << 0, 1, 0, 1;
  absl::StatusOr<double> r = Dtw(empty, a);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr("empty"));
  Eigen::Matrix2Xd bad = a;
  bad(1, 1) = std::numeric_limits<double>::quiet_NaN();
  r = Dtw(a, bad);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr("non-finite"));
}

TEST(DtwTest, WarmScratchAllocatesNothing) {
  if (!cosafe::testing::AllocationCountingAvailable()) {
    GTEST_SKIP() << cosafe::testing::kAllocationCountingUnavailable;
  }
  core::RandomStream rng(3);
  const Eigen::Matrix2Xd a = RandomTrajectory(rng, 400);
  const Eigen::Matrix2Xd b = RandomTrajectory(rng, 300);
  const Eigen::Matrix2Xd c = RandomTrajectory(rng, 120);
  DtwScratch scratch;
  ASSERT_TRUE(Dtw(a, b, {}, &scratch).ok());  // warm-up at the largest size
  const cosafe::testing::AllocationScope allocations;
  double sum = 0;
  for (int k = 0; k < 5; ++k) {
    sum += *Dtw(a, b, {}, &scratch);
    sum += *Dtw(c, b, DtwOptions{.window = 200}, &scratch);  // smaller: reuses the memory
  }
  EXPECT_EQ(allocations.count(), 0);
  EXPECT_GT(sum, 0.0);
}

}  // namespace
}  // namespace cosafe::metrics
