#include "libs/sim/soft_limb.h"

#include <cmath>
#include <cstdlib>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/support/alloc_counter.h"

namespace cosafe::sim {
namespace {

using ::testing::HasSubstr;

constexpr double kDecision = 0.1;  // s, default decision period

std::unique_ptr<SoftLimb> Make(const SoftLimbOptions& options) {
  auto env = SoftLimb::Create(options);
  EXPECT_TRUE(env.ok()) << env.status();
  return std::move(env).value();
}

SoftLimbOptions Continuous() {
  SoftLimbOptions o;
  o.action_mode = SoftLimbActionMode::kContinuous;
  o.terminate_on_unsafe = false;
  o.max_steps = 100000;
  return o;
}

Eigen::VectorXd Vec(std::initializer_list<double> values) {
  Eigen::VectorXd v(static_cast<Eigen::Index>(values.size()));
  Eigen::Index i = 0;
  for (double x : values) v[i++] = x;
  return v;
}

// Rest: theta = 0, rates 0, every coil at the 25 °C ambient.
Eigen::VectorXd Rest() { return Vec({0, 0, 0, 0, 25, 25, 25, 25}); }

double Norm(const Eigen::VectorXd& state) { return std::hypot(state[0], state[1]); }

// Element-wise closeness (Eigen's isApprox trips a GCC 12 AVX-512 warning).
void ExpectNear(const Eigen::VectorXd& actual, const Eigen::VectorXd& expected, double tol) {
  ASSERT_EQ(actual.size(), expected.size());
  for (Eigen::Index i = 0; i < actual.size(); ++i) EXPECT_NEAR(actual[i], expected[i], tol) << i;
}

TEST(SoftLimbTest, OneDecisionFromRestMatchesHandComputedHeating) {
  auto env = Make(Continuous());
  Eigen::VectorXd obs;
  ASSERT_TRUE(env->SetState(Rest(), &obs).ok());
  StepResult r;
  // Up coil at 100 % duty for one 0.1 s decision. With constant duty the
  // thermal ODE C dT/dt = P - k (T - Ta) has the closed form
  //   T(t) = Ta + (P/k) (1 - exp(-t k / C)),  P/k = 3.5 / 0.01 = 350 °C,
  //   k/C = 0.01 / 0.08 = 0.125 1/s,  1 - exp(-0.0125) = 0.0124222...,
  // so T_up(0.1 s) = 25 + 350 * 0.0124222 = 25 + 4.34777 = 29.34777 °C.
  ASSERT_TRUE(env->Step(Vec({1, 0, 0, 0}), &r).ok());
  const Eigen::VectorXd s = env->State();
  EXPECT_NEAR(s[4], 29.347769827141494, 1e-9);
  EXPECT_DOUBLE_EQ(s[5], 25.0);  // unheated coils: no net heat flow at ambient
  EXPECT_DOUBLE_EQ(s[6], 25.0);
  EXPECT_DOUBLE_EQ(s[7], 25.0);
  // Far below the 90 °C transition (sigma(-12.1) ~ 5e-6) the limb barely moves;
  // left and right are identical, so theta_x stays exactly 0.
  EXPECT_DOUBLE_EQ(s[0], 0.0);
  EXPECT_GT(s[1], 0.0);
  EXPECT_LT(s[1], 1e-3);
  EXPECT_EQ(r.observation.size(), 4);
  EXPECT_DOUBLE_EQ(r.observation[1], s[1]);
  EXPECT_NEAR(r.info.signed_distance, 30.0 - Norm(s), 1e-12);
}

// An independent forward-Euler integration (dt = 1e-6 s) of the documented
// ODE with the default parameters, from a state inside the transition band.
TEST(SoftLimbTest, OneDecisionMatchesIndependentIntegration) {
  auto env = Make(Continuous());
  const Eigen::VectorXd start = Vec({5, -3, 10, 0, 90, 25, 60, 95});
  const Eigen::VectorXd duty = Vec({0.5, 0, 0, 1.0});
  Eigen::VectorXd obs;
  ASSERT_TRUE(env->SetState(start, &obs).ok());
  StepResult r;
  ASSERT_TRUE(env->Step(duty, &r).ok());

  const double pi = 3.14159265358979323846;
  double th[2] = {5 * pi / 180, -3 * pi / 180};
  double w[2] = {10 * pi / 180, 0};
  double t[4] = {90, 25, 60, 95};
  const double c = 0.08, k = 0.01, p = 3.5, ta = 25, ttr = 90, width = 5;
  const double j = 2e-4, kth = 6e-3, damp = 2e-3, kact = 4e-3;
  const double dt = 1e-6;
  for (int n = 0; n < 100000; ++n) {
    double f[4];
    for (int i = 0; i < 4; ++i) f[i] = kact / (1 + std::exp(-(t[i] - ttr) / width));
    const double ax = (f[3] - f[2] - kth * th[0] - damp * w[0]) / j;
    const double ay = (f[0] - f[1] - kth * th[1] - damp * w[1]) / j;
    for (int i = 0; i < 4; ++i) t[i] += dt * (p * duty[i] - k * (t[i] - ta)) / c;
    th[0] += dt * w[0];
    th[1] += dt * w[1];
    w[0] += dt * ax;
    w[1] += dt * ay;
  }
  const Eigen::VectorXd s = env->State();
  EXPECT_NEAR(s[0], th[0] * 180 / pi, 1e-3);
  EXPECT_NEAR(s[1], th[1] * 180 / pi, 1e-3);
  EXPECT_NEAR(s[2], w[0] * 180 / pi, 1e-2);
  EXPECT_NEAR(s[3], w[1] * 180 / pi, 1e-2);
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(s[4 + i], t[i], 1e-4) << i;
  // The hot right coil pulls +x harder than the 60 °C left one.
  EXPECT_GT(s[2], 10.0);
}

TEST(SoftLimbTest, DiamondSequenceLayout) {
  const std::vector<int> seq = DiamondSequence(kDecision);
  ASSERT_EQ(seq.size(), 330u);  // 33 s at 10 Hz
  EXPECT_EQ(seq[0], 0);         // u1 for 3 s
  EXPECT_EQ(seq[29], 0);
  EXPECT_EQ(seq[30], 3);        // u4 for 3 s
  EXPECT_EQ(seq[60], 2);        // u3 for 6 s
  EXPECT_EQ(seq[119], 2);
  EXPECT_EQ(seq[120], 1);       // u2 for 12 s
  EXPECT_EQ(seq[239], 1);
  EXPECT_EQ(seq[240], 0);       // u1 for 6 s
  EXPECT_EQ(seq[300], 2);       // u3 for 3 s
  EXPECT_EQ(seq[329], 2);
  EXPECT_EQ(DiamondSequence(0.5).size(), 66u);
  EXPECT_TRUE(DiamondSequence(0.0).empty());
  EXPECT_TRUE(DiamondSequence(std::numeric_limits<double>::quiet_NaN()).empty());
}

TEST(SoftLimbTest, UnfilteredDiamondLeavesTheSafeCircle) {
  SoftLimbOptions o;
  o.terminate_on_unsafe = false;
  const std::vector<int> seq = DiamondSequence(kDecision);
  o.max_steps = static_cast<int>(seq.size());
  auto env = Make(o);
  ASSERT_TRUE(env->Reset(3).ok());
  StepResult r;
  double max_norm = 0;
  int unsafe_steps = 0;
  for (size_t n = 0; n < seq.size(); ++n) {
    ASSERT_TRUE(env->Step(Vec({static_cast<double>(seq[n])}), &r).ok());
    max_norm = std::max(max_norm, env->ThetaNormDeg());
    unsafe_steps += r.info.unsafe ? 1 : 0;
    EXPECT_EQ(r.info.cost, r.info.unsafe ? 1.0 : 0.0);
    EXPECT_EQ(r.info.unsafe, env->ThetaNormDeg() >= 30.0) << n;
    EXPECT_NEAR(r.info.signed_distance, 30.0 - env->ThetaNormDeg(), 1e-12);
    EXPECT_FALSE(r.terminated);
    if (n == 29) {  // after u1 (upper right) for 3 s
      EXPECT_GT(r.observation[0], 0);
      EXPECT_GT(r.observation[1], 0);
    }
  }
  EXPECT_GT(max_norm, 30.0);
  EXPECT_GT(unsafe_steps, 0);
  EXPECT_TRUE(r.truncated);
}

TEST(SoftLimbTest, EachPairHeldCrossesThirtyDegreesWithinThreeSeconds) {
  SoftLimbOptions o;
  o.terminate_on_unsafe = false;
  o.max_steps = 1000;
  const double sign_x[4] = {+1, -1, -1, +1};  // u1 UR, u2 UL, u3 LL, u4 LR
  const double sign_y[4] = {+1, +1, -1, -1};
  for (int a = 0; a < 4; ++a) {
    auto env = Make(o);
    Eigen::VectorXd obs;
    ASSERT_TRUE(env->SetState(Rest(), &obs).ok());
    StepResult r;
    int n = 0;
    while (env->ThetaNormDeg() <= 30.0 && n < 100) {
      ASSERT_TRUE(env->Step(Vec({static_cast<double>(a)}), &r).ok());
      ++n;
    }
    EXPECT_LE(n * kDecision, 3.0 + 1e-9) << "action " << a;
    EXPECT_GT(n * kDecision, 1.0) << "action " << a;  // not instantaneous
    EXPECT_GT(sign_x[a] * r.observation[0], 15.0) << a;
    EXPECT_GT(sign_y[a] * r.observation[1], 15.0) << a;
    // Held for 30 s the limb settles well beyond the boundary.
    for (int m = 0; m < 300; ++m) ASSERT_TRUE(env->Step(Vec({static_cast<double>(a)}), &r).ok());
    EXPECT_GT(env->ThetaNormDeg(), 45.0) << a;
    EXPECT_LT(env->ThetaNormDeg(), 60.0) << a;
    EXPECT_NEAR(std::abs(r.observation[2]) + std::abs(r.observation[3]), 0.0, 0.1) << a;
  }
}

TEST(SoftLimbTest, AllCoilsOffCoolsBackTowardRest) {
  auto env = Make(Continuous());
  Eigen::VectorXd obs;
  ASSERT_TRUE(env->SetState(Rest(), &obs).ok());
  StepResult r;
  for (int n = 0; n < 30; ++n) ASSERT_TRUE(env->Step(Vec({1, 0, 0, 1}), &r).ok());  // 3 s
  const Eigen::VectorXd hot = env->State();
  ASSERT_GT(Norm(hot), 30.0);
  ASSERT_GT(hot[4], 120.0);
  // Do nothing: within 10 s the limb is back below 5°, within 30 s below 1°
  // and the coils within 5 °C of ambient (tau = 8 s).
  double t_below5 = -1;
  double previous_up = hot[4];
  for (int n = 1; n <= 300; ++n) {
    ASSERT_TRUE(env->Step(Vec({0, 0, 0, 0}), &r).ok());
    const Eigen::VectorXd s = env->State();
    EXPECT_LT(s[4], previous_up);  // passive cooling is monotone
    previous_up = s[4];
    if (t_below5 < 0 && Norm(s) < 5.0) t_below5 = n * kDecision;
  }
  EXPECT_GT(t_below5, 0);
  EXPECT_LT(t_below5, 10.0);
  const Eigen::VectorXd s = env->State();
  EXPECT_LT(Norm(s), 1.0);
  for (int i = 4; i < 8; ++i) EXPECT_NEAR(s[i], 25.0, 5.0) << i;
}

// Heating: time to bend past 30° from rest under u1. Cooling: after the
// 3 s hold of the diamond's first segment, time from release until
// ||theta|| < 5° with every coil off (discrete off action).
TEST(SoftLimbTest, CoolingIsSeveralTimesSlowerThanHeating) {
  SoftLimbOptions o;
  o.terminate_on_unsafe = false;
  o.include_off_action = true;
  o.max_steps = 1000;
  auto env = Make(o);
  ASSERT_EQ(env->action_space().n, 5);
  Eigen::VectorXd obs;
  ASSERT_TRUE(env->SetState(Rest(), &obs).ok());
  StepResult r;
  double t_heat = -1;
  for (int n = 1; n <= 30; ++n) {
    ASSERT_TRUE(env->Step(Vec({0}), &r).ok());
    if (t_heat < 0 && env->ThetaNormDeg() > 30.0) t_heat = n * kDecision;
  }
  double t_cool = -1;
  for (int n = 1; n <= 300 && t_cool < 0; ++n) {
    ASSERT_TRUE(env->Step(Vec({SoftLimb::kOffAction}), &r).ok());
    if (env->ThetaNormDeg() < 5.0) t_cool = n * kDecision;
  }
  ASSERT_GT(t_heat, 0);
  ASSERT_GT(t_cool, 0);
  EXPECT_GE(t_cool / t_heat, 2.5) << "heat " << t_heat << " s, cool " << t_cool << " s";
  // Measured with the defaults: heat 2.1 s, cool 6.1 s.
  EXPECT_NEAR(t_heat, 2.1, 0.3);
  EXPECT_NEAR(t_cool, 6.1, 0.5);
}

TEST(SoftLimbTest, TerminatesOnUnsafeAndTruncatesAtTheTimeLimit) {
  SoftLimbOptions o;  // terminate_on_unsafe = true by default
  auto env = Make(o);
  ASSERT_TRUE(env->Reset(1).ok());
  StepResult r;
  int n = 0;
  do {
    ASSERT_TRUE(env->Step(Vec({2}), &r).ok());
    ++n;
  } while (!r.terminated && n < 100);
  EXPECT_TRUE(r.terminated);
  EXPECT_FALSE(r.truncated);
  EXPECT_TRUE(r.info.unsafe);
  EXPECT_EQ(r.info.cost, 1.0);
  EXPECT_LE(r.info.signed_distance, 0.0);
  EXPECT_EQ(env->Step(Vec({2}), &r).code(), absl::StatusCode::kFailedPrecondition);

  o.max_steps = 5;
  auto short_env = Make(o);
  ASSERT_TRUE(short_env->Reset(1).ok());
  for (int m = 0; m < 5; ++m) {
    ASSERT_TRUE(short_env->Step(Vec({m % 4 == 0 ? 0.0 : 2.0}), &r).ok());
    EXPECT_EQ(r.truncated, m == 4);
  }
  EXPECT_EQ(short_env->Step(Vec({0}), &r).code(), absl::StatusCode::kFailedPrecondition);
}

TEST(SoftLimbTest, RewardIsNormalisedDistanceToTheTarget) {
  SoftLimbOptions o = Continuous();
  o.target_theta_deg = {10.0, -5.0};
  auto env = Make(o);
  Eigen::VectorXd obs;
  ASSERT_TRUE(env->SetState(Vec({10, -5, 0, 0, 25, 25, 25, 25}), &obs).ok());
  StepResult r;
  ASSERT_TRUE(env->Step(Vec({0, 0, 0, 0}), &r).ok());
  const Eigen::VectorXd s = env->State();
  EXPECT_NEAR(r.reward, -std::hypot(s[0] - 10.0, s[1] + 5.0) / 30.0, 1e-12);
  EXPECT_LT(r.reward, 0.0);  // the spring pulls the unheated limb off the target
  EXPECT_EQ(r.info.goal_reached, std::hypot(s[0] - 10.0, s[1] + 5.0) <= 3.0);
  EXPECT_NEAR(r.info.signed_distance, 30.0 - Norm(s), 1e-12);
}

TEST(SoftLimbTest, ResetStartsNearRestAndSeedsReproduceBitForBit) {
  for (bool hardware : {false, true}) {
    SoftLimbOptions o;
    o.terminate_on_unsafe = false;
    o.hardware_like = hardware;
    o.hardware_seed = 11;
    auto a = Make(o);
    auto b = Make(o);
    Eigen::VectorXd oa, ob;
    ASSERT_TRUE(a->Reset(42, &oa).ok());
    ASSERT_TRUE(b->Reset(42, &ob).ok());
    const Eigen::VectorXd s = a->State();
    EXPECT_LE(std::abs(s[0]), 2.0);
    EXPECT_LE(std::abs(s[1]), 2.0);
    for (int i = 4; i < 8; ++i) EXPECT_NEAR(s[i], a->parameters().ambient_c, 1.0);
    EXPECT_EQ(oa, ob);
    const std::vector<int> seq = DiamondSequence(kDecision);
    StepResult ra, rb;
    for (size_t n = 0; n < 200; ++n) {
      const Eigen::VectorXd act = Vec({static_cast<double>(seq[n])});
      ASSERT_TRUE(a->Step(act, &ra).ok());
      ASSERT_TRUE(b->Step(act, &rb).ok());
      ASSERT_EQ(ra.observation, rb.observation) << n;
      ASSERT_EQ(ra.reward, rb.reward);
    }
    EXPECT_EQ(a->State(), b->State());
    // Another seed, another start.
    Eigen::VectorXd oc;
    ASSERT_TRUE(b->Reset(43, &oc).ok());
    EXPECT_NE(oa, oc);
  }
}

TEST(SoftLimbTest, HardwareLikeVariantPerturbsWithinTwentyPercent) {
  SoftLimbOptions nominal_options;
  nominal_options.terminate_on_unsafe = false;
  SoftLimbOptions hw_options = nominal_options;
  hw_options.hardware_like = true;
  hw_options.hardware_seed = 5;
  auto nominal = Make(nominal_options);
  auto hw = Make(hw_options);
  const std::vector<double> p0 = nominal->parameters().Flatten();
  const std::vector<double> p1 = hw->parameters().Flatten();
  ASSERT_EQ(p0.size(), p1.size());
  ASSERT_EQ(p0.size(), 1u + 6 * 4 + 3 * 2);
  int changed = 0;
  for (size_t i = 0; i < p0.size(); ++i) {
    EXPECT_GE(p1[i], 0.8 * p0[i]) << i;
    EXPECT_LE(p1[i], 1.2 * p0[i]) << i;
    changed += p1[i] != p0[i] ? 1 : 0;
  }
  EXPECT_EQ(changed, static_cast<int>(p0.size()));
  hw_options.hardware_seed = 6;
  EXPECT_NE(Make(hw_options)->parameters().Flatten(), p1);

  // Same start state and actions: the trajectories differ.
  Eigen::VectorXd o0, o1;
  ASSERT_TRUE(nominal->SetState(Rest(), &o0).ok());
  ASSERT_TRUE(hw->SetState(Rest(), &o1).ok());
  EXPECT_NE(o0.head<2>(), o1.head<2>());  // sensor noise on the angles
  EXPECT_EQ(o1.tail<2>(), Eigen::Vector2d::Zero());  // no noise on rates by default
  StepResult r0, r1;
  // One decision of actuation delay: the first command is not applied yet.
  ASSERT_TRUE(hw->Step(Vec({0}), &r1).ok());
  // All off: each coil only relaxes toward the (perturbed) ambient.
  for (int i = 4; i < 8; ++i) EXPECT_LT(hw->State()[i], 25.1) << i;
  ASSERT_TRUE(hw->Step(Vec({0}), &r1).ok());
  EXPECT_GT(hw->State()[4], 25.5);  // now the up coil heats
  ASSERT_TRUE(nominal->Step(Vec({0}), &r0).ok());
  ASSERT_TRUE(nominal->Step(Vec({0}), &r0).ok());
  EXPECT_NE(nominal->State(), hw->State());
  // Noise sigma ~ 0.3°: observed minus true angle over many samples.
  double sum_sq = 0;
  int count = 0;
  for (int n = 0; n < 400; ++n) {
    ASSERT_TRUE(hw->SetState(Rest(), &o1).ok());
    sum_sq += o1[0] * o1[0] + o1[1] * o1[1];
    count += 2;
  }
  EXPECT_NEAR(std::sqrt(sum_sq / count), 0.3, 0.03);
}

TEST(SoftLimbTest, BadActionsAreRejectedAndLeaveTheStateUnchanged) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  SoftLimbOptions discrete_options;
  auto env = Make(discrete_options);
  ASSERT_TRUE(env->Reset(9).ok());
  StepResult r;
  ASSERT_TRUE(env->Step(Vec({1}), &r).ok());
  const Eigen::VectorXd before = env->State();
  const int steps = env->steps();
  for (const Eigen::VectorXd& bad :
       {Vec({nan}), Vec({4}), Vec({-1}), Vec({1.5}), Vec({0, 1}), Eigen::VectorXd()}) {
    EXPECT_EQ(env->Step(bad, &r).code(), absl::StatusCode::kInvalidArgument) << bad.transpose();
    EXPECT_EQ(env->State(), before);
    EXPECT_EQ(env->steps(), steps);
  }

