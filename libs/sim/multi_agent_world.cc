#include "libs/sim/multi_agent_world.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "libs/core/random.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"

namespace cosafe::sim {
namespace {

constexpr int kMaxAgents = 61;  // CbfQpFilter holds at most 60 neighbour rows

absl::Status RequireOrdered(absl::string_view lo_field, double lo, absl::string_view hi_field,
                            double hi) {
  if (lo <= hi) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat(lo_field, " (", lo, ") must be <= ", hi_field, " (", hi, "): range inverted"));
}

absl::Status RequireIntInRange(absl::string_view field, int value, int lo, int hi) {
  if (value >= lo && value <= hi) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat(field, " must be in [", lo, ", ", hi, "], got ", value));
}

int DefaultNumObserved(int num_agents) { return num_agents <= 4 ? num_agents - 1 : 3; }

// A bound of the a_max_i range: 0 stands for a_max.
double ResolveAMax(double bound, double a_max) { return bound > 0.0 ? bound : a_max; }

// a_max_min / a_max_max: >= 0 (0 = a_max) and, resolved, <= a_max.
absl::Status RequireAMaxBound(absl::string_view field, double bound, double a_max) {
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative(field, bound));
  if (bound <= a_max) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(
      field, " (", bound, ") must be <= a_max (", a_max,
      "), the ego's action bound and the largest per-agent a_max; 0 = a_max"));
}

double Clip01(double x) { return std::clamp(x, 0.0, 1.0); }

double Cross(const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  return a.x() * b.y() - a.y() * b.x();
}

// Whether the closed segments [a, b] and [c, d] share a point.
bool SegmentsIntersect(const Eigen::Vector2d& a, const Eigen::Vector2d& b,
                       const Eigen::Vector2d& c, const Eigen::Vector2d& d) {
  const double o1 = Cross(b - a, c - a);
  const double o2 = Cross(b - a, d - a);
  const double o3 = Cross(d - c, a - c);
  const double o4 = Cross(d - c, b - c);
  if (o1 == 0.0 && o2 == 0.0) {  // collinear: overlapping projections
    const Eigen::Vector2d lo1 = a.cwiseMin(b), hi1 = a.cwiseMax(b);
    const Eigen::Vector2d lo2 = c.cwiseMin(d), hi2 = c.cwiseMax(d);
    return (lo1.array() <= hi2.array()).all() && (lo2.array() <= hi1.array()).all();
  }
  return o1 * o2 <= 0.0 && o3 * o4 <= 0.0;
}

// A start on a random side of the border and a goal on the opposite side.
void DrawBorderPair(core::RandomStream& rng, double field, AgentSpec* spec) {
  const uint64_t side = rng.UniformInt(4);
  const double u = rng.Uniform(0.0, field);
  const double w = rng.Uniform(0.0, field);
  switch (side) {
    case 0:  // left -> right
      spec->start = {0.0, u};
      spec->goal = {field, w};
      break;
    case 1:  // right -> left
      spec->start = {field, u};
      spec->goal = {0.0, w};
      break;
    case 2:  // bottom -> top
      spec->start = {u, 0.0};
      spec->goal = {w, field};
      break;
    default:  // top -> bottom
      spec->start = {u, field};
      spec->goal = {w, 0.0};
      break;
  }
}

}  // namespace

absl::StatusOr<std::unique_ptr<MultiAgentWorld>> MultiAgentWorld::Create(
    const MultiAgentWorldOptions& options) {
  return CreateImpl(options, /*allow_padded_slots=*/false);
}

