// PPO: option validation, the loss gradient against central finite
// differences (double precision), allocation-free steady-state update,
// determinism, checkpoint round trip.
#include "libs/rl/ppo.h"

#include <cmath>
#include <cstdint>
#include <memory>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "libs/nn/distributions.h"
#include "libs/nn/init.h"
#include "libs/rl/algorithm.h"
#include "libs/sim/double_integrator_1d.h"
#include "libs/sim/vec_env.h"
#include "tests/support/alloc_counter.h"

namespace cosafe::rl {
namespace {

using ::testing::HasSubstr;
using cosafe::testing::AllocationCountingAvailable;
using cosafe::testing::AllocationScope;
using cosafe::testing::kAllocationCountingUnavailable;

sim::EnvFactory DiFactory() {
  return []() -> absl::StatusOr<std::unique_ptr<sim::Env>> {
    auto env = sim::DoubleIntegrator1D::Create({});
    if (!env.ok()) return env.status();
    return std::unique_ptr<sim::Env>(std::move(env).value());
  };
}

TEST(PpoOptionsTest, DefaultsAreSb3AndValidate) {
  PpoOptions o;
  EXPECT_EQ(o.learning_rate, 3e-4);
  EXPECT_EQ(o.n_steps, 2048);
  EXPECT_EQ(o.batch_size, 64);
  EXPECT_EQ(o.n_epochs, 10);
  EXPECT_EQ(o.gamma, 0.99);
  EXPECT_EQ(o.gae_lambda, 0.95);
  EXPECT_EQ(o.clip_range, 0.2);
  EXPECT_EQ(o.ent_coef, 0.0);
  EXPECT_EQ(o.vf_coef, 0.5);
  EXPECT_EQ(o.max_grad_norm, 0.5);
  EXPECT_EQ(o.policy_hidden, (std::vector<int>{64, 64}));
  EXPECT_EQ(o.value_hidden, (std::vector<int>{64, 64}));
  EXPECT_EQ(o.log_std_init, 0.0);
  EXPECT_TRUE(ValidatePpoOptions(o).ok());
}

TEST(PpoOptionsTest, BadFieldsAreNamed) {
  struct Case {
    void (*mutate)(PpoOptions&);
    const char* field;
  };
  const Case cases[] = {
      {[](PpoOptions& o) { o.learning_rate = -1; }, "learning_rate"},
      {[](PpoOptions& o) { o.n_steps = 0; }, "n_steps"},
      {[](PpoOptions& o) { o.batch_size = 0; }, "batch_size"},
      {[](PpoOptions& o) { o.n_epochs = 0; }, "n_epochs"},
      {[](PpoOptions& o) { o.gamma = 1.5; }, "gamma"},
      {[](PpoOptions& o) { o.gae_lambda = -0.1; }, "gae_lambda"},
      {[](PpoOptions& o) { o.clip_range = 0; }, "clip_range"},
      {[](PpoOptions& o) { o.clip_range_vf = -1; }, "clip_range_vf"},
      {[](PpoOptions& o) { o.ent_coef = NAN; }, "ent_coef"},
      {[](PpoOptions& o) { o.vf_coef = -1; }, "vf_coef"},
      {[](PpoOptions& o) { o.max_grad_norm = 0; }, "max_grad_norm"},
      {[](PpoOptions& o) { o.target_kl = -1; }, "target_kl"},
      {[](PpoOptions& o) { o.policy_hidden = {64, 0}; }, "policy_hidden[1]"},
      {[](PpoOptions& o) { o.value_hidden = {-3}; }, "value_hidden[0]"},
      {[](PpoOptions& o) { o.log_std_init = INFINITY; }, "log_std_init"},
      {[](PpoOptions& o) { o.adam_eps = 0; }, "adam_eps"},
  };
  for (const Case& c : cases) {
    PpoOptions o;
    c.mutate(o);
    const absl::Status s = ValidatePpoOptions(o);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << c.field;
    EXPECT_THAT(std::string(s.message()), HasSubstr(c.field));
  }
  PpoOptions o;
  o.n_steps = 8;
  o.batch_size = 17;
  EXPECT_THAT(std::string(ValidatePpoOptions(o, 2).message()), HasSubstr("batch_size"));
}

TEST(PpoTest, RejectsDiscreteActionSpaces) {
  const sim::Space obs = sim::Space::Box(Eigen::VectorXd::Constant(2, -1), Eigen::VectorXd::Ones(2));
  auto ppo = Ppo::Create(obs, sim::Space::Discrete(3), {});
  EXPECT_EQ(ppo.status().code(), absl::StatusCode::kInvalidArgument);
}

// Finite differences of the total loss in double precision.
class PpoLossGradientTest : public ::testing::TestWithParam<double /*clip_range_vf*/> {};

TEST_P(PpoLossGradientTest, MatchesCentralFiniteDifferences) {
  using Mat = Eigen::MatrixXd;
  using Row = Eigen::RowVectorXd;
  core::RandomStream rng(42);
  const int obs_dim = 3, act_dim = 2, b = 16;
  nn::MlpSpec as{obs_dim, {5, 4}, act_dim, nn::Activation::kTanh, nn::Activation::kIdentity};
  nn::MlpSpec cs{obs_dim, {6}, 1, nn::Activation::kTanh, nn::Activation::kIdentity};
  nn::MlpT<double> actor(as), critic(cs);
  nn::InitMlp(actor, nn::MlpInit{nn::InitScheme::kOrthogonal, 1.4, 1.0}, rng);
  nn::InitMlp(critic, nn::MlpInit::PpoValue(), rng);
  Eigen::VectorXd log_std(act_dim);
  log_std << -0.3, 0.2;
  Mat obs(obs_dim, b), act(act_dim, b);
  Row adv(b), ret(b), old_v(b), old_lp(b);
  for (int k = 0; k < b; ++k) {
    for (int i = 0; i < obs_dim; ++i) obs(i, k) = rng.Normal();
    for (int i = 0; i < act_dim; ++i) act(i, k) = rng.Normal();
    adv(k) = rng.Normal();
    ret(k) = rng.Normal();
  }
  // Old log-probs / values near the current ones, so that some samples are
  // inside and some outside the clip ranges.
  PpoLossT<double> loss;
  PpoLossOptions lo;
  lo.clip_range = 0.2;
  lo.clip_range_vf = GetParam();
  lo.ent_coef = 0.03;
  lo.vf_coef = 0.7;
  lo.normalize_advantage = true;
  Eigen::VectorXd g_log_std;
  {
    nn::MlpWorkspaceT<double> ws;
    const Mat& mean = actor.Forward(obs, ws);
    Row lp;
    nn::DiagGaussianT<double>::LogProb(mean, log_std, act, &lp);
    nn::MlpWorkspaceT<double> wc;
    const Mat& v = critic.Forward(obs, wc);
    for (int k = 0; k < b; ++k) {
      old_lp(k) = lp(k) + 0.4 * rng.Normal();
      old_v(k) = v(0, k) + 0.4 * rng.Normal();
    }
  }
  const PpoLossStats s =
      loss.Compute(actor, critic, log_std, obs, act, old_lp, adv, ret, old_v, lo, &g_log_std);
  EXPECT_GT(s.clip_fraction, 0.0);
  EXPECT_LT(s.clip_fraction, 1.0);
  const Eigen::VectorXd g_actor = actor.grads();
  const Eigen::VectorXd g_critic = critic.grads();
  auto total = [&]() {
    Eigen::VectorXd scratch;
    return loss.Compute(actor, critic, log_std, obs, act, old_lp, adv, ret, old_v, lo, &scratch)
        .loss;
  };
  const double h = 1e-6;
  auto check = [&](Eigen::VectorXd& p, const Eigen::VectorXd& g, const char* what) {
    double max_err = 0.0;
    for (Eigen::Index j = 0; j < p.size(); ++j) {
      const double saved = p(j);
      p(j) = saved + h;
      const double up = total();
      p(j) = saved - h;
      const double down = total();
      p(j) = saved;
      const double fd = (up - down) / (2 * h);
      max_err = std::max(max_err, std::abs(fd - g(j)) / std::max(1.0, std::abs(fd)));
    }
    EXPECT_LT(max_err, 1e-6) << what;
  };
  check(actor.params(), g_actor, "actor");
  check(critic.params(), g_critic, "critic");
  check(log_std, g_log_std, "log_std");
}

INSTANTIATE_TEST_SUITE_P(ValueClipping, PpoLossGradientTest, ::testing::Values(0.0, 0.2));

struct PpoRig {
  std::unique_ptr<sim::VecEnv> env;
  std::unique_ptr<TrainContext> ctx;
  std::unique_ptr<Ppo> ppo;
};

PpoRig MakeRig(const PpoOptions& o, int num_envs, uint64_t env_seed) {
  PpoRig s;
  s.env = sim::VecEnv::Create(DiFactory(), {num_envs, env_seed}).value();
  s.ctx = TrainContext::Create(s.env.get(), 1'000'000).value();
  s.ppo = Ppo::Create(s.env->observation_space(), s.env->action_space(), o).value();
  EXPECT_TRUE(s.ppo->BeginTraining(*s.ctx).ok());
  return s;
}

TEST(PpoTest, SteadyStateStepAllocatesNothing) {
  if (!AllocationCountingAvailable()) GTEST_SKIP() << kAllocationCountingUnavailable;
  PpoOptions o;
  o.n_steps = 150;   // 2 envs: 300 transitions; crosses a truncation (T = 200)
  o.batch_size = 64; // 300 = 4 * 64 + 44: exercises the tail minibatch
  o.n_epochs = 2;
  o.ent_coef = 0.01;
  o.clip_range_vf = 0.5;
  o.normalize_observations = true;
  for (int variant = 0; variant < 2; ++variant) {
    PpoRig s = MakeRig(o, 2, 7);
    ASSERT_TRUE(s.ppo->Step(*s.ctx).ok());  // warm-up: sizes everything
    absl::Status st, st2;
    const int64_t allocations = cosafe::testing::CountAllocations([&] {
      st = s.ppo->Step(*s.ctx);
      st2 = s.ppo->Step(*s.ctx);
    });
    ASSERT_TRUE(st.ok()) << st;
    ASSERT_TRUE(st2.ok()) << st2;
    EXPECT_EQ(allocations, 0) << "variant " << variant;
    EXPECT_GT(s.ctx->episodes().episodes(), 0);  // truncations happened
    o.normalize_observations = false;
  }
}

TEST(PpoTest, ActIsAllocationFreeAndClipsToTheBox) {
  PpoOptions o;
  o.log_std_init = 2.0;  // wide: samples often leave [-2, 2]
  const sim::Space obs = sim::Space::Box(Eigen::VectorXd::Constant(3, -10), Eigen::VectorXd::Constant(3, 10));
  const sim::Space act = sim::Space::Box(Eigen::VectorXd::Constant(1, -2), Eigen::VectorXd::Constant(1, 2));
  auto ppo = Ppo::Create(obs, act, o).value();
  Eigen::MatrixXd x = Eigen::MatrixXd::Random(3, 8), a;
  ASSERT_TRUE(ppo->Act(x, false, &a).ok());
  int64_t allocations = 0;
  {
    const AllocationScope scope;
    for (int k = 0; k < 20; ++k) {
      (void)ppo->Act(x, false, &a);
      (void)ppo->Act(x, true, &a);
    }
    allocations = scope.count();
  }
  if (AllocationCountingAvailable()) {
    EXPECT_EQ(allocations, 0);
  }
  ASSERT_TRUE(ppo->Act(x, false, &a).ok());
  EXPECT_LE(a.maxCoeff(), 2.0);
  EXPECT_GE(a.minCoeff(), -2.0);
  Eigen::MatrixXd bad(2, 1);
  EXPECT_EQ(ppo->Act(bad, true, &a).code(), absl::StatusCode::kInvalidArgument);
}

TEST(PpoTest, DeterministicGivenSeeds) {
  PpoOptions o;
  o.n_steps = 64;
  o.batch_size = 32;
  o.n_epochs = 3;
  o.seed = 5;
  PpoRig a = MakeRig(o, 2, 3);
  PpoRig b = MakeRig(o, 2, 3);
  for (int k = 0; k < 2; ++k) {
    ASSERT_TRUE(a.ppo->Step(*a.ctx).ok());
    ASSERT_TRUE(b.ppo->Step(*b.ctx).ok());
  }
  EXPECT_EQ(a.ppo->actor().params(), b.ppo->actor().params());
  EXPECT_EQ(a.ppo->critic().params(), b.ppo->critic().params());
  EXPECT_EQ(a.ppo->log_std(), b.ppo->log_std());
  EXPECT_GT(a.ppo->updates(), 0);
  // A different seed gives different parameters.
  o.seed = 6;
  PpoRig c = MakeRig(o, 2, 3);
  EXPECT_NE(a.ppo->actor().params(), c.ppo->actor().params());
}

TEST(PpoTest, TargetKlStopsEarly) {
  PpoOptions o;
  o.n_steps = 64;
  o.batch_size = 16;
  o.n_epochs = 50;
  o.learning_rate = 3e-3;
  o.target_kl = 1e-4;
  PpoRig s = MakeRig(o, 2, 3);
  ASSERT_TRUE(s.ppo->Step(*s.ctx).ok());
  EXPECT_LT(s.ppo->last_epochs(), 50);
  EXPECT_LT(s.ppo->updates(), 50 * 8);
}

TEST(PpoTest, CheckpointRoundTripGivesIdenticalActions) {
  PpoOptions o;
  o.n_steps = 32;
  o.batch_size = 32;
  o.n_epochs = 2;
  o.normalize_observations = true;
  PpoRig s = MakeRig(o, 2, 1);
  ASSERT_TRUE(s.ppo->Step(*s.ctx).ok());
  nn::ckpt_pb::Checkpoint ckpt = nn::NewCheckpoint("ppo", 64);
  ASSERT_TRUE(s.ppo->SaveCheckpoint(&ckpt).ok());
  const auto decoded = nn::DecodeCheckpoint(nn::EncodeCheckpoint(ckpt));
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  o.seed = 99;  // different init: the load must overwrite everything
  auto fresh = Ppo::Create(s.env->observation_space(), s.env->action_space(), o).value();
  ASSERT_TRUE(fresh->LoadCheckpoint(*decoded).ok());
  Eigen::MatrixXd x = Eigen::MatrixXd::Random(3, 16), a1, a2;
  ASSERT_TRUE(s.ppo->Act(x, true, &a1).ok());
  ASSERT_TRUE(fresh->Act(x, true, &a2).ok());
  EXPECT_EQ(a1, a2);
  // Wrong algorithm, and a normaliser mismatch, are refused.
  nn::ckpt_pb::Checkpoint other = ckpt;
  other.mutable_metadata()->set_algorithm("sac");
  EXPECT_EQ(fresh->LoadCheckpoint(other).code(), absl::StatusCode::kFailedPrecondition);
  o.normalize_observations = false;
  auto no_norm = Ppo::Create(s.env->observation_space(), s.env->action_space(), o).value();
  EXPECT_EQ(no_norm->LoadCheckpoint(ckpt).code(), absl::StatusCode::kFailedPrecondition);
}

}  // namespace
}  // namespace cosafe::rl
