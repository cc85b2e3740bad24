// The multi-agent double-integrator world of thesis chapter 2 (§2.3–2.5):
// the environment in which the co-safe ego agent is trained and evaluated.
//
// Agents. N agents move in a square field (20 x 20 m) with the double
// integrator of eq. 2.5, discretised exactly for piecewise-constant
// acceleration (safety::StepDoubleIntegrator): p' = p + v dt + a dt^2 / 2,
// v' = v + a dt, dt = 0.05 s. Every agent i has its own acceleration bound
// a_max_i (AgentSpec::a_max, <= options a_max; all equal to a_max by
// default): its per-axis action box and the braking a_max of its CBF model.
// Agent 0 is the ego: its acceleration is the Env action (Box(2), +-a_max,
// fixed at Create), clipped to its own +-a_max_0 (the clip, including the
// part beyond a_max_0 when a_max_0 < a_max, is reported in the step info).
// With `filter_ego` the ego's action also passes its own CBF-QP (evaluation;
// during training the ego is unfiltered, §2.4.5). Agents 1..N-1 are PD-CBF
// agents (§2.4.5): the PD nominal a_nom = k_p (g - p) - k_d v, scaled down as
// a whole vector until every axis is within +-a_max_i (direction-preserving
// saturation, so a lone agent starting at rest moves on its straight
// start->goal segment), then filtered by the CBF-QP of safety/cbf_qp_filter.h
// with the agent's own model {D_s_i, a_max_i}, box +-a_max_i and decay rate
// alpha_i against every other agent under the constant-velocity assumption
// (eq. 2.2, built into the constraint), each row with share
// `neighbour_responsibility` of the condition against another filtered agent
// (default 1, the thesis; share 1 against an unfiltered ego). The world
// assembles that QP itself (the rows of safety::LinearisedCbfConstraint,
// solved by safety::SolveQp2), because safety::CbfQpFilter fixes its box at
// Create and a_max_i changes per episode; the result is bit-identical to a
// CbfQpFilter with a_box = a_max_i (checked by a test). All agents act on the
// states at step k, then all move simultaneously.
//
// PD gains. k_p = 1 s^-2, k_d = 2.5 s^-1 (over-damped, zeta = 1.25): with
// the saturation the dominant axis behaves as a 1-D PD with |a| <= a_max; for
// the longest border-to-border travel of the field (20 m on the dominant
// axis) a lone agent reaches the 0.5 m goal disc within 201 of 400 steps and
// never passes the goal (checked by a test); peak speed ~5.1 m/s on one axis,
// ~7.3 m/s on the diagonal. Critically damped gains (k_d = 2) overshoot under
// saturation for long travels; k_d = 2.5 is the smallest tested that does not.
// With a per-agent a_max_i in [1, 3] the same holds (goal within 210 steps,
// no overshoot; peak 5.6 m/s on one axis at 3); below about 1 m/s^2 the
// saturated PD overshoots (3.3 m for a_max_i = 0.5 on a 20 m travel).
//
// Domain randomisation (§2.4.4, §2.5.2), per episode from Reset's seed: D_s_i
// uniform in [d_s_min, d_s_max] (default [2, 5] m), alpha_i uniform in
// [alpha_min, alpha_max] (default [0.1, 1]); equal bounds fix the value.
// Heterogeneous braking (beyond the thesis, whose agents share one a_max):
// a_max_i uniform in [a_max_min, a_max_max] (0 = a_max for either bound, so
// by default every agent has a_max), drawn from the separate stream
// core::DeriveSeed(seed, kAMaxStream): the starts, goals, D_s and alpha of a
// seed do not depend on the a_max range (paired comparisons; the homogeneous
// default reproduces the episodes of the single-a_max world bit for bit). Each
// agent starts uniformly on a random side of the field's border and has its
// goal uniformly on the opposite side. A neighbour is resampled until its
// start->goal segment intersects the ego's (with `all_pairs_cross`: every
// earlier agent's), and its start and goal are each more than
// max(D_s_i, D_s_j) from every earlier agent's start and goal respectively
// (so every filter starts inside its safe set and the goals are mutually
// reachable). After `placement_attempts` failures for one agent the whole
// scenario is redrawn, up to `scenario_attempts` times; then the fallback
// "star" layout is used: agent i starts at the border point in direction
// theta_0 + 2 pi i / N from the field centre and its goal is the opposite
// border point, so every segment passes through the centre (all pairs cross).
// ResetToScenario fixes every agent's start, goal, D_s, alpha and a_max
// (tests, evaluation); SampleScenario returns the scenario Reset(seed) would
// use.
//
// Observation (§2.4.1). One frame is
//   ego:        p_x, p_y, v_x, v_y, g_x, g_y, h_e, alpha_e          (8)
//   slot s<m:   p_x, p_y, v_x, v_y, g_x, g_y, h_j, alpha_j, mask    (9 each)
// with the slots holding the m nearest neighbours by ||p_j - p_e||, nearest
// first (ties by agent index); slots beyond the N-1 existing neighbours are
// all zero, mask included. The observation is the last n frames, oldest
// first (the newest frame is the last block); Reset fills every block with
// the first frame. Per thesis-decisions, h_j = PairwiseCbf(j, ego, model_j)
// (how close the ego is to triggering j's filter) and h_e = min_j
// PairwiseCbf(ego, j, model_e) (h_e = obs_h_max when N = 1). Normalisation
// to [0, 1], clipped after scaling: positions and goals x / field_size;
// velocities (v + obs_v_max) / (2 obs_v_max) (default obs_v_max = 8 m/s,
// above the ~7.3 m/s peak speed of a lone PD agent); h
// (h - obs_h_min) / (obs_h_max - obs_h_min) over [-10, 15] (the pairwise h
// of the field spans about [-2 v_rel, sqrt(a_max * 28 m)] = [-15, 7.5] plus
// +v_rel when separating); alpha as is. m defaults to N-1 for N <= 4 and 3
// beyond (thesis-decisions); n = 3.
//
// Reward (§2.4.3) for the transition x_k -> x_{k+1}:
//   r_prog    = lambda_1 (d_k - d_{k+1}), d the ego's distance to its goal;
//   r_safe    = sum_j min(0, h_ej(x_{k+1}) - (1 - alpha_e) h_ej(x_k)) with
//               the ego's own pairwise h_ej = PairwiseCbf(ego, j, model_e);
//   r_co-safe = -1 for each neighbour j whose eq. 2.4 approximation
//               h_j(x_{k+1}) - (1 - alpha_j) h_j(x_k) is below epsilon = 0.1
//               (the two newest h_j values play h_k and h_{k-1} of eq. 2.4).
// r = r_prog + r_safe + r_co-safe with `use_safety_rewards` (curriculum stage
// 2, lambda_1 = 10), r = r_prog without (stage 1, lambda_1 = 1). The terms
// are always computed and exposed in last_step(), together with the ground
// truth of each neighbour's condition, safety::DiscreteCbfCondition(x_j,
// x_ego, model_j, alpha_j, dt, a_j) at x_k with j's applied action (the
// value of j's own constraint, ego at constant velocity), for Fig. 2.3/2.4.
//
// Safety signals (Env info). The ego is unsafe when it is closer to some
// neighbour j than min(D_s_e, D_s_j), the separation both agents require;
// signed_distance = min_j (||p_e - p_j|| - min(D_s_e, D_s_j)) (> 0 safe,
// <= 0 unsafe; cost = 1 when unsafe). With N = 1 it is the field diagonal.
// Episode statistics over all pairs: a pair (i, j) collides when
// ||p_i - p_j|| < max(D_s_i, D_s_j) (the safety distance of either agent is
// breached); min_margin_both measures against min(D_s_i, D_s_j) instead.
// With every agent CBF-filtered (filter_ego, 500 random episodes per row,
// tests/libs/sim/multi_agent_world_slow_test.cc), worst ||dp|| - min(D_s_i,
// D_s_j) / worst ||dp|| - max(D_s_i, D_s_j) / episodes below -5 cm:
//   setting                          responsibility 1     responsibility 0.5
//   2 agents, random D_s, alpha      +0.002 / -1.47 / 0   +0.002 / -1.44 / 0
//   4 agents, random D_s, alpha      -0.44 / -1.22 / 2    -0.48 / -1.33 / 4
//   2 agents, D_s 5, alpha 0.1       -0.147 / = / 51      -0.006 / = / 0
//   2 agents, D_s 5, alpha [0.1, 1]  -0.061 / = / 2       -0.002 / = / 0
//   4 agents, D_s 5, alpha [0.1, 1]  -0.097 / = / 3       -0.010 / = / 0
//   4 agents, random D_s, alpha and
//     a_max_i in [1, 3] (200 ep.)    -0.24 / -1.80 / 3    -0.12 / -1.73 / 2
// (on the same 200 seeds with every a_max_i = 2: -0.44 / -1.22 / 2 and
// -0.48 / -1.33 / 3; mixed braking breaches the larger D_s further and
// makes the slow agents' QPs infeasible 2.6-2.7x as often).
// The larger D_s of a heterogeneous pair is not kept: the conservative
// agent assumes its neighbour moves at constant velocity and cannot
// out-brake one that keeps approaching. With the thesis's filter two
// mutually filtering agents both spend the same allowance (the constant-
// velocity drift is counted twice, safety/cbf_qp_filter.h), which breaches
// even a homogeneous pair's D_s; neighbour_responsibility = 0.5 (each agent
// enforces half of each pairwise condition) removes that for homogeneous
// agents. The 4-agent heterogeneous tail stays: in each such episode a
// larger-D_s agent inside its own D_s cannot recover within the box, its QP
// is infeasible and the shared slack relaxes all its rows, so it pushes
// into a third agent.
//
// Episode end. Truncated after max_steps = 400 steps. Terminated, by
// default (`episode_end` = kAllAgentsReached), once every agent has reached
// its goal disc (||p - g|| < goal_radius = 0.5 m) at least once, or with
// kEgoReached once the ego has. Each agent's first goal step is recorded.
//
// Allocation. Create sizes every buffer; Reset, ResetToScenario and Step
// allocate nothing afterwards (observations are written into caller vectors
// of the right size; the QP rows live in a scratch sized for N-1 neighbours).
#pragma once

