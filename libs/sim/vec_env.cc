#include "libs/sim/vec_env.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"

namespace cosafe::sim {
namespace {

// Prefixes "<what>env[i]: " to a failed status. Builds the string only on
// failure: the hot path must not allocate ("auto-reset env[12]" is longer
// than the small-string buffer).
absl::Status AnnotateEnv(absl::Status status, const char* what, int i) {
  if (status.ok()) return status;
  return core::Annotate(status, absl::StrCat(what, "env[", i, "]"));
}

}  // namespace

absl::StatusOr<std::unique_ptr<VecEnv>> VecEnv::Create(const EnvFactory& factory,
                                                       const VecEnvOptions& options) {
  if (options.num_envs < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("num_envs must be >= 1, got ", options.num_envs));
  }
  if (!factory) return absl::InvalidArgumentError("factory must not be empty");
  std::vector<std::unique_ptr<Env>> envs;
  envs.reserve(static_cast<size_t>(options.num_envs));
  for (int i = 0; i < options.num_envs; ++i) {
    absl::StatusOr<std::unique_ptr<Env>> env = factory();
    if (!env.ok()) return core::Annotate(env.status(), absl::StrCat("creating env[", i, "]"));
    if (*env == nullptr) return absl::InternalError(absl::StrCat("factory returned null env[", i, "]"));
    envs.push_back(std::move(env).value());
  }
  return std::unique_ptr<VecEnv>(new VecEnv(std::move(envs), options.seed));
}

VecEnv::VecEnv(std::vector<std::unique_ptr<Env>> envs, uint64_t seed) : envs_(std::move(envs)) {
  streams_.reserve(envs_.size());
  for (size_t i = 0; i < envs_.size(); ++i) {
    streams_.push_back(core::RandomStream::ForStream(seed, i));
  }
}

absl::Status VecEnv::Reset(Eigen::MatrixXd* observations) {
  const int obs_dim = observation_space().dim();
  observations->resize(obs_dim, num_envs());
  for (int i = 0; i < num_envs(); ++i) {
    COSAFE_RETURN_IF_ERROR(
        AnnotateEnv(envs_[static_cast<size_t>(i)]->Reset(NextEpisodeSeed(i), &obs_scratch_), "", i));
    observations->col(i) = obs_scratch_;
  }
  reset_done_ = true;
  return absl::OkStatus();
}

absl::Status VecEnv::Step(const Eigen::MatrixXd& actions, VecStepResult* result) {
  if (!reset_done_) return absl::FailedPreconditionError("VecEnv::Step before Reset");
  const Space& space = action_space();
  if (actions.rows() != space.dim() || actions.cols() != num_envs()) {
    return absl::InvalidArgumentError(absl::StrCat("actions must be ", space.dim(), " x ",
                                                   num_envs(), ", got ", actions.rows(), " x ",
                                                   actions.cols()));
  }
  for (int i = 0; i < num_envs(); ++i) {
    action_scratch_ = actions.col(i);
    COSAFE_RETURN_IF_ERROR(AnnotateEnv(ValidateAction(space, action_scratch_), "", i));
  }
  const int obs_dim = observation_space().dim();
  const auto n = static_cast<size_t>(num_envs());
  result->observations.resize(obs_dim, num_envs());
  result->final_observations.resize(obs_dim, num_envs());
  result->rewards.resize(num_envs());
  result->terminated.resize(n);
  result->truncated.resize(n);
  result->infos.resize(n);
  for (int i = 0; i < num_envs(); ++i) {
    const auto k = static_cast<size_t>(i);
    action_scratch_ = actions.col(i);
    COSAFE_RETURN_IF_ERROR(AnnotateEnv(envs_[k]->Step(action_scratch_, &step_scratch_), "", i));
    result->rewards[i] = step_scratch_.reward;
    result->terminated[k] = step_scratch_.terminated ? 1 : 0;
    result->truncated[k] = step_scratch_.truncated ? 1 : 0;
    result->infos[k] = step_scratch_.info;
    if (step_scratch_.terminated || step_scratch_.truncated) {
      ++episodes_finished_;
      result->final_observations.col(i) = step_scratch_.observation;
      COSAFE_RETURN_IF_ERROR(
          AnnotateEnv(envs_[k]->Reset(NextEpisodeSeed(i), &obs_scratch_), "auto-reset ", i));
      result->observations.col(i) = obs_scratch_;
    } else {
      result->observations.col(i) = step_scratch_.observation;
    }
  }
  return absl::OkStatus();
}

}  // namespace cosafe::sim