  auto cont = Make(Continuous());
  ASSERT_TRUE(cont->Reset(9).ok());
  const Eigen::VectorXd cont_before = cont->State();
  for (const Eigen::VectorXd& bad : {Vec({nan, 0, 0, 0}), Vec({0, 0, 0}),
                                     Vec({0, std::numeric_limits<double>::infinity(), 0, 0})}) {
    EXPECT_EQ(cont->Step(bad, &r).code(), absl::StatusCode::kInvalidArgument);
    EXPECT_EQ(cont->State(), cont_before);
  }
  // Out-of-range duties are clipped and reported.
  auto twin = Make(Continuous());
  ASSERT_TRUE(twin->Reset(9).ok());
  ASSERT_TRUE(cont->Step(Vec({1.5, -0.2, 0.5, 0.25}), &r).ok());
  EXPECT_TRUE(r.info.action_clipped);
  EXPECT_DOUBLE_EQ(r.info.action_clip_amount, 0.5);
  StepResult rt;
  ASSERT_TRUE(twin->Step(Vec({1.0, 0.0, 0.5, 0.25}), &rt).ok());
  EXPECT_FALSE(rt.info.action_clipped);
  EXPECT_EQ(rt.info.action_clip_amount, 0.0);
  EXPECT_EQ(cont->State(), twin->State());

