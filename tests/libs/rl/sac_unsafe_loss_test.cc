// Thesis eq. 3.6 in SAC: the supervised unsafe-state loss
//   L_unsafe = w * mean_j |min_i Q_i(x_j, tanh(mean(x_j))) - unsafe_value|
// added to every critic update (sac.h). The gradient is checked against
// central finite differences of the same loss in double precision, and the
// loss is checked to pull V on unsafe states to its target.
#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "libs/nn/mlp.h"
#include "libs/rl/sac.h"
#include "tests/support/alloc_counter.h"

namespace cosafe::rl {
namespace {

using ::testing::HasSubstr;

sim::Space ObsSpace() {
  return sim::Space::Box(Eigen::Vector3d(-4, -5, 0), Eigen::Vector3d(4, 5, 1));
}
sim::Space ActSpace() { return sim::Space::Box(Eigen::VectorXd::Constant(1, -2.0), Eigen::VectorXd::Constant(1, 2.0)); }

SacOptions SmallOptions(double weight) {
  SacOptions o;
  o.net_arch = {16, 16};
  o.batch_size = 8;
  o.seed = 7;
  o.unsafe_loss_weight = weight;
  o.unsafe_value = -50.0;
  o.unsafe_batch_size = 4;
  o.unsafe_buffer_size = 16;
  return o;
}

ReplayBatch RandomBatch(int b, uint64_t seed) {
  core::RandomStream rng(seed);
  ReplayBatch batch;
  batch.Resize(3, 1, b, false);
  for (int j = 0; j < b; ++j) {
    for (int r = 0; r < 3; ++r) {
      batch.obs(r, j) = static_cast<float>(rng.Uniform(-1, 1));
      batch.next_obs(r, j) = static_cast<float>(rng.Uniform(-1, 1));
    }
    batch.actions(0, j) = static_cast<float>(rng.Uniform(-1, 1));
    batch.rewards(j) = static_cast<float>(rng.Uniform(-1, 1));
    batch.terminated(j) = 0.0f;
  }
  return batch;
}

nn::MlpT<double> ToDouble(const nn::Mlp& net) {
  nn::MlpT<double> out(net.spec());
  out.params() = net.params().cast<double>();
  return out;
}

// min_i Q_i(x, tanh(mean(x))) in double; returns the argmin in *arg.
double VDouble(const nn::MlpT<double>& actor, const std::vector<nn::MlpT<double>>& critics,
               const Eigen::Vector3d& x, int* arg) {
  nn::MlpWorkspaceT<double> ws;
  const double mean = actor.Forward(x, ws)(0, 0);
  Eigen::Vector4d sa;
  sa << x, std::tanh(mean);
  double best = 0.0;
  for (size_t i = 0; i < critics.size(); ++i) {
    const double q = critics[i].Forward(sa, ws)(0, 0);
    if (i == 0 || q < best) {
      best = q;
      if (arg != nullptr) *arg = static_cast<int>(i);
    }
  }
  return best;
}

TEST(SacUnsafeLossTest, OptionsAndFeeding) {
  SacOptions o = SmallOptions(1.0);
  o.unsafe_loss_weight = -1.0;
  EXPECT_THAT(ValidateSacOptions(o).message(), HasSubstr("unsafe_loss_weight"));
  o = SmallOptions(1.0);
  o.unsafe_value = std::nan("");
  EXPECT_THAT(ValidateSacOptions(o).message(), HasSubstr("unsafe_value"));
  o = SmallOptions(1.0);
  o.unsafe_buffer_size = 0;
  EXPECT_THAT(ValidateSacOptions(o).message(), HasSubstr("unsafe_buffer_size"));
  o = SmallOptions(1.0);
  o.unsafe_batch_size = -1;
  EXPECT_THAT(ValidateSacOptions(o).message(), HasSubstr("unsafe_batch_size"));
  EXPECT_DOUBLE_EQ(SacOptions{}.unsafe_loss_weight, 0.0);  // plain SAC by default

  auto plain = Sac::Create(ObsSpace(), ActSpace(), SmallOptions(0.0));
  ASSERT_TRUE(plain.ok());
  EXPECT_EQ((*plain)->AddUnsafeStates(Eigen::MatrixXd::Zero(3, 1)).code(),
            absl::StatusCode::kFailedPrecondition);

  auto sac = Sac::Create(ObsSpace(), ActSpace(), SmallOptions(1.0));
  ASSERT_TRUE(sac.ok());
  EXPECT_EQ((*sac)->AddUnsafeStates(Eigen::MatrixXd::Zero(2, 1)).code(),
            absl::StatusCode::kInvalidArgument);
  Eigen::MatrixXd bad = Eigen::MatrixXd::Zero(3, 2);
  bad(1, 1) = std::nan("");
  EXPECT_EQ((*sac)->AddUnsafeStates(bad).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ((*sac)->unsafe_states_stored(), 0);
  ASSERT_TRUE((*sac)->AddUnsafeStates(Eigen::MatrixXd::Random(3, 10)).ok());
  EXPECT_EQ((*sac)->unsafe_states_stored(), 10);
  ASSERT_TRUE((*sac)->AddUnsafeStates(Eigen::MatrixXd::Random(3, 10)).ok());
  EXPECT_EQ((*sac)->unsafe_states_stored(), 16);  // circular, capacity 16

  // Empty unsafe buffer: the loss is skipped (plain SAC update).
  auto fresh = Sac::Create(ObsSpace(), ActSpace(), SmallOptions(1.0));
  ASSERT_TRUE(fresh.ok());
  ASSERT_TRUE((*fresh)->Update(RandomBatch(8, 1)).ok());
  EXPECT_EQ((*fresh)->last_unsafe_loss(), 0.0);
  std::vector<Metric> metrics;
  (*sac)->AppendMetrics(&metrics);
  bool has_unsafe_loss = false;
  for (const Metric& m : metrics) has_unsafe_loss |= m.name == "unsafe_loss";
  EXPECT_TRUE(has_unsafe_loss);
}

// The critic gradient with the loss minus the gradient without it (same
// seed, same batch: the TD part is bit-identical) equals the finite-
// difference gradient of w |min_i Q_i(x_u, pi(x_u)) - target|. One unsafe
// state so that the sampled unsafe batch is known (every draw is it).
TEST(SacUnsafeLossTest, CriticGradientMatchesFiniteDifferences) {
  const double w = 2.5;
  for (const double target : {-50.0, 50.0}) {  // both signs of V - target
    SacOptions with_opts = SmallOptions(w);
    with_opts.unsafe_value = target;
    auto with = Sac::Create(ObsSpace(), ActSpace(), with_opts);
    auto without = Sac::Create(ObsSpace(), ActSpace(), SmallOptions(0.0));
    ASSERT_TRUE(with.ok() && without.ok());
    const Eigen::Vector3d xu(2.5, 3.5, 0.4);
    ASSERT_TRUE((*with)->AddUnsafeStates(xu).ok());

    // Reference copies before the update.
    const nn::MlpT<double> actor = ToDouble((*with)->actor());
    std::vector<nn::MlpT<double>> critics = {ToDouble((*with)->critic(0)),
                                             ToDouble((*with)->critic(1))};
    ASSERT_EQ(critics[0].params(), ToDouble((*without)->critic(0)).params());
    int arg = -1;
    const double v = VDouble(actor, critics, xu, &arg);

    const ReplayBatch batch = RandomBatch(8, 3);
    ASSERT_TRUE((*with)->Update(batch).ok());
    ASSERT_TRUE((*without)->Update(batch).ok());
    EXPECT_NEAR((*with)->last_unsafe_loss(), w * std::abs(v - target), 1e-3 * std::abs(v - target) + 1e-4);
    EXPECT_NEAR((*with)->last_unsafe_v(), v, 1e-4);

    for (int i = 0; i < 2; ++i) {
      const Eigen::VectorXd diff = ((*with)->critic(i).grads().cast<double>() -
                                    (*without)->critic(i).grads().cast<double>());
      if (i != arg) {
        EXPECT_LT(diff.cwiseAbs().maxCoeff(), 1e-6) << "critic " << i << " is not the minimum";
        continue;
      }
      // Closed form at the output bias: w * sign(V - target).
      const Eigen::Index last_bias = critics[static_cast<size_t>(i)].bias_offset(2);
      EXPECT_NEAR(diff[last_bias], w * (v > target ? 1.0 : -1.0), 1e-5);
      // Central differences over every parameter.
      const double h = 1e-6;
      double max_err = 0.0, max_ref = 0.0;
      for (Eigen::Index p = 0; p < critics[static_cast<size_t>(i)].num_params(); ++p) {
        nn::MlpT<double>& c = critics[static_cast<size_t>(i)];
        const double saved = c.params()[p];
        c.params()[p] = saved + h;
        const double lp = w * std::abs(VDouble(actor, critics, xu, nullptr) - target);
        c.params()[p] = saved - h;
        const double lm = w * std::abs(VDouble(actor, critics, xu, nullptr) - target);
        c.params()[p] = saved;
        const double fd = (lp - lm) / (2 * h);
        max_err = std::max(max_err, std::abs(fd - diff[p]));
        max_ref = std::max(max_ref, std::abs(fd));
      }
      EXPECT_GT(max_ref, 0.1);
      EXPECT_LT(max_err, 1e-4 * std::max(1.0, max_ref)) << "critic " << i;
    }
    // The actor's gradient is not touched by the loss (action held fixed):
    // the actor update uses the updated critics, which differ, so compare
    // only that the loss did not produce a NaN.
    EXPECT_TRUE((*with)->actor().params().allFinite());
  }
}

// Training on random TD batches (rewards in [-1, 1]) with the loss pulls
// V(x_u) to the target; without it V stays near the TD scale.
TEST(SacUnsafeLossTest, PullsUnsafeValuesToTheTarget) {
  const Eigen::Matrix<double, 3, 2> xu{{3.0, -3.5}, {4.0, -4.5}, {0.2, 0.7}};
  auto run = [&](double w) {
    SacOptions o = SmallOptions(w);
    o.learning_rate = 3e-3;
    auto sac = Sac::Create(ObsSpace(), ActSpace(), o);
    EXPECT_TRUE(sac.ok());
    if (w > 0) {
      EXPECT_TRUE((*sac)->AddUnsafeStates(xu).ok());
    }
    for (int k = 0; k < 1500; ++k) {
      EXPECT_TRUE((*sac)->Update(RandomBatch(8, 100 + static_cast<uint64_t>(k))).ok());
    }
    Eigen::MatrixXd acts;
    EXPECT_TRUE((*sac)->Act(xu, true, &acts).ok());
    const Eigen::RowVectorXf v = (*sac)->QValues(xu, acts);
    return Eigen::Vector2d(v(0), v(1));
  };
  const Eigen::Vector2d with = run(1.0);
  const Eigen::Vector2d without = run(0.0);
  EXPECT_NEAR(with(0), -50.0, 5.0);
  EXPECT_NEAR(with(1), -50.0, 5.0);
  EXPECT_GT(without.minCoeff(), -20.0);
}

TEST(SacUnsafeLossTest, SteadyStateUpdateAllocatesNothing) {
  if (!cosafe::testing::AllocationCountingAvailable()) {
    GTEST_SKIP() << cosafe::testing::kAllocationCountingUnavailable;
  }
  auto sac = Sac::Create(ObsSpace(), ActSpace(), SmallOptions(1.0));
  ASSERT_TRUE(sac.ok());
  ASSERT_TRUE((*sac)->AddUnsafeStates(Eigen::MatrixXd::Random(3, 5)).ok());
  const ReplayBatch batch = RandomBatch(8, 4);
  for (int k = 0; k < 3; ++k) ASSERT_TRUE((*sac)->Update(batch).ok());
  const Eigen::MatrixXd more = Eigen::MatrixXd::Random(3, 2);
  EXPECT_EQ(cosafe::testing::CountAllocations([&] {
              for (int k = 0; k < 20; ++k) {
                (void)(*sac)->Update(batch);
                (void)(*sac)->AddUnsafeStates(more);
              }
            }),
            0);
  EXPECT_GT((*sac)->last_unsafe_loss(), 0.0);
}

}  // namespace
}  // namespace cosafe::rl
