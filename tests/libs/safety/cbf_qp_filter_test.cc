#include "libs/safety/cbf_qp_filter.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "tests/support/alloc_counter.h"

namespace cosafe::safety {
namespace {

using ::testing::HasSubstr;

AgentState2D State(double px, double py, double vx, double vy) {
  AgentState2D s;
  s.p = Eigen::Vector2d(px, py);
  s.v = Eigen::Vector2d(vx, vy);
  return s;
}

TEST(CbfQpFilterTest, OptionsValidationNamesTheField) {
  const auto message = [](CbfQpFilterOptions o) {
    return std::string(CbfQpFilter::Create(o).status().message());
  };
  EXPECT_TRUE(CbfQpFilter::Create({}).ok());
  CbfQpFilterOptions o;
  o.dt = 0.0;
  EXPECT_THAT(message(o), HasSubstr("dt"));
  o = {};
  o.a_box = -1.0;
  EXPECT_THAT(message(o), HasSubstr("a_box"));
  o = {};
  o.slack_weight = 0.0;
  EXPECT_THAT(message(o), HasSubstr("slack_weight"));
  o = {};
  o.max_neighbours = 0;
  EXPECT_THAT(message(o), HasSubstr("max_neighbours"));
  o.max_neighbours = 61;
  EXPECT_THAT(message(o), HasSubstr("max_neighbours"));
  EXPECT_EQ(CbfQpFilter::Create(o).status().code(), absl::StatusCode::kInvalidArgument);
  for (double bad : {0.0, -0.5, 1.5, std::nan("")}) {
    o = {};
    o.responsibility = bad;
    EXPECT_THAT(message(o), HasSubstr("responsibility")) << bad;
    EXPECT_EQ(CbfQpFilter::Create(o).status().code(), absl::StatusCode::kInvalidArgument);
  }
  o = {};
  o.responsibility = 0.5;
  EXPECT_TRUE(CbfQpFilter::Create(o).ok());
  o.responsibility = 1.0;
  EXPECT_TRUE(CbfQpFilter::Create(o).ok());
}

// The share scales the row's bound b (the required change) and nothing
// else; the per-row overload with all shares 1 is the default filter.
TEST(CbfQpFilterTest, ResponsibilityScalesTheRequiredChange) {
  core::RandomStream rng(11);
  CbfQpFilterOptions half;
  half.responsibility = 0.5;
  auto full_filter = CbfQpFilter::Create({}).value();
  auto half_filter = CbfQpFilter::Create(half).value();
  const SafetyModel model{2.5, 2.0};
  int differ = 0;
  for (int trial = 0; trial < 500; ++trial) {
    const AgentState2D self =
        State(rng.Uniform(0, 10), rng.Uniform(0, 10), rng.Uniform(-2, 2), rng.Uniform(-2, 2));
    std::vector<AgentState2D> others;
    for (int k = 0; k < 3; ++k) {
      others.push_back(State(self.p.x() + rng.Uniform(-5, 5), self.p.y() + rng.Uniform(-5, 5),
                             rng.Uniform(-2, 2), rng.Uniform(-2, 2)));
    }
    const Eigen::Vector2d a_nom(rng.Uniform(-3, 3), rng.Uniform(-3, 3));
    const double alpha = rng.Uniform(0.1, 1.0);
    const Qp2Solution s = half_filter.Filter(self, model, alpha, others, a_nom);
    for (const AgentState2D& other : others) {
      const HalfPlane row = LinearisedCbfConstraint(self, other, model, alpha, 0.05, a_nom);
      EXPECT_GE(row.g.dot(s.a) + s.slack, 0.5 * row.b - 1e-8) << trial;
    }
    const double ones[] = {1.0, 1.0, 1.0};
    const double mixed[] = {0.5, 0.5, 0.5};
    const Qp2Solution f = full_filter.Filter(self, model, alpha, others, a_nom);
    EXPECT_EQ(full_filter.Filter(self, model, alpha, others, a_nom, ones).a, f.a);
    EXPECT_EQ(full_filter.Filter(self, model, alpha, others, a_nom, mixed).a, s.a);
    if ((f.a - s.a).norm() > 1e-6) ++differ;
  }
  EXPECT_GT(differ, 20);
}

TEST(CbfQpFilterTest, FilteredActionSatisfiesLinearisedConstraints) {
  core::RandomStream rng(3);
  auto filter = CbfQpFilter::Create({}).value();
  const SafetyModel model{2.5, 2.0};
  int active = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    const AgentState2D self =
        State(rng.Uniform(0, 10), rng.Uniform(0, 10), rng.Uniform(-2, 2), rng.Uniform(-2, 2));
    std::vector<AgentState2D> others;
    const int n = 1 + static_cast<int>(rng.UniformInt(4));
    for (int k = 0; k < n; ++k) {
      others.push_back(State(self.p.x() + rng.Uniform(-6, 6), self.p.y() + rng.Uniform(-6, 6),
                             rng.Uniform(-2, 2), rng.Uniform(-2, 2)));
    }
    const Eigen::Vector2d a_nom(rng.Uniform(-3, 3), rng.Uniform(-3, 3));
    const double alpha = rng.Uniform(0.1, 1.0);
    const Qp2Solution s = filter.Filter(self, model, alpha, others, a_nom);
    ASSERT_TRUE(s.a.allFinite());
    EXPECT_LE(s.a.cwiseAbs().maxCoeff(), 2.0 + 1e-12);
    if (s.active_mask != 0) ++active;
    for (const AgentState2D& other : others) {
      const HalfPlane row = LinearisedCbfConstraint(self, other, model, alpha, 0.05, a_nom);
      EXPECT_GE(row.g.dot(s.a) + s.slack, row.b - 1e-8) << trial;
    }
    if (s.feasible && s.active_mask == 0 && (a_nom.cwiseAbs().array() <= 2.0).all()) {
      EXPECT_EQ(s.a, a_nom);
    }
  }
  EXPECT_GT(active, 100);
}

Eigen::Vector2d Pd(const AgentState2D& s, const Eigen::Vector2d& goal) {
  return Eigen::Vector2d((1.0 * (goal - s.p) - 1.5 * s.v).cwiseMax(-2.0).cwiseMin(2.0));
}

// Two agents head-on; agent a's nominal PD action drives it straight at b.
// Returns the minimum distance over 400 steps; `mutual`: b is filtered
// against a as well (and PD-driven), else b keeps a constant velocity, the
// model the filter assumes (eq. 2.2).
double HeadOnMinDistance(bool mutual, double alpha, int* interventions) {
  auto filter = CbfQpFilter::Create({}).value();
  const SafetyModel model{2.0, 2.0};
  const double dt = 0.05;
  AgentState2D a = State(0, 0, 0, 0);
  AgentState2D b = State(10, 0.05, mutual ? 0.0 : -1.5, 0);
  double min_dist = 1e9;
  *interventions = 0;
  for (int k = 0; k < 400; ++k) {
    const Eigen::Vector2d na = Pd(a, Eigen::Vector2d(10, 0));
    const AgentState2D other_of_a[] = {b};
    const AgentState2D other_of_b[] = {a};
    const Qp2Solution sa = filter.Filter(a, model, alpha, other_of_a, na);
    Eigen::Vector2d ab = Eigen::Vector2d::Zero();
    if (mutual) ab = filter.Filter(b, model, alpha, other_of_b, Pd(b, Eigen::Vector2d(0, 0))).a;
    if ((sa.a - na).norm() > 1e-9) ++*interventions;
    a = StepDoubleIntegrator(a, sa.a, dt);
    b = StepDoubleIntegrator(b, ab, dt);
    min_dist = std::min(min_dist, (a.p - b.p).norm());
  }
  return min_dist;
}

TEST(CbfQpFilterTest, HeadOnAgainstConstantVelocityKeepsTheSafetyDistance) {
  for (double alpha : {0.1, 0.3, 1.0}) {
    int interventions = 0;
    const double d = HeadOnMinDistance(false, alpha, &interventions);
    EXPECT_GT(interventions, 10) << alpha;
    // h >= 0 holds at the samples; between them the pair can cross the
    // boundary by at most about a_max dt^2 = 5 mm.
    EXPECT_GE(d, 2.0 - 5e-3) << alpha;
    EXPECT_LT(d, 3.0) << alpha;  // they did interact
  }
}

// Both filtered by each other: each assumes the other keeps its velocity,
// so when both accelerate at once the pair can undershoot D_s slightly (the
// discrete condition is met per agent, not for the sum of both actions);
// measured: 1.5 cm at alpha = 0.3, 5.3 cm at alpha = 0.1.
TEST(CbfQpFilterTest, HeadOnMutuallyFilteredStayNearTheSafetyDistance) {
  for (double alpha : {0.1, 0.3, 1.0}) {
    int interventions = 0;
    const double d = HeadOnMinDistance(true, alpha, &interventions);
    EXPECT_GT(interventions, 10) << alpha;
    EXPECT_GE(d, 2.0 - 0.06) << alpha;
    EXPECT_LT(d, 3.0) << alpha;
  }
}

// Two homogeneous agents head-on (each PD-driven at the other's start),
// both filtered against each other with decay rates alpha_a, alpha_b and
// the given responsibility. Returns the minimum distance over 400 steps.
double MutualHeadOnMinDistance(double d_s, double alpha_a, double alpha_b,
                               double responsibility, int* interventions) {
  CbfQpFilterOptions options;
  options.responsibility = responsibility;
  auto filter = CbfQpFilter::Create(options).value();
  const SafetyModel model{d_s, 2.0};
  const double dt = 0.05;
  const double span = 2.0 * d_s + 8.0;
  AgentState2D a = State(0, 0, 0, 0);
  AgentState2D b = State(span, 0.05, 0, 0);
  double min_dist = 1e9;
  *interventions = 0;
  for (int k = 0; k < 400; ++k) {
    const Eigen::Vector2d na = Pd(a, Eigen::Vector2d(span, 0));
    const Eigen::Vector2d nb = Pd(b, Eigen::Vector2d(0, 0));
    const AgentState2D other_of_a[] = {b};
    const AgentState2D other_of_b[] = {a};
    const Qp2Solution sa = filter.Filter(a, model, alpha_a, other_of_a, na);
    const Qp2Solution sb = filter.Filter(b, model, alpha_b, other_of_b, nb);
    if ((sa.a - na).norm() > 1e-9) ++*interventions;
    a = StepDoubleIntegrator(a, sa.a, dt);
    b = StepDoubleIntegrator(b, sb.a, dt);
    min_dist = std::min(min_dist, (a.p - b.p).norm());
  }
  return min_dist;
}

// Sharing each condition (responsibility 1/2 each) the two rows add up to
// the pair's condition at the mean decay rate, so the pair keeps D_s up to
// the sampling error (about a_max dt^2 = 5 mm), also for alpha_a + alpha_b
// > 1 where the thesis filter's pair decays at alpha_a + alpha_b.
TEST(CbfQpFilterTest, HeadOnSharedResponsibilityKeepsTheSafetyDistance) {
  const double alphas[][2] = {{0.1, 0.1}, {0.3, 0.3}, {0.6, 0.6}, {1.0, 1.0},
                              {0.2, 0.9}, {0.7, 0.8}, {1.0, 0.3}};
  for (double d_s : {2.0, 5.0}) {
    for (const auto& alpha : alphas) {
      int interventions = 0;
      const double d = MutualHeadOnMinDistance(d_s, alpha[0], alpha[1], 0.5, &interventions);
      int thesis_interventions = 0;
      const double thesis =
          MutualHeadOnMinDistance(d_s, alpha[0], alpha[1], 1.0, &thesis_interventions);
      std::printf("D_s %.0f alpha (%.1f, %.1f): min distance - D_s shared %+.5f m, thesis %+.5f m\n",
                  d_s, alpha[0], alpha[1], d - d_s, thesis - d_s);
      EXPECT_GT(interventions, 10) << d_s << " " << alpha[0] << " " << alpha[1];
      EXPECT_GE(d, d_s - 5e-3) << d_s << " " << alpha[0] << " " << alpha[1];
      EXPECT_LT(d, d_s + 1.0) << d_s << " " << alpha[0] << " " << alpha[1];  // they did interact
    }
  }
}

TEST(CbfQpFilterTest, SteadyStateAllocatesNothing) {
  if (!cosafe::testing::AllocationCountingAvailable()) {
    GTEST_SKIP() << cosafe::testing::kAllocationCountingUnavailable;
  }
  CbfQpFilterOptions options;
  options.max_neighbours = 8;
  auto filter = CbfQpFilter::Create(options).value();
  std::vector<AgentState2D> others;
  for (int k = 0; k < 8; ++k) others.push_back(State(3.0 * k, 2.0, -0.5, 0.1 * k));
  const AgentState2D self = State(5, 0, 1, 0.5);
  const SafetyModel model;
  double sink = 0.0;
  const int64_t before = cosafe::testing::AllocationCount();
  for (int k = 0; k < 1000; ++k) {
    const Qp2Solution s = filter.Filter(self, model, 0.5, std::span(others).first(1 + k % 8),
                                        Eigen::Vector2d(std::sin(k), std::cos(k)));
    sink += s.a.x();
  }
  const int64_t after = cosafe::testing::AllocationCount();
  EXPECT_EQ(after - before, 0);
  EXPECT_TRUE(std::isfinite(sink));
  // The counter does count (the test can fail).
  auto* probe = new std::vector<int>(3);
  EXPECT_GT(cosafe::testing::AllocationCount(), after);
  delete probe;
}

}  // namespace
}  // namespace cosafe::safety
