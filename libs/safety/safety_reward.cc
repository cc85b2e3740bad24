#include "libs/safety/safety_reward.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "libs/core/check.h"
#include "libs/core/status.h"

namespace cosafe::safety {

absl::Status ValidateSafetyRewardOptions(const SafetyRewardOptions& options) {
  if (!(options.gamma > 0.0 && options.gamma < 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat("gamma must be in (0, 1), got ", options.gamma));
  }
  if (options.horizon <= 0) {
    return absl::InvalidArgumentError(absl::StrCat("horizon must be > 0, got ", options.horizon));
  }
  return absl::OkStatus();
}

double SafetyLx(std::span<const double> distances, double d_max) {
  COSAFE_DCHECK(d_max > 0.0, "d_max must be > 0");
  if (distances.empty()) return 1.0;
  const double d = *std::min_element(distances.begin(), distances.end());
  return std::clamp(d / d_max, 0.0, 1.0);
}

double SafetyReward(bool x_unsafe, bool x_next_unsafe, double l_x, int t, double gamma) {
  COSAFE_DCHECK(gamma > 0.0 && gamma < 1.0 && t >= 0, "bad gamma or t");
  if (x_unsafe) return -1.0;
  if (x_next_unsafe) return -1.0 / (std::pow(gamma, t) * (1.0 - gamma));
  return l_x;
}

double SafeValueUpperBound(const SafetyRewardOptions& options) {
  return (1.0 - std::pow(options.gamma, options.horizon + 1)) / (1.0 - options.gamma);
}

double IrrecoverableValueLowerBound(const SafetyRewardOptions& options) {
  return -(1.0 + options.gamma) / (1.0 - options.gamma);
}

double UnsafeValue(const SafetyRewardOptions& options) { return -SafeValueUpperBound(options); }

}  // namespace cosafe::safety
