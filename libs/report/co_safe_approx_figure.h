// The eq. 2.4 figures of thesis chapter 2 as SVG (SvgBuilder::Finish form):
//
// Fig. 2.3: neighbour j's CBF constraint value w.r.t. the ego over one
//   rollout, the ground truth c_k = h_j(f(x_k, a_k)) - (1 - alpha_j) h_j(x_k)
//   in blue and eq. 2.4's approximation h_j(x_k) - (1 - alpha_j) h_j(x_{k-1})
//   in red, one panel per neighbour stacked vertically (the thesis: "(a)
//   Constraint w.r.t. Agent 0; (b) w.r.t. Agent 2"), with the r_co-safe
//   threshold epsilon as a dashed grey line.
// Fig. 2.4: the choice of epsilon: the rates of false positives (penalty
//   without an active constraint), false negatives (an active constraint
//   missed) and all mismatches of the decision "approximation < epsilon"
//   against the truth, over epsilon, with the chosen epsilon (0.1) marked.
//
// Plain inputs (vectors), so this file needs nothing but libs/report;
// experiment::MeasureEq24Error's Eq24Series and Eq24ErrorStats fill them.
#pragma once

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace cosafe::report {

inline constexpr const char* kEq24TruthColour = "#1f77b4";      // blue
inline constexpr const char* kEq24ApproxColour = "#d62728";     // red
inline constexpr const char* kEq24ThresholdColour = "#7f7f7f";  // grey, dashed

struct Eq24Panel {
  std::string label;          // panel title, e.g. "(a) Agent 1 w.r.t. the ego"
  std::vector<double> step;   // x: the step k, finite, >= 2 points
  std::vector<double> truth;  // c_k, same size; non-finite = gap
  std::vector<double> approx; // eq. 2.4, same size; non-finite = gap
};

struct Eq24SeriesFigure {
  std::string title = "CBF constraint: ground truth vs eq. 2.4 approximation (Fig. 2.3)";
  std::vector<Eq24Panel> panels;  // >= 1
  // The r_co-safe threshold drawn across each panel; non-finite = none.
  double epsilon = 0.1;
  int panel_width = 820;   // px, [200, 4000]; default 820
  int panel_height = 300;  // px, [150, 4000]; default 300
};

absl::Status ValidateEq24SeriesFigure(const Eq24SeriesFigure& figure);
absl::StatusOr<std::string> RenderEq24SeriesFigure(const Eq24SeriesFigure& figure);

struct EpsilonSweepFigure {
  std::string title = "Threshold epsilon for the co-safety reward (Fig. 2.4)";
  std::vector<double> epsilon;              // x, finite, >= 2 points, increasing
  std::vector<double> false_positive_rate;  // same size, in [0, 1]
  std::vector<double> false_negative_rate;  // same size, in [0, 1]
  std::vector<double> mismatch_rate;        // same size, in [0, 1]
  // Marked by a vertical dashed line; non-finite = none. Default 0.1.
  double chosen_epsilon = 0.1;
  int width = 820;   // px, [200, 4000]; default 820
  int height = 420;  // px, [150, 4000]; default 420
};

absl::Status ValidateEpsilonSweepFigure(const EpsilonSweepFigure& figure);
absl::StatusOr<std::string> RenderEpsilonSweepFigure(const EpsilonSweepFigure& figure);

}  // namespace cosafe::report