absl::StatusOr<std::unique_ptr<MultiAgentWorld>> MultiAgentWorld::CreateImpl(
    const MultiAgentWorldOptions& o, bool allow_padded_slots) {
  COSAFE_RETURN_IF_ERROR(RequireIntInRange("num_agents", o.num_agents, 1, kMaxAgents));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("field_size", o.field_size));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("dt", o.dt));
  COSAFE_RETURN_IF_ERROR(RequireIntInRange("max_steps", o.max_steps, 1, 1 << 30));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("a_max", o.a_max));
  COSAFE_RETURN_IF_ERROR(RequireAMaxBound("a_max_min", o.a_max_min, o.a_max));
  COSAFE_RETURN_IF_ERROR(RequireAMaxBound("a_max_max", o.a_max_max, o.a_max));
  COSAFE_RETURN_IF_ERROR(RequireOrdered("a_max_min", ResolveAMax(o.a_max_min, o.a_max),
                                        "a_max_max", ResolveAMax(o.a_max_max, o.a_max)));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("k_p", o.k_p));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("k_d", o.k_d));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("goal_radius", o.goal_radius));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("d_s_min", o.d_s_min));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("d_s_max", o.d_s_max));
  COSAFE_RETURN_IF_ERROR(RequireOrdered("d_s_min", o.d_s_min, "d_s_max", o.d_s_max));
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("alpha_min", o.alpha_min, 0.0, 1.0));
  COSAFE_RETURN_IF_ERROR(core::RequireInRange("alpha_max", o.alpha_max, 0.0, 1.0));
  COSAFE_RETURN_IF_ERROR(RequireOrdered("alpha_min", o.alpha_min, "alpha_max", o.alpha_max));
  COSAFE_RETURN_IF_ERROR(
      RequireIntInRange("placement_attempts", o.placement_attempts, 1, 1 << 30));
  COSAFE_RETURN_IF_ERROR(RequireIntInRange("scenario_attempts", o.scenario_attempts, 1, 1 << 30));
  int num_observed = DefaultNumObserved(o.num_agents);
  if (o.num_observed != -1) {
    const int hi = allow_padded_slots ? kMaxAgents - 1 : o.num_agents - 1;
    if (o.num_observed < 0 || o.num_observed > hi) {
      return absl::InvalidArgumentError(absl::StrCat(
          "num_observed must be -1 or in [0, num_agents - 1 = ", o.num_agents - 1, "], got ",
          o.num_observed));
    }
    num_observed = o.num_observed;
  }
  COSAFE_RETURN_IF_ERROR(RequireIntInRange("frame_stack", o.frame_stack, 1, 1 << 20));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("obs_v_max", o.obs_v_max));
  COSAFE_RETURN_IF_ERROR(core::RequireLess("obs_h_min", o.obs_h_min, "obs_h_max", o.obs_h_max));
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("lambda_progress", o.lambda_progress));
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("co_safe_epsilon", o.co_safe_epsilon));
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("slack_weight", o.slack_weight));
  if (!(o.neighbour_responsibility > 0.0 && o.neighbour_responsibility <= 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "neighbour_responsibility must be in (0, 1], got ", o.neighbour_responsibility));
  }
  switch (o.episode_end) {
    case EpisodeEnd::kAllAgentsReached:
    case EpisodeEnd::kEgoReached:
      break;
    default:
      return absl::InvalidArgumentError("episode_end is not a known EpisodeEnd");
  }
  switch (o.alpha_source) {
    case AlphaSource::kKnown:
    case AlphaSource::kEstimated:
      break;
    default:
      return absl::InvalidArgumentError("alpha_source is not a known AlphaSource");
  }
  if (absl::Status s = safety::ValidateDecayRateEstimatorOptions(o.alpha_estimator); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("alpha_estimator.", s.message()));
  }
  switch (o.alpha_fit) {
    case AlphaFit::kAbsolute:
    case AlphaFit::kRelative:
      break;
    default:
      return absl::InvalidArgumentError("alpha_fit is not a known AlphaFit");
  }
  COSAFE_RETURN_IF_ERROR(core::RequirePositive("alpha_fit_min_abs_h", o.alpha_fit_min_abs_h));
  return std::unique_ptr<MultiAgentWorld>(new MultiAgentWorld(o, num_observed));
}

