#include "libs/sim/space.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"

namespace cosafe::sim {

Space Space::Box(Eigen::VectorXd low, Eigen::VectorXd high) {
  Space space;
  space.kind = Kind::kBox;
  space.low = std::move(low);
  space.high = std::move(high);
  return space;
}

Space Space::Discrete(int64_t n) {
  Space space;
  space.kind = Kind::kDiscrete;
  space.n = n;
  return space;
}

std::string Space::DebugString() const {
  if (kind == Kind::kDiscrete) return absl::StrCat("Discrete(", n, ")");
  return absl::StrCat("Box(", low.size(), ")");
}

absl::Status ValidateAction(const Space& space, const Eigen::VectorXd& action) {
  if (action.size() != space.dim()) {
    return absl::InvalidArgumentError(absl::StrCat("action has ", action.size(),
                                                   " elements, the action space ",
                                                   space.DebugString(), " needs ", space.dim()));
  }
  for (Eigen::Index i = 0; i < action.size(); ++i) {
    if (!std::isfinite(action[i])) {
      return absl::InvalidArgumentError(
          absl::StrCat("action[", i, "] must be finite, got ", action[i]));
    }
  }
  if (space.is_discrete()) {
    const double index = action[0];
    if (index != std::floor(index) || index < 0 || index >= static_cast<double>(space.n)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "discrete action must be an integer in [0, ", space.n, "), got ", index));
    }
  }
  return absl::OkStatus();
}

double ClipToBox(const Space& space, Eigen::VectorXd& action) {
  double moved = 0.0;
  for (Eigen::Index i = 0; i < action.size(); ++i) {
    const double clipped = std::clamp(action[i], space.low[i], space.high[i]);
    moved = std::max(moved, std::abs(clipped - action[i]));
    action[i] = clipped;
  }
  return moved;
}

}  // namespace cosafe::sim