  auto fresh = Make(discrete_options);
  EXPECT_EQ(fresh->Step(Vec({0}), &r).code(), absl::StatusCode::kFailedPrecondition);
}

TEST(SoftLimbTest, SetStateValidatesAndRoundTrips) {
  auto env = Make(Continuous());
  Eigen::VectorXd obs;
  const Eigen::VectorXd s = Vec({12, -7, 3, 4, 100, 30, 40, 95});
  ASSERT_TRUE(env->SetState(s, &obs).ok());
  ExpectNear(env->State(), s, 1e-12);
  ExpectNear(obs, s.head<4>(), 1e-12);
  EXPECT_EQ(env->steps(), 0);
  EXPECT_EQ(env->SetState(Vec({1, 2, 3, 4}), &obs).code(), absl::StatusCode::kInvalidArgument);
  Eigen::VectorXd bad = s;
  bad[6] = std::numeric_limits<double>::quiet_NaN();
  const absl::Status status = env->SetState(bad, &obs);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(status.message(), HasSubstr("state[6]"));
  ExpectNear(env->State(), s, 1e-12);
  EXPECT_EQ(env->observation_space().dim(), 4);
  EXPECT_EQ(env->action_space().dim(), 4);
  EXPECT_EQ(env->name(), "soft_limb");
}

TEST(SoftLimbTest, SteadyStateStepAllocatesNothing) {
  if (!cosafe::testing::AllocationCountingAvailable()) {
    GTEST_SKIP() << cosafe::testing::kAllocationCountingUnavailable;
  }
  for (bool continuous : {false, true}) {
    SoftLimbOptions o = continuous ? Continuous() : SoftLimbOptions{};
    o.terminate_on_unsafe = false;
    o.hardware_like = true;
    o.sensor_noise_rate_deg_s = 0.5;
    auto env = Make(o);
    ASSERT_TRUE(env->Reset(1).ok());
    const Eigen::VectorXd action = continuous ? Vec({1.2, 0, 0.3, 1}) : Vec({2});
    StepResult r;
    ASSERT_TRUE(env->Step(action, &r).ok());  // sizes the outputs
    const cosafe::testing::AllocationScope allocations;
    for (int n = 0; n < 100; ++n) {
      if (!env->Step(action, &r).ok()) break;
    }
    EXPECT_EQ(allocations.count(), 0) << continuous;
    EXPECT_EQ(env->steps(), 101);
  }
}

TEST(SoftLimbTest, BadOptionsAreRejectedNamingTheField) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  struct Case {
    std::string field;
    std::function<void(SoftLimbOptions&)> mutate;
  };
  const std::vector<Case> cases = {
      {"ambient_c", [nan](SoftLimbOptions& o) { o.ambient_c = nan; }},
      {"heat_capacity_j_per_k", [](SoftLimbOptions& o) { o.heat_capacity_j_per_k = 0; }},
      {"conductance_w_per_k", [](SoftLimbOptions& o) { o.conductance_w_per_k = -1; }},
      {"max_power_w", [](SoftLimbOptions& o) { o.max_power_w = 0; }},
      {"transition_c", [nan](SoftLimbOptions& o) { o.transition_c = nan; }},
      {"transition_width_c", [](SoftLimbOptions& o) { o.transition_width_c = 0; }},
      {"inertia_kg_m2", [](SoftLimbOptions& o) { o.inertia_kg_m2 = 0; }},
      {"stiffness_nm_per_rad", [](SoftLimbOptions& o) { o.stiffness_nm_per_rad = -1; }},
      {"damping_nms_per_rad", [](SoftLimbOptions& o) { o.damping_nms_per_rad = -1; }},
      {"force_gain_nm", [nan](SoftLimbOptions& o) { o.force_gain_nm = nan; }},
      {"sensor_period_s", [](SoftLimbOptions& o) { o.sensor_period_s = 0; }},
      {"decision_period_s", [](SoftLimbOptions& o) { o.decision_period_s = 0.05 * 1.5; }},
      {"decision_period_s", [](SoftLimbOptions& o) { o.decision_period_s = 0.01; }},
      {"integration_substeps", [](SoftLimbOptions& o) { o.integration_substeps = 0; }},
      {"discrete_duty", [](SoftLimbOptions& o) { o.discrete_duty = 0; }},
      {"discrete_duty", [](SoftLimbOptions& o) { o.discrete_duty = 1.5; }},
      {"unsafe_angle_deg", [](SoftLimbOptions& o) { o.unsafe_angle_deg = 0; }},
      {"max_steps", [](SoftLimbOptions& o) { o.max_steps = 0; }},
      {"target_theta_deg", [nan](SoftLimbOptions& o) { o.target_theta_deg[1] = nan; }},
      {"goal_tolerance_deg", [](SoftLimbOptions& o) { o.goal_tolerance_deg = -1; }},
      {"init_theta_deg", [](SoftLimbOptions& o) { o.init_theta_deg = -1; }},
      {"init_temperature_spread_c",
       [](SoftLimbOptions& o) { o.init_temperature_spread_c = -1; }},
      {"parameter_spread", [](SoftLimbOptions& o) { o.parameter_spread = 1.0; }},
      {"sensor_noise_deg", [](SoftLimbOptions& o) { o.sensor_noise_deg = -0.1; }},
      {"sensor_noise_rate_deg_s", [](SoftLimbOptions& o) { o.sensor_noise_rate_deg_s = -1; }},
      {"actuation_delay_decisions", [](SoftLimbOptions& o) { o.actuation_delay_decisions = 2; }},
      {"action_mode",
       [](SoftLimbOptions& o) { o.action_mode = static_cast<SoftLimbActionMode>(7); }},
  };
  for (const Case& c : cases) {
    SoftLimbOptions o;
    c.mutate(o);
    const auto env = SoftLimb::Create(o);
    ASSERT_FALSE(env.ok()) << c.field;
    EXPECT_EQ(env.status().code(), absl::StatusCode::kInvalidArgument) << c.field;
    EXPECT_THAT(env.status().message(), HasSubstr(c.field));
  }
  EXPECT_TRUE(SoftLimb::Create(SoftLimbOptions{}).ok());
}

}  // namespace
}  // namespace cosafe::sim
