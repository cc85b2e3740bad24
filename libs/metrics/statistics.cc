#include "libs/metrics/statistics.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "libs/core/check.h"

namespace cosafe::metrics {

absl::StatusOr<MeanStd> MeanAndStd(std::span<const double> values) {
  if (values.empty()) return absl::InvalidArgumentError("MeanAndStd needs at least one value");
  RunningStats stats;
  for (size_t i = 0; i < values.size(); ++i) {
    if (!std::isfinite(values[i])) {
      return absl::InvalidArgumentError(
          absl::StrCat("values[", i, "] must be finite, got ", values[i]));
    }
    stats.Add(values[i]);
  }
  return stats.Summary();
}

absl::StatusOr<MeanStd> MeanStdOverSeeds(const std::vector<std::vector<double>>& per_seed) {
  if (per_seed.empty()) return absl::InvalidArgumentError("MeanStdOverSeeds needs at least one seed");
  std::vector<double> means;
  means.reserve(per_seed.size());
  for (size_t s = 0; s < per_seed.size(); ++s) {
    absl::StatusOr<MeanStd> seed_stats = MeanAndStd(per_seed[s]);
    if (!seed_stats.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("seed ", s, ": ", seed_stats.status().message()));
    }
    means.push_back(seed_stats->mean);
  }
  return MeanAndStd(means);
}

std::string FormatMeanStd(const MeanStd& value, int digits) {
  return absl::StrFormat("%.*f \xC2\xB1 %.*f", digits, value.mean, digits, value.std);
}

void RunningStats::Add(double value) {
  ++count_;
  if (count_ == 1) {
    min_ = max_ = value;
  } else {
    min_ = std::min(min_, value);
    max_ = std::max(max_, value);
  }
  const double delta = value - mean_;
  mean_ += delta / static_cast<double>(count_);
  m2_ += delta * (value - mean_);
}

double RunningStats::std() const {
  if (count_ < 2) return 0.0;
  return std::sqrt(std::max(0.0, m2_ / static_cast<double>(count_ - 1)));
}

EpisodeReturnTracker::EpisodeReturnTracker(int num_envs)
    : running_return_(static_cast<size_t>(std::max(num_envs, 0)), 0.0),
      running_length_(static_cast<size_t>(std::max(num_envs, 0)), 0) {
  COSAFE_CHECK(num_envs >= 1, "EpisodeReturnTracker needs num_envs >= 1, got {}", num_envs);
}

void EpisodeReturnTracker::Add(int env, double reward, bool done) {
  COSAFE_CHECK(env >= 0 && static_cast<size_t>(env) < running_return_.size(),
               "env index {} out of range", env);
  const auto k = static_cast<size_t>(env);
  running_return_[k] += reward;
  ++running_length_[k];
  if (done) {
    returns_.push_back(running_return_[k]);
    lengths_.push_back(running_length_[k]);
    running_return_[k] = 0.0;
    running_length_[k] = 0;
  }
}

RunningStats EpisodeReturnTracker::ReturnStats() const {
  RunningStats stats;
  for (double r : returns_) stats.Add(r);
  return stats;
}

void EpisodeReturnTracker::ClearFinished() {
  returns_.clear();
  lengths_.clear();
}

}  // namespace cosafe::metrics
