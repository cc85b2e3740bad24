#include "libs/report/co_safe_figures.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <limits>
#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/report/axes.h"
#include "libs/report/svg.h"

namespace cosafe::report {
namespace {

constexpr double kLeft = 62.0;
constexpr double kTop = 40.0;
constexpr double kBottom = 50.0;
constexpr double kRight = 12.0;
constexpr double kLegendGap = 16.0;
constexpr double kFieldLegendWidth = 236.0;
constexpr double kBarLegendWidth = 110.0;
constexpr double kLegendRow = 18.0;
constexpr double kLegendFont = 11.0;
constexpr double kStartRadius = 5.0;  // px
constexpr double kCrossHalf = 6.0;    // px
constexpr double kDotRadius = 3.0;    // px
constexpr const char* kAxisColour = "#444";
constexpr const char* kGridColour = "#e6e6e6";
constexpr std::array<const char*, 9> kNeighbourColours = {"#ff7f0e", "#d62728", "#9467bd",
                                                          "#8c564b", "#e377c2", "#7f7f7f",
                                                          "#bcbd22", "#17becf", "#393b79"};

std::string Decimals(double value, int digits) {
  char buffer[64];
  std::snprintf(buffer, sizeof buffer, "%.*f", digits, value);
  return buffer;
}

// Bar labels: 0 decimals from 100, 1 from 10, else 2.
std::string BarValue(double v) {
  const double a = std::abs(v);
  return Decimals(v, a >= 100 ? 0 : a >= 10 ? 1 : 2);
}

absl::Status CheckRange(int value, int lo, int hi, absl::string_view field) {
  if (value < lo || value > hi) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " must be in [", lo, ", ", hi, "], got ", value));
  }
  return absl::OkStatus();
}

absl::Status CheckPositive(double value, absl::string_view field) {
  if (!(std::isfinite(value) && value > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat(field, " must be finite and > 0, got ", value));
  }
  return absl::OkStatus();
}

absl::Status CheckPoints(const std::vector<Eigen::Vector2d>& points, absl::string_view field) {
  for (size_t k = 0; k < points.size(); ++k) {
    if (!points[k].allFinite()) {
      return absl::InvalidArgumentError(absl::StrCat(field, "[", k, "] must be finite, got (",
                                                     points[k].x(), ", ", points[k].y(), ")"));
    }
  }
  return absl::OkStatus();
}

absl::Status CheckValues(const std::vector<double>& values, size_t size, bool allow_empty,
                         bool non_negative, absl::string_view field) {
  if (!(allow_empty && values.empty()) && values.size() != size) {
    return absl::InvalidArgumentError(absl::StrCat(field, " has ", values.size(),
                                                   " entries, expected ", size,
                                                   allow_empty ? " (or none)" : ""));
  }
  for (size_t k = 0; k < values.size(); ++k) {
    if (!std::isfinite(values[k]) || (non_negative && values[k] < 0)) {
      return absl::InvalidArgumentError(absl::StrCat(
          field, "[", k, "] must be finite", non_negative ? " and >= 0" : "", ", got ", values[k]));
    }
  }
  return absl::OkStatus();
}

enum class LegendKind { kLine, kDashed, kHollowCircle, kCross, kSafetyCircle, kPatch };

struct LegendEntry {
  LegendKind kind;
  std::string colour;
  std::string text;
};

