#include "libs/metrics/safety_rate.h"

#include "absl/strings/str_cat.h"

namespace cosafe::metrics {

bool EpisodeIsSafe(const EpisodeSafety& episode, int64_t max_steps) {
  return !episode.violated && episode.length >= max_steps;
}

absl::StatusOr<double> SafetyRate(std::span<const EpisodeSafety> episodes, int64_t max_steps) {
  if (max_steps < 1) {
    return absl::InvalidArgumentError(absl::StrCat("max_steps must be >= 1, got ", max_steps));
  }
  if (episodes.empty()) return absl::InvalidArgumentError("SafetyRate needs at least one episode");
  int64_t safe = 0;
  for (const EpisodeSafety& episode : episodes) safe += EpisodeIsSafe(episode, max_steps) ? 1 : 0;
  return static_cast<double>(safe) / static_cast<double>(episodes.size());
}

}  // namespace cosafe::metrics
