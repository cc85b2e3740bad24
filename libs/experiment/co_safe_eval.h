// The evaluation of thesis chapter 2 (§2.5.1): the co-safe ego (agent 0)
// against a baseline ego in the multi-agent double-integrator world
// (sim::MultiAgentWorld), by Dynamic Time Warping against each agent's solo
// path and by time of completion, over random trials (Figs. 2.8 and 2.10:
// 20 trials, random starts/goals, D_s and alpha).
//
// One trial. The world is reset to the trial's scenario; agent 0 follows the
// caller's `ego` policy (an empty policy = the ego's own saturated PD nominal,
// MultiAgentWorld::PdNominal(0), a deterministic goal-reaching ego without a
// network) and its action passes its own CBF-QP (filter_ego is forced true:
// thesis-decisions "Evaluation", both ego variants are equally filtered);
// agents 1..N-1 are the world's PD-CBF agents. episode_end is forced to
// kAllAgentsReached so that every agent's time of completion is measured; the
// trial ends when every agent has reached its goal or after max_steps.
//
// Metrics, per agent i:
// - solo path: agent i alone in the field from its start (SimulateSolo with
//   the evaluation options; the others with their PD controller, agent 0 per
//   `ego_solo`); it ends at the first goal step (or after max_steps). The
//   ego's solo path is by default its PD nominal's (EgoSoloReference::kPd):
//   the straight start -> goal path the ego would take alone. A trained PPO
//   ego has never seen an empty neighbour slot (training always has N - 1
//   neighbours), and alone, with zero-padded masked slots, it leaves the
//   field (measured: x ~ -100 m on the 2-agent quick run), which would make
//   the ego's DTW meaningless; kPolicy keeps the policy's own solo run.
// - DTW (metrics::Dtw: Euclidean point cost, sum along the optimal warping
//   path, no band, metres) of the joint path against the solo path. With
//   `dtw_until_goal` (default) the joint path is cut at its first goal step
//   (x_0 .. x_goal_step), like the solo path: after reaching its goal an
//   agent waits at the goal until the others finish, and those points would
//   otherwise add ~0.5 m each (the distance to the solo path's last point,
//   just inside the goal disc) for as long as the slowest agent takes,
//   charging a fast agent for the others' delays. An agent that never
//   reaches its goal contributes its whole joint path. DTW is NaN without
//   `solo_reference`.
// - time of completion (metrics/time_of_completion.h): the first step k with
//   ||p_k - g|| < goal_radius (0.5 m, thesis-decisions), times dt; an agent
//   that never reaches its goal counts the horizon max_steps * dt (the rule
//   of docs/RESULTS.md for totals), with reached = 0.
// Totals are sums over agents (thesis-decisions: "summed over agents for the
// total"). Safety is the world's MultiAgentSafetyStats over all pairs: a
// collision event is a pair entering ||dp|| < max(D_s_i, D_s_j); with
// random heterogeneous D_s these do occur even with every agent filtered
// (multi_agent_world.h's table: the larger D_s of a pair is not kept), while
// min(D_s_i, D_s_j) is kept to within a few cm (min_margin_both).
//
// Aggregates over trials: per-agent means, the mean and SAMPLE std
// (metrics::MeanAndStd, n - 1; 0 for one trial) of the totals, summed
// collision events, worst (smallest) separation and margins, and the
// fraction of trials in which every agent reached its goal. The thesis's
// reductions (64.1 % DTW, 24.1 % ToC with 2 agents; 44.7 % and 28.4 % with 4)
// are 100 (baseline - co-safe) / baseline of the mean totals (CompareCoSafe).
//
// Deterministic: the same options and a deterministic policy give a
// bit-identical result (no randomness beyond SampleScenario(seed + k)).
#pragma once

#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/sim/multi_agent_world.h"