void DrawLegend(SvgBuilder& svg, double x, double y, double width,
                const std::vector<LegendEntry>& entries) {
  Style box;
  box.fill = "#ffffff";
  box.fill_opacity = 0.9;
  box.stroke = "#bbb";
  svg.Rect(x, y, width, kLegendRow * static_cast<double>(entries.size()) + 8.0, box);
  TextStyle text;
  text.size = kLegendFont;
  text.dy_em = 0.35;
  for (size_t k = 0; k < entries.size(); ++k) {
    const LegendEntry& e = entries[k];
    const double cy = y + 4.0 + kLegendRow * (static_cast<double>(k) + 0.5);
    const double sx = x + 8.0;
    Style s;
    s.stroke = e.colour;
    s.stroke_width = 2.0;
    switch (e.kind) {
      case LegendKind::kLine:
      case LegendKind::kDashed:
        if (e.kind == LegendKind::kDashed) s.dash = "6 4";
        svg.Line(sx, cy, sx + 20.0, cy, s);
        break;
      case LegendKind::kHollowCircle:
        s.fill = "#ffffff";
        svg.Circle(sx + 10.0, cy, kStartRadius, s);
        break;
      case LegendKind::kCross:
        svg.Line(sx + 10.0 - kCrossHalf, cy - kCrossHalf, sx + 10.0 + kCrossHalf, cy + kCrossHalf,
                 s);
        svg.Line(sx + 10.0 - kCrossHalf, cy + kCrossHalf, sx + 10.0 + kCrossHalf, cy - kCrossHalf,
                 s);
        break;
      case LegendKind::kSafetyCircle:
        s.stroke_width = 1.2;
        s.fill = e.colour;
        s.fill_opacity = 0.08;
        svg.Circle(sx + 10.0, cy, 7.0, s);
        break;
      case LegendKind::kPatch: {
        Style p;
        p.fill = e.colour;
        svg.Rect(sx + 3.0, cy - 6.0, 14.0, 12.0, p);
        break;
      }
    }
    svg.Text(sx + 26.0, cy, e.text, text);
  }
}

// The square field plot shared by the trajectory figure and the animation.
struct FieldFrame {
  double size_px = 0;  // side of the plot
  double width = 0, height = 0;
  double lo = 0, hi = 1;  // the domain of both axes, m
  LinearScale x{0, 1, 0, 1}, y{0, 1, 0, 1};
  Point2 Px(const Eigen::Vector2d& p) const { return {x(p.x()), y(p.y())}; }
  double Length(double metres) const { return metres * size_px / (hi - lo); }
};

FieldFrame MakeFrame(const CoSafeTrajectoryFigure& f) {
  FieldFrame fr;
  fr.size_px = f.plot_size;
  fr.width = kLeft + fr.size_px + kLegendGap + kFieldLegendWidth + kRight;
  fr.height = kTop + fr.size_px + kBottom;
  fr.lo = 0.0;
  fr.hi = f.field_size;
  auto cover = [&fr](const std::vector<Eigen::Vector2d>& points) {
    for (const Eigen::Vector2d& p : points) {
      fr.lo = std::min({fr.lo, p.x(), p.y()});
      fr.hi = std::max({fr.hi, p.x(), p.y()});
    }
  };
  for (const auto& path : f.joint) cover(path);
  for (const auto& path : f.solo) cover(path);
  cover(f.goals);
  fr.x = LinearScale(fr.lo, fr.hi, kLeft, kLeft + fr.size_px);
  fr.y = LinearScale(fr.lo, fr.hi, kTop + fr.size_px, kTop);
  return fr;
}

