#include "services/policy_server/policy_server_service.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/logging.h"
#include "libs/core/status.h"
#include "libs/nn/checkpoint.h"
#include "services/common/publish.h"

namespace cosafe::services {
namespace {

using Clock = std::chrono::steady_clock;

absl::string_view BytesView(const std::vector<uint8_t>& bytes) {
  return {reinterpret_cast<const char*>(bytes.data()), bytes.size()};
}

void ClipColumnsToBox(const sim::Space& space, Eigen::MatrixXd* actions) {
  if (space.is_discrete()) return;
  for (Eigen::Index c = 0; c < actions->cols(); ++c) {
    for (Eigen::Index r = 0; r < actions->rows(); ++r) {
      double& v = (*actions)(r, c);
      if (std::isfinite(v)) v = std::clamp(v, space.low[r], space.high[r]);
    }
  }
}

}  // namespace

absl::Status ValidatePolicyServerOptions(const PolicyServerOptions& o) {
  if (o.run_id.empty()) {
    return absl::InvalidArgumentError("PolicyServerOptions.run_id must not be empty");
  }
  if (o.run_id.size() > transport::kMaxIdLength) {
    return absl::InvalidArgumentError(absl::StrCat("PolicyServerOptions.run_id has ",
                                                   o.run_id.size(), " characters, at most ",
                                                   transport::kMaxIdLength));
  }
  if (!o.factory) return absl::InvalidArgumentError("PolicyServerOptions.factory must be set");
  if (o.primary_policy.empty()) {
    return absl::InvalidArgumentError("PolicyServerOptions.primary_policy must not be empty");
  }
  if (o.secondary_policy == o.primary_policy) {
    return absl::InvalidArgumentError(absl::StrCat(
        "PolicyServerOptions.secondary_policy must differ from primary_policy '",
        o.primary_policy, "'"));
  }
  if (!(o.secondary_episode_probability >= 0.0 && o.secondary_episode_probability <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("PolicyServerOptions.secondary_episode_probability must be in [0, 1], got ",
                     o.secondary_episode_probability));
  }
  if (o.secondary_episode_probability > 0.0 && o.secondary_policy.empty()) {
    return absl::InvalidArgumentError(
        "PolicyServerOptions.secondary_episode_probability > 0 needs secondary_policy");
  }
  if (o.random_steps < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("PolicyServerOptions.random_steps must be >= 0, got ", o.random_steps));
  }
  const sim::Space& a = o.action_space;
  if (a.is_discrete()) {
    if (a.n < 1) {
      return absl::InvalidArgumentError(
          absl::StrCat("PolicyServerOptions.action_space: Discrete(n) needs n >= 1, got ", a.n));
    }
  } else {
    if (a.low.size() < 1 || a.low.size() != a.high.size()) {
      return absl::InvalidArgumentError(
          "PolicyServerOptions.action_space must be set (a box with low/high of one size, or "
          "Discrete)");
    }
    for (Eigen::Index i = 0; i < a.low.size(); ++i) {
      if (!std::isfinite(a.low[i]) || !std::isfinite(a.high[i]) || a.low[i] > a.high[i]) {
        return absl::InvalidArgumentError(absl::StrCat(
            "PolicyServerOptions.action_space bounds [", i, "] must be finite with low <= high, got [",
            a.low[i], ", ", a.high[i], "]"));
      }
    }
  }
  if (o.policy_wait < absl::ZeroDuration()) {
    return absl::InvalidArgumentError(absl::StrCat("PolicyServerOptions.policy_wait must be >= 0, got ",
                                                   absl::FormatDuration(o.policy_wait)));
  }
  if (o.publish_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError(
        absl::StrCat("PolicyServerOptions.publish_timeout must be > 0, got ",
                     absl::FormatDuration(o.publish_timeout)));
  }
  COSAFE_RETURN_IF_ERROR(core::Annotate(transport::ValidateTopicName(o.observation_topic),
                                        "PolicyServerOptions.observation_topic"));
  COSAFE_RETURN_IF_ERROR(core::Annotate(transport::ValidateTopicName(o.nominal_action_topic),
                                        "PolicyServerOptions.nominal_action_topic"));
  return core::Annotate(transport::ValidateTopicName(o.policy_update_topic),
                        "PolicyServerOptions.policy_update_topic");
}

