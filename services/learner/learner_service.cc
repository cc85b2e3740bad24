#include "services/learner/learner_service.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <optional>
#include <utility>

#include "absl/cleanup/cleanup.h"
#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/strip.h"
#include "absl/time/clock.h"
#include "libs/core/logging.h"
#include "libs/core/status.h"
#include "libs/experiment/algorithm_factory.h"
#include "libs/experiment/policy_eval.h"
#include "libs/experiment/q_filter_recipe.h"
#include "libs/rl/evaluate.h"
#include "libs/rl/off_policy.h"
#include "libs/core/random.h"
#include "libs/experiment/co_safe_spec.h"
#include "libs/experiment/q_filter_spec.h"
#include "libs/experiment/spec_convert.h"
#include "libs/experiment/spec_validate.h"
#include "libs/nn/checkpoint.h"
#include "libs/sim/vec_env.h"
#include "services/common/policy_loader.h"
#include "services/learner/co_safe_run.h"
#include "services/learner/limb_evaluation.h"
#include "services/learner/point_buffer.h"
#include "services/learner/transition_joiner.h"

namespace cosafe::services {
namespace {

namespace v1 = ::cosafe::experiment::v1;
using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}


absl::StatusOr<transport::PolicyUpdate> MakePolicyUpdate(const rl::Algorithm& agent,
                                                        const std::string& run_id,
                                                        const std::string& policy,
                                                        uint64_t version, int64_t steps) {
  nn::ckpt_pb::Checkpoint ckpt = nn::NewCheckpoint(agent.name(), steps);
  COSAFE_RETURN_IF_ERROR(agent.SaveCheckpoint(&ckpt));
  transport::PolicyUpdate u;
  u.run_id = run_id;
  u.policy = policy;
  u.version = version;
  u.trained_steps = static_cast<uint64_t>(steps);
  u.format = kCheckpointFormat;
  const std::string bytes = nn::EncodeCheckpoint(ckpt);
  u.checkpoint.assign(bytes.begin(), bytes.end());
  return u;
}

void AddEval(const experiment::PolicyEval& e, int64_t step, PointBuffer* points) {
  const std::string p = absl::StrCat("eval/", e.policy, "/");
  points->Add(p + "safety_rate", step, e.safety_rate);
  points->Add(p + "mean_return", step, e.mean_return);
  points->Add(p + "std_return", step, e.std_return);
  points->Add(p + "success_rate", step, e.success_rate);
  points->Add(p + "mean_length", step, e.mean_length);
  points->Add(p + "episodes", step, e.episodes);
  if (e.decisions > 0) {
    points->Add(p + "interventions", step, static_cast<double>(e.interventions));
    points->Add(p + "decisions", step, static_cast<double>(e.decisions));
    points->Add(p + "intervention_rate", step,
                static_cast<double>(e.interventions) / static_cast<double>(e.decisions));
  }
}

void AddSafeSet(absl::string_view name, const experiment::SafeSetStats& s, int64_t step,
                PointBuffer* points) {
  const std::string p = absl::StrCat("safe_set/", name, "/");
  points->Add(p + "share_inside", step, s.share_inside);
  points->Add(p + "coverage", step, s.coverage);
  points->Add(p + "cells", step, static_cast<double>(s.learned_cells));
  points->Add(p + "threshold", step, s.threshold);
}

// The learner's side of the Transition topic: converts each batch into the
// VecStepResult the algorithms consume, checks that no step is missing,
// and turns finished episodes into store records.
class TransitionFeed {
 public:
  explicit TransitionFeed(int num_envs)
      : n_(num_envs),
        ret_(static_cast<size_t>(num_envs), 0.0),
        cost_(static_cast<size_t>(num_envs), 0.0),
        length_(static_cast<size_t>(num_envs), 0),
        unsafe_(static_cast<size_t>(num_envs), 0) {
    const auto n = static_cast<size_t>(num_envs);
    res_.infos.resize(n);
    res_.terminated.resize(n);
    res_.truncated.resize(n);
  }

  // `steps_after`: env transitions trained on once this batch counts.
  absl::Status Accept(const transport::TransitionBatch& t, int64_t steps_after) {
    if (t.step != expected_step_) {
      return absl::DataLossError(absl::StrCat("transition of step ", t.step, " arrived, expected ",
                                              expected_step_, ": a transition was lost"));
    }
    if (t.num_envs() != n_) {
      return absl::InvalidArgumentError(absl::StrCat("transition of step ", t.step, " has ",
                                                     t.num_envs(), " envs, expected ", n_));
    }
    ++expected_step_;
    res_.observations = t.next_obs;
    res_.final_observations = t.next_obs;
    res_.rewards = t.reward;
    for (int i = 0; i < n_; ++i) {
      const size_t si = static_cast<size_t>(i);
      res_.terminated[si] = t.terminated[si];
      res_.truncated[si] = t.truncated[si];
      res_.infos[si] = sim::StepInfo{};
      res_.infos[si].cost = t.cost[i];
      res_.infos[si].unsafe = t.unsafe[si] != 0;
      res_.infos[si].signed_distance = t.signed_distance[i];
      ret_[si] += t.reward[i];
      cost_[si] += t.cost[i];
      ++length_[si];
      unsafe_[si] |= t.unsafe[si];
      if (t.terminated[si] != 0 || t.truncated[si] != 0) {
        store::EpisodeRecord e;
        e.phase = store::EpisodePhase::kTrain;
        e.episode = episodes_++;
        e.step = steps_after;
        e.episode_return = ret_[si];
        e.cost = cost_[si];
        e.length = length_[si];
        e.violated = unsafe_[si] != 0;
        finished_.push_back(e);
        ret_[si] = cost_[si] = 0.0;
        length_[si] = 0;
        unsafe_[si] = 0;
      }
    }
    return absl::OkStatus();
  }
  const sim::VecStepResult& result() const { return res_; }
  std::vector<store::EpisodeRecord> TakeEpisodes() {
    std::vector<store::EpisodeRecord> out;
    out.swap(finished_);
    return out;
  }

