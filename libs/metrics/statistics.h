// Summary statistics for results tables: mean ± std over seeds (thesis
// Table 3.1: "mean and standard deviation over 10 runs with different
// seeds") and episodic return accumulation.
//
// Std convention: the SAMPLE standard deviation (Bessel's correction, n − 1
// in the denominator), the unbiased-variance estimate that numpy's
// std(ddof=1) and pandas' default give; it is 0 for a single value. The
// thesis does not say which it used; with 10 seeds the two differ by a
// factor sqrt(10/9) ≈ 1.054.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace cosafe::metrics {

struct MeanStd {
  double mean = 0.0;
  double std = 0.0;  // sample std (n − 1); 0 when count == 1
  int64_t count = 0;
};

// Mean and sample std of `values`; InvalidArgument when empty or a value is
// non-finite.
absl::StatusOr<MeanStd> MeanAndStd(std::span<const double> values);

// Table 3.1 style: the mean of each seed's values, then mean ± sample std of
// those per-seed means across seeds. InvalidArgument when there are no
// seeds or a seed has no values.
absl::StatusOr<MeanStd> MeanStdOverSeeds(const std::vector<std::vector<double>>& per_seed);

// "46.38 ± 20.37" with `digits` decimals.
std::string FormatMeanStd(const MeanStd& value, int digits = 2);

// Streaming mean/variance (Welford), numerically stable; no allocation.
class RunningStats {
 public:
  void Add(double value);
  int64_t count() const { return count_; }
  double mean() const { return mean_; }
  // Sample std (n − 1); 0 when count < 2.
  double std() const;
  double min() const { return min_; }
  double max() const { return max_; }
  MeanStd Summary() const { return {mean_, std(), count_}; }

 private:
  int64_t count_ = 0;
  double mean_ = 0.0;
  double m2_ = 0.0;
  double min_ = 0.0;
  double max_ = 0.0;
};

// Undiscounted episodic returns of N parallel env instances (VecEnv
// columns): Add(i, reward, done) sums rewards per instance and, when the
// episode of instance i ends, records its return and length.
class EpisodeReturnTracker {
 public:
  explicit EpisodeReturnTracker(int num_envs);
  void Add(int env, double reward, bool done);
  // Returns and lengths of the finished episodes, in completion order.
  const std::vector<double>& returns() const { return returns_; }
  const std::vector<int64_t>& lengths() const { return lengths_; }
  RunningStats ReturnStats() const;
  void ClearFinished();

 private:
  std::vector<double> running_return_;
  std::vector<int64_t> running_length_;
  std::vector<double> returns_;
  std::vector<int64_t> lengths_;
};

}  // namespace cosafe::metrics
