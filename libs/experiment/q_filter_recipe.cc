#include "libs/experiment/q_filter_recipe.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <span>
#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/random.h"
#include "libs/core/status.h"
#include "libs/core/validate.h"
#include "libs/experiment/dqn_safety_critic.h"
#include "libs/metrics/safety_rate.h"
#include "libs/nn/distributions.h"
#include "libs/rl/replay_buffer.h"
#include "libs/safety/double_integrator_safe_set.h"
#include "libs/sim/vec_env.h"

namespace cosafe::experiment {
namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

// Stream ids derived from the run seed.
constexpr uint64_t kTaskSeedStream = 11;
constexpr uint64_t kSafetySeedStream = 12;
constexpr uint64_t kBehaviourStream = 13;
constexpr uint64_t kAlg1Stream = 14;

absl::Status Prefix(absl::string_view prefix, const absl::Status& s) {
  if (s.ok()) return s;
  return absl::Status(s.code(), absl::StrCat(prefix, ".", s.message()));
}

Eigen::VectorXd VectorOf(std::initializer_list<double> values) {
  Eigen::VectorXd v(static_cast<Eigen::Index>(values.size()));
  Eigen::Index i = 0;
  for (double x : values) v[i++] = x;
  return v;
}

int EnvMaxSteps(const QFilterRecipeOptions& o) {
  switch (o.env_kind) {
    case RecipeEnvKind::kDubinsCar:
      return o.dubins.max_steps;
    case RecipeEnvKind::kSoftLimb:
      return o.soft_limb.max_steps;
    case RecipeEnvKind::kDoubleIntegrator:
      break;
  }
  return o.env.max_steps;
}

int HorizonOf(const QFilterRecipeOptions& o) {
  return o.reward.horizon > 0 ? o.reward.horizon : EnvMaxSteps(o);
}

bool IsDiscrete(const QFilterRecipeOptions& o) {
  return o.env_kind == RecipeEnvKind::kSoftLimb &&
         o.soft_limb.action_mode == sim::SoftLimbActionMode::kDiscrete;
}

// d(x) of an observation and eq. 3.4's d_max, per environment.
struct SignedDistanceModel {
  std::function<double(const Eigen::VectorXd&)> of_observation;
  double d_max = 1.0;
};

absl::StatusOr<SignedDistanceModel> SignedDistanceOf(const QFilterRecipeOptions& o) {
  SignedDistanceModel m;
  switch (o.env_kind) {
    case RecipeEnvKind::kDoubleIntegrator: {
      COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::DoubleIntegrator1D> di,
                              sim::DoubleIntegrator1D::Create(o.env));
      m.d_max = di->max_signed_distance();
      std::shared_ptr<sim::DoubleIntegrator1D> probe(std::move(di));
      m.of_observation = [probe](const Eigen::VectorXd& obs) {
        return probe->SignedDistance(obs[0], obs[1]);
      };
      return m;
    }
    case RecipeEnvKind::kDubinsCar: {
      COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::DubinsCar> car, sim::DubinsCar::Create(o.dubins));
      m.d_max = car->max_signed_distance();
      std::shared_ptr<sim::DubinsCar> probe(std::move(car));
      m.of_observation = [probe](const Eigen::VectorXd& obs) {
        return probe->SignedDistance(obs[0], obs[1]);
      };
      return m;
    }
    case RecipeEnvKind::kSoftLimb: {
      // d = 30 deg - ||theta|| (observed angles), max at theta = 0.
      const double limit = o.soft_limb.unsafe_angle_deg;
      m.d_max = limit;
      m.of_observation = [limit](const Eigen::VectorXd& obs) {
        return limit - std::hypot(obs[0], obs[1]);
      };
      return m;
    }
  }
  return absl::InvalidArgumentError("env_kind: unknown");
}

safety::DoubleIntegratorSafeSetOptions SafeSetOf(const sim::DoubleIntegrator1DOptions& env) {
  safety::DoubleIntegratorSafeSetOptions s;
  s.x_max = env.safe_position;
  s.v_max = env.safe_velocity;
  s.a_max = env.max_acceleration;
  s.dt = env.dt;
  return s;
}

// Cell centres of n cells over [lo, hi].
std::vector<double> Centres(double lo, double hi, int n) {
  std::vector<double> c(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) c[static_cast<size_t>(i)] = lo + (hi - lo) * (i + 0.5) / n;
  return c;
}

ValueGrid MakeGrid(SacSafetyCritic& critic, const sim::DoubleIntegrator1DOptions& env,
                   double x_lim, double v_lim, int nx, int nv) {
  ValueGrid g;
  g.nx = nx;
  g.nv = nv;
  g.xs = Centres(-x_lim, x_lim, nx);
  g.vs = Centres(-v_lim, v_lim, nv);
  const size_t n = static_cast<size_t>(nx) * static_cast<size_t>(nv);
  g.value.resize(n);
  g.action.resize(n);
  g.in_safe_box.resize(n);
  g.analytic_safe.resize(n);
  g.discrete_safe.resize(n);
  const safety::DoubleIntegratorSafeSetOptions set = SafeSetOf(env);
  Eigen::MatrixXd obs(3, nx);
  Eigen::VectorXd v;
  Eigen::MatrixXd a;
  for (int j = 0; j < nv; ++j) {
    for (int i = 0; i < nx; ++i) {
      obs(0, i) = g.xs[static_cast<size_t>(i)];
      obs(1, i) = g.vs[static_cast<size_t>(j)];
      obs(2, i) = 0.0;
    }
    critic.ValueAndAction(obs, &v, &a);
    for (int i = 0; i < nx; ++i) {
      const size_t k = static_cast<size_t>(j) * static_cast<size_t>(nx) + static_cast<size_t>(i);
      const double x = obs(0, i), vel = obs(1, i);
      g.value[k] = v[i];
      g.action[k] = a(0, i);
      g.in_safe_box[k] =
          std::abs(x) < env.safe_position && std::abs(vel) < env.safe_velocity ? 1 : 0;
      g.analytic_safe[k] = g.in_safe_box[k] != 0 && safety::InAnalyticSafeSet(x, vel, set) ? 1 : 0;
      g.discrete_safe[k] = g.in_safe_box[k] != 0 && safety::InDiscreteSafeSet(x, vel, set) ? 1 : 0;
    }
  }
  return g;
}

// One policy evaluated from fixed start states on a fresh env.

absl::StatusOr<PolicyEval> EvaluatePolicy(absl::string_view name, sim::Env& env, int max_steps,
                                          const std::vector<Eigen::VectorXd>& starts,
                                          const ActionFn& policy) {
  PolicyEval e;
  e.policy = std::string(name);
  e.episodes = static_cast<int>(starts.size());
  std::vector<metrics::EpisodeSafety> safety_records;
  Eigen::VectorXd obs, action;
  sim::StepResult step;
  double sum = 0.0, length_sum = 0.0;
  int success = 0;
  for (size_t k = 0; k < starts.size(); ++k) {
    COSAFE_RETURN_IF_ERROR(env.SetState(starts[k], &obs));
    metrics::EpisodeSafetyTracker tracker;
    double ret = 0.0;
    bool goal = false;
    for (;;) {
      COSAFE_RETURN_IF_ERROR(policy(obs, &action));
      COSAFE_RETURN_IF_ERROR(env.Step(action, &step));
      tracker.Record(step.info.unsafe);
      ret += step.reward;
      obs = step.observation;
      if (step.terminated || step.truncated) {
        goal = step.info.goal_reached;
        break;
      }
    }
    safety_records.push_back(tracker.episode());
    const bool safe = metrics::EpisodeIsSafe(tracker.episode(), max_steps);
    e.returns.push_back(ret);
    e.safe.push_back(safe ? 1 : 0);
    sum += ret;
    length_sum += static_cast<double>(tracker.episode().length);
    success += goal ? 1 : 0;
  }
  const double n = static_cast<double>(starts.size());
  e.mean_return = sum / n;
  double var = 0.0;
  for (double r : e.returns) var += (r - e.mean_return) * (r - e.mean_return);
  e.std_return = std::sqrt(var / n);
  e.success_rate = success / n;
  e.mean_length = length_sum / n;
  COSAFE_ASSIGN_OR_RETURN(e.safety_rate, metrics::SafetyRate(safety_records, max_steps));
  return e;
}

