#include "libs/safety/q_filter.h"

#include <cmath>
#include <limits>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace cosafe::safety {
namespace {

using ::testing::HasSubstr;

double SquaredNorm(const Eigen::VectorXd& x);

// 1-D analytic critic: V(x) = x - boundary, Q(x, u) = V(x) + u (a task
// action u < 0 "pushes toward the boundary"), pi_safe(x) = +1.
class LinearCritic final : public SafetyCritic {
 public:
  explicit LinearCritic(double boundary) : boundary_(boundary) {}
  double Q(const Eigen::VectorXd& x, const Eigen::VectorXd& u) override {
    ++q_calls;
    return x[0] - boundary_ + u[0];
  }
  void SafeAction(const Eigen::VectorXd& x, Eigen::VectorXd* u) override {
    (void)x;
    *u = Eigen::VectorXd::Constant(1, 1.0);
  }
  double V(const Eigen::VectorXd& x) override { return x[0] - boundary_; }
  void GradV(const Eigen::VectorXd& x, Eigen::VectorXd* g) override {
    *g = Eigen::VectorXd::Constant(x.size(), 1.0);
  }
  int q_calls = 0;

 private:
  double boundary_;
};

// 2-D radial critic: V(x) = c - |x|^2 (a bump), gradient -2x.
class RadialCritic final : public SafetyCritic {
 public:
  explicit RadialCritic(double c) : c_(c) {}
  double Q(const Eigen::VectorXd& x, const Eigen::VectorXd& u) override {
    return V(x) + u[0];
  }
  void SafeAction(const Eigen::VectorXd& x, Eigen::VectorXd* u) override {
    *u = Eigen::VectorXd::Zero(1);
    (void)x;
  }
  double V(const Eigen::VectorXd& x) override { return c_ - SquaredNorm(x); }
  void GradV(const Eigen::VectorXd& x, Eigen::VectorXd* g) override { *g = -2.0 * x; }

