// A small SVG builder for the experiment report (issue 4): rectangles,
// lines, paths, circles and text, written as plain SVG 1.1 markup that a
// browser shows inline in HTML and rsvg-convert renders as a file.
//
// Guarantees that the charts rely on:
// - Text and attribute values are XML-escaped (& < > " ').
// - An element with a non-finite coordinate is dropped, and a path is split
//   at non-finite points, so "nan"/"inf" never appear in the markup.
// - Clip regions are nested <svg> viewports (overflow hidden), not
//   <clipPath> ids, so several figures on one HTML page never collide.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace cosafe::report {

// A point in data or pixel coordinates.
struct Point2 {
  double x = 0.0;
  double y = 0.0;
};

// Escapes the five XML special characters; valid for text and for
// attribute values in double or single quotes (also used for HTML).
std::string XmlEscape(absl::string_view text);

// A pixel coordinate with at most two decimals, without trailing zeros
// ("12.5", "-3", "0"). The caller guarantees `value` is finite.
std::string FormatPx(double value);

struct Rgb {
  uint8_t r = 0;
  uint8_t g = 0;
  uint8_t b = 0;
  // "#rrggbb".
  std::string Hex() const;
};

// Presentation of a shape. Colours are CSS colours ("#1f77b4", "black",
// "none"); they are escaped, not interpreted.
struct Style {
  std::string fill = "none";
  double fill_opacity = 1.0;    // [0, 1]; default 1
  std::string stroke = "none";
  double stroke_width = 1.0;    // px; default 1
  double stroke_opacity = 1.0;  // [0, 1]; default 1
  std::string dash;             // stroke-dasharray, e.g. "6 4"; empty = solid
  bool round_joins = false;     // round line caps and joins (curves)
};

enum class TextAnchor { kStart, kMiddle, kEnd };

struct TextStyle {
  double size = 12.0;            // font size, px; default 12
  TextAnchor anchor = TextAnchor::kStart;
  std::string colour = "#222";
  bool bold = false;
  double rotate_degrees = 0.0;   // rotation about the anchor point; default 0
  // Vertical shift in em, e.g. 0.35 centres the text on y; default 0
  // (baseline on y).
  double dy_em = 0.0;
};

class SvgBuilder {
 public:
  // A canvas of `width` x `height` px (non-finite or non-positive sizes are
  // replaced by 1).
  SvgBuilder(double width, double height);

  void Rect(double x, double y, double w, double h, const Style& style);
  void Line(double x1, double y1, double x2, double y2, const Style& style);
  // One <path> through `points`; a non-finite point ends the current piece
  // and starts a new one (a gap). Pieces of one point draw nothing.
  void Path(std::span<const Point2> points, const Style& style, bool closed = false);
  void Circle(double cx, double cy, double r, const Style& style);
  void Text(double x, double y, absl::string_view text, const TextStyle& style);
  // A tooltip for the whole figure (<title>, read by screen readers).
  void Title(absl::string_view text);

  // Content until the matching EndClip is clipped to the rectangle; the
  // coordinate system stays that of the canvas.
  void BeginClip(double x, double y, double w, double h);
  void EndClip();
  // A group with shape-rendering="crispEdges" (abutting heat-map cells
  // without seams); ends with EndGroup.
  void BeginCrispGroup();
  void EndGroup();

  // The document (open clips and groups are closed). No XML namespace: use
  // StandaloneSvg for a separate .svg file.
  std::string Finish() const;

 private:
  void AppendStyle(const Style& style);

  double width_;
  double height_;
  std::string body_;
  std::vector<std::string> closers_;  // closing tags of open clips/groups, outermost first
};

// `svg` (from SvgBuilder::Finish) with the SVG namespace and an XML
// declaration, for writing a standalone .svg file.
std::string StandaloneSvg(absl::string_view svg);

// A figure of `width` x `height` px: `title` centred at the top (15 px,
// bold) above `panels`, SVG elements (e.g. nested <svg> panels) placed by
// the caller.
std::string PanelFigure(double width, double height, const std::string& title,
                        const std::string& panels);

// The <svg>...</svg> element of a stored SVG document, for inlining in a
// report page that has no scripts and must stay so: InvalidArgument naming
// `name` when it is not an SVG document or has scripts, javascript: URLs,
// event handler attributes, foreign objects, iframes or entities.
absl::StatusOr<std::string> InlinableSvg(const std::string& bytes, const std::string& name);

}  // namespace cosafe::report
