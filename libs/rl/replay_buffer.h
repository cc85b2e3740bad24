// Circular replay buffer with uniform sampling for the off-policy
// algorithms (SAC, SAC-Lagrangian, TD3, DDPG, DQN), with a per-sample gate
// so that thesis §3.5.1's gated buffers are one flag away.
//
// Semantics (Stable-Baselines3 ReplayBuffer, optimize_memory_usage=False):
//  * One transition is (obs, action, reward, next_obs, terminated[, cost]).
//    `terminated` is the MDP's terminal flag only: a time-limit truncation is
//    NOT terminal, the critic keeps bootstrapping from next_obs. With a
//    VecEnv, next_obs of an instance whose episode ended is
//    final_observations.col(i) (observations.col(i) already holds the next
//    episode's first observation); AddVecStep() does this selection.
//  * Storage is float32, one column per stored transition (obs_dim x
//    capacity, ...), written circularly: once `capacity` transitions are
//    stored the oldest is overwritten.
//  * Sampling is uniform with replacement over the stored transitions
//    (index = UniformInt(size()) per batch column, drawn in column order from
//    the caller's RandomStream), written into a caller-owned ReplayBatch that
//    is resized only when its shape changes: steady-state Sample allocates
//    nothing.
//  * Gate: Add takes an optional per-sample gate (1 = store, 0 = drop). A
//    gated-off sample is simply not stored. GatedEpisodeTracker computes the
//    §3.5.1 gate: open from the start of each episode until (and including)
//    the transition that enters the unsafe set, closed for the rest of that
//    episode. The safety agent's buffer is filled with that gate, the task
//    agent's buffer with no gate.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/core/random.h"
#include "libs/sim/env.h"
#include "libs/sim/vec_env.h"

namespace cosafe::rl {

struct ReplayBufferOptions {
  int64_t capacity = 1'000'000;  // transitions kept, >= 1; default 1e6 (SB3 buffer_size)
  int obs_dim = 0;               // observation dimension, >= 1; no default (required)
  int action_dim = 0;            // action dimension, >= 1 (1 for a discrete index); required
  bool store_cost = false;       // also store a per-transition cost (SAC-Lagrangian); default false
};

// InvalidArgument naming the field.
absl::Status ValidateReplayBufferOptions(const ReplayBufferOptions& options);

// A sampled minibatch: one column per sample. rewards / terminated / costs
// are 1 x B row vectors (terminated as 0.0 / 1.0; costs only with
// store_cost, else empty).
struct ReplayBatch {
  Eigen::MatrixXf obs;        // obs_dim x B
  Eigen::MatrixXf actions;    // action_dim x B
  Eigen::RowVectorXf rewards;     // 1 x B
  Eigen::MatrixXf next_obs;   // obs_dim x B
  Eigen::RowVectorXf terminated;  // 1 x B, 1 where the transition was terminal
  Eigen::RowVectorXf costs;       // 1 x B with store_cost, else size 0
  std::vector<int64_t> indices;   // B buffer slots sampled (for tests)

  // Shapes the batch (a no-op when already so shaped).
  void Resize(int obs_dim, int action_dim, int batch, bool with_cost);
};

class ReplayBuffer {
 public:
  // Validates options and allocates storage (uninitialised: pages are only
  // touched when written, so a 1e6 buffer costs memory only as it fills).
  static absl::StatusOr<ReplayBuffer> Create(const ReplayBufferOptions& options);

  const ReplayBufferOptions& options() const { return options_; }
  int64_t capacity() const { return options_.capacity; }
  // Transitions currently stored (<= capacity).
  int64_t size() const { return size_; }
  // Slot the next stored transition goes to.
  int64_t position() const { return pos_; }
  // Transitions stored since creation (including overwritten ones).
  int64_t total_added() const { return total_added_; }
  bool empty() const { return size_ == 0; }

