// The Q-learning safety filter of thesis ch. 3: the decision rule pi_filter
// (eq. 3.5) over a learned safety critic, and Alg. 1, the gradient-guided
// search for the threshold eps2 (§3.5.2).
//
// Pure: no network or simulator dependency. The critic is an interface
// (SafetyCritic) and Alg. 1's rollouts and start states are callbacks, so
// this file is shared by the SAC/DQN adapters of libs/experiment, by the
// safety-filter service and by unit tests with analytic critics.
//
// Eq. 3.5:   pi_filter(x) = pi_task(x)              if Q_s(x, pi_task(x)) >  eps2
//                         = argmax_u Q_s(x, u)      if Q_s(x, pi_task(x)) <= eps2
// For the optimal Q*_safe, eps2 = 0 (§3.4.2: V* > 0 on S_safe, < 0 on
// X_irrec); for a learned critic Alg. 1 estimates it. The rule works for any
// task policy, including ones trained without the safety agent.
//
// Alg. 1 (one trial), implemented line by line:
//   1  x <- a random state with V(x) > 0                  (sample_start)
//   2  alpha <- alpha0, delta, T_max                      (Alg1Options)
//   3  V_prev, l_prev <- -inf
//   4  while |V(x) - V_prev| > delta:
//   5    V_prev <- V(x)
//   6-7  l <- length of one rollout of pi_safe from x     (rollout)
//   8    if l = T_max:                                     survived: x likely safe,
//   9      if l_prev != T_max: alpha <- alpha / 2            the boundary is below V(x)
//  12      x <- x - alpha grad V(x)                         -> descend
//  13    else:                                             failed: x likely irrecoverable
//  14      if l_prev = T_max: alpha <- alpha / 2
//  17      x <- x + alpha grad V(x)                         -> ascend
//  19    l_prev <- l
//  21  eps2 <- V(x)
// Note that with l_prev = -inf the very first surviving rollout already
// halves alpha (the literal line 9); the first step is then alpha0 / 2.
// The thesis repeats the search from random starts and takes the maximum
// eps2 over the trials (the notes: >= 20 restarts); so does SearchEps2.
// Additions (documented, all optional): an iteration cap (a trial that hits
// it is reported as not converged and still counts), an optional box
// projection of x after each step (keeps x where the rollout env accepts
// it), an optional gradient normalisation (off by default = the thesis's
// raw gradient step), and an optional maximum over only the trials that
// bracketed a boundary (off by default = the thesis's maximum over all).
// Every trial is reported either way.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/core/random.h"

namespace cosafe::safety {

// ---------------------------------------------------------------------------
// Eq. 3.5 decision rule.

enum class FilterDecision : int8_t {
  kPassTask,    // Q_s(x, pi_task(x)) > eps2: apply the task action
  kUseSafe,     // Q_s(x, pi_task(x)) <= eps2 (or not finite): apply argmax_u Q_s(x, u)
};

// Eq. 3.5. A NaN q_task (a broken critic) is treated as unsafe (kUseSafe).
FilterDecision Decide(double q_task, double eps2);

// ---------------------------------------------------------------------------
// The learned safety critic as the filter and Alg. 1 see it. `x` is whatever
// state vector the implementation is defined on (the recipe's adapters use
// the env observation for the filter, and the physical state at t = 0 for
// Alg. 1); `u` is an action in the env's action space. Methods are non-const
// so adapters may keep scratch buffers; implementations are not required to
// be thread-safe.
class SafetyCritic {
 public:
  virtual ~SafetyCritic() = default;
  // Q_safe(x, u) (for twin critics: the minimum).
  virtual double Q(const Eigen::VectorXd& x, const Eigen::VectorXd& u) = 0;
  // pi_safe(x) = argmax_u Q_safe(x, u) (eq. 3.5, second case), written into *u.
  virtual void SafeAction(const Eigen::VectorXd& x, Eigen::VectorXd* u) = 0;
  // V_safe(x) = max_u Q_safe(x, u) = Q_safe(x, pi_safe(x)) (eq. 3.2).
  virtual double V(const Eigen::VectorXd& x) = 0;
  // grad_x V_safe(x), same size as x, written into *g.
  virtual void GradV(const Eigen::VectorXd& x, Eigen::VectorXd* g) = 0;
};

struct FilterResult {
  bool intervened = false;         // the applied action is pi_safe(x)
  bool task_action_nonfinite = false;  // the task action had a NaN/inf (always replaced)
  double q_task = 0.0;             // Q_s(x, u_task); NaN when the task action was not finite
};

// pi_filter of eq. 3.5 over a SafetyCritic with a fixed eps2. Counts
// decisions and interventions. A task action with a non-finite element is
// never passed on: it is replaced by pi_safe(x) and counted both as an
// intervention and as a non-finite replacement.
class QSafetyFilter {
 public:
  // `critic` must outlive the filter. eps2 may be any finite value.
  QSafetyFilter(SafetyCritic* critic, double eps2) : critic_(critic), eps2_(eps2) {}

