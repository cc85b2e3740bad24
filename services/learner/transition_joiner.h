// Joins the TransitionBatches of a run's env-sim shards into one batch per
// vector step, so that the learner's algorithms see one vectorised
// environment however many env-sim processes step it (distributed mode's
// `--scale env-sim=4`): shard k (env_id k) steps instances
// [offset_k, offset_k + n_k) of the run's N = sum n_k, and the joined
// batch of step s holds every shard's step-s columns in env_id order.
//
// Each shard's steps must arrive in order without a gap (the Transition
// topic is reliable and keeps history per env_id); a gap is DataLoss. A
// shard may run ahead of the others: its batches wait (bounded by
// max_pending_per_shard). With one shard, batches pass through unchanged.
#pragma once

#include <cstdint>
#include <deque>
#include <optional>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/transport/messages.h"

namespace cosafe::services {

class TransitionJoiner {
 public:
  // `shard_envs[k]`: instances of env_id k, each >= 1. `max_pending_per_shard`:
  // batches a shard may be ahead, >= 1.
  static absl::StatusOr<TransitionJoiner> Create(std::vector<int> shard_envs,
                                                 int max_pending_per_shard = 4096);

  // Queues a batch. InvalidArgument for an env_id out of range, a wrong
  // number of instances, or obs/action sizes unlike the first batch's; DataLoss for a step out of order;
  // ResourceExhausted when a shard is too far ahead.
  absl::Status Push(transport::TransitionBatch batch);
  // The next joined step, once every shard's batch for it arrived.
  std::optional<transport::TransitionBatch> Pop();

  int num_envs() const { return total_envs_; }
  // The env_id with the fewest batches received (the one a join waits for).
  uint32_t lagging_shard() const;
  int num_shards() const { return static_cast<int>(shard_envs_.size()); }
  // The step Push expects next from `shard` (< num_shards()).
  uint64_t next_step(uint32_t shard) const { return next_push_step_[shard]; }

 private:
  explicit TransitionJoiner(std::vector<int> shard_envs, int max_pending);

  std::vector<int> shard_envs_;
  int total_envs_ = 0;
  int max_pending_;
  std::vector<uint64_t> next_push_step_;                     // per shard
  std::vector<std::deque<transport::TransitionBatch>> pending_;  // per shard
  uint64_t next_pop_step_ = 0;
  int obs_dim_ = -1;  // of the first batch; every shard must match
  int act_dim_ = -1;
};

// Splits `num_envs` instances over `shards` env-sims as evenly as possible
// (the first num_envs % shards get one more). InvalidArgument when
// shards < 1 or num_envs < shards.
absl::StatusOr<std::vector<int>> SplitEnvs(int num_envs, int shards);

}  // namespace cosafe::services
