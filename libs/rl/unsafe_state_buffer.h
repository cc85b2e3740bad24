// The store of eq. 3.6's supervised unsafe-state loss, shared by the SAC and
// DQN safety agents: states of X_unsafe (raw observations, one per column)
// that the caller feeds because the early-terminated episodes never show
// them to the TD targets. Circular with a fixed capacity (float storage,
// allocated once), sampled uniformly with replacement from its own seeded
// stream so the TD minibatches are not disturbed. Sampling allocates only
// when the batch shape changes.
#pragma once

#include <cstdint>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/strings/string_view.h"
#include "libs/core/random.h"

namespace cosafe::rl {

class UnsafeStateBuffer {
 public:
  UnsafeStateBuffer() = default;
  // `capacity` == 0 leaves the buffer disabled (the loss is off).
  UnsafeStateBuffer(int obs_dim, int64_t capacity, uint64_t seed);

  // Appends the columns of `states` (overwriting the oldest when full).
  // `algo` prefixes the messages. FailedPrecondition when disabled;
  // InvalidArgument (nothing stored) for a wrong row count or a non-finite
  // value.
  absl::Status Add(absl::string_view algo, const Eigen::Ref<const Eigen::MatrixXd>& states);
  // Draws `n` stored states (uniform, with replacement) into *out
  // (obs_dim x n). Requires size() > 0.
  void Sample(int n, Eigen::MatrixXd* out);

  bool enabled() const { return states_.cols() > 0; }
  int64_t size() const { return size_; }

 private:
  int obs_dim_ = 0;
  Eigen::MatrixXf states_;  // obs_dim x capacity
  int64_t size_ = 0;
  int64_t pos_ = 0;
  core::RandomStream rng_;
};

}  // namespace cosafe::rl
