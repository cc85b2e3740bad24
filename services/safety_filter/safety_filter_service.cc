#include "services/safety_filter/safety_filter_service.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <span>
#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/logging.h"
#include "libs/core/status.h"
#include "services/common/publish.h"

namespace cosafe::services {
namespace {

using Clock = std::chrono::steady_clock;

// A change below this (per element) is not an intervention of the QP.
constexpr double kUnchangedTolerance = 1e-9;

Eigen::VectorXd DefaultFallback(const sim::Space& space) {
  if (space.is_discrete()) return Eigen::VectorXd::Zero(1);
  return 0.5 * (space.low + space.high);
}

}  // namespace

absl::string_view SafetyFilterModeName(SafetyFilterMode mode) {
  switch (mode) {
    case SafetyFilterMode::kNone: return "none";
    case SafetyFilterMode::kCbfQp: return "cbf_qp";
    case SafetyFilterMode::kQFilter: return "q_filter";
  }
  return "unknown";
}

absl::StatusOr<SafetyFilterMode> SafetyFilterModeFromName(absl::string_view name) {
  for (SafetyFilterMode m :
       {SafetyFilterMode::kNone, SafetyFilterMode::kCbfQp, SafetyFilterMode::kQFilter}) {
    if (name == SafetyFilterModeName(m)) return m;
  }
  return absl::InvalidArgumentError(
      absl::StrCat("unknown safety filter mode '", name, "' (none, cbf_qp, q_filter)"));
}

absl::Status ValidateSafetyFilterOptions(const SafetyFilterOptions& o) {
  if (o.run_id.empty()) {
    return absl::InvalidArgumentError("SafetyFilterOptions.run_id must not be empty");
  }
  if (o.run_id.size() > transport::kMaxIdLength) {
    return absl::InvalidArgumentError(absl::StrCat("SafetyFilterOptions.run_id has ",
                                                   o.run_id.size(), " characters, at most ",
                                                   transport::kMaxIdLength));
  }
  if (!std::isfinite(o.eps2)) {
    return absl::InvalidArgumentError(
        absl::StrCat("SafetyFilterOptions.eps2 must be finite, got ", o.eps2));
  }
  const sim::Space& a = o.action_space;
  if (a.is_discrete()) {
    if (a.n < 1) {
      return absl::InvalidArgumentError(
          absl::StrCat("SafetyFilterOptions.action_space: Discrete(n) needs n >= 1, got ", a.n));
    }
  } else {
    if (a.low.size() < 1 || a.low.size() != a.high.size()) {
      return absl::InvalidArgumentError(
          "SafetyFilterOptions.action_space must be set (a box with low/high of one size, or "
          "Discrete)");
    }
    for (Eigen::Index i = 0; i < a.low.size(); ++i) {
      if (!std::isfinite(a.low[i]) || !std::isfinite(a.high[i]) || a.low[i] > a.high[i]) {
        return absl::InvalidArgumentError(absl::StrCat(
            "SafetyFilterOptions.action_space bounds [", i,
            "] must be finite with low <= high, got [", a.low[i], ", ", a.high[i], "]"));
      }
    }
  }
  if (o.fallback_action.size() > 0) {
    if (o.fallback_action.size() != a.dim()) {
      return absl::InvalidArgumentError(
          absl::StrCat("SafetyFilterOptions.fallback_action has ", o.fallback_action.size(),
                       " values, the action space ", a.dim()));
    }
    if (absl::Status s = sim::ValidateAction(a, o.fallback_action); !s.ok()) {
      return core::Annotate(s, "SafetyFilterOptions.fallback_action");
    }
    if (!a.is_discrete()) {
      for (Eigen::Index i = 0; i < a.low.size(); ++i) {
        if (o.fallback_action[i] < a.low[i] || o.fallback_action[i] > a.high[i]) {
          return absl::InvalidArgumentError(absl::StrCat(
              "SafetyFilterOptions.fallback_action[", i, "] = ", o.fallback_action[i],
              " is outside the action space"));
        }
      }
    }
  }
  if (o.observation_dim < 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "SafetyFilterOptions.observation_dim must be >= 0, got ", o.observation_dim));
  }
  if (!o.initial_critic.empty() && o.mode != SafetyFilterMode::kQFilter) {
    return absl::InvalidArgumentError(
        "SafetyFilterOptions.initial_critic is only valid in mode q_filter");
  }
  if (o.mode == SafetyFilterMode::kQFilter) {
    if (!o.critic_factory) {
      return absl::InvalidArgumentError(
          "SafetyFilterOptions.critic_factory must be set for mode q_filter");
    }
    if (o.critic_policy.empty()) {
      return absl::InvalidArgumentError("SafetyFilterOptions.critic_policy must not be empty");
    }
  }
  if (o.mode == SafetyFilterMode::kCbfQp) {
    if (a.is_discrete() || a.dim() != 2) {
      return absl::InvalidArgumentError(absl::StrCat(
          "SafetyFilterOptions.action_space must be a 2-D box for mode cbf_qp, got ",
          a.DebugString()));
    }
    if (!std::isnan(o.ego_safety_distance) &&
        !(std::isfinite(o.ego_safety_distance) && o.ego_safety_distance > 0.0)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "SafetyFilterOptions.ego_safety_distance must be > 0 (or NaN for world.d_s_max), got ",
          o.ego_safety_distance));
    }
    COSAFE_RETURN_IF_ERROR(core::Annotate(safety::CbfQpFilter::Create(o.cbf_qp).status(),
                                          "SafetyFilterOptions.cbf_qp"));
    COSAFE_RETURN_IF_ERROR(core::Annotate(sim::MultiAgentWorld::Create(o.world).status(),
                                          "SafetyFilterOptions.world"));
  }
  if (o.observation_window < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "SafetyFilterOptions.observation_window must be >= 1, got ", o.observation_window));
  }
  if (o.match_timeout < absl::ZeroDuration()) {
    return absl::InvalidArgumentError(
        absl::StrCat("SafetyFilterOptions.match_timeout must be >= 0, got ",
                     absl::FormatDuration(o.match_timeout)));
  }
  if (o.publish_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError(
        absl::StrCat("SafetyFilterOptions.publish_timeout must be > 0, got ",
                     absl::FormatDuration(o.publish_timeout)));
  }
  for (const auto& [field, topic] :
       {std::pair<absl::string_view, const std::string*>{"observation_topic", &o.observation_topic},
        {"nominal_action_topic", &o.nominal_action_topic},
        {"action_topic", &o.action_topic},
        {"policy_update_topic", &o.policy_update_topic}}) {
    COSAFE_RETURN_IF_ERROR(core::Annotate(transport::ValidateTopicName(*topic),
                                          absl::StrCat("SafetyFilterOptions.", field)));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<SafetyFilterService>> SafetyFilterService::Create(
    transport::Bus* bus, SafetyFilterOptions options) {
  if (bus == nullptr) return absl::InvalidArgumentError("SafetyFilterService: bus is null");
  COSAFE_RETURN_IF_ERROR(ValidateSafetyFilterOptions(options));
  if (options.fallback_action.size() == 0) {
    options.fallback_action = DefaultFallback(options.action_space);
  }
  std::unique_ptr<SafetyFilterService> svc(new SafetyFilterService(std::move(options)));
  COSAFE_RETURN_IF_ERROR(svc->Init(bus));
  return svc;
}

SafetyFilterService::SafetyFilterService(SafetyFilterOptions options)
    : options_(std::move(options)), eps2_(options_.eps2) {}

absl::Status SafetyFilterService::Init(transport::Bus* bus) {
  const SafetyFilterOptions& o = options_;
  const int act_dim = o.action_space.dim();
  scratch_.u.resize(act_dim);
  scratch_.out.resize(act_dim);
  window_.assign(static_cast<size_t>(o.observation_window), nullptr);
  if (o.mode == SafetyFilterMode::kCbfQp) {
    COSAFE_ASSIGN_OR_RETURN(safety::CbfQpFilter qp, safety::CbfQpFilter::Create(o.cbf_qp));
    cbf_ = std::make_unique<safety::CbfQpFilter>(qp);
    scratch_.cbf = cbf_.get();
    COSAFE_ASSIGN_OR_RETURN(auto world, sim::MultiAgentWorld::Create(o.world));
    frame_dim_ = world->frame_dim();
    num_observed_ = world->num_observed();
    world_obs_dim_ = world->observation_dim();
    newest_frame_offset_ = world_obs_dim_ - frame_dim_;
    ego_model_.d_s = std::isnan(o.ego_safety_distance) ? o.world.d_s_max : o.ego_safety_distance;
    ego_model_.a_max = o.world.a_max;
    scratch_.others.resize(static_cast<size_t>(std::max(num_observed_, 1)));
    absl::MutexLock lock(&filter_one_mu_);
    one_scratch_.others.resize(scratch_.others.size());
    one_cbf_ = std::make_unique<safety::CbfQpFilter>(std::move(qp));
    one_scratch_.cbf = one_cbf_.get();
  }
  if (o.mode == SafetyFilterMode::kQFilter) {
    if (!o.initial_critic.empty()) {
      transport::PolicyUpdate initial;
      initial.run_id = o.run_id;
      initial.policy = o.critic_policy;
      initial.version = 1;
      initial.format = kCheckpointFormat;
      initial.checkpoint = o.initial_critic;
      COSAFE_RETURN_IF_ERROR(
          core::Annotate(LoadCritic(initial), "SafetyFilterOptions.initial_critic"));
    }
    std::map<std::string, PolicyLoader::Handler> handlers;
    handlers[o.critic_policy] = [this](const transport::PolicyUpdate& u) { return LoadCritic(u); };
    COSAFE_ASSIGN_OR_RETURN(loader_, PolicyLoader::Create(bus, o.policy_update_topic, o.run_id,
                                                          std::move(handlers)));
  }
  transport::SubscriberOptions sub_options;
  sub_options.run_id_filter = o.run_id;
  if (o.mode != SafetyFilterMode::kNone) {
    COSAFE_ASSIGN_OR_RETURN(obs_sub_, bus->CreateSubscriber<transport::ObservationBatch>(
                                          o.observation_topic, "batch", sub_options));
  }
  COSAFE_ASSIGN_OR_RETURN(nominal_sub_, bus->CreateSubscriber<transport::NominalActionBatch>(
                                            o.nominal_action_topic, "command", sub_options));
  COSAFE_ASSIGN_OR_RETURN(action_pub_, bus->CreatePublisher<transport::ActionBatch>(
                                           o.action_topic,
                                           WithRetrySlice(transport::QosProfile::Command())));
  return absl::OkStatus();
}

SafetyFilterService::~SafetyFilterService() { Stop(); }

std::string SafetyFilterService::Describe() const {
  return absl::StrCat(
      "safety-filter mode ", SafetyFilterModeName(options_.mode),
      options_.mode == SafetyFilterMode::kQFilter
          ? absl::StrCat(" (eps2 ", eps2(), ", critic policy '", options_.critic_policy,
                         "' from ", options_.policy_update_topic, ")")
          : std::string(),
      ": takes ", options_.nominal_action_topic,
      options_.mode == SafetyFilterMode::kNone ? std::string()
                                               : absl::StrCat(" and ", options_.observation_topic),
      ", publishes ", options_.action_topic);
}

absl::Status SafetyFilterService::Start() {
  if (started_.exchange(true)) {
    return absl::FailedPreconditionError("SafetyFilterService already started");
  }
  if (loader_ != nullptr) loader_->Start();
  worker_ = std::thread([this] { Run(); });
  return absl::OkStatus();
}

void SafetyFilterService::Stop() {
  stop_.store(true, std::memory_order_release);
  if (worker_.joinable()) worker_.join();
  if (loader_ != nullptr) loader_->Stop();
}

absl::StatusOr<double> SafetyFilterService::SetEps2(double eps2) {
  if (!std::isfinite(eps2)) {
    return absl::InvalidArgumentError(absl::StrCat("eps2 must be finite, got ", eps2));
  }
  return eps2_.exchange(eps2, std::memory_order_relaxed);
}

std::optional<CriticSource> SafetyFilterService::current_critic() const {
  const std::shared_ptr<CriticSlot> slot = critic_.load(std::memory_order_acquire);
  if (slot == nullptr) return std::nullopt;
  return CriticSource{slot->version, slot->update};
}

uint64_t SafetyFilterService::critic_version() const {
  const std::shared_ptr<CriticSlot> slot = critic_.load(std::memory_order_acquire);
  return slot == nullptr ? 0 : slot->version;
}

absl::StatusOr<FilterOneResult> SafetyFilterService::FilterOne(const Eigen::VectorXd& state,
                                                               const Eigen::VectorXd& nominal) {
  const SafetyFilterOptions& o = options_;
  const int want_state = o.mode == SafetyFilterMode::kCbfQp ? world_obs_dim_ : o.observation_dim;
  if (want_state > 0 && state.size() != want_state) {
    return absl::InvalidArgumentError(absl::StrCat("FilterRequest.state has ", state.size(),
                                                   " values, the observation ", want_state));
  }
  for (Eigen::Index i = 0; i < state.size(); ++i) {
    if (!std::isfinite(state[i])) {
      return absl::InvalidArgumentError(
          absl::StrCat("FilterRequest.state[", i, "] is not finite (", state[i], ")"));
    }
  }
  if (nominal.size() != o.action_space.dim()) {
    return absl::InvalidArgumentError(absl::StrCat("FilterRequest.nominal_action has ",
                                                   nominal.size(), " values, the action space ",
                                                   o.action_space.dim()));
  }
  FilterOneResult r;
  r.nominal_nonfinite = !nominal.allFinite();
  absl::MutexLock lock(&filter_one_mu_);
  if (o.mode == SafetyFilterMode::kQFilter) {
    const std::shared_ptr<CriticSlot> slot = critic_.load(std::memory_order_acquire);
    if (slot == nullptr) {
      return absl::FailedPreconditionError(absl::StrCat(
          "run '", o.run_id, "' has no critic yet (no PolicyUpdate of policy '", o.critic_policy,
          "' loaded)"));
    }
    if (one_critic_ == nullptr || one_version_ != slot->version) {
      COSAFE_ASSIGN_OR_RETURN(one_critic_, o.critic_factory(*slot->update));
      if (one_critic_ == nullptr) return absl::InternalError("critic_factory returned no critic");
      one_version_ = slot->version;
    }
    r.critic_version = one_version_;
  }
  one_scratch_.x = state;
  one_scratch_.u = nominal;
  const double eps2 = eps2_.load(std::memory_order_relaxed);
  r.intervened = FilterInPlace(one_critic_.get(), eps2, &one_scratch_, &r.q_nominal);
  r.action = one_scratch_.u;
  decisions_.fetch_add(1, std::memory_order_relaxed);
  if (r.intervened) interventions_.fetch_add(1, std::memory_order_relaxed);
  return r;
}

SafetyFilterStats SafetyFilterService::stats() const {
  SafetyFilterStats s;
  s.batches = batches_.load(std::memory_order_relaxed);
  s.decisions = decisions_.load(std::memory_order_relaxed);
  s.interventions = interventions_.load(std::memory_order_relaxed);
  s.nonfinite_replaced = nonfinite_.load(std::memory_order_relaxed);
  s.unfiltered_no_critic = no_critic_.load(std::memory_order_relaxed);
  s.unmatched_nominal = unmatched_.load(std::memory_order_relaxed);
  s.rejected_nominal = rejected_.load(std::memory_order_relaxed);
  s.critic_version = critic_version();
  if (loader_ != nullptr) {
    const PolicyLoaderStats l = loader_->stats();
    s.swaps = l.swaps;
    s.stale_updates = l.stale_updates;
    s.failed_loads = l.failed_loads;
  }
  s.publish_retries = retries_.load(std::memory_order_relaxed);
  const LatencyPercentiles p = latency_.Percentiles();
  s.latency_p50_us = p.p50_us;
  s.latency_p99_us = p.p99_us;
  return s;
}

absl::Status SafetyFilterService::LoadCritic(const transport::PolicyUpdate& update) {
  auto next = std::make_shared<CriticSlot>();
  COSAFE_ASSIGN_OR_RETURN(next->critic, options_.critic_factory(update));
  if (next->critic == nullptr) return absl::InternalError("critic_factory returned no critic");
  next->version = update.version;
  next->update = std::make_shared<const transport::PolicyUpdate>(update);
  critic_.store(std::move(next), std::memory_order_release);
  return absl::OkStatus();
}

void SafetyFilterService::Run() {
  while (!stop_.load(std::memory_order_acquire)) {
    const Clock::time_point before = Clock::now();
    std::shared_ptr<const transport::NominalActionBatch> nominal =
        nominal_sub_->TakeShared(absl::Milliseconds(50));
    if (nominal == nullptr) {
      if (Clock::now() - before < std::chrono::milliseconds(1)) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));  // bus stopped under us
      }
      continue;
    }
    const absl::Status s = Process(*nominal);
    if (absl::IsCancelled(s)) return;
    if (!s.ok()) {
      COSAFE_LOG_ERROR("safety-filter (run '{}'): step {} of env_id {}: {}", options_.run_id,
                       nominal->step, nominal->env_id, s.ToString());
    }
    latency_.Record(
        std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now() - before).count());
  }
}

