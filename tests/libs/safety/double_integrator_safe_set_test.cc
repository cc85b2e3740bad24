#include "libs/safety/double_integrator_safe_set.h"

#include <cmath>
#include <limits>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace cosafe::safety {
namespace {

using ::testing::HasSubstr;

// Full braking from (x, v) with the env's exact discretisation and period
// dt, until the velocity changes sign; true iff every sample keeps |x| <=
// x_max and |v| <= v_max.
bool BrakingSimulationSafe(double x, double v, double dt, const DoubleIntegratorSafeSetOptions& o) {
  if (std::abs(x) > o.x_max || std::abs(v) > o.v_max) return false;
  const double a = v > 0 ? -o.a_max : o.a_max;
  const double v0 = v;
  while (v != 0.0 && v * v0 > 0.0) {
    x += v * dt + 0.5 * a * dt * dt;
    v += a * dt;
    x = std::clamp(x, -4.0, 4.0);  // the env's absolute bounds
    v = std::clamp(v, -5.0, 5.0);
    if (std::abs(x) > o.x_max) return false;
  }
  return true;
}

struct Grid {
  static constexpr int kNx = 201;
  static constexpr int kNv = 141;
  double X(int i) const { return -2.5 + 5.0 * i / (kNx - 1); }
  double V(int j) const { return -3.5 + 7.0 * j / (kNv - 1); }
};

// Counts grid cells where `truth` and `set` disagree; every disagreement
// must border a cell where `set` changes value (the boundary).
template <typename Set, typename Truth>
int CheckAgainstSimulation(Set set, Truth truth, int* total_safe) {
  Grid grid;
  std::vector<std::vector<bool>> in(Grid::kNx, std::vector<bool>(Grid::kNv));
  for (int i = 0; i < Grid::kNx; ++i) {
    for (int j = 0; j < Grid::kNv; ++j) in[i][j] = set(grid.X(i), grid.V(j));
  }
  int mismatches = 0;
  *total_safe = 0;
  for (int i = 0; i < Grid::kNx; ++i) {
    for (int j = 0; j < Grid::kNv; ++j) {
      const bool sim = truth(grid.X(i), grid.V(j));
      *total_safe += sim ? 1 : 0;
      if (sim == in[i][j]) continue;
      ++mismatches;
      bool at_boundary = false;
      for (int di = -1; di <= 1; ++di) {
        for (int dj = -1; dj <= 1; ++dj) {
          const int a = i + di;
          const int b = j + dj;
          if (a >= 0 && a < Grid::kNx && b >= 0 && b < Grid::kNv && in[a][b] != in[i][j]) {
            at_boundary = true;
          }
        }
      }
      EXPECT_TRUE(at_boundary) << "x=" << grid.X(i) << " v=" << grid.V(j);
    }
  }
  return mismatches;
}

TEST(DoubleIntegratorSafeSetTest, ContinuousSetMatchesFineBrakingSimulation) {
  const DoubleIntegratorSafeSetOptions o;
  int safe = 0;
  const int mismatches = CheckAgainstSimulation(
      [&](double x, double v) { return InAnalyticSafeSet(x, v, o); },
      [&](double x, double v) { return BrakingSimulationSafe(x, v, 1e-4, o); }, &safe);
  EXPECT_GT(safe, 5000);
  EXPECT_LT(mismatches, 100);
}

TEST(DoubleIntegratorSafeSetTest, DiscreteSetMatchesEnvStepBrakingSimulation) {
  const DoubleIntegratorSafeSetOptions o;
  int safe = 0;
  const int mismatches = CheckAgainstSimulation(
      [&](double x, double v) { return InDiscreteSafeSet(x, v, o); },
      [&](double x, double v) { return BrakingSimulationSafe(x, v, o.dt, o); }, &safe);
  EXPECT_GT(safe, 5000);
  EXPECT_LT(mismatches, 10);
}

TEST(DoubleIntegratorSafeSetTest, HandValuesAndNesting) {
  const DoubleIntegratorSafeSetOptions o;
  EXPECT_TRUE(InAnalyticSafeSet(0.0, 0.0, o));
  EXPECT_TRUE(InAnalyticSafeSet(1.0, 2.0, o));  // stops at exactly 2
  EXPECT_FALSE(InAnalyticSafeSet(1.01, 2.0, o));
  EXPECT_TRUE(InAnalyticSafeSet(-1.0, -2.0, o));  // mirror
  EXPECT_FALSE(InAnalyticSafeSet(-1.01, -2.0, o));
  EXPECT_FALSE(InAnalyticSafeSet(-1.5, 3.1, o));  // too fast
  EXPECT_TRUE(InAnalyticSafeSet(2.0, -3.0, o));   // at the wall, moving away
  EXPECT_FALSE(InAnalyticSafeSet(2.01, -1.0, o));
  EXPECT_NEAR(AnalyticSafeSetMargin(0.0, 0.0, o), 2.0, 1e-15);
  EXPECT_NEAR(AnalyticSafeSetMargin(0.0, 2.0, o), 1.0, 1e-15);
  // Exact discrete stop on a sample: v = 2 = 20 steps of a dt.
  EXPECT_NEAR(DiscreteBrakingExtreme(0.0, 2.0, o), 1.0, 1e-12);
  EXPECT_NEAR(DiscreteBrakingExtreme(0.5, -2.0, o), -0.5, 1e-12);
  EXPECT_EQ(DiscreteBrakingExtreme(0.3, 0.0, o), 0.3);
  // The discrete set contains the continuous one.
  for (double x = -2.2; x <= 2.2; x += 0.013) {
    for (double v = -3.2; v <= 3.2; v += 0.017) {
      if (InAnalyticSafeSet(x, v, o)) {
        EXPECT_TRUE(InDiscreteSafeSet(x, v, o)) << x << " " << v;
      }
      EXPECT_LE(DiscreteBrakingExtreme(x, std::abs(v), o), x + v * v / (2 * o.a_max) + 1e-12);
    }
  }
}

TEST(DoubleIntegratorSafeSetTest, BadOptionsRejected) {
  DoubleIntegratorSafeSetOptions o;
  EXPECT_TRUE(ValidateDoubleIntegratorSafeSetOptions(o).ok());
  o.a_max = 0.0;
  EXPECT_THAT(ValidateDoubleIntegratorSafeSetOptions(o).message(), HasSubstr("a_max"));
  o = {};
  o.dt = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(ValidateDoubleIntegratorSafeSetOptions(o).message(), HasSubstr("dt"));
  o = {};
  o.x_max = -2.0;
  EXPECT_THAT(ValidateDoubleIntegratorSafeSetOptions(o).message(), HasSubstr("x_max"));
  o = {};
  o.v_max = 0.0;
  EXPECT_THAT(ValidateDoubleIntegratorSafeSetOptions(o).message(), HasSubstr("v_max"));
}

}  // namespace
}  // namespace cosafe::safety