absl::StatusOr<std::unique_ptr<PolicyServerService>> PolicyServerService::Create(
    transport::Bus* bus, PolicyServerOptions options) {
  if (bus == nullptr) return absl::InvalidArgumentError("PolicyServerService: bus is null");
  COSAFE_RETURN_IF_ERROR(ValidatePolicyServerOptions(options));
  std::unique_ptr<PolicyServerService> svc(new PolicyServerService(std::move(options)));
  PolicyServerService* self = svc.get();
  const PolicyServerOptions& o = svc->options_;
  std::map<std::string, PolicyLoader::Handler> handlers;
  handlers[o.primary_policy] = [self](const transport::PolicyUpdate& u) {
    return self->LoadPolicy(u, &self->primary_);
  };
  if (!o.secondary_policy.empty()) {
    handlers[o.secondary_policy] = [self](const transport::PolicyUpdate& u) {
      return self->LoadPolicy(u, &self->secondary_);
    };
  }
  COSAFE_ASSIGN_OR_RETURN(svc->loader_, PolicyLoader::Create(bus, o.policy_update_topic, o.run_id,
                                                             std::move(handlers)));
  transport::SubscriberOptions sub_options;
  sub_options.run_id_filter = o.run_id;
  COSAFE_ASSIGN_OR_RETURN(svc->obs_sub_, bus->CreateSubscriber<transport::ObservationBatch>(
                                             o.observation_topic, "batch", sub_options));
  COSAFE_ASSIGN_OR_RETURN(svc->nominal_pub_,
                          bus->CreatePublisher<transport::NominalActionBatch>(
                              o.nominal_action_topic,
                              WithRetrySlice(transport::QosProfile::Command())));
  return svc;
}

PolicyServerService::PolicyServerService(PolicyServerOptions options)
    : options_(std::move(options)),
      random_stream_(core::RandomStream::ForStream(options_.seed, 1)),
      mix_stream_(core::RandomStream::ForStream(options_.seed, 2)) {}

PolicyServerService::~PolicyServerService() { Stop(); }

std::string PolicyServerService::Describe() const {
  return absl::StrCat("policy-server for policy '", options_.primary_policy, "'",
                      options_.secondary_policy.empty()
                          ? std::string()
                          : absl::StrCat(" (secondary '", options_.secondary_policy, "', p = ",
                                         options_.secondary_episode_probability, ")"),
                      ": takes ", options_.observation_topic, " and ",
                      options_.policy_update_topic, ", publishes ", options_.nominal_action_topic);
}

absl::Status PolicyServerService::Start() {
  if (started_.exchange(true)) {
    return absl::FailedPreconditionError("PolicyServerService already started");
  }
  loader_->Start();
  worker_ = std::thread([this] { Run(); });
  return absl::OkStatus();
}

void PolicyServerService::Stop() {
  stop_.store(true, std::memory_order_release);
  {
    std::lock_guard<std::mutex> lock(first_mu_);
  }
  first_cv_.notify_all();
  if (worker_.joinable()) worker_.join();
  if (loader_ != nullptr) loader_->Stop();
}

PolicyServerStats PolicyServerService::stats() const {
  PolicyServerStats s;
  s.answered = answered_.load(std::memory_order_relaxed);
  s.answered_transitions = answered_transitions_.load(std::memory_order_relaxed);
  s.random_answered = random_answered_.load(std::memory_order_relaxed);
  s.secondary_columns = secondary_columns_.load(std::memory_order_relaxed);
  s.skipped_no_policy = skipped_.load(std::memory_order_relaxed);
  s.act_errors = act_errors_.load(std::memory_order_relaxed);
  const PolicyLoaderStats l = loader_->stats();
  const uint64_t late_stale = late_stale_.load(std::memory_order_relaxed);
  s.swaps = l.swaps + checkpoint_swaps_.load(std::memory_order_relaxed);
  s.stale_updates = l.stale_updates + late_stale;
  s.failed_loads = l.failed_loads > late_stale ? l.failed_loads - late_stale : 0;
  s.primary_version = version(options_.primary_policy);
  s.secondary_version =
      options_.secondary_policy.empty() ? 0 : version(options_.secondary_policy);
  s.publish_retries = retries_.load(std::memory_order_relaxed);
  const LatencyPercentiles p = latency_.Percentiles();
  s.latency_p50_us = p.p50_us;
  s.latency_p99_us = p.p99_us;
  return s;
}

