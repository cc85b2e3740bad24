// Time of completion (ToC), the second metric of thesis §2.5.1: when an
// agent first reaches its goal. notes/thesis-decisions.md fixes the goal
// condition as ‖p − g‖ < 0.5 m; the first entry counts (the agent need not
// stay), as the thesis measures the task completion time.
//
// Convention: column k of a trajectory is the position at time k × dt
// (column 0 is the start, t = 0), so a start inside the goal disc gives 0.
// An agent that never reaches its goal has no ToC (std::nullopt); for a
// total over agents the caller chooses what an unreached goal costs
// (TotalTimeOfCompletion takes it explicitly, typically the horizon T × dt).
#pragma once

#include <cstdint>
#include <optional>
#include <span>

#include "Eigen/Core"
#include "absl/status/statusor.h"

namespace cosafe::metrics {

// The first column index k with ‖trajectory.col(k) − goal‖ < radius, or
// nullopt. InvalidArgument when radius is not > 0 or a value is non-finite.
absl::StatusOr<std::optional<int64_t>> FirstGoalIndex(
    const Eigen::Ref<const Eigen::Matrix2Xd>& trajectory, const Eigen::Vector2d& goal,
    double radius);

// FirstGoalIndex × dt (seconds), or nullopt when the goal is never reached.
// InvalidArgument also when dt is not > 0.
absl::StatusOr<std::optional<double>> TimeOfCompletion(
    const Eigen::Ref<const Eigen::Matrix2Xd>& trajectory, const Eigen::Vector2d& goal,
    double radius, double dt);

// Sum over agents of their ToC, counting an unreached goal as
// `unreached_time` (s, >= 0; e.g. the episode horizon T × dt).
absl::StatusOr<double> TotalTimeOfCompletion(std::span<const std::optional<double>> times,
                                             double unreached_time);

}  // namespace cosafe::metrics