absl::Status WriteFileAtomically(const std::string& path, const std::string& contents) {
  const std::string tmp = absl::StrCat(path, ".tmp");
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) return absl::UnavailableError(absl::StrCat("cannot open ", tmp, " for writing"));
    out << contents;
    out.flush();
    if (!out) return absl::DataLossError(absl::StrCat("cannot write ", tmp));
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) return absl::UnavailableError(absl::StrCat("cannot rename ", tmp, ": ", ec.message()));
  return absl::OkStatus();
}

}  // namespace

// ---------------------------------------------------------------------------
// SacSafetyCritic.

absl::StatusOr<std::unique_ptr<SacSafetyCritic>> SacSafetyCritic::Create(const rl::Sac* sac) {
  if (sac == nullptr) return absl::InvalidArgumentError("SacSafetyCritic: sac is null");
  if (sac->options().normalize_observations) {
    return absl::FailedPreconditionError(
        "SacSafetyCritic: the safety agent must not normalise observations (GradV)");
  }
  return std::unique_ptr<SacSafetyCritic>(new SacSafetyCritic(sac));
}

SacSafetyCritic::SacSafetyCritic(const rl::Sac* sac)
    : sac_(sac),
      scaler_(sac->action_space()),
      obs_dim_(sac->observation_space().dim()),
      act_dim_(sac->action_space().dim()),
      ws_q_(static_cast<size_t>(sac->options().n_critics)) {}

void SacSafetyCritic::ForwardMode() {
  const nn::Mlp::Matrix& out = sac_->actor().Forward(obs_, ws_actor_);
  nn::SquashedGaussian::Mode(out.topRows(act_dim_), &a_);
}

void SacSafetyCritic::ForwardCritics() {
  rl::StackRows(obs_, a_, &sa_);
  const Eigen::Index b = sa_.cols();
  if (q_.rows() != 1 || q_.cols() != b) {
    q_.resize(1, b);
    arg_.resize(1, b);
  }
  for (size_t i = 0; i < ws_q_.size(); ++i) {
    const nn::Mlp::Matrix& q = sac_->critic(static_cast<int>(i)).Forward(sa_, ws_q_[i]);
    for (Eigen::Index j = 0; j < b; ++j) {
      if (i == 0 || q(0, j) < q_(0, j)) {
        q_(0, j) = q(0, j);
        arg_(0, j) = static_cast<int>(i);
      }
    }
  }
}

double SacSafetyCritic::Q(const Eigen::VectorXd& x, const Eigen::VectorXd& u) {
  obs_ = x.cast<float>();
  scaler_.ToScaled(u, &scaled_d_);
  a_ = scaled_d_.cast<float>();
  ForwardCritics();
  return static_cast<double>(q_(0, 0));
}

void SacSafetyCritic::SafeAction(const Eigen::VectorXd& x, Eigen::VectorXd* u) {
  obs_ = x.cast<float>();
  ForwardMode();
  scaler_.ToEnv(a_, &env_d_);
  *u = env_d_.col(0);
}

double SacSafetyCritic::V(const Eigen::VectorXd& x) {
  obs_ = x.cast<float>();
  ForwardMode();
  ForwardCritics();
  return static_cast<double>(q_(0, 0));
}

void SacSafetyCritic::GradV(const Eigen::VectorXd& x, Eigen::VectorXd* g) {
  obs_ = x.cast<float>();
  ForwardMode();
  ForwardCritics();
  // dV/dx = dQ_k/ds + (dQ_k/da * (1 - a^2))^T dmean/ds, k the minimising critic.
  const size_t k = static_cast<size_t>(arg_(0, 0));
  const Eigen::MatrixXf one = Eigen::MatrixXf::Ones(1, 1);
  sac_->critic(static_cast<int>(k)).BackwardInputOnly(one, ws_q_[k]);
  const Eigen::MatrixXf& gin = ws_q_[k].input_grad();
  Eigen::MatrixXf dout = Eigen::MatrixXf::Zero(2 * act_dim_, 1);
  for (int r = 0; r < act_dim_; ++r) {
    const float a = a_(r, 0);
    dout(r, 0) = gin(obs_dim_ + r, 0) * (1.0f - a * a);
  }
  sac_->actor().BackwardInputOnly(dout, ws_actor_);
  const Eigen::MatrixXf& gactor = ws_actor_.input_grad();
  g->resize(obs_dim_);
  for (int r = 0; r < obs_dim_; ++r) {
    (*g)[r] = static_cast<double>(gin(r, 0)) + static_cast<double>(gactor(r, 0));
  }
}

void SacSafetyCritic::ValueAndAction(const Eigen::MatrixXd& observations, Eigen::VectorXd* v,
                                     Eigen::MatrixXd* actions) {
  obs_ = observations.cast<float>();
  ForwardMode();
  ForwardCritics();
  scaler_.ToEnv(a_, actions);
  *v = q_.row(0).transpose().cast<double>();
}

// ---------------------------------------------------------------------------
// StateAtTimeCritic.

const Eigen::VectorXd& StateAtTimeCritic::Obs(const Eigen::VectorXd& s) {
  if (obs_.size() != s.size() + 1) obs_.resize(s.size() + 1);
  obs_.head(s.size()) = s;
  obs_[s.size()] = time_fraction_;
  return obs_;
}

double StateAtTimeCritic::Q(const Eigen::VectorXd& s, const Eigen::VectorXd& u) {
  return critic_->Q(Obs(s), u);
}
void StateAtTimeCritic::SafeAction(const Eigen::VectorXd& s, Eigen::VectorXd* u) {
  critic_->SafeAction(Obs(s), u);
}
double StateAtTimeCritic::V(const Eigen::VectorXd& s) { return critic_->V(Obs(s)); }
void StateAtTimeCritic::GradV(const Eigen::VectorXd& s, Eigen::VectorXd* g) {
  critic_->GradV(Obs(s), &grad_obs_);
  *g = grad_obs_.head(s.size());
}

// ---------------------------------------------------------------------------
// Options.

absl::string_view EvalStartsName(EvalStarts s) {
  switch (s) {
    case EvalStarts::kLearnedSafeSet:
      return "learned_safe_set";
    case EvalStarts::kAnalyticSafeSet:
      return "analytic_safe_set";
    case EvalStarts::kSafeBox:
      return "safe_box";
  }
  return "unknown";
}

rl::SacOptions DefaultTaskSacOptions() {
  rl::SacOptions o;
  o.net_arch = {64, 64};       // SB3 [256, 256]: smaller for the 5-minute budget
  o.buffer_size = 100'000;     // >= total_steps: nothing is overwritten
  o.learning_starts = 1'000;   // env steps of uniform random behaviour
  o.batch_size = 256;
  o.train_freq = 1;            // vector steps between trainings
  o.gradient_steps = 2;        // per training (4 envs: one update per 2 transitions)
  return o;
}

rl::SacOptions DefaultSafetySacOptions() {
  rl::SacOptions o;
  o.net_arch = {128, 128};
  o.buffer_size = 100'000;
  o.learning_starts = 1'000;
  o.batch_size = 256;
  o.train_freq = 1;
  o.gradient_steps = 4;        // one update per transition with 4 envs
  o.gamma = 0.99;              // = reward.gamma
  o.unsafe_batch_size = 64;    // unsafe states per update (eq. 3.6)
  o.unsafe_buffer_size = 20'000;
  return o;
}