MultiAgentWorld::MultiAgentWorld(const MultiAgentWorldOptions& options, int num_observed)
    : options_(options),
      num_observed_(num_observed),
      a_max_min_(ResolveAMax(options.a_max_min, options.a_max)),
      a_max_max_(ResolveAMax(options.a_max_max, options.a_max)) {
  const int n = options_.num_agents;
  const auto un = Index(n);
  const auto neighbours = Index(n - 1);
  frame_dim_ = kEgoFeatures + kNeighbourFeatures * num_observed_;
  observation_space_ = Space::Box(Eigen::VectorXd::Zero(observation_dim()),
                                  Eigen::VectorXd::Ones(observation_dim()));
  action_space_ = Space::Box(Eigen::Vector2d::Constant(-options_.a_max),
                             Eigen::Vector2d::Constant(options_.a_max));
  scenario_.agents.resize(un);
  sample_scratch_.agents.resize(un);
  states_.resize(un);
  others_.resize(neighbours);
  // A neighbour's rows: the ego's first (others_ keeps agent order).
  shares_.assign(neighbours, options_.neighbour_responsibility);
  if (!options_.filter_ego && n > 1) shares_[0] = 1.0;
  ego_shares_.assign(neighbours, options_.neighbour_responsibility);
  rows_.reserve(neighbours);
  models_.resize(un);
  applied_.assign(un, Eigen::Vector2d::Zero());
  goal_step_.assign(un, -1);
  trajectories_.resize(un);
  for (auto& trajectory : trajectories_) trajectory.reserve(Index(options_.max_steps + 1));
  h_ego_now_.assign(neighbours, 0.0);
  h_neighbour_now_.assign(neighbours, 0.0);
  // The options were validated by CreateImpl.
  const safety::DecayRateEstimator estimator =
      safety::DecayRateEstimator::Create(options_.alpha_estimator).value();
  alpha_estimators_.assign(neighbours, estimator);
  observed_alpha_.assign(neighbours, 0.0);
  h_previous_.assign(neighbours, 0.0);
  pair_colliding_.assign(un * un, 0);
  nearest_.resize(neighbours);
  diagnostics_.h_ego.assign(neighbours, 0.0);
  diagnostics_.h_neighbour.assign(neighbours, 0.0);
  diagnostics_.ego_condition.assign(neighbours, 0.0);
  diagnostics_.cbf_condition_true.assign(neighbours, 0.0);
  diagnostics_.cbf_condition_approx.assign(neighbours, 0.0);
  diagnostics_.qp_feasible.assign(un, 1);
  frame_ = Eigen::VectorXd::Zero(frame_dim_);
  stack_ = Eigen::VectorXd::Zero(observation_dim());
}

// ---------------------------------------------------------------- scenarios

Scenario MultiAgentWorld::SampleScenario(uint64_t seed) const {
  Scenario scenario;
  SampleScenarioInto(seed, &scenario);
  return scenario;
}

void MultiAgentWorld::SampleScenarioInto(uint64_t seed, Scenario* scenario) const {
  const int n = options_.num_agents;
  const double field = options_.field_size;
  core::RandomStream rng(seed);
  // A separate stream: the a_max range does not shift the other draws.
  core::RandomStream a_max_rng = core::RandomStream::ForStream(seed, kAMaxStream);
  scenario->agents.resize(Index(n));
  for (AgentSpec& spec : scenario->agents) {
    spec.d_s = rng.Uniform(options_.d_s_min, options_.d_s_max);
    spec.alpha = rng.Uniform(options_.alpha_min, options_.alpha_max);
    spec.a_max = a_max_rng.Uniform(a_max_min_, a_max_max_);  // exactly a_max_min_ if equal
    spec.velocity.setZero();
  }
  auto fits = [&](int i) {
    const AgentSpec& a = scenario->agents[Index(i)];
    for (int j = 0; j < i; ++j) {
      const AgentSpec& b = scenario->agents[Index(j)];
      const double d = std::max(a.d_s, b.d_s);
      if ((a.start - b.start).norm() <= d || (a.goal - b.goal).norm() <= d) return false;
      if ((j == 0 || options_.all_pairs_cross) &&
          !SegmentsIntersect(a.start, a.goal, b.start, b.goal)) {
        return false;
      }
    }
    return true;
  };
  for (int attempt = 0; attempt < options_.scenario_attempts; ++attempt) {
    bool placed_all = true;
    for (int i = 0; i < n && placed_all; ++i) {
      bool placed = false;
      for (int k = 0; k < options_.placement_attempts && !placed; ++k) {
        DrawBorderPair(rng, field, &scenario->agents[Index(i)]);
        placed = fits(i);
      }
      placed_all = placed;
    }
    if (placed_all) return;
  }
  // Star fallback: every segment passes through the field centre.
  const double theta0 = rng.Uniform(0.0, 2.0 * std::numbers::pi);
  const Eigen::Vector2d centre = Eigen::Vector2d::Constant(0.5 * field);
  for (int i = 0; i < n; ++i) {
    const double theta = theta0 + 2.0 * std::numbers::pi * i / n;
    const Eigen::Vector2d dir(std::cos(theta), std::sin(theta));
    const double reach = 0.5 * field / std::max(std::abs(dir.x()), std::abs(dir.y()));
    AgentSpec& spec = scenario->agents[Index(i)];
    spec.start = (centre + reach * dir).cwiseMax(0.0).cwiseMin(field);
    spec.goal = (centre - reach * dir).cwiseMax(0.0).cwiseMin(field);
  }
}

