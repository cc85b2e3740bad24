#include "libs/rl/replay_buffer.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "libs/core/check.h"

namespace cosafe::rl {

absl::Status ValidateReplayBufferOptions(const ReplayBufferOptions& options) {
  if (options.capacity < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("capacity must be >= 1, got ", options.capacity));
  }
  if (options.obs_dim < 1) {
    return absl::InvalidArgumentError(absl::StrCat("obs_dim must be >= 1, got ", options.obs_dim));
  }
  if (options.action_dim < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("action_dim must be >= 1, got ", options.action_dim));
  }
  // 2^31 floats per matrix is far beyond any machine this runs on.
  const int64_t per = static_cast<int64_t>(2 * options.obs_dim + options.action_dim + 3);
  if (options.capacity > (int64_t{1} << 34) / per) {
    return absl::InvalidArgumentError(
        absl::StrCat("capacity ", options.capacity, " is too large for obs_dim ",
                     options.obs_dim, " and action_dim ", options.action_dim));
  }
  return absl::OkStatus();
}

void ReplayBatch::Resize(int obs_dim, int action_dim, int batch, bool with_cost) {
  if (obs.rows() != obs_dim || obs.cols() != batch) obs.resize(obs_dim, batch);
  if (next_obs.rows() != obs_dim || next_obs.cols() != batch) next_obs.resize(obs_dim, batch);
  if (actions.rows() != action_dim || actions.cols() != batch) actions.resize(action_dim, batch);
  if (rewards.size() != batch) rewards.resize(batch);
  if (terminated.size() != batch) terminated.resize(batch);
  const int cost_size = with_cost ? batch : 0;
  if (costs.size() != cost_size) costs.resize(cost_size);
  if (indices.size() != static_cast<size_t>(batch)) indices.resize(static_cast<size_t>(batch));
}

absl::StatusOr<ReplayBuffer> ReplayBuffer::Create(const ReplayBufferOptions& options) {
  if (absl::Status s = ValidateReplayBufferOptions(options); !s.ok()) return s;
  return ReplayBuffer(options);
}

ReplayBuffer::ReplayBuffer(const ReplayBufferOptions& options)
    : options_(options),
      obs_(options.obs_dim, options.capacity),
      actions_(options.action_dim, options.capacity),
      rewards_(options.capacity),
      next_obs_(options.obs_dim, options.capacity),
      terminated_(options.capacity),
      costs_(options.store_cost ? options.capacity : 0) {}

