#include "libs/report/soft_limb_figures.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <numbers>
#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/report/charts.h"

namespace cosafe::report {
namespace {

constexpr int kCirclePoints = 180;
constexpr double kHeadingHeight = 32.0;  // px above the Fig. 3.8 panels
constexpr int kPanelLegendWidth = 150;      // px: every panel gets the same plot size
constexpr const char* kContourColour = "#222";

std::string OneDecimal(double value) {
  char buffer[64];
  std::snprintf(buffer, sizeof buffer, "%.1f", value);
  return buffer;
}

XyPath Circle(double radius) {
  XyPath p;
  p.name = absl::StrCat("||theta|| = ", absl::StrCat(radius), " deg");
  p.colour = kLimbCircleColour;
  p.width = 2.0;
  for (int k = 0; k <= kCirclePoints; ++k) {
    const double a = 2.0 * std::numbers::pi * k / kCirclePoints;
    p.points.push_back({radius * std::cos(a), radius * std::sin(a)});
  }
  return p;
}

absl::Status CheckSize(int value, int lo, int hi, absl::string_view field) {
  if (value < lo || value > hi) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " must be in [", lo, ", ", hi, "], got ", value));
  }
  return absl::OkStatus();
}

absl::Status CheckPositive(double value, absl::string_view field) {
  if (!(std::isfinite(value) && value > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " must be finite and > 0, got ", value));
  }
  return absl::OkStatus();
}

}  // namespace

std::vector<size_t> ThresholdRunStarts(const std::vector<double>& value, double threshold) {
  std::vector<size_t> starts;
  for (size_t k = 0; k + 1 < value.size(); ++k) {
    if (k == 0 || (value[k] > threshold) != (value[k - 1] > threshold)) starts.push_back(k);
  }
  return starts;
}

absl::Status ValidateLimbValueFigure(const LimbValueFigure& figure) {
  COSAFE_RETURN_IF_ERROR(ValidateGrid(figure.value, "LimbValueFigure.value"));
  for (size_t k = 0; k < figure.contour_levels.size(); ++k) {
    if (!std::isfinite(figure.contour_levels[k])) {
      return absl::InvalidArgumentError(absl::StrCat("LimbValueFigure.contour_levels[", k,
                                                     "] must be finite, got ",
                                                     figure.contour_levels[k]));
    }
  }
  COSAFE_RETURN_IF_ERROR(CheckPositive(figure.safe_radius_deg, "LimbValueFigure.safe_radius_deg"));
  COSAFE_RETURN_IF_ERROR(CheckSize(figure.width, 200, 4000, "LimbValueFigure.width"));
  return CheckSize(figure.height, 150, 4000, "LimbValueFigure.height");
}

absl::StatusOr<std::string> RenderLimbValueFigure(const LimbValueFigure& figure) {
  COSAFE_RETURN_IF_ERROR(ValidateLimbValueFigure(figure));
  HeatMap map;
  map.frame.title = figure.title;
  map.frame.x_axis.label = "theta_x [deg]";
  map.frame.y_axis.label = "theta_y [deg]";
  map.frame.width = figure.width;
  map.frame.height = figure.height;
  map.grid = figure.value;
  map.colour_label = "V_safe (theta' = 0)";
  for (double level : figure.contour_levels) {
    ContourSpec c;
    c.level = level;
    c.label = absl::StrCat("V = ", absl::StrCat(level));
    c.colour = kContourColour;
    c.dashed = true;
    map.contours.push_back(std::move(c));
  }
  map.overlays.paths.push_back(Circle(figure.safe_radius_deg));
  if (!figure.unfiltered.empty()) {
    XyPath p;
    p.name = "unfiltered (nominal diamond)";
    p.colour = kLimbUnfilteredColour;
    p.width = 2.0;
    p.points = figure.unfiltered;
    map.overlays.paths.push_back(std::move(p));
  }
  if (!figure.filtered.empty()) {
    XyPath p;
    p.name = "filtered (eq. 3.5)";
    p.colour = kLimbFilteredColour;
    p.width = 2.0;
    p.points = figure.filtered;
    map.overlays.paths.push_back(std::move(p));
  }
  return RenderHeatMap(map);
}

