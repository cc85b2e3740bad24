// The approximation error of thesis eq. 2.4 and the choice of epsilon of
// r_co-safe (thesis §2.4.2-2.4.3.1, Figs. 2.3 and 2.4).
//
// Neighbour j's own discrete-time CBF constraint with respect to the ego
// (§2.3, j's model and decay rate, the ego at constant velocity, eq. 2.2) is
// the ground truth
//
//   c_k = h_j(f(x_k, a_{j,k})) - (1 - alpha_j) h_j(x_k)
//       = MultiAgentStepDiagnostics::cbf_condition_true of step k -> k+1,
//
// which the ego cannot compute (it needs j's action a_{j,k}). Eq. 2.4
// approximates it from two consecutive observed values of h_j:
//
//   c_k ~ c^_k = h_j(x_k) - (1 - alpha_j) h_j(x_{k-1})                (2.4)
//             = cbf_condition_approx of the previous step k-1 -> k,
//
// defined for k >= 1. The thesis's error (Fig. 2.3, text under eq. 2.4) is
// e_k = c^_k - c_k per constraint condition (one (rollout, neighbour) pair,
// "Agent 1 w.r.t. Agent 0"): "a max mean error of 0.001 among different
// agent constraint conditions and a max error of 0.02 across all
// timesteps", i.e. max over conditions of mean_k |e_k| <= 0.001 and
// max over conditions and k of |e_k| <= 0.02. We take |e| for "error": the
// signed mean of a one-step-lagged series telescopes to (c_end - c_0) / T
// and says nothing. Both statistics are reported for two pairings:
//   kThesis:          c^_k of eq. 2.4 as written (one step behind c_k);
//   kSameTransition:  h_j(x_{k+1}) - (1 - alpha_j) h_j(x_k), the realised
//                     value of the same transition (what r_co-safe of step
//                     k uses, sim/multi_agent_world.h); its only difference
//                     from c_k is the ego's deviation from constant velocity
//                     (a_e dt in velocity, a_e dt^2 / 2 in position).
//
// The epsilon of r_co-safe (§2.4.3.1, Fig. 2.4): the ego is penalised when
// the approximation is below epsilon; with the ground truth the ideal
// threshold is 0. For each epsilon we count decisions "j's constraint is
// active" against the truth "c_k < active_tolerance": a false positive is
// approx < epsilon with c_k >= active_tolerance (a penalty the truth would
// not give), a false negative approx >= epsilon with c_k < active_tolerance
// (a missed activation). The CBF-QP keeps c_k >= 0 up to its linearisation
// (sim/multi_agent_world.h), so an active row has c_k ~ 0 rather than < 0;
// active_tolerance (default 1e-3, well above the linearisation residual and
// well below the inactive values) makes "active" mean "binding".
//
// Measured (defaults: 3 agents, PD ego, dt = 0.05 s, 20 rollouts, seed 1;
// tests/libs/experiment/co_safe_approx_test.cc): kThesis mean |e| 0.035,
// max mean 0.064, max 0.38; kSameTransition 0.027 / 0.037 / 0.12. The
// thesis's 0.001 / 0.02 is not met in units of h: both error sources are
// first order in dt (dt = 0.01 s divides them by ~5) — the ego's
// acceleration, which j's model does not see (|a_e| dt = 0.1 m/s of
// relative velocity per step; while j's row is binding the truth is ~0 and
// the approximation ~ -0.09), and eq. 2.4's one-step lag (largest where j's
// QP switches on). Divided by the observation's h range (25) they are
// 0.0014 / 0.0026 / 0.015, the thesis's magnitudes. Epsilon: 0.1 is the
// smallest threshold of the default grid that misses no activation
// (0.075 misses 5.5 %, 0 misses 39 %) and has the fewest mismatches
// (4.1 %, all false positives), which reproduces §2.4.3.1's choice.
//
// Rollouts: `rollouts` episodes of the world from Reset(DeriveSeed(seed,
// 2 r)); the ego follows `ego` (the PD nominal when empty) plus, when
// ego_noise > 0, a uniform per-axis perturbation in [-ego_noise, ego_noise]
// held for ego_noise_hold steps (stream DeriveSeed(seed, 2 r + 1)), clipped
// to +-a_max: a random ego pushes into the neighbours so their constraints
// become active more often. Deterministic for a given seed.
#pragma once

#include <cstdint>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/sim/multi_agent_world.h"

