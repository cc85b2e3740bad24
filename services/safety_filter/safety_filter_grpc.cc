#include "services/safety_filter/safety_filter_grpc.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "libs/core/logging.h"
#include "libs/core/status.h"
#include "libs/experiment/spec_convert.h"
#include "libs/safety/q_filter.h"
#include "libs/sim/double_integrator_1d.h"
#include "services/safety_filter/safety_filter_config.h"

namespace cosafe::services {
namespace {

namespace v1 = ::cosafe::experiment::v1;
namespace sf = ::cosafe::safetyfilter::v1;
using Clock = std::chrono::steady_clock;

void ToRepeated(const Eigen::VectorXd& v, google::protobuf::RepeatedField<double>* out) {
  out->Clear();
  out->Reserve(static_cast<int>(v.size()));
  for (Eigen::Index i = 0; i < v.size(); ++i) out->Add(v[i]);
}

Eigen::VectorXd FromRepeated(const google::protobuf::RepeatedField<double>& r) {
  Eigen::VectorXd v(r.size());
  for (int i = 0; i < r.size(); ++i) v[i] = r[i];
  return v;
}

// SearchEps2Request.options over safety::Alg1Options' defaults (the proto
// contract), each set field range-checked.
absl::StatusOr<safety::Alg1Options> Alg1OptionsOf(const v1::Alg1Search& a) {
  if (a.has_restarts() && a.restarts() < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "SearchEps2Request.options.restarts must be >= 1, got ", a.restarts()));
  }
  if (a.has_step_size() && !(std::isfinite(a.step_size()) && a.step_size() > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "SearchEps2Request.options.step_size must be finite and > 0, got ", a.step_size()));
  }
  if (a.has_tolerance() && !(std::isfinite(a.tolerance()) && a.tolerance() > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "SearchEps2Request.options.tolerance must be finite and > 0, got ", a.tolerance()));
  }
  if (a.has_max_iterations() && a.max_iterations() < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "SearchEps2Request.options.max_iterations must be >= 1, got ", a.max_iterations()));
  }
  if (a.has_max_start_draws() && a.max_start_draws() < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "SearchEps2Request.options.max_start_draws must be >= 1, got ", a.max_start_draws()));
  }
  return experiment::internal::FillAlg1Over(a, safety::Alg1Options());
}

// state_low / state_high: both empty, or both `dim` finite values, low <= high.
absl::Status CheckStateBox(const sf::SearchEps2Request& r, int dim) {
  if (r.state_low().empty() && r.state_high().empty()) return absl::OkStatus();
  if (r.state_low().size() != dim || r.state_high().size() != dim) {
    return absl::InvalidArgumentError(absl::StrCat(
        "SearchEps2Request.state_low and state_high must both be empty or both have ", dim,
        " values (the physical state of Alg. 1), got ", r.state_low().size(), " and ",
        r.state_high().size()));
  }
  for (int i = 0; i < dim; ++i) {
    const double lo = r.state_low(i);
    const double hi = r.state_high(i);
    if (!std::isfinite(lo) || !std::isfinite(hi) || lo > hi) {
      return absl::InvalidArgumentError(absl::StrCat("SearchEps2Request.state_low[", i,
                                                     "] / state_high[", i,
                                                     "] must be finite with low <= high, got ",
                                                     lo, " and ", hi));
    }
  }
  return absl::OkStatus();
}

v1::SafetyMode Normalised(v1::SafetyMode mode) {
  return mode == v1::SAFETY_MODE_UNSPECIFIED ? v1::SAFETY_MODE_NONE : mode;
}

}  // namespace

absl::StatusOr<std::unique_ptr<SafetyFilterGrpcHost>> SafetyFilterGrpcHost::Start(
    transport::Bus* bus, const std::string& listen) {
  if (bus == nullptr) return absl::InvalidArgumentError("SafetyFilterGrpcHost: bus is null");
  std::unique_ptr<SafetyFilterGrpcHost> host(new SafetyFilterGrpcHost(bus));
  COSAFE_ASSIGN_OR_RETURN(StartedGrpcServer started,
                          StartGrpcServer(listen, {host.get()}, {kSafetyFilterServiceName}));
  host->server_ = std::move(started.server);
  host->port_ = started.port;
  host->listen_ = listen;
  return host;
}

