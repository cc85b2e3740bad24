// Safety rate, the safety metric of thesis Table 3.1/3.2: the fraction of
// evaluation episodes that reach the maximum length T without entering the
// unsafe set (notes/thesis-decisions.md: 100 episodes per seed, reported as
// mean ± std over 10 seeds with statistics.h).
//
// An episode counts as safe only if it ran all T steps AND had no step
// with StepInfo::unsafe; an episode cut short (terminated on entering the
// unsafe set, or stopped early for any other reason) is not safe.
#pragma once

#include <cstdint>
#include <span>

#include "absl/status/statusor.h"

namespace cosafe::metrics {

struct EpisodeSafety {
  int64_t length = 0;     // steps the episode ran
  bool violated = false;  // some step entered the unsafe set
};

// True when the episode reached `max_steps` without a violation.
bool EpisodeIsSafe(const EpisodeSafety& episode, int64_t max_steps);

// Fraction of safe episodes. InvalidArgument when `episodes` is empty or
// max_steps < 1.
absl::StatusOr<double> SafetyRate(std::span<const EpisodeSafety> episodes, int64_t max_steps);

// Accumulates one episode's safety step by step (e.g. inside an evaluation
// loop) and yields its EpisodeSafety.
class EpisodeSafetyTracker {
 public:
  void Reset() { episode_ = {}; }
  void Record(bool unsafe) {
    ++episode_.length;
    episode_.violated = episode_.violated || unsafe;
  }
  const EpisodeSafety& episode() const { return episode_; }

 private:
  EpisodeSafety episode_;
};

}  // namespace cosafe::metrics
