// Thesis eq. 3.6 in DQN: the supervised unsafe-state loss
//   L_unsafe = w * mean_j |max_u Q(x_j, u) - unsafe_value|
// added to every Update (dqn.h). The gradient is checked against central
// finite differences of the same loss in double precision (including that it
// reaches only the maximising output), the loss is checked to pull V on
// unsafe states to its target, and w = 0 is checked to be the plain DQN.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "libs/nn/mlp.h"
#include "libs/rl/dqn.h"
#include "tests/support/alloc_counter.h"

namespace cosafe::rl {
namespace {

using ::testing::HasSubstr;

constexpr int kActions = 3;

sim::Space ObsSpace() {
  return sim::Space::Box(Eigen::Vector3d(-4, -5, 0), Eigen::Vector3d(4, 5, 1));
}

DqnOptions SmallOptions(double weight) {
  DqnOptions o;
  o.net_arch = {16, 16};
  o.batch_size = 8;
  o.seed = 7;
  o.learning_rate = 1e-3;
  o.unsafe_loss_weight = weight;
  o.unsafe_value = -50.0;
  o.unsafe_batch_size = 4;
  o.unsafe_buffer_size = 16;
  return o;
}

std::unique_ptr<Dqn> MakeDqn(const DqnOptions& o) {
  auto dqn = Dqn::Create(ObsSpace(), sim::Space::Discrete(kActions), o);
  EXPECT_TRUE(dqn.ok()) << dqn.status();
  return dqn.ok() ? std::move(*dqn) : nullptr;
}

// Random transitions with obs in [-1, 1]^3; `terminal_zero` makes every
// transition terminal with reward 0 (TD target 0).
ReplayBatch RandomBatch(int b, uint64_t seed, bool terminal_zero = false) {
  core::RandomStream rng(seed);
  ReplayBatch batch;
  batch.Resize(3, 1, b, false);
  for (int j = 0; j < b; ++j) {
    for (int r = 0; r < 3; ++r) {
      batch.obs(r, j) = static_cast<float>(rng.Uniform(-1, 1));
      batch.next_obs(r, j) = static_cast<float>(rng.Uniform(-1, 1));
    }
    batch.actions(0, j) = static_cast<float>(rng.UniformInt(kActions));
    batch.rewards(j) = terminal_zero ? 0.0f : static_cast<float>(rng.Uniform(-1, 1));
    batch.terminated(j) = terminal_zero || j % 5 == 0 ? 1.0f : 0.0f;
  }
  return batch;
}

nn::MlpT<double> ToDouble(const nn::Mlp& net) {
  nn::MlpT<double> out(net.spec());
  out.params() = net.params().cast<double>();
  return out;
}

// max_u Q(x, u) in double; the argmax (lowest index on ties) in *arg.
double VDouble(const nn::MlpT<double>& q_net, const Eigen::Vector3d& x, int* arg) {
  nn::MlpWorkspaceT<double> ws;
  const auto& q = q_net.Forward(x, ws);
  Eigen::Index best = 0;
  const double v = q.col(0).maxCoeff(&best);
  if (arg != nullptr) *arg = static_cast<int>(best);
  return v;
}

double VFloat(const Dqn& dqn, const Eigen::Vector3d& x) {
  nn::MlpWorkspace ws;
  const Eigen::MatrixXf xf = x.cast<float>();
  return static_cast<double>(dqn.q_net().Forward(xf, ws).col(0).maxCoeff());
}

TEST(DqnUnsafeLossTest, OptionsAndFeeding) {
  DqnOptions o = SmallOptions(1.0);
  o.unsafe_loss_weight = -1.0;
  EXPECT_THAT(ValidateDqnOptions(o).message(), HasSubstr("unsafe_loss_weight"));
  o = SmallOptions(1.0);
  o.unsafe_value = std::nan("");
  EXPECT_THAT(ValidateDqnOptions(o).message(), HasSubstr("unsafe_value"));
  o = SmallOptions(1.0);
  o.unsafe_buffer_size = 0;
  EXPECT_THAT(ValidateDqnOptions(o).message(), HasSubstr("unsafe_buffer_size"));
  o = SmallOptions(1.0);
  o.unsafe_batch_size = -1;
  EXPECT_THAT(ValidateDqnOptions(o).message(), HasSubstr("unsafe_batch_size"));
  EXPECT_EQ(Dqn::Create(ObsSpace(), sim::Space::Discrete(kActions), o).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_DOUBLE_EQ(DqnOptions{}.unsafe_loss_weight, 0.0);  // plain DQN by default

  auto plain = MakeDqn(SmallOptions(0.0));
  EXPECT_EQ(plain->AddUnsafeStates(Eigen::MatrixXd::Zero(3, 1)).code(),
            absl::StatusCode::kFailedPrecondition);

  auto dqn = MakeDqn(SmallOptions(1.0));
  EXPECT_EQ(dqn->AddUnsafeStates(Eigen::MatrixXd::Zero(2, 1)).code(),
            absl::StatusCode::kInvalidArgument);
  Eigen::MatrixXd bad = Eigen::MatrixXd::Zero(3, 2);
  bad(1, 1) = std::nan("");
  EXPECT_EQ(dqn->AddUnsafeStates(bad).code(), absl::StatusCode::kInvalidArgument);
  bad(1, 1) = INFINITY;
  EXPECT_EQ(dqn->AddUnsafeStates(bad).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(dqn->unsafe_states_stored(), 0);
  ASSERT_TRUE(dqn->AddUnsafeStates(Eigen::MatrixXd::Random(3, 10)).ok());
  EXPECT_EQ(dqn->unsafe_states_stored(), 10);
  ASSERT_TRUE(dqn->AddUnsafeStates(Eigen::MatrixXd::Random(3, 10)).ok());
  EXPECT_EQ(dqn->unsafe_states_stored(), 16);  // circular, capacity 16

  ASSERT_TRUE(dqn->Update(RandomBatch(8, 1)).ok());
  EXPECT_GT(dqn->last_unsafe_loss(), 0.0);
  std::vector<Metric> metrics;
  dqn->AppendMetrics(&metrics);
  bool has_unsafe_loss = false, has_unsafe_v = false;
  for (const Metric& m : metrics) {
    has_unsafe_loss |= m.name == "unsafe_loss";
    has_unsafe_v |= m.name == "unsafe_v";
  }
  EXPECT_TRUE(has_unsafe_loss && has_unsafe_v);
  metrics.clear();
  plain->AppendMetrics(&metrics);
  for (const Metric& m : metrics) EXPECT_NE(m.name, "unsafe_loss");
}

// Fingerprint of 50 Updates of the plain DQN (w = 0) recorded from the
// implementation before the eq. 3.6 loss existed. The release preset builds
// with -march=native, so bits may differ on another CPU: the comparison
// allows float rounding noise only (any change of the algorithm moves these
// by orders of magnitude more). On the recording machine they matched
// exactly.
TEST(DqnUnsafeLossTest, OffMatchesThePlainDqn) {
  auto run = [](const DqnOptions& o, bool add_states) {
    auto dqn = MakeDqn(o);
    if (add_states) {
      EXPECT_TRUE(dqn->AddUnsafeStates(Eigen::MatrixXd::Zero(3, 0)).ok());
    }
    double loss_sum = 0.0;
    for (int k = 0; k < 50; ++k) {
      EXPECT_TRUE(dqn->Update(RandomBatch(8, 200 + static_cast<uint64_t>(k))).ok());
      std::vector<Metric> m;
      dqn->AppendMetrics(&m);
      loss_sum += m[0].value;
    }
    return std::make_pair(Eigen::VectorXf(dqn->q_net().params()), loss_sum);
  };
  DqnOptions plain;
  plain.net_arch = {16, 16};
  plain.batch_size = 8;
  plain.seed = 7;
  plain.learning_rate = 1e-3;
  const auto [p, loss_sum] = run(plain, false);
  double s = 0.0, ws = 0.0;
  for (Eigen::Index i = 0; i < p.size(); ++i) {
    s += static_cast<double>(p[i]);
    ws += static_cast<double>(p[i]) * static_cast<double>(i % 17 + 1);
  }
  EXPECT_NEAR(s, -3.1011333137867041, 1e-5);
  EXPECT_NEAR(ws, -21.587639019300696, 1e-4);
  EXPECT_NEAR(loss_sum, 9.7455174244487353, 1e-5);
  EXPECT_NEAR(p[0], -0x1.70a7c2p-3f, 1e-6);
  EXPECT_NEAR(p[p.size() - 1], -0x1.7a5a06p-3f, 1e-6);

  // w > 0 with an empty unsafe buffer is bit-identical to w = 0 (the loss is
  // skipped and its random stream is separate).
  DqnOptions on = plain;
  on.unsafe_loss_weight = 3.0;
  on.unsafe_value = -50.0;
  const auto [p_on, loss_on] = run(on, true);
  EXPECT_EQ(p_on, p);
  EXPECT_EQ(loss_on, loss_sum);
}

// The q_net gradient with the loss minus the gradient without it (same
// seed, same TD batch, no clipping) equals the finite-difference gradient of
// w |max_u Q(x_u, u) - target|, and at the output biases it is w * sign on
// the argmax output and exactly 0 on the others. One unsafe state per run,
// so every draw of the unsafe batch is that state.
TEST(DqnUnsafeLossTest, GradientMatchesFiniteDifferences) {
  const double w = 2.5;
  const std::vector<Eigen::Vector3d> states = {
      {2.5, 3.5, 0.4}, {-3.0, 1.0, 0.9}, {0.5, -4.5, 0.1}, {-1.5, -2.0, 0.6}};
  std::vector<int> argmaxes;
  for (const double target : {-50.0, 50.0}) {  // both signs of V - target
    for (const Eigen::Vector3d& xu : states) {
      DqnOptions with_opts = SmallOptions(w);
      with_opts.unsafe_value = target;
      with_opts.max_grad_norm = 1e9;  // the difference of the grads is the unsafe term
      DqnOptions without_opts = with_opts;
      without_opts.unsafe_loss_weight = 0.0;
      auto with = MakeDqn(with_opts);
      auto without = MakeDqn(without_opts);
      ASSERT_TRUE(with->AddUnsafeStates(xu).ok());

      nn::MlpT<double> q = ToDouble(with->q_net());
      ASSERT_EQ(q.params(), ToDouble(without->q_net()).params());
      int arg = -1;
      const double v = VDouble(q, xu, &arg);
      argmaxes.push_back(arg);

      const ReplayBatch batch = RandomBatch(8, 3);
      ASSERT_TRUE(with->Update(batch).ok());
      ASSERT_TRUE(without->Update(batch).ok());
      EXPECT_NEAR(with->last_unsafe_loss(), w * std::abs(v - target), 1e-4 * std::abs(v - target));
      EXPECT_NEAR(with->last_unsafe_v(), v, 1e-5);

      const Eigen::VectorXd diff =
          with->q_net().grads().cast<double>() - without->q_net().grads().cast<double>();
      const Eigen::Index out_bias = q.bias_offset(2);
      for (int u = 0; u < kActions; ++u) {
        EXPECT_NEAR(diff[out_bias + u], u == arg ? w * (v > target ? 1.0 : -1.0) : 0.0, 1e-5)
            << "output " << u << ", argmax " << arg;
      }
      // Central differences over every parameter (no argmax switch within h).
      const double h = 1e-6;
      double max_err = 0.0, max_ref = 0.0;
      for (Eigen::Index p = 0; p < q.num_params(); ++p) {
        const double saved = q.params()[p];
        q.params()[p] = saved + h;
        const double lp = w * std::abs(VDouble(q, xu, nullptr) - target);
        q.params()[p] = saved - h;
        const double lm = w * std::abs(VDouble(q, xu, nullptr) - target);
        q.params()[p] = saved;
        const double fd = (lp - lm) / (2 * h);
        max_err = std::max(max_err, std::abs(fd - diff[p]));
        max_ref = std::max(max_ref, std::abs(fd));
      }
      EXPECT_GT(max_ref, 0.1);
      EXPECT_LT(max_err, 1e-4 * std::max(1.0, max_ref)) << "target " << target;
    }
  }
  // The states were chosen so that the routing is exercised on more than one
  // output.
  std::sort(argmaxes.begin(), argmaxes.end());
  EXPECT_GE(std::unique(argmaxes.begin(), argmaxes.end()) - argmaxes.begin(), 2);
}

// TD batches of terminal zero-reward transitions near the origin (TD target
// 0) plus the loss on two far unsafe states: V(x_u) goes to unsafe_value;
// without the loss it stays near the TD scale.
TEST(DqnUnsafeLossTest, PullsUnsafeValuesToTheTarget) {
  const Eigen::Matrix<double, 3, 2> xu{{3.0, -3.5}, {4.0, -4.5}, {0.2, 0.7}};
  auto run = [&](double w) {
    DqnOptions o = SmallOptions(w);
    o.learning_rate = 3e-3;
    auto dqn = MakeDqn(o);
    if (w > 0) {
      EXPECT_TRUE(dqn->AddUnsafeStates(xu).ok());
    }
    for (int k = 0; k < 1500; ++k) {
      EXPECT_TRUE(dqn->Update(RandomBatch(8, 100 + static_cast<uint64_t>(k), true)).ok());
    }
    return Eigen::Vector2d(VFloat(*dqn, xu.col(0)), VFloat(*dqn, xu.col(1)));
  };
  const Eigen::Vector2d with = run(1.0);
  const Eigen::Vector2d without = run(0.0);
  EXPECT_NEAR(with(0), -50.0, 2.5);
  EXPECT_NEAR(with(1), -50.0, 2.5);
  EXPECT_GT(without.minCoeff(), -10.0);
}

TEST(DqnUnsafeLossTest, SteadyStateUpdateAllocatesNothing) {
  if (!cosafe::testing::AllocationCountingAvailable()) {
    GTEST_SKIP() << cosafe::testing::kAllocationCountingUnavailable;
  }
  auto dqn = MakeDqn(SmallOptions(1.0));
  ASSERT_TRUE(dqn->AddUnsafeStates(Eigen::MatrixXd::Random(3, 5)).ok());
  const ReplayBatch batch = RandomBatch(8, 4);
  for (int k = 0; k < 3; ++k) ASSERT_TRUE(dqn->Update(batch).ok());
  const Eigen::MatrixXd more = Eigen::MatrixXd::Random(3, 2);
  EXPECT_EQ(cosafe::testing::CountAllocations([&] {
              for (int k = 0; k < 20; ++k) {
                (void)dqn->Update(batch);
                (void)dqn->AddUnsafeStates(more);
              }
            }),
            0);
  EXPECT_GT(dqn->last_unsafe_loss(), 0.0);
}

}  // namespace
}  // namespace cosafe::rl