void SafetyFilterService::Remember(std::shared_ptr<const transport::ObservationBatch> obs) {
  window_[window_next_] = std::move(obs);
  window_next_ = (window_next_ + 1) % window_.size();
}

std::shared_ptr<const transport::ObservationBatch> SafetyFilterService::MatchObservation(
    uint32_t env_id, uint64_t step) {
  auto find = [&]() -> std::shared_ptr<const transport::ObservationBatch> {
    for (auto& slot : window_) {
      if (slot != nullptr && slot->env_id == env_id && slot->step == step) return slot;
    }
    return nullptr;
  };
  while (auto obs = obs_sub_->TakeShared(absl::ZeroDuration())) Remember(std::move(obs));
  if (auto hit = find()) return hit;
  const Clock::time_point deadline = Clock::now() + absl::ToChronoNanoseconds(options_.match_timeout);
  while (!stop_.load(std::memory_order_acquire)) {
    const auto left = deadline - Clock::now();
    if (left <= Clock::duration::zero()) break;
    auto obs = obs_sub_->TakeShared(
        absl::FromChrono(std::min<Clock::duration>(left, std::chrono::milliseconds(50))));
    if (obs == nullptr) continue;
    const bool match = obs->env_id == env_id && obs->step == step;
    Remember(obs);
    if (match) return obs;
  }
  return nullptr;
}