absl::Status MultiAgentWorld::ValidateScenario(const Scenario& scenario) const {
  const int n = options_.num_agents;
  if (static_cast<int>(scenario.agents.size()) != n) {
    return absl::InvalidArgumentError(absl::StrCat("scenario.agents has ", scenario.agents.size(),
                                                   " entries, num_agents is ", n));
  }
  const double field = options_.field_size;
  auto in_field = [field](double x) { return x >= 0.0 && x <= field; };  // false for NaN
  for (int i = 0; i < n; ++i) {
    const AgentSpec& spec = scenario.agents[Index(i)];
    const bool ok = in_field(spec.start.x()) && in_field(spec.start.y()) &&
                    in_field(spec.goal.x()) && in_field(spec.goal.y()) &&
                    std::isfinite(spec.velocity.x()) && std::isfinite(spec.velocity.y()) &&
                    std::isfinite(spec.d_s) && spec.d_s > 0.0 && spec.alpha >= 0.0 &&
                    spec.alpha <= 1.0 && spec.a_max > 0.0 && spec.a_max <= options_.a_max;
    if (ok) continue;  // the common case builds no message (Reset allocates nothing)
    const std::string prefix = absl::StrCat("scenario.agents[", i, "].");
    for (int k = 0; k < 2; ++k) {
      COSAFE_RETURN_IF_ERROR(core::RequireInRange(absl::StrCat(prefix, "start[", k, "]"),
                                                  spec.start[k], 0.0, field));
      COSAFE_RETURN_IF_ERROR(core::RequireInRange(absl::StrCat(prefix, "goal[", k, "]"),
                                                  spec.goal[k], 0.0, field));
      COSAFE_RETURN_IF_ERROR(
          core::RequireFinite(absl::StrCat(prefix, "velocity[", k, "]"), spec.velocity[k]));
    }
    COSAFE_RETURN_IF_ERROR(core::RequirePositive(absl::StrCat(prefix, "d_s"), spec.d_s));
    COSAFE_RETURN_IF_ERROR(
        core::RequireInRange(absl::StrCat(prefix, "alpha"), spec.alpha, 0.0, 1.0));
    COSAFE_RETURN_IF_ERROR(core::RequirePositive(absl::StrCat(prefix, "a_max"), spec.a_max));
    if (spec.a_max > options_.a_max) {
      return absl::InvalidArgumentError(absl::StrCat(prefix, "a_max (", spec.a_max,
                                                     ") must be <= the options' a_max (",
                                                     options_.a_max, ")"));
    }
  }
  return absl::OkStatus();
}

// ---------------------------------------------------------------- episodes

absl::Status MultiAgentWorld::Reset(uint64_t seed, Eigen::VectorXd* observation) {
  SampleScenarioInto(seed, &sample_scratch_);
  return ResetToScenario(sample_scratch_, observation);
}

absl::Status MultiAgentWorld::ResetToScenario(const Scenario& scenario,
                                              Eigen::VectorXd* observation) {
  COSAFE_RETURN_IF_ERROR(ValidateScenario(scenario));
  if (&scenario != &scenario_) scenario_.agents = scenario.agents;
  for (size_t i = 0; i < states_.size(); ++i) {
    const AgentSpec& spec = scenario_.agents[i];
    states_[i].p = spec.start;
    states_[i].v = spec.velocity;
    models_[i] = safety::SafetyModel{spec.d_s, spec.a_max};
  }
  has_scenario_ = true;
  BeginEpisode(observation);
  return absl::OkStatus();
}

Eigen::VectorXd MultiAgentWorld::State() const {
  Eigen::VectorXd state(4 * options_.num_agents);
  for (size_t i = 0; i < states_.size(); ++i) {
    state.segment<2>(static_cast<Eigen::Index>(4 * i)) = states_[i].p;
    state.segment<2>(static_cast<Eigen::Index>(4 * i + 2)) = states_[i].v;
  }
  return state;
}