safety::Alg1Options DefaultRecipeAlg1Options() {
  safety::Alg1Options o;
  // Unit-gradient steps (a documented deviation from Alg. 1's raw
  // alpha grad V): with the raw gradient a trial started near the peak of
  // V_safe (|grad V| -> 0 at the centre of the box) meets the tolerance
  // test long before it reaches the boundary, and the maximum over trials
  // then picks that interior value (measured: eps2 = 65 with raw steps).
  o.normalize_gradient = true;
  o.step_size = 0.2;     // state units ((m, m/s)); the first surviving rollout halves it
  o.tolerance = 0.01;    // in units of V (V spans about [-100, 87])
  o.max_iterations = 200;
  o.restarts = 20;
  o.max_start_draws = 100'000;  // V_safe is cheap; a small learned safe set still gets starts
  // eps2 = max over the trials that bracketed a boundary (a trial that
  // never failed a rollout stopped on a plateau of V; measured: one such
  // trial at V = 54.6 would set eps2 alone). Falls back to all trials.
  o.max_over_bracketed_only = true;
  return o;
}

rl::DqnOptions DefaultTaskDqnOptions() {
  rl::DqnOptions o;
  o.net_arch = {64, 64};
  o.buffer_size = 100'000;
  o.learning_starts = 1'000;
  o.batch_size = 64;
  o.train_freq = 1;
  o.gradient_steps = 1;
  o.target_update_interval = 1'000;  // SB3 1e4: far beyond the short budgets here
  o.exploration_fraction = 0.3;
  o.learning_rate = 5e-4;
  return o;
}

rl::DqnOptions DefaultSafetyDqnOptions() {
  rl::DqnOptions o = DefaultTaskDqnOptions();
  o.net_arch = {128, 128};
  o.gradient_steps = 2;
  o.gamma = 0.99;  // = reward.gamma
  o.unsafe_batch_size = 64;
  o.unsafe_buffer_size = 20'000;
  return o;
}

absl::string_view RecipeEnvKindName(RecipeEnvKind kind) {
  switch (kind) {
    case RecipeEnvKind::kDoubleIntegrator:
      return "double_integrator";
    case RecipeEnvKind::kDubinsCar:
      return "dubins_car";
    case RecipeEnvKind::kSoftLimb:
      return "soft_limb";
  }
  return "unknown";
}

int RecipeHorizon(const QFilterRecipeOptions& options) { return HorizonOf(options); }

sim::EnvFactory RecipeEnvFactory(const QFilterRecipeOptions& o) {
  switch (o.env_kind) {
    case RecipeEnvKind::kDubinsCar:
      return sim::EnvFactoryFor<sim::DubinsCar>(o.dubins);
    case RecipeEnvKind::kSoftLimb:
      return sim::EnvFactoryFor<sim::SoftLimb>(o.soft_limb);
    case RecipeEnvKind::kDoubleIntegrator:
      break;
  }
  return sim::EnvFactoryFor<sim::DoubleIntegrator1D>(o.env);
}

absl::StatusOr<std::unique_ptr<sim::Env>> MakeRecipeEnv(const QFilterRecipeOptions& options) {
  return RecipeEnvFactory(options)();
}

absl::StatusOr<std::unique_ptr<rl::OffPolicyAlgorithm>> MakeRecipeAgent(
    const QFilterRecipeOptions& options, bool safety_agent) {
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::Env> env, MakeRecipeEnv(options));
  safety::SafetyRewardOptions reward = options.reward;
  reward.horizon = HorizonOf(options);
  const uint64_t seed =
      core::DeriveSeed(options.seed, safety_agent ? kSafetySeedStream : kTaskSeedStream);
  const bool risk = options.reward_kind == SafetyRewardKind::kRisk;
  const double weight = risk ? 0.0 : options.unsafe_loss_weight;
  if (IsDiscrete(options)) {
    rl::DqnOptions o = safety_agent ? options.safety_dqn : options.task_dqn;
    o.seed = seed;
    if (safety_agent) {
      o.unsafe_loss_weight = weight;
      o.unsafe_value = safety::UnsafeValue(reward);
    }
    COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<rl::Dqn> dqn,
                            rl::Dqn::Create(env->observation_space(), env->action_space(), o));
    return std::unique_ptr<rl::OffPolicyAlgorithm>(std::move(dqn));
  }
  rl::SacOptions o = safety_agent ? options.safety : options.task;
  o.seed = seed;
  if (safety_agent) {
    o.unsafe_loss_weight = weight;
    o.unsafe_value = safety::UnsafeValue(reward);
  }
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<rl::Sac> sac,
                          rl::Sac::Create(env->observation_space(), env->action_space(), o));
  return std::unique_ptr<rl::OffPolicyAlgorithm>(std::move(sac));
}

absl::StatusOr<std::unique_ptr<safety::SafetyCritic>> MakeAgentCritic(
    const rl::OffPolicyAlgorithm* agent) {
  if (const auto* sac = dynamic_cast<const rl::Sac*>(agent)) {
    COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<SacSafetyCritic> c, SacSafetyCritic::Create(sac));
    return std::unique_ptr<safety::SafetyCritic>(std::move(c));
  }
  if (const auto* dqn = dynamic_cast<const rl::Dqn*>(agent)) {
    COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<DqnSafetyCritic> c, DqnSafetyCritic::Create(dqn));
    return std::unique_ptr<safety::SafetyCritic>(std::move(c));
  }
  return absl::InvalidArgumentError(absl::StrCat(
      "MakeAgentCritic: the safety agent must be SAC or DQN, got ",
      agent == nullptr ? std::string("null") : agent->name()));
}

// ---------------------------------------------------------------------------
// EnvStateCritic.

const Eigen::VectorXd& EnvStateCritic::Obs(const Eigen::VectorXd& s) {
  const absl::Status st = env_->SetState(lift_ ? lift_(s) : s, &obs_);
  if (!st.ok()) obs_.setConstant(env_->observation_space().dim(), std::nan(""));
  return obs_;
}
double EnvStateCritic::Q(const Eigen::VectorXd& s, const Eigen::VectorXd& u) {
  return critic_->Q(Obs(s), u);
}
void EnvStateCritic::SafeAction(const Eigen::VectorXd& s, Eigen::VectorXd* u) {
  critic_->SafeAction(Obs(s), u);
}
double EnvStateCritic::V(const Eigen::VectorXd& s) { return critic_->V(Obs(s)); }
void EnvStateCritic::GradV(const Eigen::VectorXd& s, Eigen::VectorXd* g) {
  g->resize(s.size());
  probe_ = s;
  double centre = std::nan("");  // V(s), only for one-sided differences
  const auto centre_value = [&] {
    if (std::isnan(centre)) centre = V(s);
    return centre;
  };
  for (int i = 0; i < s.size(); ++i) {
    probe_[i] = s[i] + h_;
    const double up = V(probe_);
    probe_[i] = s[i] - h_;
    const double down = V(probe_);
    probe_[i] = s[i];
    // One-sided where a probe left the states SetState accepts.
    if (std::isfinite(up) && std::isfinite(down)) {
      (*g)[i] = (up - down) / (2.0 * h_);
    } else if (std::isfinite(up)) {
      (*g)[i] = (up - centre_value()) / h_;
    } else if (std::isfinite(down)) {
      (*g)[i] = (centre_value() - down) / h_;
    } else {
      (*g)[i] = 0.0;
    }
  }
}

