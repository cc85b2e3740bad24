#include "libs/rl/trainer.h"

#include <chrono>
#include <limits>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"

namespace cosafe::rl {
namespace {

absl::Status RequireEvery(absl::string_view field, int64_t value) {
  if (value < 0) {
    return absl::InvalidArgumentError(absl::StrCat(field, " must be >= 0, got ", value));
  }
  return absl::OkStatus();
}

// True when (prev, now] contains a multiple of `every` (every > 0).
bool Crossed(int64_t prev, int64_t now, int64_t every) {
  return every > 0 && now / every > prev / every;
}

}  // namespace

absl::Status ValidateTrainerOptions(const TrainerOptions& o) {
  if (o.total_steps < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("total_steps must be >= 1, got ", o.total_steps));
  }
  COSAFE_RETURN_IF_ERROR(RequireEvery("eval_every_steps", o.eval_every_steps));
  COSAFE_RETURN_IF_ERROR(RequireEvery("progress_every_steps", o.progress_every_steps));
  COSAFE_RETURN_IF_ERROR(RequireEvery("checkpoint_every_steps", o.checkpoint_every_steps));
  if (o.eval_episodes < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("eval_episodes must be >= 1, got ", o.eval_episodes));
  }
  if (o.checkpoint_every_steps > 0 && o.checkpoint_path.empty()) {
    return absl::InvalidArgumentError("checkpoint_every_steps > 0 needs a checkpoint_path");
  }
  return absl::OkStatus();
}

absl::StatusOr<TrainProgress> Train(Algorithm& algorithm, sim::VecEnv& train_env,
                                    const sim::EnvFactory& eval_factory,
                                    const TrainerOptions& options,
                                    const ProgressCallback& callback) {
  COSAFE_RETURN_IF_ERROR(ValidateTrainerOptions(options));
  if (options.eval_every_steps > 0 && !eval_factory) {
    return absl::InvalidArgumentError("eval_every_steps > 0 needs an eval env factory");
  }
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<TrainContext> ctx,
                          TrainContext::Create(&train_env, options.total_steps));
  COSAFE_RETURN_IF_ERROR(core::Annotate(algorithm.BeginTraining(*ctx), algorithm.name()));

  const double nan = std::numeric_limits<double>::quiet_NaN();
  TrainProgress progress;
  progress.total_steps = options.total_steps;
  progress.eval_mean_return = progress.eval_std_return = progress.eval_success_rate = nan;
  progress.eval_safety_rate = progress.eval_mean_cost = progress.eval_mean_length = nan;

  const auto start = std::chrono::steady_clock::now();
  auto fill = [&]() {
    const EpisodeTracker& ep = ctx->episodes();
    progress.steps = ctx->steps();
    progress.episodes = ep.episodes();
    progress.mean_return = ep.mean_return();
    progress.mean_cost = ep.mean_cost();
    progress.mean_length = ep.mean_length();
    progress.success_rate = ep.success_rate();
    progress.unsafe_rate = ep.unsafe_rate();
    progress.elapsed_seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    progress.steps_per_second = progress.elapsed_seconds > 0
                                    ? static_cast<double>(progress.steps) / progress.elapsed_seconds
                                    : 0.0;
    progress.metrics.clear();
    algorithm.AppendMetrics(&progress.metrics);
  };
  auto evaluate = [&]() -> absl::Status {
    EvalOptions eo;
    eo.episodes = options.eval_episodes;
    eo.seed = options.eval_seed;
    eo.deterministic = options.eval_deterministic;
    COSAFE_ASSIGN_OR_RETURN(EvalResult r, Evaluate(algorithm, eval_factory, eo));
    progress.eval_steps = ctx->steps();
    progress.eval_mean_return = r.mean_return;
    progress.eval_std_return = r.std_return;
    progress.eval_success_rate = r.success_rate;
    progress.eval_safety_rate = r.safety_rate;
    progress.eval_mean_cost = r.mean_cost;
    progress.eval_mean_length = r.mean_length;
    progress.evaluated_now = true;
    return absl::OkStatus();
  };
  // Training time excludes nothing: steps_per_second is the end-to-end rate.

  while (ctx->steps() < options.total_steps) {
    const int64_t before = ctx->steps();
    COSAFE_RETURN_IF_ERROR(core::Annotate(algorithm.Step(*ctx), algorithm.name()));
    const int64_t now = ctx->steps();
    if (now <= before) {
      return absl::InternalError(
          absl::StrCat(algorithm.name(), ": Step did not advance the environment"));
    }
    progress.evaluated_now = false;
    if (Crossed(before, now, options.eval_every_steps)) COSAFE_RETURN_IF_ERROR(evaluate());
    const bool report = options.progress_every_steps == 0 ||
                        Crossed(before, now, options.progress_every_steps) ||
                        progress.evaluated_now;
    if (now >= options.total_steps) break;  // the final report follows
    if (report && callback) {
      fill();
      callback(progress);
    }
    if (Crossed(before, now, options.checkpoint_every_steps)) {
      COSAFE_RETURN_IF_ERROR(SaveAlgorithmCheckpoint(algorithm, options.checkpoint_path, now));
    }
  }
  if (options.eval_every_steps > 0 && progress.eval_steps != ctx->steps()) {
    COSAFE_RETURN_IF_ERROR(evaluate());
  }
  if (!options.checkpoint_path.empty()) {
    COSAFE_RETURN_IF_ERROR(
        SaveAlgorithmCheckpoint(algorithm, options.checkpoint_path, ctx->steps()));
  }
  fill();
  progress.final = true;
  if (callback) callback(progress);
  return progress;
}

}  // namespace cosafe::rl