  // Writes the action to apply into *u_out (resized as needed; may alias
  // neither x nor u_task).
  FilterResult Filter(const Eigen::VectorXd& x, const Eigen::VectorXd& u_task,
                      Eigen::VectorXd* u_out);

  double eps2() const { return eps2_; }
  void set_eps2(double eps2) { eps2_ = eps2; }
  int64_t decisions() const { return decisions_; }
  int64_t interventions() const { return interventions_; }
  int64_t nonfinite_replacements() const { return nonfinite_; }
  void ResetCounters() { decisions_ = interventions_ = nonfinite_ = 0; }

 private:
  SafetyCritic* critic_;
  double eps2_;
  int64_t decisions_ = 0;
  int64_t interventions_ = 0;
  int64_t nonfinite_ = 0;
};

// ---------------------------------------------------------------------------
// Alg. 1.

struct Alg1Options {
  // alpha0: initial step size, in state units per unit of grad V (with
  // normalize_gradient: state units); > 0. Default 0.5.
  double step_size = 0.5;
  // delta: the loop stops when |V(x) - V_prev| <= delta, in units of V; > 0.
  // Default 1e-3.
  double tolerance = 1e-3;
  // Iteration cap per trial (not in Alg. 1: a guard); >= 1. Default 200.
  int max_iterations = 200;
  // Random restarts (trials); eps2 is the maximum over them; >= 1 (the
  // notes ask for >= 20). Default 20.
  int restarts = 20;
  // T_max: a rollout of this length counts as surviving (l = T_max); >= 1.
  // Default 200 (the double integrator's T).
  int t_max = 200;
  // Draws of sample_start per trial before giving up on finding V > 0
  // (rejection sampling of line 1); >= 1. Default 10000.
  int max_start_draws = 10000;
  // Step along grad V / |grad V| instead of grad V (not the thesis; off by
  // default). A zero gradient leaves x unchanged either way.
  bool normalize_gradient = false;
  // Optional box projection of x after each step: empty (default) = none,
  // else both of the state's size with low <= high.
  Eigen::VectorXd state_low;
  Eigen::VectorXd state_high;
  // Seed of the start-state stream handed to sample_start. Default 0.
  uint64_t seed = 0;
  // Take the maximum only over trials that bracketed the boundary (saw both
  // a surviving and a failing rollout); falls back to all trials when none
  // did. Not in the thesis (which maximises over every trial): a trial that
  // never crossed stopped on a plateau of V (|grad V| small, so |V - V_prev|
  // <= delta), not at a boundary. Default false (the thesis).
  bool max_over_bracketed_only = false;
};

// InvalidArgument naming the field.
absl::Status ValidateAlg1Options(const Alg1Options& options);

struct Alg1Trial {
  Eigen::VectorXd start;        // line 1's x (V(start) > 0)
  Eigen::VectorXd final_state;  // x when the loop ended
  double start_value = 0.0;     // V(start)
  double eps2 = 0.0;            // line 21: V(final_state)
  int iterations = 0;           // loop iterations (= rollouts) run
  bool converged = false;       // left the loop by the tolerance test (not the cap)
  double final_step_size = 0.0; // alpha at the end
  int last_length = 0;          // length of the last rollout
  int start_draws = 0;          // sample_start calls needed for V(start) > 0
  bool bracketed = false;       // saw both a surviving and a failing rollout
};

struct Eps2Result {
  double eps2 = 0.0;                // max of trial.eps2 over the selected trials
  int best_trial = -1;              // index of the maximising trial
  double eps2_all = 0.0;            // max over every trial (the thesis's rule)
  int converged_trials = 0;
  int bracketed_trials = 0;
  bool bracketed_only = false;      // eps2 was taken over bracketed trials only
  std::vector<Alg1Trial> trials;    // in order
};

// Length of one rollout of pi_safe from state x: T_max (or more, counted as
// T_max) when it survived, fewer steps when it entered the unsafe set.
using RolloutFn = std::function<absl::StatusOr<int>(const Eigen::VectorXd& x)>;
// A candidate start state (the notes: uniform in the safe box); SearchEps2
// rejects it unless V(x) > 0.
using SampleStartFn = std::function<Eigen::VectorXd(core::RandomStream& rng)>;

// Runs options.restarts trials of Alg. 1 and returns eps2 = the maximum.
// Errors: InvalidArgument (options, or a state/gradient of the wrong size or
// non-finite value), FailedPrecondition when no start with V > 0 was found
// within max_start_draws, and the rollout's own errors (annotated).
absl::StatusOr<Eps2Result> SearchEps2(SafetyCritic& critic, const RolloutFn& rollout,
                                      const SampleStartFn& sample_start,
                                      const Alg1Options& options);

// A SampleStartFn drawing uniformly in the box [low, high] (per element).
SampleStartFn UniformBoxSampler(Eigen::VectorXd low, Eigen::VectorXd high);

}  // namespace cosafe::safety