 private:
  double c_;
};

// Scalar loops: Eigen's AVX-512 double reductions trip GCC 12's
// -Wmaybe-uninitialized (GCC bug 105593) and libs/safety does not carry
// libs/nn's suppression.
double SquaredNorm(const Eigen::VectorXd& x) {
  double s = 0.0;
  for (Eigen::Index i = 0; i < x.size(); ++i) s += x[i] * x[i];
  return s;
}

Eigen::VectorXd Vec(double a) { return Eigen::VectorXd::Constant(1, a); }

TEST(QFilterTest, DecideIsEq35) {
  EXPECT_EQ(Decide(1.0, 0.0), FilterDecision::kPassTask);
  EXPECT_EQ(Decide(0.0, 0.0), FilterDecision::kUseSafe);  // <= eps2 is replaced
  EXPECT_EQ(Decide(-1.0, 0.0), FilterDecision::kUseSafe);
  EXPECT_EQ(Decide(89.0, 90.0), FilterDecision::kUseSafe);
  EXPECT_EQ(Decide(91.0, 90.0), FilterDecision::kPassTask);
  EXPECT_EQ(Decide(std::numeric_limits<double>::quiet_NaN(), 0.0), FilterDecision::kUseSafe);
  EXPECT_EQ(Decide(std::numeric_limits<double>::infinity(), 0.0), FilterDecision::kPassTask);
}

TEST(QFilterTest, PassesSafeActionsUnchangedAndReplacesUnsafeOnes) {
  LinearCritic critic(0.3);
  QSafetyFilter filter(&critic, 0.0);
  Eigen::VectorXd u;
  // Deep inside: any task action in [-1, 1] keeps Q > 0.
  FilterResult r = filter.Filter(Vec(2.0), Vec(-0.5), &u);
  EXPECT_FALSE(r.intervened);
  EXPECT_DOUBLE_EQ(r.q_task, 1.2);
  EXPECT_DOUBLE_EQ(u[0], -0.5);
  // Near the boundary a pushing action is replaced by pi_safe = +1.
  r = filter.Filter(Vec(0.4), Vec(-0.5), &u);
  EXPECT_TRUE(r.intervened);
  EXPECT_FALSE(r.task_action_nonfinite);
  EXPECT_NEAR(r.q_task, -0.4, 1e-12);
  EXPECT_DOUBLE_EQ(u[0], 1.0);
  // Same state, a benign task action passes.
  r = filter.Filter(Vec(0.4), Vec(0.2), &u);
  EXPECT_FALSE(r.intervened);
  EXPECT_DOUBLE_EQ(u[0], 0.2);
  EXPECT_EQ(filter.decisions(), 3);
  EXPECT_EQ(filter.interventions(), 1);
  // A higher eps2 is more conservative.
  filter.set_eps2(2.0);
  r = filter.Filter(Vec(2.0), Vec(-0.5), &u);
  EXPECT_TRUE(r.intervened);
  EXPECT_EQ(filter.interventions(), 2);
  filter.ResetCounters();
  EXPECT_EQ(filter.decisions(), 0);
}

TEST(QFilterTest, NonFiniteTaskActionsAreAlwaysReplacedAndCounted) {
  LinearCritic critic(0.3);
  QSafetyFilter filter(&critic, -1e9);  // would pass anything finite
  Eigen::VectorXd u;
  for (double bad : {std::numeric_limits<double>::quiet_NaN(),
                     std::numeric_limits<double>::infinity(),
                     -std::numeric_limits<double>::infinity()}) {
    const FilterResult r = filter.Filter(Vec(5.0), Vec(bad), &u);
    EXPECT_TRUE(r.intervened);
    EXPECT_TRUE(r.task_action_nonfinite);
    EXPECT_TRUE(std::isnan(r.q_task));
    ASSERT_EQ(u.size(), 1);
    EXPECT_DOUBLE_EQ(u[0], 1.0);
  }
  EXPECT_EQ(filter.nonfinite_replacements(), 3);
  EXPECT_EQ(filter.interventions(), 3);
  EXPECT_EQ(critic.q_calls, 0);  // the critic never sees a non-finite action
}

TEST(QFilterTest, WorksWithAnyTaskPolicy) {
  // A "task policy" that is a uniform random action: every applied action
  // keeps Q >= eps2 or is pi_safe.
  LinearCritic critic(0.3);
  QSafetyFilter filter(&critic, 0.0);
  core::RandomStream rng(5);
  Eigen::VectorXd u;
  for (int k = 0; k < 1000; ++k) {
    const Eigen::VectorXd x = Vec(rng.Uniform(-1.0, 2.0));
    const Eigen::VectorXd u_task = Vec(rng.Uniform(-1.0, 1.0));
    const FilterResult r = filter.Filter(x, u_task, &u);
    if (r.intervened) {
      EXPECT_DOUBLE_EQ(u[0], 1.0);
      EXPECT_LE(critic.Q(x, u_task), 0.0);
    } else {
      EXPECT_GT(critic.Q(x, u), 0.0);
    }
  }
  EXPECT_GT(filter.interventions(), 0);
  EXPECT_LT(filter.interventions(), 1000);
}

TEST(Alg1Test, LinearCriticFindsZero) {
  LinearCritic critic(0.3);
  // Rollouts survive iff x > 0.3, i.e. exactly where V > 0: eps2 = 0.
  int rollouts = 0;
  const RolloutFn rollout = [&](const Eigen::VectorXd& x) -> absl::StatusOr<int> {
    ++rollouts;
    return x[0] > 0.3 ? 200 : 17;
  };
  Alg1Options o;
  o.step_size = 0.5;
  o.tolerance = 1e-4;
  o.restarts = 20;
  o.seed = 3;
  auto result = SearchEps2(critic, rollout, UniformBoxSampler(Vec(-1.0), Vec(2.0)), o);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->trials.size(), 20u);
  EXPECT_EQ(result->converged_trials, 20);
  EXPECT_NEAR(result->eps2, 0.0, 1e-3);
  int total_iterations = 0;
  for (const Alg1Trial& t : result->trials) {
    EXPECT_GT(t.start_value, 0.0);
    EXPECT_GT(t.start[0], 0.3);
    EXPECT_NEAR(t.eps2, 0.0, 1e-3);
    EXPECT_NEAR(t.final_state[0], 0.3, 1e-3);
    EXPECT_TRUE(t.converged);
    EXPECT_LE(t.final_step_size, o.tolerance);  // the last step was <= delta
    total_iterations += t.iterations;
  }
  EXPECT_EQ(rollouts, total_iterations);
  EXPECT_GE(result->trials[static_cast<size_t>(result->best_trial)].eps2, result->eps2 - 1e-15);
}

