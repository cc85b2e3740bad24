// Observation and action spaces with Gymnasium semantics: a Box (shape and
// per-element bounds) or a Discrete(n) set {0, ..., n-1}.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"

namespace cosafe::sim {

struct Space {
  enum class Kind { kBox, kDiscrete };

  // A box of shape {low.size()} with element-wise bounds (may be +-inf for
  // observations; action boxes are always finite).
  static Space Box(Eigen::VectorXd low, Eigen::VectorXd high);
  // The discrete set {0, ..., n-1}; represented in actions as a 1-vector
  // holding the index.
  static Space Discrete(int64_t n);

  Kind kind = Kind::kBox;
  Eigen::VectorXd low;   // kBox: lower bounds; kDiscrete: empty
  Eigen::VectorXd high;  // kBox: upper bounds; kDiscrete: empty
  int64_t n = 0;         // kDiscrete: number of actions; kBox: 0

  // Number of scalars in one element (box dimension, or 1 for Discrete).
  int dim() const { return kind == Kind::kBox ? static_cast<int>(low.size()) : 1; }
  bool is_discrete() const { return kind == Kind::kDiscrete; }
  std::string DebugString() const;
};

// Checks that `action` is a well-formed element of `space`: right size and
// finite; for Discrete, an integral index in [0, n). Never clips.
absl::Status ValidateAction(const Space& space, const Eigen::VectorXd& action);

// Clips a box action into its bounds in place; returns the largest absolute
// amount any element moved (0 when already inside).
double ClipToBox(const Space& space, Eigen::VectorXd& action);

}  // namespace cosafe::sim