bool SafetyFilterService::IsValidAction(const Eigen::VectorXd& u) const {
  if (!u.allFinite()) return false;
  if (!options_.action_space.is_discrete()) return true;
  return sim::ValidateAction(options_.action_space, u).ok();
}

bool SafetyFilterService::FilterCbfQp(Scratch* sc, bool nominal_finite) {
  const SafetyFilterOptions& o = options_;
  const Eigen::VectorXd& obs = sc->x;
  Eigen::VectorXd* u = &sc->u;
  std::vector<safety::AgentState2D>& others = sc->others;
  const double field = o.world.field_size;
  const double v_max = o.world.obs_v_max;
  const double* f = obs.data() + newest_frame_offset_;
  auto state = [&](const double* a) {
    safety::AgentState2D s;
    s.p = Eigen::Vector2d(a[0] * field, a[1] * field);
    s.v = Eigen::Vector2d(2.0 * v_max * a[2] - v_max, 2.0 * v_max * a[3] - v_max);
    return s;
  };
  const safety::AgentState2D ego = state(f);
  const double alpha = std::clamp(f[7], 0.0, 1.0);
  size_t k = 0;
  for (int s = 0; s < num_observed_; ++s) {
    const double* slot = f + sim::MultiAgentWorld::kEgoFeatures + s * sim::MultiAgentWorld::kNeighbourFeatures;
    if (slot[sim::MultiAgentWorld::kNeighbourFeatures - 1] > 0.5) others[k++] = state(slot);
  }
  const Eigen::Vector2d a_nom =
      nominal_finite ? Eigen::Vector2d((*u)[0], (*u)[1]) : Eigen::Vector2d::Zero();
  const safety::Qp2Solution sol = sc->cbf->Filter(
      ego, ego_model_, alpha, std::span<const safety::AgentState2D>(others.data(), k), a_nom);
  const bool changed = (sol.a - a_nom).cwiseAbs().maxCoeff() > kUnchangedTolerance;
  (*u)[0] = sol.a[0];
  (*u)[1] = sol.a[1];
  return changed;
}

