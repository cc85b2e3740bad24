#include "services/env_sim/env_sim_service.h"

#include "absl/time/clock.h"

#include <algorithm>
#include <chrono>
#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/logging.h"
#include "libs/core/status.h"
#include "services/common/publish.h"

namespace cosafe::services {
namespace {

int64_t SteadyNowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

// A Take that returned at once (the bus was stopped under us) must not turn
// the loop into a busy spin.
void BackOffIfImmediate(std::chrono::steady_clock::time_point before) {
  if (std::chrono::steady_clock::now() - before < std::chrono::milliseconds(1)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

}  // namespace

absl::Status ValidateEnvSimOptions(const EnvSimOptions& o) {
  if (o.run_id.empty()) return absl::InvalidArgumentError("EnvSimOptions.run_id must not be empty");
  if (o.run_id.size() > transport::kMaxIdLength) {
    return absl::InvalidArgumentError(absl::StrCat("EnvSimOptions.run_id has ", o.run_id.size(),
                                                   " characters, at most ",
                                                   transport::kMaxIdLength));
  }
  if (!o.factory) return absl::InvalidArgumentError("EnvSimOptions.factory must be set");
  if (o.num_envs < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("EnvSimOptions.num_envs must be >= 1, got ", o.num_envs));
  }
  if (o.max_transitions < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("EnvSimOptions.max_transitions must be >= 0, got ", o.max_transitions));
  }
  if (o.publish_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError(absl::StrCat("EnvSimOptions.publish_timeout must be > 0, got ",
                                                   absl::FormatDuration(o.publish_timeout)));
  }
  if (o.match_timeout < absl::ZeroDuration()) {
    return absl::InvalidArgumentError("EnvSimOptions.match_timeout must be >= 0");
  }
  if (o.resend_interval < absl::ZeroDuration()) {
    return absl::InvalidArgumentError(
        absl::StrCat("EnvSimOptions.resend_interval must be >= 0, got ",
                     absl::FormatDuration(o.resend_interval)));
  }
  COSAFE_RETURN_IF_ERROR(core::Annotate(transport::ValidateTopicName(o.observation_topic),
                                        "EnvSimOptions.observation_topic"));
  COSAFE_RETURN_IF_ERROR(
      core::Annotate(transport::ValidateTopicName(o.action_topic), "EnvSimOptions.action_topic"));
  return core::Annotate(transport::ValidateTopicName(o.transition_topic),
                        "EnvSimOptions.transition_topic");
}

absl::StatusOr<std::unique_ptr<EnvSimService>> EnvSimService::Create(transport::Bus* bus,
                                                                     EnvSimOptions options) {
  if (bus == nullptr) return absl::InvalidArgumentError("EnvSimService: bus is null");
  COSAFE_RETURN_IF_ERROR(ValidateEnvSimOptions(options));
  std::unique_ptr<EnvSimService> svc(new EnvSimService(std::move(options)));
  const EnvSimOptions& o = svc->options_;
  COSAFE_ASSIGN_OR_RETURN(svc->obs_pub_, bus->CreatePublisher<transport::ObservationBatch>(
                                             o.observation_topic,
                                             WithRetrySlice(transport::QosProfile::Batch())));
  COSAFE_ASSIGN_OR_RETURN(svc->transition_pub_,
                          bus->CreatePublisher<transport::TransitionBatch>(
                              o.transition_topic, WithRetrySlice(transport::QosProfile::Batch())));
  transport::SubscriberOptions sub_options;
  sub_options.run_id_filter = o.run_id;
  // Only this sim's actions: other env-sims of the run share the topic.
  sub_options.env_id_filter = o.env_id;
  COSAFE_ASSIGN_OR_RETURN(svc->action_sub_, bus->CreateSubscriber<transport::ActionBatch>(
                                                o.action_topic, "command", sub_options));
  return svc;
}

EnvSimService::EnvSimService(EnvSimOptions options) : options_(std::move(options)) {}

EnvSimService::~EnvSimService() { Stop(); }

std::string EnvSimService::Describe() const {
  return absl::StrCat("env-sim env_id ", options_.env_id, " x ", options_.num_envs,
                      " instances (seed ", options_.seed, "): publishes ",
                      options_.observation_topic, " and ", options_.transition_topic,
                      ", takes ", options_.action_topic);
}

absl::Status EnvSimService::Start() {
  if (started_.exchange(true)) return absl::FailedPreconditionError("EnvSimService already started");
  sim::VecEnvOptions vec_options;
  vec_options.num_envs = options_.num_envs;
  vec_options.seed = options_.seed;
  COSAFE_ASSIGN_OR_RETURN(env_, sim::VecEnv::Create(options_.factory, vec_options));
  COSAFE_RETURN_IF_ERROR(core::Annotate(env_->Reset(&first_obs_), "env-sim: VecEnv::Reset"));
  if (options_.match_timeout > absl::ZeroDuration()) {
    const absl::Time until = absl::Now() + options_.match_timeout;
    while (transition_pub_->matched_subscribers() < 1 || obs_pub_->matched_subscribers() < 1) {
      if (absl::Now() >= until) {
        started_.store(false);
        return absl::FailedPreconditionError(absl::StrCat(
            "env-sim (run '", options_.run_id, "' env_id ", options_.env_id, "): after ",
            absl::FormatDuration(options_.match_timeout), " ",
            transition_pub_->matched_subscribers(), " subscriber(s) of ", options_.transition_topic,
            " (the learner) and ", obs_pub_->matched_subscribers(), " of ",
            options_.observation_topic,
            " (the policy server) matched; are they on the same transport and domain?"));
      }
      absl::SleepFor(absl::Milliseconds(5));
    }
  }
  step_.store(options_.first_step, std::memory_order_relaxed);
  start_ns_.store(SteadyNowNs(), std::memory_order_release);
  worker_ = std::thread([this] { Run(); });
  return absl::OkStatus();
}

void EnvSimService::Stop() {
  stop_.store(true, std::memory_order_release);
  if (worker_.joinable()) worker_.join();
}

absl::Status EnvSimService::WaitUntilDone(absl::Duration timeout) {
  std::unique_lock<std::mutex> lock(done_mu_);
  const auto pred = [this] { return finished_; };
  if (timeout >= absl::Hours(24 * 365)) {
    done_cv_.wait(lock, pred);
  } else if (!done_cv_.wait_for(lock, absl::ToChronoNanoseconds(std::max(timeout, absl::ZeroDuration())),
                                pred)) {
    return absl::DeadlineExceededError(absl::StrCat(
        "env-sim: not done after ", absl::FormatDuration(timeout), " (",
        transitions_.load(std::memory_order_relaxed), " of ", options_.max_transitions,
        " transitions)"));
  }
  return result_;
}

std::optional<absl::Status> EnvSimService::Outcome() const {
  std::lock_guard<std::mutex> lock(done_mu_);
  if (!finished_) return std::nullopt;
  return result_;
}

EnvSimStats EnvSimService::stats() const {
  EnvSimStats s;
  s.vector_steps = vector_steps_.load(std::memory_order_relaxed);
  s.transitions = transitions_.load(std::memory_order_relaxed);
  s.episodes = episodes_.load(std::memory_order_relaxed);
  s.stale_actions = stale_.load(std::memory_order_relaxed);
  s.rejected_actions = rejected_.load(std::memory_order_relaxed);
  s.publish_retries = retries_.load(std::memory_order_relaxed);
  s.resent_observations = resent_.load(std::memory_order_relaxed);
  s.step = step_.load(std::memory_order_relaxed);
  return s;
}

absl::Duration EnvSimService::RunningTime() const {
  const int64_t start = start_ns_.load(std::memory_order_acquire);
  if (start == 0) return absl::ZeroDuration();
  const int64_t end = end_ns_.load(std::memory_order_acquire);
  return absl::Nanoseconds((end != 0 ? end : SteadyNowNs()) - start);
}

void EnvSimService::Finish(absl::Status status) {
  end_ns_.store(SteadyNowNs(), std::memory_order_release);
  if (!status.ok() && !absl::IsCancelled(status)) {
    COSAFE_LOG_ERROR("env-sim (run '{}', env_id {}) failed: {}", options_.run_id, options_.env_id,
                     status.ToString());
  }
  {
    std::lock_guard<std::mutex> lock(done_mu_);
    finished_ = true;
    result_ = std::move(status);
  }
  done_cv_.notify_all();
}

void EnvSimService::Run() { Finish(RunLoop()); }

absl::Status EnvSimService::PublishObservation(const Eigen::MatrixXd& obs,
                                               const std::vector<uint8_t>& starts) {
  auto batch = std::make_shared<transport::ObservationBatch>();
  batch->run_id = options_.run_id;
  batch->env_id = options_.env_id;
  batch->step = step_.load(std::memory_order_relaxed);
  batch->timestamp_ns = SteadyNowNs();
  batch->obs = obs;
  batch->episode_start = starts;
  return PublishWithRetry(*obs_pub_, batch, options_.publish_timeout, stop_, &retries_);
}

// Resends of one step wait resend_interval, then twice that, ... up to
// this multiple (a pipeline slowed down by CPU starvation is not flooded
// with duplicate observations, each of which costs a policy inference and a
// filter decision).
constexpr int kMaxResendBackoff = 16;

absl::Status EnvSimService::RunLoop() {
  using Clock = std::chrono::steady_clock;
  const int n = env_->num_envs();
  const sim::Space& action_space = env_->action_space();
  const int obs_dim = env_->observation_space().dim();
  const int act_dim = action_space.dim();
  const auto max = static_cast<uint64_t>(options_.max_transitions);
  const auto resend = absl::ToChronoNanoseconds(options_.resend_interval);
  const auto stopped = [this] { return absl::CancelledError("env-sim stopped"); };

  Eigen::MatrixXd obs = std::move(first_obs_);
  std::vector<uint8_t> starts(static_cast<size_t>(n), 1);
  sim::VecStepResult result;
  Eigen::MatrixXd applied(act_dim, n);

  // A volatile topic drops what nobody reads: step 0 waits for a reader.
  while (obs_pub_->matched_subscribers() == 0) {
    if (stop_.load(std::memory_order_acquire)) return stopped();
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  COSAFE_RETURN_IF_ERROR(PublishObservation(obs, starts));
  Clock::time_point last_progress = Clock::now();
  auto resend_after = resend;  // doubles with each resend of one step

  while (!stop_.load(std::memory_order_acquire)) {
    const uint64_t step = step_.load(std::memory_order_relaxed);
    const Clock::time_point before = Clock::now();
    std::shared_ptr<const transport::ActionBatch> a = action_sub_->TakeShared(absl::Milliseconds(50));
    if (a == nullptr) {
      BackOffIfImmediate(before);
      if (resend.count() > 0 && Clock::now() - last_progress >= resend_after) {
        resent_.fetch_add(1, std::memory_order_relaxed);
        COSAFE_RETURN_IF_ERROR(PublishObservation(obs, starts));
        last_progress = Clock::now();
        resend_after = std::min(resend_after * 2, resend * kMaxResendBackoff);
      }
      continue;
    }
    if (a->env_id != options_.env_id || a->act_dim() != act_dim || a->num_envs() != n) {
      const uint64_t k = rejected_.fetch_add(1, std::memory_order_relaxed) + 1;
      if (k <= 10) {
        COSAFE_LOG_WARN("env-sim: ignored ActionBatch env_id {} step {} of {}x{} (expected env_id "
                        "{}, {}x{})",
                        a->env_id, a->step, a->act_dim(), a->num_envs(), options_.env_id, act_dim,
                        n);
      }
      continue;
    }
    if (a->step != step) {
      stale_.fetch_add(1, std::memory_order_relaxed);
      continue;
    }
    applied = a->action;
    if (!action_space.is_discrete()) {
      for (int i = 0; i < n; ++i) {
        for (int r = 0; r < act_dim; ++r) {
          applied(r, i) = std::clamp(applied(r, i), action_space.low[r], action_space.high[r]);
        }
      }
    }
    if (absl::Status s = env_->Step(applied, &result); !s.ok()) {
      if (!absl::IsInvalidArgument(s)) return core::Annotate(s, "env-sim: VecEnv::Step");
      const uint64_t k = rejected_.fetch_add(1, std::memory_order_relaxed) + 1;
      if (k <= 10) COSAFE_LOG_WARN("env-sim: action of step {} refused: {}", step, s.ToString());
      continue;
    }

    auto t = std::make_shared<transport::TransitionBatch>();
    t->run_id = options_.run_id;
    t->env_id = options_.env_id;
    t->step = step;
    t->policy_version = a->policy_version;
    t->Resize(n, obs_dim, act_dim);
    t->obs = obs;
    t->action = applied;
    t->reward = result.rewards;
    uint64_t ended = 0;
    for (int i = 0; i < n; ++i) {
      const auto ui = static_cast<size_t>(i);
      const bool done = result.terminated[ui] != 0 || result.truncated[ui] != 0;
      t->next_obs.col(i) = done ? result.final_observations.col(i) : result.observations.col(i);
      t->terminated[ui] = result.terminated[ui];
      t->truncated[ui] = result.truncated[ui];
      t->cost[i] = result.infos[ui].cost;
      t->unsafe[ui] = result.infos[ui].unsafe ? 1 : 0;
      t->signed_distance[i] = result.infos[ui].signed_distance;
      t->intervened[ui] = a->intervened[ui];
      starts[ui] = done ? 1 : 0;
      ended += done ? 1 : 0;
    }
    // The env has moved: counted before the publish (a reader holding the
    // transition sees it counted).
    vector_steps_.fetch_add(1, std::memory_order_relaxed);
    episodes_.fetch_add(ended, std::memory_order_relaxed);
    const uint64_t done_transitions =
        transitions_.fetch_add(static_cast<uint64_t>(n), std::memory_order_relaxed) +
        static_cast<uint64_t>(n);
    COSAFE_RETURN_IF_ERROR(
        PublishWithRetry(*transition_pub_, t, options_.publish_timeout, stop_, &retries_));
    obs = result.observations;
    step_.store(step + 1, std::memory_order_relaxed);
    if (max > 0 && done_transitions >= max) {
      COSAFE_LOG_DEBUG("env-sim (run '{}', env_id {}): {} transitions done", options_.run_id,
                      options_.env_id, done_transitions);
      return absl::OkStatus();
    }
    COSAFE_RETURN_IF_ERROR(PublishObservation(obs, starts));
    last_progress = Clock::now();
    resend_after = resend;
  }
  return stopped();
}

}  // namespace cosafe::services