template <typename Scalar>
absl::Status ReplayBuffer::AddImpl(const Eigen::Ref<const Eigen::Matrix<Scalar, -1, -1>>& obs,
                                   const Eigen::Ref<const Eigen::Matrix<Scalar, -1, -1>>& actions,
                                   const Eigen::Ref<const Eigen::Matrix<Scalar, -1, 1>>& rewards,
                                   const Eigen::Ref<const Eigen::Matrix<Scalar, -1, -1>>& next_obs,
                                   std::span<const uint8_t> terminated,
                                   std::span<const Scalar> costs, std::span<const uint8_t> gate) {
  const Eigen::Index n = obs.cols();
  if (obs.rows() != options_.obs_dim) {
    return absl::InvalidArgumentError(
        absl::StrCat("obs has ", obs.rows(), " rows, want obs_dim ", options_.obs_dim));
  }
  if (next_obs.rows() != options_.obs_dim || next_obs.cols() != n) {
    return absl::InvalidArgumentError(absl::StrCat("next_obs is ", next_obs.rows(), " x ",
                                                   next_obs.cols(), ", want ", options_.obs_dim,
                                                   " x ", n));
  }
  if (actions.rows() != options_.action_dim || actions.cols() != n) {
    return absl::InvalidArgumentError(absl::StrCat("actions is ", actions.rows(), " x ",
                                                   actions.cols(), ", want ",
                                                   options_.action_dim, " x ", n));
  }
  if (rewards.size() != n) {
    return absl::InvalidArgumentError(
        absl::StrCat("rewards has ", rewards.size(), " elements, want ", n));
  }
  if (static_cast<Eigen::Index>(terminated.size()) != n) {
    return absl::InvalidArgumentError(
        absl::StrCat("terminated has ", terminated.size(), " elements, want ", n));
  }
  if (options_.store_cost && static_cast<Eigen::Index>(costs.size()) != n) {
    return absl::InvalidArgumentError(
        absl::StrCat("costs has ", costs.size(), " elements, want ", n, " (store_cost)"));
  }
  if (!options_.store_cost && !costs.empty()) {
    return absl::InvalidArgumentError("costs given but store_cost is false");
  }
  if (!gate.empty() && static_cast<Eigen::Index>(gate.size()) != n) {
    return absl::InvalidArgumentError(
        absl::StrCat("gate has ", gate.size(), " elements, want ", n, " or 0"));
  }
  if (!obs.allFinite() || !next_obs.allFinite() || !actions.allFinite() || !rewards.allFinite()) {
    return absl::InvalidArgumentError("obs, next_obs, actions and rewards must be finite");
  }
  for (const Scalar c : costs) {
    if (!std::isfinite(c)) return absl::InvalidArgumentError("costs must be finite");
  }
  for (Eigen::Index j = 0; j < n; ++j) {
    if (!gate.empty() && gate[static_cast<size_t>(j)] == 0) continue;
    const int64_t slot = pos_;
    obs_.col(slot) = obs.col(j).template cast<float>();
    next_obs_.col(slot) = next_obs.col(j).template cast<float>();
    actions_.col(slot) = actions.col(j).template cast<float>();
    rewards_(slot) = static_cast<float>(rewards(j));
    terminated_(slot) = terminated[static_cast<size_t>(j)] != 0 ? 1.0f : 0.0f;
    if (options_.store_cost) costs_(slot) = static_cast<float>(costs[static_cast<size_t>(j)]);
    Store(slot);
  }
  return absl::OkStatus();
}

void ReplayBuffer::Store(int64_t slot) {
  pos_ = slot + 1 == options_.capacity ? 0 : slot + 1;
  size_ = std::min(size_ + 1, options_.capacity);
  ++total_added_;
}

absl::Status ReplayBuffer::Add(const Eigen::Ref<const Eigen::MatrixXd>& obs,
                               const Eigen::Ref<const Eigen::MatrixXd>& actions,
                               const Eigen::Ref<const Eigen::VectorXd>& rewards,
                               const Eigen::Ref<const Eigen::MatrixXd>& next_obs,
                               std::span<const uint8_t> terminated,
                               std::span<const double> costs, std::span<const uint8_t> gate) {
  return AddImpl<double>(obs, actions, rewards, next_obs, terminated, costs, gate);
}

absl::Status ReplayBuffer::Add(const Eigen::Ref<const Eigen::MatrixXf>& obs,
                               const Eigen::Ref<const Eigen::MatrixXf>& actions,
                               const Eigen::Ref<const Eigen::VectorXf>& rewards,
                               const Eigen::Ref<const Eigen::MatrixXf>& next_obs,
                               std::span<const uint8_t> terminated, std::span<const float> costs,
                               std::span<const uint8_t> gate) {
  return AddImpl<float>(obs, actions, rewards, next_obs, terminated, costs, gate);
}

