#include "libs/safety/decay_rate_estimator.h"

#include <algorithm>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"

namespace cosafe::safety {

absl::Status ValidateDecayRateEstimatorOptions(const DecayRateEstimatorOptions& options) {
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("ridge", options.ridge));
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("prior_alpha", options.prior_alpha, 0.0, 1.0));
  if (!(options.forgetting > 0.0 && options.forgetting <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("forgetting must be in (0, 1], got ", options.forgetting));
  }
  return absl::OkStatus();
}

absl::StatusOr<DecayRateEstimator> DecayRateEstimator::Create(
    const DecayRateEstimatorOptions& options) {
  COSAFE_RETURN_IF_ERROR(ValidateDecayRateEstimatorOptions(options));
  return DecayRateEstimator(options);
}

void DecayRateEstimator::AddPair(double h_k, double h_next) {
  sum_hh_ = options_.forgetting * sum_hh_ + h_k * h_k;
  sum_hd_ = options_.forgetting * sum_hd_ + h_k * (h_k - h_next);
  ++num_pairs_;
}

void DecayRateEstimator::Observe(double h) {
  if (has_last_) AddPair(last_, h);
  last_ = h;
  has_last_ = true;
}

void DecayRateEstimator::Reset() {
  sum_hh_ = sum_hd_ = last_ = 0.0;
  has_last_ = false;
  num_pairs_ = 0;
}

double DecayRateEstimator::Estimate() const {
  const double den = options_.ridge + sum_hh_;
  if (!(den > 0.0)) return options_.prior_alpha;
  const double alpha = (options_.ridge * options_.prior_alpha + sum_hd_) / den;
  return std::clamp(alpha, 0.0, 1.0);
}

absl::StatusOr<double> EstimateDecayRate(std::span<const double> h,
                                         const DecayRateEstimatorOptions& options) {
  COSAFE_RETURN_IF_ERROR(core::RequireAllFinite("h", h));
  COSAFE_ASSIGN_OR_RETURN(DecayRateEstimator estimator, DecayRateEstimator::Create(options));
  for (double v : h) estimator.Observe(v);
  return estimator.Estimate();
}

}  // namespace cosafe::safety
