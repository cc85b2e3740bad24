// experiment::DqnSafetyCritic: Q, pi_safe, V and grad V of a DQN safety
// agent checked against independent computations on the agent's q_net
// (brute-force max over the actions, central finite differences in double).
#include "libs/experiment/dqn_safety_critic.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <vector>

#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "libs/nn/mlp.h"
#include "libs/rl/dqn.h"
#include "libs/safety/q_filter.h"

namespace cosafe::experiment {
namespace {

constexpr int kObs = 3;
constexpr int kActions = 4;

std::unique_ptr<rl::Dqn> MakeDqn(bool normalize = false,
                                 nn::Activation activation = nn::Activation::kRelu) {
  rl::DqnOptions o;
  o.net_arch = {16, 16};
  o.activation = activation;
  o.seed = 11;
  o.normalize_observations = normalize;
  auto dqn = rl::Dqn::Create(
      sim::Space::Box(Eigen::VectorXd::Constant(kObs, -3.0), Eigen::VectorXd::Constant(kObs, 3.0)),
      sim::Space::Discrete(kActions), o);
  EXPECT_TRUE(dqn.ok()) << dqn.status();
  return std::move(*dqn);
}

nn::MlpT<double> ToDouble(const nn::Mlp& net) {
  nn::MlpT<double> out(net.spec());
  out.params() = net.params().cast<double>();
  return out;
}

std::vector<Eigen::VectorXd> RandomStates(int n, uint64_t seed) {
  core::RandomStream rng(seed);
  std::vector<Eigen::VectorXd> xs;
  for (int k = 0; k < n; ++k) {
    Eigen::VectorXd x(kObs);
    for (int i = 0; i < kObs; ++i) x[i] = rng.Uniform(-3, 3);
    xs.push_back(x);
  }
  return xs;
}

Eigen::VectorXd Action(double a) { return Eigen::VectorXd::Constant(1, a); }

TEST(DqnSafetyCriticTest, CreateChecksTheAgent) {
  EXPECT_EQ(DqnSafetyCritic::Create(nullptr).status().code(), absl::StatusCode::kInvalidArgument);
  auto normalizing = MakeDqn(/*normalize=*/true);
  EXPECT_EQ(DqnSafetyCritic::Create(normalizing.get()).status().code(),
            absl::StatusCode::kFailedPrecondition);
  auto dqn = MakeDqn();
  auto critic = DqnSafetyCritic::Create(dqn.get());
  ASSERT_TRUE(critic.ok()) << critic.status();
  EXPECT_EQ((*critic)->num_actions(), kActions);
}

TEST(DqnSafetyCriticTest, ValueAndSafeActionAreTheMaxOverQ) {
  auto dqn = MakeDqn();
  auto critic = DqnSafetyCritic::Create(dqn.get());
  ASSERT_TRUE(critic.ok());
  const nn::MlpT<double> q_ref = ToDouble(dqn->q_net());
  const std::vector<Eigen::VectorXd> xs = RandomStates(50, 3);
  Eigen::MatrixXd batch(kObs, static_cast<Eigen::Index>(xs.size()));
  std::vector<int> seen(kActions, 0);
  for (size_t k = 0; k < xs.size(); ++k) {
    const Eigen::VectorXd& x = xs[k];
    batch.col(static_cast<Eigen::Index>(k)) = x;
    double best = -std::numeric_limits<double>::infinity();
    int best_u = -1;
    for (int u = 0; u < kActions; ++u) {
      const double q = (*critic)->Q(x, Action(u));
      nn::MlpWorkspaceT<double> ws;
      EXPECT_NEAR(q, q_ref.Forward(x, ws)(u, 0), 1e-5);  // independent double forward
      if (q > best) {
        best = q;
        best_u = u;
      }
    }
    EXPECT_DOUBLE_EQ((*critic)->V(x), best);
    Eigen::VectorXd u;
    (*critic)->SafeAction(x, &u);
    ASSERT_EQ(u.size(), 1);
    EXPECT_EQ(u[0], best_u);
    EXPECT_DOUBLE_EQ((*critic)->Q(x, u), (*critic)->V(x));
    // The agent's greedy policy is pi_safe.
    Eigen::MatrixXd act;
    ASSERT_TRUE(dqn->Act(x, /*deterministic=*/true, &act).ok());
    EXPECT_EQ(act(0, 0), best_u);
    ++seen[static_cast<size_t>(best_u)];
  }
  EXPECT_GE(std::count_if(seen.begin(), seen.end(), [](int c) { return c > 0; }), 2);

  Eigen::VectorXd v;
  Eigen::MatrixXd a;
  (*critic)->ValueAndAction(batch, &v, &a);
  ASSERT_EQ(v.size(), batch.cols());
  ASSERT_EQ(a.rows(), 1);
  ASSERT_EQ(a.cols(), batch.cols());
  for (Eigen::Index j = 0; j < batch.cols(); ++j) {
    const Eigen::VectorXd x = batch.col(j);
    EXPECT_NEAR(v[j], (*critic)->V(x), 1e-5);
    Eigen::VectorXd u;
    (*critic)->SafeAction(x, &u);
    EXPECT_EQ(a(0, j), u[0]);
  }
}

// For both the default relu (piecewise linear: the fixed states stay off the
// kinks within h) and a smooth tanh network.
class DqnSafetyCriticGradTest : public ::testing::TestWithParam<nn::Activation> {};

TEST_P(DqnSafetyCriticGradTest, GradVMatchesFiniteDifferences) {
  auto dqn = MakeDqn(/*normalize=*/false, GetParam());
  auto critic = DqnSafetyCritic::Create(dqn.get());
  ASSERT_TRUE(critic.ok());
  const nn::MlpT<double> q_ref = ToDouble(dqn->q_net());
  auto v_ref = [&](const Eigen::VectorXd& x, double* gap) {
    nn::MlpWorkspaceT<double> ws;
    Eigen::VectorXd q = q_ref.Forward(x, ws).col(0);
    std::sort(q.data(), q.data() + q.size());
    if (gap != nullptr) *gap = q[q.size() - 1] - q[q.size() - 2];
    return q[q.size() - 1];
  };
  int checked = 0;
  double max_norm = 0.0;
  for (const Eigen::VectorXd& x : RandomStates(40, 5)) {
    double gap = 0.0;
    v_ref(x, &gap);
    if (gap < 1e-3) continue;  // too close to an argmax tie for the difference
    Eigen::VectorXd g;
    (*critic)->GradV(x, &g);
    ASSERT_EQ(g.size(), kObs);
    const double h = 1e-5;
    for (int i = 0; i < kObs; ++i) {
      Eigen::VectorXd xp = x, xm = x;
      xp[i] += h;
      xm[i] -= h;
      const double fd = (v_ref(xp, nullptr) - v_ref(xm, nullptr)) / (2 * h);
      EXPECT_NEAR(g[i], fd, 1e-4 * std::max(1.0, std::abs(fd))) << "state " << checked << " dim " << i;
    }
    max_norm = std::max(max_norm, g.norm());
    ++checked;
  }
  EXPECT_GE(checked, 30);
  EXPECT_GT(max_norm, 1e-2);  // not a vacuous zero gradient
}

INSTANTIATE_TEST_SUITE_P(Activations, DqnSafetyCriticGradTest,
                         ::testing::Values(nn::Activation::kRelu, nn::Activation::kTanh));

TEST(DqnSafetyCriticTest, BadActionIndexIsUnsafe) {
  auto dqn = MakeDqn();
  auto critic = DqnSafetyCritic::Create(dqn.get());
  ASSERT_TRUE(critic.ok());
  const Eigen::VectorXd x = Eigen::VectorXd::Constant(kObs, 0.3);
  const double inf = std::numeric_limits<double>::infinity();
  for (const double a : {-1.0, static_cast<double>(kActions), 1.5, -0.5, std::nan(""), inf, -inf}) {
    EXPECT_EQ((*critic)->Q(x, Action(a)), -inf) << a;
  }
  EXPECT_EQ((*critic)->Q(x, Eigen::VectorXd::Zero(2)), -inf);
  EXPECT_EQ((*critic)->Q(x, Eigen::VectorXd()), -inf);
  EXPECT_TRUE(std::isfinite((*critic)->Q(x, Action(kActions - 1))));
  // Eq. 3.5 then applies pi_safe, whatever eps2.
  safety::QSafetyFilter filter(critic->get(), /*eps2=*/-1e30);
  Eigen::VectorXd out, safe;
  const safety::FilterResult r = filter.Filter(x, Action(7.0), &out);
  EXPECT_TRUE(r.intervened);
  (*critic)->SafeAction(x, &safe);
  EXPECT_EQ(out, safe);
}

}  // namespace
}  // namespace cosafe::experiment
