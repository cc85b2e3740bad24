#include "libs/safety/double_integrator_safe_set.h"

#include <algorithm>
#include <cmath>

#include "libs/core/status.h"
#include "libs/core/validate.h"

namespace cosafe::safety {
namespace {

double Margin(double x, double v, double x_extreme, const DoubleIntegratorSafeSetOptions& o) {
  return std::min(
      {o.v_max - std::abs(v), o.x_max - std::max(x, x_extreme), std::min(x, x_extreme) + o.x_max});
}

}  // namespace

absl::Status ValidateDoubleIntegratorSafeSetOptions(const DoubleIntegratorSafeSetOptions& options) {
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("x_max", options.x_max));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("v_max", options.v_max));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("a_max", options.a_max));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("dt", options.dt));
  return absl::OkStatus();
}

double AnalyticSafeSetMargin(double x, double v, const DoubleIntegratorSafeSetOptions& options) {
  return Margin(x, v, x + v * std::abs(v) / (2.0 * options.a_max), options);
}

bool InAnalyticSafeSet(double x, double v, const DoubleIntegratorSafeSetOptions& options) {
  return AnalyticSafeSetMargin(x, v, options) >= 0.0;
}

double DiscreteBrakingExtreme(double x, double v, const DoubleIntegratorSafeSetOptions& options) {
  const double speed = std::abs(v);
  const double sign = v >= 0.0 ? 1.0 : -1.0;
  const double a = options.a_max;
  const double dt = options.dt;
  const double k = std::floor(speed / (a * dt));
  const auto travel = [&](double steps) {
    const double t = steps * dt;
    return speed * t - 0.5 * a * t * t;
  };
  return x + sign * std::max(travel(k), travel(k + 1.0));
}

double DiscreteSafeSetMargin(double x, double v, const DoubleIntegratorSafeSetOptions& options) {
  return Margin(x, v, DiscreteBrakingExtreme(x, v, options), options);
}

bool InDiscreteSafeSet(double x, double v, const DoubleIntegratorSafeSetOptions& options) {
  return DiscreteSafeSetMargin(x, v, options) >= 0.0;
}

}  // namespace cosafe::safety
