#include "libs/metrics/time_of_completion.h"

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"

namespace cosafe::metrics {

absl::StatusOr<std::optional<int64_t>> FirstGoalIndex(
    const Eigen::Ref<const Eigen::Matrix2Xd>& trajectory, const Eigen::Vector2d& goal,
    double radius) {
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("radius", radius));
  if (!goal.allFinite()) return absl::InvalidArgumentError("goal must be finite");
  if (!trajectory.allFinite()) {
    return absl::InvalidArgumentError("trajectory holds a non-finite value");
  }
  const double radius2 = radius * radius;
  for (Eigen::Index k = 0; k < trajectory.cols(); ++k) {
    if ((trajectory.col(k) - goal).squaredNorm() < radius2) return std::optional<int64_t>(k);
  }
  return std::optional<int64_t>();
}

absl::StatusOr<std::optional<double>> TimeOfCompletion(
    const Eigen::Ref<const Eigen::Matrix2Xd>& trajectory, const Eigen::Vector2d& goal,
    double radius, double dt) {
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("dt", dt));
  COSAFE_ASSIGN_OR_RETURN(const std::optional<int64_t> index,
                          FirstGoalIndex(trajectory, goal, radius));
  if (!index.has_value()) return std::optional<double>();
  return std::optional<double>(static_cast<double>(*index) * dt);
}

absl::StatusOr<double> TotalTimeOfCompletion(std::span<const std::optional<double>> times,
                                             double unreached_time) {
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("unreached_time", unreached_time));
  double total = 0.0;
  for (size_t i = 0; i < times.size(); ++i) {
    if (!times[i].has_value()) {
      total += unreached_time;
      continue;
    }
    COSAFE_RETURN_IF_ERROR(core::RequireNonNegative(absl::StrCat("times[", i, "]"), *times[i]));
    total += *times[i];
  }
  return total;
}

}  // namespace cosafe::metrics