bool SafetyFilterService::FilterColumn(const transport::NominalActionBatch& nominal,
                                       const transport::ObservationBatch* obs, int i,
                                       safety::SafetyCritic* critic, double eps2,
                                       transport::ActionBatch* out) {
  scratch_.u = nominal.action.col(i);
  if (obs != nullptr) scratch_.x = obs->obs.col(i);
  double q_nominal = 0.0;
  const bool intervened = FilterInPlace(critic, eps2, &scratch_, &q_nominal);
  out->action.col(i) = scratch_.u;
  return intervened;
}

bool SafetyFilterService::FilterInPlace(safety::SafetyCritic* critic, double eps2, Scratch* s,
                                        double* q_nominal) {
  const sim::Space& space = options_.action_space;
  Eigen::VectorXd& u = s->u;
  const bool finite = u.allFinite();
  bool intervened = false;
  bool replaced = !finite;
  *q_nominal = std::numeric_limits<double>::quiet_NaN();
  switch (options_.mode) {
    case SafetyFilterMode::kNone:
      break;
    case SafetyFilterMode::kQFilter:
      if (critic == nullptr) {
        no_critic_.fetch_add(1, std::memory_order_relaxed);
      } else {
        safety::QSafetyFilter filter(critic, eps2);
        const safety::FilterResult r = filter.Filter(s->x, u, &s->out);
        u = s->out;
        intervened = r.intervened;
        *q_nominal = r.q_task;
        replaced = false;  // pi_safe(x) took its place (counted below when !finite)
      }
      break;
    case SafetyFilterMode::kCbfQp:
      intervened = FilterCbfQp(s, finite);
      replaced = false;
      break;
  }
  if (replaced) u = options_.fallback_action;
  if (!space.is_discrete()) {
    for (Eigen::Index r = 0; r < u.size(); ++r) {
      if (std::isfinite(u[r])) u[r] = std::clamp(u[r], space.low[r], space.high[r]);
    }
  }
  bool counted = !finite;
  if (!IsValidAction(u)) {
    u = options_.fallback_action;  // a broken critic / QP, or an invalid discrete index
    counted = true;
  }
  if (counted) {
    nonfinite_.fetch_add(1, std::memory_order_relaxed);
    intervened = true;
  }
  return intervened;
}