namespace cosafe::experiment {

// The thesis's reductions of the mean totals (§2.5.2, Figs. 2.8 and 2.10).
inline constexpr double kThesisDtwReduction2Agents = 64.1;  // %
inline constexpr double kThesisTocReduction2Agents = 24.1;  // %
inline constexpr double kThesisDtwReduction4Agents = 44.7;  // %
inline constexpr double kThesisTocReduction4Agents = 28.4;  // %

// The thesis's reductions for N agents: the constants above for 2 (Fig.
// 2.8) and 4 (Fig. 2.10); nullopt otherwise ("beyond the thesis").
struct CoSafeThesisReduction {
  double dtw_percent = 0, toc_percent = 0;
  const char* figure = "";  // "Fig. 2.8" / "Fig. 2.10"
};
std::optional<CoSafeThesisReduction> ThesisReduction(int num_agents);

// Which path is the ego's DTW reference (see the file comment).
enum class EgoSoloReference {
  kPd,      // the ego's saturated PD nominal alone (its straight path)
  kPolicy,  // the evaluated ego policy alone (masked neighbour slots)
};

struct CoSafeEvalOptions {
  // The evaluation world (valid MultiAgentWorldOptions); filter_ego is forced
  // true and episode_end kAllAgentsReached (see above).
  sim::MultiAgentWorldOptions world;
  // Random trials, >= 1; default 20 (Figs. 2.8, 2.10).
  int trials = 20;
  // Trial k uses the scenario SampleScenario(seed + k); default 1000.
  uint64_t seed = 1000;
  // Compute each agent's solo path (needed for DTW); default true.
  bool solo_reference = true;
  // Cut the joint path at its first goal step for DTW (see above); default true.
  bool dtw_until_goal = true;
  // The ego's solo reference path (see above); default kPd.
  EgoSoloReference ego_solo = EgoSoloReference::kPd;
};

// InvalidArgument naming the field ("CoSafeEvalOptions.trials",
// "CoSafeEvalOptions.world: ..." for the world's own fields).
absl::Status ValidateCoSafeEvalOptions(const CoSafeEvalOptions& o);

struct CoSafeTrial {
  uint64_t scenario_seed = 0;  // seed + k (EvaluateCoSafe); 0 for given scenarios
  sim::Scenario scenario;
  // Per agent, positions x_0 .. x_steps with every agent present.
  std::vector<std::vector<Eigen::Vector2d>> joint;
  // Per agent, positions alone in the world (empty without solo_reference).
  std::vector<std::vector<Eigen::Vector2d>> solo;
  std::vector<double> dtw;    // per agent DTW(joint, solo), m (NaN without solo_reference)
  std::vector<double> toc_s;  // per agent time of completion, s (max_steps * dt if never reached)
  std::vector<uint8_t> reached;           // per agent: 1 if it reached its goal
  std::vector<int> goal_step;             // per agent first goal step, -1 if never
  std::vector<int> solo_goal_step;        // per agent first goal step alone (-1 never or no solo)
  double total_dtw = 0, total_toc_s = 0;  // sums over agents
  int64_t collision_events = 0;           // MultiAgentSafetyStats::collision_events
  double min_separation = 0;              // min ||p_i - p_j|| over pairs and steps, m
  double min_margin = 0;                  // min ||dp|| - max(D_s_i, D_s_j), m
  double min_margin_both = 0;             // min ||dp|| - min(D_s_i, D_s_j), m
  int steps = 0;                          // steps of the joint episode
};

struct CoSafeEvalResult {
  std::vector<CoSafeTrial> trials;
  std::vector<double> mean_dtw, mean_toc_s;  // per agent over trials
  double mean_total_dtw = 0, std_total_dtw = 0, mean_total_toc_s = 0, std_total_toc_s = 0;
  int64_t collision_events = 0;               // summed over trials
  double min_separation = 0, min_margin = 0;  // worst over trials
  double min_margin_both = 0;                 // worst over trials
  double success_rate = 0;  // fraction of trials where every agent reached its goal
};

// Runs options.trials trials with `ego` driving agent 0 (an empty `ego` = the
// PD nominal ego); trial k uses SampleScenario(options.seed + k) of the
// evaluation world. InvalidArgument for bad options or a policy whose action
// is not 2 finite values ("trial[k]: step s: ...").
absl::StatusOr<CoSafeEvalResult> EvaluateCoSafe(const CoSafeEvalOptions& options,
                                                const sim::EgoPolicy& ego);

// The same on given scenarios (options.trials and options.seed are ignored;
// scenario_seed is 0). InvalidArgument when `scenarios` is empty or a
// scenario is invalid for the world ("scenarios[k]: ...").
absl::StatusOr<CoSafeEvalResult> EvaluateCoSafeScenarios(
    const CoSafeEvalOptions& options, const std::vector<sim::Scenario>& scenarios,
    const sim::EgoPolicy& ego);

struct CoSafeComparison {
  // 100 (baseline - co-safe) / baseline of mean_total_dtw and
  // mean_total_toc_s; NaN when the baseline total is 0 or not finite.
  double dtw_reduction_percent = 0, toc_reduction_percent = 0;
};
CoSafeComparison CompareCoSafe(const CoSafeEvalResult& baseline, const CoSafeEvalResult& co_safe);

// A Markdown section: "### title", then a table with one row per agent
// (mean DTW and ToC of baseline and co-safe, reduction %), a "total" row
// (mean ± sample std), a "thesis" row with thesis_dtw_percent /
// thesis_toc_percent (omitted when both are NaN; a NaN entry prints "—"),
// and a second table with trials, success rate, collision events, minimum
// separation and margins of both.
std::string CoSafeTableMarkdown(
    const std::string& title, const CoSafeEvalResult& baseline, const CoSafeEvalResult& co_safe,
    double thesis_dtw_percent = std::numeric_limits<double>::quiet_NaN(),
    double thesis_toc_percent = std::numeric_limits<double>::quiet_NaN());

}  // namespace cosafe::experiment