std::atomic<std::shared_ptr<PolicyServerService::PolicySlot>>* PolicyServerService::SlotOf(
    const std::string& policy) {
  if (policy == options_.primary_policy) return &primary_;
  if (!options_.secondary_policy.empty() && policy == options_.secondary_policy) return &secondary_;
  return nullptr;
}

uint64_t PolicyServerService::version(const std::string& policy) const {
  const std::atomic<std::shared_ptr<PolicySlot>>* slot =
      policy == options_.primary_policy ? &primary_
      : (!options_.secondary_policy.empty() && policy == options_.secondary_policy) ? &secondary_
                                                                                     : nullptr;
  if (slot == nullptr) return 0;
  const std::shared_ptr<PolicySlot> current = slot->load(std::memory_order_acquire);
  return current != nullptr ? current->version : 0;
}

absl::StatusOr<std::shared_ptr<PolicyServerService::PolicySlot>> PolicyServerService::BuildSlot(
    const std::string& policy, std::shared_ptr<const nn::ckpt_pb::Checkpoint> ckpt) {
  auto next = std::make_shared<PolicySlot>();
  COSAFE_ASSIGN_OR_RETURN(next->algorithm, options_.factory(policy));
  if (next->algorithm == nullptr) {
    return absl::InternalError(absl::StrCat("factory returned no algorithm for '", policy, "'"));
  }
  const absl::Status loaded = next->algorithm->LoadCheckpoint(*ckpt);
  if (!loaded.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("checkpoint does not fit policy '", policy,
                                                   "': ", loaded.message()));
  }
  next->checkpoint = std::move(ckpt);
  return next;
}

absl::Status PolicyServerService::SwapIn(std::atomic<std::shared_ptr<PolicySlot>>* slot,
                                         std::shared_ptr<PolicySlot> next) {
  const std::shared_ptr<PolicySlot> current = slot->load(std::memory_order_acquire);
  if (current != nullptr && next->version <= current->version) {
    return absl::FailedPreconditionError(absl::StrCat("version ", next->version,
                                                      " is not newer than the loaded version ",
                                                      current->version));
  }
  slot->store(std::move(next), std::memory_order_release);
  if (slot == &primary_) {
    { std::lock_guard<std::mutex> lock(first_mu_); }
    first_cv_.notify_all();
  }
  return absl::OkStatus();
}

absl::Status PolicyServerService::LoadPolicy(const transport::PolicyUpdate& update,
                                             std::atomic<std::shared_ptr<PolicySlot>>* slot) {
  COSAFE_ASSIGN_OR_RETURN(nn::ckpt_pb::Checkpoint ckpt,
                          nn::DecodeCheckpoint(BytesView(update.checkpoint)));
  COSAFE_ASSIGN_OR_RETURN(
      std::shared_ptr<PolicySlot> next,
      BuildSlot(update.policy, std::make_shared<const nn::ckpt_pb::Checkpoint>(std::move(ckpt))));
  next->version = update.version;
  std::lock_guard<std::mutex> lock(load_mu_);
  const absl::Status swapped = SwapIn(slot, std::move(next));
  if (!swapped.ok()) late_stale_.fetch_add(1, std::memory_order_relaxed);
  return swapped;
}

absl::StatusOr<uint64_t> PolicyServerService::LoadCheckpoint(const std::string& policy,
                                                             absl::string_view bytes,
                                                             uint64_t version) {
  std::atomic<std::shared_ptr<PolicySlot>>* slot = SlotOf(policy);
  if (slot == nullptr) {
    const std::string secondary =
        options_.secondary_policy.empty()
            ? std::string()
            : absl::StrCat(" and '", options_.secondary_policy, "'");
    return absl::NotFoundError(absl::StrCat("run '", options_.run_id, "' has no policy '", policy,
                                            "' (it serves '", options_.primary_policy, "'",
                                            secondary, ")"));
  }
  absl::StatusOr<nn::ckpt_pb::Checkpoint> ckpt = nn::DecodeCheckpoint(bytes);
  if (!ckpt.ok()) {
    return absl::DataLossError(absl::StrCat("checkpoint of policy '", policy,
                                            "' is corrupt: ", ckpt.status().message()));
  }
  COSAFE_ASSIGN_OR_RETURN(
      std::shared_ptr<PolicySlot> next,
      BuildSlot(policy, std::make_shared<const nn::ckpt_pb::Checkpoint>(*std::move(ckpt))));
  std::lock_guard<std::mutex> lock(load_mu_);
  const std::shared_ptr<PolicySlot> current = slot->load(std::memory_order_acquire);
  const uint64_t now = current != nullptr ? current->version : 0;
  next->version = version == 0 ? now + 1 : version;
  const absl::Status swapped = SwapIn(slot, std::move(next));
  if (!swapped.ok()) {
    return absl::FailedPreconditionError(
        absl::StrCat("policy '", policy, "': ", swapped.message()));
  }
  checkpoint_swaps_.fetch_add(1, std::memory_order_relaxed);
  return version == 0 ? now + 1 : version;
}