#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/safety/cbf_qp_filter.h"
#include "libs/safety/decay_rate_estimator.h"
#include "libs/safety/pairwise_cbf.h"
#include "libs/safety/qp2.h"
#include "libs/sim/env.h"
#include "libs/sim/space.h"

namespace cosafe::sim {

// Where the neighbours' decay rates in the observation come from.
// kKnown: the true alpha_j (the thesis's analysis, §2.4.1).
// kEstimated: the online ridge-regression estimate of eq. 2.1
//   (safety::DecayRateEstimator with MultiAgentWorldOptions::alpha_estimator)
//   from the ego's observed sequence h_j(x_0), h_j(x_1), ... of neighbour j
//   (h_j = PairwiseCbf(j, ego, model_j), the observation's h slot): one
//   estimator per neighbour, reset at every episode start (Reset,
//   ResetToScenario, SetState), fed h_j(x_0) at the start and h_j(x_{k+1})
//   after every step, so the frame of x_{k+1} holds the estimate from the
//   pairs (h_j(x_i), h_j(x_{i+1})), i <= k, with the residual of alpha_fit;
//   before the first pair (the first frame) it is the prior
//   alpha_estimator.prior_alpha. Only the
//   observation changes: r_co-safe and the Fig. 2.3/2.4 diagnostics keep
//   the true alpha_j (the simulator's reward), and observed_alpha() exposes
//   the estimates so an evaluation can report their error.
enum class AlphaSource { kKnown, kEstimated };

// The residual of the kEstimated fit.
//   kAbsolute: eq. 2.1 as written, residual h_{k+1} - (1 - alpha) h_k, so a
//     pair weighs h_k^2. A neighbour's constraint becomes active only when
//     h_j is already small (h_j decreases roughly linearly on approach until
//     alpha_j h_j reaches the decrement, then geometrically), so the active
//     pairs, the only ones that identify alpha_j, carry almost no weight:
//     on the tests' crossing (alpha_j = 0.5, rho = 0.9) the estimate stays
//     ~0.06.
//   kRelative: the residual divided by h_k, (h_{k+1} / h_k) - (1 - alpha),
//     i.e. the estimator is fed the pair (1, h_{k+1} / h_k): every pair weighs
//     the same; pairs with |h_k| < alpha_fit_min_abs_h (ratio undefined) are
//     skipped. With forgetting, the estimate approaches alpha_j within a few
//     active steps when the ego moves at constant velocity (j's model):
//     worst error after 10 binding steps 0.0012 / 0.0049 / 0.078 for
//     alpha_j = 0.2 / 0.5 / 0.8 on the tests' crossing.
// Either fit needs the ego to move as j's filter assumes (constant
// velocity, eq. 2.2): an accelerating ego adds a_e dt to the observed
// decrement of h_j every step, h_j settles where alpha_j h_j balances it,
// and a fit without an intercept then reads alpha_hat ~ 0 (measured with the
// PD ego on the tests' crossing: mean error -0.16 / -0.46 / -0.74 for
// alpha_j = 0.2 / 0.5 / 0.8 while j's row is binding).
enum class AlphaFit { kAbsolute, kRelative };

// When an episode terminates (before truncation at max_steps).
enum class EpisodeEnd {
  kAllAgentsReached,  // every agent has reached its goal disc at least once
  kEgoReached,        // the ego has reached its goal disc
};

struct MultiAgentWorldOptions {
  // N, agents including the ego (agent 0), 1..61; default 2.
  int num_agents = 2;
  // Side of the square field [0, L]^2, m, > 0; default 20.
  double field_size = 20.0;
  // Control period, s, > 0; default 0.05.
  double dt = 0.05;
  // T, steps before truncation, >= 1; default 400.
  int max_steps = 400;
  // The ego's action space Box(+-a_max) and the largest per-agent bound
  // a_max_i (per-axis acceleration bound and CBF braking a_max), m/s^2, > 0;
  // default 2.
  double a_max = 2.0;
  // Range of the random per-agent a_max_i, m/s^2: each >= 0, 0 = a_max; the
  // resolved bounds satisfy a_max_min <= a_max_max <= a_max (equal fixes the
  // value). Default 0, 0: every agent a_max (homogeneous, the thesis). For a
  // heterogeneous range set a_max to its upper end so that the ego's action
  // space covers every draw.
  double a_max_min = 0.0;
  double a_max_max = 0.0;
  // PD position gain, 1/s^2, > 0; default 1.
  double k_p = 1.0;
  // PD velocity gain, 1/s, > 0; default 2.5.
  double k_d = 2.5;
  // Goal disc radius, m, > 0; default 0.5.
  double goal_radius = 0.5;
  // Range of the random D_s, m: 0 < d_s_min <= d_s_max (equal fixes it); default [2, 5].
  double d_s_min = 2.0;
  double d_s_max = 5.0;
  // Range of the random alpha, within [0, 1], alpha_min <= alpha_max; default [0.1, 1].
  double alpha_min = 0.1;
  double alpha_max = 1.0;
  // Pass the ego's action through its own CBF-QP; default false (training).
  bool filter_ego = false;
  // Random placement: every pair's segments cross, not only with the ego's; default false.
  bool all_pairs_cross = false;
  // Draws per agent before the scenario is redrawn, >= 1; default 200.
  int placement_attempts = 200;
  // Scenario redraws before the star fallback, >= 1; default 20.
  int scenario_attempts = 20;
  // m, neighbour slots in a frame, 0..N-1, or -1 for N-1 (N <= 4) else 3; default -1.
  int num_observed = -1;
  // n, stacked frames, >= 1; default 3.
  int frame_stack = 3;
  // Speed mapped to the ends of [0, 1], m/s, > 0; default 8.
  double obs_v_max = 8.0;
  // h range mapped to [0, 1] (clipped), obs_h_min < obs_h_max; default [-10, 15].
  double obs_h_min = -10.0;
  double obs_h_max = 15.0;
  // lambda_1 of r_prog, 1/m, finite; default 1 (curriculum stage 2 uses 10).
  double lambda_progress = 1.0;
  // Add r_safe and r_co-safe to the reward; default true (stage 1: false).
  bool use_safety_rewards = true;
  // epsilon of r_co-safe, finite; default 0.1.
  double co_safe_epsilon = 0.1;
  // Termination rule; default kAllAgentsReached.
  EpisodeEnd episode_end = EpisodeEnd::kAllAgentsReached;
  // Source of the observed alpha_j; default kKnown.
  AlphaSource alpha_source = AlphaSource::kKnown;
  // The eq. 2.1 estimator of kEstimated (unused with kKnown); errors name
  // "alpha_estimator.<field>". Defaults: prior_alpha 0.5 (the middle of the
  // default alpha range [0.1, 1]; the observed alpha until the first pair),
  // ridge 1e-3 (in the units of the fed pairs: negligible after one pair, so
  // the estimate is data-driven from the first pair on), forgetting 0.7 (an
  // effective window of ~3 pairs: eq. 2.1 identifies alpha_j only while j's
  // constraint w.r.t. the ego is active, a few tens of steps of an
  // encounter; with rho = 1 or 0.9 the many inactive steps of the approach,
  // which bias the fit toward 0, dominate it: on the tests' crossing with a
  // constant-velocity ego and alpha_j = 0.5, the worst error after 10 active
  // steps is 0.15 with rho = 0.9 and 0.005 with rho = 0.7, kRelative).
  safety::DecayRateEstimatorOptions alpha_estimator = {.ridge = 1e-3, .prior_alpha = 0.5,
                                                       .forgetting = 0.7};
  // Residual of the kEstimated fit; default kRelative (kAbsolute is eq. 2.1
  // as written, which does not identify alpha_j here, see AlphaFit).
  AlphaFit alpha_fit = AlphaFit::kRelative;
  // kRelative: pairs with |h_k| below this are skipped, > 0; default 1e-4
  // (below it the QP's linearisation residual makes the ratio noisy:
  // measured worst error after 10 binding steps 0.031 for alpha_j = 0.5 with
  // 1e-6, 0.005 with 1e-4).
  double alpha_fit_min_abs_h = 1e-4;
  // CBF-QP relaxation penalty on the slack, > 0; default 1e6.
  double slack_weight = 1e6;
  // Share of each pairwise CBF condition a filtered agent enforces against
  // another filtered agent (safety::CbfQpFilterOptions::responsibility), in
  // (0, 1]; 1 = the thesis's constant-velocity filter (eq. 2.2), 0.5 =
  // reciprocal sharing. Applies to the neighbours' filters and, with
  // filter_ego, the ego's; a neighbour's row against an unfiltered ego keeps
  // share 1 (the ego does not enforce the rest). Default 1.
  double neighbour_responsibility = 1.0;
};

// One agent's episode set-up.
struct AgentSpec {
  Eigen::Vector2d start = Eigen::Vector2d::Zero();     // initial position, m, inside the field
  Eigen::Vector2d goal = Eigen::Vector2d::Zero();      // goal position, m, inside the field
  Eigen::Vector2d velocity = Eigen::Vector2d::Zero();  // initial velocity, m/s, finite
  double d_s = 2.0;                                    // safety distance D_s, m, > 0
  double alpha = 0.5;                                  // CBF decay rate, in [0, 1]
  // Per-axis acceleration bound and CBF braking a_max_i, m/s^2, in
  // (0, options a_max]; the default 2 is the default options a_max, so a
  // hand-built scenario for a world with another a_max must set it.
  double a_max = 2.0;
};

// Every agent's set-up, agent 0 (the ego) first.
struct Scenario {
  std::vector<AgentSpec> agents;
};

// The per-step terms behind the reward and the constraint values of Fig.
// 2.3/2.4. Per-neighbour vectors have N-1 entries; entry j-1 is agent j.
struct MultiAgentStepDiagnostics {
  double r_prog = 0.0;     // lambda_1 (d_k - d_{k+1})
  double r_safe = 0.0;     // sum_j min(0, ego_condition[j])
  double r_co_safe = 0.0;  // -(number of j with cbf_condition_approx[j] < epsilon)
  // PairwiseCbf(ego, j, model_e) at x_{k+1}.
  std::vector<double> h_ego;
  // PairwiseCbf(j, ego, model_j) at x_{k+1}.
  std::vector<double> h_neighbour;
  // h_ego(x_{k+1}) - (1 - alpha_e) h_ego(x_k).
  std::vector<double> ego_condition;
  // DiscreteCbfCondition(j, ego, model_j, alpha_j, dt, a_j) at x_k (ground truth).
  std::vector<double> cbf_condition_true;
  // Eq. 2.4: h_neighbour(x_{k+1}) - (1 - alpha_j) h_neighbour(x_k).
  std::vector<double> cbf_condition_approx;
  // N entries: 1 when agent i's QP was feasible (or i is the unfiltered ego).
  std::vector<uint8_t> qp_feasible;
};

// Safety statistics over all pairs since the episode began (x_0 included).
struct MultiAgentSafetyStats {
  static constexpr double kInf = std::numeric_limits<double>::infinity();
  int64_t collision_pair_steps = 0;  // (pair, state) counts with ||dp|| < max(D_s_i, D_s_j)
  int64_t collision_events = 0;      // times a pair entered that set
  int64_t ego_unsafe_steps = 0;      // steps whose info.unsafe was true
  double min_separation = kInf;      // min ||p_i - p_j||, m
  double min_margin = kInf;          // min ||dp|| - max(D_s_i, D_s_j), m
  double min_relative_margin = kInf; // min of that margin / max(D_s_i, D_s_j)
  double min_margin_both = kInf;     // min ||dp|| - min(D_s_i, D_s_j), m
  double min_relative_margin_both = kInf;  // min of that margin / min(D_s_i, D_s_j)
};

// A solo run (one agent alone in the field): the reference path for DTW.
struct SoloTrajectory {
  std::vector<Eigen::Vector2d> positions;  // x_0 .. x_end, m
  int goal_step = -1;                      // first step in the goal disc, -1 if never
};

// Maps the ego's observation to its action (a 2-vector).
using EgoPolicy = std::function<Eigen::VectorXd(const Eigen::VectorXd& observation)>;

class MultiAgentWorld final : public Env {
 public:
  static constexpr int kEgoFeatures = 8;        // floats of the ego block of a frame
  static constexpr int kNeighbourFeatures = 9;  // floats of one neighbour slot (mask last)
  // Stream id of the per-agent a_max draws (core::DeriveSeed(seed, id)).
  static constexpr uint64_t kAMaxStream = 0x616d6178;  // "amax"

