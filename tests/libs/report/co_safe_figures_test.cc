// The co-safe figures (thesis Figs. 2.6-2.10): element counts, colours,
// pixel geometry, the SMIL animation's values and timing, bar heights,
// validation.
#include "libs/report/co_safe_figures.h"

#include <cmath>
#include <cstdlib>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/libs/report/report_test_util.h"

namespace cosafe::report {
namespace {

using testing::CheckMarkup;
using testing::CountOf;
using ::testing::HasSubstr;

// The opening tags of the elements named `tag` that contain `attribute`.
std::vector<std::string> Elements(const std::string& svg, const std::string& tag,
                                  const std::string& attribute = "") {
  std::vector<std::string> out;
  const std::string open = "<" + tag + " ";
  for (size_t pos = svg.find(open); pos != std::string::npos; pos = svg.find(open, pos + 1)) {
    const std::string element = svg.substr(pos, svg.find('>', pos) - pos + 1);
    if (element.find(attribute) != std::string::npos) out.push_back(element);
  }
  return out;
}

std::string Attribute(const std::string& element, const std::string& name) {
  const std::string key = " " + name + "=\"";
  const size_t pos = element.find(key);
  if (pos == std::string::npos) return "";
  const size_t start = pos + key.size();
  return element.substr(start, element.find('"', start) - start);
}

std::vector<double> Numbers(const std::string& list) {
  std::vector<double> out;
  size_t pos = 0;
  while (pos < list.size()) {
    const size_t end = std::min(list.find(';', pos), list.size());
    out.push_back(std::strtod(list.substr(pos, end - pos).c_str(), nullptr));
    pos = end + 1;
  }
  return out;
}

void ExpectCleanSvg(const std::string& svg) {
  EXPECT_EQ(svg.rfind("<svg ", 0), 0u);
  EXPECT_EQ(CheckMarkup(svg), "");
  EXPECT_EQ(svg.find("nan"), std::string::npos);
  EXPECT_EQ(svg.find("inf"), std::string::npos);
}

// Two agents on straight lines of 11 points crossing at (10, 10) at step 5;
// the solo paths are the same lines.
CoSafeTrajectoryFigure TwoAgents() {
  CoSafeTrajectoryFigure f;
  f.title = "Two agents & <co-safe>";
  for (int k = 0; k <= 10; ++k) {
    f.joint.resize(2);
    f.joint[0].emplace_back(5.0 + k, 10.0);
    f.joint[1].emplace_back(10.0, 5.0 + k);
  }
  f.solo = f.joint;
  f.goals = {Eigen::Vector2d(15, 10), Eigen::Vector2d(10, 15)};
  f.d_s = {2.0, 3.5};
  return f;
}

// Pixel position of field point (x, y) for the default 480 px plot of a 20 m
// field: 24 px per m, plot left 62 px, top 40 px (independent of the code).
double PxX(double x) { return 62.0 + 24.0 * x; }
double PxY(double y) { return 40.0 + 480.0 - 24.0 * y; }

TEST(CoSafeFiguresTest, TrajectoriesHaveOnePathPerAgentSoloPathsAndSafetyCircles) {
  const CoSafeTrajectoryFigure f = TwoAgents();
  auto svg = RenderCoSafeTrajectories(f);
  ASSERT_TRUE(svg.ok()) << svg.status();
  ExpectCleanSvg(*svg);
  EXPECT_THAT(*svg, HasSubstr("Two agents &amp; &lt;co-safe&gt;"));
  // One joint path per agent in its colour, two dashed green solo paths.
  EXPECT_EQ(Elements(*svg, "path", "stroke=\"#1f77b4\"").size(), 1u);
  EXPECT_EQ(Elements(*svg, "path", "stroke=\"#ff7f0e\"").size(), 1u);
  const auto solo = Elements(*svg, "path", "stroke=\"#2ca02c\"");
  ASSERT_EQ(solo.size(), 2u);
  for (const std::string& p : solo) EXPECT_THAT(p, HasSubstr("stroke-dasharray"));
  EXPECT_EQ(CountOf(*svg, "<path "), 4u);
  // The ego's joint path runs from (5, 10) to (15, 10) in pixels.
  const std::string d = Attribute(Elements(*svg, "path", "stroke=\"#1f77b4\"")[0], "d");
  EXPECT_EQ(d.rfind("M182 280L", 0), 0u) << d;
  EXPECT_THAT(d, HasSubstr("L422 280"));

  // Safety circles at steps {3, 5, 8} (5 = closest approach): radius D_s.
  EXPECT_EQ(CoSafeCircleSteps(f), (std::vector<int>{3, 5, 8}));
  EXPECT_EQ(Elements(*svg, "circle", "r=\"48\"").size(), 3u);  // 2 m * 24 px/m
  EXPECT_EQ(Elements(*svg, "circle", "r=\"84\"").size(), 3u);  // 3.5 m
  const auto at_closest = Elements(*svg, "circle", "cx=\"302\" cy=\"280\" r=\"48\"");
  EXPECT_EQ(at_closest.size(), 1u);  // ego at (10, 10), step 5
  EXPECT_DOUBLE_EQ(PxX(10), 302.0);
  EXPECT_DOUBLE_EQ(PxY(10), 280.0);
  // Dots at the instants, hollow start circles, goal crosses.
  EXPECT_EQ(Elements(*svg, "circle", "r=\"3\"").size(), 6u);
  EXPECT_EQ(Elements(*svg, "circle", "r=\"5\" fill=\"#ffffff\"").size(), 2u + 1u);  // + legend
  EXPECT_THAT(*svg, HasSubstr("t = 0.25 s"));  // step 5 * 0.05 s
  EXPECT_THAT(*svg, HasSubstr("agent 0 (ego), D_s = 2.00 m"));
  EXPECT_THAT(*svg, HasSubstr("agent 1, D_s = 3.50 m"));
  EXPECT_THAT(*svg, HasSubstr("alone (solo path)"));

  CoSafeTrajectoryFigure no_circles = f;
  no_circles.circle_instants = 0;
  no_circles.solo.clear();
  auto plain = RenderCoSafeTrajectories(no_circles);
  ASSERT_TRUE(plain.ok());
  ExpectCleanSvg(*plain);
  EXPECT_EQ(CountOf(*plain, "<path "), 2u);
  EXPECT_EQ(Elements(*plain, "circle", "r=\"48\"").size(), 0u);
  EXPECT_THAT(*plain, ::testing::Not(HasSubstr("alone (solo path)")));
}

TEST(CoSafeFiguresTest, PathsLeavingTheFieldWidenTheSquareDomain) {
  CoSafeTrajectoryFigure f = TwoAgents();
  f.joint[0].back() = Eigen::Vector2d(25.0, 10.0);  // pushed out of the 20 m field
  auto svg = RenderCoSafeTrajectories(f);
  ASSERT_TRUE(svg.ok());
  ExpectCleanSvg(*svg);
  // Both axes span [0, 25]: 19.2 px/m, so D_s = 2 m is 38.4 px; the field's
  // border [0, 20]^2 is dotted.
  EXPECT_EQ(Elements(*svg, "circle", "r=\"38.4\"").size(), 3u);
  EXPECT_EQ(Elements(*svg, "rect", "x=\"62\" y=\"136\" width=\"384\" height=\"384\"").size(), 1u);
  EXPECT_EQ(CountOf(*RenderCoSafeTrajectories(TwoAgents()), "stroke-dasharray=\"2 3\""), 0u);
}

TEST(CoSafeFiguresTest, ClosestApproachStepAndAgentColours) {
  CoSafeTrajectoryFigure f = TwoAgents();
  f.circle_instants = 1;  // only the closest approach
  EXPECT_EQ(CoSafeCircleSteps(f), (std::vector<int>{5}));
  // Agent 1 two steps late: closest at step 6 replaces the even step 5.
  CoSafeTrajectoryFigure late = TwoAgents();
  for (int k = 0; k <= 10; ++k) late.joint[1][static_cast<size_t>(k)].y() = 3.0 + k;
  late.circle_instants = 2;
  EXPECT_EQ(CoSafeCircleSteps(late), (std::vector<int>{6}));
  late.circle_instants = 5;  // even steps 2, 4, 6, 8: 6 is the closest itself
  EXPECT_EQ(CoSafeCircleSteps(late), (std::vector<int>{2, 4, 6, 8}));
  late.circle_instants = 4;  // even steps 3 (2.5 rounds up), 5, 8; 5 gives way to 6
  EXPECT_EQ(CoSafeCircleSteps(late), (std::vector<int>{3, 6, 8}));
  f.joint.resize(1);
  f.goals.resize(1);
  f.d_s.resize(1);
  f.solo.resize(1);
  EXPECT_EQ(CoSafeCircleSteps(f), (std::vector<int>{10}));  // one agent: the last step
  EXPECT_EQ(CoSafeAgentColour(0, 0), "#1f77b4");
  EXPECT_EQ(CoSafeAgentColour(1, 0), "#ff7f0e");
  EXPECT_EQ(CoSafeAgentColour(2, 0), "#d62728");
  EXPECT_EQ(CoSafeAgentColour(0, 1), "#ff7f0e");
  EXPECT_EQ(CoSafeAgentColour(1, 1), "#1f77b4");
  for (int a = 0; a < 30; ++a) EXPECT_NE(CoSafeAgentColour(a, 0), kCoSafeSoloColour);
}

TEST(CoSafeFiguresTest, AnimationMovesDotsAndSafetyCirclesAlongTheJointPaths) {
  CoSafeTrajectoryFigure f = TwoAgents();
  f.joint[1].resize(7);  // agent 1 stops at step 6 and waits there
  auto svg = RenderCoSafeAnimation(f, 0.05, 3);
  ASSERT_TRUE(svg.ok()) << svg.status();
  ExpectCleanSvg(*svg);
  // Frames at steps 0, 3, 6, 9 and the last, 10.
  const auto animations = Elements(*svg, "animate", "attributeName=\"c");
  ASSERT_EQ(animations.size(), 2u * 2u * 2u);  // (dot, circle) x (cx, cy) x agents
  for (const std::string& a : animations) {
    EXPECT_EQ(Attribute(a, "keyTimes"), "0;0.3;0.6;0.9;1");
    EXPECT_EQ(Attribute(a, "dur"), "0.5s");
    EXPECT_EQ(Attribute(a, "repeatCount"), "indefinite");
  }
  const auto ego_cx = Elements(*svg, "animate", "attributeName=\"cx\"")[0];
  const std::vector<double> xs = Numbers(Attribute(ego_cx, "values"));
  ASSERT_EQ(xs.size(), 5u);
  for (size_t k = 0; k < 4; ++k) EXPECT_DOUBLE_EQ(xs[k], PxX(5.0 + 3.0 * k));
  EXPECT_DOUBLE_EQ(xs[4], PxX(15.0));
  // Agent 1's cy: steps 0, 3, 6, then it waits at step 6's point.
  std::vector<std::string> cys = Elements(*svg, "animate", "attributeName=\"cy\"");
  ASSERT_EQ(cys.size(), 4u);
  const std::vector<double> ys = Numbers(Attribute(cys[2], "values"));
  EXPECT_EQ(ys, (std::vector<double>{PxY(5), PxY(8), PxY(11), PxY(11), PxY(11)}));
  // The moving safety circles have radius D_s; the progress bar runs once per loop.
  EXPECT_EQ(Elements(*svg, "circle", "r=\"48\"").size(), 1u);
  EXPECT_EQ(Elements(*svg, "circle", "r=\"84\"").size(), 1u);
  const auto bar = Elements(*svg, "animate", "attributeName=\"width\"");
  ASSERT_EQ(bar.size(), 1u);
  EXPECT_EQ(Attribute(bar[0], "values"), "0;480");
  EXPECT_EQ(CountOf(*svg, "<path "), 4u);  // faint joint and solo paths

  // A single-point episode draws still circles.
  CoSafeTrajectoryFigure still = TwoAgents();
  still.joint = {{Eigen::Vector2d(1, 1)}, {Eigen::Vector2d(19, 19)}};
  still.solo.clear();
  auto s = RenderCoSafeAnimation(still, 0.05, 1);
  ASSERT_TRUE(s.ok());
  ExpectCleanSvg(*s);
  EXPECT_EQ(CountOf(*s, "<animate "), 0u);
  EXPECT_EQ(Elements(*s, "circle", "r=\"48\"").size(), 1u);
}

TEST(CoSafeFiguresTest, BarsHaveTwoBarsPerGroupPlusTotalWithHeightsToScale) {
  CoSafeBarFigure f;
  f.title = "DTW (Fig. 2.8a)";
  f.agents = {"agent 0 (ego)", "agent 1"};
  f.baseline = {60.0, 40.0};
  f.co_safe = {20.0, 15.0};
  f.y_label = "DTW [m]";
  auto svg = RenderCoSafeBars(f);
  ASSERT_TRUE(svg.ok()) << svg.status();
  ExpectCleanSvg(*svg);
  const auto base = Elements(*svg, "rect", "fill=\"#ff7f0e\"");
  const auto co = Elements(*svg, "rect", "fill=\"#1f77b4\"");
  ASSERT_EQ(base.size(), 3u + 1u);  // 2 agents + total + legend patch
  ASSERT_EQ(co.size(), 3u + 1u);
  // Heights are proportional to the values: total 100 vs agent 0's 60.
  auto height = [](const std::string& e) {
    return std::strtod(Attribute(e, "height").c_str(), nullptr);
  };
  EXPECT_NEAR(height(base[2]) / height(base[0]), 100.0 / 60.0, 0.01);
  EXPECT_NEAR(height(co[2]) / height(base[2]), 35.0 / 100.0, 0.01);
  EXPECT_NEAR(height(co[1]) / height(base[1]), 15.0 / 40.0, 0.01);
  EXPECT_THAT(*svg, HasSubstr(">total</text>"));
  EXPECT_THAT(*svg, HasSubstr(">−65.0 %</text>"));  // total: (35 - 100) / 100
  EXPECT_THAT(*svg, HasSubstr(">−66.7 %</text>"));
  EXPECT_THAT(*svg, HasSubstr(">35.0</text>"));
  EXPECT_THAT(*svg, HasSubstr(">DTW [m]</text>"));

  f.append_total = false;
  f.baseline_err = {5.0, 0.0};
  f.co_safe_err = {2.0, 1.0};
  auto no_total = RenderCoSafeBars(f);
  ASSERT_TRUE(no_total.ok());
  ExpectCleanSvg(*no_total);
  EXPECT_EQ(Elements(*no_total, "rect", "fill=\"#ff7f0e\"").size(), 2u + 1u);
  EXPECT_THAT(*no_total, ::testing::Not(HasSubstr(">total</text>")));
  // Three error bars of three lines each.
  EXPECT_EQ(Elements(*no_total, "line", "stroke=\"#222\" stroke-width=\"1.2\"").size(), 9u);
}

TEST(CoSafeFiguresTest, InvalidFiguresNameTheField) {
  auto message = [](const absl::StatusOr<std::string>& s) {
    EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument);
    return std::string(s.status().message());
  };
  CoSafeTrajectoryFigure f = TwoAgents();
  f.d_s.pop_back();
  EXPECT_THAT(message(RenderCoSafeTrajectories(f)), HasSubstr("CoSafeTrajectoryFigure.d_s"));
  f = TwoAgents();
  f.d_s[1] = 0;
  EXPECT_THAT(message(RenderCoSafeTrajectories(f)), HasSubstr("CoSafeTrajectoryFigure.d_s[1]"));
  f = TwoAgents();
  f.joint[1][7].x() = std::nan("");
  EXPECT_THAT(message(RenderCoSafeAnimation(f, 0.05, 1)),
              HasSubstr("CoSafeTrajectoryFigure.joint[1][7]"));
  f = TwoAgents();
  f.solo[0][2].y() = INFINITY;
  EXPECT_THAT(message(RenderCoSafeTrajectories(f)), HasSubstr("CoSafeTrajectoryFigure.solo[0][2]"));
  f = TwoAgents();
  f.solo.pop_back();
  EXPECT_THAT(message(RenderCoSafeTrajectories(f)), HasSubstr("CoSafeTrajectoryFigure.solo"));
  f = TwoAgents();
  f.goals.pop_back();
  EXPECT_THAT(message(RenderCoSafeTrajectories(f)), HasSubstr("CoSafeTrajectoryFigure.goals"));
  f = TwoAgents();
  f.joint[0].clear();
  EXPECT_THAT(message(RenderCoSafeTrajectories(f)), HasSubstr("CoSafeTrajectoryFigure.joint[0]"));
  f = TwoAgents();
  f.ego = 2;
  EXPECT_THAT(message(RenderCoSafeTrajectories(f)), HasSubstr("CoSafeTrajectoryFigure.ego"));
  f = TwoAgents();
  f.field_size = -1;
  EXPECT_THAT(message(RenderCoSafeTrajectories(f)), HasSubstr("CoSafeTrajectoryFigure.field_size"));
  f = TwoAgents();
  EXPECT_THAT(message(RenderCoSafeAnimation(f, 0.0, 1)), HasSubstr("dt"));
  EXPECT_THAT(message(RenderCoSafeAnimation(f, 0.05, 0)), HasSubstr("frame_every"));
  EXPECT_THAT(message(RenderCoSafeTrajectories(CoSafeTrajectoryFigure{})),
              HasSubstr("CoSafeTrajectoryFigure.joint"));

  CoSafeBarFigure b;
  b.agents = {"a", "b"};
  b.baseline = {1, 2};
  b.co_safe = {1};
  EXPECT_THAT(message(RenderCoSafeBars(b)), HasSubstr("CoSafeBarFigure.co_safe"));
  b.co_safe = {1, std::nan("")};
  EXPECT_THAT(message(RenderCoSafeBars(b)), HasSubstr("CoSafeBarFigure.co_safe[1]"));
  b.co_safe = {1, 2};
  b.baseline_err = {1, -1};
  EXPECT_THAT(message(RenderCoSafeBars(b)), HasSubstr("CoSafeBarFigure.baseline_err[1]"));
  b.baseline_err.clear();
  b.agents.clear();
  EXPECT_THAT(message(RenderCoSafeBars(b)), HasSubstr("CoSafeBarFigure.agents"));
}

}  // namespace
}  // namespace cosafe::report