// Title, grid, ticks, axis labels and the plot border.
void DrawFieldAxes(SvgBuilder& svg, const FieldFrame& fr, const CoSafeTrajectoryFigure& f) {
  svg.Title(f.title);
  Style background;
  background.fill = "#ffffff";
  svg.Rect(0, 0, fr.width, fr.height, background);
  TextStyle heading;
  heading.size = 14.0;
  heading.bold = true;
  heading.anchor = TextAnchor::kMiddle;
  svg.Text(kLeft + fr.size_px / 2.0, 24.0, f.title, heading);
  const std::vector<double> ticks = TicksWithin(fr.lo, fr.hi, 6);
  const double step = ticks.size() > 1 ? ticks[1] - ticks[0] : fr.hi - fr.lo;
  Style grid;
  grid.stroke = kGridColour;
  TextStyle label;
  label.size = 11.0;
  label.colour = kAxisColour;
  for (double t : ticks) {
    svg.Line(fr.x(t), kTop, fr.x(t), kTop + fr.size_px, grid);
    svg.Line(kLeft, fr.y(t), kLeft + fr.size_px, fr.y(t), grid);
    label.anchor = TextAnchor::kMiddle;
    label.dy_em = 0.0;
    svg.Text(fr.x(t), kTop + fr.size_px + 16.0, FormatTick(t, step), label);
    label.anchor = TextAnchor::kEnd;
    label.dy_em = 0.35;
    svg.Text(kLeft - 6.0, fr.y(t), FormatTick(t, step), label);
  }
  Style border;
  border.stroke = kAxisColour;
  svg.Rect(kLeft, kTop, fr.size_px, fr.size_px, border);
  if (fr.lo < 0.0 || fr.hi > f.field_size) {
    Style field;
    field.stroke = "#999";
    field.dash = "2 3";
    const double top = fr.y(f.field_size), left = fr.x(0.0);
    svg.Rect(left, top, fr.x(f.field_size) - left, fr.y(0.0) - top, field);
  }
  TextStyle axis;
  axis.size = 12.0;
  axis.anchor = TextAnchor::kMiddle;
  svg.Text(kLeft + fr.size_px / 2.0, kTop + fr.size_px + 38.0, "x [m]", axis);
  axis.rotate_degrees = -90.0;
  svg.Text(18.0, kTop + fr.size_px / 2.0, "y [m]", axis);
}

std::vector<Point2> ToPx(const FieldFrame& fr, const std::vector<Eigen::Vector2d>& points) {
  std::vector<Point2> out;
  out.reserve(points.size());
  for (const Eigen::Vector2d& p : points) out.push_back(fr.Px(p));
  return out;
}

void DrawPaths(SvgBuilder& svg, const FieldFrame& fr, const CoSafeTrajectoryFigure& f,
               double opacity) {
  Style solo;
  solo.stroke = kCoSafeSoloColour;
  solo.stroke_width = 1.6;
  solo.dash = "6 4";
  solo.stroke_opacity = opacity;
  solo.round_joins = true;
  for (const auto& path : f.solo) svg.Path(ToPx(fr, path), solo);
  for (size_t i = 0; i < f.joint.size(); ++i) {
    Style joint;
    joint.stroke = CoSafeAgentColour(static_cast<int>(i), f.ego);
    joint.stroke_width = 2.0;
    joint.stroke_opacity = opacity;
    joint.round_joins = true;
    svg.Path(ToPx(fr, f.joint[i]), joint);
  }
}

void DrawStartsAndGoals(SvgBuilder& svg, const FieldFrame& fr, const CoSafeTrajectoryFigure& f) {
  for (size_t i = 0; i < f.joint.size(); ++i) {
    Style s;
    s.stroke = CoSafeAgentColour(static_cast<int>(i), f.ego);
    s.stroke_width = 2.0;
    s.fill = "#ffffff";
    const Point2 start = fr.Px(f.joint[i].front());
    svg.Circle(start.x, start.y, kStartRadius, s);
    s.stroke_width = 2.5;
    const Point2 g = fr.Px(f.goals[i]);
    svg.Line(g.x - kCrossHalf, g.y - kCrossHalf, g.x + kCrossHalf, g.y + kCrossHalf, s);
    svg.Line(g.x - kCrossHalf, g.y + kCrossHalf, g.x + kCrossHalf, g.y - kCrossHalf, s);
  }
}

std::vector<LegendEntry> AgentLegend(const CoSafeTrajectoryFigure& f) {
  std::vector<LegendEntry> legend;
  for (size_t i = 0; i < f.joint.size(); ++i) {
    const int a = static_cast<int>(i);
    legend.push_back({LegendKind::kLine, CoSafeAgentColour(a, f.ego),
                      absl::StrCat("agent ", a, a == f.ego ? " (ego)" : "",
                                   ", D_s = ", Decimals(f.d_s[i], 2), " m")});
  }
  bool any_solo = false;
  for (const auto& path : f.solo) any_solo = any_solo || path.size() > 1;
  if (any_solo) legend.push_back({LegendKind::kDashed, kCoSafeSoloColour, "alone (solo path)"});
  legend.push_back({LegendKind::kHollowCircle, kAxisColour, "start"});
  legend.push_back({LegendKind::kCross, kAxisColour, "goal"});
  return legend;
}

