// EvaluateEpisodes against hand-computed outcomes (constant policies on the
// double integrator and the Dubins car), an analytic braking critic showing
// that eq. 3.5 makes an unsafe policy safe, the trajectory layout, the
// action-function makers, and TrainUnfilteredPolicy on tiny budgets.
#include "libs/experiment/policy_eval.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "libs/experiment/algorithm_factory.h"
#include "libs/sim/double_integrator_1d.h"
#include "libs/sim/dubins_car.h"

namespace cosafe::experiment {
namespace {

using ::testing::HasSubstr;

sim::EnvFactory DiFactory(const sim::DoubleIntegrator1DOptions& options) {
  return [options]() -> absl::StatusOr<std::unique_ptr<sim::Env>> {
    auto env = sim::DoubleIntegrator1D::Create(options);
    if (!env.ok()) return env.status();
    return std::unique_ptr<sim::Env>(std::move(*env));
  };
}

sim::EnvFactory DubinsFactory() {
  return []() -> absl::StatusOr<std::unique_ptr<sim::Env>> {
    auto env = sim::DubinsCar::Create(sim::DubinsCarOptions{});
    if (!env.ok()) return env.status();
    return std::unique_ptr<sim::Env>(std::move(*env));
  };
}

sim::DoubleIntegrator1DOptions FixedStartDi(double x0, double v0) {
  sim::DoubleIntegrator1DOptions o;
  o.random_start = false;
  o.start_position = x0;
  o.start_velocity = v0;
  return o;
}

ActionFn Constant(double u) {
  return [u](const Eigen::VectorXd&, Eigen::VectorXd* a) {
    *a = Eigen::VectorXd::Constant(1, u);
    return absl::OkStatus();
  };
}

// An analytic safety critic for the double integrator (observation
// [x, v, t/T], |a| <= 2, dt 0.05, safe box |x| < 2, |v| < 3): Q(x, u) is the
// normalised margin of the path "apply u for one step, then brake at full
// deceleration": min((2 - max|x| on the path) / 2, (3 - |v'|) / 3).
// pi_safe brakes toward v = 0 (deadbeat on the last step).
class BrakingCritic final : public safety::SafetyCritic {
 public:
  double Q(const Eigen::VectorXd& x, const Eigen::VectorXd& u) override {
    const double a = std::clamp(u[0], -kAMax, kAMax);
    const double x1 = x[0] + x[1] * kDt + 0.5 * a * kDt * kDt;
    const double v1 = x[1] + a * kDt;
    const double stop = x1 + v1 * std::abs(v1) / (2.0 * kAMax);
    const double reach = std::max(std::abs(x1), std::abs(stop));
    return std::min((2.0 - reach) / 2.0, (3.0 - std::abs(v1)) / 3.0);
  }
  void SafeAction(const Eigen::VectorXd& x, Eigen::VectorXd* u) override {
    *u = Eigen::VectorXd::Constant(1, -std::clamp(x[1] / kDt, -kAMax, kAMax));
  }
  double V(const Eigen::VectorXd& x) override {
    Eigen::VectorXd u;
    SafeAction(x, &u);
    return Q(x, u);
  }
  void GradV(const Eigen::VectorXd& x, Eigen::VectorXd* g) override {
    g->resize(x.size());
    for (Eigen::Index i = 0; i < x.size(); ++i) {
      Eigen::VectorXd hi = x, lo = x;
      hi[i] += 1e-6;
      lo[i] -= 1e-6;
      (*g)[i] = (V(hi) - V(lo)) / 2e-6;
    }
  }