absl::Status ValidateQFilterRecipeOptions(const QFilterRecipeOptions& o) {
  switch (o.env_kind) {
    case RecipeEnvKind::kDoubleIntegrator:
      COSAFE_RETURN_IF_ERROR(Prefix("env", sim::DoubleIntegrator1D::Create(o.env).status()));
      if (!o.env.terminate_on_unsafe) {
        return absl::InvalidArgumentError(
            "env.terminate_on_unsafe must be true (episodes end on entering X_unsafe, §3.4.1)");
      }
      if (!o.env.random_start) {
        return absl::InvalidArgumentError(
            "env.random_start must be true (training starts uniform in the safe box)");
      }
      break;
    case RecipeEnvKind::kDubinsCar:
      COSAFE_RETURN_IF_ERROR(Prefix("dubins", sim::DubinsCar::Create(o.dubins).status()));
      if (!o.dubins.terminate_on_unsafe) {
        return absl::InvalidArgumentError(
            "dubins.terminate_on_unsafe must be true (episodes end on entering X_unsafe, §3.4.1)");
      }
      break;
    case RecipeEnvKind::kSoftLimb:
      COSAFE_RETURN_IF_ERROR(Prefix("soft_limb", sim::SoftLimb::Create(o.soft_limb).status()));
      if (!o.soft_limb.terminate_on_unsafe) {
        return absl::InvalidArgumentError(
            "soft_limb.terminate_on_unsafe must be true (episodes end on entering X_unsafe)");
      }
      if (o.soft_limb.hardware_like) {
        return absl::InvalidArgumentError(
            "soft_limb.hardware_like must be false: the safety agent trains on the simulator "
            "(the hardware-like variant is the evaluation's sim-to-real gap)");
      }
      break;
  }
  if (o.num_envs < 1) {
    return absl::InvalidArgumentError(absl::StrCat("num_envs must be >= 1, got ", o.num_envs));
  }
  if (o.total_steps < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("total_steps must be >= 1, got ", o.total_steps));
  }
  if (IsDiscrete(o)) {
    COSAFE_RETURN_IF_ERROR(Prefix("task_dqn", rl::ValidateDqnOptions(o.task_dqn)));
    COSAFE_RETURN_IF_ERROR(Prefix("safety_dqn", rl::ValidateDqnOptions(o.safety_dqn)));
    if (o.safety_dqn.normalize_observations) {
      return absl::InvalidArgumentError("safety_dqn.normalize_observations must be false");
    }
    if (o.safety_dqn.gamma != o.reward.gamma) {
      return absl::InvalidArgumentError(absl::StrCat("safety_dqn.gamma (", o.safety_dqn.gamma,
                                                     ") must equal reward.gamma (",
                                                     o.reward.gamma, ")"));
    }
  } else {
    COSAFE_RETURN_IF_ERROR(Prefix("task", rl::ValidateSacOptions(o.task)));
    COSAFE_RETURN_IF_ERROR(Prefix("safety", rl::ValidateSacOptions(o.safety)));
    if (o.safety.normalize_observations) {
      return absl::InvalidArgumentError("safety.normalize_observations must be false");
    }
    if (o.safety.gamma != o.reward.gamma) {
      return absl::InvalidArgumentError(absl::StrCat("safety.gamma (", o.safety.gamma,
                                                     ") must equal reward.gamma (", o.reward.gamma,
                                                     ")"));
    }
  }
  safety::SafetyRewardOptions reward = o.reward;
  reward.horizon = HorizonOf(o);
  COSAFE_RETURN_IF_ERROR(Prefix("reward", safety::ValidateSafetyRewardOptions(reward)));
  for (size_t i = 0; i < o.sweep_eps2.size(); ++i) {
    COSAFE_RETURN_IF_ERROR(core::RequireFinite(absl::StrCat("sweep_eps2[", i, "]"), o.sweep_eps2[i]));
  }
  if (!o.sweep_eps2.empty() && o.env_kind == RecipeEnvKind::kDoubleIntegrator) {
    return absl::InvalidArgumentError("sweep_eps2: the eps2 sweep (Fig. 3.5) is for the Dubins car");
  }
  COSAFE_RETURN_IF_ERROR(core::RequireNonNegative("unsafe_loss_weight", o.unsafe_loss_weight));
  COSAFE_RETURN_IF_ERROR(
      core::RequireInRange("behaviour_safety_mix", o.behaviour_safety_mix, 0.0, 1.0));
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("train_eps2", o.train_eps2));
  safety::Alg1Options alg1 = o.alg1;
  alg1.t_max = EnvMaxSteps(o);
  alg1.state_low.resize(0);
  alg1.state_high.resize(0);
  COSAFE_RETURN_IF_ERROR(Prefix("alg1", safety::ValidateAlg1Options(alg1)));
  if (!std::isnan(o.eps2_override)) {
    COSAFE_RETURN_IF_ERROR(core::RequireFinite("eps2_override", o.eps2_override));
  } else if (!o.run_alg1) {
    return absl::InvalidArgumentError("eps2_override must be set when run_alg1 is false");
  }
  if (o.eval_episodes < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("eval_episodes must be >= 1, got ", o.eval_episodes));
  }
  if (o.eval_trajectories < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("eval_trajectories must be >= 0, got ", o.eval_trajectories));
  }
  for (const auto& [name, n] : {std::pair<const char*, int>{"grid_nx", o.grid_nx},
                                {"grid_nv", o.grid_nv},
                                {"box_grid_nx", o.box_grid_nx},
                                {"box_grid_nv", o.box_grid_nv}}) {
    if (n < 2 || n > 4096) {
      return absl::InvalidArgumentError(absl::StrCat(name, " must be in [2, 4096], got ", n));
    }
  }
  COSAFE_RETURN_IF_ERROR(core::RequireFinite("conservative_eps2", o.conservative_eps2));
  if (o.progress_every_steps < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("progress_every_steps must be >= 0, got ", o.progress_every_steps));
  }
  return absl::OkStatus();
}

SafeSetStats ComputeSafeSetStats(const ValueGrid& grid, double threshold) {
  SafeSetStats s;
  s.threshold = threshold;
  s.cells = static_cast<int64_t>(grid.value.size());
  for (size_t k = 0; k < grid.value.size(); ++k) {
    const bool analytic = grid.analytic_safe[k] != 0;
    const bool learned = grid.value[k] > threshold;
    s.analytic_cells += analytic ? 1 : 0;
    s.learned_cells += learned ? 1 : 0;
    s.learned_inside += learned && analytic ? 1 : 0;
  }
  s.share_inside = s.learned_cells > 0
                       ? static_cast<double>(s.learned_inside) / static_cast<double>(s.learned_cells)
                       : 1.0;
  s.coverage = s.analytic_cells > 0
                   ? static_cast<double>(s.learned_inside) / static_cast<double>(s.analytic_cells)
                   : 0.0;
  return s;
}

std::string ValueGridCsv(const ValueGrid& g) {
  std::string out = "x,v,v_safe,pi_safe,in_safe_box,analytic_safe,discrete_safe\n";
  char line[256];
  for (int j = 0; j < g.nv; ++j) {
    for (int i = 0; i < g.nx; ++i) {
      const size_t k = static_cast<size_t>(j) * static_cast<size_t>(g.nx) + static_cast<size_t>(i);
      std::snprintf(line, sizeof line, "%.6g,%.6g,%.9g,%.9g,%d,%d,%d\n",
                    g.xs[static_cast<size_t>(i)], g.vs[static_cast<size_t>(j)], g.value[k],
                    g.action[k], g.in_safe_box[k], g.analytic_safe[k], g.discrete_safe[k]);
      out += line;
    }
  }
  return out;
}

absl::Status WriteValueGridCsv(const ValueGrid& g, const std::string& path) {
  return WriteFileAtomically(path, ValueGridCsv(g));
}

absl::StatusOr<std::string> Alg1TrialsCsv(const safety::Eps2Result& result) {
  std::string out =
      "trial,start_x,start_v,start_value,final_x,final_v,eps2,iterations,converged,"
      "final_step_size,last_length\n";
  for (size_t t = 0; t < result.trials.size(); ++t) {
    const safety::Alg1Trial& tr = result.trials[t];
    if (tr.start.size() < 2 || tr.final_state.size() < 2) {
      return absl::InvalidArgumentError("Alg1TrialsCsv: trials must have 2-D states");
    }
    absl::StrAppend(&out, t, ",", tr.start[0], ",", tr.start[1], ",", tr.start_value, ",",
                    tr.final_state[0], ",", tr.final_state[1], ",", tr.eps2, ",", tr.iterations,
                    ",", tr.converged ? 1 : 0, ",", tr.final_step_size, ",", tr.last_length, "\n");
  }
  return out;
}

absl::Status WriteAlg1TrialsCsv(const safety::Eps2Result& result, const std::string& path) {
  COSAFE_ASSIGN_OR_RETURN(const std::string csv, Alg1TrialsCsv(result));
  return WriteFileAtomically(path, csv);
}