size_t LongestPath(const CoSafeTrajectoryFigure& f) {
  size_t n = 0;
  for (const auto& p : f.joint) n = std::max(n, p.size());
  return n;
}

const Eigen::Vector2d& At(const std::vector<Eigen::Vector2d>& path, size_t k) {
  return path[std::min(k, path.size() - 1)];
}

std::string FormatSeconds(double s) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.3f", s);
  std::string out = buffer;
  while (out.back() == '0') out.pop_back();
  if (out.back() == '.') out.pop_back();
  return out + "s";
}

std::string FormatKeyTime(double t) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.6f", t);
  std::string out = buffer;
  while (out.back() == '0') out.pop_back();
  if (out.back() == '.') out.pop_back();
  return out;
}

}  // namespace

std::string CoSafeAgentColour(int agent, int ego) {
  if (agent == ego) return kCoSafeEgoColour;
  const int k = agent < ego ? agent : agent - 1;
  return kNeighbourColours[static_cast<size_t>(std::max(k, 0)) % kNeighbourColours.size()];
}

absl::Status ValidateCoSafeTrajectoryFigure(const CoSafeTrajectoryFigure& f) {
  COSAFE_RETURN_IF_ERROR(CheckPositive(f.field_size, "CoSafeTrajectoryFigure.field_size"));
  COSAFE_RETURN_IF_ERROR(CheckPositive(f.dt, "CoSafeTrajectoryFigure.dt"));
  const size_t n = f.joint.size();
  if (n == 0) return absl::InvalidArgumentError("CoSafeTrajectoryFigure.joint must not be empty");
  for (size_t i = 0; i < n; ++i) {
    const std::string field = absl::StrCat("CoSafeTrajectoryFigure.joint[", i, "]");
    if (f.joint[i].empty()) return absl::InvalidArgumentError(field + " must not be empty");
    COSAFE_RETURN_IF_ERROR(CheckPoints(f.joint[i], field));
  }
  if (!f.solo.empty() && f.solo.size() != n) {
    return absl::InvalidArgumentError(
        absl::StrCat("CoSafeTrajectoryFigure.solo has ", f.solo.size(), " paths, joint has ", n));
  }
  for (size_t i = 0; i < f.solo.size(); ++i) {
    COSAFE_RETURN_IF_ERROR(
        CheckPoints(f.solo[i], absl::StrCat("CoSafeTrajectoryFigure.solo[", i, "]")));
  }
  if (f.goals.size() != n) {
    return absl::InvalidArgumentError(absl::StrCat("CoSafeTrajectoryFigure.goals has ",
                                                   f.goals.size(), " entries, joint has ", n));
  }
  COSAFE_RETURN_IF_ERROR(CheckPoints(f.goals, "CoSafeTrajectoryFigure.goals"));
  if (f.d_s.size() != n) {
    return absl::InvalidArgumentError(
        absl::StrCat("CoSafeTrajectoryFigure.d_s has ", f.d_s.size(), " entries, joint has ", n));
  }
  for (size_t i = 0; i < n; ++i) {
    COSAFE_RETURN_IF_ERROR(
        CheckPositive(f.d_s[i], absl::StrCat("CoSafeTrajectoryFigure.d_s[", i, "]")));
  }
  COSAFE_RETURN_IF_ERROR(
      CheckRange(f.ego, 0, static_cast<int>(n) - 1, "CoSafeTrajectoryFigure.ego"));
  COSAFE_RETURN_IF_ERROR(
      CheckRange(f.circle_instants, 0, 50, "CoSafeTrajectoryFigure.circle_instants"));
  return CheckRange(f.plot_size, 150, 4000, "CoSafeTrajectoryFigure.plot_size");
}