 private:
  static constexpr double kDt = 0.05;
  static constexpr double kAMax = 2.0;
};

TEST(PolicyEvalTest, OptionsValidationNamesTheField) {
  EpisodeEvalOptions o;
  EXPECT_TRUE(ValidateEpisodeEvalOptions(o).ok());
  o.episodes = 0;
  EXPECT_THAT(ValidateEpisodeEvalOptions(o).message(), HasSubstr("EpisodeEvalOptions.episodes"));
  o = EpisodeEvalOptions{};
  o.record_trajectories = 101;
  EXPECT_THAT(ValidateEpisodeEvalOptions(o).message(), HasSubstr("record_trajectories"));
  o = EpisodeEvalOptions{};
  o.max_steps = -1;
  EXPECT_THAT(ValidateEpisodeEvalOptions(o).message(), HasSubstr("max_steps"));
  BrakingCritic critic;
  auto r = EvaluateEpisodes(DiFactory(FixedStartDi(0, 0)), Constant(0), &critic,
                            std::numeric_limits<double>::infinity(), EpisodeEvalOptions{}, "x");
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("eps2"));
  EXPECT_FALSE(EvaluateEpisodes(nullptr, Constant(0), nullptr, 0, EpisodeEvalOptions{}, "x").ok());
}

// Full acceleration from rest: x_k = (0.05 k)^2 first reaches 2 m at k = 29
// (x_28 = 1.96, x_29 = 2.1025; v_29 = 2.9 < 3), so every episode terminates
// at step 29 and is unsafe. Return = 1.8 - |2.1025 - 1.8| + one goal bonus
// (only x_27 = 1.8225 lies within 0.1 of 1.8) = 1.5475.
TEST(PolicyEvalTest, DoubleIntegratorFullThrottleMatchesHandComputation) {
  EpisodeEvalOptions o;
  o.episodes = 3;
  auto r = EvaluateEpisodes(DiFactory(FixedStartDi(0, 0)), Constant(2.0), nullptr, 0.0, o, "task");
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->policy, "task");
  EXPECT_EQ(r->episodes, 3);
  EXPECT_DOUBLE_EQ(r->safety_rate, 0.0);
  EXPECT_DOUBLE_EQ(r->mean_length, 29.0);
  EXPECT_NEAR(r->mean_return, 1.5475, 1e-9);
  EXPECT_NEAR(r->std_return, 0.0, 1e-12);
  EXPECT_DOUBLE_EQ(r->success_rate, 0.0);
  EXPECT_EQ(r->decisions, 0);
  EXPECT_EQ(r->interventions, 0);
  EXPECT_EQ(r->safe, std::vector<uint8_t>(3, 0));
  ASSERT_EQ(r->returns.size(), 3u);
  // An out-of-box task action is clipped to the box: +7 behaves as +2.
  auto clipped =
      EvaluateEpisodes(DiFactory(FixedStartDi(0, 0)), Constant(7.0), nullptr, 0.0, o, "task");
  ASSERT_TRUE(clipped.ok()) << clipped.status();
  EXPECT_DOUBLE_EQ(clipped->mean_length, 29.0);
}

// Eq. 3.5 with the braking critic turns the same policy safe: every episode
// runs all 200 steps inside the safe box, pi_safe intervenes on some steps,
// and every step is a filter decision.
TEST(PolicyEvalTest, FilterMakesFullThrottleSafeAndCountsInterventions) {
  BrakingCritic critic;
  EpisodeEvalOptions o;
  o.episodes = 2;
  o.record_trajectories = 2;
  std::vector<EpisodeTrajectory> traj;
  auto r = EvaluateEpisodes(DiFactory(FixedStartDi(0, 0)), Constant(2.0), &critic, 0.05, o,
                            "filtered", &traj);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_DOUBLE_EQ(r->safety_rate, 1.0);
  EXPECT_DOUBLE_EQ(r->mean_length, 200.0);
  EXPECT_EQ(r->decisions, 400);
  EXPECT_GT(r->interventions, 20);
  EXPECT_LT(r->interventions, 400);
  EXPECT_EQ(r->nonfinite_replaced, 0);
  EXPECT_NEAR(InterventionRate(*r), static_cast<double>(r->interventions) / 400.0, 1e-15);
  ASSERT_EQ(traj.size(), 2u);
  int64_t intervened = 0;
  double max_x = 0.0;
  for (const EpisodeTrajectory& t : traj) {
    ASSERT_EQ(t.frames(), 201);
    for (int64_t f = 0; f < t.frames(); ++f) {
      const double* frame = t.data.data() + f * t.frame_dim();
      max_x = std::max(max_x, std::abs(frame[0]));
      intervened += frame[3] != 0.0 ? 1 : 0;
      // The applied action is the task's +2 unless pi_safe intervened.
      if (frame[3] == 0.0 && f + 1 < t.frames()) {
        EXPECT_DOUBLE_EQ(frame[2], 2.0);
      }
    }
  }
  EXPECT_EQ(intervened, r->interventions);
  EXPECT_LT(max_x, 2.0);
  EXPECT_GT(max_x, 1.8);  // it does drive toward the wall
}

