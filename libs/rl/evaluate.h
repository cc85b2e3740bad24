// Deterministic (or stochastic) evaluation of an Algorithm's policy on fresh
// environments, with the same episode definitions as the trainer's
// EpisodeTracker (algorithm.h).
//
// Episodes run one after another on ONE environment built by the factory;
// episode k is reset with seed core::DeriveSeed(options.seed, k), so a seed
// fixes every start state independently of the training run. An episode
// ends when the environment terminates or truncates (every cosafe env has
// a time limit); max_episode_steps is only a guard against a broken env.
//
// Definitions (per episode):
//   return       undiscounted sum of rewards
//   cost         sum of info.cost
//   success      info.goal_reached on the LAST step of the episode (the
//                agent is at the goal when the episode ends, not merely
//                passed through it)
//   safe         no step had info.unsafe
#pragma once

#include <cstdint>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "libs/rl/algorithm.h"
#include "libs/sim/env.h"

namespace cosafe::rl {

struct EvalOptions {
  int episodes = 10;                   // >= 1; default 10
  uint64_t seed = 0;                   // start-state seed stream; default 0
  bool deterministic = true;           // act with the policy's mode; default true
  int64_t max_episode_steps = 1000000; // guard, >= 1; default 1e6
};

struct EvalResult {
  int episodes = 0;
  double mean_return = 0.0;
  double std_return = 0.0;    // population std over episodes
  double success_rate = 0.0;  // fraction of episodes with success (see above)
  double safety_rate = 0.0;   // fraction of episodes without an unsafe step
  double mean_cost = 0.0;
  double mean_length = 0.0;
  std::vector<EpisodeRecord> records;      // per episode
  std::vector<Eigen::VectorXd> initial_states;  // env.State() after each Reset
  std::vector<Eigen::VectorXd> final_states;    // env.State() at each episode's end
};

// InvalidArgument for bad options or an empty factory; errors of the env
// or of Act are passed through, annotated with the episode index.
absl::StatusOr<EvalResult> Evaluate(Algorithm& algorithm, const sim::EnvFactory& factory,
                                    const EvalOptions& options);

}  // namespace cosafe::rl