 private:
  int n_;
  uint64_t expected_step_ = 0;
  int64_t episodes_ = 0;
  sim::VecStepResult res_;
  std::vector<double> ret_, cost_;
  std::vector<int64_t> length_;
  std::vector<uint8_t> unsafe_;
  std::vector<store::EpisodeRecord> finished_;
};

constexpr uint64_t kEnvShardSeedStream = 31;

// A run's env-sims (env_id 0..k-1) and the joiner of their transitions.
struct EnvSimShards {
  EnvSimRunConfig base;            // the run-level config
  std::vector<EnvSimRunConfig> configs;  // as started, per env_id
  TransitionJoiner joiner;
  int restarts = 0;                // env-sims configured again (RecoverEnvSim)
};

// Starts the run's env-sims (ClusterControl::EnvSimCount of them) with
// `num_envs` instances split over them. Shard 0 keeps the run's VecEnv
// seed; shard k > 0 uses DeriveSeed(seed, 31 + k). Each shard's budget is
// the vector steps the run needs times its instances.
// How long an env-sim's start waits for the learner's Transition
// subscription to match its publisher (EnvSimRunConfig::before_start).
constexpr absl::Duration kTransitionMatchTimeout = absl::Seconds(15);

// The before_start of env_id k: waits until `transitions` has matched at
// least k + 1 publishers (env-sims 0..k are configured).
std::function<absl::Status()> WaitForTransitionPublishers(
    transport::Subscriber<transport::TransitionBatch>& transitions, int k) {
  return [&transitions, k]() -> absl::Status {
    const absl::Time until = absl::Now() + kTransitionMatchTimeout;
    while (transitions.matched_publishers() < k + 1) {
      if (absl::Now() >= until) {
        return absl::DeadlineExceededError(absl::StrCat(
            "the learner's Transition subscription matched ", transitions.matched_publishers(),
            " publisher(s) within ", absl::FormatDuration(kTransitionMatchTimeout), ", expected ",
            k + 1, " (are the env-sims on the learner's transport and domain?)"));
      }
      absl::SleepFor(absl::Milliseconds(5));
    }
    return absl::OkStatus();
  };
}

absl::StatusOr<EnvSimShards> StartEnvSims(
    ClusterControl* cluster, const EnvSimRunConfig& base, int num_envs,
    transport::Subscriber<transport::TransitionBatch>& transitions) {
  // More env-sims than instances: the extra ones stay idle for this run.
  COSAFE_ASSIGN_OR_RETURN(const std::vector<int> shards,
                          SplitEnvs(num_envs, std::min(cluster->EnvSimCount(), num_envs)));
  COSAFE_ASSIGN_OR_RETURN(TransitionJoiner joiner, TransitionJoiner::Create(shards));
  EnvSimShards out{base, {}, std::move(joiner)};
  const int64_t vector_steps = (base.max_transitions + num_envs - 1) / num_envs;
  for (size_t k = 0; k < shards.size(); ++k) {
    EnvSimRunConfig env = base;
    env.env_id = static_cast<uint32_t>(k);
    env.num_envs = shards[k];
    env.seed = k == 0 ? base.seed : core::DeriveSeed(base.seed, kEnvShardSeedStream + k);
    env.max_transitions = shards.size() == 1 ? base.max_transitions : vector_steps * shards[k];
    env.before_start = WaitForTransitionPublishers(transitions, static_cast<int>(k));
    COSAFE_RETURN_IF_ERROR(cluster->StartEnvSim(env));
    out.configs.push_back(env);
  }
  return out;
}

// Silence from the lagging env-sim this long: ask the cluster whether it
// lost the run (its process was killed and restarted) and start it again.
constexpr absl::Duration kEnvSimRecoveryCheck = absl::Seconds(2);
constexpr uint64_t kEnvRestartSeedStream = 1000;

// Asks the cluster to restart the lagging env-sim from the next step the
// joiner expects of it, with the rest of its budget and a fresh seed (its
// interrupted episodes are gone; new ones start from a reset).
void RecoverLaggingEnvSim(ClusterControl* cluster, EnvSimShards& shards) {
  const uint32_t k = shards.joiner.lagging_shard();
  EnvSimRunConfig again = shards.configs[k];
  const uint64_t next = shards.joiner.next_step(k);
  again.first_step = next;
  again.max_transitions = std::max<int64_t>(
      0, shards.configs[k].max_transitions - static_cast<int64_t>(next) * again.num_envs);
  again.seed = core::DeriveSeed(shards.configs[k].seed,
                                kEnvRestartSeedStream + static_cast<uint64_t>(shards.restarts));
  if (again.max_transitions == 0) return;
  if (cluster->RecoverEnvSim(again)) {
    ++shards.restarts;
    COSAFE_LOG_WARN("learner: run {}: env-sim env_id {} lost the run; started again at step {}",
                    again.run_id, k, next);
  }
}

// The next joined vector step; DeadlineExceeded when no transition came for
// `timeout` (at env step `steps`). Every kEnvSimRecoveryCheck of silence
// the lagging env-sim is checked for a restart (RecoverLaggingEnvSim).
absl::StatusOr<transport::TransitionBatch> NextTransition(
    transport::Subscriber<transport::TransitionBatch>& sub, ClusterControl* cluster,
    EnvSimShards& shards, absl::Duration timeout, int64_t steps) {
  TransitionJoiner& joiner = shards.joiner;
  // The timeout counts from the last joined step: one shard that stopped
  // cannot hide behind the others' batches.
  const absl::Time deadline = absl::Now() + timeout;
  absl::Time next_check = absl::Now() + kEnvSimRecoveryCheck;
  for (;;) {
    if (std::optional<transport::TransitionBatch> joined = joiner.Pop()) return *std::move(joined);
    const absl::Time now = absl::Now();
    if (now >= deadline) {
      return absl::DeadlineExceededError(absl::StrCat(
          "no transition from env-sim", joiner.num_shards() > 1 ? " env_id " : "",
          joiner.num_shards() > 1 ? absl::StrCat(joiner.lagging_shard()) : "", " for ",
          absl::FormatDuration(timeout), " (at env step ", steps, ")"));
    }
    if (now >= next_check) {
      // Re-armed only here and by a joined step (the return above): the
      // other shards' batches keep arriving while one env-sim is dead.
      RecoverLaggingEnvSim(cluster, shards);
      next_check = absl::Now() + kEnvSimRecoveryCheck;
      continue;  // the recovery took time: re-read the clock
    }
    std::optional<transport::TransitionBatch> t = sub.Take(std::min(deadline, next_check) - now);
    if (!t.has_value()) continue;
    COSAFE_RETURN_IF_ERROR(joiner.Push(*std::move(t)));
  }
}

}  // namespace