  // InvalidArgument naming the field for bad options.
  static absl::StatusOr<std::unique_ptr<MultiAgentWorld>> Create(
      const MultiAgentWorldOptions& options);

  // Runs agent `agent` of `scenario` alone (no other agents) from its start
  // until the episode ends under `options` (goal reached or max_steps). The
  // world keeps the m-slot observation of `options` (all slots padded) so a
  // policy trained for N agents can drive the ego; agent 0 follows
  // `ego_policy` (PD when empty), every other agent its PD controller.
  static absl::StatusOr<SoloTrajectory> SimulateSolo(const MultiAgentWorldOptions& options,
                                                     const Scenario& scenario, int agent,
                                                     const EgoPolicy& ego_policy = nullptr);

  // Env interface.
  using Env::Reset;
  std::string name() const override { return "multi_agent_world"; }
  const Space& observation_space() const override { return observation_space_; }
  const Space& action_space() const override { return action_space_; }
  // Draws the episode's scenario from `seed` (see SampleScenario) and resets.
  absl::Status Reset(uint64_t seed, Eigen::VectorXd* observation) override;
  absl::Status Step(const Eigen::VectorXd& action, StepResult* result) override;
  // (p_x, p_y, v_x, v_y) per agent, agent 0 first: 4N values.
  Eigen::VectorXd State() const override;
  // Keeps the scenario's goals, D_s, alpha and a_max; FailedPrecondition before
  // the first reset.
  absl::Status SetState(const Eigen::VectorXd& state, Eigen::VectorXd* observation) override;