absl::Status ReplayBuffer::AddVecStep(const Eigen::Ref<const Eigen::MatrixXd>& obs,
                                      const Eigen::Ref<const Eigen::MatrixXd>& actions,
                                      const sim::VecStepResult& step,
                                      const Eigen::VectorXd* rewards,
                                      std::span<const uint8_t> gate) {
  const Eigen::Index n = obs.cols();
  if (obs.rows() != options_.obs_dim || step.observations.rows() != options_.obs_dim ||
      step.observations.cols() != n || step.final_observations.cols() != n ||
      step.final_observations.rows() != options_.obs_dim ||
      static_cast<Eigen::Index>(step.terminated.size()) != n ||
      static_cast<Eigen::Index>(step.truncated.size()) != n ||
      static_cast<Eigen::Index>(step.infos.size()) != n || step.rewards.size() != n) {
    return absl::InvalidArgumentError(
        absl::StrCat("step result does not match obs (", obs.rows(), " x ", n, ")"));
  }
  const Eigen::VectorXd& r = rewards != nullptr ? *rewards : step.rewards;
  if (actions.rows() != options_.action_dim || actions.cols() != n || r.size() != n) {
    return absl::InvalidArgumentError(absl::StrCat("actions is ", actions.rows(), " x ",
                                                   actions.cols(), " and rewards has ", r.size(),
                                                   " elements; want ", options_.action_dim,
                                                   " x ", n, " and ", n));
  }
  if (!gate.empty() && static_cast<Eigen::Index>(gate.size()) != n) {
    return absl::InvalidArgumentError(
        absl::StrCat("gate has ", gate.size(), " elements, want ", n, " or 0"));
  }
  if (!obs.allFinite() || !actions.allFinite() || !r.allFinite()) {
    return absl::InvalidArgumentError("obs, actions and rewards must be finite");
  }
  for (Eigen::Index j = 0; j < n; ++j) {
    if (!gate.empty() && gate[static_cast<size_t>(j)] == 0) continue;
    const size_t js = static_cast<size_t>(j);
    const bool ended = step.terminated[js] != 0 || step.truncated[js] != 0;
    const int64_t slot = pos_;
    obs_.col(slot) = obs.col(j).cast<float>();
    if (ended) {
      next_obs_.col(slot) = step.final_observations.col(j).cast<float>();
    } else {
      next_obs_.col(slot) = step.observations.col(j).cast<float>();
    }
    actions_.col(slot) = actions.col(j).cast<float>();
    rewards_(slot) = static_cast<float>(r(j));
    terminated_(slot) = step.terminated[js] != 0 ? 1.0f : 0.0f;
    if (options_.store_cost) costs_(slot) = static_cast<float>(step.infos[js].cost);
    Store(slot);
  }
  return absl::OkStatus();
}

absl::Status ReplayBuffer::Sample(int batch, core::RandomStream& rng, ReplayBatch* out) const {
  if (batch < 1) return absl::InvalidArgumentError(absl::StrCat("batch must be >= 1, got ", batch));
  if (size_ == 0) return absl::FailedPreconditionError("replay buffer is empty");
  out->Resize(options_.obs_dim, options_.action_dim, batch, options_.store_cost);
  const uint64_t n = static_cast<uint64_t>(size_);
  for (int b = 0; b < batch; ++b) {
    const int64_t i = static_cast<int64_t>(rng.UniformInt(n));
    out->indices[static_cast<size_t>(b)] = i;
    out->obs.col(b) = obs_.col(i);
    out->next_obs.col(b) = next_obs_.col(i);
    out->actions.col(b) = actions_.col(i);
    out->rewards(b) = rewards_(i);
    out->terminated(b) = terminated_(i);
    if (options_.store_cost) out->costs(b) = costs_(i);
  }
  return absl::OkStatus();
}

std::span<const uint8_t> GatedEpisodeTracker::Update(const sim::VecStepResult& step) {
  const size_t n = unsafe_seen_.size();
  COSAFE_CHECK(step.infos.size() == n, "GatedEpisodeTracker: {} envs, step has {}", n,
               step.infos.size());
  for (size_t i = 0; i < n; ++i) {
    gate_[i] = unsafe_seen_[i] != 0 ? 0 : 1;
    if (step.infos[i].unsafe) unsafe_seen_[i] = 1;
    if (step.terminated[i] != 0 || step.truncated[i] != 0) unsafe_seen_[i] = 0;
  }
  return gate_;
}

}  // namespace cosafe::rl