absl::Status ValidateLearnerOptions(const LearnerOptions& o) {
  if (o.transition_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError("LearnerOptions.transition_timeout must be > 0");
  }
  if (o.policy_sync_every < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("LearnerOptions.policy_sync_every must be >= 1, got ", o.policy_sync_every));
  }
  if (o.metrics_every_steps < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "LearnerOptions.metrics_every_steps must be >= 1, got ", o.metrics_every_steps));
  }
  if (o.eval_trajectories < 0) {
    return absl::InvalidArgumentError("LearnerOptions.eval_trajectories must be >= 0");
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<LearnerService>> LearnerService::Create(transport::Bus* bus,
                                                                       ClusterControl* cluster,
                                                                       MetricsClient* metrics,
                                                                       LearnerOptions options) {
  if (bus == nullptr || cluster == nullptr || metrics == nullptr) {
    return absl::InvalidArgumentError("LearnerService: bus, cluster and metrics are required");
  }
  COSAFE_RETURN_IF_ERROR(ValidateLearnerOptions(options));
  return std::unique_ptr<LearnerService>(
      new LearnerService(bus, cluster, metrics, std::move(options)));
}

LearnerService::LearnerService(transport::Bus* bus, ClusterControl* cluster,
                               MetricsClient* metrics, LearnerOptions options)
    : bus_(bus), cluster_(cluster), metrics_(metrics), options_(std::move(options)) {}

LearnerService::~LearnerService() { Stop(); }

absl::Status LearnerService::Start() {
  absl::MutexLock lock(&mu_);
  if (started_) return absl::FailedPreconditionError("learner: already started");
  started_ = true;
  worker_ = std::thread([this] { WorkerLoop(); });
  return absl::OkStatus();
}

void LearnerService::Stop() {
  {
    absl::MutexLock lock(&mu_);
    if (!started_) return;
    stopping_ = true;
    for (auto& [id, run] : runs_) run->cancel = true;
  }
  if (worker_.joinable()) worker_.join();
}

void LearnerService::SetProgressCallback(ProgressCallback callback) {
  absl::MutexLock lock(&mu_);
  callback_ = std::move(callback);
}

absl::StatusOr<int64_t> LearnerService::CheckSpec(const v1::ExperimentSpec& spec) {
  COSAFE_RETURN_IF_ERROR(experiment::ValidateSpec(spec));
  int64_t total = 0;
  if (experiment::IsCoSafeRecipeSpec(spec)) {
    for (uint64_t seed : experiment::RunSeeds(spec)) {
      COSAFE_ASSIGN_OR_RETURN(const experiment::CoSafeRecipeOptions o,
                              experiment::ToCoSafeRecipeOptions(spec, seed));
      total = 0;
      for (const experiment::CoSafeStage& stage : o.stages) total += stage.total_steps;
    }
    return total;
  }
  if (experiment::IsQFilterRecipeSpec(spec)) {
    for (uint64_t seed : experiment::RunSeeds(spec)) {
      COSAFE_ASSIGN_OR_RETURN(const experiment::QFilterRecipeOptions o,
                              experiment::ToQFilterRecipeOptions(spec, seed));
      total = o.total_steps;
    }
    return total;
  }
  const auto refuse = [&](absl::string_view what) {
    return absl::UnimplementedError(absl::StrCat(
        "experiment \"", spec.name(), "\": ", what,
        " is not wired into the service pipeline yet (it runs the Q-filter recipe and "
        "off-policy algorithms with safety mode none)"));
  };
  const v1::SafetyMode mode = spec.safety().mode();
  if (mode != v1::SAFETY_MODE_UNSPECIFIED && mode != v1::SAFETY_MODE_NONE) {
    return refuse(absl::StrCat("safety.mode ", v1::SafetyMode_Name(mode)));
  }
  if (spec.budget().stages_size() > 1) return refuse("a curriculum (budget.stages)");
  if (!spec.algorithm().checkpoint().empty()) return refuse("algorithm.checkpoint");
  const std::vector<v1::CurriculumStage> stages = experiment::Stages(spec);
  for (uint64_t seed : experiment::RunSeeds(spec)) {
    COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<rl::Algorithm> algo,
                            experiment::MakeTaskAlgorithm(spec, seed));
    if (dynamic_cast<rl::OffPolicyAlgorithm*>(algo.get()) == nullptr) {
      return refuse(absl::StrCat("algorithm ", algo->name(),
                                 " (on-policy: needs the behaviour log-probs with each "
                                 "transition)"));
    }
  }
  COSAFE_ASSIGN_OR_RETURN(const rl::TrainerOptions trainer, experiment::ToTrainerOptions(spec, 0, 0));
  total = trainer.total_steps;
  return total;
}

absl::StatusOr<std::vector<std::string>> LearnerService::Submit(const v1::ExperimentSpec& spec,
                                                                const std::string& spec_text) {
  COSAFE_ASSIGN_OR_RETURN(const int64_t total_steps, CheckSpec(spec));
  const std::vector<uint64_t> seeds = experiment::RunSeeds(spec);
  {
    absl::MutexLock lock(&mu_);
    if (!started_ || stopping_) return absl::FailedPreconditionError("learner: not running");
  }
  const std::map<std::string, std::string> params = experiment::SpecParams(spec);
  std::vector<std::string> ids;
  for (size_t k = 0; k < seeds.size(); ++k) {
    const std::string run_name =
        seeds.size() == 1 ? spec.name() : absl::StrCat(spec.name(), "-seed", seeds[k]);
    COSAFE_ASSIGN_OR_RETURN(std::string run_id,
                            metrics_->CreateRun(spec.name(), run_name, spec_text, seeds[k]));
    COSAFE_RETURN_IF_ERROR(metrics_->LogParams(run_id, params));
    std::map<std::string, std::string> tags = {
        {"recipe", experiment::IsCoSafeRecipeSpec(spec)     ? "co_safe"
                   : experiment::IsQFilterRecipeSpec(spec) ? "q_filter"
                                                           : "off_policy"},
        {"seed", absl::StrCat(seeds[k])}};
    if (!options_.instance_id.empty()) tags["learner"] = options_.instance_id;
    COSAFE_RETURN_IF_ERROR(metrics_->SetTags(run_id, tags));
    auto run = std::make_shared<Run>();
    run->run_id = run_id;
    run->spec = spec;
    run->seed = seeds[k];
    run->progress.run_id = run_id;
    run->progress.total_steps = total_steps;
    absl::MutexLock lock(&mu_);
    runs_[run_id] = run;
    queue_.push_back(run);
    ids.push_back(std::move(run_id));
  }
  return ids;
}

absl::Status LearnerService::Cancel(const std::string& run_id) {
  absl::MutexLock lock(&mu_);
  auto it = runs_.find(run_id);
  if (it == runs_.end()) return absl::NotFoundError(absl::StrCat("no run ", run_id));
  if (it->second->ended) {
    return absl::FailedPreconditionError(absl::StrCat("run ", run_id, " already ended"));
  }
  it->second->cancel = true;
  return absl::OkStatus();
}

absl::StatusOr<RunProgress> LearnerService::GetProgress(const std::string& run_id) const {
  absl::MutexLock lock(&mu_);
  auto it = runs_.find(run_id);
  if (it == runs_.end()) return absl::NotFoundError(absl::StrCat("no run ", run_id));
  return it->second->progress;
}

absl::Status LearnerService::Wait(const std::string& run_id, absl::Duration timeout) {
  absl::MutexLock lock(&mu_);
  auto it = runs_.find(run_id);
  if (it == runs_.end()) return absl::NotFoundError(absl::StrCat("no run ", run_id));
  Run* run = it->second.get();
  const auto ended = [run]() ABSL_NO_THREAD_SAFETY_ANALYSIS { return run->ended; };
  if (!mu_.AwaitWithTimeout(absl::Condition(&ended), timeout)) {
    return absl::DeadlineExceededError(absl::StrCat("run ", run_id, " still running"));
  }
  return run->final_status;
}

void LearnerService::Report(Run& run, const RunProgress& progress) {
  ProgressCallback cb;
  {
    absl::MutexLock lock(&mu_);
    run.progress = progress;
    cb = callback_;
  }
  if (cb) cb(progress);
}

