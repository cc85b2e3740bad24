// Distributions: closed forms, numerical integration, change of variables,
// and gradients against finite differences.
#include "libs/nn/distributions.h"

#include <array>
#include <cmath>
#include <numbers>
#include <vector>

#include "gtest/gtest.h"
#include "libs/core/random.h"

namespace cosafe::nn {
namespace {

using MatD = Eigen::MatrixXd;
using VecD = Eigen::VectorXd;
using RowD = Eigen::RowVectorXd;

TEST(DiagGaussianTest, LogProbAndEntropyMatchClosedForm) {
  MatD mean(2, 2);
  mean << 0.5, -1.0, 0.0, 2.0;
  VecD log_std(2);
  log_std << std::log(0.5), std::log(2.0);
  MatD a(2, 2);
  a << 1.0, -1.0, 1.0, 0.0;
  RowD lp;
  DiagGaussianT<double>::LogProb(mean, log_std, a, &lp);
  // Column 0: z = ((1 - 0.5)/0.5, (1 - 0)/2) = (1, 0.5).
  const double c = std::log(2 * std::numbers::pi);
  EXPECT_NEAR(lp(0), -0.5 * (1.0 + 0.25) - std::log(0.5) - std::log(2.0) - c, 1e-12);
  // Column 1: z = (0, (0 - 2)/2 = -1).
  EXPECT_NEAR(lp(1), -0.5 * (0.0 + 1.0) - std::log(0.5) - std::log(2.0) - c, 1e-12);
  // Entropy of N(., diag(0.25, 4)): 0.5 log((2 pi e)^2 * 0.25 * 4).
  EXPECT_NEAR(DiagGaussianT<double>::Entropy(log_std),
              0.5 * std::log(std::pow(2 * std::numbers::pi * std::numbers::e, 2) * 1.0), 1e-12);
}

TEST(DiagGaussianTest, SampleMomentsAndGradients) {
  MatD mean = MatD::Constant(2, 20000, 0.0);
  mean.row(0).setConstant(1.5);
  VecD log_std(2);
  log_std << std::log(0.3), std::log(2.0);
  core::RandomStream rng(42);
  MatD a;
  DiagGaussianT<double>::Sample(mean, log_std, rng, &a);
  EXPECT_NEAR(a.row(0).mean(), 1.5, 0.01);
  EXPECT_NEAR(std::sqrt((a.row(1).array() - a.row(1).mean()).square().mean()), 2.0, 0.04);

  // Gradient check on 3 samples with weights w: L = sum_b w_b logp_b.
  MatD m3 = mean.leftCols(3);
  m3(1, 2) = -0.4;
  const MatD a3 = a.leftCols(3);
  RowD w(3);
  w << 0.7, -1.3, 0.4;
  MatD dmean;
  VecD dls = VecD::Zero(2);
  DiagGaussianT<double>::LogProbBackward(m3, log_std, a3, w, &dmean, &dls);
  auto loss = [&](const MatD& m, const VecD& ls) {
    RowD lp;
    DiagGaussianT<double>::LogProb(m, ls, a3, &lp);
    return (lp.array() * w.array()).sum();
  };
  const double h = 1e-6;
  for (Eigen::Index j = 0; j < 3; ++j) {
    for (Eigen::Index i = 0; i < 2; ++i) {
      MatD mp = m3, mm = m3;
      mp(i, j) += h;
      mm(i, j) -= h;
      EXPECT_NEAR(dmean(i, j), (loss(mp, log_std) - loss(mm, log_std)) / (2 * h), 1e-6);
    }
  }
  for (Eigen::Index i = 0; i < 2; ++i) {
    VecD lp = log_std, lm = log_std;
    lp(i) += h;
    lm(i) -= h;
    EXPECT_NEAR(dls(i), (loss(m3, lp) - loss(m3, lm)) / (2 * h), 1e-6);
  }
}

TEST(SquashedGaussianTest, DensityIntegratesToOneOverTheInterval) {
  // 1-D: integrate pi(a) over (-1, 1) with the substitution a = tanh(u),
  // da = (1 - a^2) du, would be trivial, so integrate in a directly with a
  // fine midpoint rule. Cases include a mean near the boundary and a wide
  // sigma, where the density piles up at +-1.
  const std::array<std::array<double, 2>, 4> cases = {
      {{0.0, 0.0}, {0.7, std::log(0.5)}, {-1.5, std::log(0.3)}, {0.3, std::log(1.5)}}};
  for (const auto& [mu, ls] : cases) {
    const int n = 200000;
    MatD mean = MatD::Constant(1, n, mu);
    MatD log_std = MatD::Constant(1, n, ls);
    MatD a(1, n);
    for (int k = 0; k < n; ++k) a(0, k) = -1.0 + (k + 0.5) * (2.0 / n);
    RowD lp;
    SquashedGaussianT<double>::LogProb(mean, log_std, a, &lp);
    const double integral = lp.array().exp().sum() * (2.0 / n);
    EXPECT_NEAR(integral, 1.0, 2e-3) << "mu " << mu << " log_std " << ls;
  }
}

TEST(SquashedGaussianTest, ChangeOfVariablesAndStableCorrection) {
  // log pi(a) = log N(u) - log(1 - tanh(u)^2), computed naively for moderate u.
  MatD mean(2, 3);
  mean << 0.1, -0.5, 1.0, 0.3, 0.0, -2.0;
  MatD log_std(2, 3);
  log_std << -0.5, 0.2, -1.0, 0.0, 0.4, -0.3;
  MatD eps(2, 3);
  eps << 0.5, -1.2, 0.3, 1.1, -0.2, 0.8;
  MatD u, a;
  RowD lp;
  SquashedGaussianT<double>::SampleWithNoise(mean, log_std, eps, &u, &a, &lp);
  for (int b = 0; b < 3; ++b) {
    double naive = 0;
    for (int i = 0; i < 2; ++i) {
      const double s = std::exp(log_std(i, b));
      const double z = (u(i, b) - mean(i, b)) / s;
      naive += -0.5 * z * z - std::log(s) - 0.5 * std::log(2 * std::numbers::pi) -
               std::log(1 - std::tanh(u(i, b)) * std::tanh(u(i, b)));
      EXPECT_NEAR(a(i, b), std::tanh(mean(i, b) + s * eps(i, b)), 1e-15);
    }
    EXPECT_NEAR(lp(b), naive, 1e-10);
  }
  RowD lp2;
  SquashedGaussianT<double>::LogProbFromPreTanh(mean, log_std, u, &lp2);
  EXPECT_LT((lp - lp2).cwiseAbs().maxCoeff(), 1e-12);
  // Saturated u: naive log(1 - tanh^2) is -inf in float, the stable form is
  // finite and equals 2 (log 2 - |u|) asymptotically.
  Eigen::MatrixXf mf = Eigen::MatrixXf::Constant(1, 1, 30.0F);
  Eigen::MatrixXf lsf = Eigen::MatrixXf::Constant(1, 1, -2.0F);
  Eigen::MatrixXf ef = Eigen::MatrixXf::Zero(1, 1);
  Eigen::MatrixXf uf, af;
  Eigen::RowVectorXf lpf;
  SquashedGaussian::SampleWithNoise(mf, lsf, ef, &uf, &af, &lpf);
  ASSERT_TRUE(std::isfinite(lpf(0)));
  EXPECT_NEAR(lpf(0), 2.0F - 0.5F * static_cast<float>(std::log(2 * std::numbers::pi)) -
                          2.0F * (static_cast<float>(std::log(2.0)) - 30.0F),
              1e-3F);
}

TEST(SquashedGaussianTest, BackwardMatchesFiniteDifferences) {
  // L = sum_b [alpha_b log pi_b - q . a_b] with eps fixed (reparameterised).
  MatD mean(2, 3);
  mean << 0.1, -0.5, 1.0, 0.3, 0.0, -1.2;
  MatD log_std(2, 3);
  log_std << -0.5, 0.2, -1.0, 0.0, 0.4, -0.3;
  MatD eps(2, 3);
  eps << 0.5, -1.2, 0.3, 1.1, -0.2, 0.8;
  MatD qw(2, 3);  // dQ/da of a linear "critic" Q = sum qw .* a
  qw << 1.0, -0.5, 0.2, 0.3, 2.0, -1.0;
  RowD alpha(3);
  alpha << 0.2, 0.5, 0.1;
  auto loss = [&](const MatD& m, const MatD& ls) {
    MatD u, a;
    RowD lp;
    SquashedGaussianT<double>::SampleWithNoise(m, ls, eps, &u, &a, &lp);
    return (alpha.array() * lp.array()).sum() - (qw.array() * a.array()).sum();
  };
  MatD u, a;
  RowD lp;
  SquashedGaussianT<double>::SampleWithNoise(mean, log_std, eps, &u, &a, &lp);
  MatD dmean, dls;
  SquashedGaussianT<double>::Backward(log_std, eps, a, -qw, alpha, &dmean, &dls);
  const double h = 1e-6;
  for (int j = 0; j < 3; ++j) {
    for (int i = 0; i < 2; ++i) {
      MatD p = mean, m = mean;
      p(i, j) += h;
      m(i, j) -= h;
      EXPECT_NEAR(dmean(i, j), (loss(p, log_std) - loss(m, log_std)) / (2 * h), 1e-7);
      MatD lp_ = log_std, lm_ = log_std;
      lp_(i, j) += h;
      lm_(i, j) -= h;
      EXPECT_NEAR(dls(i, j), (loss(mean, lp_) - loss(mean, lm_)) / (2 * h), 1e-7);
    }
  }
}

TEST(CategoricalTest, EntropyLogProbSampleAndGradient) {
  MatD logits(3, 2);
  logits << 0.0, 100.0, 0.0, 100.0, 0.0, 100.0;  // uniform, also with large logits
  MatD logp, p;
  CategoricalT<double>::LogSoftmax(logits, &logp, &p);
  RowD h;
  CategoricalT<double>::Entropy(logp, &h);
  EXPECT_NEAR(h(0), std::log(3.0), 1e-12);
  EXPECT_NEAR(h(1), std::log(3.0), 1e-12);
  EXPECT_NEAR(p(1, 1), 1.0 / 3, 1e-12);

  // A skewed distribution: p = softmax(log(0.5), log(0.3), log(0.2)).
  MatD l2(3, 1);
  l2 << std::log(0.5), std::log(0.3), std::log(0.2);
  CategoricalT<double>::LogSoftmax(l2, &logp, &p);
  CategoricalT<double>::Entropy(logp, &h);
  EXPECT_NEAR(h(0), -(0.5 * std::log(0.5) + 0.3 * std::log(0.3) + 0.2 * std::log(0.2)), 1e-12);
  std::vector<int32_t> act(1, 1);
  RowD lp;
  CategoricalT<double>::LogProb(logp, act, &lp);
  EXPECT_NEAR(lp(0), std::log(0.3), 1e-12);

  // Sampling frequencies.
  const int n = 30000;
  MatD pn = p.replicate(1, n);
  std::vector<int32_t> s(n);
  core::RandomStream rng(9);
  CategoricalT<double>::Sample(pn, rng, s);
  std::array<int, 3> counts{};
  for (int32_t k : s) ++counts[static_cast<size_t>(k)];
  EXPECT_NEAR(counts[0] / double(n), 0.5, 0.01);
  EXPECT_NEAR(counts[2] / double(n), 0.2, 0.01);

  // d/dlogits of 0.7 logp(a=1) + 0.3 H against finite differences.
  MatD l3(3, 1);
  l3 << 0.2, -0.4, 1.1;
  RowD wl(1), we(1);
  wl << 0.7;
  we << 0.3;
  auto loss = [&](const MatD& l) {
    MatD lg;
    CategoricalT<double>::LogSoftmax(l, &lg, nullptr);
    RowD e, q;
    CategoricalT<double>::Entropy(lg, &e);
    CategoricalT<double>::LogProb(lg, act, &q);
    return 0.7 * q(0) + 0.3 * e(0);
  };
  CategoricalT<double>::LogSoftmax(l3, &logp, nullptr);
  MatD dl;
  CategoricalT<double>::Backward(logp, act, wl, we, &dl);
  for (int i = 0; i < 3; ++i) {
    MatD lp_ = l3, lm_ = l3;
    lp_(i) += 1e-6;
    lm_(i) -= 1e-6;
    EXPECT_NEAR(dl(i), (loss(lp_) - loss(lm_)) / 2e-6, 1e-8);
  }
}

TEST(EpsilonGreedyTest, GreedyAndExploringFrequencies) {
  Eigen::MatrixXf q(4, 2);
  q << 0, 5, 3, 5, 1, 0, 3, 1;  // col 0 argmax: 1 (tie 1/3 -> lowest), col 1: 0 (tie 0/1)
  std::vector<int32_t> a(2);
  EpsilonGreedy::Argmax<float>(q, a);
  EXPECT_EQ(a[0], 1);
  EXPECT_EQ(a[1], 0);
  core::RandomStream rng(11);
  EpsilonGreedy::Select<float>(q, 0.0, rng, a);
  EXPECT_EQ(a[0], 1);
  // epsilon 0.4: P(greedy) = 0.6 + 0.4/4 = 0.7.
  const int n = 40000;
  Eigen::MatrixXf qn = q.col(0).replicate(1, n);
  std::vector<int32_t> an(n);
  EpsilonGreedy::Select<float>(qn, 0.4, rng, an);
  int greedy = 0;
  for (int32_t k : an) greedy += k == 1;
  EXPECT_NEAR(greedy / double(n), 0.7, 0.01);
  EXPECT_DOUBLE_EQ(EpsilonGreedy::LinearSchedule(1.0, 0.05, 0.1, 0, 1000), 1.0);
  EXPECT_NEAR(EpsilonGreedy::LinearSchedule(1.0, 0.05, 0.1, 50, 1000), 0.525, 1e-12);
  EXPECT_DOUBLE_EQ(EpsilonGreedy::LinearSchedule(1.0, 0.05, 0.1, 500, 1000), 0.05);
}

}  // namespace
}  // namespace cosafe::nn
