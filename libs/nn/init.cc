#include "libs/nn/init.h"

#include <cmath>

#include "Eigen/QR"

namespace cosafe::nn {

template <typename Scalar>
using MatrixRef = Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>>;

template <typename Scalar>
void InitOrthogonal(MatrixRef<Scalar> w, double gain, core::RandomStream& rng) {
  const Eigen::Index rows = w.rows();
  const Eigen::Index cols = w.cols();
  if (rows == 0 || cols == 0) return;
  // Work in double with the tall orientation (m >= n), as torch does.
  const bool transpose = rows < cols;
  const Eigen::Index m = transpose ? cols : rows;
  const Eigen::Index n = transpose ? rows : cols;
  Eigen::MatrixXd g(m, n);
  for (Eigen::Index j = 0; j < n; ++j) {
    for (Eigen::Index i = 0; i < m; ++i) g(i, j) = rng.Normal();
  }
  Eigen::HouseholderQR<Eigen::MatrixXd> qr(g);
  Eigen::MatrixXd q = qr.householderQ() * Eigen::MatrixXd::Identity(m, n);
  const Eigen::MatrixXd r = qr.matrixQR().topRows(n).template triangularView<Eigen::Upper>();
  for (Eigen::Index j = 0; j < n; ++j) {
    if (r(j, j) < 0.0) q.col(j) = -q.col(j);
  }
  q *= gain;
  if (transpose) {
    w = q.transpose().cast<Scalar>();
  } else {
    w = q.cast<Scalar>();
  }
}

template <typename Scalar>
void FillUniform(MatrixRef<Scalar> w, double bound, core::RandomStream& rng) {
  for (Eigen::Index j = 0; j < w.cols(); ++j) {
    for (Eigen::Index i = 0; i < w.rows(); ++i) {
      w(i, j) = static_cast<Scalar>(rng.Uniform(-bound, bound));
    }
  }
}

template <typename Scalar>
void InitXavierUniform(MatrixRef<Scalar> w, double gain, core::RandomStream& rng) {
  const double fan = static_cast<double>(w.rows() + w.cols());
  FillUniform<Scalar>(w, gain * std::sqrt(6.0 / fan), rng);
}

template <typename Scalar>
void InitHeNormal(MatrixRef<Scalar> w, double gain, core::RandomStream& rng) {
  const double std_dev = gain / std::sqrt(static_cast<double>(w.cols()));
  for (Eigen::Index j = 0; j < w.cols(); ++j) {
    for (Eigen::Index i = 0; i < w.rows(); ++i) {
      w(i, j) = static_cast<Scalar>(rng.Normal(0.0, std_dev));
    }
  }
}

template <typename Scalar>
void InitHeUniform(MatrixRef<Scalar> w, double gain, core::RandomStream& rng) {
  FillUniform<Scalar>(w, gain * std::sqrt(3.0 / static_cast<double>(w.cols())), rng);
}

template <typename Scalar>
void InitMlp(MlpT<Scalar>& net, const MlpInit& init, core::RandomStream& rng) {
  for (int l = 0; l < net.num_layers(); ++l) {
    const double gain = l + 1 == net.num_layers() ? init.output_gain : init.hidden_gain;
    auto w = net.weight(l);
    auto b = net.bias(l);
    b.setZero();
    switch (init.scheme) {
      case InitScheme::kOrthogonal:
        InitOrthogonal<Scalar>(w, gain, rng);
        break;
      case InitScheme::kXavierUniform:
        InitXavierUniform<Scalar>(w, gain, rng);
        break;
      case InitScheme::kHeNormal:
        InitHeNormal<Scalar>(w, gain, rng);
        break;
      case InitScheme::kHeUniform:
        InitHeUniform<Scalar>(w, gain, rng);
        break;
      case InitScheme::kTorchDefault: {
        const double bound = 1.0 / std::sqrt(static_cast<double>(net.layer_in(l)));
        FillUniform<Scalar>(w, bound, rng);
        for (Eigen::Index i = 0; i < b.size(); ++i) {
          b(i) = static_cast<Scalar>(rng.Uniform(-bound, bound));
        }
        break;
      }
    }
  }
  net.ZeroGrads();
}

#define COSAFE_NN_INSTANTIATE_INIT(S)                                              \
  template void InitOrthogonal<S>(MatrixRef<S>, double, core::RandomStream&);     \
  template void InitXavierUniform<S>(MatrixRef<S>, double, core::RandomStream&);  \
  template void InitHeNormal<S>(MatrixRef<S>, double, core::RandomStream&);       \
  template void InitHeUniform<S>(MatrixRef<S>, double, core::RandomStream&);      \
  template void InitMlp<S>(MlpT<S>&, const MlpInit&, core::RandomStream&);
COSAFE_NN_INSTANTIATE_INIT(float)
COSAFE_NN_INSTANTIATE_INIT(double)
#undef COSAFE_NN_INSTANTIATE_INIT

}  // namespace cosafe::nn