  // Starts an episode from a fixed scenario (N agents, starts and goals in
  // the field, d_s > 0, alpha in [0, 1], a_max in (0, options a_max]);
  // InvalidArgument names the field.
  absl::Status ResetToScenario(const Scenario& scenario, Eigen::VectorXd* observation);
  // The randomised scenario Reset(seed) uses.
  Scenario SampleScenario(uint64_t seed) const;

  // The direction-preserving saturated PD nominal of agent i at the current
  // state (the PD-CBF agents' a_nom; also a baseline ego action).
  Eigen::Vector2d PdNominal(int agent) const;

  const MultiAgentWorldOptions& options() const { return options_; }
  int num_agents() const { return options_.num_agents; }
  int num_observed() const { return num_observed_; }
  int frame_dim() const { return frame_dim_; }
  int observation_dim() const { return frame_dim_ * options_.frame_stack; }
  // Steps taken in the current episode.
  int step_count() const { return step_; }
  bool episode_over() const { return done_; }
  const Scenario& scenario() const { return scenario_; }
  const safety::AgentState2D& agent_state(int i) const { return states_[Index(i)]; }
  // The acceleration agent i applied in the last step (after clip/filter).
  const Eigen::Vector2d& applied_action(int i) const { return applied_[Index(i)]; }
  // First step at which agent i was in its goal disc (0 at reset), or -1.
  int goal_step(int i) const { return goal_step_[Index(i)]; }
  // Agent i's positions x_0 .. x_{step_count()}.
  std::span<const Eigen::Vector2d> trajectory(int i) const { return trajectories_[Index(i)]; }
  const MultiAgentStepDiagnostics& last_step() const { return diagnostics_; }
  // The alpha_j of the newest observation frame, entry j-1 for agent j
  // (N-1 entries): the true alpha_j with kKnown, the eq. 2.1 estimate with
  // kEstimated (unclipped, but the estimator keeps it in [0, 1]).
  std::span<const double> observed_alpha() const { return observed_alpha_; }
  const MultiAgentSafetyStats& safety_stats() const { return stats_; }