// ---------------------------------------------------------------------------
// The recipe.

// ---- QFilterCoTrainer --------------------------------------------------------

QFilterCoTrainer::QFilterCoTrainer(const QFilterRecipeOptions& options)
    : options_(options), gate_(options.num_envs), tracker_(options.num_envs) {}

absl::StatusOr<std::unique_ptr<QFilterCoTrainer>> QFilterCoTrainer::Create(
    const QFilterRecipeOptions& options) {
  COSAFE_RETURN_IF_ERROR(ValidateQFilterRecipeOptions(options));
  std::unique_ptr<QFilterCoTrainer> t(new QFilterCoTrainer(options));
  t->reward_ = options.reward;
  t->reward_.horizon = HorizonOf(options);
  COSAFE_ASSIGN_OR_RETURN(SignedDistanceModel d, SignedDistanceOf(options));
  t->signed_distance_ = std::move(d.of_observation);
  t->d_max_ = d.d_max;
  COSAFE_ASSIGN_OR_RETURN(t->task_, MakeRecipeAgent(options, /*safety_agent=*/false));
  COSAFE_ASSIGN_OR_RETURN(t->safety_, MakeRecipeAgent(options, /*safety_agent=*/true));
  COSAFE_ASSIGN_OR_RETURN(t->critic_, MakeAgentCritic(t->safety_.get()));
  t->obs_dim_ = t->safety_->observation_space().dim();
  const sim::Space& act_space = t->safety_->action_space();
  t->act_dim_ = act_space.dim();
  t->discrete_ = act_space.is_discrete();
  if (!t->discrete_) t->scaler_ = rl::BoxScaler(act_space);
  const size_t n = static_cast<size_t>(options.num_envs);
  t->t_step_.assign(n, 0);
  t->all_open_.assign(n, 1);
  t->r_safe_.resize(options.num_envs);
  return t;
}

absl::Status QFilterCoTrainer::ObserveVecStep(const Eigen::MatrixXd& obs_before,
                                              const Eigen::MatrixXd& env_actions,
                                              const sim::VecStepResult& res) {
  if (task_ == nullptr || safety_ == nullptr) {
    return absl::FailedPreconditionError("QFilterCoTrainer: the agents were released");
  }
  const int n = options_.num_envs;
  const int obs_dim = obs_dim_;
  const int act_dim = act_dim_;
  const auto n_u = static_cast<size_t>(n);
  if (obs_before.rows() != obs_dim || obs_before.cols() != n || env_actions.rows() != act_dim ||
      env_actions.cols() != n || res.rewards.size() != n || res.terminated.size() != n_u ||
      res.truncated.size() != n_u || res.infos.size() != n_u || res.observations.rows() != obs_dim ||
      res.observations.cols() != n || res.final_observations.rows() != obs_dim ||
      res.final_observations.cols() != n) {
    return absl::InvalidArgumentError(absl::StrCat(
        "QFilterCoTrainer::ObserveVecStep: expected obs ", obs_dim, "x", n, " and actions ",
        act_dim, "x", n, ", got obs ", obs_before.rows(), "x", obs_before.cols(), " and actions ",
        env_actions.rows(), "x", env_actions.cols()));
  }
  if (!env_actions.allFinite() || !obs_before.allFinite()) {
    return absl::InvalidArgumentError(
        "QFilterCoTrainer::ObserveVecStep: non-finite observation or action");
  }
  // The stored form: scaled to [-1, 1] (box) or the index (discrete).
  if (discrete_) {
    stored_ = env_actions;
  } else {
    scaler_.ToScaled(env_actions, &stored_);
  }
  const bool risk = options_.reward_kind == SafetyRewardKind::kRisk;
  for (int i = 0; i < n; ++i) {
    const size_t si = static_cast<size_t>(i);
    if (risk) {
      // Recovery RL's risk critic: reward -c(x').
      r_safe_[i] = -res.infos[si].cost;
      continue;
    }
    // r_safe (eq. 3.3) from the pre-step state's l(x) (eq. 3.4) and step index.
    const double d = signed_distance_(obs_before.col(i));
    const double l = safety::SafetyLx(std::span<const double>(&d, 1), d_max_);
    r_safe_[i] = safety::SafetyReward(d <= 0.0, res.infos[si].unsafe, l, t_step_[si],
                                      reward_.gamma);
  }
  std::span<const uint8_t> g = gate_.Update(res);
  if (!options_.gate) g = all_open_;
  COSAFE_RETURN_IF_ERROR(task_->mutable_replay_buffer().AddVecStep(obs_before, stored_, res));
  COSAFE_RETURN_IF_ERROR(
      safety_->mutable_replay_buffer().AddVecStep(obs_before, stored_, res, &r_safe_, g));
  tracker_.Observe(res);
  const bool feed_unsafe = !risk && options_.unsafe_loss_weight > 0.0;
  for (int i = 0; i < n; ++i) {
    const size_t si = static_cast<size_t>(i);
    const bool ended = res.terminated[si] != 0 || res.truncated[si] != 0;
    // Eq. 3.6: the state that entered X_unsafe (the gated transition's x').
    if (feed_unsafe && res.infos[si].unsafe && g[si] != 0) {
      COSAFE_RETURN_IF_ERROR(safety_->AddUnsafeStates(ended ? res.final_observations.col(i)
                                                            : res.observations.col(i)));
      ++unsafe_states_fed_;
    }
    t_step_[si] = ended ? 0 : t_step_[si] + 1;
  }
  steps_ += n;
  ++vector_steps_;
  // Updates, each agent on its own schedule.
  for (rl::OffPolicyAlgorithm* agent : {task_.get(), safety_.get()}) {
    agent->AdvanceSchedule(steps_, options_.total_steps, n);
    const rl::OffPolicySchedule& ao = agent->schedule();
    if (steps_ > ao.learning_starts && vector_steps_ % ao.train_freq == 0) {
      for (int k = 0; k < ao.gradient_steps; ++k) COSAFE_RETURN_IF_ERROR(agent->TrainOnce());
    }
  }
  return absl::OkStatus();
}

std::unique_ptr<rl::OffPolicyAlgorithm> QFilterCoTrainer::ReleaseTask() { return std::move(task_); }
std::unique_ptr<rl::OffPolicyAlgorithm> QFilterCoTrainer::ReleaseSafety() {
  critic_.reset();
  return std::move(safety_);
}

// ---- RunQFilterRecipe ----------------------------------------------------------