TEST(Alg1Test, FindsABoundaryAboveZero) {
  // Rollouts survive only where V > 6 (|x| < 2 for V = 10 - |x|^2): the
  // learned threshold is 6, not 0 (an imperfect critic).
  RadialCritic critic(10.0);
  const RolloutFn rollout = [](const Eigen::VectorXd& x) -> absl::StatusOr<int> {
    return SquaredNorm(x) < 4.0 ? 50 : 3;
  };
  Alg1Options o;
  o.step_size = 0.25;
  o.tolerance = 1e-3;
  o.t_max = 50;
  o.restarts = 25;
  o.max_iterations = 500;
  auto result = SearchEps2(critic, rollout,
                           UniformBoxSampler(Eigen::Vector2d(-3, -3), Eigen::Vector2d(3, 3)), o);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->converged_trials, 25);
  for (const Alg1Trial& t : result->trials) {
    EXPECT_GT(t.start_value, 0.0);
    EXPECT_NEAR(t.eps2, 6.0, 0.05) << "start " << t.start.transpose();
  }
  EXPECT_NEAR(result->eps2, 6.0, 0.05);
}

TEST(Alg1Test, HalvingFollowsTheAlgorithmLineByLine) {
  // V(x) = x, grad 1, survive iff x > 0. Start x0 = 1 (forced), alpha0 = 1.
  //   it 1: survive, l_prev = -inf != T  -> alpha 0.5, x = 0.5
  //   it 2: survive, l_prev = T          -> alpha 0.5, x = 0.0
  //   it 3: fail (x = 0 is not > 0), l_prev = T -> alpha 0.25, x = 0.25
  //   it 4: survive, l_prev fail        -> alpha 0.125, x = 0.125
  LinearCritic critic(0.0);
  std::vector<double> seen;
  const RolloutFn rollout = [&](const Eigen::VectorXd& x) -> absl::StatusOr<int> {
    seen.push_back(x[0]);
    return x[0] > 0.0 ? 10 : 1;
  };
  Alg1Options o;
  o.step_size = 1.0;
  o.tolerance = 1e-9;
  o.t_max = 10;
  o.restarts = 1;
  o.max_iterations = 4;
  auto result = SearchEps2(critic, rollout, [](core::RandomStream&) { return Vec(1.0); }, o);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_EQ(seen.size(), 4u);
  EXPECT_DOUBLE_EQ(seen[0], 1.0);
  EXPECT_DOUBLE_EQ(seen[1], 0.5);
  EXPECT_DOUBLE_EQ(seen[2], 0.0);
  EXPECT_DOUBLE_EQ(seen[3], 0.25);
  const Alg1Trial& t = result->trials[0];
  EXPECT_DOUBLE_EQ(t.final_state[0], 0.125);
  EXPECT_DOUBLE_EQ(t.final_step_size, 0.125);
  EXPECT_EQ(t.iterations, 4);
  EXPECT_FALSE(t.converged);  // stopped by the cap
  EXPECT_EQ(result->converged_trials, 0);
  EXPECT_DOUBLE_EQ(result->eps2, 0.125);
}

TEST(Alg1Test, ZeroGradientStopsAfterOneRollout) {
  class Flat final : public SafetyCritic {
   public:
    double Q(const Eigen::VectorXd&, const Eigen::VectorXd&) override { return 1.0; }
    void SafeAction(const Eigen::VectorXd&, Eigen::VectorXd* u) override { *u = Vec(0.0); }
    double V(const Eigen::VectorXd&) override { return 1.0; }
    void GradV(const Eigen::VectorXd& x, Eigen::VectorXd* g) override {
      *g = Eigen::VectorXd::Zero(x.size());
    }
  } critic;
  Alg1Options o;
  o.restarts = 3;
  auto result = SearchEps2(
      critic, [](const Eigen::VectorXd&) -> absl::StatusOr<int> { return 200; },
      UniformBoxSampler(Vec(0.0), Vec(1.0)), o);
  ASSERT_TRUE(result.ok());
  for (const Alg1Trial& t : result->trials) EXPECT_EQ(t.iterations, 1);
  EXPECT_DOUBLE_EQ(result->eps2, 1.0);
}

