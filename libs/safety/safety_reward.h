// The safety reward r_safe of thesis eq. 3.3, the margin l(x) of eq. 3.4 and
// the value bounds of §3.4.2 that r_safe guarantees.
//
//   r_safe(x, u, x') = l(x)                    x, x' safe
//                    = -1 / (gamma^t (1-gamma)) x safe, x' unsafe
//                    = -1                       x unsafe (x' either)
//
// The step-dependent penalty exactly cancels discounting: entering the
// unsafe set at any step t contributes -1/(1-gamma) to the return, so the
// values of S_safe and X_irrec stay separated at every t (unlike a fixed
// penalty). t must stay <= T (episodes end at T), which bounds the penalty.
// The thesis leaves "x unsafe, x' safe" undefined (episodes end on entering
// X_unsafe); it is given -1 here, the unsafe per-step reward.
#pragma once

#include <span>

#include "absl/status/status.h"

namespace cosafe::safety {

struct SafetyRewardOptions {
  double gamma = 0.99;  // discount factor, in (0, 1)
  int horizon = 200;    // episode length T, > 0
};

// InvalidArgument naming the field.
absl::Status ValidateSafetyRewardOptions(const SafetyRewardOptions& options);

// Eq. 3.4: l(x) = d(x) / d_max with d(x) = min_i distances[i], the positive
// signed distance to the nearest constraint, and d_max = max over safe
// states of d (> 0). Clamped to [0, 1]; 0 means on or past the boundary,
// which eq. 3.4 counts as unsafe. An empty span gives 1 (no constraint).
double SafetyLx(std::span<const double> distances, double d_max);

// Eq. 3.3 at step t >= 0 with discount gamma in (0, 1).
double SafetyReward(bool x_unsafe, bool x_next_unsafe, double l_x, int t, double gamma);

// §3.4.2 property 1: V*(x) <= (1 - gamma^(T+1)) / (1 - gamma) on S_safe.
double SafeValueUpperBound(const SafetyRewardOptions& options);
// §3.4.2 property 2: V*(x) >= -(1 + gamma) / (1 - gamma) on X_irrec.
double IrrecoverableValueLowerBound(const SafetyRewardOptions& options);
// §3.4.2 property 3: V*(x) = -(1 - gamma^(T+1)) / (1 - gamma) on X_unsafe;
// the target of the supervised loss eq. 3.6.
double UnsafeValue(const SafetyRewardOptions& options);

}  // namespace cosafe::safety
