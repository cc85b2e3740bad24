#include "libs/rl/evaluate.h"

#include <cmath>
#include <memory>

#include "absl/strings/str_cat.h"
#include "libs/core/random.h"
#include "libs/core/status.h"

namespace cosafe::rl {

absl::StatusOr<EvalResult> Evaluate(Algorithm& algorithm, const sim::EnvFactory& factory,
                                    const EvalOptions& options) {
  if (options.episodes < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("episodes must be >= 1, got ", options.episodes));
  }
  if (options.max_episode_steps < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_episode_steps must be >= 1, got ", options.max_episode_steps));
  }
  if (!factory) return absl::InvalidArgumentError("eval env factory is empty");
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::Env> env, factory());
  if (env == nullptr) return absl::InvalidArgumentError("eval env factory returned null");

  EvalResult out;
  out.episodes = options.episodes;
  out.records.reserve(static_cast<size_t>(options.episodes));
  out.final_states.reserve(static_cast<size_t>(options.episodes));
  out.initial_states.reserve(static_cast<size_t>(options.episodes));
  Eigen::VectorXd obs;
  Eigen::MatrixXd obs_batch(env->observation_space().dim(), 1);
  Eigen::MatrixXd action_batch;
  Eigen::VectorXd action(env->action_space().dim());
  sim::StepResult step;
  for (int k = 0; k < options.episodes; ++k) {
    const std::string where = absl::StrCat("evaluation episode ", k);
    COSAFE_RETURN_IF_ERROR(core::Annotate(
        env->Reset(core::DeriveSeed(options.seed, static_cast<uint64_t>(k)), &obs), where));
    out.initial_states.push_back(env->State());
    EpisodeRecord rec;
    bool done = false;
    while (!done) {
      if (rec.length >= options.max_episode_steps) {
        return absl::InternalError(absl::StrCat(where, ": did not end within ",
                                                options.max_episode_steps, " steps"));
      }
      obs_batch.col(0) = obs;
      COSAFE_RETURN_IF_ERROR(
          core::Annotate(algorithm.Act(obs_batch, options.deterministic, &action_batch), where));
      action = action_batch.col(0);
      COSAFE_RETURN_IF_ERROR(core::Annotate(env->Step(action, &step), where));
      rec.ret += step.reward;
      rec.cost += step.info.cost;
      rec.length += 1;
      rec.unsafe = rec.unsafe || step.info.unsafe;
      done = step.terminated || step.truncated;
      if (done) {
        rec.goal_reached = step.info.goal_reached;
        rec.truncated = step.truncated && !step.terminated;
      }
      obs = step.observation;
    }
    out.records.push_back(rec);
    out.final_states.push_back(env->State());
  }
  const double n = static_cast<double>(options.episodes);
  double sum = 0.0, sum_sq = 0.0;
  for (const EpisodeRecord& r : out.records) {
    sum += r.ret;
    out.success_rate += r.goal_reached ? 1.0 : 0.0;
    out.safety_rate += r.unsafe ? 0.0 : 1.0;
    out.mean_cost += r.cost;
    out.mean_length += static_cast<double>(r.length);
  }
  out.mean_return = sum / n;
  for (const EpisodeRecord& r : out.records) {
    sum_sq += (r.ret - out.mean_return) * (r.ret - out.mean_return);
  }
  out.std_return = std::sqrt(sum_sq / n);
  out.success_rate /= n;
  out.safety_rate /= n;
  out.mean_cost /= n;
  out.mean_length /= n;
  return out;
}

}  // namespace cosafe::rl
