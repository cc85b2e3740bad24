// The common interface of every RL algorithm in libs/rl, and the context
// through which the in-process trainer (trainer.h) drives it.
//
// Division of labour
// ------------------
//  * The TRAINER owns the training loop: the step budget, episode
//    statistics (return, cost, length, goal, unsafe per VecEnv instance),
//    periodic deterministic evaluation, progress callbacks and checkpoints.
//    It is shared by all algorithms (trainer.h).
//  * An ALGORITHM owns its networks, optimisers, buffers and random streams.
//    The trainer calls Algorithm::Step(ctx) repeatedly until
//    ctx.steps() >= ctx.total_steps(); one Step does "collect a chunk of
//    experience + update":
//      - on-policy (PPO): n_steps vector steps into the rollout buffer, then
//        n_epochs of minibatch updates;
//      - off-policy (SAC, TD3, DDPG, DQN): train_freq vector steps into the
//        replay buffer, then gradient_steps updates (once past
//        learning_starts).
//    A Step may overshoot the budget by less than one chunk (SB3 does the
//    same: learn() finishes the rollout it started).
//  * The environment is stepped ONLY through TrainContext::StepEnv, which
//    forwards to the VecEnv and updates the shared episode statistics, so
//    every algorithm reports identical, comparable numbers.
//
// Step counting: one "step" is one environment transition, so a vector step
// of N instances counts N (SB3's num_timesteps).
//
// Action convention at the boundary: Act() and the matrix passed to
// StepEnv() are in the environment's action space, act_dim x B (one column
// per instance): box actions already clipped to [low, high] (the env would
// clip too, but reports it in info); a Discrete(n) action is a 1 x B row
// holding the index as a double. What the algorithm STORES for learning is
// its own business (PPO stores the unclipped Gaussian sample, as SB3 does).
//
// Truncation: when instance i ends (terminated or truncated),
// result.observations.col(i) already holds the next episode's first
// observation and result.final_observations.col(i) the terminal one.
// Algorithms must bootstrap through truncation (truncated && !terminated)
// from final_observations, never from observations.
//
// Threading: an Algorithm and its TrainContext are single-threaded objects.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "libs/nn/checkpoint.h"
#include "libs/sim/env.h"
#include "libs/sim/vec_env.h"

namespace cosafe::rl {

// One named scalar diagnostic of the latest update (e.g. "policy_loss",
// "approx_kl", "alpha"); reported through TrainProgress.
struct Metric {
  std::string name;
  double value = 0.0;
};

// Statistics of one finished training episode.
struct EpisodeRecord {
  double ret = 0.0;            // undiscounted sum of rewards
  double cost = 0.0;           // sum of info.cost
  int64_t length = 0;          // steps
  bool goal_reached = false;   // info.goal_reached on the episode's last step
  bool unsafe = false;         // info.unsafe on any step
  bool truncated = false;      // ended by the time limit (not by termination)
};

// Shared per-instance episode accounting over a VecEnv. The trainer uses
// it through TrainContext; Evaluate() (evaluate.h) uses the same
// definitions.
class EpisodeTracker {
 public:
  // `window`: how many recent episodes the means run over (SB3: 100).
  explicit EpisodeTracker(int num_envs = 1, int window = 100);

  void Reset(int num_envs);
  // Accounts one vector step (after VecEnv::Step). Allocation-free.
  void Observe(const sim::VecStepResult& result);

  int64_t episodes() const { return episodes_; }
  // Means over the last `window` finished episodes (NaN when none yet).
  double mean_return() const;
  double mean_cost() const;
  double mean_length() const;
  double success_rate() const;  // goal_reached at the end
  double unsafe_rate() const;   // any unsafe step
  // The last min(episodes(), window) finished episodes, oldest first
  // (allocates: for reporting, not hot loops).
  std::vector<EpisodeRecord> Recent() const;

 private:
  template <typename F>
  double MeanOf(F f) const;

  int window_;
  int64_t episodes_ = 0;
  std::vector<EpisodeRecord> running_;  // per instance, the episode in progress
  // Ring of the last `window_` episodes (pre-sized: Observe never allocates).
  std::vector<EpisodeRecord> ring_;
  size_t ring_count_ = 0;
  size_t ring_next_ = 0;
};

// What an algorithm sees of the training run during Step(). Created by the
// trainer (or by a test, with the constructor below).
class TrainContext {
 public:
  // `env` must outlive the context. Calls env.Reset on construction.
  static absl::StatusOr<std::unique_ptr<TrainContext>> Create(sim::VecEnv* env,
                                                             int64_t total_steps);