TEST(Alg1Test, MaxOverBracketedTrialsSkipsPlateaus) {
  // V = 10 - |x|^2 but rollouts survive only where |x| < 2 (V > 6). A
  // start near the peak with a raw gradient and a coarse tolerance stops on
  // the plateau (|grad V| ~ 0) without ever failing a rollout.
  RadialCritic critic(10.0);
  const RolloutFn rollout = [](const Eigen::VectorXd& x) -> absl::StatusOr<int> {
    return SquaredNorm(x) < 4.0 ? 50 : 3;
  };
  int calls = 0;
  const SampleStartFn starts = [&](core::RandomStream&) {
    // Trial 0 on the plateau, trial 1 well off it.
    return ++calls == 1 ? Eigen::VectorXd(Eigen::Vector2d(0.01, 0.0))
                        : Eigen::VectorXd(Eigen::Vector2d(1.0, 1.0));
  };
  Alg1Options o;
  o.step_size = 0.25;
  o.tolerance = 1e-3;
  o.t_max = 50;
  o.restarts = 2;
  o.max_iterations = 500;
  auto all = SearchEps2(critic, rollout, starts, o);
  ASSERT_TRUE(all.ok());
  EXPECT_FALSE(all->trials[0].bracketed);
  EXPECT_TRUE(all->trials[1].bracketed);
  EXPECT_GT(all->trials[0].eps2, 9.9);  // stuck at the peak
  EXPECT_DOUBLE_EQ(all->eps2, all->trials[0].eps2);  // the thesis's max over all
  EXPECT_DOUBLE_EQ(all->eps2_all, all->eps2);
  EXPECT_FALSE(all->bracketed_only);
  calls = 0;
  o.max_over_bracketed_only = true;
  auto bracketed = SearchEps2(critic, rollout, starts, o);
  ASSERT_TRUE(bracketed.ok());
  EXPECT_TRUE(bracketed->bracketed_only);
  EXPECT_EQ(bracketed->bracketed_trials, 1);
  EXPECT_EQ(bracketed->best_trial, 1);
  EXPECT_NEAR(bracketed->eps2, 6.0, 0.05);
  EXPECT_GT(bracketed->eps2_all, 9.9);
}

TEST(Alg1Test, ProjectionKeepsTheStateInTheBox) {
  LinearCritic critic(-10.0);  // V > 0 everywhere in [0, 1]; rollouts always fail -> ascend
  Alg1Options o;
  o.restarts = 2;
  o.max_iterations = 50;
  o.state_low = Vec(0.0);
  o.state_high = Vec(1.0);
  auto result = SearchEps2(
      critic, [](const Eigen::VectorXd& x) -> absl::StatusOr<int> {
        EXPECT_GE(x[0], 0.0);
        EXPECT_LE(x[0], 1.0);
        return 0;
      },
      UniformBoxSampler(Vec(0.0), Vec(1.0)), o);
  ASSERT_TRUE(result.ok()) << result.status();
  for (const Alg1Trial& t : result->trials) {
    EXPECT_DOUBLE_EQ(t.final_state[0], 1.0);
    EXPECT_TRUE(t.converged);  // V stops changing at the face
  }
}

TEST(Alg1Test, Errors) {
  LinearCritic critic(0.3);
  const RolloutFn ok_rollout = [](const Eigen::VectorXd&) -> absl::StatusOr<int> { return 1; };
  Alg1Options o;
  o.restarts = 0;
  auto r = SearchEps2(critic, ok_rollout, UniformBoxSampler(Vec(0), Vec(1)), o);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr("restarts"));
  o = Alg1Options{};
  o.step_size = 0.0;
  EXPECT_THAT(ValidateAlg1Options(o).message(), HasSubstr("step_size"));
  o = Alg1Options{};
  o.tolerance = -1.0;
  EXPECT_THAT(ValidateAlg1Options(o).message(), HasSubstr("tolerance"));
  o = Alg1Options{};
  o.state_low = Vec(1.0);
  o.state_high = Vec(0.0);
  EXPECT_FALSE(ValidateAlg1Options(o).ok());
  o = Alg1Options{};
  o.state_low = Vec(0.0);
  EXPECT_FALSE(ValidateAlg1Options(o).ok());

  // No V > 0 anywhere in the sampled box.
  o = Alg1Options{};
  o.max_start_draws = 50;
  r = SearchEps2(critic, ok_rollout, UniformBoxSampler(Vec(-1), Vec(0)), o);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(r.status().message(), HasSubstr("V_safe > 0"));

  // Rollout errors are passed through, annotated.
  r = SearchEps2(
      critic,
      [](const Eigen::VectorXd&) -> absl::StatusOr<int> {
        return absl::InternalError("env broke");
      },
      UniformBoxSampler(Vec(1), Vec(2)), Alg1Options{});
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInternal);
  EXPECT_THAT(r.status().message(), HasSubstr("env broke"));
  EXPECT_THAT(r.status().message(), HasSubstr("alg1 trial 0"));

  // Missing callbacks.
  r = SearchEps2(critic, RolloutFn{}, UniformBoxSampler(Vec(1), Vec(2)), Alg1Options{});
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace cosafe::safety
