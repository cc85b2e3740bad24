// A minimal SVG writer for trajectory pictures (agents' paths, safety
// circles, goals), so the demo leaves something to look at without a
// plotting dependency.
#pragma once

#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"

namespace cosafe::apps {

struct SvgPath {
  std::vector<Eigen::Vector2d> points;  // world coordinates, m
  std::string colour;                   // CSS colour
  double width = 2.0;                   // stroke width, px
  bool dashed = false;
};

struct SvgCircle {
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();  // m
  double radius = 0.0;                               // m
  std::string colour;
  bool filled = false;
};

struct SvgMarker {
  Eigen::Vector2d at = Eigen::Vector2d::Zero();  // m
  std::string colour;
  bool cross = false;  // cross (goal) or hollow circle (start)
};

struct SvgFigure {
  double world_min = 0.0;   // m, lower-left corner of the square view
  double world_max = 20.0;  // m, upper-right corner
  int pixels = 640;         // width and height of the plot area
  std::string title;
  std::vector<SvgPath> paths;
  std::vector<SvgCircle> circles;
  std::vector<SvgMarker> markers;
  std::vector<std::string> legend;  // "colour|text" entries
};

// Writes the figure to `path`; an error names the file.
absl::Status WriteSvg(const SvgFigure& figure, const std::string& path);

}  // namespace cosafe::apps
