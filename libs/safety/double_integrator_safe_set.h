// The analytic safe set of the 1-D double integrator of thesis §3.6.1.1
// (the solid contour of Fig. 3.4, after [15]): constraints |x| <= x_max,
// |v| <= v_max, control |a| <= a_max. A state is recoverable (in S_safe)
// iff full braking toward v = 0 keeps both constraints, i.e. |v| <= v_max,
// |x| <= x_max and the stopping point x + v|v| / (2 a_max) lies in
// [-x_max, x_max]. Braking only lowers |v|, so the velocity bound is checked
// at the start alone.
//
// Continuous time: the closed form above. Discrete time (as the
// DoubleIntegrator1D env steps it: exact zero-order-hold discretisation
// x' = x + v dt + a dt^2 / 2, v' = v + a dt): full braking is still optimal
// (it makes every later sample of v, hence of x, pointwise smallest), and the
// samples lie on the braking parabola x + v t - a t^2 / 2 at t = k dt, so the
// peak is the parabola's maximum over the sample times k dt, which is at k =
// floor(v / (a dt)) or that plus one. The discrete set is slightly larger
// than the continuous one (the peak between samples is never seen). The
// env's clip to the absolute bounds (+-4 m, +-5 m/s) never acts inside
// either set.
#pragma once

#include "absl/status/status.h"

namespace cosafe::safety {

struct DoubleIntegratorSafeSetOptions {
  double x_max = 2.0;  // position bound of the safe box, m, > 0
  double v_max = 3.0;  // velocity bound of the safe box, m/s, > 0
  double a_max = 2.0;  // control bound |a|, m/s^2, > 0
  double dt = 0.05;    // control period of the discrete-time set, s, > 0
};

// InvalidArgument naming the field.
absl::Status ValidateDoubleIntegratorSafeSetOptions(const DoubleIntegratorSafeSetOptions& options);

// Signed margin of the continuous-time set: min(v_max - |v|, x_max -
// max(x, x_stop), min(x, x_stop) + x_max) with x_stop = x + v|v| / (2 a_max).
// >= 0 inside; mixes m and m/s, so use it as a sign and a tie-breaker only.
double AnalyticSafeSetMargin(double x, double v, const DoubleIntegratorSafeSetOptions& options);

// Continuous-time membership (margin >= 0).
bool InAnalyticSafeSet(double x, double v, const DoubleIntegratorSafeSetOptions& options);

// The highest (v > 0) or lowest (v < 0) sampled position reached under full
// braking with period dt; x itself when v == 0.
double DiscreteBrakingExtreme(double x, double v, const DoubleIntegratorSafeSetOptions& options);

// Same margin as AnalyticSafeSetMargin with the sampled braking extreme in
// place of x_stop.
double DiscreteSafeSetMargin(double x, double v, const DoubleIntegratorSafeSetOptions& options);

// Discrete-time membership (DiscreteSafeSetMargin >= 0).
bool InDiscreteSafeSet(double x, double v, const DoubleIntegratorSafeSetOptions& options);

}  // namespace cosafe::safety
