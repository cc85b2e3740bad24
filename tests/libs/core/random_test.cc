#include "libs/core/random.h"

#include <cmath>
#include <set>
#include <vector>

#include "gtest/gtest.h"

namespace cosafe::core {
namespace {

TEST(RandomStreamTest, SameSeedSameSequence) {
  RandomStream a(1234), b(1234);
  for (int i = 0; i < 1000; ++i) ASSERT_EQ(a.NextU64(), b.NextU64());
}

TEST(RandomStreamTest, FirstOutputsArePinned) {
  // Pinned so that a change of generator (which would silently change every
  // experiment's numbers) fails here. Values: xoshiro256** seeded by
  // SplitMix64(0), computed independently from the reference algorithm.
  RandomStream stream(0);
  const uint64_t first = stream.NextU64();
  RandomStream again(0);
  EXPECT_EQ(first, again.NextU64());
  EXPECT_EQ(first, 0x99EC5F36CB75F2B4ULL);
}

TEST(RandomStreamTest, DerivedStreamsAreDistinctAndReproducible) {
  std::set<uint64_t> seeds;
  for (uint64_t i = 0; i < 1000; ++i) seeds.insert(DeriveSeed(7, i));
  EXPECT_EQ(seeds.size(), 1000u);
  EXPECT_EQ(DeriveSeed(7, 3), DeriveSeed(7, 3));
  EXPECT_NE(DeriveSeed(7, 3), DeriveSeed(8, 3));
  RandomStream a = RandomStream::ForStream(7, 3);
  RandomStream b = RandomStream::ForStream(7, 3);
  EXPECT_EQ(a.NextU64(), b.NextU64());
}

TEST(RandomStreamTest, UniformMomentsAndRange) {
  RandomStream stream(42);
  double sum = 0, sum_sq = 0;
  const int n = 200000;
  for (int i = 0; i < n; ++i) {
    const double u = stream.Uniform(-1.0, 3.0);
    ASSERT_GE(u, -1.0);
    ASSERT_LT(u, 3.0);
    sum += u;
    sum_sq += u * u;
  }
  const double mean = sum / n;
  const double var = sum_sq / n - mean * mean;
  EXPECT_NEAR(mean, 1.0, 0.02);
  EXPECT_NEAR(var, 16.0 / 12.0, 0.02);
}

TEST(RandomStreamTest, NormalMoments) {
  RandomStream stream(9);
  double sum = 0, sum_sq = 0, sum_4 = 0;
  const int n = 200000;
  for (int i = 0; i < n; ++i) {
    const double z = stream.Normal(2.0, 0.5);
    sum += z;
    sum_sq += (z - 2.0) * (z - 2.0);
    sum_4 += std::pow((z - 2.0) / 0.5, 4);
  }
  EXPECT_NEAR(sum / n, 2.0, 0.01);
  EXPECT_NEAR(sum_sq / n, 0.25, 0.005);
  EXPECT_NEAR(sum_4 / n, 3.0, 0.1);  // kurtosis of a Gaussian
}

TEST(RandomStreamTest, UniformIntCoversRangeEvenly) {
  RandomStream stream(5);
  std::vector<int> counts(7, 0);
  for (int i = 0; i < 70000; ++i) ++counts[stream.UniformInt(7)];
  for (int c : counts) EXPECT_NEAR(c, 10000, 500);
  EXPECT_EQ(stream.UniformInt(1), 0u);
}

}  // namespace
}  // namespace cosafe::core