void LearnerService::WorkerLoop() {
  for (;;) {
    std::shared_ptr<Run> run;
    {
      absl::MutexLock lock(&mu_);
      mu_.Await(absl::Condition(
          +[](LearnerService* s) ABSL_NO_THREAD_SAFETY_ANALYSIS {
            return !s->queue_.empty() || s->stopping_;
          },
          this));
      if (queue_.empty()) return;
      run = queue_.front();
      queue_.pop_front();
    }
    absl::Status status = run->cancel ? absl::CancelledError("cancelled before it started")
                                      : Execute(*run);
    cluster_->StopRun(run->run_id);
    if (absl::Status f = metrics_->Flush(); !f.ok() && status.ok()) status = f;
    store::RunStatus final = store::RunStatus::kFinished;
    if (absl::IsCancelled(status)) {
      final = store::RunStatus::kCancelled;
    } else if (!status.ok()) {
      final = store::RunStatus::kFailed;
    }
    if (absl::Status s = metrics_->SetRunStatus(run->run_id, final, status.message()); !s.ok()) {
      COSAFE_LOG_ERROR("learner: run {}: cannot record its status: {}", run->run_id,
                       s.ToString());
      if (status.ok()) status = s;
    }
    if (!status.ok()) COSAFE_LOG_WARN("learner: run {} ended: {}", run->run_id, status.ToString());
    RunProgress p;
    ProgressCallback cb;
    {
      absl::MutexLock lock(&mu_);
      run->progress.status = final;
      run->progress.message = std::string(status.message());
      if (status.ok()) run->progress.phase = "done";
      p = run->progress;
      cb = callback_;
    }
    // The final report reaches the callback before Wait() returns.
    if (cb) cb(p);
    absl::MutexLock lock(&mu_);
    run->final_status = status;
    run->ended = true;
  }
}

absl::Status LearnerService::Execute(Run& run) {
  if (experiment::IsCoSafeRecipeSpec(run.spec)) return ExecuteCoSafe(run);
  return experiment::IsQFilterRecipeSpec(run.spec) ? ExecuteQFilter(run) : ExecuteOffPolicy(run);
}

absl::Status LearnerService::ExecuteCoSafe(Run& run) {
  const Clock::time_point start = Clock::now();
  const std::string& run_id = run.run_id;
  COSAFE_ASSIGN_OR_RETURN(experiment::CoSafeRecipeOptions opts,
                          experiment::ToCoSafeRecipeOptions(run.spec, run.seed));
  opts.progress_every_steps = options_.metrics_every_steps;
  absl::Status log_status;
  const auto on_progress = [&](const experiment::CoSafeProgress& c) {
    RunProgress p;
    p.run_id = run_id;
    p.phase = c.phase == "train" ? absl::StrCat("train/", c.stage_name) : c.phase;
    p.steps = c.steps;
    p.total_steps = c.total_steps;
    p.episodes = c.episodes;
    p.mean_return = c.mean_return;
    p.safety_rate = 1.0 - c.unsafe_rate;
    p.steps_per_second = c.steps_per_second;
    p.elapsed_seconds = SecondsSince(start);
    p.eta_seconds =
        c.steps_per_second > 0.0
            ? static_cast<double>(std::max<int64_t>(c.total_steps - c.steps, 0)) / c.steps_per_second
            : std::numeric_limits<double>::quiet_NaN();
    if (c.phase == "train" && log_status.ok()) {
      PointBuffer points;
      const std::string stage = absl::StrCat("train/", c.stage_name, "/");
      points.Add(stage + "mean_return", c.steps, c.mean_return);
      points.Add(stage + "success_rate", c.steps, c.success_rate);
      points.Add("train/mean_return", c.steps, c.mean_return);
      points.Add("train/success_rate", c.steps, c.success_rate);
      points.Add("train/safety_rate", c.steps, 1.0 - c.unsafe_rate);
      points.Add("train/mean_length", c.steps, c.mean_length);
      points.Add("train/episodes", c.steps, static_cast<double>(c.episodes));
      points.Add("train/steps_per_second", c.steps, c.steps_per_second);
      points.Add("train/stage", c.steps, c.stage);
      for (const rl::Metric& m : c.metrics) points.Add("ppo/" + m.name, c.steps, m.value);
      log_status = metrics_->LogMetricsAsync(run_id, points.Take());
    }
    Report(run, p);
    return !run.cancel.load();
  };
  COSAFE_ASSIGN_OR_RETURN(const experiment::CoSafeRecipeResult result,
                          experiment::RunCoSafeRecipe(opts, on_progress));
  COSAFE_RETURN_IF_ERROR(log_status);
  if (run.cancel) return absl::CancelledError("cancelled after the evaluation");
  return StoreCoSafeResult(*metrics_, run_id, opts, result, options_.eval_trajectories);
}