absl::Status MultiAgentWorld::SetState(const Eigen::VectorXd& state,
                                       Eigen::VectorXd* observation) {
  if (state.size() != 4 * options_.num_agents) {
    return absl::InvalidArgumentError(absl::StrCat("state has ", state.size(),
                                                   " elements, needs 4 * num_agents = ",
                                                   4 * options_.num_agents));
  }
  COSAFE_RETURN_IF_ERROR(
      core::RequireAllFinite("state", std::span<const double>(state.data(), Index(state.size()))));
  if (!has_scenario_) {
    return absl::FailedPreconditionError("SetState needs a scenario: call Reset first");
  }
  for (size_t i = 0; i < states_.size(); ++i) {
    states_[i].p = state.segment<2>(static_cast<Eigen::Index>(4 * i));
    states_[i].v = state.segment<2>(static_cast<Eigen::Index>(4 * i + 2));
  }
  BeginEpisode(observation);
  return absl::OkStatus();
}

void MultiAgentWorld::BeginEpisode(Eigen::VectorXd* observation) {
  step_ = 0;
  done_ = false;
  goals_reached_ = 0;
  std::fill(goal_step_.begin(), goal_step_.end(), -1);
  for (size_t i = 0; i < states_.size(); ++i) {
    applied_[i].setZero();
    trajectories_[i].clear();
    trajectories_[i].push_back(states_[i].p);
  }
  UpdateGoals();
  stats_ = MultiAgentSafetyStats{};
  std::fill(pair_colliding_.begin(), pair_colliding_.end(), 0);
  UpdateSafetyStats();
  ComputeEgoCbfs();
  diagnostics_.r_prog = diagnostics_.r_safe = diagnostics_.r_co_safe = 0.0;
  std::copy(h_ego_now_.begin(), h_ego_now_.end(), diagnostics_.h_ego.begin());
  std::copy(h_neighbour_now_.begin(), h_neighbour_now_.end(), diagnostics_.h_neighbour.begin());
  std::fill(diagnostics_.ego_condition.begin(), diagnostics_.ego_condition.end(), 0.0);
  std::fill(diagnostics_.cbf_condition_true.begin(), diagnostics_.cbf_condition_true.end(), 0.0);
  std::fill(diagnostics_.cbf_condition_approx.begin(), diagnostics_.cbf_condition_approx.end(),
            0.0);
  std::fill(diagnostics_.qp_feasible.begin(), diagnostics_.qp_feasible.end(), 1);
  goal_distance_ = (states_[0].p - scenario_.agents[0].goal).norm();
  UpdateObservedAlpha(/*first=*/true);
  BuildFrame();
  for (int f = 0; f < options_.frame_stack; ++f) {
    stack_.segment(f * frame_dim_, frame_dim_) = frame_;
  }
  *observation = stack_;
}

// ---------------------------------------------------------------- dynamics

Eigen::Vector2d MultiAgentWorld::PdNominal(int agent) const {
  const safety::AgentState2D& s = states_[Index(agent)];
  const Eigen::Vector2d& goal = scenario_.agents[Index(agent)].goal;
  Eigen::Vector2d a = options_.k_p * (goal - s.p) - options_.k_d * s.v;
  const double a_max = models_[Index(agent)].a_max;
  const double largest = a.cwiseAbs().maxCoeff();
  if (largest > a_max) a *= a_max / largest;
  return a;
}

void MultiAgentWorld::ComputeEgoCbfs() {
  const safety::AgentState2D& ego = states_[0];
  for (size_t j = 1; j < states_.size(); ++j) {
    h_ego_now_[j - 1] = safety::PairwiseCbf(ego, states_[j], models_[0]);
    h_neighbour_now_[j - 1] = safety::PairwiseCbf(states_[j], ego, models_[j]);
  }
}