SafetyFilterGrpcHost::~SafetyFilterGrpcHost() { Shutdown(); }

std::string SafetyFilterGrpcHost::Describe() const {
  return absl::StrCat(kSafetyFilterServiceName, " on port ", port_,
                      " (modes none, cbf_qp, q_filter; runs configured over gRPC)");
}

void SafetyFilterGrpcHost::Shutdown() {
  {
    absl::MutexLock lock(&mu_);
    if (shut_down_) return;
    shut_down_ = true;
  }
  if (server_ != nullptr) {
    server_->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(2));
  }
  std::map<std::string, std::shared_ptr<Run>> runs;
  {
    absl::MutexLock lock(&mu_);
    runs.swap(runs_);
  }
  for (auto& [id, run] : runs) run->service->Stop();
}

absl::StatusOr<std::shared_ptr<SafetyFilterGrpcHost::Run>> SafetyFilterGrpcHost::Find(
    absl::string_view field, const std::string& run_id) {
  if (run_id.empty()) return absl::InvalidArgumentError(absl::StrCat(field, " is empty"));
  absl::MutexLock lock(&mu_);
  auto it = runs_.find(run_id);
  if (it == runs_.end()) {
    return absl::NotFoundError(
        absl::StrCat("run '", run_id, "' is not configured on this safety filter"));
  }
  return it->second;
}

absl::StatusOr<std::shared_ptr<SafetyFilterGrpcHost::Run>> SafetyFilterGrpcHost::FindQFilter(
    absl::string_view field, const std::string& run_id) {
  COSAFE_ASSIGN_OR_RETURN(std::shared_ptr<Run> run, Find(field, run_id));
  if (run->mode != v1::SAFETY_MODE_Q_FILTER) {
    return absl::FailedPreconditionError(absl::StrCat(
        "run '", run_id, "' is configured with ", v1::SafetyMode_Name(run->mode),
        ", not SAFETY_MODE_Q_FILTER"));
  }
  return run;
}

// ---- handlers ---------------------------------------------------------------

grpc::Status SafetyFilterGrpcHost::Configure(grpc::ServerContext*, const sf::ConfigureRequest* req,
                                             sf::ConfigureResponse* resp) {
  return ToGrpcStatus(DoConfigure(*req, resp));
}
grpc::Status SafetyFilterGrpcHost::SetEps2(grpc::ServerContext*, const sf::SetEps2Request* req,
                                           sf::SetEps2Response* resp) {
  return ToGrpcStatus(DoSetEps2(*req, resp));
}
grpc::Status SafetyFilterGrpcHost::SearchEps2(grpc::ServerContext* context,
                                              const sf::SearchEps2Request* req,
                                              sf::SearchEps2Response* resp) {
  return ToGrpcStatus(DoSearchEps2(context, *req, resp));
}
grpc::Status SafetyFilterGrpcHost::GetStats(grpc::ServerContext*, const sf::GetStatsRequest* req,
                                            sf::SafetyFilterStats* resp) {
  return ToGrpcStatus(DoGetStats(*req, resp));
}
grpc::Status SafetyFilterGrpcHost::Filter(grpc::ServerContext*, const sf::FilterRequest* req,
                                          sf::FilterResponse* resp) {
  return ToGrpcStatus(DoFilter(*req, resp));
}