absl::Status LearnerService::ExecuteOffPolicy(Run& run) {
  const Clock::time_point start = Clock::now();
  const std::string& run_id = run.run_id;
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<rl::Algorithm> algo,
                          experiment::MakeTaskAlgorithm(run.spec, run.seed));
  auto* learner = dynamic_cast<rl::OffPolicyAlgorithm*>(algo.get());
  if (learner == nullptr) return absl::UnimplementedError("not an off-policy algorithm");
  COSAFE_ASSIGN_OR_RETURN(const rl::TrainerOptions trainer_options,
                          experiment::ToTrainerOptions(run.spec, 0, run.seed));
  const int64_t total = trainer_options.total_steps;
  const int n = run.spec.has_num_envs() ? run.spec.num_envs() : 1;
  const double unsafe_penalty = run.spec.algorithm().unsafe_penalty();  // <= 0 (spec_validate)
  sim::VecStepResult penalised;

  transport::SubscriberOptions sub_opts;
  sub_opts.run_id_filter = run_id;
  COSAFE_ASSIGN_OR_RETURN(auto transitions, bus_->CreateSubscriber<transport::TransitionBatch>(
                                                transport::kTransitionTopic, "batch", sub_opts));
  COSAFE_ASSIGN_OR_RETURN(auto policy_pub, bus_->CreatePublisher<transport::PolicyUpdate>(
                                               transport::kPolicyUpdateTopic, "policy"));
  uint64_t version = 0;
  int64_t steps = 0;
  const auto publish_policy = [&]() -> absl::Status {
    COSAFE_ASSIGN_OR_RETURN(auto update, MakePolicyUpdate(*algo, run_id, "task", ++version, steps));
    return policy_pub->Publish(std::move(update));
  };
  COSAFE_RETURN_IF_ERROR(publish_policy());
  PolicyRunConfig policy;
  policy.run_id = run_id;
  policy.spec = run.spec;
  policy.seed = run.seed;
  policy.primary_policy = "task";
  policy.random_steps = learner->schedule().learning_starts;
  COSAFE_RETURN_IF_ERROR(cluster_->StartPolicyServer(policy));
  SafetyFilterRunConfig filter;
  filter.run_id = run_id;
  filter.spec = run.spec;
  filter.seed = run.seed;
  filter.mode = v1::SAFETY_MODE_NONE;
  COSAFE_RETURN_IF_ERROR(cluster_->StartSafetyFilter(filter));
  EnvSimRunConfig env;
  env.run_id = run_id;
  env.spec = run.spec;
  env.seed = run.seed;
  env.max_transitions = total;
  COSAFE_ASSIGN_OR_RETURN(EnvSimShards env_sims, StartEnvSims(cluster_, env, n, *transitions));

  TransitionFeed feed(n);
  rl::EpisodeTracker tracker(n);
  int64_t vector_steps = 0;
  int64_t next_metrics = options_.metrics_every_steps;
  const Clock::time_point train_start = Clock::now();
  const auto progress_now = [&](absl::string_view phase) {
    RunProgress p;
    p.run_id = run_id;
    p.phase = std::string(phase);
    p.steps = steps;
    p.total_steps = total;
    p.episodes = tracker.episodes();
    p.mean_return = tracker.mean_return();
    p.safety_rate = 1.0 - tracker.unsafe_rate();
    const double s = SecondsSince(train_start);
    p.steps_per_second = s > 0.0 ? static_cast<double>(steps) / s : 0.0;
    p.elapsed_seconds = SecondsSince(start);
    p.eta_seconds = p.steps_per_second > 0.0
                        ? static_cast<double>(total - steps) / p.steps_per_second
                        : std::numeric_limits<double>::quiet_NaN();
    return p;
  };
  Report(run, progress_now("train"));
  while (steps < total) {
    if (run.cancel) return absl::CancelledError("cancelled during training");
    COSAFE_ASSIGN_OR_RETURN(
        std::optional<transport::TransitionBatch> t,
        NextTransition(*transitions, cluster_, env_sims, options_.transition_timeout, steps));
    COSAFE_RETURN_IF_ERROR(feed.Accept(*t, steps + n));
    steps += n;
    ++vector_steps;
    tracker.Observe(feed.result());
    const sim::VecStepResult* learn_from = &feed.result();
    if (unsafe_penalty != 0.0) {
      // Reward Penalty (Table 3.1): the algorithm's reward gets the penalty
      // on the step that enters X_unsafe; episodes and metrics keep the
      // task reward.
      penalised = feed.result();
      for (size_t i = 0; i < penalised.infos.size(); ++i) {
        if (penalised.infos[i].unsafe) penalised.rewards[static_cast<Eigen::Index>(i)] += unsafe_penalty;
      }
      learn_from = &penalised;
    }
    COSAFE_RETURN_IF_ERROR(learner->ObserveVecStep(t->obs, t->action, *learn_from, steps, total));
    if (vector_steps % options_.policy_sync_every == 0) COSAFE_RETURN_IF_ERROR(publish_policy());
    if (steps >= next_metrics || steps >= total) {
      while (next_metrics <= steps) next_metrics += options_.metrics_every_steps;
      const RunProgress p = progress_now("train");
      PointBuffer points;
      points.Add("train/mean_return", steps, p.mean_return);
      points.Add("train/safety_rate", steps, p.safety_rate);
      points.Add("train/mean_cost", steps, tracker.mean_cost());
      points.Add("train/episodes", steps, static_cast<double>(p.episodes));
      points.Add("train/steps_per_second", steps, p.steps_per_second);
      std::vector<rl::Metric> m;
      algo->AppendMetrics(&m);
      for (const rl::Metric& x : m) points.Add("task/" + x.name, steps, x.value);
      points.Add("pipeline/policy_version", steps, static_cast<double>(version));
      COSAFE_RETURN_IF_ERROR(metrics_->LogMetricsAsync(run_id, points.Take()));
      COSAFE_RETURN_IF_ERROR(metrics_->LogEpisodesAsync(run_id, feed.TakeEpisodes()));
      Report(run, p);
    }
  }
  const RunServiceStats stats = cluster_->Stats(run_id);
  cluster_->StopRun(run_id);
  const double train_seconds = SecondsSince(train_start);

  // Final deterministic evaluation on fresh environments.
  if (run.cancel) return absl::CancelledError("cancelled after training");
  RunProgress eval_progress = progress_now("eval");
  eval_progress.phase_total = 1;
  Report(run, eval_progress);
  COSAFE_ASSIGN_OR_RETURN(const sim::EnvFactory factory,
                          experiment::MakeEnvFactory(
                              experiment::EvaluationEnvironment(run.spec.environment())));
  const uint64_t eval_seed =
      run.spec.evaluation().seeds_size() > 0 ? run.spec.evaluation().seeds(0)
                                             : core::DeriveSeed(run.seed, 1'000'003);
  COSAFE_ASSIGN_OR_RETURN(const rl::EvalOptions eval_options,
                          experiment::ToEvalOptions(run.spec, eval_seed));
  const Clock::time_point eval_start = Clock::now();
  COSAFE_ASSIGN_OR_RETURN(const rl::EvalResult eval, rl::Evaluate(*algo, factory, eval_options));
  PointBuffer points;
  points.Add("eval/task/safety_rate", steps, eval.safety_rate);
  points.Add("eval/task/mean_return", steps, eval.mean_return);
  points.Add("eval/task/std_return", steps, eval.std_return);
  points.Add("eval/task/success_rate", steps, eval.success_rate);
  points.Add("eval/task/mean_length", steps, eval.mean_length);
  points.Add("eval/task/mean_cost", steps, eval.mean_cost);
  points.Add("eval/task/episodes", steps, eval.episodes);
  points.Add("pipeline/env_vector_steps", steps, static_cast<double>(stats.env_vector_steps));
  if (env_sims.restarts > 0) {
    points.Add("pipeline/env_sim_restarts", steps, static_cast<double>(env_sims.restarts));
  }
  points.Add("pipeline/policy_answered", steps, static_cast<double>(stats.policy_answered));
  points.Add("pipeline/policy_swaps", steps, static_cast<double>(stats.policy_swaps));
  points.Add("pipeline/filter_decisions", steps, static_cast<double>(stats.filter_decisions));
  points.Add("pipeline/policy_updates_published", steps, static_cast<double>(version));
  points.Add("time/train_seconds", steps, train_seconds);
  points.Add("time/eval_seconds", steps, SecondsSince(eval_start));
  points.Add("time/total_seconds", steps, SecondsSince(start));
  COSAFE_RETURN_IF_ERROR(metrics_->LogMetricsAsync(run_id, points.Take()));
  std::vector<store::EpisodeRecord> eval_episodes;
  for (size_t k = 0; k < eval.records.size(); ++k) {
    const rl::EpisodeRecord& r = eval.records[k];
    store::EpisodeRecord e;
    e.phase = store::EpisodePhase::kEval;
    e.episode = static_cast<int64_t>(k);
    e.step = steps;
    e.episode_return = r.ret;
    e.cost = r.cost;
    e.length = r.length;
    e.violated = r.unsafe;
    e.success = r.goal_reached;
    eval_episodes.push_back(e);
  }
  COSAFE_RETURN_IF_ERROR(metrics_->LogEpisodesAsync(run_id, std::move(eval_episodes)));
  nn::ckpt_pb::Checkpoint ckpt = nn::NewCheckpoint(algo->name(), steps);
  COSAFE_RETURN_IF_ERROR(algo->SaveCheckpoint(&ckpt));
  COSAFE_RETURN_IF_ERROR(metrics_->PutArtifact(run_id, "checkpoints/task.ckpt",
                                               "application/x-cosafe-checkpoint",
                                               nn::EncodeCheckpoint(ckpt)));
  RunProgress done = progress_now("eval");
  done.phase_done = done.phase_total = 1;
  Report(run, done);
  return metrics_->Flush();
}