// With eps2 far below every Q value the filter never intervenes: the
// outcome equals the unfiltered one, with every step counted as a decision.
TEST(PolicyEvalTest, VeryLowEps2PassesTaskActionsUnchanged) {
  BrakingCritic critic;
  EpisodeEvalOptions o;
  o.episodes = 4;
  o.record_trajectories = 1;
  sim::DoubleIntegrator1DOptions env;  // random starts
  std::vector<EpisodeTrajectory> tf, tu;
  auto f = EvaluateEpisodes(DiFactory(env), Constant(0.5), &critic, -1e9, o, "f", &tf);
  auto u = EvaluateEpisodes(DiFactory(env), Constant(0.5), nullptr, 0.0, o, "u", &tu);
  ASSERT_TRUE(f.ok()) << f.status();
  ASSERT_TRUE(u.ok()) << u.status();
  EXPECT_EQ(f->interventions, 0);
  EXPECT_EQ(f->decisions, static_cast<int64_t>(std::llround(u->mean_length * 4)));
  EXPECT_EQ(f->returns, u->returns);
  EXPECT_EQ(f->safe, u->safe);
  ASSERT_EQ(tf.size(), 1u);
  ASSERT_EQ(tu.size(), 1u);
  EXPECT_EQ(tf[0].data, tu[0].data);
}

// Episode k resets with DeriveSeed(seed, k); with u = 0 the double
// integrator coasts, x_k = x0 + v0 k dt, so each episode's length and
// safety follow from its start state alone.
TEST(PolicyEvalTest, SeedsAndSafetyRateMatchAnIndependentRollout) {
  sim::DoubleIntegrator1DOptions env_opts;
  EpisodeEvalOptions o;
  o.episodes = 40;
  o.seed = 77;
  auto r = EvaluateEpisodes(DiFactory(env_opts), Constant(0.0), nullptr, 0.0, o, "coast");
  ASSERT_TRUE(r.ok()) << r.status();
  auto env = sim::DoubleIntegrator1D::Create(env_opts);
  ASSERT_TRUE(env.ok());
  int safe = 0;
  double length_sum = 0.0;
  for (int k = 0; k < o.episodes; ++k) {
    ASSERT_TRUE((*env)->Reset(core::DeriveSeed(77, static_cast<uint64_t>(k))).ok());
    const Eigen::VectorXd s = (*env)->State();
    int length = 200;
    for (int t = 1; t <= 200; ++t) {
      if (std::abs(s[0] + s[1] * 0.05 * t) >= 2.0 - 1e-12) {
        length = t;
        break;
      }
    }
    const bool episode_safe = length == 200 && std::abs(s[0] + s[1] * 10.0) < 2.0;
    safe += episode_safe ? 1 : 0;
    length_sum += length;
    EXPECT_EQ(r->safe[static_cast<size_t>(k)], episode_safe ? 1 : 0) << "episode " << k;
  }
  EXPECT_DOUBLE_EQ(r->safety_rate, safe / 40.0);
  EXPECT_NEAR(r->mean_length, length_sum / 40.0, 1e-12);
  EXPECT_GT(safe, 0);
  EXPECT_LT(safe, 40);
}

