#include "libs/safety/pairwise_cbf.h"

#include <cmath>

#include "gtest/gtest.h"
#include "libs/core/random.h"

namespace cosafe::safety {
namespace {

AgentState2D State(double px, double py, double vx, double vy) {
  AgentState2D s;
  s.p = Eigen::Vector2d(px, py);
  s.v = Eigen::Vector2d(vx, vy);
  return s;
}

TEST(PairwiseCbfTest, HandValues) {
  const SafetyModel model{2.0, 2.0};
  // dp = (-5, 0), dv = (1, 0): approaching at 1 m/s, 3 m of margin.
  EXPECT_NEAR(PairwiseCbf(State(0, 0, 1, 0), State(5, 0, 0, 0), model), -1.0 + std::sqrt(6.0),
              1e-12);
  // Receding at 2 m/s (dp = (0, 4), dv = (0, 2)).
  EXPECT_NEAR(PairwiseCbf(State(0, 4, 0, 1), State(0, 0, 0, -1), model), 2.0 + 2.0, 1e-12);
  // Inside the safety distance: the root is continued negatively.
  EXPECT_NEAR(PairwiseCbf(State(1, 0, 0, 0), State(0, 0, 0, 0), model), -std::sqrt(2.0), 1e-12);
  // On the boundary at rest h = 0; coincident agents stay finite.
  EXPECT_NEAR(PairwiseCbf(State(2, 0, 0, 0), State(0, 0, 0, 0), model), 0.0, 1e-12);
  EXPECT_TRUE(std::isfinite(PairwiseCbf(State(0, 0, 1, 0), State(0, 0, 0, 0), model)));
  // Tangential relative velocity does not count.
  EXPECT_NEAR(PairwiseCbf(State(3, 0, 0, 5), State(0, 0, 0, 0), {1.0, 0.5}), 1.0, 1e-12);
}

TEST(PairwiseCbfTest, StepIsExactDiscretisation) {
  const AgentState2D s = StepDoubleIntegrator(State(1, 2, 3, -1), Eigen::Vector2d(2, 4), 0.1);
  EXPECT_NEAR(s.p.x(), 1 + 0.3 + 0.01, 1e-14);
  EXPECT_NEAR(s.p.y(), 2 - 0.1 + 0.02, 1e-14);
  EXPECT_NEAR(s.v.x(), 3.2, 1e-14);
  EXPECT_NEAR(s.v.y(), -0.6, 1e-14);
}

AgentState2D RandomState(core::RandomStream& rng) {
  return State(rng.Uniform(0, 20), rng.Uniform(0, 20), rng.Uniform(-3, 3), rng.Uniform(-3, 3));
}

TEST(PairwiseCbfTest, GradientMatchesCentralDifferences) {
  core::RandomStream rng(11);
  int checked = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    const AgentState2D i = RandomState(rng);
    const AgentState2D j = RandomState(rng);
    const SafetyModel model{rng.Uniform(2, 5), rng.Uniform(1, 3)};
    if (std::abs((i.p - j.p).norm() - model.d_s) < 0.3) continue;
    ++checked;
    const Eigen::Vector4d g = PairwiseCbfGradient(i, j, model);
    constexpr double kH = 1e-6;
    for (int k = 0; k < 4; ++k) {
      AgentState2D plus = i;
      AgentState2D minus = i;
      double& vp = k < 2 ? plus.p[k] : plus.v[k - 2];
      double& vm = k < 2 ? minus.p[k] : minus.v[k - 2];
      vp += kH;
      vm -= kH;
      const double fd = (PairwiseCbf(plus, j, model) - PairwiseCbf(minus, j, model)) / (2 * kH);
      EXPECT_NEAR(g[k], fd, 1e-5 * (1.0 + std::abs(fd))) << trial << " " << k;
      // With respect to j's state it is the negative.
      AgentState2D jp = j;
      double& wj = k < 2 ? jp.p[k] : jp.v[k - 2];
      wj += kH;
      const double fdj = (PairwiseCbf(i, jp, model) - PairwiseCbf(i, j, model)) / kH;
      EXPECT_NEAR(-g[k], fdj, 1e-3 * (1.0 + std::abs(fdj))) << trial << " " << k;
    }
  }
  EXPECT_GT(checked, 1500);
}

TEST(PairwiseCbfTest, LinearisedConstraintMatchesDiscreteCondition) {
  core::RandomStream rng(12);
  int checked = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    const AgentState2D i = RandomState(rng);
    const AgentState2D j = RandomState(rng);
    const SafetyModel model{rng.Uniform(2, 5), rng.Uniform(1, 3)};
    const double alpha = rng.Uniform(0.1, 1.0);
    const double dt = 0.05;
    const Eigen::Vector2d a_lin(rng.Uniform(-2, 2), rng.Uniform(-2, 2));
    const AgentState2D i1 = StepDoubleIntegrator(i, a_lin, dt);
    const AgentState2D j1 = StepDoubleIntegrator(j, Eigen::Vector2d::Zero(), dt);
    if (std::abs((i1.p - j1.p).norm() - model.d_s) < 0.3) continue;
    ++checked;
    const HalfPlane row = LinearisedCbfConstraint(i, j, model, alpha, dt, a_lin);
    // Exact at the linearisation point: g . a_lin - b = condition(a_lin).
    EXPECT_NEAR(row.g.dot(a_lin) - row.b, DiscreteCbfCondition(i, j, model, alpha, dt, a_lin),
                1e-10);
    constexpr double kH = 1e-4;
    for (int k = 0; k < 2; ++k) {
      Eigen::Vector2d ap = a_lin;
      Eigen::Vector2d am = a_lin;
      ap[k] += kH;
      am[k] -= kH;
      const double fd = (DiscreteCbfCondition(i, j, model, alpha, dt, ap) -
                         DiscreteCbfCondition(i, j, model, alpha, dt, am)) /
                        (2 * kH);
      EXPECT_NEAR(row.g[k], fd, 1e-6 + 1e-5 * std::abs(fd)) << trial << " " << k;
    }
  }
  EXPECT_GT(checked, 1500);
}

