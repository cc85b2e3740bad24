// The soft-limb figures of thesis §3.7 as SVG (SvgBuilder::Finish form):
//
// Fig. 3.7: V_safe over (theta_x, theta_y) with theta' = 0 as a heat map,
//   dark dashed contours at the eps2 levels (thesis: 0 and 90), the safe
//   circle ||theta|| = 30° in green, the unfiltered diamond trajectory in
//   orange and the filtered one in blue.
// Fig. 3.8: one panel per eps2 with one trajectory (the thesis: a recorded
//   hardware trial), each segment magenta where V(x) > eps2 at its start
//   point (the task action may pass) and cyan where V(x) <= eps2 (eq. 3.5
//   hands over to pi_safe), titled with the mean time until unsafe t over
//   the trials; the panels sit in a grid of `columns` inside one SVG (nested
//   <svg> viewports).
//
// The inputs are plain report types (points, values, grids) so this file
// needs nothing but libs/report; experiment::LimbRollout frames (observed
// theta_x, theta_y, value) and experiment::LimbValueGrid fill them.
#pragma once

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/report/grid.h"
#include "libs/report/svg.h"

namespace cosafe::report {

inline constexpr const char* kLimbUnfilteredColour = "#ff7f0e";  // orange
inline constexpr const char* kLimbFilteredColour = "#1f77b4";    // blue
inline constexpr const char* kLimbCircleColour = "#2ca02c";      // green
inline constexpr const char* kLimbAboveColour = "#e000e0";       // magenta: V > eps2
inline constexpr const char* kLimbBelowColour = "#00bcd4";       // cyan: V <= eps2

struct LimbValueFigure {
  std::string title = "Soft limb: V_safe at zero velocity (Fig. 3.7)";
  Grid2D value;                     // V over (theta_x, theta_y) in deg; a valid grid
  std::vector<double> contour_levels = {0.0, 90.0};  // finite; default {0, 90} (thesis)
  double safe_radius_deg = 30.0;    // deg, > 0; default 30; the green circle
  std::vector<Point2> unfiltered;   // (theta_x, theta_y), deg; empty = not drawn
  std::vector<Point2> filtered;     // (theta_x, theta_y), deg; empty = not drawn
  int width = 820;                  // px, [200, 4000]; default 820
  int height = 480;                 // px, [150, 4000]; default 480 (a near-square plot)
};

absl::Status ValidateLimbValueFigure(const LimbValueFigure& figure);
absl::StatusOr<std::string> RenderLimbValueFigure(const LimbValueFigure& figure);

struct LimbEps2Panel {
  double eps2 = 0.0;                // the filter's threshold; finite
  double mean_time_s = 0.0;         // mean time until unsafe over the trials, s; finite
  int trials = 0;                   // trials behind the mean, >= 1
  std::vector<Point2> theta_deg;    // the trajectory (theta_x, theta_y), deg; >= 2 points
  std::vector<double> value;        // V(x) per point, same size, finite
};

struct LimbEps2Figure {
  std::string title = "Soft limb: trajectories per eps2 (Fig. 3.8)";
  std::vector<LimbEps2Panel> panels;  // >= 1
  double safe_radius_deg = 30.0;    // deg, > 0; default 30
  double axis_limit_deg = 40.0;     // deg, > 0; default 40; both axes span +-this
  int columns = 3;                  // panels per row, >= 1; default 3
  int panel_width = 460;            // px, [200, 4000]; default 460
  int panel_height = 300;           // px, [150, 4000]; default 300 (a near-square plot)
};

absl::Status ValidateLimbEps2Figure(const LimbEps2Figure& figure);
absl::StatusOr<std::string> RenderLimbEps2Figure(const LimbEps2Figure& figure);

// The start indices of the runs of equal class (value > threshold or not)
// along value[0 .. n-2] (segment k goes from point k to k + 1 and takes the
// class of point k); a trajectory of fewer than 2 points has no runs.
std::vector<size_t> ThresholdRunStarts(const std::vector<double>& value, double threshold);

}  // namespace cosafe::report