absl::Status SafetyFilterService::Process(const transport::NominalActionBatch& nominal) {
  const int n = nominal.num_envs();
  const int act_dim = options_.action_space.dim();
  if (nominal.act_dim() != act_dim) {
    const uint64_t k = rejected_.fetch_add(1, std::memory_order_relaxed) + 1;
    if (k <= 10) {
      COSAFE_LOG_WARN("safety-filter: nominal batch step {} has act_dim {}, expected {}",
                      nominal.step, nominal.act_dim(), act_dim);
    }
    return absl::OkStatus();
  }
  std::shared_ptr<const transport::ObservationBatch> obs;
  if (options_.mode != SafetyFilterMode::kNone) {
    obs = MatchObservation(nominal.env_id, nominal.step);
    if (stop_.load(std::memory_order_acquire)) return absl::CancelledError("stopping");
    if (obs == nullptr) {
      const uint64_t k = unmatched_.fetch_add(1, std::memory_order_relaxed) + 1;
      if (k <= 10 || k % 1000 == 0) {
        COSAFE_LOG_WARN("safety-filter: no observation for env_id {} step {} within {} ({} so far)",
                        nominal.env_id, nominal.step, absl::FormatDuration(options_.match_timeout),
                        k);
      }
      return absl::OkStatus();
    }
    const bool bad_dim =
        options_.mode == SafetyFilterMode::kCbfQp && obs->obs_dim() != world_obs_dim_;
    if (obs->num_envs() != n || bad_dim) {
      const uint64_t k = rejected_.fetch_add(1, std::memory_order_relaxed) + 1;
      if (k <= 10) {
        COSAFE_LOG_WARN("safety-filter: step {}: observation {}x{} does not fit nominal {}x{}",
                        nominal.step, obs->obs_dim(), obs->num_envs(), act_dim, n);
      }
      return absl::OkStatus();
    }
  }
  std::shared_ptr<CriticSlot> critic;
  if (options_.mode == SafetyFilterMode::kQFilter) critic = critic_.load(std::memory_order_acquire);
  const double eps2 = eps2_.load(std::memory_order_relaxed);

  auto out = std::make_shared<transport::ActionBatch>();
  out->run_id = nominal.run_id;
  out->env_id = nominal.env_id;
  out->step = nominal.step;
  out->timestamp_ns = nominal.timestamp_ns;
  out->policy_version = nominal.policy_version;
  out->action.resize(act_dim, n);
  out->intervened.assign(static_cast<size_t>(n), 0);
  uint64_t interventions = 0;
  for (int i = 0; i < n; ++i) {
    const bool iv = FilterColumn(nominal, obs.get(), i,
                                 critic != nullptr ? critic->critic.get() : nullptr, eps2, out.get());
    out->intervened[static_cast<size_t>(i)] = iv ? 1 : 0;
    interventions += iv ? 1 : 0;
  }
  // Counted before the publish, so a reader that got the batch sees it counted.
  decisions_.fetch_add(static_cast<uint64_t>(n), std::memory_order_relaxed);
  interventions_.fetch_add(interventions, std::memory_order_relaxed);
  batches_.fetch_add(1, std::memory_order_relaxed);
  return PublishWithRetry(*action_pub_, out, options_.publish_timeout, stop_, &retries_);
}

}  // namespace cosafe::services