std::vector<int> CoSafeCircleSteps(const CoSafeTrajectoryFigure& f) {
  std::vector<int> steps;
  const int c = f.circle_instants;
  if (c <= 0 || f.joint.empty()) return steps;
  const int last = static_cast<int>(LongestPath(f)) - 1;
  for (int j = 1; j < c; ++j) {
    steps.push_back(static_cast<int>(std::lround(static_cast<double>(j) * last / c)));
  }
  int closest = last;
  if (f.joint.size() > 1) {
    size_t common = f.joint[0].size();
    for (const auto& p : f.joint) common = std::min(common, p.size());
    double best = std::numeric_limits<double>::infinity();
    for (size_t k = 0; k < common; ++k) {
      for (size_t i = 0; i < f.joint.size(); ++i) {
        for (size_t j = i + 1; j < f.joint.size(); ++j) {
          const double d = (f.joint[i][k] - f.joint[j][k]).norm();
          if (d < best) {
            best = d;
            closest = static_cast<int>(k);
          }
        }
      }
    }
  }
  // The evenly spaced instant nearest to the closest approach gives way to it
  // when within half a spacing.
  if (!steps.empty()) {
    auto nearest = std::min_element(steps.begin(), steps.end(), [closest](int a, int b) {
      return std::abs(a - closest) < std::abs(b - closest);
    });
    if (2.0 * c * std::abs(*nearest - closest) <= last) steps.erase(nearest);
  }
  steps.push_back(closest);
  std::sort(steps.begin(), steps.end());
  steps.erase(std::unique(steps.begin(), steps.end()), steps.end());
  return steps;
}

absl::StatusOr<std::string> RenderCoSafeTrajectories(const CoSafeTrajectoryFigure& f) {
  COSAFE_RETURN_IF_ERROR(ValidateCoSafeTrajectoryFigure(f));
  const FieldFrame fr = MakeFrame(f);
  SvgBuilder svg(fr.width, fr.height);
  DrawFieldAxes(svg, fr, f);
  svg.BeginClip(kLeft, kTop, fr.size_px, fr.size_px);
  const std::vector<int> steps = CoSafeCircleSteps(f);
  for (int s : steps) {
    for (size_t i = 0; i < f.joint.size(); ++i) {
      Style c;
      c.stroke = CoSafeAgentColour(static_cast<int>(i), f.ego);
      c.stroke_width = 1.2;
      c.stroke_opacity = 0.85;
      c.fill = c.stroke;
      c.fill_opacity = 0.06;
      const Point2 p = fr.Px(At(f.joint[i], static_cast<size_t>(s)));
      svg.Circle(p.x, p.y, fr.Length(f.d_s[i]), c);
    }
  }
  DrawPaths(svg, fr, f, 1.0);
  TextStyle time;
  time.size = 10.0;
  time.colour = kAxisColour;
  for (int s : steps) {
    for (size_t i = 0; i < f.joint.size(); ++i) {
      Style dot;
      dot.fill = CoSafeAgentColour(static_cast<int>(i), f.ego);
      const Point2 p = fr.Px(At(f.joint[i], static_cast<size_t>(s)));
      svg.Circle(p.x, p.y, kDotRadius, dot);
      if (static_cast<int>(i) == f.ego) {
        svg.Text(p.x + 5.0, p.y - 5.0, absl::StrCat("t = ", Decimals(s * f.dt, 2), " s"), time);
      }
    }
  }
  svg.EndClip();
  DrawStartsAndGoals(svg, fr, f);
  std::vector<LegendEntry> legend = AgentLegend(f);
  if (!steps.empty()) {
    legend.push_back({LegendKind::kSafetyCircle, kAxisColour, "radius D_s at the marked times"});
  }
  DrawLegend(svg, kLeft + fr.size_px + kLegendGap, kTop, kFieldLegendWidth, legend);
  return svg.Finish();
}