// Eq. 2.4: along a smooth trajectory the backward approximation
// h_k - (1 - alpha) h_{k-1} tracks the true condition h(f(x_k, a_k)) -
// (1 - alpha) h(x_k); the error is Delta h_{k+1} - (1 - alpha) Delta h_k,
// O(dt), so it halves with dt. One step ahead the identity is exact.
double MaxApproximationError(double dt) {
  const SafetyModel model{2.0, 2.0};
  const double alpha = 0.4;
  AgentState2D i = State(0, 0, 1.0, 0.2);
  AgentState2D j = State(10, 5, -0.8, 0.0);
  double max_err = 0.0;
  double h_prev = PairwiseCbf(i, j, model);
  const int steps = static_cast<int>(6.0 / dt);
  for (int k = 0; k < steps; ++k) {
    const double t = k * dt;
    const Eigen::Vector2d a(0.5 * std::sin(t), 0.3 * std::cos(t));
    const AgentState2D i_next = StepDoubleIntegrator(i, a, dt);
    const AgentState2D j_next = StepDoubleIntegrator(j, Eigen::Vector2d::Zero(), dt);
    const double h = PairwiseCbf(i, j, model);
    const double truth = DiscreteCbfCondition(i, j, model, alpha, dt, a);
    EXPECT_NEAR(ApproximateCbfCondition(PairwiseCbf(i_next, j_next, model), h, alpha), truth,
                1e-12);
    if (k > 0)
      max_err = std::max(max_err, std::abs(truth - ApproximateCbfCondition(h, h_prev, alpha)));
    h_prev = h;
    i = i_next;
    j = j_next;
  }
  return max_err;
}

TEST(PairwiseCbfTest, ApproximationOfEq24) {
  const double coarse = MaxApproximationError(0.05);
  const double fine = MaxApproximationError(0.025);
  EXPECT_GT(coarse, 0.0);
  EXPECT_LT(coarse, 0.05);
  EXPECT_LT(fine, 0.6 * coarse);
  EXPECT_EQ(ApproximateCbfCondition(1.0, 2.0, 0.25), 1.0 - 0.75 * 2.0);
}

}  // namespace
}  // namespace cosafe::safety