absl::Status MultiAgentWorld::Step(const Eigen::VectorXd& action, StepResult* result) {
  if (!has_scenario_) return absl::FailedPreconditionError("Step before Reset");
  if (done_) return absl::FailedPreconditionError("Step after the episode ended: call Reset");
  COSAFE_RETURN_IF_ERROR(ValidateAction(action_space_, action));

  const size_t n = states_.size();
  const double a_max = models_[0].a_max;  // the ego's own bound, <= the action space's
  const double dt = options_.dt;
  double clip = 0.0;
  for (int k = 0; k < 2; ++k) {
    const double c = std::clamp(action[k], -a_max, a_max);
    clip = std::max(clip, std::abs(c - action[k]));
    ego_action_scratch_[k] = c;
  }

  // Every agent decides on the states at step k.
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector2d a_nom = i == 0 ? ego_action_scratch_ : PdNominal(static_cast<int>(i));
    if (i == 0 && !options_.filter_ego) {
      applied_[0] = a_nom;
      diagnostics_.qp_feasible[0] = 1;
      continue;
    }
    size_t k = 0;
    for (size_t j = 0; j < n; ++j) {
      if (j != i) others_[k++] = states_[j];
    }
    // Agent i >= 1 sees the ego in row 0; without filter_ego that row keeps
    // share 1 (shares_). The ego (filtered) shares every row.
    const safety::Qp2Solution solution =
        FilterAgent(i, a_nom, i == 0 || options_.filter_ego ? ego_shares_ : shares_);
    applied_[i] = solution.a;
    diagnostics_.qp_feasible[i] = solution.feasible ? 1 : 0;
  }
  // Ground truth of each neighbour's condition w.r.t. the ego at x_k.
  for (size_t j = 1; j < n; ++j) {
    diagnostics_.cbf_condition_true[j - 1] =
        safety::DiscreteCbfCondition(states_[j], states_[0], models_[j],
                                     scenario_.agents[j].alpha, dt, applied_[j]);
  }
  for (size_t i = 0; i < n; ++i) {
    states_[i] = safety::StepDoubleIntegrator(states_[i], applied_[i], dt);
    trajectories_[i].push_back(states_[i].p);
  }
  ++step_;

  // Rewards (§2.4.3).
  const safety::AgentState2D& ego = states_[0];
  const double alpha_e = scenario_.agents[0].alpha;
  double r_safe = 0.0;
  double r_co_safe = 0.0;
  for (size_t j = 1; j < n; ++j) {
    const double h_e = safety::PairwiseCbf(ego, states_[j], models_[0]);
    const double h_j = safety::PairwiseCbf(states_[j], ego, models_[j]);
    const double ego_condition = h_e - (1.0 - alpha_e) * h_ego_now_[j - 1];
    const double approx =
        safety::ApproximateCbfCondition(h_j, h_neighbour_now_[j - 1], scenario_.agents[j].alpha);
    r_safe += std::min(0.0, ego_condition);
    if (approx < options_.co_safe_epsilon) r_co_safe -= 1.0;
    h_ego_now_[j - 1] = h_e;
    h_neighbour_now_[j - 1] = h_j;
    diagnostics_.h_ego[j - 1] = h_e;
    diagnostics_.h_neighbour[j - 1] = h_j;
    diagnostics_.ego_condition[j - 1] = ego_condition;
    diagnostics_.cbf_condition_approx[j - 1] = approx;
  }
  const double distance = (ego.p - scenario_.agents[0].goal).norm();
  diagnostics_.r_prog = options_.lambda_progress * (goal_distance_ - distance);
  diagnostics_.r_safe = r_safe;
  diagnostics_.r_co_safe = r_co_safe;
  goal_distance_ = distance;

  UpdateGoals();
  UpdateSafetyStats();

  StepInfo& info = result->info;
  info.signed_distance = SignedDistance();
  info.unsafe = info.signed_distance <= 0.0;
  info.cost = info.unsafe ? 1.0 : 0.0;
  info.goal_reached = distance < options_.goal_radius;
  info.action_clipped = clip > 0.0;
  info.action_clip_amount = clip;
  if (info.unsafe) ++stats_.ego_unsafe_steps;

  result->reward = diagnostics_.r_prog;
  if (options_.use_safety_rewards) result->reward += r_safe + r_co_safe;
  result->terminated = options_.episode_end == EpisodeEnd::kAllAgentsReached
                           ? goals_reached_ == options_.num_agents
                           : goal_step_[0] >= 0;
  result->truncated = !result->terminated && step_ >= options_.max_steps;
  done_ = result->terminated || result->truncated;

  UpdateObservedAlpha(/*first=*/false);
  BuildFrame();
  const int stacked = options_.frame_stack;
  std::copy(stack_.data() + frame_dim_, stack_.data() + stacked * frame_dim_, stack_.data());
  stack_.tail(frame_dim_) = frame_;
  result->observation = stack_;
  return absl::OkStatus();
}

