#include "services/learner/transition_joiner.h"

#include <algorithm>
#include <utility>

#include "absl/strings/str_cat.h"

namespace cosafe::services {
namespace {

template <typename Flags>
void CopyFlags(const Flags& from, int offset, Flags* to) {
  for (size_t i = 0; i < from.size(); ++i) (*to)[static_cast<size_t>(offset) + i] = from[i];
}

}  // namespace

absl::StatusOr<std::vector<int>> SplitEnvs(int num_envs, int shards) {
  if (shards < 1) return absl::InvalidArgumentError("env-sim shards must be >= 1");
  if (num_envs < shards) {
    return absl::InvalidArgumentError(absl::StrCat("num_envs ", num_envs, " is less than the ",
                                                   shards, " env-sims that would share it"));
  }
  std::vector<int> out(static_cast<size_t>(shards), num_envs / shards);
  for (int k = 0; k < num_envs % shards; ++k) ++out[static_cast<size_t>(k)];
  return out;
}

absl::StatusOr<TransitionJoiner> TransitionJoiner::Create(std::vector<int> shard_envs,
                                                          int max_pending_per_shard) {
  if (shard_envs.empty()) return absl::InvalidArgumentError("TransitionJoiner: no shard");
  for (size_t k = 0; k < shard_envs.size(); ++k) {
    if (shard_envs[k] < 1) {
      return absl::InvalidArgumentError(
          absl::StrCat("TransitionJoiner: shard ", k, " has ", shard_envs[k], " envs"));
    }
  }
  if (max_pending_per_shard < 1) {
    return absl::InvalidArgumentError("TransitionJoiner: max_pending_per_shard must be >= 1");
  }
  return TransitionJoiner(std::move(shard_envs), max_pending_per_shard);
}

TransitionJoiner::TransitionJoiner(std::vector<int> shard_envs, int max_pending)
    : shard_envs_(std::move(shard_envs)),
      max_pending_(max_pending),
      next_push_step_(shard_envs_.size(), 0),
      pending_(shard_envs_.size()) {
  for (int n : shard_envs_) total_envs_ += n;
}

absl::Status TransitionJoiner::Push(transport::TransitionBatch batch) {
  if (batch.env_id >= shard_envs_.size()) {
    return absl::InvalidArgumentError(absl::StrCat("transition from env_id ", batch.env_id,
                                                   "; the run has env_ids 0..",
                                                   shard_envs_.size() - 1));
  }
  const size_t k = batch.env_id;
  if (batch.num_envs() != shard_envs_[k]) {
    return absl::InvalidArgumentError(absl::StrCat("transition of env_id ", k, " step ",
                                                   batch.step, " has ", batch.num_envs(),
                                                   " envs, expected ", shard_envs_[k]));
  }
  if (obs_dim_ < 0) {
    obs_dim_ = batch.obs_dim();
    act_dim_ = batch.act_dim();
  } else if (batch.obs_dim() != obs_dim_ || batch.act_dim() != act_dim_) {
    return absl::InvalidArgumentError(absl::StrCat(
        "transition of env_id ", k, " step ", batch.step, " has obs_dim ", batch.obs_dim(),
        " and act_dim ", batch.act_dim(), "; the run's are ", obs_dim_, " and ", act_dim_));
  }
  if (batch.step != next_push_step_[k]) {
    return absl::DataLossError(absl::StrCat("transition of env_id ", k, " step ", batch.step,
                                            " arrived, expected step ", next_push_step_[k],
                                            ": a transition was lost"));
  }
  if (static_cast<int>(pending_[k].size()) >= max_pending_) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "env_id ", k, " is ", pending_[k].size(), " steps ahead of the slowest env-sim"));
  }
  ++next_push_step_[k];
  pending_[k].push_back(std::move(batch));
  return absl::OkStatus();
}

uint32_t TransitionJoiner::lagging_shard() const {
  size_t lagging = 0;
  for (size_t k = 1; k < next_push_step_.size(); ++k) {
    if (next_push_step_[k] < next_push_step_[lagging]) lagging = k;
  }
  return static_cast<uint32_t>(lagging);
}

std::optional<transport::TransitionBatch> TransitionJoiner::Pop() {
  for (const auto& q : pending_) {
    if (q.empty()) return std::nullopt;
  }
  if (pending_.size() == 1) {
    transport::TransitionBatch out = std::move(pending_[0].front());
    pending_[0].pop_front();
    ++next_pop_step_;
    return out;
  }
  const transport::TransitionBatch& first = pending_[0].front();
  transport::TransitionBatch out;
  out.run_id = first.run_id;
  out.env_id = 0;
  out.step = next_pop_step_;
  out.policy_version = first.policy_version;
  out.Resize(total_envs_, first.obs_dim(), first.act_dim());
  int offset = 0;
  for (auto& q : pending_) {
    const transport::TransitionBatch& b = q.front();
    const int n = b.num_envs();
    out.policy_version = std::min(out.policy_version, b.policy_version);
    out.obs.middleCols(offset, n) = b.obs;
    out.action.middleCols(offset, n) = b.action;
    out.next_obs.middleCols(offset, n) = b.next_obs;
    out.reward.segment(offset, n) = b.reward;
    out.cost.segment(offset, n) = b.cost;
    out.signed_distance.segment(offset, n) = b.signed_distance;
    CopyFlags(b.terminated, offset, &out.terminated);
    CopyFlags(b.truncated, offset, &out.truncated);
    CopyFlags(b.unsafe, offset, &out.unsafe);
    CopyFlags(b.intervened, offset, &out.intervened);
    offset += n;
    q.pop_front();
  }
  ++next_pop_step_;
  return out;
}

}  // namespace cosafe::services