absl::Status SafetyFilterGrpcHost::DoConfigure(const sf::ConfigureRequest& request,
                                               sf::ConfigureResponse* response) {
  if (!request.has_config()) {
    return absl::InvalidArgumentError("ConfigureRequest.config is required");
  }
  const sf::SafetyFilterConfig& config = request.config();
  COSAFE_ASSIGN_OR_RETURN(SafetyFilterRunPlan plan, SafetyFilterRunPlanFromConfig(config));
  auto run = std::make_shared<Run>();
  run->mode = Normalised(config.mode());
  run->recipe = std::move(plan.recipe);
  absl::MutexLock configure(&configure_mu_);
  COSAFE_ASSIGN_OR_RETURN(run->service, SafetyFilterService::Create(bus_, std::move(plan.options)));
  std::shared_ptr<Run> old;
  {
    absl::MutexLock lock(&mu_);
    if (shut_down_) return absl::UnavailableError("the safety filter host is shutting down");
    auto it = runs_.find(config.run_id());
    if (it != runs_.end()) {
      old = std::move(it->second);
      runs_.erase(it);
    }
  }
  if (old != nullptr) old->service->Stop();
  COSAFE_RETURN_IF_ERROR(run->service->Start());
  {
    absl::MutexLock lock(&mu_);
    if (shut_down_) {
      run->service->Stop();
      return absl::UnavailableError("the safety filter host is shutting down");
    }
    runs_[config.run_id()] = run;
  }
  COSAFE_LOG_INFO("safety-filter: run '{}' configured{}: {}", config.run_id(),
                  old != nullptr ? " (replaced)" : "", run->service->Describe());
  response->set_state_dim(plan.state_dim);
  response->set_act_dim(plan.act_dim);
  response->set_critic_version(run->service->critic_version());
  return absl::OkStatus();
}

absl::Status SafetyFilterGrpcHost::DoSetEps2(const sf::SetEps2Request& request,
                                             sf::SetEps2Response* response) {
  COSAFE_ASSIGN_OR_RETURN(std::shared_ptr<Run> run,
                          FindQFilter("SetEps2Request.run_id", request.run_id()));
  if (!std::isfinite(request.eps2())) {
    return absl::InvalidArgumentError(
        absl::StrCat("SetEps2Request.eps2 must be finite, got ", request.eps2()));
  }
  COSAFE_ASSIGN_OR_RETURN(const double previous, run->service->SetEps2(request.eps2()));
  response->set_previous_eps2(previous);
  return absl::OkStatus();
}

absl::Status SafetyFilterGrpcHost::DoSearchEps2(grpc::ServerContext* context,
                                                const sf::SearchEps2Request& request,
                                                sf::SearchEps2Response* response) {
  COSAFE_ASSIGN_OR_RETURN(std::shared_ptr<Run> run,
                          FindQFilter("SearchEps2Request.run_id", request.run_id()));
  if (!run->recipe.has_value()) {
    return absl::FailedPreconditionError(
        absl::StrCat("run '", request.run_id(), "' has no environment to roll pi_safe out in"));
  }
  const experiment::QFilterRecipeOptions& recipe = *run->recipe;
  COSAFE_ASSIGN_OR_RETURN(safety::Alg1Options alg1, Alg1OptionsOf(request.options()));
  COSAFE_RETURN_IF_ERROR(CheckStateBox(request, experiment::RecipeStateDim(recipe)));
  alg1.t_max = experiment::RecipeHorizon(recipe);
  alg1.seed = request.seed();
  alg1.max_over_bracketed_only = request.max_over_bracketed_only();
  if (!request.state_low().empty()) {
    alg1.state_low = FromRepeated(request.state_low());
    alg1.state_high = FromRepeated(request.state_high());
  }
  COSAFE_RETURN_IF_ERROR(
      core::Annotate(safety::ValidateAlg1Options(alg1), "SearchEps2Request.options"));

  const std::optional<CriticSource> source = run->service->current_critic();
  if (!source.has_value()) {
    return absl::FailedPreconditionError(absl::StrCat(
        "run '", request.run_id(), "' has no critic yet (no PolicyUpdate of policy '",
        run->service->options().critic_policy, "' loaded, no critic_checkpoint)"));
  }
  // A private instance: the worker's critic keeps scratch buffers.
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<safety::SafetyCritic> critic,
                          run->service->options().critic_factory(*source->update));
  if (critic == nullptr) return absl::InternalError("critic_factory returned no critic");

  const Clock::time_point start = Clock::now();
  COSAFE_ASSIGN_OR_RETURN(
      const safety::Eps2Result result,
      experiment::SearchRecipeEps2(critic.get(), recipe, alg1, [context] {
        return context != nullptr && context->IsCancelled();
      }));
  const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();

  response->set_eps2(result.eps2);
  response->set_best_trial(result.best_trial);
  response->set_eps2_all(result.eps2_all);
  response->set_converged_trials(result.converged_trials);
  response->set_bracketed_trials(result.bracketed_trials);
  response->set_bracketed_only(result.bracketed_only);
  for (const safety::Alg1Trial& t : result.trials) {
    sf::Alg1Trial* out = response->add_trials();
    ToRepeated(t.start, out->mutable_start());
    ToRepeated(t.final_state, out->mutable_final_state());
    out->set_start_value(t.start_value);
    out->set_eps2(t.eps2);
    out->set_iterations(t.iterations);
    out->set_converged(t.converged);
    out->set_final_step_size(t.final_step_size);
    out->set_last_length(t.last_length);
    out->set_start_draws(t.start_draws);
    out->set_bracketed(t.bracketed);
  }
  response->set_critic_version(source->version);
  response->set_elapsed_seconds(elapsed);
  if (request.apply()) {
    if (!std::isfinite(result.eps2)) {
      return absl::InternalError(absl::StrCat("Alg. 1 returned a non-finite eps2 ", result.eps2));
    }
    COSAFE_RETURN_IF_ERROR(run->service->SetEps2(result.eps2).status());
    response->set_applied(true);
  }
  COSAFE_LOG_INFO("safety-filter: run '{}': Alg. 1 on critic v{}: eps2 {} over {} trials in "
                  "{:.2f} s{}",
                  request.run_id(), source->version, result.eps2, result.trials.size(), elapsed,
                  request.apply() ? " (applied)" : "");
  return absl::OkStatus();
}