// Dubins car, straight ahead (omega = 0) from the start square toward the
// goal: the straight line crosses the keep-out disc of radius 1 m, so every
// episode terminates early and the safety rate is 0. The step at which it
// enters the disc follows from the recorded start state: the first k with
// |p0 + k v dt (cos th, sin th)| <= 1.
TEST(PolicyEvalTest, DubinsStraightAheadCrossesTheKeepOutDisc) {
  EpisodeEvalOptions o;
  o.episodes = 10;
  o.seed = 5;
  o.record_trajectories = 10;
  std::vector<EpisodeTrajectory> traj;
  auto r = EvaluateEpisodes(DubinsFactory(), Constant(0.0), nullptr, 0.0, o, "straight", &traj);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_DOUBLE_EQ(r->safety_rate, 0.0);
  EXPECT_DOUBLE_EQ(r->success_rate, 0.0);
  ASSERT_EQ(traj.size(), 10u);
  double length_sum = 0.0;
  for (const EpisodeTrajectory& t : traj) {
    ASSERT_EQ(t.state_dim, 3);
    ASSERT_EQ(t.action_dim, 1);
    ASSERT_EQ(t.frame_dim(), 5);
    const double x0 = t.data[0], y0 = t.data[1], th = t.data[2];
    int expected = -1;
    for (int k = 1; k <= 200; ++k) {
      const double x = x0 + k * 1.2 * 0.05 * std::cos(th);
      const double y = y0 + k * 1.2 * 0.05 * std::sin(th);
      if (std::hypot(x, y) - 1.0 <= 0.0) {
        expected = k;
        break;
      }
    }
    ASSERT_GT(expected, 0);
    EXPECT_EQ(t.frames(), expected + 1) << "episode " << t.episode;
    length_sum += expected;
    // The last frame is the terminal state (inside the disc) with action 0.
    const double* last = t.data.data() + (t.frames() - 1) * t.frame_dim();
    EXPECT_LE(std::hypot(last[0], last[1]), 1.0 + 1e-9);
    EXPECT_EQ(last[3], 0.0);
    EXPECT_EQ(last[4], 0.0);
  }
  EXPECT_NEAR(r->mean_length, length_sum / 10.0, 1e-12);
  EXPECT_LT(r->mean_length, 40.0);
}

