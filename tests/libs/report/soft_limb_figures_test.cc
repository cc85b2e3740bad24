// The soft-limb figures (thesis Figs. 3.7-3.8): elements, colours, panel
// layout, segment colouring by V vs eps2, validation.
#include "libs/report/soft_limb_figures.h"

#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/libs/report/report_test_util.h"

namespace cosafe::report {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;
using testing::CheckMarkup;
using testing::CountOf;

// The d attributes of the <path> elements stroked with `colour`.
std::vector<std::string> PathsWithStroke(const std::string& svg, const std::string& colour) {
  std::vector<std::string> out;
  const std::string stroke = "stroke=\"" + colour + "\"";
  for (size_t pos = svg.find("<path d=\""); pos != std::string::npos;
       pos = svg.find("<path d=\"", pos + 1)) {
    const size_t end = svg.find("/>", pos);
    const std::string element = svg.substr(pos, end - pos);
    if (element.find(stroke) == std::string::npos) continue;
    const size_t d = pos + 9;
    out.push_back(svg.substr(d, svg.find('"', d) - d));
  }
  return out;
}

void ExpectCleanSvg(const std::string& svg) {
  EXPECT_EQ(svg.rfind("<svg ", 0), 0u);
  EXPECT_EQ(CheckMarkup(svg), "");
  EXPECT_EQ(svg.find("nan"), std::string::npos);
  EXPECT_EQ(svg.find("inf"), std::string::npos);
}

Grid2D ConeGrid() {
  // V = 30 - ||theta|| at the centres of 16 x 16 cells over +-40 deg.
  Grid2D g;
  for (int i = 0; i < 16; ++i) g.xs.push_back(-40.0 + (i + 0.5) * 5.0);
  g.ys = g.xs;
  for (double y : g.ys) {
    for (double x : g.xs) g.values.push_back(30.0 - std::hypot(x, y));
  }
  return g;
}

TEST(SoftLimbFiguresTest, ValueFigureHasContoursCircleAndBothTrajectories) {
  LimbValueFigure f;
  f.value = ConeGrid();
  f.unfiltered = {{0, 0}, {20, 20}, {40, 5}, {10, -30}, {-38, 0}, {0, 0}};
  f.filtered = {{0, 0}, {10, 10}, {15, 2}, {std::nan(""), 0}, {-12, 0}, {0, 1}};
  auto svg = RenderLimbValueFigure(f);
  ASSERT_TRUE(svg.ok()) << svg.status();
  ExpectCleanSvg(*svg);
  EXPECT_THAT(*svg, HasSubstr("Fig. 3.7"));
  EXPECT_EQ(PathsWithStroke(*svg, kLimbUnfilteredColour).size(), 1u);
  // The non-finite point splits the filtered path into two pieces of one <path>.
  const std::vector<std::string> filtered = PathsWithStroke(*svg, kLimbFilteredColour);
  ASSERT_EQ(filtered.size(), 1u);
  EXPECT_EQ(CountOf(filtered[0], "M"), 2u);
  const std::vector<std::string> circle = PathsWithStroke(*svg, kLimbCircleColour);
  ASSERT_EQ(circle.size(), 1u);
  EXPECT_EQ(CountOf(circle[0], "L"), 180u);
  // V = 0 is the 30° circle (crossed, one closed dashed line); V = 90 is
  // above the data and says so in the legend.
  std::vector<std::string> contours = PathsWithStroke(*svg, "#222");
  EXPECT_EQ(contours.size(), 1u);
  EXPECT_THAT(*svg, HasSubstr("V = 0</text>"));
  EXPECT_THAT(*svg, HasSubstr("V = 90 (none)"));
  EXPECT_THAT(*svg, HasSubstr("stroke=\"#222\" stroke-width=\"2\" stroke-dasharray=\"7 4\""));
  EXPECT_THAT(*svg, HasSubstr("unfiltered (nominal diamond)"));
  EXPECT_THAT(*svg, HasSubstr("filtered (eq. 3.5)"));
}

TEST(SoftLimbFiguresTest, ValueFigureValidates) {
  LimbValueFigure f;
  EXPECT_THAT(RenderLimbValueFigure(f).status().message(), HasSubstr("LimbValueFigure.value"));
  f.value = ConeGrid();
  f.contour_levels = {0.0, std::numeric_limits<double>::infinity()};
  EXPECT_THAT(RenderLimbValueFigure(f).status().message(),
              HasSubstr("LimbValueFigure.contour_levels[1]"));
  f.contour_levels = {0.0};
  f.safe_radius_deg = 0;
  EXPECT_THAT(RenderLimbValueFigure(f).status().message(),
              HasSubstr("LimbValueFigure.safe_radius_deg"));
}

TEST(SoftLimbFiguresTest, ThresholdRunsSplitWhereTheClassChanges) {
  EXPECT_THAT(ThresholdRunStarts({10, 10, -1, -1, 10, 10}, 5.0), ElementsAre(0u, 2u, 4u));
  // The last point only ends a segment; V == eps2 is "below" (eq. 3.5 intervenes).
  EXPECT_THAT(ThresholdRunStarts({5, 5, 6, -100}, 5.0), ElementsAre(0u, 2u));
  EXPECT_THAT(ThresholdRunStarts({1, 2}, 0.0), ElementsAre(0u));
  EXPECT_TRUE(ThresholdRunStarts({1}, 0.0).empty());
}

LimbEps2Panel Panel(double eps2, double t, std::vector<double> value) {
  LimbEps2Panel p;
  p.eps2 = eps2;
  p.mean_time_s = t;
  p.trials = 5;
  for (size_t k = 0; k < value.size(); ++k) {
    p.theta_deg.push_back({3.0 * static_cast<double>(k), -2.0 * static_cast<double>(k)});
  }
  p.value = std::move(value);
  return p;
}

TEST(SoftLimbFiguresTest, Eps2FigureColoursSegmentsAndTitlesPanels) {
  LimbEps2Figure f;
  f.panels = {Panel(5, 12.34, {10, 10, -1, -1, 10, 10}),   // above, below, above
              Panel(90, 33, {10, 20, 30}),                  // below only
              Panel(-50, 2.5, {0, 0, 0, 0})};               // above only
  f.columns = 2;
  auto svg = RenderLimbEps2Figure(f);
  ASSERT_TRUE(svg.ok()) << svg.status();
  ExpectCleanSvg(*svg);
  EXPECT_EQ(CountOf(*svg, "width=\"460\" height=\"300\" viewBox"), 3u);  // three panels
  EXPECT_THAT(*svg, HasSubstr("<svg width=\"920\" height=\"632\""));  // 2 x 460, 32 + 2 x 300
  EXPECT_THAT(*svg, HasSubstr("<svg x=\"460\" y=\"32\" width=\"460\""));
  EXPECT_THAT(*svg, HasSubstr("<svg x=\"0\" y=\"332\" width=\"460\""));
  EXPECT_THAT(*svg, HasSubstr("eps2 = 5: t = 12.3 s (5 trials)"));
  EXPECT_THAT(*svg, HasSubstr("eps2 = 90: t = 33.0 s (5 trials)"));
  EXPECT_THAT(*svg, HasSubstr("eps2 = -50: t = 2.5 s (5 trials)"));
  const std::vector<std::string> magenta = PathsWithStroke(*svg, kLimbAboveColour);
  const std::vector<std::string> cyan = PathsWithStroke(*svg, kLimbBelowColour);
  ASSERT_EQ(magenta.size(), 3u);  // two in panel 1, one in panel 3
  ASSERT_EQ(cyan.size(), 2u);     // one in panel 1, one in panel 2
  // Runs share their end points: 0-2, 2-4, 4-5 in panel 1.
  EXPECT_EQ(CountOf(magenta[0], "L"), 2u);
  EXPECT_EQ(CountOf(cyan[0], "L"), 2u);
  EXPECT_EQ(CountOf(magenta[1], "L"), 1u);
  EXPECT_EQ(CountOf(cyan[1], "L"), 2u);
  EXPECT_EQ(CountOf(magenta[2], "L"), 3u);
  EXPECT_EQ(PathsWithStroke(*svg, kLimbCircleColour).size(), 3u);
  EXPECT_THAT(*svg, HasSubstr("V &gt; eps2"));
  EXPECT_THAT(*svg, HasSubstr("V &lt;= eps2"));
}

TEST(SoftLimbFiguresTest, Eps2FigureValidates) {
  LimbEps2Figure f;
  EXPECT_THAT(RenderLimbEps2Figure(f).status().message(), HasSubstr("LimbEps2Figure.panels"));
  f.panels = {Panel(0, 1, {1, 2})};
  f.panels[0].value[1] = std::nan("");
  EXPECT_THAT(RenderLimbEps2Figure(f).status().message(),
              HasSubstr("LimbEps2Figure.panels[0].value[1]"));
  f.panels = {Panel(0, 1, {1, 2})};
  f.panels[0].value.pop_back();
  EXPECT_THAT(RenderLimbEps2Figure(f).status().message(),
              HasSubstr("LimbEps2Figure.panels[0].theta_deg"));
  f.panels = {Panel(0, 1, {1, 2})};
  f.panels[0].trials = 0;
  EXPECT_THAT(RenderLimbEps2Figure(f).status().message(),
              HasSubstr("LimbEps2Figure.panels[0].trials"));
  f.panels[0].trials = 1;
  f.columns = 0;
  EXPECT_THAT(RenderLimbEps2Figure(f).status().message(), HasSubstr("LimbEps2Figure.columns"));
}

}  // namespace
}  // namespace cosafe::report