safety::Qp2Solution MultiAgentWorld::FilterAgent(size_t i, const Eigen::Vector2d& a_nom,
                                                 std::span<const double> shares) {
  // CbfQpFilter::Filter with a_box = a_max_i (rows linearised about a_nom).
  rows_.clear();
  for (size_t k = 0; k < others_.size(); ++k) {
    safety::HalfPlane row = safety::LinearisedCbfConstraint(
        states_[i], others_[k], models_[i], scenario_.agents[i].alpha, options_.dt, a_nom);
    row.b *= shares[k];
    rows_.push_back(row);
  }
  const double box = models_[i].a_max;
  safety::Qp2Problem problem;
  problem.a_nom = a_nom;
  problem.constraints = rows_;
  problem.lo = Eigen::Vector2d::Constant(-box);
  problem.hi = Eigen::Vector2d::Constant(box);
  problem.slack_weight = options_.slack_weight;
  return safety::SolveQp2(problem);
}

// ---------------------------------------------------------------- bookkeeping

void MultiAgentWorld::UpdateGoals() {
  const double r2 = options_.goal_radius * options_.goal_radius;
  for (size_t i = 0; i < states_.size(); ++i) {
    if (goal_step_[i] >= 0) continue;
    if ((states_[i].p - scenario_.agents[i].goal).squaredNorm() < r2) {
      goal_step_[i] = step_;
      ++goals_reached_;
    }
  }
}

void MultiAgentWorld::UpdateSafetyStats() {
  const size_t n = states_.size();
  for (size_t i = 0; i < n; ++i) {
    for (size_t j = i + 1; j < n; ++j) {
      const double separation = (states_[i].p - states_[j].p).norm();
      const double d = std::max(models_[i].d_s, models_[j].d_s);
      const double margin = separation - d;
      stats_.min_separation = std::min(stats_.min_separation, separation);
      stats_.min_margin = std::min(stats_.min_margin, margin);
      stats_.min_relative_margin = std::min(stats_.min_relative_margin, margin / d);
      const double d_both = std::min(models_[i].d_s, models_[j].d_s);
      stats_.min_margin_both = std::min(stats_.min_margin_both, separation - d_both);
      stats_.min_relative_margin_both =
          std::min(stats_.min_relative_margin_both, (separation - d_both) / d_both);
      uint8_t& colliding = pair_colliding_[i * n + j];
      if (separation < d) {
        ++stats_.collision_pair_steps;
        if (!colliding) ++stats_.collision_events;
        colliding = 1;
      } else {
        colliding = 0;
      }
    }
  }
}

double MultiAgentWorld::SignedDistance() const {
  if (states_.size() == 1) return options_.field_size * std::numbers::sqrt2;
  double signed_distance = std::numeric_limits<double>::infinity();
  for (size_t j = 1; j < states_.size(); ++j) {
    const double d = std::min(models_[0].d_s, models_[j].d_s);
    signed_distance = std::min(signed_distance, (states_[0].p - states_[j].p).norm() - d);
  }
  return signed_distance;
}

// ---------------------------------------------------------------- observation

void MultiAgentWorld::UpdateObservedAlpha(bool first) {
  for (size_t j = 0; j < observed_alpha_.size(); ++j) {
    if (options_.alpha_source != AlphaSource::kEstimated) {
      observed_alpha_[j] = scenario_.agents[j + 1].alpha;
      continue;
    }
    safety::DecayRateEstimator& estimator = alpha_estimators_[j];
    const double h = h_neighbour_now_[j];
    if (first) {
      estimator.Reset();
    } else if (options_.alpha_fit == AlphaFit::kAbsolute) {
      estimator.AddPair(h_previous_[j], h);
    } else if (std::abs(h_previous_[j]) >= options_.alpha_fit_min_abs_h) {
      estimator.AddPair(1.0, h / h_previous_[j]);
    }
    h_previous_[j] = h;
    observed_alpha_[j] = estimator.Estimate();
  }
}

