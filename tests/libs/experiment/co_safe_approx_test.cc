// Eq. 2.4's approximation error and the epsilon of r_co-safe (thesis Figs.
// 2.3-2.4): the measured error against the thesis's bound and its cause,
// epsilon = 0.1, one step by hand, determinism, options.
#include "libs/experiment/co_safe_approx.h"

#include <algorithm>
#include <cmath>
#include <memory>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/core/random.h"

namespace cosafe::experiment {
namespace {

using ::testing::HasSubstr;

ApproxErrorResult Measure(const ApproxErrorOptions& options, const sim::EgoPolicy& ego = nullptr) {
  absl::StatusOr<ApproxErrorResult> result = MeasureEq24Error(options, ego);
  EXPECT_TRUE(result.ok()) << result.status();
  return result.ok() ? *std::move(result) : ApproxErrorResult{};
}

const EpsilonDecisionRates& RateAt(const Eq24ErrorStats& stats, double epsilon) {
  for (const EpsilonDecisionRates& r : stats.rates) {
    if (std::abs(r.epsilon - epsilon) < 1e-12) return r;
  }
  ADD_FAILURE() << "no epsilon " << epsilon;
  return stats.rates.front();
}

// The thesis states max over conditions of mean |e| <= 0.001 and max |e| <=
// 0.02 (text under eq. 2.4). Our world (dt = 0.05 s, a_max = 2 m/s^2, PD
// ego, 3 agents, 20 rollouts, seed 1) measures, kThesis pairing: mean |e|
// 0.0346, max mean 0.0638, max 0.379; kSameTransition: 0.0273, 0.0374,
// 0.124. The bound is not met in units of h; the causes are first order in
// dt (next tests): the ego's acceleration, which j's constant-velocity model
// (eq. 2.2) does not see (|a_e| dt = 0.1 m/s of relative velocity per step,
// the dominant term while j's row is binding: truth ~ 0, approximation
// ~ -0.09), and eq. 2.4's one-step lag (c changes by alpha dh per step, up
// to 0.38 where j's QP switches on). In the observation's normalised h units
// (divided by obs_h_max - obs_h_min = 25) the figures are 0.0014 / 0.0026 /
// 0.015, the thesis's magnitudes, which may be what it reported.
TEST(CoSafeApproxTest, MeasuredErrorAgainstTheThesisBound) {
  const ApproxErrorResult r = Measure(ApproxErrorOptions{});
  const Eq24ErrorStats& t = r.thesis;
  EXPECT_EQ(t.samples, r.same_transition.samples);
  EXPECT_GT(t.samples, 10000);
  EXPECT_GT(t.active_samples, 1000);
  EXPECT_LE(t.mean_abs_error, 0.04);
  EXPECT_LE(t.max_mean_abs_error, 0.07);
  EXPECT_LE(t.max_abs_error, 0.40);
  EXPECT_LE(r.same_transition.mean_abs_error, 0.03);
  EXPECT_LE(r.same_transition.max_abs_error, 0.13);
  EXPECT_LE(t.max_mean_abs_error, t.max_abs_error);
  EXPECT_LE(t.mean_abs_error, t.max_mean_abs_error);
  // Not met in h units (documented above, not loosened silently).
  EXPECT_GT(t.max_mean_abs_error, 0.001);
  EXPECT_GT(t.max_abs_error, 0.02);
  // In normalised h units: the thesis's max |e| <= 0.02 holds.
  const double range = ApproxErrorOptions{}.world.obs_h_max - ApproxErrorOptions{}.world.obs_h_min;
  ASSERT_EQ(range, 25.0);
  EXPECT_LE(t.max_abs_error / range, 0.02);
  EXPECT_LE(t.mean_abs_error / range, 0.0015);
}

TEST(CoSafeApproxTest, ErrorIsFirstOrderInTheTimeStep) {
  ApproxErrorOptions coarse;
  coarse.rollouts = 5;
  ApproxErrorOptions fine = coarse;
  fine.world.dt = 0.01;
  fine.world.max_steps = 2000;  // the same 20 s
  const ApproxErrorResult a = Measure(coarse);
  const ApproxErrorResult b = Measure(fine);
  // dt / 5: measured ratios 0.21 (kThesis) and 0.19 (kSameTransition) on 20 rollouts.
  EXPECT_LT(b.thesis.mean_abs_error, 0.3 * a.thesis.mean_abs_error);
  EXPECT_LT(b.same_transition.mean_abs_error, 0.3 * a.same_transition.mean_abs_error);
}

TEST(CoSafeApproxTest, ConstantVelocityEgoMakesTheSameTransitionExact) {
  // A parked ego moves as j's model assumes: the realised value of the
  // transition is j's condition itself; only eq. 2.4's lag remains.
  ApproxErrorOptions options;
  options.rollouts = 5;
  const ApproxErrorResult r = Measure(options, [](const Eigen::VectorXd&) {
    return Eigen::VectorXd(Eigen::Vector2d::Zero());
  });
  EXPECT_LE(r.same_transition.max_abs_error, 1e-9);
  EXPECT_GT(r.thesis.max_abs_error, 1e-3);
}

// Fig. 2.4: with the PD ego, epsilon = 0.1 is the smallest threshold of the
// grid that misses no activation of a neighbour's constraint (false negative
// rate 0; 0.075 misses 5.5 %), and it has the fewest mismatches (4.1 %, all
// false positives: 4.9 % of the inactive steps). Measured with a random ego
// (ego_noise 2): 0.1 misses 3.2 %, 0.2 misses none.
TEST(CoSafeApproxTest, EpsilonPointOneIsTheSmallestWithoutMissedActivations) {
  const ApproxErrorResult r = Measure(ApproxErrorOptions{});
  for (const Eq24ErrorStats* s : {&r.thesis, &r.same_transition}) {
    EXPECT_EQ(RateAt(*s, 0.1).false_negatives, 0);
    EXPECT_GT(RateAt(*s, 0.075).false_negatives, 0);
    EXPECT_LT(RateAt(*s, 0.1).false_positive_rate, 0.06);
    // Ideal with the truth: epsilon = 0 (thesis §2.4.3.1); with eq. 2.4 it
    // misses ~40 % of the activations.
    EXPECT_GT(RateAt(*s, 0.0).false_negative_rate, 0.3);
    double best = 1.0;
    for (const EpsilonDecisionRates& e : s->rates) best = std::min(best, e.mismatch_rate);
    EXPECT_EQ(RateAt(*s, 0.1).mismatch_rate, best);
    // Rates are monotone in epsilon: more penalties, fewer misses.
    for (size_t i = 1; i < s->rates.size(); ++i) {
      EXPECT_GE(s->rates[i].false_positives, s->rates[i - 1].false_positives);
      EXPECT_LE(s->rates[i].false_negatives, s->rates[i - 1].false_negatives);
    }
  }
}

// h of agent i w.r.t. j with i's model (§2.5.2), written out.
double HandCbf(const safety::AgentState2D& i, const safety::AgentState2D& j, double d_s,
               double a_max) {
  const Eigen::Vector2d dp = i.p - j.p;
  const Eigen::Vector2d dv = i.v - j.v;
  const double d = dp.norm();
  const double root = d >= d_s ? std::sqrt(a_max * (d - d_s)) : -std::sqrt(a_max * (d_s - d));
  return dp.dot(dv) / d + root;
}

TEST(CoSafeApproxTest, OneStepByHand) {
  ApproxErrorOptions options;
  options.rollouts = 1;
  options.figure_rollout = 0;
  const ApproxErrorResult r = Measure(options);
  ASSERT_EQ(r.series.size(), 2u);
  // Replay rollout 0 and recompute step k's values from the states.
  auto world = sim::MultiAgentWorld::Create(options.world);
  ASSERT_TRUE(world.ok());
  Eigen::VectorXd obs;
  ASSERT_TRUE((*world)->Reset(core::DeriveSeed(options.seed, 0), &obs).ok());
  const int k = 40;
  std::vector<std::vector<safety::AgentState2D>> states;
  sim::StepResult step;
  for (int t = 0; t <= k; ++t) {
    states.push_back(
        {(*world)->agent_state(0), (*world)->agent_state(1), (*world)->agent_state(2)});
    const Eigen::Vector2d pd = (*world)->PdNominal(0);
    ASSERT_TRUE((*world)->Step(Eigen::VectorXd(pd), &step).ok());
  }
  for (int j = 1; j <= 2; ++j) {
    const sim::AgentSpec& spec = (*world)->scenario().agents[static_cast<size_t>(j)];
    const Eq24Series& s = r.series[static_cast<size_t>(j - 1)];
    ASSERT_EQ(s.step[static_cast<size_t>(k - 1)], k);
    const double h_k = HandCbf(states[k][j], states[k][0], spec.d_s, 2.0);
    const double h_km1 = HandCbf(states[k - 1][j], states[k - 1][0], spec.d_s, 2.0);
    EXPECT_NEAR(s.h[static_cast<size_t>(k - 1)], h_k, 1e-9);
    EXPECT_NEAR(s.approx[static_cast<size_t>(k - 1)], h_k - (1.0 - spec.alpha) * h_km1, 1e-9);
    // Truth: j's applied action, the ego at constant velocity.
    safety::AgentState2D j_next = states[k][j];
    const Eigen::Vector2d applied = (*world)->applied_action(j);  // a_{j,k}
    j_next.p += 0.05 * j_next.v + 0.5 * 0.05 * 0.05 * applied;
    j_next.v += 0.05 * applied;
    safety::AgentState2D ego_cv = states[k][0];
    ego_cv.p += 0.05 * ego_cv.v;
    const double truth = HandCbf(j_next, ego_cv, spec.d_s, 2.0) - (1.0 - spec.alpha) * h_k;
    EXPECT_NEAR(s.truth[static_cast<size_t>(k - 1)], truth, 1e-9);
  }
}

TEST(CoSafeApproxTest, DeterministicForASeed) {
  ApproxErrorOptions options;
  options.rollouts = 4;
  options.ego_noise = 1.5;
  const ApproxErrorResult a = Measure(options);
  const ApproxErrorResult b = Measure(options);
  EXPECT_EQ(a.thesis.mean_abs_error, b.thesis.mean_abs_error);
  EXPECT_EQ(a.thesis.max_abs_error, b.thesis.max_abs_error);
  EXPECT_EQ(a.figure_rollout, b.figure_rollout);
  ASSERT_EQ(a.series.size(), b.series.size());
  for (size_t j = 0; j < a.series.size(); ++j) {
    EXPECT_EQ(a.series[j].truth, b.series[j].truth);
    EXPECT_EQ(a.series[j].approx, b.series[j].approx);
  }
  options.seed = 2;
  EXPECT_NE(Measure(options).thesis.mean_abs_error, a.thesis.mean_abs_error);
}

TEST(CoSafeApproxTest, SeriesAndFigureRolloutSelection) {
  ApproxErrorOptions options;
  options.rollouts = 3;
  const ApproxErrorResult best = Measure(options);
  options.figure_rollout = 2;
  const ApproxErrorResult fixed = Measure(options);
  EXPECT_EQ(fixed.figure_rollout, 2);
  for (const Eq24Series& s : fixed.series) {
    EXPECT_EQ(s.rollout, 2);
    EXPECT_EQ(s.truth.size(), s.step.size());
    EXPECT_EQ(s.approx.size(), s.step.size());
    EXPECT_EQ(s.approx_same.size(), s.step.size());
    EXPECT_EQ(s.h.size(), s.step.size());
    EXPECT_EQ(s.observed_alpha.size(), s.step.size());
    ASSERT_FALSE(s.step.empty());
    EXPECT_EQ(s.step.front(), 1);
    // kThesis is kSameTransition one step later.
    for (size_t i = 1; i < s.step.size(); ++i) EXPECT_EQ(s.approx[i], s.approx_same[i - 1]);
    for (double a : s.observed_alpha) EXPECT_EQ(a, s.alpha);  // kKnown
  }
  EXPECT_GE(best.figure_rollout, 0);
  EXPECT_LT(best.figure_rollout, 3);
  EXPECT_EQ(best.alpha_estimate.mean_abs_error, 0.0);
}

// Eq. 2.1 estimates over random PD rollouts (world kEstimated): measured
// mean |alpha_hat - alpha| 0.53 (0.49 on active steps), mean -0.52: biased
// low, because the PD ego accelerates (sim/multi_agent_world.h, AlphaFit).
TEST(CoSafeApproxTest, EstimatedAlphaErrorIsReported) {
  ApproxErrorOptions options;
  options.world.alpha_source = sim::AlphaSource::kEstimated;
  const ApproxErrorResult r = Measure(options);
  EXPECT_EQ(r.alpha_estimate.samples, r.thesis.samples);
  EXPECT_GT(r.alpha_estimate.mean_abs_error, 0.0);
  EXPECT_LE(r.alpha_estimate.mean_abs_error, 0.6);
  EXPECT_LT(r.alpha_estimate.mean_error, 0.0);
  // The observation source does not change the dynamics or the truth.
  const ApproxErrorResult known = Measure(ApproxErrorOptions{});
  EXPECT_EQ(r.thesis.mean_abs_error, known.thesis.mean_abs_error);
}

TEST(CoSafeApproxTest, OptionErrorsNameTheField) {
  auto expect_error = [](const ApproxErrorOptions& o, const char* field) {
    absl::StatusOr<ApproxErrorResult> r = MeasureEq24Error(o);
    ASSERT_FALSE(r.ok()) << field;
    EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(r.status().message(), HasSubstr(field));
  };
  ApproxErrorOptions o;
  auto b = o;
  b.rollouts = 0;
  expect_error(b, "rollouts");
  b = o;
  b.world.num_agents = 1;
  expect_error(b, "num_agents");
  b = o;
  b.ego_noise = -1.0;
  expect_error(b, "ego_noise");
  b = o;
  b.ego_noise_hold = 0;
  expect_error(b, "ego_noise_hold");
  b = o;
  b.epsilons = {};
  expect_error(b, "epsilons");
  b = o;
  b.epsilons = {0.1, std::nan("")};
  expect_error(b, "epsilons");
  b = o;
  b.figure_rollout = 20;
  expect_error(b, "figure_rollout");
  b = o;
  b.active_tolerance = -1.0;
  expect_error(b, "active_tolerance");
  b = o;
  b.world.dt = 0.0;
  expect_error(b, "dt");
  b = o;
  b.rollouts = 1;
  absl::StatusOr<ApproxErrorResult> bad =
      MeasureEq24Error(b, [](const Eigen::VectorXd&) { return Eigen::VectorXd::Zero(3); });
  ASSERT_FALSE(bad.ok());
  EXPECT_THAT(bad.status().message(), HasSubstr("2-vector"));
}

}  // namespace
}  // namespace cosafe::experiment