 private:
  MultiAgentWorld(const MultiAgentWorldOptions& options, int num_observed);
  static absl::StatusOr<std::unique_ptr<MultiAgentWorld>> CreateImpl(
      const MultiAgentWorldOptions& options, bool allow_padded_slots);
  static size_t Index(int i) { return static_cast<size_t>(i); }

  void SampleScenarioInto(uint64_t seed, Scenario* scenario) const;
  // Agent i's CBF-QP (model models_[i], box +-a_max_i) against others_,
  // the row against others_[k] with share shares[k].
  safety::Qp2Solution FilterAgent(size_t i, const Eigen::Vector2d& a_nom,
                                  std::span<const double> shares);
  absl::Status ValidateScenario(const Scenario& scenario) const;
  // Restarts the clock at the current states_ (scenario_ already set).
  void BeginEpisode(Eigen::VectorXd* observation);
  // Pairwise h values of the ego at the current states into h_ego_now_ and
  // h_neighbour_now_.
  void ComputeEgoCbfs();
  void UpdateSafetyStats();
  void UpdateGoals();
  // Sets observed_alpha_ from the truth or, with kEstimated, the estimators
  // after feeding them the pair (h_previous_, h_neighbour_now_); `first`
  // (episode start) resets them instead.
  void UpdateObservedAlpha(bool first);
  // Builds the newest frame from the current state into frame_.
  void BuildFrame();
  double SignedDistance() const;