absl::Status LearnerService::ExecuteQFilter(Run& run) {
  const Clock::time_point start = Clock::now();
  const std::string& run_id = run.run_id;
  COSAFE_ASSIGN_OR_RETURN(const experiment::QFilterRecipeOptions opts,
                          experiment::ToQFilterRecipeOptions(run.spec, run.seed));
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<experiment::QFilterCoTrainer> trainer,
                          experiment::QFilterCoTrainer::Create(opts));
  transport::SubscriberOptions sub_opts;
  sub_opts.run_id_filter = run_id;
  COSAFE_ASSIGN_OR_RETURN(auto transitions, bus_->CreateSubscriber<transport::TransitionBatch>(
                                                transport::kTransitionTopic, "batch", sub_opts));
  COSAFE_ASSIGN_OR_RETURN(auto policy_pub, bus_->CreatePublisher<transport::PolicyUpdate>(
                                               transport::kPolicyUpdateTopic, "policy"));
  uint64_t version = 0;
  double publish_seconds = 0.0;  // inside PolicyUpdate publishes (pipeline diagnostics)
  double wait_seconds = 0.0;     // waiting for the next joined transition
  const auto publish_policies = [&]() -> absl::Status {
    const Clock::time_point publish_start = Clock::now();
    const absl::Cleanup count = [&] { publish_seconds += SecondsSince(publish_start); };
    ++version;
    COSAFE_ASSIGN_OR_RETURN(auto task_update, MakePolicyUpdate(trainer->task(), run_id, "task",
                                                               version, trainer->steps()));
    COSAFE_RETURN_IF_ERROR(policy_pub->Publish(std::move(task_update)));
    COSAFE_ASSIGN_OR_RETURN(auto safety_update, MakePolicyUpdate(trainer->safety(), run_id,
                                                                 "safety", version,
                                                                 trainer->steps()));
    return policy_pub->Publish(std::move(safety_update));
  };
  COSAFE_RETURN_IF_ERROR(publish_policies());

  // The pipeline: training behaviour = task policy samples (uniform random
  // for the first learning_starts steps), safety policy for a share of the
  // episodes; the filter applies eq. 3.5 during training only when asked.
  PolicyRunConfig policy;
  policy.run_id = run_id;
  policy.spec = run.spec;
  policy.seed = run.seed;
  policy.primary_policy = "task";
  policy.secondary_policy = "safety";
  policy.secondary_episode_probability = opts.behaviour_safety_mix;
  policy.deterministic = false;
  policy.random_steps = trainer->task().schedule().learning_starts;
  COSAFE_RETURN_IF_ERROR(cluster_->StartPolicyServer(policy));
  SafetyFilterRunConfig filter;
  filter.run_id = run_id;
  filter.spec = run.spec;
  filter.seed = run.seed;
  filter.mode = opts.filter_during_training ? v1::SAFETY_MODE_Q_FILTER : v1::SAFETY_MODE_NONE;
  filter.eps2 = opts.train_eps2;
  COSAFE_RETURN_IF_ERROR(cluster_->StartSafetyFilter(filter));
  EnvSimRunConfig env;
  env.run_id = run_id;
  env.spec = run.spec;
  env.seed = opts.seed;
  env.max_transitions = opts.total_steps;
  COSAFE_ASSIGN_OR_RETURN(EnvSimShards env_sims,
                          StartEnvSims(cluster_, env, opts.num_envs, *transitions));

  // ---- training -----------------------------------------------------------
  TransitionFeed feed(opts.num_envs);
  int64_t next_metrics = options_.metrics_every_steps;
  const Clock::time_point train_start = Clock::now();
  const auto progress_now = [&](absl::string_view phase) {
    RunProgress p;
    p.run_id = run_id;
    p.phase = std::string(phase);
    p.steps = trainer->steps();
    p.total_steps = opts.total_steps;
    p.episodes = trainer->episodes().episodes();
    p.mean_return = trainer->episodes().mean_return();
    p.safety_rate = 1.0 - trainer->episodes().unsafe_rate();
    const double s = SecondsSince(train_start);
    p.steps_per_second = s > 0.0 ? static_cast<double>(p.steps) / s : 0.0;
    p.elapsed_seconds = SecondsSince(start);
    p.eta_seconds = p.steps_per_second > 0.0
                        ? static_cast<double>(p.total_steps - p.steps) / p.steps_per_second
                        : std::numeric_limits<double>::quiet_NaN();
    return p;
  };
  Report(run, progress_now("train"));
  while (trainer->steps() < opts.total_steps) {
    if (run.cancel) return absl::CancelledError("cancelled during training");
    const Clock::time_point wait_start = Clock::now();
    COSAFE_ASSIGN_OR_RETURN(
        std::optional<transport::TransitionBatch> t,
        NextTransition(*transitions, cluster_, env_sims, options_.transition_timeout,
                       trainer->steps()));
    wait_seconds += SecondsSince(wait_start);
    COSAFE_RETURN_IF_ERROR(feed.Accept(*t, trainer->steps() + t->num_envs()));
    COSAFE_RETURN_IF_ERROR(trainer->ObserveVecStep(t->obs, t->action, feed.result()));
    if (trainer->vector_steps() % options_.policy_sync_every == 0) {
      COSAFE_RETURN_IF_ERROR(publish_policies());
    }
    if (trainer->steps() >= next_metrics || trainer->steps() >= opts.total_steps) {
      while (next_metrics <= trainer->steps()) next_metrics += options_.metrics_every_steps;
      const RunProgress p = progress_now("train");
      PointBuffer points;
      const int64_t step = p.steps;
      points.Add("train/mean_return", step, p.mean_return);
      points.Add("train/safety_rate", step, p.safety_rate);
      points.Add("train/episodes", step, static_cast<double>(p.episodes));
      points.Add("train/steps_per_second", step, p.steps_per_second);
      std::vector<rl::Metric> m;
      trainer->task().AppendMetrics(&m);
      for (const rl::Metric& x : m) points.Add("task/" + x.name, step, x.value);
      m.clear();
      trainer->safety().AppendMetrics(&m);
      for (const rl::Metric& x : m) points.Add("safety/" + x.name, step, x.value);
      points.Add("safety/unsafe_states_fed", step,
                 static_cast<double>(trainer->unsafe_states_fed()));
      points.Add("pipeline/policy_version", step, static_cast<double>(version));
      COSAFE_RETURN_IF_ERROR(metrics_->LogMetricsAsync(run_id, points.Take()));
      COSAFE_RETURN_IF_ERROR(metrics_->LogEpisodesAsync(run_id, feed.TakeEpisodes()));
      Report(run, p);
    }
  }
  const RunServiceStats stats = cluster_->Stats(run_id);
  cluster_->StopRun(run_id);

  experiment::QFilterRecipeResult result;
  result.train_seconds = SecondsSince(train_start);
  result.train_steps = trainer->steps();
  result.train_episodes = trainer->episodes().episodes();
  result.safety_transitions = trainer->safety().replay_buffer().total_added();
  result.unsafe_states_fed = trainer->unsafe_states_fed();
  trainer->task().AppendMetrics(&result.task_metrics);
  trainer->safety().AppendMetrics(&result.safety_metrics);
  result.task_agent = trainer->ReleaseTask();
  result.safety_agent = trainer->ReleaseSafety();

  // ---- Alg. 1, evaluation, Fig. 3.4 --------------------------------------
  experiment::QFilterRecipeOptions finish = opts;
  finish.eval_trajectories = options_.eval_trajectories;
  const auto on_phase = [&](const experiment::QFilterProgress& q) {
    if (q.phase == "done") return;
    RunProgress p = progress_now(q.phase);
    p.steps = result.train_steps;
    p.steps_per_second = result.train_seconds > 0.0
                             ? static_cast<double>(result.train_steps) / result.train_seconds
                             : 0.0;
    p.eta_seconds = std::numeric_limits<double>::quiet_NaN();
    p.phase_done = q.phase_done;
    p.phase_total = q.phase_total;
    Report(run, p);
  };
  if (run.cancel) return absl::CancelledError("cancelled after training");
  // Table 3.2: task policies trained here without the safety agent.
  std::vector<std::unique_ptr<rl::Algorithm>> wrapped_agents;
  std::vector<experiment::WrappedPolicy> wrapped;
  const v1::Evaluation& ev = run.spec.evaluation();
  const int64_t wrap_steps = ev.has_wrap_steps() ? ev.wrap_steps() : 20'000;
  for (int i = 0; i < ev.wrap_size(); ++i) {
    const v1::Algorithm& algo = ev.wrap(i);
    const std::string name = absl::AsciiStrToLower(
        std::string(absl::StripPrefix(v1::AlgorithmKind_Name(algo.kind()), "ALGORITHM_KIND_")));
    RunProgress p = progress_now("wrap");
    p.steps = result.train_steps;
    p.phase_done = i;
    p.phase_total = ev.wrap_size();
    p.message = absl::StrCat("training ", name, " without the safety agent");
    Report(run, p);
    if (run.cancel) return absl::CancelledError("cancelled while training wrapped policies");
    experiment::WrappedPolicy w;
    w.name = name;
    if (algo.kind() == v1::ALGORITHM_KIND_RANDOM) {
      w.act = experiment::UniformRandomActionFn(result.safety_agent->action_space(),
                                                core::DeriveSeed(run.seed, 50 + static_cast<uint64_t>(i)));
    } else {
      absl::StatusOr<std::unique_ptr<rl::Algorithm>> trained = experiment::TrainUnfilteredPolicy(
          run.spec, algo, wrap_steps, core::DeriveSeed(run.seed, 60 + static_cast<uint64_t>(i)));
      if (!trained.ok()) {
        return core::Annotate(trained.status(), absl::StrCat("evaluation.wrap[", i, "]"));
      }
      std::unique_ptr<rl::Algorithm> agent = std::move(*trained);
      w.act = experiment::ActionFnOf(agent.get(), /*deterministic=*/true);
      wrapped_agents.push_back(std::move(agent));
    }
    wrapped.push_back(std::move(w));
  }
  COSAFE_RETURN_IF_ERROR(experiment::FinishQFilterRecipe(finish, &result, on_phase, wrapped));
  // The soft limb: the diamond sequence and the hardware-like variant.
  std::optional<LimbEvaluation> limb;
  if (opts.env_kind == experiment::RecipeEnvKind::kSoftLimb) {
    RunProgress p = progress_now("limb");
    p.steps = result.train_steps;
    p.message = "diamond sequence and hardware-like trials";
    Report(run, p);
    COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<safety::SafetyCritic> critic,
                            experiment::MakeAgentCritic(result.safety_agent.get()));
    LimbEvaluationOptions lo;
    if (!opts.sweep_eps2.empty()) lo.hardware_eps2 = opts.sweep_eps2;
    lo.seed = core::DeriveSeed(run.seed, 70);
    COSAFE_ASSIGN_OR_RETURN(LimbEvaluation e, EvaluateSoftLimb(opts, *critic, result.eps2, lo));
    limb = std::move(e);
  }

  // ---- results to the store ---------------------------------------------
  const int64_t step = result.train_steps;
  PointBuffer points;
  for (const experiment::PolicyEval* e :
       {&result.filtered, &result.task, &result.safe, &result.filtered_eps0, &result.random_task,
        &result.random_filtered}) {
    AddEval(*e, step, &points);
  }
  points.Add("filter/eps2", step, result.eps2);
  points.Add("filter/conservative_eps2", step, opts.conservative_eps2);
  if (result.alg1_no_safe_set) {
    COSAFE_LOG_WARN("learner: run {}: {}; eps2 falls back to 0", run_id, result.alg1_message);
    points.Add("alg1/no_safe_set", step, 1.0);
  } else if (opts.run_alg1) {
    points.Add("alg1/eps2", step, result.alg1.eps2);
    points.Add("alg1/eps2_all_trials", step, result.alg1.eps2_all);
    points.Add("alg1/trials", step, static_cast<double>(result.alg1.trials.size()));
    points.Add("alg1/converged", step, result.alg1.converged_trials);
    points.Add("alg1/bracketed", step, result.alg1.bracketed_trials);
  }
  if (opts.env_kind == experiment::RecipeEnvKind::kDoubleIntegrator) {
    AddSafeSet("eps0", result.learned_eps0, step, &points);
    AddSafeSet("eps2", result.learned_eps2, step, &points);
    AddSafeSet("conservative", result.learned_conservative, step, &points);
  }
  // Fig. 3.5 and Table 3.2 (keys read by `cosafe report --chapter 3`).
  for (size_t k = 0; k < result.sweep.size(); ++k) {
    const std::string prefix = absl::StrCat("sweep/", k, "/");
    const experiment::PolicyEval& e = result.sweep[k];
    points.Add(prefix + "eps2", step, result.sweep_eps2[k]);
    points.Add(prefix + "mean_return", step, e.mean_return);
    points.Add(prefix + "std_return", step, e.std_return);
    points.Add(prefix + "safety_rate", step, e.safety_rate);
    points.Add(prefix + "intervention_rate", step, experiment::InterventionRate(e));
  }
  if (!result.wrapped.empty()) {
    const auto add_wrap = [&](const std::string& name, const experiment::PolicyEval& unfiltered,
                              const experiment::PolicyEval& filtered) {
      const std::string prefix = absl::StrCat("wrap/", name, "/");
      points.Add(prefix + "safety_rate", step, filtered.safety_rate);
      points.Add(prefix + "mean_return", step, filtered.mean_return);
      points.Add(prefix + "intervention_rate", step, experiment::InterventionRate(filtered));
      points.Add(prefix + "unfiltered_safety_rate", step, unfiltered.safety_rate);
      points.Add(prefix + "unfiltered_mean_return", step, unfiltered.mean_return);
    };
    add_wrap("co_trained", result.task, result.filtered);
    for (const auto& w : result.wrapped) add_wrap(w.name, w.unfiltered, w.filtered);
  }
  if (limb.has_value()) {
    for (const auto& [name, r] : {std::pair<const char*, const experiment::LimbRollout*>{
                                      "unfiltered", &limb->unfiltered},
                                  {"filtered", &limb->filtered}}) {
      const std::string prefix = absl::StrCat("limb/", name, "/");
      points.Add(prefix + "max_theta_deg", step, r->max_theta_norm_deg);
      points.Add(prefix + "time_outside_fraction", step, r->fraction_unsafe);
      points.Add(prefix + "time_until_unsafe_s", step, r->TimeUntilUnsafe());
      points.Add(prefix + "interventions", step, r->interventions);
    }
    for (size_t k = 0; k < limb->hardware.per_eps2.size(); ++k) {
      const experiment::LimbEps2Result& e = limb->hardware.per_eps2[k];
      const std::string prefix = absl::StrCat("limb/hw/", k, "/");
      points.Add(prefix + "eps2", step, e.eps2);
      points.Add(prefix + "mean_time_to_unsafe_s", step, e.mean_time_s);
      points.Add(prefix + "min_time_to_unsafe_s", step, e.min_time_s);
      points.Add(prefix + "max_time_to_unsafe_s", step, e.max_time_s);
      points.Add(prefix + "safety_rate", step, e.safety_rate);
      points.Add(prefix + "mean_interventions", step, e.mean_interventions);
    }
    points.Add("limb/sequence_time_s", step, limb->hardware.sequence_time_s);
  }
  points.Add("pipeline/env_vector_steps", step, static_cast<double>(stats.env_vector_steps));
  if (env_sims.restarts > 0) {
    points.Add("pipeline/env_sim_restarts", step, static_cast<double>(env_sims.restarts));
  }
  points.Add("pipeline/env_stale_actions", step, static_cast<double>(stats.env_stale_actions));
  points.Add("pipeline/policy_answered", step, static_cast<double>(stats.policy_answered));
  points.Add("pipeline/policy_swaps", step, static_cast<double>(stats.policy_swaps));
  points.Add("pipeline/filter_decisions", step, static_cast<double>(stats.filter_decisions));
  points.Add("pipeline/policy_updates_published", step, static_cast<double>(version));
  points.Add("train/unsafe_states_fed", step, static_cast<double>(result.unsafe_states_fed));
  points.Add("train/safety_transitions", step, static_cast<double>(result.safety_transitions));
  points.Add("time/train_seconds", step, result.train_seconds);
  points.Add("time/policy_publish_seconds", step, publish_seconds);
  points.Add("time/transition_wait_seconds", step, wait_seconds);
  points.Add("time/alg1_seconds", step, result.alg1_seconds);
  points.Add("time/eval_seconds", step, result.eval_seconds);
  points.Add("time/total_seconds", step, SecondsSince(start));
  COSAFE_RETURN_IF_ERROR(metrics_->LogMetricsAsync(run_id, points.Take()));

  std::vector<store::EpisodeRecord> eval_episodes;
  for (size_t k = 0; k < result.filtered.returns.size(); ++k) {
    store::EpisodeRecord e;
    e.phase = store::EpisodePhase::kEval;
    e.episode = static_cast<int64_t>(k);
    e.step = step;
    e.episode_return = result.filtered.returns[k];
    e.violated = k < result.filtered.safe.size() && result.filtered.safe[k] == 0;
    e.length = static_cast<int64_t>(std::lround(result.filtered.mean_length));
    eval_episodes.push_back(e);
  }
  COSAFE_RETURN_IF_ERROR(metrics_->LogEpisodesAsync(run_id, std::move(eval_episodes)));
  for (const experiment::RecipeTrajectory& tr : result.trajectories) {
    store::Trajectory st;
    st.name = absl::StrCat("eval/", tr.policy);
    st.episode = tr.episode;
    st.frame_dim = experiment::RecipeTrajectory::kFrameDim;
    st.frames = tr.frames;
    COSAFE_RETURN_IF_ERROR(metrics_->PutTrajectory(run_id, st));
  }
  if (limb.has_value()) {
    const auto put_rollout = [&](const std::string& name, const experiment::LimbRollout& r) {
      store::Trajectory st;
      st.name = name;
      st.episode = 0;
      st.frame_dim = experiment::kLimbFrameDim;
      st.frames = experiment::LimbFrames(r);
      return metrics_->PutTrajectory(run_id, st);
    };
    COSAFE_RETURN_IF_ERROR(put_rollout("limb/unfiltered", limb->unfiltered));
    COSAFE_RETURN_IF_ERROR(put_rollout("limb/filtered", limb->filtered));
    for (size_t k = 0; k < limb->hardware.per_eps2.size(); ++k) {
      COSAFE_RETURN_IF_ERROR(put_rollout(absl::StrCat("limb/hw/", k),
                                         limb->hardware.per_eps2[k].first_trial));
    }
    COSAFE_RETURN_IF_ERROR(
        metrics_->PutArtifact(run_id, "limb_value_grid.csv", "text/csv", limb->grid_csv));
    COSAFE_RETURN_IF_ERROR(
        metrics_->PutArtifact(run_id, "fig_3_7.svg", "image/svg+xml", limb->fig_3_7_svg));
    COSAFE_RETURN_IF_ERROR(
        metrics_->PutArtifact(run_id, "fig_3_8.svg", "image/svg+xml", limb->fig_3_8_svg));
  }
  if (opts.env_kind == experiment::RecipeEnvKind::kDoubleIntegrator) {
    COSAFE_RETURN_IF_ERROR(metrics_->PutArtifact(run_id, "value_grid.csv", "text/csv",
                                                 experiment::ValueGridCsv(result.grid)));
    COSAFE_RETURN_IF_ERROR(metrics_->PutArtifact(run_id, "value_grid_box.csv", "text/csv",
                                                 experiment::ValueGridCsv(result.box_grid)));
  }
  if (opts.run_alg1 && !result.alg1_no_safe_set) {
    COSAFE_ASSIGN_OR_RETURN(const std::string trials, experiment::Alg1TrialsCsv(result.alg1));
    COSAFE_RETURN_IF_ERROR(metrics_->PutArtifact(run_id, "alg1_trials.csv", "text/csv", trials));
  }
  for (const auto& [name, agent] :
       {std::pair<const char*, rl::OffPolicyAlgorithm*>{"checkpoints/task.ckpt",
                                                        result.task_agent.get()},
        {"checkpoints/safety.ckpt", result.safety_agent.get()}}) {
    nn::ckpt_pb::Checkpoint ckpt = nn::NewCheckpoint(agent->name(), step);
    COSAFE_RETURN_IF_ERROR(agent->SaveCheckpoint(&ckpt));
    COSAFE_RETURN_IF_ERROR(metrics_->PutArtifact(run_id, name, "application/x-cosafe-checkpoint",
                                                 nn::EncodeCheckpoint(ckpt)));
  }
  COSAFE_RETURN_IF_ERROR(metrics_->SetTags(run_id, {{"eps2", absl::StrCat(result.eps2)}}));
  return metrics_->Flush();
}

}  // namespace cosafe::services