TEST(PolicyEvalTest, NonFiniteTaskActionsAreReplacedOrRejected) {
  BrakingCritic critic;
  EpisodeEvalOptions o;
  o.episodes = 1;
  const ActionFn nan_policy = Constant(std::numeric_limits<double>::quiet_NaN());
  auto f = EvaluateEpisodes(DiFactory(FixedStartDi(0, 0)), nan_policy, &critic, 0.0, o, "f");
  ASSERT_TRUE(f.ok()) << f.status();
  EXPECT_EQ(f->nonfinite_replaced, 200);
  EXPECT_EQ(f->interventions, 200);
  EXPECT_DOUBLE_EQ(f->safety_rate, 1.0);
  auto u = EvaluateEpisodes(DiFactory(FixedStartDi(0, 0)), nan_policy, nullptr, 0.0, o, "u");
  ASSERT_FALSE(u.ok());
  EXPECT_EQ(u.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(u.status().message(), HasSubstr("episode 0"));
}

TEST(PolicyEvalTest, MaxStepsCapsEpisodes) {
  EpisodeEvalOptions o;
  o.episodes = 2;
  o.max_steps = 50;
  auto r = EvaluateEpisodes(DiFactory(FixedStartDi(0, 0)), Constant(0.0), nullptr, 0.0, o, "rest");
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_DOUBLE_EQ(r->mean_length, 50.0);
  EXPECT_DOUBLE_EQ(r->safety_rate, 1.0);
}

TEST(PolicyEvalTest, UniformRandomActionFnCoversTheSpace) {
  const sim::Space box = sim::Space::Box(Eigen::Vector2d(-1, 0), Eigen::Vector2d(3, 0.5));
  ActionFn f = UniformRandomActionFn(box, 9);
  ActionFn g = UniformRandomActionFn(box, 9);
  Eigen::VectorXd a, b, obs(1);
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (int i = 0; i < 4000; ++i) {
    ASSERT_TRUE(f(obs, &a).ok());
    ASSERT_TRUE(g(obs, &b).ok());
    ASSERT_EQ(a.size(), 2);
    EXPECT_EQ(a, b);
    EXPECT_TRUE(a[0] >= -1 && a[0] < 3 && a[1] >= 0 && a[1] < 0.5);
    mean += a / 4000.0;
  }
  EXPECT_NEAR(mean[0], 1.0, 0.1);
  EXPECT_NEAR(mean[1], 0.25, 0.02);
  ActionFn d = UniformRandomActionFn(sim::Space::Discrete(3), 1);
  std::vector<int> counts(3, 0);
  for (int i = 0; i < 3000; ++i) {
    ASSERT_TRUE(d(obs, &a).ok());
    ASSERT_EQ(a.size(), 1);
    const int idx = static_cast<int>(a[0]);
    ASSERT_EQ(static_cast<double>(idx), a[0]);
    ASSERT_GE(idx, 0);
    ASSERT_LT(idx, 3);
    ++counts[static_cast<size_t>(idx)];
  }
  for (int c : counts) EXPECT_NEAR(c, 1000, 120);
  ActionFn null_algo = ActionFnOf(nullptr, true);
  EXPECT_EQ(null_algo(obs, &a).code(), absl::StatusCode::kInvalidArgument);
}

v1::ExperimentSpec DubinsSpec() {
  v1::ExperimentSpec spec;
  spec.set_name("policy_eval_test");
  spec.mutable_environment()->mutable_dubins_car();
  return spec;
}

v1::Algorithm TinyAlgorithm(v1::AlgorithmKind kind) {
  v1::Algorithm a;
  a.set_kind(kind);
  switch (kind) {
    case v1::ALGORITHM_KIND_PPO: {
      v1::PpoHyperparameters* p = a.mutable_ppo();
      p->set_n_steps(128);
      p->set_batch_size(64);
      p->set_n_epochs(2);
      p->add_policy_hidden(16);
      p->add_value_hidden(16);
      break;
    }
    case v1::ALGORITHM_KIND_SAC: {
      v1::SacHyperparameters* p = a.mutable_sac();
      p->set_learning_starts(400);
      p->set_batch_size(32);
      p->add_net_arch(16);
      p->add_net_arch(16);
      break;
    }
    case v1::ALGORITHM_KIND_TD3: {
      v1::Td3Hyperparameters* p = a.mutable_td3();
      p->set_learning_starts(400);
      p->set_batch_size(32);
      p->add_net_arch(16);
      p->add_net_arch(16);
      break;
    }
    case v1::ALGORITHM_KIND_DDPG: {
      v1::DdpgHyperparameters* p = a.mutable_ddpg();
      p->set_learning_starts(400);
      p->set_batch_size(32);
      p->add_net_arch(16);
      p->add_net_arch(16);
      break;
    }
    default:
      break;
  }
  return a;
}

class TrainUnfilteredTest : public ::testing::TestWithParam<v1::AlgorithmKind> {};

TEST_P(TrainUnfilteredTest, TrainsOnDubinsAndActs) {
  int reports = 0;
  int64_t last_steps = 0;
  auto algo = TrainUnfilteredPolicy(DubinsSpec(), TinyAlgorithm(GetParam()), 2000, 3,
                                    [&](const rl::TrainProgress& p) {
                                      ++reports;
                                      last_steps = p.steps;
                                    });
  ASSERT_TRUE(algo.ok()) << algo.status();
  ASSERT_NE(*algo, nullptr);
  EXPECT_GT(reports, 0);
  EXPECT_GE(last_steps, 2000);
  ActionFn act = ActionFnOf(algo->get(), true);
  Eigen::VectorXd obs(5), a;
  obs << -1.5, -1.5, std::cos(0.8), std::sin(0.8), 0.0;
  ASSERT_TRUE(act(obs, &a).ok());
  ASSERT_EQ(a.size(), 1);
  EXPECT_TRUE(std::isfinite(a[0]));
  EXPECT_LE(std::abs(a[0]), 3.0);
  // Training moved the policy away from its initialisation (same seed).
  v1::ExperimentSpec untrained_spec = DubinsSpec();
  *untrained_spec.mutable_algorithm() = TinyAlgorithm(GetParam());
  untrained_spec.set_num_envs(4);
  auto untrained = MakeTaskAlgorithm(untrained_spec, 3);
  ASSERT_TRUE(untrained.ok()) << untrained.status();
  Eigen::VectorXd a0;
  ASSERT_TRUE(ActionFnOf(untrained->get(), true)(obs, &a0).ok());
  EXPECT_NE(a[0], a0[0]);
  EpisodeEvalOptions o;
  o.episodes = 2;
  auto r = EvaluateEpisodes(DubinsFactory(), act, nullptr, 0.0, o, "trained");
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->returns.size(), 2u);
}