absl::Status SafetyFilterGrpcHost::DoGetStats(const sf::GetStatsRequest& request,
                                              sf::SafetyFilterStats* response) {
  COSAFE_ASSIGN_OR_RETURN(std::shared_ptr<Run> run,
                          Find("GetStatsRequest.run_id", request.run_id()));
  const SafetyFilterStats s = run->service->stats();
  response->set_run_id(request.run_id());
  response->set_mode(run->mode);
  response->set_decisions(static_cast<int64_t>(s.decisions));
  response->set_interventions(static_cast<int64_t>(s.interventions));
  response->set_nonfinite_replaced(static_cast<int64_t>(s.nonfinite_replaced));
  response->set_intervention_rate(s.decisions == 0 ? 0.0
                                                   : static_cast<double>(s.interventions) /
                                                         static_cast<double>(s.decisions));
  response->set_batches(static_cast<int64_t>(s.batches));
  response->set_rejected_batches(static_cast<int64_t>(s.rejected_nominal));
  response->set_eps2(run->service->eps2());
  response->set_critic_version(s.critic_version);
  return absl::OkStatus();
}

absl::Status SafetyFilterGrpcHost::DoFilter(const sf::FilterRequest& request,
                                            sf::FilterResponse* response) {
  COSAFE_ASSIGN_OR_RETURN(std::shared_ptr<Run> run,
                          Find("FilterRequest.run_id", request.run_id()));
  COSAFE_ASSIGN_OR_RETURN(const FilterOneResult r,
                          run->service->FilterOne(FromRepeated(request.state()),
                                                  FromRepeated(request.nominal_action())));
  ToRepeated(r.action, response->mutable_action());
  response->set_intervened(r.intervened);
  response->set_nominal_nonfinite(r.nominal_nonfinite);
  if (run->mode == v1::SAFETY_MODE_Q_FILTER && std::isfinite(r.q_nominal)) {
    response->set_q_nominal(r.q_nominal);
  }
  response->set_critic_version(r.critic_version);
  return absl::OkStatus();
}

grpc::Status SafetyFilterGrpcHost::Release(grpc::ServerContext* /*context*/,
                                           const sf::ReleaseRequest* request,
                                           sf::ReleaseResponse* response) {
  if (request->run_id().empty()) {
    return ToGrpcStatus(absl::InvalidArgumentError("ReleaseRequest.run_id is empty"));
  }
  absl::MutexLock configure_lock(&configure_mu_);
  std::shared_ptr<Run> run;
  {
    absl::MutexLock lock(&mu_);
    auto it = runs_.find(request->run_id());
    if (it != runs_.end()) {
      run = std::move(it->second);
      runs_.erase(it);
    }
  }
  if (run != nullptr) run->service->Stop();
  response->set_released(run != nullptr);
  return grpc::Status::OK;
}

}  // namespace cosafe::services
