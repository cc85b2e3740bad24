// SvgBuilder: escaping, dropped non-finite elements, gaps in paths,
// well-formed output.
#include "libs/report/svg.h"

#include <limits>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/libs/report/report_test_util.h"

namespace cosafe::report {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;
using testing::CheckMarkup;
using testing::CountOf;

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

TEST(XmlEscapeTest, EscapesAllFiveSpecials) {
  EXPECT_EQ(XmlEscape("a<b>&\"c\"'d'"), "a&lt;b&gt;&amp;&quot;c&quot;&#39;d&#39;");
  EXPECT_EQ(XmlEscape("plain ünïcode"), "plain ünïcode");
  EXPECT_EQ(XmlEscape(""), "");
}

TEST(FormatPxTest, TwoDecimalsNoTrailingZeros) {
  EXPECT_EQ(FormatPx(12.5), "12.5");
  EXPECT_EQ(FormatPx(3.0), "3");
  EXPECT_EQ(FormatPx(-0.001), "0");
  EXPECT_EQ(FormatPx(1.239), "1.24");
  EXPECT_EQ(FormatPx(kNan), "0");
}

TEST(SvgBuilderTest, TextAndAttributesAreEscaped) {
  SvgBuilder svg(100, 50);
  svg.Title("<script>alert('x')</script>");
  TextStyle style;
  style.colour = "red\" onload=\"evil()";
  svg.Text(10, 20, "x < 3 && v > \"2\"", style);
  const std::string out = svg.Finish();
  EXPECT_THAT(out, Not(HasSubstr("<script>")));
  EXPECT_THAT(out, HasSubstr("x &lt; 3 &amp;&amp; v &gt; &quot;2&quot;"));
  EXPECT_THAT(out, HasSubstr("fill=\"red&quot; onload=&quot;evil()\""));
  EXPECT_EQ(CheckMarkup(out), "");
}

TEST(SvgBuilderTest, NonFiniteElementsAreDropped) {
  SvgBuilder svg(100, 50);
  Style style;
  style.stroke = "#000";
  svg.Line(0, 0, kNan, 1, style);
  svg.Rect(kInf, 0, 1, 1, style);
  svg.Circle(1, 1, kNan, style);
  svg.Text(kNan, 1, "gone", TextStyle{});
  const std::string out = svg.Finish();
  EXPECT_THAT(out, Not(HasSubstr("nan")));
  EXPECT_THAT(out, Not(HasSubstr("inf")));
  EXPECT_THAT(out, Not(HasSubstr("<line")));
  EXPECT_THAT(out, Not(HasSubstr("<rect")));
  EXPECT_THAT(out, Not(HasSubstr("<circle")));
  EXPECT_THAT(out, Not(HasSubstr("gone")));
}

TEST(SvgBuilderTest, NonFinitePointsSplitAPath) {
  SvgBuilder svg(100, 50);
  Style style;
  style.stroke = "#000";
  const std::vector<Point2> points = {{0, 0}, {1, 1}, {kNan, 2}, {3, 3}, {4, 4},
                                      {5, kInf}, {6, 6}, {kNan, kNan}};
  svg.Path(points, style);
  const std::string out = svg.Finish();
  // Two pieces: (0,0)-(1,1) and (3,3)-(4,4); the lone (6,6) draws nothing.
  EXPECT_THAT(out, HasSubstr("d=\"M0 0L1 1 M3 3L4 4\""));
  EXPECT_THAT(out, Not(HasSubstr("nan")));
  EXPECT_EQ(CountOf(out, "<path"), 1u);
}

TEST(SvgBuilderTest, ClipsAndGroupsNestAndClose) {
  SvgBuilder svg(200, 100);
  svg.BeginClip(10, 10, 50, 50);
  svg.BeginCrispGroup();
  svg.Rect(0, 0, 100, 100, Style{});
  const std::string out = svg.Finish();  // closes the open group and clip
  EXPECT_EQ(CheckMarkup(out), "");
  EXPECT_THAT(out, HasSubstr("overflow=\"hidden\""));
  EXPECT_EQ(CountOf(out, "<svg"), 2u);
  EXPECT_EQ(CountOf(out, "</svg>"), 2u);
  EXPECT_THAT(out, Not(HasSubstr("http")));
}

TEST(SvgBuilderTest, StandaloneAddsTheNamespace) {
  SvgBuilder svg(10, 10);
  const std::string standalone = StandaloneSvg(svg.Finish());
  EXPECT_THAT(standalone, HasSubstr("<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"10\""));
  EXPECT_EQ(CheckMarkup(standalone), "");
}

}  // namespace
TEST(InlinableSvgTest, KeepsTheSvgElementAndRefusesActiveContent) {
  auto ok = InlinableSvg("<?xml version=\"1.0\"?>\n<svg width=\"2\"><rect/></svg>\n", "a.svg");
  ASSERT_TRUE(ok.ok()) << ok.status();
  EXPECT_EQ(*ok, "<svg width=\"2\"><rect/></svg>");
  for (const char* bad : {"<svg><script>x</script></svg>", "<svg><a href=\"javascript:x\"/></svg>",
                          "<svg><rect onclick=\"x\"/></svg>", "<svg><foreignObject/></svg>",
                          "<!ENTITY e \"x\"><svg/></svg>", "<html></html>"}) {
    auto r = InlinableSvg(bad, "b.svg");
    EXPECT_TRUE(absl::IsInvalidArgument(r.status())) << bad;
    EXPECT_THAT(r.status().message(), ::testing::HasSubstr("b.svg")) << bad;
  }
  // Text that reads "on" is not a handler.
  EXPECT_TRUE(InlinableSvg("<svg><text font-size=\"2\">on</text></svg>", "c.svg").ok());
}

}  // namespace cosafe::report