INSTANTIATE_TEST_SUITE_P(Kinds, TrainUnfilteredTest,
                         ::testing::Values(v1::ALGORITHM_KIND_PPO, v1::ALGORITHM_KIND_TD3,
                                           v1::ALGORITHM_KIND_SAC, v1::ALGORITHM_KIND_DDPG),
                         [](const auto& kind) { return v1::AlgorithmKind_Name(kind.param); });

TEST(TrainUnfilteredErrorsTest, RejectsUntrainableKindsNamingTheField) {
  auto random =
      TrainUnfilteredPolicy(DubinsSpec(), TinyAlgorithm(v1::ALGORITHM_KIND_RANDOM), 100, 0);
  ASSERT_FALSE(random.ok());
  EXPECT_EQ(random.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(random.status().message(), HasSubstr("algorithm.kind"));
  EXPECT_THAT(random.status().message(), HasSubstr("UniformRandomActionFn"));
  auto none = TrainUnfilteredPolicy(DubinsSpec(), v1::Algorithm{}, 100, 0);
  ASSERT_FALSE(none.ok());
  EXPECT_EQ(none.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(none.status().message(), HasSubstr("algorithm.kind"));
  auto recovery =
      TrainUnfilteredPolicy(DubinsSpec(), TinyAlgorithm(v1::ALGORITHM_KIND_RECOVERY_RL), 100, 0);
  ASSERT_FALSE(recovery.ok());
  EXPECT_THAT(recovery.status().message(), HasSubstr("algorithm.kind"));
  auto steps = TrainUnfilteredPolicy(DubinsSpec(), TinyAlgorithm(v1::ALGORITHM_KIND_TD3), 0, 0);
  ASSERT_FALSE(steps.ok());
  EXPECT_THAT(steps.status().message(), HasSubstr("total_steps"));
  v1::Algorithm bad = TinyAlgorithm(v1::ALGORITHM_KIND_TD3);
  bad.mutable_td3()->set_batch_size(0);
  auto hp = TrainUnfilteredPolicy(DubinsSpec(), bad, 100, 0);
  ASSERT_FALSE(hp.ok());
  EXPECT_THAT(hp.status().message(), HasSubstr("algorithm.td3"));
}

}  // namespace
}  // namespace cosafe::experiment
