// Metric points collected for one LogMetricsAsync call, stamped with the
// wall clock; non-finite values are skipped (a mean over no episode yet is
// NaN: not a measurement).
#pragma once

#include <chrono>
#include <cmath>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "libs/store/metrics_store.h"

namespace cosafe::services {

inline int64_t WallClockMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

class PointBuffer {
 public:
  void Add(std::string key, int64_t step, double value) {
    if (!std::isfinite(value)) return;
    points_.push_back({std::move(key), step, WallClockMs(), value});
  }
  std::vector<store::MetricPoint> Take() { return std::move(points_); }

 private:
  std::vector<store::MetricPoint> points_;
};

}  // namespace cosafe::services
