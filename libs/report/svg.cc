#include "libs/report/svg.h"

#include <cctype>
#include <cmath>
#include <cstdio>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"

namespace cosafe::report {
namespace {

bool Finite(double a) { return std::isfinite(a); }
bool Finite(double a, double b) { return std::isfinite(a) && std::isfinite(b); }

// Opacity and widths with three decimals, clamped into a sane range.
std::string FormatUnit(double value) {
  if (!std::isfinite(value)) value = 1.0;
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3g", value);
  return buf;
}

}  // namespace

std::string XmlEscape(absl::string_view text) {
  std::string out;
  out.reserve(text.size());
  for (char c : text) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&#39;"; break;
      default: out += c;
    }
  }
  return out;
}

std::string FormatPx(double value) {
  if (!std::isfinite(value)) return "0";
  char buf[48];
  int n = std::snprintf(buf, sizeof buf, "%.2f", value);
  if (n <= 0 || n >= static_cast<int>(sizeof buf)) return "0";
  while (n > 0 && buf[n - 1] == '0') --n;
  if (n > 0 && buf[n - 1] == '.') --n;
  if (n == 0 || (n == 2 && buf[0] == '-' && buf[1] == '0')) return "0";
  return std::string(buf, static_cast<size_t>(n));
}

std::string Rgb::Hex() const {
  char buf[8];
  std::snprintf(buf, sizeof buf, "#%02x%02x%02x", r, g, b);
  return buf;
}

SvgBuilder::SvgBuilder(double width, double height)
    : width_(Finite(width) && width > 0 ? width : 1.0),
      height_(Finite(height) && height > 0 ? height : 1.0) {}

void SvgBuilder::AppendStyle(const Style& style) {
  absl::StrAppend(&body_, " fill=\"", XmlEscape(style.fill), "\"");
  if (style.fill != "none" && style.fill_opacity < 1.0) {
    absl::StrAppend(&body_, " fill-opacity=\"", FormatUnit(style.fill_opacity), "\"");
  }
  if (style.stroke != "none" && !style.stroke.empty()) {
    absl::StrAppend(&body_, " stroke=\"", XmlEscape(style.stroke), "\" stroke-width=\"",
                    FormatUnit(style.stroke_width), "\"");
    if (style.stroke_opacity < 1.0) {
      absl::StrAppend(&body_, " stroke-opacity=\"", FormatUnit(style.stroke_opacity), "\"");
    }
    if (!style.dash.empty()) {
      absl::StrAppend(&body_, " stroke-dasharray=\"", XmlEscape(style.dash), "\"");
    }
    if (style.round_joins) {
      absl::StrAppend(&body_, " stroke-linecap=\"round\" stroke-linejoin=\"round\"");
    }
  }
}

void SvgBuilder::Rect(double x, double y, double w, double h, const Style& style) {
  if (!Finite(x, y) || !Finite(w, h) || w <= 0 || h <= 0) return;
  absl::StrAppend(&body_, "<rect x=\"", FormatPx(x), "\" y=\"", FormatPx(y), "\" width=\"",
                  FormatPx(w), "\" height=\"", FormatPx(h), "\"");
  AppendStyle(style);
  body_ += "/>\n";
}

void SvgBuilder::Line(double x1, double y1, double x2, double y2, const Style& style) {
  if (!Finite(x1, y1) || !Finite(x2, y2)) return;
  absl::StrAppend(&body_, "<line x1=\"", FormatPx(x1), "\" y1=\"", FormatPx(y1), "\" x2=\"",
                  FormatPx(x2), "\" y2=\"", FormatPx(y2), "\"");
  AppendStyle(style);
  body_ += "/>\n";
}

void SvgBuilder::Path(std::span<const Point2> points, const Style& style, bool closed) {
  std::string d;
  size_t piece_start = 0;  // index into d where the current piece begins
  size_t piece_points = 0;
  auto end_piece = [&] {
    if (piece_points == 1) d.resize(piece_start);  // a lone point draws nothing
    piece_points = 0;
  };
  for (const Point2& p : points) {
    if (!Finite(p.x, p.y)) {
      end_piece();
      continue;
    }
    if (piece_points == 0) {
      piece_start = d.size();
      absl::StrAppend(&d, d.empty() ? "" : " ", "M", FormatPx(p.x), " ", FormatPx(p.y));
    } else {
      absl::StrAppend(&d, "L", FormatPx(p.x), " ", FormatPx(p.y));
    }
    ++piece_points;
  }
  end_piece();
  if (d.empty()) return;
  if (closed) d += "Z";
  absl::StrAppend(&body_, "<path d=\"", d, "\"");
  AppendStyle(style);
  body_ += "/>\n";
}

void SvgBuilder::Circle(double cx, double cy, double r, const Style& style) {
  if (!Finite(cx, cy) || !Finite(r) || r <= 0) return;
  absl::StrAppend(&body_, "<circle cx=\"", FormatPx(cx), "\" cy=\"", FormatPx(cy), "\" r=\"",
                  FormatPx(r), "\"");
  AppendStyle(style);
  body_ += "/>\n";
}