absl::Status ValidateLimbEps2Figure(const LimbEps2Figure& figure) {
  if (figure.panels.empty()) {
    return absl::InvalidArgumentError("LimbEps2Figure.panels must not be empty");
  }
  for (size_t k = 0; k < figure.panels.size(); ++k) {
    const LimbEps2Panel& p = figure.panels[k];
    const std::string field = absl::StrCat("LimbEps2Figure.panels[", k, "]");
    if (!std::isfinite(p.eps2)) {
      return absl::InvalidArgumentError(absl::StrCat(field, ".eps2 must be finite, got ", p.eps2));
    }
    if (!std::isfinite(p.mean_time_s)) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, ".mean_time_s must be finite, got ", p.mean_time_s));
    }
    if (p.trials < 1) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, ".trials must be >= 1, got ", p.trials));
    }
    if (p.theta_deg.size() < 2 || p.value.size() != p.theta_deg.size()) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, ".theta_deg needs >= 2 points and value the same size, got ",
                       p.theta_deg.size(), " and ", p.value.size()));
    }
    for (size_t i = 0; i < p.value.size(); ++i) {
      if (!std::isfinite(p.value[i])) {
        return absl::InvalidArgumentError(
            absl::StrCat(field, ".value[", i, "] must be finite, got ", p.value[i]));
      }
    }
  }
  COSAFE_RETURN_IF_ERROR(CheckPositive(figure.safe_radius_deg, "LimbEps2Figure.safe_radius_deg"));
  COSAFE_RETURN_IF_ERROR(CheckPositive(figure.axis_limit_deg, "LimbEps2Figure.axis_limit_deg"));
  COSAFE_RETURN_IF_ERROR(CheckSize(figure.columns, 1, 100, "LimbEps2Figure.columns"));
  COSAFE_RETURN_IF_ERROR(CheckSize(figure.panel_width, 200, 4000, "LimbEps2Figure.panel_width"));
  return CheckSize(figure.panel_height, 150, 4000, "LimbEps2Figure.panel_height");
}

absl::StatusOr<std::string> RenderLimbEps2Figure(const LimbEps2Figure& figure) {
  COSAFE_RETURN_IF_ERROR(ValidateLimbEps2Figure(figure));
  const int n = static_cast<int>(figure.panels.size());
  const int columns = std::min(figure.columns, n);
  const int rows = (n + columns - 1) / columns;
  const double width = static_cast<double>(columns) * figure.panel_width;
  const double height = kHeadingHeight + static_cast<double>(rows) * figure.panel_height;

  std::string panels;
  for (int k = 0; k < n; ++k) {
    const LimbEps2Panel& p = figure.panels[static_cast<size_t>(k)];
    XyPlot plot;
    plot.frame.title = absl::StrCat("eps2 = ", absl::StrCat(p.eps2), ": t = ",
                                    OneDecimal(p.mean_time_s), " s (", p.trials,
                                    p.trials == 1 ? " trial)" : " trials)");
    plot.frame.x_axis = {"theta_x [deg]", -figure.axis_limit_deg, figure.axis_limit_deg};
    plot.frame.y_axis = {"theta_y [deg]", -figure.axis_limit_deg, figure.axis_limit_deg};
    plot.frame.width = figure.panel_width;
    plot.frame.height = figure.panel_height;
    plot.frame.legend_width = kPanelLegendWidth;
    plot.overlays.paths.push_back(Circle(figure.safe_radius_deg));
    const std::vector<size_t> starts = ThresholdRunStarts(p.value, p.eps2);
    bool named_above = false;
    bool named_below = false;
    for (size_t r = 0; r < starts.size(); ++r) {
      const size_t begin = starts[r];
      const size_t end = r + 1 < starts.size() ? starts[r + 1] : p.value.size() - 1;
      const bool above = p.value[begin] > p.eps2;
      XyPath path;
      path.colour = above ? kLimbAboveColour : kLimbBelowColour;
      path.width = 2.0;
      if (above && !named_above) path.name = "V > eps2";
      if (!above && !named_below) path.name = "V <= eps2";
      (above ? named_above : named_below) = true;
      path.points.assign(p.theta_deg.begin() + static_cast<std::ptrdiff_t>(begin),
                         p.theta_deg.begin() + static_cast<std::ptrdiff_t>(end) + 1);
      plot.overlays.paths.push_back(std::move(path));
    }
    COSAFE_ASSIGN_OR_RETURN(std::string svg, RenderXyPlot(plot));
    // Place the panel: a nested <svg> viewport at its grid cell.
    const double x = static_cast<double>(k % columns) * figure.panel_width;
    const double y = kHeadingHeight + static_cast<double>(k / columns) * figure.panel_height;
    absl::StrAppend(&panels, "<svg x=\"", FormatPx(x), "\" y=\"", FormatPx(y), "\" ",
                    svg.substr(5));
  }

  return PanelFigure(width, height, figure.title, panels);
}

}  // namespace cosafe::report