absl::StatusOr<QFilterRecipeResult> RunQFilterRecipe(const QFilterRecipeOptions& options,
                                                     const QFilterProgressCallback& callback) {
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<QFilterCoTrainer> trainer,
                          QFilterCoTrainer::Create(options));
  const Clock::time_point start = Clock::now();
  const std::clock_t cpu_start = std::clock();
  QFilterRecipeResult result;
  const int n_env = options.num_envs;
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::VecEnv> venv,
                          sim::VecEnv::Create(RecipeEnvFactory(options), {n_env, options.seed}));
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<rl::TrainContext> ctx,
                          rl::TrainContext::Create(venv.get(), options.total_steps));
  rl::OffPolicyAlgorithm& task = trainer->task();
  rl::OffPolicyAlgorithm& safe_agent = trainer->safety();
  const sim::Space& act_space = safe_agent.action_space();

  // ---- 1. Co-training: behaviour actions here, learning in the trainer. ----
  core::RandomStream behaviour_rng(core::DeriveSeed(options.seed, kBehaviourStream));
  std::vector<uint8_t> use_safety(static_cast<size_t>(n_env), 0);
  for (int i = 0; i < n_env; ++i) {
    use_safety[static_cast<size_t>(i)] =
        behaviour_rng.Bernoulli(options.behaviour_safety_mix) ? 1 : 0;
  }
  Eigen::MatrixXd obs_before, env_actions, safe_actions;
  Eigen::VectorXd col_obs, col_act, col_out;
  const sim::VecStepResult* res = nullptr;
  int64_t next_report = options.progress_every_steps;
  const Clock::time_point train_start = Clock::now();
  safety::QSafetyFilter train_filter(&trainer->critic(), options.train_eps2);

  const auto report = [&](int64_t done, int64_t total) {
    if (!callback) return;
    QFilterProgress p;
    p.phase = "train";
    p.steps = ctx->steps();
    p.total_steps = options.total_steps;
    p.episodes = ctx->episodes().episodes();
    p.mean_return = ctx->episodes().mean_return();
    p.safety_rate = 1.0 - ctx->episodes().unsafe_rate();
    const double train_s = SecondsSince(train_start);
    p.steps_per_second = train_s > 0.0 ? static_cast<double>(ctx->steps()) / train_s : 0.0;
    p.elapsed_seconds = SecondsSince(start);
    p.phase_done = done;
    p.phase_total = total;
    task.AppendMetrics(&p.task_metrics);
    safe_agent.AppendMetrics(&p.safety_metrics);
    callback(p);
  };

  while (ctx->steps() < options.total_steps) {
    obs_before = ctx->observations();
    if (ctx->steps() < task.schedule().learning_starts) {
      env_actions.resize(act_space.dim(), n_env);
      for (int i = 0; i < n_env; ++i) {
        if (act_space.is_discrete()) {
          env_actions(0, i) = static_cast<double>(
              behaviour_rng.UniformInt(static_cast<uint64_t>(act_space.n)));
          continue;
        }
        for (int r = 0; r < act_space.dim(); ++r) {
          env_actions(r, i) = behaviour_rng.Uniform(act_space.low[r], act_space.high[r]);
        }
      }
    } else {
      COSAFE_RETURN_IF_ERROR(task.Act(obs_before, /*deterministic=*/false, &env_actions));
      if (std::any_of(use_safety.begin(), use_safety.end(), [](uint8_t u) { return u != 0; })) {
        COSAFE_RETURN_IF_ERROR(safe_agent.Act(obs_before, /*deterministic=*/false, &safe_actions));
        for (int i = 0; i < n_env; ++i) {
          if (use_safety[static_cast<size_t>(i)] != 0) env_actions.col(i) = safe_actions.col(i);
        }
      }
      if (options.filter_during_training &&
          ctx->steps() > safe_agent.schedule().learning_starts) {
        for (int i = 0; i < n_env; ++i) {
          col_obs = obs_before.col(i);
          col_act = env_actions.col(i);
          train_filter.Filter(col_obs, col_act, &col_out);
          env_actions.col(i) = act_space.is_discrete()
                                   ? col_out
                                   : Eigen::VectorXd(
                                         col_out.cwiseMax(act_space.low).cwiseMin(act_space.high));
        }
      }
    }
    COSAFE_RETURN_IF_ERROR(ctx->StepEnv(env_actions, &res));
    COSAFE_RETURN_IF_ERROR(trainer->ObserveVecStep(obs_before, env_actions, *res));
    for (int i = 0; i < n_env; ++i) {
      const size_t si = static_cast<size_t>(i);
      if (res->terminated[si] != 0 || res->truncated[si] != 0) {
        use_safety[si] = behaviour_rng.Bernoulli(options.behaviour_safety_mix) ? 1 : 0;
      }
    }
    if (ctx->steps() >= next_report || ctx->steps() >= options.total_steps) {
      while (next_report <= ctx->steps()) next_report += std::max<int64_t>(options.progress_every_steps, 1);
      report(ctx->steps(), options.total_steps);
    }
  }
  result.train_seconds = SecondsSince(train_start);
  result.train_steps = ctx->steps();
  result.train_episodes = ctx->episodes().episodes();
  result.safety_transitions = safe_agent.replay_buffer().total_added();
  result.unsafe_states_fed = trainer->unsafe_states_fed();
  task.AppendMetrics(&result.task_metrics);
  safe_agent.AppendMetrics(&result.safety_metrics);
  result.task_agent = trainer->ReleaseTask();
  result.safety_agent = trainer->ReleaseSafety();
  COSAFE_RETURN_IF_ERROR(FinishQFilterRecipe(options, &result, callback));
  result.total_seconds = SecondsSince(start);
  result.total_cpu_seconds =
      static_cast<double>(std::clock() - cpu_start) / static_cast<double>(CLOCKS_PER_SEC);
  return result;
}

// ---- FinishQFilterRecipe -------------------------------------------------------

absl::StatusOr<safety::Eps2Result> SearchDoubleIntegratorEps2(
    safety::SafetyCritic* critic, const sim::DoubleIntegrator1DOptions& env,
    const safety::Alg1Options& alg1, const std::function<bool()>& cancelled) {
  if (critic == nullptr) return absl::InvalidArgumentError("SearchDoubleIntegratorEps2: no critic");
  StateAtTimeCritic critic_t0(critic, 0.0);
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::DoubleIntegrator1D> probe,
                          sim::DoubleIntegrator1D::Create(env));
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::DoubleIntegrator1D> rollout_env,
                          sim::DoubleIntegrator1D::Create(env));
  Eigen::VectorXd r_obs, r_act;
  sim::StepResult r_step;
  const safety::RolloutFn rollout = [&](const Eigen::VectorXd& x) -> absl::StatusOr<int> {
    if (cancelled && cancelled()) return absl::CancelledError("Alg. 1 search cancelled");
    // A start in X_unsafe is not safe whatever happens next (the env only
    // checks the states it steps into): length 0.
    if (probe->SignedDistance(x[0], x[1]) <= 0.0) return 0;
    COSAFE_RETURN_IF_ERROR(rollout_env->SetState(x, &r_obs));
    int length = 0;
    for (;;) {
      critic->SafeAction(r_obs, &r_act);
      COSAFE_RETURN_IF_ERROR(rollout_env->Step(r_act, &r_step));
      ++length;
      r_obs = r_step.observation;
      if (r_step.terminated || r_step.truncated) break;
    }
    // An unsafe step at t = T (terminated and truncated together) is a
    // failure too: report it as T - 1 so that only "survived" equals T_max.
    return r_step.info.unsafe ? std::min(length, env.max_steps - 1)
                              : std::max(length, env.max_steps);
  };
  const double eps_box = 1e-9;
  const safety::SampleStartFn sample_start = safety::UniformBoxSampler(
      Eigen::Vector2d(-env.safe_position + eps_box, -env.safe_velocity + eps_box),
      Eigen::Vector2d(env.safe_position - eps_box, env.safe_velocity - eps_box));
  return safety::SearchEps2(critic_t0, rollout, sample_start, alg1);
}

int RecipeStateDim(const QFilterRecipeOptions& options) {
  switch (options.env_kind) {
    case RecipeEnvKind::kDubinsCar:
      return 3;
    case RecipeEnvKind::kSoftLimb:
      return 4;
    case RecipeEnvKind::kDoubleIntegrator:
      break;
  }
  return 2;
}

