#include "libs/nn/normalizer.h"

#include <cmath>
#include <limits>

#include "absl/strings/str_cat.h"
#include "libs/core/check.h"

namespace cosafe::nn {

RunningMeanStd::RunningMeanStd(int dim, const NormalizerOptions& options)
    : options_(options),
      mean_(Eigen::VectorXd::Zero(dim)),
      var_(Eigen::VectorXd::Ones(dim)),
      count_(options.initial_count),
      inv_std_f_(dim),
      mean_f_(dim),
      batch_mean_(dim),
      batch_var_(dim) {
  COSAFE_CHECK(dim >= 1, "RunningMeanStd: dim {} < 1", dim);
  COSAFE_CHECK(options.norm_epsilon >= 0.0 && options.initial_count > 0.0,
               "RunningMeanStd: bad options");
  RefreshScale();
}

void RunningMeanStd::RefreshScale() {
  mean_f_ = mean_.cast<float>();
  inv_std_f_ = (var_.array() + options_.norm_epsilon).rsqrt().cast<float>().matrix();
}

void RunningMeanStd::Update(const Eigen::Ref<const Matrix>& batch) {
  COSAFE_CHECK(batch.rows() == dim() && batch.cols() >= 1,
               "RunningMeanStd::Update: batch {}x{} for dim {}", batch.rows(), batch.cols(), dim());
  const double n = static_cast<double>(batch.cols());
  batch_mean_.setZero();
  for (Eigen::Index b = 0; b < batch.cols(); ++b) batch_mean_ += batch.col(b).cast<double>();
  batch_mean_ /= n;
  batch_var_.setZero();
  for (Eigen::Index b = 0; b < batch.cols(); ++b) {
    batch_var_.array() += (batch.col(b).cast<double>() - batch_mean_).array().square();
  }
  batch_var_ /= n;
  UpdateFromMoments(batch_mean_, batch_var_, n);
}

void RunningMeanStd::UpdateFromMoments(const Eigen::Ref<const Eigen::VectorXd>& batch_mean,
                                       const Eigen::Ref<const Eigen::VectorXd>& batch_var,
                                       double batch_count) {
  COSAFE_CHECK(batch_mean.size() == dim() && batch_var.size() == dim() && batch_count > 0.0,
               "RunningMeanStd::UpdateFromMoments: bad shapes or count");
  const double total = count_ + batch_count;
  for (Eigen::Index i = 0; i < mean_.size(); ++i) {
    const double delta = batch_mean(i) - mean_(i);
    const double m2 = var_(i) * count_ + batch_var(i) * batch_count +
                      delta * delta * count_ * batch_count / total;
    mean_(i) += delta * batch_count / total;
    var_(i) = m2 / total;
  }
  count_ = total;
  RefreshScale();
}

void RunningMeanStd::Normalize(const Eigen::Ref<const Matrix>& in, Matrix* out) const {
  COSAFE_CHECK(in.rows() == dim(), "RunningMeanStd::Normalize: {} rows for dim {}", in.rows(),
               dim());
  if (out->rows() != in.rows() || out->cols() != in.cols()) out->resize(in.rows(), in.cols());
  const bool clip = options_.clip > 0.0 && std::isfinite(options_.clip);
  const float c = static_cast<float>(options_.clip);
  for (Eigen::Index b = 0; b < in.cols(); ++b) {
    if (clip) {
      out->col(b).array() =
          ((in.col(b).array() - mean_f_.array()) * inv_std_f_.array()).max(-c).min(c);
    } else {
      out->col(b).array() = (in.col(b).array() - mean_f_.array()) * inv_std_f_.array();
    }
  }
}

void RunningMeanStd::NormalizeInPlace(Eigen::Ref<Matrix> x) const {
  COSAFE_CHECK(x.rows() == dim(), "RunningMeanStd::NormalizeInPlace: {} rows for dim {}", x.rows(),
               dim());
  const bool clip = options_.clip > 0.0 && std::isfinite(options_.clip);
  const float c = static_cast<float>(options_.clip);
  for (Eigen::Index b = 0; b < x.cols(); ++b) {
    if (clip) {
      x.col(b).array() = ((x.col(b).array() - mean_f_.array()) * inv_std_f_.array()).max(-c).min(c);
    } else {
      x.col(b).array() = (x.col(b).array() - mean_f_.array()) * inv_std_f_.array();
    }
  }
}

void RunningMeanStd::Unnormalize(const Eigen::Ref<const Matrix>& in, Matrix* out) const {
  COSAFE_CHECK(in.rows() == dim(), "RunningMeanStd::Unnormalize: {} rows for dim {}", in.rows(),
               dim());
  if (out->rows() != in.rows() || out->cols() != in.cols()) out->resize(in.rows(), in.cols());
  for (Eigen::Index b = 0; b < in.cols(); ++b) {
    out->col(b).array() = in.col(b).array() / inv_std_f_.array() + mean_f_.array();
  }
}

absl::Status RunningMeanStd::SetState(const Eigen::Ref<const Eigen::VectorXd>& mean,
                                      const Eigen::Ref<const Eigen::VectorXd>& var, double count) {
  if (mean.size() != dim() || var.size() != dim()) {
    return absl::InvalidArgumentError(absl::StrCat("normalizer: state has mean ", mean.size(),
                                                   " and var ", var.size(),
                                                   " entries, expected dim ", dim()));
  }
  for (Eigen::Index i = 0; i < mean.size(); ++i) {
    if (!std::isfinite(mean(i))) {
      return absl::InvalidArgumentError(absl::StrCat("normalizer: mean[", i, "] is not finite"));
    }
    if (!std::isfinite(var(i)) || var(i) < 0.0) {
      return absl::InvalidArgumentError(
          absl::StrCat("normalizer: var[", i, "] is not finite and >= 0"));
    }
  }
  if (!std::isfinite(count) || count <= 0.0) {
    return absl::InvalidArgumentError(absl::StrCat("normalizer: count ", count, " is not > 0"));
  }
  mean_ = mean;
  var_ = var;
  count_ = count;
  RefreshScale();
  return absl::OkStatus();
}

}  // namespace cosafe::nn
