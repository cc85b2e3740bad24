#include "libs/rl/algorithm.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"

namespace cosafe::rl {

EpisodeTracker::EpisodeTracker(int num_envs, int window) : window_(std::max(1, window)) {
  Reset(num_envs);
}

void EpisodeTracker::Reset(int num_envs) {
  running_.assign(static_cast<size_t>(std::max(0, num_envs)), EpisodeRecord{});
  ring_.assign(static_cast<size_t>(window_), EpisodeRecord{});
  ring_count_ = 0;
  ring_next_ = 0;
  episodes_ = 0;
}

void EpisodeTracker::Observe(const sim::VecStepResult& result) {
  const size_t n = running_.size();
  for (size_t i = 0; i < n; ++i) {
    EpisodeRecord& ep = running_[i];
    const sim::StepInfo& info = result.infos[i];
    ep.ret += result.rewards[static_cast<Eigen::Index>(i)];
    ep.cost += info.cost;
    ep.length += 1;
    ep.unsafe = ep.unsafe || info.unsafe;
    const bool term = result.terminated[i] != 0;
    const bool trunc = result.truncated[i] != 0;
    if (term || trunc) {
      ep.goal_reached = info.goal_reached;
      ep.truncated = trunc && !term;
      ring_[ring_next_] = ep;
      ring_next_ = (ring_next_ + 1) % ring_.size();
      ring_count_ = std::min(ring_count_ + 1, ring_.size());
      ++episodes_;
      ep = EpisodeRecord{};
    }
  }
}

template <typename F>
double EpisodeTracker::MeanOf(F f) const {
  if (ring_count_ == 0) return std::numeric_limits<double>::quiet_NaN();
  double sum = 0.0;
  for (size_t k = 0; k < ring_count_; ++k) sum += f(ring_[k]);
  return sum / static_cast<double>(ring_count_);
}

std::vector<EpisodeRecord> EpisodeTracker::Recent() const {
  std::vector<EpisodeRecord> out;
  out.reserve(ring_count_);
  const size_t start = ring_count_ < ring_.size() ? 0 : ring_next_;
  for (size_t k = 0; k < ring_count_; ++k) out.push_back(ring_[(start + k) % ring_.size()]);
  return out;
}

double EpisodeTracker::mean_return() const {
  return MeanOf([](const EpisodeRecord& e) { return e.ret; });
}
double EpisodeTracker::mean_cost() const {
  return MeanOf([](const EpisodeRecord& e) { return e.cost; });
}
double EpisodeTracker::mean_length() const {
  return MeanOf([](const EpisodeRecord& e) { return static_cast<double>(e.length); });
}
double EpisodeTracker::success_rate() const {
  return MeanOf([](const EpisodeRecord& e) { return e.goal_reached ? 1.0 : 0.0; });
}
double EpisodeTracker::unsafe_rate() const {
  return MeanOf([](const EpisodeRecord& e) { return e.unsafe ? 1.0 : 0.0; });
}

TrainContext::TrainContext(sim::VecEnv* env, int64_t total_steps)
    : env_(env), total_steps_(total_steps), tracker_(env->num_envs()) {}

absl::StatusOr<std::unique_ptr<TrainContext>> TrainContext::Create(sim::VecEnv* env,
                                                                   int64_t total_steps) {
  if (env == nullptr) return absl::InvalidArgumentError("TrainContext: env is null");
  if (total_steps < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("total_steps must be >= 0, got ", total_steps));
  }
  std::unique_ptr<TrainContext> ctx(new TrainContext(env, total_steps));
  COSAFE_RETURN_IF_ERROR(env->Reset(&ctx->observations_));
  return ctx;
}

absl::Status TrainContext::StepEnv(const Eigen::MatrixXd& actions,
                                   const sim::VecStepResult** result) {
  COSAFE_RETURN_IF_ERROR(env_->Step(actions, &result_));
  tracker_.Observe(result_);
  steps_ += env_->num_envs();
  observations_ = result_.observations;  // same shape: no allocation
  if (result != nullptr) *result = &result_;
  return absl::OkStatus();
}

double TrainContext::progress_remaining() const {
  if (total_steps_ <= 0) return 0.0;
  const double r = 1.0 - static_cast<double>(steps_) / static_cast<double>(total_steps_);
  return std::clamp(r, 0.0, 1.0);
}

absl::Status SaveAlgorithmCheckpoint(const Algorithm& algorithm, const std::string& path,
                                     int64_t step) {
  nn::ckpt_pb::Checkpoint ckpt = nn::NewCheckpoint(algorithm.name(), step);
  COSAFE_RETURN_IF_ERROR(algorithm.SaveCheckpoint(&ckpt));
  return core::Annotate(nn::WriteCheckpointFile(path, ckpt), absl::StrCat("writing ", path));
}

absl::Status LoadAlgorithmCheckpoint(const std::string& path, Algorithm* algorithm) {
  if (algorithm == nullptr) return absl::InvalidArgumentError("algorithm is null");
  absl::StatusOr<nn::ckpt_pb::Checkpoint> ckpt = nn::ReadCheckpointFile(path);
  if (!ckpt.ok()) return core::Annotate(ckpt.status(), absl::StrCat("reading ", path));
  return algorithm->LoadCheckpoint(*ckpt);
}

absl::Status CheckCheckpointAlgorithm(const nn::ckpt_pb::Checkpoint& ckpt,
                                      absl::string_view expected) {
  if (ckpt.metadata().algorithm() != expected) {
    return absl::FailedPreconditionError(absl::StrCat("checkpoint is for algorithm '",
                                                      ckpt.metadata().algorithm(),
                                                      "', expected '", expected, "'"));
  }
  return absl::OkStatus();
}

}  // namespace cosafe::rl