  // Adds N transitions (one per column). obs/next_obs: obs_dim x N,
  // actions: action_dim x N, rewards: N, terminated: N (nonzero = terminal),
  // costs: N or empty (required iff store_cost), gate: N or empty (empty =
  // store all; 0 = drop that column). InvalidArgument on a shape mismatch or
  // a non-finite value (nothing is stored then). Allocation-free.
  absl::Status Add(const Eigen::Ref<const Eigen::MatrixXd>& obs,
                   const Eigen::Ref<const Eigen::MatrixXd>& actions,
                   const Eigen::Ref<const Eigen::VectorXd>& rewards,
                   const Eigen::Ref<const Eigen::MatrixXd>& next_obs,
                   std::span<const uint8_t> terminated, std::span<const double> costs = {},
                   std::span<const uint8_t> gate = {});
  // The same with float inputs.
  absl::Status Add(const Eigen::Ref<const Eigen::MatrixXf>& obs,
                   const Eigen::Ref<const Eigen::MatrixXf>& actions,
                   const Eigen::Ref<const Eigen::VectorXf>& rewards,
                   const Eigen::Ref<const Eigen::MatrixXf>& next_obs,
                   std::span<const uint8_t> terminated, std::span<const float> costs = {},
                   std::span<const uint8_t> gate = {});

  // Adds one VecEnv step: obs = observations before the step, `actions` as
  // the algorithm wants them stored (e.g. scaled to [-1, 1]), next_obs =
  // step.final_observations.col(i) where the episode ended
  // (terminated|truncated), else step.observations.col(i); terminated =
  // step.terminated (truncation is not terminal); cost = infos[i].cost when
  // store_cost. `rewards` overrides step.rewards when non-null (a safety
  // agent stores r_safe). Allocation-free.
  absl::Status AddVecStep(const Eigen::Ref<const Eigen::MatrixXd>& obs,
                          const Eigen::Ref<const Eigen::MatrixXd>& actions,
                          const sim::VecStepResult& step,
                          const Eigen::VectorXd* rewards = nullptr,
                          std::span<const uint8_t> gate = {});

  // Draws `batch` transitions uniformly with replacement into `out`.
  // FailedPrecondition when empty; InvalidArgument when batch < 1.
  absl::Status Sample(int batch, core::RandomStream& rng, ReplayBatch* out) const;

  // Read access to stored slot i (< size()), for tests and tools.
  Eigen::Ref<const Eigen::VectorXf> obs(int64_t i) const { return obs_.col(i); }
  Eigen::Ref<const Eigen::VectorXf> action(int64_t i) const { return actions_.col(i); }
  Eigen::Ref<const Eigen::VectorXf> next_obs(int64_t i) const { return next_obs_.col(i); }
  float reward(int64_t i) const { return rewards_(i); }
  bool terminated(int64_t i) const { return terminated_(i) != 0.0f; }
  float cost(int64_t i) const { return options_.store_cost ? costs_(i) : 0.0f; }

  void Clear() { size_ = 0; pos_ = 0; }

 private:
  explicit ReplayBuffer(const ReplayBufferOptions& options);
  template <typename Scalar>
  absl::Status AddImpl(const Eigen::Ref<const Eigen::Matrix<Scalar, -1, -1>>& obs,
                       const Eigen::Ref<const Eigen::Matrix<Scalar, -1, -1>>& actions,
                       const Eigen::Ref<const Eigen::Matrix<Scalar, -1, 1>>& rewards,
                       const Eigen::Ref<const Eigen::Matrix<Scalar, -1, -1>>& next_obs,
                       std::span<const uint8_t> terminated, std::span<const Scalar> costs,
                       std::span<const uint8_t> gate);
  void Store(int64_t slot);

  ReplayBufferOptions options_;
  Eigen::MatrixXf obs_;
  Eigen::MatrixXf actions_;
  Eigen::RowVectorXf rewards_;
  Eigen::MatrixXf next_obs_;
  Eigen::RowVectorXf terminated_;
  Eigen::RowVectorXf costs_;
  int64_t size_ = 0;
  int64_t pos_ = 0;
  int64_t total_added_ = 0;
};

// §3.5.1 gate over a VecEnv: per instance, open at the start of an episode,
// still open for the transition that enters the unsafe set (it carries the
// safety reward's penalty), closed after it until the episode ends.
class GatedEpisodeTracker {
 public:
  explicit GatedEpisodeTracker(int num_envs) : unsafe_seen_(static_cast<size_t>(num_envs), 0),
                                               gate_(static_cast<size_t>(num_envs), 1) {}
  // Gate for the transitions of `step` (call once per VecEnv step, before
  // adding). Allocation-free.
  std::span<const uint8_t> Update(const sim::VecStepResult& step);
  std::span<const uint8_t> gate() const { return gate_; }
  void Reset() { std::fill(unsafe_seen_.begin(), unsafe_seen_.end(), 0); }

 private:
  std::vector<uint8_t> unsafe_seen_;
  std::vector<uint8_t> gate_;
};

}  // namespace cosafe::rl
