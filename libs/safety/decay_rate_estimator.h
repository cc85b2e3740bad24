// Estimates a neighbour's CBF decay rate alpha from its observed h values by
// the ridge regression of thesis eq. 2.1 (after [27]):
//
//   alpha_hat = argmin_alpha  sum_k rho^(n-1-k) (h_{k+1} - (1 - alpha) h_k)^2
//                             + lambda (alpha - alpha_0)^2,
//
// whose closed form is
//
//   alpha_hat = (lambda alpha_0 + sum_k rho^. h_k (h_k - h_{k+1}))
//               / (lambda + sum_k rho^. h_k^2),
//
// clamped to [0, 1]. Only the two weighted sums are kept, so the estimator is
// online, O(1) per observation and allocation-free; rho (forgetting) < 1
// discounts old pairs so a changing alpha is tracked. The fit is meaningful
// while the neighbour's CBF-QP constraint is active (then h_{k+1} =
// (1 - alpha) h_k); inactive steps bias alpha_hat low, which is the
// conservative side.
#pragma once

#include <cstdint>
#include <span>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace cosafe::safety {

struct DecayRateEstimatorOptions {
  double ridge = 1e-3;       // lambda >= 0, pull toward prior_alpha (units of h^2)
  double prior_alpha = 0.5;  // alpha_0 in [0, 1], also the estimate with no data
  double forgetting = 1.0;   // rho in (0, 1]; 1 keeps every pair with equal weight
};

// InvalidArgument naming the field.
absl::Status ValidateDecayRateEstimatorOptions(const DecayRateEstimatorOptions& options);

class DecayRateEstimator {
 public:
  static absl::StatusOr<DecayRateEstimator> Create(const DecayRateEstimatorOptions& options);

  // Adds the pair (h_k, h_{k+1}).
  void AddPair(double h_k, double h_next);
  // Feeds the next value of one h sequence; pairs consecutive values.
  void Observe(double h);
  // Ends the current sequence (the next Observe starts a new one) but keeps
  // the statistics.
  void EndSequence() { has_last_ = false; }
  // Forgets everything.
  void Reset();

  // The current estimate in [0, 1] (prior_alpha before any data).
  double Estimate() const;
  int64_t num_pairs() const { return num_pairs_; }
  const DecayRateEstimatorOptions& options() const { return options_; }

 private:
  explicit DecayRateEstimator(const DecayRateEstimatorOptions& options) : options_(options) {}
  DecayRateEstimatorOptions options_;
  double sum_hh_ = 0.0;  // sum rho^. h_k^2
  double sum_hd_ = 0.0;  // sum rho^. h_k (h_k - h_{k+1})
  double last_ = 0.0;
  bool has_last_ = false;
  int64_t num_pairs_ = 0;
};

// Batch form over one sequence h_0..h_n (finite values required).
absl::StatusOr<double> EstimateDecayRate(std::span<const double> h,
                                         const DecayRateEstimatorOptions& options);

}  // namespace cosafe::safety
