#include "libs/rl/unsafe_state_buffer.h"

#include <algorithm>

#include "absl/strings/str_cat.h"

namespace cosafe::rl {

UnsafeStateBuffer::UnsafeStateBuffer(int obs_dim, int64_t capacity, uint64_t seed)
    : obs_dim_(obs_dim), states_(obs_dim, std::max<int64_t>(capacity, 0)), rng_(seed) {}

absl::Status UnsafeStateBuffer::Add(absl::string_view algo,
                                    const Eigen::Ref<const Eigen::MatrixXd>& states) {
  if (!enabled()) {
    return absl::FailedPreconditionError(absl::StrCat(
        algo, ": AddUnsafeStates needs unsafe_loss_weight > 0 (eq. 3.6 loss is off)"));
  }
  if (states.rows() != obs_dim_) {
    return absl::InvalidArgumentError(
        absl::StrCat(algo, ": unsafe states have ", states.rows(), " rows, want ", obs_dim_));
  }
  if (!states.allFinite()) {
    return absl::InvalidArgumentError(absl::StrCat(algo, ": unsafe states must be finite"));
  }
  const int64_t capacity = states_.cols();
  for (Eigen::Index j = 0; j < states.cols(); ++j) {
    states_.col(pos_) = states.col(j).cast<float>();
    pos_ = (pos_ + 1) % capacity;
    size_ = std::min(size_ + 1, capacity);
  }
  return absl::OkStatus();
}

void UnsafeStateBuffer::Sample(int n, Eigen::MatrixXd* out) {
  if (out->rows() != obs_dim_ || out->cols() != n) out->resize(obs_dim_, n);
  for (int j = 0; j < n; ++j) {
    const auto k = static_cast<Eigen::Index>(rng_.UniformInt(static_cast<uint64_t>(size_)));
    out->col(j) = states_.col(k).cast<double>();
  }
}

}  // namespace cosafe::rl
