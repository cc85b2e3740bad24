// The eq. 2.4 figures (thesis Figs. 2.3-2.4): series, colours, panel
// layout, the epsilon lines, validation.
#include "libs/report/co_safe_approx_figure.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/libs/report/report_test_util.h"

namespace cosafe::report {
namespace {

using ::testing::HasSubstr;
using testing::CheckMarkup;
using testing::CountOf;

void ExpectCleanSvg(const std::string& svg) {
  EXPECT_EQ(svg.rfind("<svg ", 0), 0u);
  EXPECT_EQ(CheckMarkup(svg), "");
  EXPECT_EQ(svg.find("nan"), std::string::npos);
  EXPECT_EQ(svg.find("inf"), std::string::npos);
}

size_t StrokedPaths(const std::string& svg, const std::string& colour) {
  return CountOf(svg, "stroke=\"" + colour + "\"");
}

Eq24Panel Panel(const std::string& label, int n) {
  Eq24Panel p;
  p.label = label;
  for (int k = 1; k <= n; ++k) {
    p.step.push_back(k);
    p.truth.push_back(std::max(0.0, 1.0 - 0.05 * k));
    p.approx.push_back(std::max(0.0, 1.0 - 0.05 * (k - 1)) - 0.02);
  }
  return p;
}

TEST(CoSafeApproxFigureTest, SeriesFigureStacksOnePanelPerNeighbour) {
  Eq24SeriesFigure f;
  f.panels = {Panel("(a) Agent 1 w.r.t. the ego", 40), Panel("(b) Agent 2 w.r.t. the ego", 40)};
  f.panels[1].approx[5] = std::numeric_limits<double>::quiet_NaN();  // a gap
  auto svg = RenderEq24SeriesFigure(f);
  ASSERT_TRUE(svg.ok()) << svg.status();
  ExpectCleanSvg(*svg);
  EXPECT_THAT(*svg, HasSubstr("Fig. 2.3"));
  EXPECT_THAT(*svg, HasSubstr("<svg width=\"820\" height=\"632\""));  // 32 + 2 x 300
  EXPECT_THAT(*svg, HasSubstr("<svg x=\"0\" y=\"32\" width=\"820\""));
  EXPECT_THAT(*svg, HasSubstr("<svg x=\"0\" y=\"332\" width=\"820\""));
  EXPECT_THAT(*svg, HasSubstr("(a) Agent 1 w.r.t. the ego"));
  EXPECT_THAT(*svg, HasSubstr("(b) Agent 2 w.r.t. the ego"));
  EXPECT_THAT(*svg, HasSubstr("ground truth"));
  EXPECT_THAT(*svg, HasSubstr("eq. 2.4 approximation"));
  EXPECT_THAT(*svg, HasSubstr("epsilon = 0.1"));
  // Per panel: a curve plus a legend swatch per series.
  EXPECT_GE(StrokedPaths(*svg, kEq24TruthColour), 2u);
  EXPECT_GE(StrokedPaths(*svg, kEq24ApproxColour), 2u);
  EXPECT_GE(StrokedPaths(*svg, kEq24ThresholdColour), 2u);
  // Without epsilon no threshold line.
  f.epsilon = std::numeric_limits<double>::quiet_NaN();
  auto bare = RenderEq24SeriesFigure(f);
  ASSERT_TRUE(bare.ok());
  EXPECT_EQ(StrokedPaths(*bare, kEq24ThresholdColour), 0u);
  EXPECT_EQ(bare->find("epsilon ="), std::string::npos);
}

TEST(CoSafeApproxFigureTest, SeriesFigureValidates) {
  Eq24SeriesFigure f;
  EXPECT_THAT(RenderEq24SeriesFigure(f).status().message(), HasSubstr("Eq24SeriesFigure.panels"));
  f.panels = {Panel("a", 1)};
  EXPECT_THAT(RenderEq24SeriesFigure(f).status().message(),
              HasSubstr("Eq24SeriesFigure.panels[0].step"));
  f.panels = {Panel("a", 5)};
  f.panels[0].truth.pop_back();
  EXPECT_THAT(RenderEq24SeriesFigure(f).status().message(),
              HasSubstr("Eq24SeriesFigure.panels[0].truth"));
  f.panels = {Panel("a", 5)};
  f.panels[0].step[2] = std::numeric_limits<double>::infinity();
  EXPECT_THAT(RenderEq24SeriesFigure(f).status().message(),
              HasSubstr("Eq24SeriesFigure.panels[0].step[2]"));
  f.panels = {Panel("a", 5)};
  f.panel_height = 10;
  EXPECT_THAT(RenderEq24SeriesFigure(f).status().message(),
              HasSubstr("Eq24SeriesFigure.panel_height"));
}

EpsilonSweepFigure Sweep() {
  EpsilonSweepFigure f;
  for (int i = 0; i <= 8; ++i) {
    const double e = -0.1 + 0.05 * i;
    f.epsilon.push_back(e);
    f.false_negative_rate.push_back(std::max(0.0, 0.4 - 4.0 * e));
    f.false_positive_rate.push_back(std::max(0.0, 0.2 * e + 0.02));
    f.mismatch_rate.push_back(0.5 * (f.false_negative_rate.back() + f.false_positive_rate.back()));
  }
  return f;
}

TEST(CoSafeApproxFigureTest, SweepFigureHasThreeRatesAndTheChosenEpsilon) {
  auto svg = RenderEpsilonSweepFigure(Sweep());
  ASSERT_TRUE(svg.ok()) << svg.status();
  ExpectCleanSvg(*svg);
  EXPECT_THAT(*svg, HasSubstr("Fig. 2.4"));
  EXPECT_THAT(*svg, HasSubstr("false negatives (of active steps)"));
  EXPECT_THAT(*svg, HasSubstr("false positives (of inactive steps)"));
  EXPECT_THAT(*svg, HasSubstr("mismatches (of all steps)"));
  EXPECT_THAT(*svg, HasSubstr("chosen epsilon = 0.1"));
  EXPECT_GE(StrokedPaths(*svg, kEq24ThresholdColour), 1u);
  EXPECT_THAT(*svg, HasSubstr("stroke-dasharray"));
}

TEST(CoSafeApproxFigureTest, SweepFigureValidates) {
  EpsilonSweepFigure f = Sweep();
  f.epsilon[3] = f.epsilon[2];
  EXPECT_THAT(RenderEpsilonSweepFigure(f).status().message(),
              HasSubstr("EpsilonSweepFigure.epsilon"));
  f = Sweep();
  f.mismatch_rate[1] = 1.5;
  EXPECT_THAT(RenderEpsilonSweepFigure(f).status().message(),
              HasSubstr("EpsilonSweepFigure.mismatch_rate[1]"));
  f = Sweep();
  f.false_negative_rate.pop_back();
  EXPECT_THAT(RenderEpsilonSweepFigure(f).status().message(),
              HasSubstr("EpsilonSweepFigure.false_negative_rate"));
  f = Sweep();
  f.width = 100;
  EXPECT_THAT(RenderEpsilonSweepFigure(f).status().message(),
              HasSubstr("EpsilonSweepFigure.width"));
}

}  // namespace
}  // namespace cosafe::report