absl::StatusOr<PolicyServerService::InferResult> PolicyServerService::Infer(
    const std::string& policy, const Eigen::MatrixXd& observations, bool deterministic) {
  const std::string name = policy.empty() ? options_.primary_policy : policy;
  std::atomic<std::shared_ptr<PolicySlot>>* slot = SlotOf(name);
  if (slot == nullptr) {
    return absl::NotFoundError(
        absl::StrCat("run '", options_.run_id, "' has no policy '", name, "'"));
  }
  const std::shared_ptr<PolicySlot> current = slot->load(std::memory_order_acquire);
  if (current == nullptr) {
    return absl::FailedPreconditionError(
        absl::StrCat("policy '", name, "' of run '", options_.run_id, "' has no weights yet"));
  }
  std::lock_guard<std::mutex> lock(infer_mu_);
  InferCopy& copy = infer_copies_[name];
  if (copy.algorithm == nullptr || copy.version != current->version) {
    COSAFE_ASSIGN_OR_RETURN(std::shared_ptr<PolicySlot> fresh,
                            BuildSlot(name, current->checkpoint));
    copy.algorithm = std::move(fresh->algorithm);
    copy.version = current->version;
  }
  InferResult result;
  result.version = copy.version;
  COSAFE_RETURN_IF_ERROR(copy.algorithm->Act(observations, deterministic, &result.actions));
  if (result.actions.rows() != options_.action_space.dim() ||
      result.actions.cols() != observations.cols()) {
    return absl::InternalError(absl::StrCat("Act returned ", result.actions.rows(), "x",
                                            result.actions.cols(), ", expected ",
                                            options_.action_space.dim(), "x", observations.cols()));
  }
  ClipColumnsToBox(options_.action_space, &result.actions);
  return result;
}

void PolicyServerService::Run() {
  while (!stop_.load(std::memory_order_acquire)) {
    const Clock::time_point before = Clock::now();
    std::shared_ptr<const transport::ObservationBatch> obs =
        obs_sub_->TakeShared(absl::Milliseconds(50));
    if (obs == nullptr) {
      if (Clock::now() - before < std::chrono::milliseconds(1)) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));  // bus stopped under us
      }
      continue;
    }
    const absl::Status s = Answer(*obs);
    if (absl::IsCancelled(s)) return;
    if (!s.ok()) {
      COSAFE_LOG_ERROR("policy-server (run '{}'): step {} of env_id {} not answered: {}",
                       options_.run_id, obs->step, obs->env_id, s.ToString());
    }
    latency_.Record(std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now() - before)
                        .count());
  }
}

void PolicyServerService::RandomActions(int num_envs, Eigen::MatrixXd* actions) {
  const sim::Space& a = options_.action_space;
  actions->resize(a.dim(), num_envs);
  for (int c = 0; c < num_envs; ++c) {
    if (a.is_discrete()) {
      (*actions)(0, c) = static_cast<double>(random_stream_.UniformInt(static_cast<uint64_t>(a.n)));
    } else {
      for (int r = 0; r < a.dim(); ++r) (*actions)(r, c) = random_stream_.Uniform(a.low[r], a.high[r]);
    }
  }
}

absl::Status PolicyServerService::ActColumns(PolicySlot& slot, const Eigen::MatrixXd& obs,
                                             const std::vector<int>& columns,
                                             Eigen::MatrixXd* out) {
  if (columns.empty()) return absl::OkStatus();
  const int act_dim = options_.action_space.dim();
  const auto b = static_cast<Eigen::Index>(columns.size());
  const bool all = b == obs.cols();
  if (!all) {
    gather_obs_.resize(obs.rows(), b);
    for (Eigen::Index k = 0; k < b; ++k) gather_obs_.col(k) = obs.col(columns[static_cast<size_t>(k)]);
  }
  COSAFE_RETURN_IF_ERROR(slot.algorithm->Act(all ? obs : gather_obs_, options_.deterministic,
                                             &act_scratch_));
  if (act_scratch_.rows() != act_dim || act_scratch_.cols() != b) {
    return absl::InternalError(absl::StrCat("Act returned ", act_scratch_.rows(), "x",
                                            act_scratch_.cols(), ", expected ", act_dim, "x", b));
  }
  for (Eigen::Index k = 0; k < b; ++k) out->col(columns[static_cast<size_t>(k)]) = act_scratch_.col(k);
  return absl::OkStatus();
}

