#include "libs/report/co_safe_approx_figure.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/report/charts.h"
#include "libs/report/svg.h"

namespace cosafe::report {
namespace {

constexpr double kHeadingHeight = 32.0;  // px above the Fig. 2.3 panels
constexpr int kPanelLegendWidth = 170;   // px: every panel gets the same plot size
constexpr const char* kMismatchColour = "#222";
constexpr const char* kFalsePositiveColour = "#ff7f0e";  // orange
constexpr const char* kFalseNegativeColour = "#9467bd";  // purple

absl::Status CheckSize(int value, int lo, int hi, absl::string_view field) {
  if (value < lo || value > hi) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " must be in [", lo, ", ", hi, "], got ", value));
  }
  return absl::OkStatus();
}

absl::Status CheckSameSize(size_t n, size_t m, absl::string_view field) {
  if (n != m) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " has ", m, " entries, the x values ", n));
  }
  return absl::OkStatus();
}

LineSeries Series(std::string name, std::vector<double> x, std::vector<double> y,
                  const char* colour, bool dashed = false) {
  LineSeries s;
  s.name = std::move(name);
  s.x = std::move(x);
  s.y = std::move(y);
  s.colour = colour;
  s.dashed = dashed;
  return s;
}

}  // namespace

absl::Status ValidateEq24SeriesFigure(const Eq24SeriesFigure& figure) {
  if (figure.panels.empty()) {
    return absl::InvalidArgumentError("Eq24SeriesFigure.panels must not be empty");
  }
  for (size_t k = 0; k < figure.panels.size(); ++k) {
    const Eq24Panel& p = figure.panels[k];
    const std::string field = absl::StrCat("Eq24SeriesFigure.panels[", k, "]");
    if (p.step.size() < 2) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, ".step needs >= 2 points, got ", p.step.size()));
    }
    for (size_t i = 0; i < p.step.size(); ++i) {
      if (!std::isfinite(p.step[i])) {
        return absl::InvalidArgumentError(
            absl::StrCat(field, ".step[", i, "] must be finite, got ", p.step[i]));
      }
    }
    COSAFE_RETURN_IF_ERROR(CheckSameSize(p.step.size(), p.truth.size(), field + ".truth"));
    COSAFE_RETURN_IF_ERROR(CheckSameSize(p.step.size(), p.approx.size(), field + ".approx"));
  }
  COSAFE_RETURN_IF_ERROR(
      CheckSize(figure.panel_width, 200, 4000, "Eq24SeriesFigure.panel_width"));
  return CheckSize(figure.panel_height, 150, 4000, "Eq24SeriesFigure.panel_height");
}

absl::StatusOr<std::string> RenderEq24SeriesFigure(const Eq24SeriesFigure& figure) {
  COSAFE_RETURN_IF_ERROR(ValidateEq24SeriesFigure(figure));
  const double width = figure.panel_width;
  const double height =
      kHeadingHeight + static_cast<double>(figure.panels.size()) * figure.panel_height;
  std::string panels;
  for (size_t k = 0; k < figure.panels.size(); ++k) {
    const Eq24Panel& p = figure.panels[k];
    LineChart chart;
    chart.frame.title = p.label;
    chart.frame.x_axis.label = "step k";
    chart.frame.y_axis.label = "CBF constraint value";
    chart.frame.width = figure.panel_width;
    chart.frame.height = figure.panel_height;
    chart.frame.legend_width = std::min(kPanelLegendWidth, figure.panel_width / 2);
    chart.series.push_back(Series("ground truth", p.step, p.truth, kEq24TruthColour));
    chart.series.push_back(Series("eq. 2.4 approximation", p.step, p.approx, kEq24ApproxColour));
    if (std::isfinite(figure.epsilon)) {
      const auto [lo, hi] = std::minmax_element(p.step.begin(), p.step.end());
      chart.series.push_back(Series(absl::StrCat("epsilon = ", figure.epsilon), {*lo, *hi},
                                    {figure.epsilon, figure.epsilon}, kEq24ThresholdColour,
                                    /*dashed=*/true));
      chart.series.back().width = 1.2;
    }
    COSAFE_ASSIGN_OR_RETURN(std::string svg, RenderLineChart(chart));
    const double y = kHeadingHeight + static_cast<double>(k) * figure.panel_height;
    absl::StrAppend(&panels, "<svg x=\"0\" y=\"", FormatPx(y), "\" ", svg.substr(5));
  }
  return PanelFigure(width, height, figure.title, panels);
}

absl::Status ValidateEpsilonSweepFigure(const EpsilonSweepFigure& figure) {
  const size_t n = figure.epsilon.size();
  if (n < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("EpsilonSweepFigure.epsilon needs >= 2 points, got ", n));
  }
  for (size_t i = 0; i < n; ++i) {
    const bool increasing = i == 0 || figure.epsilon[i] > figure.epsilon[i - 1];
    if (!std::isfinite(figure.epsilon[i]) || !increasing) {
      return absl::InvalidArgumentError(absl::StrCat(
          "EpsilonSweepFigure.epsilon must be finite and increasing, entry ", i, " is ",
          figure.epsilon[i]));
    }
  }
  const std::pair<const std::vector<double>*, const char*> rates[] = {
      {&figure.false_positive_rate, "EpsilonSweepFigure.false_positive_rate"},
      {&figure.false_negative_rate, "EpsilonSweepFigure.false_negative_rate"},
      {&figure.mismatch_rate, "EpsilonSweepFigure.mismatch_rate"}};
  for (const auto& [values, field] : rates) {
    COSAFE_RETURN_IF_ERROR(CheckSameSize(n, values->size(), field));
    for (size_t i = 0; i < n; ++i) {
      const double v = (*values)[i];
      if (!(v >= 0.0 && v <= 1.0)) {
        return absl::InvalidArgumentError(
            absl::StrCat(field, "[", i, "] must be in [0, 1], got ", v));
      }
    }
  }
  COSAFE_RETURN_IF_ERROR(CheckSize(figure.width, 200, 4000, "EpsilonSweepFigure.width"));
  return CheckSize(figure.height, 150, 4000, "EpsilonSweepFigure.height");
}

absl::StatusOr<std::string> RenderEpsilonSweepFigure(const EpsilonSweepFigure& figure) {
  COSAFE_RETURN_IF_ERROR(ValidateEpsilonSweepFigure(figure));
  LineChart chart;
  chart.frame.title = figure.title;
  chart.frame.x_axis.label = "epsilon";
  chart.frame.y_axis.label = "rate";
  chart.frame.y_axis.min = 0.0;
  chart.frame.y_axis.max = 1.0;
  chart.frame.width = figure.width;
  chart.frame.height = figure.height;
  chart.series.push_back(Series("false negatives (of active steps)", figure.epsilon,
                                figure.false_negative_rate, kFalseNegativeColour));
  chart.series.push_back(Series("false positives (of inactive steps)", figure.epsilon,
                                figure.false_positive_rate, kFalsePositiveColour));
  chart.series.push_back(
      Series("mismatches (of all steps)", figure.epsilon, figure.mismatch_rate, kMismatchColour));
  if (std::isfinite(figure.chosen_epsilon)) {
    chart.series.push_back(Series(absl::StrCat("chosen epsilon = ", figure.chosen_epsilon),
                                  {figure.chosen_epsilon, figure.chosen_epsilon}, {0.0, 1.0},
                                  kEq24ThresholdColour, /*dashed=*/true));
    chart.series.back().width = 1.2;
  }
  return RenderLineChart(chart);
}

}  // namespace cosafe::report