absl::StatusOr<std::string> RenderCoSafeAnimation(const CoSafeTrajectoryFigure& f, double dt,
                                                  int frame_every) {
  COSAFE_RETURN_IF_ERROR(ValidateCoSafeTrajectoryFigure(f));
  COSAFE_RETURN_IF_ERROR(CheckPositive(dt, "dt"));
  if (frame_every < 1) {
    return absl::InvalidArgumentError(absl::StrCat("frame_every must be >= 1, got ", frame_every));
  }
  const FieldFrame fr = MakeFrame(f);
  SvgBuilder svg(fr.width, fr.height);
  DrawFieldAxes(svg, fr, f);
  svg.BeginClip(kLeft, kTop, fr.size_px, fr.size_px);
  DrawPaths(svg, fr, f, 0.35);
  svg.EndClip();
  DrawStartsAndGoals(svg, fr, f);
  std::vector<LegendEntry> legend = AgentLegend(f);
  legend.push_back({LegendKind::kSafetyCircle, kAxisColour, "radius D_s (moving)"});
  DrawLegend(svg, kLeft + fr.size_px + kLegendGap, kTop, kFieldLegendWidth, legend);
  const size_t last = LongestPath(f) - 1;
  TextStyle note;
  note.size = 10.0;
  note.colour = kAxisColour;
  note.anchor = TextAnchor::kEnd;
  svg.Text(kLeft + fr.size_px, kTop + fr.size_px + 38.0,
           absl::StrCat(Decimals(static_cast<double>(last) * dt, 2), " s, looping"), note);
  std::string out = svg.Finish();

  // The moving parts, clipped to the plot like the paths.
  std::vector<size_t> frames;
  for (size_t k = 0; k < last; k += static_cast<size_t>(frame_every)) frames.push_back(k);
  frames.push_back(last);
  std::string key_times;
  for (size_t k : frames) {
    absl::StrAppend(&key_times, key_times.empty() ? "" : ";",
                    FormatKeyTime(last == 0 ? 0.0 : static_cast<double>(k) / last));
  }
  const std::string dur = FormatSeconds(std::max(static_cast<double>(last) * dt, 1e-3));
  const std::string timing = absl::StrCat("\" keyTimes=\"", key_times, "\" dur=\"", dur,
                                          "\" calcMode=\"linear\" repeatCount=\"indefinite\"/>");
  std::string moving = absl::StrCat(
      "<svg x=\"", FormatPx(kLeft), "\" y=\"", FormatPx(kTop), "\" width=\"", FormatPx(fr.size_px),
      "\" height=\"", FormatPx(fr.size_px), "\" viewBox=\"", FormatPx(kLeft), " ", FormatPx(kTop),
      " ", FormatPx(fr.size_px), " ", FormatPx(fr.size_px), "\" overflow=\"hidden\">\n");
  for (size_t i = 0; i < f.joint.size(); ++i) {
    const std::string colour = XmlEscape(CoSafeAgentColour(static_cast<int>(i), f.ego));
    std::string xs, ys;
    for (size_t k : frames) {
      const Point2 p = fr.Px(At(f.joint[i], k));
      absl::StrAppend(&xs, xs.empty() ? "" : ";", FormatPx(p.x));
      absl::StrAppend(&ys, ys.empty() ? "" : ";", FormatPx(p.y));
    }
    const Point2 p0 = fr.Px(f.joint[i].front());
    const std::string animation =
        last == 0 ? std::string("/>\n")
                  : absl::StrCat(">\n<animate attributeName=\"cx\" values=\"", xs, timing,
                                 "\n<animate attributeName=\"cy\" values=\"", ys, timing,
                                 "\n</circle>\n");
    absl::StrAppend(&moving, "<circle cx=\"", FormatPx(p0.x), "\" cy=\"", FormatPx(p0.y), "\" r=\"",
                    FormatPx(fr.Length(f.d_s[i])), "\" fill=\"", colour,
                    "\" fill-opacity=\"0.08\" stroke=\"", colour, "\" stroke-width=\"1.2\"",
                    animation);
    absl::StrAppend(&moving, "<circle cx=\"", FormatPx(p0.x), "\" cy=\"", FormatPx(p0.y), "\" r=\"",
                    FormatPx(4.0), "\" fill=\"", colour, "\"", animation);
  }
  if (last > 0) {
    absl::StrAppend(&moving, "<rect x=\"", FormatPx(kLeft), "\" y=\"",
                    FormatPx(kTop + fr.size_px - 4.0),
                    "\" width=\"0\" height=\"4\" fill=\"#888\">\n<animate attributeName=\"width\" "
                    "values=\"0;",
                    FormatPx(fr.size_px), "\" keyTimes=\"0;1\" dur=\"", dur,
                    "\" calcMode=\"linear\" repeatCount=\"indefinite\"/>\n</rect>\n");
  }
  moving += "</svg>\n";
  const std::string closing = "</svg>\n";
  out.insert(out.size() - closing.size(), moving);
  return out;
}