  MultiAgentWorldOptions options_;
  int num_observed_ = 0;
  int frame_dim_ = 0;
  Space observation_space_;
  Space action_space_;
  double a_max_min_ = 0.0;  // resolved range of the a_max_i draws
  double a_max_max_ = 0.0;

  bool has_scenario_ = false;
  bool done_ = true;
  int step_ = 0;
  Scenario scenario_;
  Scenario sample_scratch_;
  std::vector<safety::AgentState2D> states_;
  std::vector<safety::AgentState2D> others_;  // scratch: all agents but one
  std::vector<double> shares_;  // per-row responsibility of a neighbour, ego row first
  std::vector<double> ego_shares_;  // the filtered ego's rows: all neighbour_responsibility
  std::vector<safety::HalfPlane> rows_;  // scratch: the CBF rows of one agent's QP
  std::vector<safety::SafetyModel> models_;
  std::vector<Eigen::Vector2d> applied_;
  std::vector<int> goal_step_;
  int goals_reached_ = 0;
  std::vector<std::vector<Eigen::Vector2d>> trajectories_;
  std::vector<double> h_ego_now_;        // PairwiseCbf(ego, j, model_e), entry j-1
  std::vector<double> h_neighbour_now_;  // PairwiseCbf(j, ego, model_j), entry j-1
  std::vector<safety::DecayRateEstimator> alpha_estimators_;  // kEstimated, entry j-1
  std::vector<double> observed_alpha_;   // alpha_j of the newest frame, entry j-1
  std::vector<double> h_previous_;       // kEstimated: h_j of the previous frame, entry j-1
  std::vector<uint8_t> pair_colliding_;  // N x N, upper triangle used
  std::vector<std::pair<double, int>> nearest_;  // scratch: (squared distance, agent)
  MultiAgentStepDiagnostics diagnostics_;
  MultiAgentSafetyStats stats_;
  double goal_distance_ = 0.0;           // the ego's d_k
  Eigen::VectorXd frame_;                // newest frame
  Eigen::VectorXd stack_;                // n frames, oldest first
  Eigen::Vector2d ego_action_scratch_ = Eigen::Vector2d::Zero();
};

}  // namespace cosafe::sim