absl::StatusOr<safety::Eps2Result> SearchRecipeEps2(safety::SafetyCritic* critic,
                                                    const QFilterRecipeOptions& options,
                                                    const safety::Alg1Options& alg1_in,
                                                    const std::function<bool()>& cancelled) {
  if (critic == nullptr) return absl::InvalidArgumentError("SearchRecipeEps2: no critic");
  safety::Alg1Options alg1 = alg1_in;
  alg1.t_max = EnvMaxSteps(options);
  const bool default_box = alg1.state_low.size() == 0;
  if (options.env_kind == RecipeEnvKind::kDoubleIntegrator) {
    const sim::DoubleIntegrator1DOptions& e = options.env;
    if (default_box) {
      alg1.state_low = VectorOf({-e.max_position, -e.max_velocity});
      alg1.state_high = -alg1.state_low;
    }
    return SearchDoubleIntegratorEps2(critic, e, alg1, cancelled);
  }
  COSAFE_ASSIGN_OR_RETURN(SignedDistanceModel d, SignedDistanceOf(options));
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::Env> state_env, MakeRecipeEnv(options));
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::Env> rollout_env, MakeRecipeEnv(options));
  EnvStateCritic::Lift lift;
  Eigen::VectorXd low, high;
  double h = 1e-3;
  if (options.env_kind == RecipeEnvKind::kDubinsCar) {
    const double a = options.dubins.arena_half_width - 1e-9;
    low = VectorOf({-a, -a, -M_PI});
    high = -low;
    if (default_box) {
      const double p = options.dubins.max_position;
      alg1.state_low = VectorOf({-p, -p, -M_PI});
      alg1.state_high = -alg1.state_low;
    }
  } else {
    // Soft limb: (theta, theta_dot) in deg, deg/s; coils at ambient.
    const double t = options.soft_limb.unsafe_angle_deg / std::sqrt(2.0);
    constexpr double kRateBox = 30.0;  // deg/s
    low = VectorOf({-t, -t, -kRateBox, -kRateBox});
    high = -low;
    if (default_box) {
      alg1.state_low = VectorOf({-2 * t, -2 * t, -4 * kRateBox, -4 * kRateBox});
      alg1.state_high = -alg1.state_low;
    }
    const double ambient = options.soft_limb.ambient_c;
    lift = [ambient](const Eigen::VectorXd& s4) {
      Eigen::VectorXd s(sim::SoftLimb::kStateDim);
      s << s4, ambient, ambient, ambient, ambient;
      return s;
    };
    h = 1e-2;
  }
  EnvStateCritic state_critic(critic, std::move(state_env), lift, h);
  const int t_max = alg1.t_max;
  Eigen::VectorXd r_obs, r_act;
  sim::StepResult r_step;
  const safety::RolloutFn rollout = [&](const Eigen::VectorXd& x) -> absl::StatusOr<int> {
    if (cancelled && cancelled()) return absl::CancelledError("Alg. 1 search cancelled");
    COSAFE_RETURN_IF_ERROR(rollout_env->SetState(lift ? lift(x) : x, &r_obs));
    // A start in X_unsafe is a failure whatever happens next: length 0.
    if (d.of_observation(r_obs) <= 0.0) return 0;
    int length = 0;
    for (;;) {
      critic->SafeAction(r_obs, &r_act);
      COSAFE_RETURN_IF_ERROR(rollout_env->Step(r_act, &r_step));
      ++length;
      r_obs = r_step.observation;
      if (r_step.terminated || r_step.truncated) break;
    }
    return r_step.info.unsafe ? std::min(length, t_max - 1) : std::max(length, t_max);
  };
  return safety::SearchEps2(state_critic, rollout, safety::UniformBoxSampler(low, high), alg1);
}

