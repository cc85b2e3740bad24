#include "apps/svg_plot.h"

#include <fstream>

#include "absl/strings/str_cat.h"
#include "fmt/format.h"

namespace cosafe::apps {
namespace {

constexpr int kMargin = 40;

struct Mapper {
  const SvgFigure& figure;
  double Scale() const { return figure.pixels / (figure.world_max - figure.world_min); }
  double X(double x) const { return kMargin + (x - figure.world_min) * Scale(); }
  double Y(double y) const { return kMargin + (figure.world_max - y) * Scale(); }
};

}  // namespace

absl::Status WriteSvg(const SvgFigure& figure, const std::string& path) {
  const Mapper map{figure};
  const int size = figure.pixels + 2 * kMargin;
  std::string out = fmt::format(
      "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{0}\" height=\"{1}\" "
      "viewBox=\"0 0 {0} {1}\" font-family=\"sans-serif\" font-size=\"13\">\n"
      "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
      "<rect x=\"{2}\" y=\"{2}\" width=\"{3}\" height=\"{3}\" fill=\"none\" stroke=\"#999\"/>\n"
      "<text x=\"{2}\" y=\"24\" font-size=\"15\">{4}</text>\n",
      size, size + 20 * static_cast<int>(figure.legend.size()), kMargin, figure.pixels,
      figure.title);
  for (const SvgCircle& c : figure.circles) {
    out += fmt::format(
        "<circle cx=\"{:.1f}\" cy=\"{:.1f}\" r=\"{:.1f}\" fill=\"{}\" fill-opacity=\"0.15\" "
        "stroke=\"{}\" stroke-width=\"1\"/>\n",
        map.X(c.centre.x()), map.Y(c.centre.y()), c.radius * map.Scale(),
        c.filled ? c.colour : "none", c.colour);
  }
  for (const SvgPath& p : figure.paths) {
    if (p.points.empty()) continue;
    std::string d;
    for (size_t i = 0; i < p.points.size(); ++i) {
      d += fmt::format("{}{:.1f},{:.1f} ", i == 0 ? "M" : "L", map.X(p.points[i].x()),
                       map.Y(p.points[i].y()));
    }
    out += fmt::format("<path d=\"{}\" fill=\"none\" stroke=\"{}\" stroke-width=\"{}\"{}/>\n", d,
                       p.colour, p.width, p.dashed ? " stroke-dasharray=\"6,4\"" : "");
  }
  for (const SvgMarker& m : figure.markers) {
    const double x = map.X(m.at.x()), y = map.Y(m.at.y());
    if (m.cross) {
      out += fmt::format(
          "<path d=\"M{:.1f},{:.1f} L{:.1f},{:.1f} M{:.1f},{:.1f} L{:.1f},{:.1f}\" "
          "stroke=\"{}\" stroke-width=\"2.5\"/>\n",
          x - 6, y - 6, x + 6, y + 6, x - 6, y + 6, x + 6, y - 6, m.colour);
    } else {
      out += fmt::format(
          "<circle cx=\"{:.1f}\" cy=\"{:.1f}\" r=\"6\" fill=\"white\" stroke=\"{}\" "
          "stroke-width=\"2.5\"/>\n",
          x, y, m.colour);
    }
  }
  for (size_t i = 0; i < figure.legend.size(); ++i) {
    const std::string& entry = figure.legend[i];
    const size_t bar = entry.find('|');
    const std::string colour = entry.substr(0, bar);
    const std::string text = bar == std::string::npos ? "" : entry.substr(bar + 1);
    const int y = size + static_cast<int>(i) * 20;
    out += fmt::format(
        "<rect x=\"{}\" y=\"{}\" width=\"18\" height=\"4\" fill=\"{}\"/>"
        "<text x=\"{}\" y=\"{}\">{}</text>\n",
        kMargin, y - 6, colour, kMargin + 26, y, text);
  }
  out += "</svg>\n";
  std::ofstream file(path, std::ios::binary | std::ios::trunc);
  if (!file) return absl::UnavailableError(absl::StrCat("cannot open ", path, " for writing"));
  file << out;
  file.close();
  if (!file) return absl::DataLossError(absl::StrCat("writing ", path, " failed"));
  return absl::OkStatus();
}

}  // namespace cosafe::apps
