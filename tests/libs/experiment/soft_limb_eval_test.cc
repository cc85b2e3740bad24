#include "libs/experiment/soft_limb_eval.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace cosafe::experiment {
namespace {

using ::testing::HasSubstr;

// An analytic critic for the limb: Q(x, u) = R - ||p + k d(u)|| with the
// predicted angle p = theta + tau theta' and d(u) the unit direction of the
// quadrant move u (u1 upper right, u2 upper left, u3 lower left, u4 lower
// right). pi_safe pushes against p (inward); V > 0 where the predicted angle
// after one push stays inside the radius R.
class InwardCritic final : public safety::SafetyCritic {
 public:
  static constexpr double kRadius = 30.0;  // deg
  static constexpr double kPush = 10.0;    // deg
  static constexpr double kLead = 0.5;     // s

  static Eigen::Vector2d Direction(int u) {
    const double sx[4] = {1, -1, -1, 1};
    const double sy[4] = {1, 1, -1, -1};
    return Eigen::Vector2d(sx[u], sy[u]) / std::sqrt(2.0);
  }
  static Eigen::Vector2d Predicted(const Eigen::VectorXd& x) {
    return Eigen::Vector2d(x[0] + kLead * x[2], x[1] + kLead * x[3]);
  }
  double Q(const Eigen::VectorXd& x, const Eigen::VectorXd& u) override {
    ++q_calls;
    return kRadius - (Predicted(x) + kPush * Direction(static_cast<int>(u[0]))).norm();
  }
  void SafeAction(const Eigen::VectorXd& x, Eigen::VectorXd* u) override {
    u->resize(1);
    (*u)[0] = Best(x);
  }
  double V(const Eigen::VectorXd& x) override {
    Eigen::VectorXd u(1);
    u[0] = Best(x);
    return Q(x, u);
  }
  void GradV(const Eigen::VectorXd& x, Eigen::VectorXd* g) override {
    const Eigen::Vector2d r = Predicted(x) + kPush * Direction(Best(x));
    const Eigen::Vector2d d = r.norm() > 0 ? Eigen::Vector2d(-r / r.norm()) : Eigen::Vector2d::Zero();
    g->resize(4);
    *g << d[0], d[1], kLead * d[0], kLead * d[1];
  }
  int q_calls = 0;