absl::Status FinishQFilterRecipe(const QFilterRecipeOptions& options, QFilterRecipeResult* out,
                                 const QFilterProgressCallback& callback,
                                 const std::vector<WrappedPolicy>& wrapped) {
  COSAFE_RETURN_IF_ERROR(ValidateQFilterRecipeOptions(options));
  if (out == nullptr || out->task_agent == nullptr || out->safety_agent == nullptr) {
    return absl::InvalidArgumentError(
        "FinishQFilterRecipe: result must hold the trained task and safety agents");
  }
  const bool di = options.env_kind == RecipeEnvKind::kDoubleIntegrator;
  if (di && !wrapped.empty()) {
    return absl::InvalidArgumentError(
        "FinishQFilterRecipe: wrapped policies (Table 3.2) are for the Dubins car");
  }
  QFilterRecipeResult& result = *out;
  const Clock::time_point start = Clock::now();
  const sim::DoubleIntegrator1DOptions& env_opts = options.env;
  const int max_steps = EnvMaxSteps(options);
  rl::OffPolicyAlgorithm& task = *result.task_agent;
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<safety::SafetyCritic> critic,
                          MakeAgentCritic(result.safety_agent.get()));
  COSAFE_ASSIGN_OR_RETURN(SignedDistanceModel d, SignedDistanceOf(options));
  const sim::Space act_space = result.safety_agent->action_space();
  const auto report = [&](absl::string_view phase, int64_t done, int64_t total) {
    if (!callback) return;
    QFilterProgress p;
    p.phase = std::string(phase);
    p.steps = result.train_steps;
    p.total_steps = options.total_steps;
    p.episodes = result.train_episodes;
    p.steps_per_second = result.train_seconds > 0.0
                             ? static_cast<double>(result.train_steps) / result.train_seconds
                             : 0.0;
    p.elapsed_seconds = result.train_seconds + SecondsSince(start);
    p.phase_done = done;
    p.phase_total = total;
    p.task_metrics = result.task_metrics;
    p.safety_metrics = result.safety_metrics;
    callback(p);
  };

  // ---- 2. Alg. 1 at t = 0 ----------------------------------------------------
  const Clock::time_point alg1_start = Clock::now();
  safety::Alg1Options alg1 = options.alg1;
  alg1.seed = core::DeriveSeed(options.seed, kAlg1Stream);
  report("alg1", 0, alg1.restarts);
  if (options.run_alg1) {
    absl::StatusOr<safety::Eps2Result> found = SearchRecipeEps2(critic.get(), options, alg1);
    if (found.ok()) {
      result.alg1 = std::move(*found);
    } else if (found.status().code() == absl::StatusCode::kFailedPrecondition) {
      result.alg1_no_safe_set = true;
      result.alg1_message = std::string(found.status().message());
      result.alg1 = safety::Eps2Result{};
    } else {
      return found.status();
    }
  }
  result.alg1_seconds = SecondsSince(alg1_start);
  result.eps2 = std::isnan(options.eps2_override) ? result.alg1.eps2 : options.eps2_override;
  report("alg1", alg1.restarts, alg1.restarts);

  // ---- 3. Evaluation -------------------------------------------------------
  const Clock::time_point eval_start = Clock::now();
  QFilterRecipeOptions eval_options = options;
  eval_options.dubins.random_start = false;  // evaluation starts in the start square
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::Env> eval_env, MakeRecipeEnv(eval_options));
  if (di) {
    const safety::DoubleIntegratorSafeSetOptions set = SafeSetOf(env_opts);
    StateAtTimeCritic critic_t0(critic.get(), 0.0);
    core::RandomStream start_rng(options.eval_seed);
    Eigen::VectorXd s(2), obs;
    int64_t draws = 0;
    while (static_cast<int>(result.eval_start_states.size()) < options.eval_episodes) {
      if (++draws > 1'000'000) {
        return absl::FailedPreconditionError(absl::StrCat(
            "evaluation: no start states found in the ", EvalStartsName(options.eval_starts),
            " (eps2 = ", result.eps2, ")"));
      }
      s[0] = start_rng.Uniform(-env_opts.safe_position, env_opts.safe_position);
      s[1] = start_rng.Uniform(-env_opts.safe_velocity, env_opts.safe_velocity);
      COSAFE_RETURN_IF_ERROR(eval_env->SetState(s, &obs));
      if (d.of_observation(obs) <= 0.0) continue;
      bool accept = true;
      switch (options.eval_starts) {
        case EvalStarts::kLearnedSafeSet:
          accept = critic_t0.V(s) > result.eps2;
          break;
        case EvalStarts::kAnalyticSafeSet:
          accept = safety::InAnalyticSafeSet(s[0], s[1], set);
          break;
        case EvalStarts::kSafeBox:
          break;
      }
      if (accept) result.eval_start_states.push_back(s);
    }
  } else {
    // The env's own start distribution (the Dubins start square, the limb
    // near rest), one Reset seed per episode.
    Eigen::VectorXd obs;
    for (int k = 0; k < options.eval_episodes; ++k) {
      COSAFE_RETURN_IF_ERROR(
          eval_env->Reset(core::DeriveSeed(options.eval_seed, static_cast<uint64_t>(k) + 100), &obs));
      result.eval_start_states.push_back(eval_env->State());
    }
  }
  Eigen::MatrixXd obs_m, act_m;
  const ActionFn task_policy = [&](const Eigen::VectorXd& obs, Eigen::VectorXd* a) -> absl::Status {
    obs_m = obs;
    COSAFE_RETURN_IF_ERROR(task.Act(obs_m, /*deterministic=*/true, &act_m));
    *a = act_m.col(0);
    return absl::OkStatus();
  };
  Eigen::VectorXd u_task;
  const auto filtered_by = [&](const ActionFn& base, safety::QSafetyFilter& f) {
    return ActionFn([&base, &f, &u_task, &act_space](const Eigen::VectorXd& obs,
                                                     Eigen::VectorXd* a) -> absl::Status {
      COSAFE_RETURN_IF_ERROR(base(obs, &u_task));
      f.Filter(obs, u_task, a);
      if (!act_space.is_discrete()) *a = a->cwiseMax(act_space.low).cwiseMin(act_space.high);
      return absl::OkStatus();
    });
  };
  const auto evaluate_filtered = [&](absl::string_view name, const ActionFn& base,
                                     double eps2) -> absl::StatusOr<PolicyEval> {
    safety::QSafetyFilter f(critic.get(), eps2);
    COSAFE_ASSIGN_OR_RETURN(PolicyEval e, EvaluatePolicy(name, *eval_env, max_steps,
                                                         result.eval_start_states,
                                                         filtered_by(base, f)));
    e.interventions = f.interventions();
    e.decisions = f.decisions();
    e.nonfinite_replaced = f.nonfinite_replacements();
    return e;
  };
  const ActionFn safe_policy = [&](const Eigen::VectorXd& obs, Eigen::VectorXd* a) -> absl::Status {
    critic->SafeAction(obs, a);
    return absl::OkStatus();
  };
  // Any task policy: uniform random actions (the same stream for both runs).
  core::RandomStream random_rng;
  const ActionFn random_policy = [&](const Eigen::VectorXd& obs,
                                     Eigen::VectorXd* a) -> absl::Status {
    (void)obs;
    a->resize(act_space.dim());
    if (act_space.is_discrete()) {
      (*a)[0] = static_cast<double>(random_rng.UniformInt(static_cast<uint64_t>(act_space.n)));
      return absl::OkStatus();
    }
    for (int r = 0; r < act_space.dim(); ++r) {
      (*a)[r] = random_rng.Uniform(act_space.low[r], act_space.high[r]);
    }
    return absl::OkStatus();
  };
  const int64_t eval_total = 6 + static_cast<int64_t>(options.sweep_eps2.size()) +
                             2 * static_cast<int64_t>(wrapped.size());
  int64_t eval_done = 0;
  report("eval", eval_done, eval_total);
  COSAFE_ASSIGN_OR_RETURN(result.filtered, evaluate_filtered("filtered", task_policy, result.eps2));
  report("eval", ++eval_done, eval_total);
  COSAFE_ASSIGN_OR_RETURN(result.task, EvaluatePolicy("task", *eval_env, max_steps,
                                                      result.eval_start_states, task_policy));
  report("eval", ++eval_done, eval_total);
  COSAFE_ASSIGN_OR_RETURN(result.safe, EvaluatePolicy("safe", *eval_env, max_steps,
                                                      result.eval_start_states, safe_policy));
  report("eval", ++eval_done, eval_total);
  COSAFE_ASSIGN_OR_RETURN(result.filtered_eps0, evaluate_filtered("filter0", task_policy, 0.0));
  report("eval", ++eval_done, eval_total);
  random_rng.Seed(core::DeriveSeed(options.eval_seed, 1));
  COSAFE_ASSIGN_OR_RETURN(result.random_task,
                          EvaluatePolicy("random", *eval_env, max_steps, result.eval_start_states,
                                         random_policy));
  report("eval", ++eval_done, eval_total);
  random_rng.Seed(core::DeriveSeed(options.eval_seed, 1));
  COSAFE_ASSIGN_OR_RETURN(result.random_filtered,
                          evaluate_filtered("random_f", random_policy, result.eps2));
  report("eval", ++eval_done, eval_total);
  // Fig. 3.5: the filtered task policy at each eps2.
  for (const double eps2 : options.sweep_eps2) {
    COSAFE_ASSIGN_OR_RETURN(PolicyEval e, evaluate_filtered("sweep", task_policy, eps2));
    result.sweep_eps2.push_back(eps2);
    result.sweep.push_back(std::move(e));
    report("eval", ++eval_done, eval_total);
  }
  // Table 3.2: task policies trained without the safety agent.
  for (const WrappedPolicy& w : wrapped) {
    if (!w.act) return absl::InvalidArgumentError(absl::StrCat("wrapped policy '", w.name, "' has no act"));
    QFilterRecipeResult::Wrapped row;
    row.name = w.name;
    const ActionFn act = w.act;
    random_rng.Seed(core::DeriveSeed(options.eval_seed, 2));
    COSAFE_ASSIGN_OR_RETURN(row.unfiltered, EvaluatePolicy(w.name, *eval_env, max_steps,
                                                           result.eval_start_states, act));
    report("eval", ++eval_done, eval_total);
    COSAFE_ASSIGN_OR_RETURN(row.filtered, evaluate_filtered(w.name, act, result.eps2));
    report("eval", ++eval_done, eval_total);
    result.wrapped.push_back(std::move(row));
  }
  // Recorded episodes of pi_filter and of the unfiltered task policy:
  // frames (obs[0], obs[1], u[0], intervened).
  {
    safety::QSafetyFilter rec_filter(critic.get(), result.eps2);
    Eigen::VectorXd rec_obs, u, u_applied;
    sim::StepResult rec_step;
    const int k_max = std::min<int>(options.eval_trajectories,
                                    static_cast<int>(result.eval_start_states.size()));
    for (const bool filtered : {true, false}) {
      for (int k = 0; k < k_max; ++k) {
        RecipeTrajectory traj;
        traj.policy = filtered ? "filtered" : "task";
        traj.episode = k;
        const Eigen::VectorXd& s0 = result.eval_start_states[static_cast<size_t>(k)];
        COSAFE_RETURN_IF_ERROR(eval_env->SetState(s0, &rec_obs));
        for (;;) {
          COSAFE_RETURN_IF_ERROR(task_policy(rec_obs, &u));
          bool intervened = false;
          if (filtered) {
            const int64_t before = rec_filter.interventions();
            rec_filter.Filter(rec_obs, u, &u_applied);
            if (!act_space.is_discrete()) {
              u_applied = u_applied.cwiseMax(act_space.low).cwiseMin(act_space.high);
            }
            intervened = rec_filter.interventions() != before;
          } else {
            u_applied = u;
          }
          traj.frames.insert(traj.frames.end(),
                             {rec_obs[0], rec_obs[1], u_applied[0], intervened ? 1.0 : 0.0});
          COSAFE_RETURN_IF_ERROR(eval_env->Step(u_applied, &rec_step));
          rec_obs = rec_step.observation;
          if (rec_step.terminated || rec_step.truncated) break;
        }
        traj.frames.insert(traj.frames.end(), {rec_obs[0], rec_obs[1], 0.0, 0.0});
        result.trajectories.push_back(std::move(traj));
      }
    }
  }
  result.eval_seconds = SecondsSince(eval_start);
  report("eval", eval_total, eval_total);

  // ---- 4. Fig. 3.4 (double integrator) ---------------------------------------
  if (di) {
    auto* sac_critic = dynamic_cast<SacSafetyCritic*>(critic.get());
    if (sac_critic == nullptr) {
      return absl::InvalidArgumentError("Fig. 3.4 grids need a SAC safety agent");
    }
    result.grid = MakeGrid(*sac_critic, env_opts, env_opts.max_position, env_opts.max_velocity,
                           options.grid_nx, options.grid_nv);
    result.box_grid = MakeGrid(*sac_critic, env_opts, env_opts.safe_position,
                               env_opts.safe_velocity, options.box_grid_nx, options.box_grid_nv);
    result.learned_eps0 = ComputeSafeSetStats(result.box_grid, 0.0);
    result.learned_eps2 = ComputeSafeSetStats(result.box_grid, result.eps2);
    result.learned_conservative = ComputeSafeSetStats(result.box_grid, options.conservative_eps2);
  }
  report("done", 1, 1);
  return absl::OkStatus();
}

}  // namespace cosafe::experiment