  sim::VecEnv& env() { return *env_; }
  int num_envs() const { return env_->num_envs(); }
  const sim::Space& observation_space() const { return env_->observation_space(); }
  const sim::Space& action_space() const { return env_->action_space(); }
  int observation_dim() const { return env_->observation_space().dim(); }
  int action_dim() const { return env_->action_space().dim(); }

  // Current observations (obs_dim x N): the ones to act on next.
  const Eigen::MatrixXd& observations() const { return observations_; }

  // Steps every instance with `actions` (act_dim x N, env action space),
  // updates the episode statistics and the step counter (+N), and makes
  // observations() the post-step (auto-reset) observations. `*result` (may
  // not be null) points to the VecEnv's result, valid until the next call:
  // rewards, terminated, truncated, infos, final_observations.
  // Allocation-free in steady state.
  absl::Status StepEnv(const Eigen::MatrixXd& actions, const sim::VecStepResult** result);

  // Environment transitions so far (N per StepEnv) and the budget.
  int64_t steps() const { return steps_; }
  int64_t total_steps() const { return total_steps_; }
  // Fraction of the budget still to go, 1 -> 0 (SB3's progress_remaining,
  // for learning-rate schedules).
  double progress_remaining() const;

  const EpisodeTracker& episodes() const { return tracker_; }

 private:
  TrainContext(sim::VecEnv* env, int64_t total_steps);

  sim::VecEnv* env_;
  int64_t total_steps_;
  int64_t steps_ = 0;
  Eigen::MatrixXd observations_;
  sim::VecStepResult result_;
  EpisodeTracker tracker_;
};

class Algorithm {
 public:
  virtual ~Algorithm() = default;

  // Short stable name, e.g. "ppo", "sac"; stored in checkpoints.
  virtual std::string name() const = 0;

  // Called once by the trainer before the first Step (after the context has
  // reset the env). Checks that the env's spaces match what the algorithm
  // was built for (InvalidArgument otherwise). Default: OK.
  virtual absl::Status BeginTraining(TrainContext& ctx) {
    (void)ctx;
    return absl::OkStatus();
  }

  // Collects one chunk of experience through ctx.StepEnv and updates the
  // networks (see the file comment). Must advance ctx.steps() by at least
  // one vector step.
  virtual absl::Status Step(TrainContext& ctx) = 0;

  // The policy's actions for raw `observations` (obs_dim x B) into
  // `actions` (act_dim x B, env action space, resized when needed).
  // deterministic: the mode (Gaussian mean, greedy argmax); else a sample
  // drawn from the algorithm's exploration stream. Observation
  // normalisation, if any, is applied inside. Allocation-free in steady
  // state for a fixed B.
  virtual absl::Status Act(const Eigen::MatrixXd& observations, bool deterministic,
                           Eigen::MatrixXd* actions) = 0;

  // Diagnostics of the latest update, appended to `out` (not cleared).
  virtual void AppendMetrics(std::vector<Metric>* out) const { (void)out; }

  // Writes everything needed to ACT identically after a reload (networks,
  // normaliser, extra tensors such as PPO's log-std) into `ckpt`, which the
  // caller created with nn::NewCheckpoint(name(), step).
  virtual absl::Status SaveCheckpoint(nn::ckpt_pb::Checkpoint* ckpt) const = 0;
  // Restores from a checkpoint written by SaveCheckpoint of an algorithm
  // built with the same options (FailedPrecondition on an algorithm-name or
  // shape mismatch; the algorithm is unchanged on error where feasible).
  virtual absl::Status LoadCheckpoint(const nn::ckpt_pb::Checkpoint& ckpt) = 0;
};

// File helpers around SaveCheckpoint/LoadCheckpoint (atomic write, framed,
// CRC-checked: nn/checkpoint.h). `step` goes into the checkpoint metadata.
absl::Status SaveAlgorithmCheckpoint(const Algorithm& algorithm, const std::string& path,
                                     int64_t step);
absl::Status LoadAlgorithmCheckpoint(const std::string& path, Algorithm* algorithm);

// FailedPrecondition unless ckpt.algorithm() == expected (checkpoint of
// another algorithm). Helper for LoadCheckpoint implementations.
absl::Status CheckCheckpointAlgorithm(const nn::ckpt_pb::Checkpoint& ckpt,
                                      absl::string_view expected);

}  // namespace cosafe::rl