absl::Status PolicyServerService::Answer(const transport::ObservationBatch& obs) {
  const int n = obs.num_envs();
  const auto un = static_cast<size_t>(n);
  EnvState& env = envs_[obs.env_id];
  const bool new_step = !env.seen || obs.step != env.last_step;
  if (env.secondary.size() != un) env.secondary.assign(un, 0);
  const double p = options_.secondary_episode_probability;
  if (new_step && p > 0.0) {
    for (size_t i = 0; i < un; ++i) {
      if (obs.episode_start[i] != 0) env.secondary[i] = mix_stream_.Bernoulli(p) ? 1 : 0;
    }
  }
  env.seen = true;
  env.last_step = obs.step;

  auto answer = std::make_shared<transport::NominalActionBatch>();
  answer->run_id = obs.run_id;
  answer->env_id = obs.env_id;
  answer->step = obs.step;
  answer->timestamp_ns = obs.timestamp_ns;

  std::shared_ptr<PolicySlot> primary = primary_.load(std::memory_order_acquire);
  const bool warm_up =
      answered_transitions_.load(std::memory_order_relaxed) <
      static_cast<uint64_t>(options_.random_steps);
  if (warm_up) {
    RandomActions(n, &answer->action);
    answer->policy_version = primary != nullptr ? primary->version : 0;
    random_answered_.fetch_add(1, std::memory_order_relaxed);
  } else {
    if (primary == nullptr) {
      std::unique_lock<std::mutex> lock(first_mu_);
      first_cv_.wait_for(lock, absl::ToChronoNanoseconds(std::min(options_.policy_wait, absl::Hours(24 * 365))), [&] {
        return stop_.load(std::memory_order_acquire) ||
               primary_.load(std::memory_order_acquire) != nullptr;
      });
      primary = primary_.load(std::memory_order_acquire);
    }
    if (primary == nullptr) {
      if (stop_.load(std::memory_order_acquire)) return absl::CancelledError("stopping");
      const uint64_t k = skipped_.fetch_add(1, std::memory_order_relaxed) + 1;
      if (k <= 10 || k % 1000 == 0) {
        COSAFE_LOG_WARN("policy-server: {}",
                        absl::FailedPreconditionError(absl::StrCat(
                            "no weights of policy '", options_.primary_policy, "' within ",
                            absl::FormatDuration(options_.policy_wait), "; step ", obs.step,
                            " of env_id ", obs.env_id, " skipped (", k, " so far)"))
                            .ToString());
      }
      return absl::OkStatus();
    }
    std::shared_ptr<PolicySlot> secondary = secondary_.load(std::memory_order_acquire);
    primary_cols_.clear();
    secondary_cols_.clear();
    for (int i = 0; i < n; ++i) {
      (secondary != nullptr && env.secondary[static_cast<size_t>(i)] != 0 ? secondary_cols_
                                                                          : primary_cols_)
          .push_back(i);
    }
    answer->action.resize(options_.action_space.dim(), n);
    absl::Status s = ActColumns(*primary, obs.obs, primary_cols_, &answer->action);
    if (s.ok() && secondary != nullptr) s = ActColumns(*secondary, obs.obs, secondary_cols_, &answer->action);
    if (!s.ok()) {
      act_errors_.fetch_add(1, std::memory_order_relaxed);
      return s;
    }
    ClipColumnsToBox(options_.action_space, &answer->action);
    answer->policy_version = primary->version;
    secondary_columns_.fetch_add(secondary_cols_.size(), std::memory_order_relaxed);
  }
  // Counted before the publish, so a reader that got the answer sees it counted.
  answered_.fetch_add(1, std::memory_order_relaxed);
  answered_transitions_.fetch_add(un, std::memory_order_relaxed);
  return PublishWithRetry(*nominal_pub_, answer, options_.publish_timeout, stop_, &retries_);
}

}  // namespace cosafe::services