namespace cosafe::experiment {

enum class Eq24Pairing {
  kThesis,          // c^_k = h_j(x_k) - (1 - alpha_j) h_j(x_{k-1}) vs c_k (eq. 2.4)
  kSameTransition,  // h_j(x_{k+1}) - (1 - alpha_j) h_j(x_k) vs c_k
};

struct ApproxErrorOptions {
  // The world; needs num_agents >= 2. Default: 3 agents (Fig. 2.3 shows
  // agents 0, 1, 2), every other field the world's default.
  sim::MultiAgentWorldOptions world = [] {
    sim::MultiAgentWorldOptions o;
    o.num_agents = 3;
    return o;
  }();
  uint64_t seed = 1;      // run seed of the scenarios and the perturbation
  int rollouts = 20;      // episodes, >= 1; default 20
  // Amplitude of the uniform per-axis perturbation of the ego's action,
  // m/s^2, finite, >= 0; 0 = none (default).
  double ego_noise = 0.0;
  int ego_noise_hold = 10;  // steps each perturbation is held, >= 1; default 10
  // Thresholds of Fig. 2.4, finite, >= 1 entry; default -0.2 .. 0.5 in 0.025.
  std::vector<double> epsilons = [] {
    std::vector<double> e;
    for (int i = -8; i <= 20; ++i) e.push_back(0.025 * i);
    return e;
  }();
  // c_k below this counts as "active", finite, >= 0; default 1e-3.
  double active_tolerance = 1e-3;
  // The rollout whose series is returned: in [0, rollouts), or -1 for the
  // one with the most active samples (ties: the first); default -1.
  int figure_rollout = -1;
};

// InvalidArgument naming the field.
absl::Status ValidateApproxErrorOptions(const ApproxErrorOptions& options);

// Decision counts at one epsilon.
struct EpsilonDecisionRates {
  double epsilon = 0.0;
  int64_t false_positives = 0;  // approx < epsilon, c_k >= active_tolerance
  int64_t false_negatives = 0;  // approx >= epsilon, c_k < active_tolerance
  double false_positive_rate = 0.0;  // / inactive samples (0 when there are none)
  double false_negative_rate = 0.0;  // / active samples (0 when there are none)
  double mismatch_rate = 0.0;        // (FP + FN) / samples
};

// Error statistics of one pairing over every (rollout, neighbour, k).
struct Eq24ErrorStats {
  int64_t samples = 0;
  int64_t active_samples = 0;          // c_k < active_tolerance
  double mean_abs_error = 0.0;         // mean |e| over all samples
  double max_mean_abs_error = 0.0;     // max over conditions of mean_k |e_k| (thesis: 0.001)
  double max_abs_error = 0.0;          // max |e| (thesis: 0.02)
  double mean_signed_error = 0.0;      // mean e
  double mean_abs_error_active = 0.0;  // mean |e| over active samples (0 when none)
  std::vector<EpsilonDecisionRates> rates;  // one per options.epsilons, same order
};

// One constraint condition over one rollout (Fig. 2.3): entry i is step
// k = step[i] (k >= 1; k = 0 has no eq. 2.4 value).
struct Eq24Series {
  int rollout = 0;
  int neighbour = 1;                 // agent index j (the ego is agent 0)
  double alpha = 0.0;                // alpha_j
  std::vector<int> step;             // k
  std::vector<double> truth;         // c_k
  std::vector<double> approx;        // c^_k (kThesis)
  std::vector<double> approx_same;   // h_j(x_{k+1}) - (1 - alpha_j) h_j(x_k)
  std::vector<double> h;             // h_j(x_k)
  std::vector<double> observed_alpha;  // the ego's alpha_j after step k (observed_alpha())
};

// The observed alpha_j against the true one over every (rollout, neighbour,
// k >= 1) (meaningful with world.alpha_source = kEstimated; zero with kKnown).
struct AlphaEstimateStats {
  int64_t samples = 0;
  double mean_abs_error = 0.0;         // mean |alpha_hat - alpha_j|
  double mean_error = 0.0;             // mean alpha_hat - alpha_j
  double mean_abs_error_active = 0.0;  // mean |alpha_hat - alpha_j| where c_k < active_tolerance
};

struct ApproxErrorResult {
  Eq24ErrorStats thesis;           // Eq24Pairing::kThesis
  Eq24ErrorStats same_transition;  // Eq24Pairing::kSameTransition
  int figure_rollout = 0;
  AlphaEstimateStats alpha_estimate;
  std::vector<Eq24Series> series;  // the figure rollout, one per neighbour j = 1..N-1
  int64_t steps = 0;               // world steps over all rollouts
};

const Eq24ErrorStats& StatsFor(const ApproxErrorResult& result, Eq24Pairing pairing);

// Runs the rollouts (see the file comment). Errors: invalid options, a
// policy action that is not a finite 2-vector (InvalidArgument), the
// world's errors.
absl::StatusOr<ApproxErrorResult> MeasureEq24Error(const ApproxErrorOptions& options,
                                                   const sim::EgoPolicy& ego = nullptr);

}  // namespace cosafe::experiment