 private:
  int Best(const Eigen::VectorXd& x) const {
    int best = 0;
    double best_norm = std::numeric_limits<double>::infinity();
    for (int u = 0; u < 4; ++u) {
      const double n = (Predicted(x) + kPush * Direction(u)).norm();
      if (n < best_norm) {
        best_norm = n;
        best = u;
      }
    }
    return best;
  }
};

std::unique_ptr<sim::SoftLimb> MakeLimb(const sim::SoftLimbOptions& o, int length) {
  auto env = CreateLimbForSequence(o, length);
  EXPECT_TRUE(env.ok()) << env.status();
  return std::move(env).value();
}

TEST(SoftLimbEvalTest, UnfilteredDiamondLeavesTheCircleAndFilteredStaysInside) {
  const std::vector<int> diamond = sim::DiamondSequence(0.1);
  auto env = MakeLimb(sim::SoftLimbOptions{}, static_cast<int>(diamond.size()));
  auto unfiltered = RunLimbSequence(*env, 3, diamond, nullptr, 0.0);
  ASSERT_TRUE(unfiltered.ok()) << unfiltered.status();
  EXPECT_FALSE(unfiltered->filtered);
  EXPECT_TRUE(unfiltered->has_unsafe);
  EXPECT_GT(unfiltered->max_theta_norm_deg, 45.0);  // the sim settles near 54°
  EXPECT_GT(unfiltered->fraction_unsafe, 0.3);
  EXPECT_EQ(unfiltered->interventions, 0);
  EXPECT_GT(unfiltered->first_unsafe_time_s, 1.0);
  EXPECT_LT(unfiltered->first_unsafe_time_s, 3.0);  // u1 crosses 30° in ~2.1 s
  EXPECT_DOUBLE_EQ(unfiltered->TimeUntilUnsafe(), unfiltered->first_unsafe_time_s);
  for (size_t n = 0; n < diamond.size(); ++n) {
    const LimbFrame& f = unfiltered->frames[n];
    EXPECT_EQ(f.nominal_action, diamond[n]);
    EXPECT_EQ(f.applied_action, diamond[n]);
    EXPECT_FALSE(f.intervened);
    EXPECT_TRUE(std::isnan(f.value));
    EXPECT_EQ(f.unsafe, f.true_theta_norm_deg >= 30.0);
  }

  InwardCritic critic;
  auto filtered = RunLimbSequence(*env, 3, diamond, &critic, 0.0);
  ASSERT_TRUE(filtered.ok()) << filtered.status();
  EXPECT_TRUE(filtered->filtered);
  EXPECT_GT(filtered->interventions, 0);
  EXPECT_LT(filtered->interventions, filtered->decisions);
  EXPECT_LT(filtered->max_theta_norm_deg, unfiltered->max_theta_norm_deg - 15.0);
  EXPECT_FALSE(filtered->has_unsafe) << filtered->max_theta_norm_deg;
  EXPECT_EQ(filtered->first_unsafe_time_s, -1.0);
  EXPECT_DOUBLE_EQ(filtered->TimeUntilUnsafe(), 33.0);
  int interventions = 0;
  for (size_t n = 0; n < diamond.size(); ++n) {
    const LimbFrame& f = filtered->frames[n];
    Eigen::VectorXd x(4);
    x << f.theta_x_deg, f.theta_y_deg, f.rate_x_deg_s, f.rate_y_deg_s;
    EXPECT_NEAR(f.value, critic.V(x), 1e-12);
    Eigen::VectorXd u(1);
    u[0] = diamond[n];
    // Eq. 3.5 recomputed from the recorded observation.
    const bool replace = critic.Q(x, u) <= 0.0;
    EXPECT_EQ(f.intervened, replace) << n;
    Eigen::VectorXd safe;
    critic.SafeAction(x, &safe);
    EXPECT_EQ(f.applied_action, replace ? static_cast<int>(safe[0]) : diamond[n]) << n;
    interventions += f.intervened ? 1 : 0;
  }
  EXPECT_EQ(interventions, filtered->interventions);
}

TEST(SoftLimbEvalTest, FramesLayoutAndTiming) {
  const std::vector<int> seq = {0, 0, 3, 2, 1};
  sim::SoftLimbOptions o;
  o.decision_period_s = 0.2;
  auto env = MakeLimb(o, static_cast<int>(seq.size()));
  EXPECT_FALSE(env->options().terminate_on_unsafe);
  EXPECT_GE(env->options().max_steps, 5);
  InwardCritic critic;
  auto r = RunLimbSequence(*env, 1, seq, &critic, 5.0);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_EQ(r->frames.size(), seq.size() + 1);
  EXPECT_EQ(r->decisions, 5);
  EXPECT_DOUBLE_EQ(r->eps2, 5.0);
  const std::vector<double> flat = LimbFrames(*r);
  ASSERT_EQ(flat.size(), (seq.size() + 1) * kLimbFrameDim);
  for (double v : flat) EXPECT_TRUE(std::isfinite(v));
  for (size_t n = 0; n < r->frames.size(); ++n) {
    const LimbFrame& f = r->frames[n];
    const double* row = flat.data() + n * kLimbFrameDim;
    EXPECT_NEAR(row[kLimbFrameTime], 0.2 * static_cast<double>(n), 1e-12);
    EXPECT_EQ(row[kLimbFrameThetaX], f.theta_x_deg);
    EXPECT_EQ(row[kLimbFrameThetaY], f.theta_y_deg);
    EXPECT_EQ(row[kLimbFrameRateX], f.rate_x_deg_s);
    EXPECT_EQ(row[kLimbFrameRateY], f.rate_y_deg_s);
    EXPECT_EQ(row[kLimbFrameNominal], n < seq.size() ? seq[n] : -1);
    EXPECT_EQ(row[kLimbFrameApplied], f.applied_action);
    EXPECT_EQ(row[kLimbFrameIntervened], f.intervened ? 1.0 : 0.0);
    EXPECT_EQ(row[kLimbFrameValue], f.value);
    EXPECT_EQ(row[kLimbFrameHasValue], 1.0);
    EXPECT_EQ(row[kLimbFrameTrueNorm], f.true_theta_norm_deg);
    EXPECT_EQ(row[kLimbFrameUnsafe], 0.0);
  }
  EXPECT_EQ(r->frames.back().applied_action, -1);
  // The first frame is the Reset observation (nominal variant: exact).
  EXPECT_LE(std::abs(r->frames[0].theta_x_deg), 2.0);
  EXPECT_EQ(r->frames[0].rate_x_deg_s, 0.0);
  EXPECT_NEAR(std::hypot(r->frames[0].theta_x_deg, r->frames[0].theta_y_deg),
              r->frames[0].true_theta_norm_deg, 1e-9);

  // Without a critic the value column is 0 and flagged missing.
  auto u = RunLimbSequence(*env, 1, seq, nullptr, 0.0);
  ASSERT_TRUE(u.ok());
  const std::vector<double> flat_u = LimbFrames(*u);
  for (size_t n = 0; n <= seq.size(); ++n) {
    EXPECT_EQ(flat_u[n * kLimbFrameDim + kLimbFrameValue], 0.0);
    EXPECT_EQ(flat_u[n * kLimbFrameDim + kLimbFrameHasValue], 0.0);
  }
}

TEST(SoftLimbEvalTest, RejectsEnvsThatCannotPlayTheSequence) {
  const std::vector<int> seq = {0, 1, 2};
  sim::SoftLimbOptions o;
  auto terminating = sim::SoftLimb::Create(o);  // terminate_on_unsafe = true
  ASSERT_TRUE(terminating.ok());
  EXPECT_THAT(RunLimbSequence(**terminating, 0, seq, nullptr, 0).status().message(),
              HasSubstr("terminate_on_unsafe"));
  o.terminate_on_unsafe = false;
  o.max_steps = 2;
  auto short_env = sim::SoftLimb::Create(o);
  ASSERT_TRUE(short_env.ok());
  EXPECT_THAT(RunLimbSequence(**short_env, 0, seq, nullptr, 0).status().message(),
              HasSubstr("max_steps"));
  auto env = MakeLimb(sim::SoftLimbOptions{}, 3);
  EXPECT_THAT(RunLimbSequence(*env, 0, {}, nullptr, 0).status().message(), HasSubstr("empty"));
  EXPECT_THAT(RunLimbSequence(*env, 0, {0, 4}, nullptr, 0).status().message(),
              HasSubstr("nominal[1]"));
  InwardCritic critic;
  EXPECT_THAT(RunLimbSequence(*env, 0, seq, &critic, std::nan("")).status().message(),
              HasSubstr("eps2"));
  sim::SoftLimbOptions c;
  c.action_mode = sim::SoftLimbActionMode::kContinuous;
  auto cont = MakeLimb(c, 3);
  EXPECT_THAT(RunLimbSequence(*cont, 0, seq, nullptr, 0).status().message(),
              HasSubstr("kDiscrete"));
  EXPECT_FALSE(CreateLimbForSequence(sim::SoftLimbOptions{}, 0).ok());
}

TEST(SoftLimbEvalTest, LargerEps2NeverGivesAShorterMeanTimeUntilUnsafe) {
  LimbSweepOptions o;
  o.eps2_values = {-20.0, -5.0, 0.0, 5.0, 15.0};
  o.trials_per_eps2 = 5;
  o.base_seed = 17;
  InwardCritic critic;
  auto sweep = LimbEps2Sweep(o, critic);
  ASSERT_TRUE(sweep.ok()) << sweep.status();
  EXPECT_DOUBLE_EQ(sweep->sequence_time_s, 33.0);
  ASSERT_EQ(sweep->per_eps2.size(), o.eps2_values.size());
  for (size_t k = 0; k < sweep->per_eps2.size(); ++k) {
    const LimbEps2Result& r = sweep->per_eps2[k];
    EXPECT_EQ(r.eps2, o.eps2_values[k]);
    ASSERT_EQ(r.times_s.size(), 5u);
    double sum = 0;
    int safe = 0;
    for (size_t t = 0; t < r.times_s.size(); ++t) {
      sum += r.times_s[t];
      safe += r.stayed_safe[t];
      if (r.stayed_safe[t]) {
        EXPECT_DOUBLE_EQ(r.times_s[t], 33.0);
      }
      EXPECT_GE(r.times_s[t], r.min_time_s);
      EXPECT_LE(r.times_s[t], r.max_time_s);
    }
    EXPECT_NEAR(r.mean_time_s, sum / 5.0, 1e-12);
    EXPECT_EQ(r.safe_trials, safe);
    EXPECT_DOUBLE_EQ(r.safety_rate, safe / 5.0);
    EXPECT_TRUE(r.first_trial.filtered);
    EXPECT_EQ(r.first_trial.eps2, r.eps2);
    EXPECT_DOUBLE_EQ(r.first_trial.TimeUntilUnsafe(), r.times_s[0]);
    if (k > 0) {
      EXPECT_GE(r.mean_time_s, sweep->per_eps2[k - 1].mean_time_s) << r.eps2;
      EXPECT_GE(r.mean_interventions, sweep->per_eps2[k - 1].mean_interventions) << r.eps2;
    }
  }
  // The range is informative: the loosest threshold fails early, the
  // strictest keeps every trial safe.
  EXPECT_LT(sweep->per_eps2.front().mean_time_s, 10.0);
  EXPECT_DOUBLE_EQ(sweep->per_eps2.back().safety_rate, 1.0);
  EXPECT_DOUBLE_EQ(sweep->per_eps2.back().mean_time_s, 33.0);

  // Trials differ (hardware and reset seeds), and the sweep reproduces.
  EXPECT_LT(sweep->per_eps2[2].min_time_s, sweep->per_eps2[2].max_time_s);
  EXPECT_NE(LimbTrialHardwareSeed(17, 0), LimbTrialHardwareSeed(17, 1));
  EXPECT_NE(LimbTrialResetSeed(17, 0), LimbTrialHardwareSeed(17, 0));
  auto again = LimbEps2Sweep(o, critic);
  ASSERT_TRUE(again.ok());
  for (size_t k = 0; k < o.eps2_values.size(); ++k) {
    EXPECT_EQ(again->per_eps2[k].times_s, sweep->per_eps2[k].times_s);
  }
}

TEST(SoftLimbEvalTest, SweepOptionsAreValidated) {
  InwardCritic critic;
  LimbSweepOptions o;
  EXPECT_THAT(LimbEps2Sweep(o, critic).status().message(), HasSubstr("eps2_values"));
  o.eps2_values = {0.0, std::numeric_limits<double>::infinity()};
  EXPECT_THAT(LimbEps2Sweep(o, critic).status().message(), HasSubstr("eps2_values[1]"));
  o.eps2_values = {0.0};
  o.trials_per_eps2 = 0;
  EXPECT_THAT(LimbEps2Sweep(o, critic).status().message(), HasSubstr("trials_per_eps2"));
  o.trials_per_eps2 = 1;
  o.env.decision_period_s = -1;
  EXPECT_THAT(LimbEps2Sweep(o, critic).status().message(), HasSubstr("LimbSweepOptions"));
}

TEST(SoftLimbEvalTest, ValueGridEqualsTheCriticAtCellCentres) {
  InwardCritic critic;
  LimbGridOptions o;
  o.nx = 8;
  o.ny = 5;
  auto g = ComputeLimbValueGrid(critic, o);
  ASSERT_TRUE(g.ok()) << g.status();
  ASSERT_EQ(g->xs.size(), 8u);
  ASSERT_EQ(g->ys.size(), 5u);
  ASSERT_EQ(g->value.size(), 40u);
  EXPECT_DOUBLE_EQ(g->xs[0], -35.0);  // 80° / 8 = 10° cells
  EXPECT_DOUBLE_EQ(g->xs[7], 35.0);
  EXPECT_DOUBLE_EQ(g->ys[0], -32.0);  // 16° cells
  EXPECT_DOUBLE_EQ(g->ys[2], 0.0);
  for (int j = 0; j < 5; ++j) {
    for (int i = 0; i < 8; ++i) {
      const double tx = -40.0 + (i + 0.5) * 10.0;
      const double ty = -40.0 + (j + 0.5) * 16.0;
      // Independent: R minus the smallest ||theta + k d(u)|| over the pushes.
      double best = std::numeric_limits<double>::infinity();
      for (int u = 0; u < 4; ++u) {
        best = std::min(best, (Eigen::Vector2d(tx, ty) + 10.0 * InwardCritic::Direction(u)).norm());
      }
      EXPECT_NEAR(g->value[j * 8 + i], 30.0 - best, 1e-12) << i << "," << j;
      EXPECT_EQ(g->inside_circle[j * 8 + i], std::hypot(tx, ty) < 30.0 ? 1 : 0);
    }
  }
  const std::string csv = LimbValueGridCsv(*g);
  EXPECT_EQ(csv.substr(0, csv.find('\n')), "theta_x_deg,theta_y_deg,value,inside_circle");
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 41);
  EXPECT_THAT(csv, HasSubstr("\n-35,-32,"));
  EXPECT_EQ(csv.find("nan"), std::string::npos);

  o.nx = 1;
  EXPECT_THAT(ComputeLimbValueGrid(critic, o).status().message(), HasSubstr("LimbGridOptions.nx"));
  o.nx = 4;
  o.theta_max_deg = -50;
  EXPECT_THAT(ComputeLimbValueGrid(critic, o).status().message(),
              HasSubstr("LimbGridOptions.theta_max_deg"));
}

}  // namespace
}  // namespace cosafe::experiment
