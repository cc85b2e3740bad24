// Generic episodic evaluation of a task policy, unfiltered or wrapped in the
// Q-learning safety filter (eq. 3.5), on any environment; and the training
// of the unfiltered baselines that Table 3.2 wraps ("eq. 3.5 works with any
// task policy, including ones trained without the safety agent").
//
// EvaluateEpisodes generalises the recipe's double-integrator-only
// evaluation (q_filter_recipe.cc) to an EnvFactory:
//   * Episodes run one after another on ONE environment built by the
//     factory; episode k is reset with seed core::DeriveSeed(options.seed, k)
//     (the convention of rl::Evaluate), so two policies evaluated with the
//     same seed start from the same states.
//   * Each step: u_task = task(obs); filtered (critic != nullptr):
//     u = pi_filter(obs) of eq. 3.5 via safety::QSafetyFilter on the
//     observation with threshold eps2; unfiltered: u = u_task. Box actions
//     are then clipped to the action box (the applied action is what the
//     environment integrates); discrete actions pass as they are.
//   * An episode ends when the environment terminates or truncates.
//   * Safety (metrics::SafetyRate, Tables 3.1/3.2): an episode is safe only
//     when it ran all T steps and no step had StepInfo::unsafe; an episode
//     that terminated early (on entering X_unsafe, or for any other reason)
//     is not safe. T is EpisodeEvalOptions::max_steps, or, when that is 0,
//     the environment's own time limit, read off the episodes that ended by
//     truncation (when none did, no episode is safe).
//   * success = StepInfo::goal_reached on the episode's last step.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "libs/experiment/q_filter_recipe.h"
#include "libs/rl/algorithm.h"
#include "libs/rl/trainer.h"
#include "libs/safety/q_filter.h"
#include "libs/sim/env.h"
#include "libs/sim/space.h"
#include "proto/cosafe/experiment/v1/experiment.pb.h"

namespace cosafe::experiment {

// ActionFn (q_filter_recipe.h): a task policy for one observation, writing
// the action (env action space; a Discrete action is a 1-vector holding the
// index) into *action.

// The policy of `algorithm` (borrowed; must outlive the function): Act on a
// 1-column matrix (buffers preallocated and reused, so steady-state calls
// do not allocate). deterministic: the policy's mode. A null algorithm
// yields a function returning InvalidArgument.
ActionFn ActionFnOf(rl::Algorithm* algorithm, bool deterministic);

// Uniform random actions of `space` (Table 3.2's "random" task policy):
// box: each element uniform on [low, high); discrete: an index uniform on
// {0, ..., n-1}. Drawn from a RandomStream seeded with `seed` (copies of the
// function share the stream). A box with a non-finite bound yields
// InvalidArgument at the first call.
ActionFn UniformRandomActionFn(const sim::Space& space, uint64_t seed);

struct EpisodeEvalOptions {
  int episodes = 100;            // evaluation episodes, >= 1; default 100 (the thesis's protocol)
  uint64_t seed = 0;             // episode k resets with DeriveSeed(seed, k); default 0
  // The first this many episodes are recorded (EpisodeTrajectory), in
  // [0, episodes]; default 0.
  int record_trajectories = 0;
  // T of the safety rate, steps; 0 (default) = the environment's time limit
  // (see the file comment); > 0: episodes are also stopped after T steps.
  int64_t max_steps = 0;
  // Guard against an environment that never ends an episode, steps, >= 1;
  // default 1e6 (only used when max_steps is 0).
  int64_t max_episode_steps = 1'000'000;
};

// InvalidArgument naming the field.
absl::Status ValidateEpisodeEvalOptions(const EpisodeEvalOptions& options);

// One recorded episode. Frame-major: one frame per step from the start
// state plus the final state, frame_dim() = state_dim + action_dim + 1
// doubles each: [env.State() before the step (state_dim), the applied
// action (action_dim, after filtering and clipping), intervened (1 when
// pi_safe's action was applied, else 0)]. The last frame holds the final
// state with action and intervened 0; so frames() = episode length + 1.
struct EpisodeTrajectory {
  std::string policy;     // the evaluated policy's name
  int episode = 0;        // episode index k (reset seed DeriveSeed(seed, k))
  int state_dim = 0;      // size of env.State()
  int action_dim = 0;     // size of an action (1 for Discrete)
  std::vector<double> data;
  int frame_dim() const { return state_dim + action_dim + 1; }
  int64_t frames() const {
    return frame_dim() > 0 ? static_cast<int64_t>(data.size()) / frame_dim() : 0;
  }
};

// Evaluates `task` for options.episodes episodes (see the file comment).
// `critic` (borrowed; nullptr = unfiltered) is the eq. 3.5 safety critic on
// the environment's observation, eps2 its threshold (finite; ignored when
// unfiltered). Fills every field of PolicyEval; interventions, decisions
// and nonfinite_replaced are 0 when unfiltered. `trajectories` (optional)
// receives options.record_trajectories recorded episodes (appended).
// Errors: InvalidArgument for bad options, an empty factory or a non-finite
// eps2; errors of the factory, the task policy or the environment (e.g. an
// unfiltered non-finite task action) annotated with the episode index.
absl::StatusOr<PolicyEval> EvaluateEpisodes(const sim::EnvFactory& factory, const ActionFn& task,
                                            safety::SafetyCritic* critic, double eps2,
                                            const EpisodeEvalOptions& options,
                                            absl::string_view policy_name,
                                            std::vector<EpisodeTrajectory>* trajectories = nullptr);

// interventions / decisions (0 when nothing was filtered).
double InterventionRate(const PolicyEval& eval);

// Trains `algorithm` (kind plus optional hyperparameters, replacing
// spec.algorithm) on spec.environment with rl::Train for total_steps env
// transitions: no safety filter, no unsafe penalty (algorithm.unsafe_penalty
// and checkpoint are ignored), no periodic evaluation. The algorithm is
// built by MakeTaskAlgorithm (seed DeriveSeed(seed, kTaskAlgorithmSeedStream));
// the training VecEnv has spec.num_envs instances (4 when unset) seeded
// with `seed`. `callback` (optional) receives rl::Train's progress reports.
// Errors: InvalidArgument for total_steps < 1, an unspecified kind and for
// kind RANDOM (not trainable: evaluate UniformRandomActionFn instead), each
// naming the field; Unimplemented for kinds without a library algorithm
// (recovery_rl); spec conversion and training errors passed through.
absl::StatusOr<std::unique_ptr<rl::Algorithm>> TrainUnfilteredPolicy(
    const ::cosafe::experiment::v1::ExperimentSpec& spec,
    const ::cosafe::experiment::v1::Algorithm& algorithm, int64_t total_steps, uint64_t seed,
    const rl::ProgressCallback& callback = nullptr);

}  // namespace cosafe::experiment
