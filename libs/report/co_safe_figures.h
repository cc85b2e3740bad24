// The co-safe multi-agent figures of thesis §2.5.2 as SVG (SvgBuilder::Finish
// form; StandaloneSvg for a file):
//
// Figs. 2.6, 2.7, 2.9 (RenderCoSafeTrajectories): a square plot with equal
//   scales on both axes, spanning [min(0, data), max(L, data)] (the world
//   does not keep agents inside the field [0, L]^2 and a filtered agent can
//   be pushed out of it; the field's border is then dotted). Each agent's
//   joint path (every agent present) in its own colour (the ego blue, the
//   neighbours orange, red, purple, ...), each agent's solo path (alone in
//   the field, the DTW reference) dashed in green (the thesis's "nominal
//   path when operating alone"), a hollow circle at each start and a cross
//   at each goal (as in the thesis), and safety circles of radius D_s_i (the
//   disc agent i keeps every other agent out of) around every agent at
//   `circle_instants` time instants (CoSafeCircleSteps: evenly spaced over
//   the episode, plus the step of closest approach of any pair), with a dot
//   at the agent's position and the time next to the ego's dot. Start and
//   goal markers are not clipped.
// The animation (RenderCoSafeAnimation, the thesis's "corresponding
//   animations"): the same field with the paths faint, and per agent a dot and
//   its safety circle that move along the joint path via SMIL <animate> on
//   cx/cy (one value every `frame_every` steps plus the last, keyTimes =
//   step / last step, linear in between, looping), lasting the episode's
//   real time (last step * dt) and a progress bar along the bottom of the
//   plot. Agents with shorter paths wait at their last point.
// Figs. 2.8, 2.10 (RenderCoSafeBars): grouped bars, baseline vs co-safe, one
//   group per agent plus a "total" group (the sum, `append_total`), values
//   printed on the bars and the change 100 (c - b) / b above each group
//   ("−64.1 %" is the thesis's 64.1 % reduction).
//
// Plain report types only (no libs/sim or libs/experiment dependency):
// experiment::CoSafeTrial's joint/solo paths, scenario goals and D_s fill
// CoSafeTrajectoryFigure; experiment::CoSafeEvalResult's mean_dtw /
// mean_toc_s fill CoSafeBarFigure. Validation: InvalidArgument naming the
// field ("CoSafeTrajectoryFigure.joint[1][7]").
#pragma once

#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace cosafe::report {

inline constexpr const char* kCoSafeEgoColour = "#1f77b4";       // blue (thesis: the ego)
inline constexpr const char* kCoSafeSoloColour = "#2ca02c";      // green (thesis: alone)
inline constexpr const char* kCoSafeBaselineColour = "#ff7f0e";  // bars: baseline
inline constexpr const char* kCoSafeCoSafeColour = "#1f77b4";    // bars: co-safe

// The colour of agent `agent` when `ego` is the ego: blue for the ego, then
// orange, red, purple, brown, pink, grey, olive, cyan (cycling; never the
// solo green).
std::string CoSafeAgentColour(int agent, int ego);

struct CoSafeTrajectoryFigure {
  std::string title;
  double field_size = 20;  // L, m, finite > 0; default 20
  // Per agent (N >= 1): the joint path (>= 1 point each, finite) and the
  // solo path (empty outer vector = none; an empty inner one = none for that
  // agent; finite).
  std::vector<std::vector<Eigen::Vector2d>> joint, solo;
  std::vector<Eigen::Vector2d> goals;  // per agent, finite
  std::vector<double> d_s;             // per agent, m, finite > 0
  int ego = 0;                         // in [0, N); default 0
  double dt = 0.05;                    // s per step, for the time labels, finite > 0; default 0.05
  int circle_instants = 4;  // safety-circle instants incl. closest approach, 0..50; default 4
  int plot_size = 480;      // side of the square plot, px, [150, 4000]; default 480
};

absl::Status ValidateCoSafeTrajectoryFigure(const CoSafeTrajectoryFigure& f);

// The steps at which the trajectory figure draws safety circles: for c =
// circle_instants >= 1 and last = the longest joint path's last index, the
// steps round(j * last / c) for j = 1..c-1 and the closest-approach step of
// any pair (the first minimum on the common prefix of the paths; the last
// step when N = 1), which replaces the evenly spaced step nearest to it when
// that one is within half a spacing (last / 2c); sorted, no duplicates.
// Empty for c = 0.
std::vector<int> CoSafeCircleSteps(const CoSafeTrajectoryFigure& f);

absl::StatusOr<std::string> RenderCoSafeTrajectories(const CoSafeTrajectoryFigure& f);

// dt: s per step, finite > 0; frame_every: steps per animation value, >= 1.
absl::StatusOr<std::string> RenderCoSafeAnimation(const CoSafeTrajectoryFigure& f, double dt,
                                                  int frame_every);

struct CoSafeBarFigure {
  std::string title;
  std::vector<std::string> agents;        // group labels, >= 1 (e.g. "agent 0 (ego)")
  std::vector<double> baseline, co_safe;  // per agent, finite, same size as agents
  std::string y_label;                    // with the unit, e.g. "DTW [m]"
  // Optional error bars (e.g. the std over trials): empty or per agent,
  // finite >= 0; the total group gets none.
  std::vector<double> baseline_err = {}, co_safe_err = {};
  bool append_total = true;  // add a "total" group, the sums; default true
  int width = 640;           // px, [200, 4000]; default 640
  int height = 400;          // px, [150, 4000]; default 400
};

absl::Status ValidateCoSafeBarFigure(const CoSafeBarFigure& f);
absl::StatusOr<std::string> RenderCoSafeBars(const CoSafeBarFigure& f);

}  // namespace cosafe::report