absl::Status ValidateCoSafeBarFigure(const CoSafeBarFigure& f) {
  const size_t n = f.agents.size();
  if (n == 0) return absl::InvalidArgumentError("CoSafeBarFigure.agents must not be empty");
  COSAFE_RETURN_IF_ERROR(CheckValues(f.baseline, n, false, false, "CoSafeBarFigure.baseline"));
  COSAFE_RETURN_IF_ERROR(CheckValues(f.co_safe, n, false, false, "CoSafeBarFigure.co_safe"));
  COSAFE_RETURN_IF_ERROR(
      CheckValues(f.baseline_err, n, true, true, "CoSafeBarFigure.baseline_err"));
  COSAFE_RETURN_IF_ERROR(CheckValues(f.co_safe_err, n, true, true, "CoSafeBarFigure.co_safe_err"));
  COSAFE_RETURN_IF_ERROR(CheckRange(f.width, 200, 4000, "CoSafeBarFigure.width"));
  return CheckRange(f.height, 150, 4000, "CoSafeBarFigure.height");
}

absl::StatusOr<std::string> RenderCoSafeBars(const CoSafeBarFigure& f) {
  COSAFE_RETURN_IF_ERROR(ValidateCoSafeBarFigure(f));
  std::vector<std::string> labels = f.agents;
  std::vector<double> base = f.baseline, cosafe = f.co_safe;
  std::vector<double> base_err = f.baseline_err, cosafe_err = f.co_safe_err;
  if (base_err.empty()) base_err.assign(labels.size(), 0.0);
  if (cosafe_err.empty()) cosafe_err.assign(labels.size(), 0.0);
  if (f.append_total) {
    labels.push_back("total");
    double b = 0, c = 0;
    for (size_t i = 0; i < f.agents.size(); ++i) {
      b += f.baseline[i];
      c += f.co_safe[i];
    }
    base.push_back(b);
    cosafe.push_back(c);
    base_err.push_back(0.0);
    cosafe_err.push_back(0.0);
  }
  double lo = 0.0, hi = 0.0;
  for (size_t g = 0; g < labels.size(); ++g) {
    lo = std::min({lo, base[g] - base_err[g], cosafe[g] - cosafe_err[g]});
    hi = std::max({hi, base[g] + base_err[g], cosafe[g] + cosafe_err[g]});
  }
  // Room above the tallest bar for its value and the group's change.
  const NiceTicks ticks = ComputeNiceTicks(lo, hi + 0.12 * (hi - lo), 6);
  const double width = f.width, height = f.height;
  const double left = 70.0, top = kTop, bottom = height - 56.0;
  const double right = std::max(left + 60.0, width - kRight - kLegendGap - kBarLegendWidth);
  const LinearScale y(ticks.lo, ticks.hi, bottom, top);

  SvgBuilder svg(width, height);
  svg.Title(f.title);
  Style background;
  background.fill = "#ffffff";
  svg.Rect(0, 0, width, height, background);
  TextStyle heading;
  heading.size = 14.0;
  heading.bold = true;
  heading.anchor = TextAnchor::kMiddle;
  svg.Text((left + right) / 2.0, 24.0, f.title, heading);
  Style grid;
  grid.stroke = kGridColour;
  TextStyle tick;
  tick.size = 11.0;
  tick.colour = kAxisColour;
  tick.anchor = TextAnchor::kEnd;
  tick.dy_em = 0.35;
  for (double t : ticks.ticks) {
    svg.Line(left, y(t), right, y(t), grid);
    svg.Text(left - 6.0, y(t), FormatTick(t, ticks.step), tick);
  }
  TextStyle axis;
  axis.size = 12.0;
  axis.anchor = TextAnchor::kMiddle;
  axis.rotate_degrees = -90.0;
  svg.Text(18.0, (top + bottom) / 2.0, f.y_label, axis);

  const double group = (right - left) / static_cast<double>(labels.size());
  const double bar = 0.34 * group;
  TextStyle value;
  value.size = 10.0;
  value.anchor = TextAnchor::kMiddle;
  value.colour = kAxisColour;
  TextStyle change = value;
  change.bold = true;
  change.colour = "#222";
  TextStyle name = value;
  name.size = 11.0;
  name.colour = "#222";
  Style err;
  err.stroke = "#222";
  err.stroke_width = 1.2;
  for (size_t g = 0; g < labels.size(); ++g) {
    const double centre = left + (static_cast<double>(g) + 0.5) * group;
    const std::array<double, 2> values = {base[g], cosafe[g]};
    const std::array<double, 2> errs = {base_err[g], cosafe_err[g]};
    const std::array<const char*, 2> colours = {kCoSafeBaselineColour, kCoSafeCoSafeColour};
    double group_top = y(0.0);
    for (size_t s = 0; s < 2; ++s) {
      const double x0 = centre - bar + static_cast<double>(s) * bar;
      const double y0 = y(0.0), y1 = y(values[s]);
      Style fill;
      fill.fill = colours[s];
      svg.Rect(x0 + 1.0, std::min(y0, y1), bar - 2.0, std::abs(y1 - y0), fill);
      double label_y = std::min(y0, y1);
      if (errs[s] > 0) {
        const double e0 = y(values[s] - errs[s]), e1 = y(values[s] + errs[s]);
        const double cx = x0 + bar / 2.0;
        svg.Line(cx, e0, cx, e1, err);
        svg.Line(cx - 4.0, e0, cx + 4.0, e0, err);
        svg.Line(cx - 4.0, e1, cx + 4.0, e1, err);
        label_y = std::min(label_y, std::min(e0, e1));
      }
      svg.Text(x0 + bar / 2.0, label_y - 4.0, BarValue(values[s]), value);
      group_top = std::min(group_top, label_y - 4.0);
    }
    if (std::isfinite(base[g]) && base[g] != 0.0) {
      const double pct = 100.0 * (cosafe[g] - base[g]) / base[g];
      svg.Text(centre, group_top - 14.0,
               absl::StrCat(pct <= 0 ? "−" : "+", Decimals(std::abs(pct), 1), " %"), change);
    }
    svg.Text(centre, bottom + 18.0, labels[g], name);
  }
  Style axis_line;
  axis_line.stroke = kAxisColour;
  svg.Line(left, y(0.0), right, y(0.0), axis_line);
  svg.Line(left, top, left, bottom, axis_line);
  DrawLegend(svg, right + kLegendGap, top, kBarLegendWidth,
             {{LegendKind::kPatch, kCoSafeBaselineColour, "baseline"},
              {LegendKind::kPatch, kCoSafeCoSafeColour, "co-safe"}});
  return svg.Finish();
}

}  // namespace cosafe::report