void MultiAgentWorld::BuildFrame() {
  const double inv_field = 1.0 / options_.field_size;
  const double v_max = options_.obs_v_max;
  const double inv_v = 0.5 / v_max;
  const double h_lo = options_.obs_h_min;
  const double inv_h = 1.0 / (options_.obs_h_max - h_lo);
  auto put_agent = [&](int offset, size_t agent, double h, double alpha) {
    const safety::AgentState2D& s = states_[agent];
    const Eigen::Vector2d& g = scenario_.agents[agent].goal;
    double* out = frame_.data() + offset;
    out[0] = Clip01(s.p.x() * inv_field);
    out[1] = Clip01(s.p.y() * inv_field);
    out[2] = Clip01((s.v.x() + v_max) * inv_v);
    out[3] = Clip01((s.v.y() + v_max) * inv_v);
    out[4] = Clip01(g.x() * inv_field);
    out[5] = Clip01(g.y() * inv_field);
    out[6] = Clip01((h - h_lo) * inv_h);
    out[7] = Clip01(alpha);
  };

  const size_t neighbours = states_.size() - 1;
  double h_e = options_.obs_h_max;
  for (size_t j = 0; j < neighbours; ++j) h_e = std::min(h_e, h_ego_now_[j]);
  put_agent(0, 0, h_e, scenario_.agents[0].alpha);

  // Nearest neighbours: insertion sort on (squared distance, index).
  const Eigen::Vector2d& p_e = states_[0].p;
  for (size_t j = 0; j < neighbours; ++j) {
    std::pair<double, int> entry{(states_[j + 1].p - p_e).squaredNorm(), static_cast<int>(j + 1)};
    size_t k = j;
    while (k > 0 && entry < nearest_[k - 1]) {
      nearest_[k] = nearest_[k - 1];
      --k;
    }
    nearest_[k] = entry;
  }
  const int filled = std::min(num_observed_, static_cast<int>(neighbours));
  for (int s = 0; s < num_observed_; ++s) {
    const int offset = kEgoFeatures + s * kNeighbourFeatures;
    if (s < filled) {
      const size_t j = Index(nearest_[Index(s)].second);
      put_agent(offset, j, h_neighbour_now_[j - 1], observed_alpha_[j - 1]);
      frame_[offset + kNeighbourFeatures - 1] = 1.0;
    } else {
      frame_.segment(offset, kNeighbourFeatures).setZero();
    }
  }
}

// ---------------------------------------------------------------- solo runs

absl::StatusOr<SoloTrajectory> MultiAgentWorld::SimulateSolo(const MultiAgentWorldOptions& options,
                                                             const Scenario& scenario, int agent,
                                                             const EgoPolicy& ego_policy) {
  if (static_cast<int>(scenario.agents.size()) != options.num_agents) {
    return absl::InvalidArgumentError(absl::StrCat("scenario.agents has ", scenario.agents.size(),
                                                   " entries, num_agents is ",
                                                   options.num_agents));
  }
  if (agent < 0 || agent >= options.num_agents) {
    return absl::InvalidArgumentError(
        absl::StrCat("agent must be in [0, ", options.num_agents, "), got ", agent));
  }
  // Validate the full options first so errors name the caller's fields.
  COSAFE_RETURN_IF_ERROR(CreateImpl(options, /*allow_padded_slots=*/false).status());
  MultiAgentWorldOptions solo = options;
  solo.num_agents = 1;
  solo.num_observed =
      options.num_observed == -1 ? DefaultNumObserved(options.num_agents) : options.num_observed;
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<MultiAgentWorld> world,
                          CreateImpl(solo, /*allow_padded_slots=*/true));
  Scenario one;
  one.agents.push_back(scenario.agents[Index(agent)]);
  Eigen::VectorXd observation;
  COSAFE_RETURN_IF_ERROR(world->ResetToScenario(one, &observation));
  StepResult step;
  Eigen::VectorXd action(2);
  while (!world->episode_over()) {
    if (agent == 0 && ego_policy) {
      action = ego_policy(observation);
    } else {
      const Eigen::Vector2d pd = world->PdNominal(0);
      action[0] = pd[0];  // element-wise: GCC 12 warns on a fixed-to-dynamic packet copy
      action[1] = pd[1];
    }
    COSAFE_RETURN_IF_ERROR(core::Annotate(world->Step(action, &step),
                                          absl::StrCat("solo step ", world->step_count())));
    observation = step.observation;
  }
  SoloTrajectory trajectory;
  trajectory.positions.assign(world->trajectory(0).begin(), world->trajectory(0).end());
  trajectory.goal_step = world->goal_step(0);
  return trajectory;
}

}  // namespace cosafe::sim