void SvgBuilder::Text(double x, double y, absl::string_view text, const TextStyle& style) {
  if (!Finite(x, y) || text.empty()) return;
  absl::StrAppend(&body_, "<text x=\"", FormatPx(x), "\" y=\"", FormatPx(y), "\" font-size=\"",
                  FormatUnit(style.size), "\" fill=\"", XmlEscape(style.colour), "\"");
  if (style.anchor == TextAnchor::kMiddle) body_ += " text-anchor=\"middle\"";
  if (style.anchor == TextAnchor::kEnd) body_ += " text-anchor=\"end\"";
  if (style.bold) body_ += " font-weight=\"bold\"";
  if (style.dy_em != 0.0 && Finite(style.dy_em)) {
    absl::StrAppend(&body_, " dy=\"", FormatUnit(style.dy_em), "em\"");
  }
  if (style.rotate_degrees != 0.0 && Finite(style.rotate_degrees)) {
    absl::StrAppend(&body_, " transform=\"rotate(", FormatPx(style.rotate_degrees), " ",
                    FormatPx(x), " ", FormatPx(y), ")\"");
  }
  absl::StrAppend(&body_, ">", XmlEscape(text), "</text>\n");
}

void SvgBuilder::Title(absl::string_view text) {
  absl::StrAppend(&body_, "<title>", XmlEscape(text), "</title>\n");
}

void SvgBuilder::BeginClip(double x, double y, double w, double h) {
  if (!Finite(x, y) || !Finite(w, h) || w <= 0 || h <= 0) {
    x = 0;
    y = 0;
    w = width_;
    h = height_;
  }
  absl::StrAppend(&body_, "<svg x=\"", FormatPx(x), "\" y=\"", FormatPx(y), "\" width=\"",
                  FormatPx(w), "\" height=\"", FormatPx(h), "\" viewBox=\"", FormatPx(x), " ",
                  FormatPx(y), " ", FormatPx(w), " ", FormatPx(h), "\" overflow=\"hidden\">\n");
  closers_.push_back("</svg>\n");
}

void SvgBuilder::EndClip() {
  if (closers_.empty()) return;
  body_ += closers_.back();
  closers_.pop_back();
}

void SvgBuilder::BeginCrispGroup() {
  body_ += "<g shape-rendering=\"crispEdges\">\n";
  closers_.push_back("</g>\n");
}

void SvgBuilder::EndGroup() { EndClip(); }

std::string SvgBuilder::Finish() const {
  std::string out = absl::StrCat("<svg width=\"", FormatPx(width_), "\" height=\"",
                                 FormatPx(height_), "\" viewBox=\"0 0 ", FormatPx(width_), " ",
                                 FormatPx(height_),
                                 "\" font-family=\"DejaVu Sans, Helvetica, Arial, sans-serif\">\n");
  out += body_;
  for (auto it = closers_.rbegin(); it != closers_.rend(); ++it) out += *it;
  out += "</svg>\n";
  return out;
}

std::string StandaloneSvg(absl::string_view svg) {
  std::string out = "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n";
  if (svg.substr(0, 5) == "<svg ") {
    absl::StrAppend(&out, "<svg xmlns=\"http://www.w3.org/2000/svg\" ", svg.substr(5));
  } else {
    absl::StrAppend(&out, svg);
  }
  return out;
}

std::string PanelFigure(double width, double height, const std::string& title,
                        const std::string& panels) {
  SvgBuilder outer(width, height);
  outer.Title(title);
  TextStyle heading;
  heading.size = 15.0;
  heading.bold = true;
  heading.anchor = TextAnchor::kMiddle;
  outer.Text(width / 2.0, 22.0, title, heading);
  std::string out = outer.Finish();
  const std::string closing = "</svg>\n";
  out.insert(out.size() - closing.size(), panels);
  return out;
}

absl::StatusOr<std::string> InlinableSvg(const std::string& bytes, const std::string& name) {
  const std::string lower = absl::AsciiStrToLower(bytes);
  const size_t start = lower.find("<svg");
  const size_t end = lower.rfind("</svg>");
  if (start == std::string::npos || end == std::string::npos || end < start) {
    return absl::InvalidArgumentError(absl::StrCat(name, " is not an SVG document"));
  }
  for (const char* bad : {"<script", "javascript:", "<foreignobject", "<iframe", "<!entity"}) {
    if (lower.find(bad) != std::string::npos) {
      return absl::InvalidArgumentError(absl::StrCat(name, " contains '", bad, "'"));
    }
  }
  for (size_t i = 0; i + 3 < lower.size(); ++i) {
    if (!std::isspace(static_cast<unsigned char>(lower[i])) || lower.compare(i + 1, 2, "on") != 0) {
      continue;
    }
    size_t k = i + 3;
    while (k < lower.size() && std::isalpha(static_cast<unsigned char>(lower[k]))) ++k;
    while (k < lower.size() && std::isspace(static_cast<unsigned char>(lower[k]))) ++k;
    if (k > i + 3 && k < lower.size() && lower[k] == '=') {
      return absl::InvalidArgumentError(absl::StrCat(name, " has an event handler attribute"));
    }
  }
  return bytes.substr(start, end + 6 - start);
}

}  // namespace cosafe::report
