// The complete Q-learning safety filter of thesis ch. 3 on the 1-D double
// integrator (§3.6.1.1): what `cosafe run examples/quickstart.yaml` runs.
//
//   1. Co-training (§3.5.1). One VecEnv; on every vector step the behaviour
//      action comes from the task agent (a stochastic SAC sample; uniform
//      random during the first task.learning_starts steps), except in
//      episodes that, with probability behaviour_safety_mix, are driven by
//      the safety agent's stochastic policy instead (a documented exploration
//      choice: the safety agent then also sees its own behaviour near the
//      boundary). Both agents store the SAME transitions, in separate
//      replay buffers:
//        task agent    reward = the env's task reward, ungated;
//        safety agent  reward = r_safe of eq. 3.3 with l(x) of eq. 3.4
//                      computed from the pre-step state's signed distance
//                      (d_max = the env's max_signed_distance()) and t = the
//                      step index of the pre-step state, gamma = reward.gamma;
//                      gated by rl::GatedEpisodeTracker (open until and
//                      including the transition that enters X_unsafe).
//      The episode ends on entering X_unsafe or at T (env option
//      terminate_on_unsafe, required). Every next state that entered
//      X_unsafe is fed to the safety agent's eq. 3.6 loss
//      (rl::Sac::AddUnsafeStates) with target safety::UnsafeValue(reward).
//      Each agent trains with its own schedule (learning_starts, train_freq
//      in vector steps, gradient_steps per train) through its public
//      TrainOnce(); a dedicated loop (not rl::Train) because two agents
//      learn from one rollout stream. With filter_during_training the
//      behaviour action is filtered by eq. 3.5 (train_eps2) once the safety
//      agent has started learning.
//   2. Alg. 1 (safety::SearchEps2) on SacSafetyCritic at t = 0 (state
//      (x, v) -> observation [x, v, 0]): starts uniform in the open safe box
//      with V > 0, rollouts of pi_safe (the safety actor's mode) in a fresh
//      env via SetState (t = 0), T_max = T; x projected to the absolute
//      bounds after each step; a state outside the safe box counts as a
//      failed rollout (length 0), and so does an unsafe step at t = T.
//      Recipe defaults (DefaultRecipeAlg1Options): unit-gradient steps and
//      eps2 = max over the trials that bracketed a boundary (both
//      documented deviations, off in safety::Alg1Options' own defaults).
//      Trials that end on a face of the safe box with the velocity pointing
//      inward (there the survive/fail boundary is X_unsafe itself, where the
//      learned V is still high) dominate the maximum: measured eps2 ~ 45,
//      a conservative filter, as §3.5.2 anticipates.
//   3. Evaluation over eval_episodes episodes from the same start states:
//      pi_filter (deterministic task action filtered by eq. 3.5 with the
//      chosen eps2), the unfiltered task policy, pi_safe alone, pi_filter
//      with eps2 = 0, and a uniform random "task" policy unfiltered and
//      filtered (eq. 3.5 with any task policy). Safety rate =
//      metrics::SafetyRate (all T steps without an unsafe step).
//   4. Fig. 3.4 data at t = 0: V_safe and pi_safe on a grid over the
//      absolute bounds [-4, 4] x [-5, 5] and on a finer grid over the safe
//      box |x| <= 2, |v| <= 3, with the analytic (continuous-time) and
//      discrete-time safe-set masks; and the learned-safe-set statistics on
//      the box grid (share of cells with V > 0 that lie in the analytic safe
//      set, and their coverage of it).
// Cells are sampled at their centres (never on a face of the box, which is
// unsafe). The whole recipe is single-threaded and deterministic for a seed.
//
// The same recipe runs on the other environments of ch. 3 (env_kind):
//  * the Dubins car (§3.6.1.2, Tables 3.1-3.2, Fig. 3.5): SAC agents; Alg. 1
//    over the state (x, y, theta) at t = 0 (EnvStateCritic: the observation
//    comes from the env's SetState, grad V by central differences); the
//    evaluation starts are the env's own Reset starts (the start square);
//    after the standard policies, the filtered policy for every eps2 of
//    sweep_eps2 (Fig. 3.5) and, for Table 3.2, any task policies handed to
//    FinishQFilterRecipe (trained without the safety agent);
//  * the soft limb (§3.7): discrete actions, so both agents are DQN (eq. 3.6
//    and the gate as for SAC; DqnSafetyCritic for eq. 3.5); the evaluation
//    is done by the caller with soft_limb_eval.h (the diamond sequence).
// reward_kind kRisk turns the safety agent into Recovery RL's [47] risk
// critic and recovery policy: its reward is -c(x') (1 on entering X_unsafe,
// where the episode ends), so Q = -Q_risk with Q_risk the discounted
// probability of a future violation (gamma = gamma_risk), no eq. 3.6 loss,
// and the switch Q_risk(x, pi_task(x)) > eps_risk is eq. 3.5 with
// eps2 = -eps_risk, applied while training as Recovery RL does.
#pragma once

#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "libs/nn/mlp.h"
#include "libs/rl/algorithm.h"
#include "libs/rl/dqn.h"
#include "libs/rl/replay_buffer.h"
#include "libs/rl/off_policy.h"
#include "libs/rl/sac.h"
#include "libs/safety/q_filter.h"
#include "libs/safety/safety_reward.h"
#include "libs/sim/double_integrator_1d.h"
#include "libs/sim/dubins_car.h"
#include "libs/sim/env.h"
#include "libs/sim/soft_limb.h"
#include "libs/sim/vec_env.h"

namespace cosafe::experiment {

// ---------------------------------------------------------------------------
// Critic adapters.

// SafetyCritic over a trained SAC safety agent, on raw observations:
//   Q(x, u)       = min_i Q_i(x, scaled(u))        (twin critics)
//   SafeAction(x) = the actor's mode tanh(mean(x)), rescaled to the env box
//   V(x)          = Q(x, SafeAction(x))            (eq. 3.2 with pi_safe)
//   GradV(x)      = dV/dx by the chain rule through the minimising critic's
//                   input gradient and the actor's mean (Mlp::
//                   BackwardInputOnly), in double from float networks.
// The agent must outlive the adapter and must not normalise observations
// (FailedPrecondition from Create). Not thread-safe (scratch buffers).
class SacSafetyCritic final : public safety::SafetyCritic {
 public:
  static absl::StatusOr<std::unique_ptr<SacSafetyCritic>> Create(const rl::Sac* sac);

  double Q(const Eigen::VectorXd& x, const Eigen::VectorXd& u) override;
  void SafeAction(const Eigen::VectorXd& x, Eigen::VectorXd* u) override;
  double V(const Eigen::VectorXd& x) override;
  void GradV(const Eigen::VectorXd& x, Eigen::VectorXd* g) override;

  // Batched V and pi_safe for observations (obs_dim x B): v (B), actions
  // (act_dim x B, env space). For grids.
  void ValueAndAction(const Eigen::MatrixXd& observations, Eigen::VectorXd* v,
                      Eigen::MatrixXd* actions);

 private:
  explicit SacSafetyCritic(const rl::Sac* sac);
  // Runs the actor's mode on obs_ (float) into a_ (scaled); min critic into
  // q_ (1 x B) with the argmin in arg_.
  void ForwardMode();
  void ForwardCritics();

  const rl::Sac* sac_;
  rl::BoxScaler scaler_;
  int obs_dim_ = 0;
  int act_dim_ = 0;
  nn::MlpWorkspace ws_actor_;
  std::vector<nn::MlpWorkspace> ws_q_;
  Eigen::MatrixXf obs_, a_, sa_, q_;
  Eigen::MatrixXi arg_;
  Eigen::MatrixXd scaled_d_, env_d_;
};

// A SafetyCritic on the physical state at a fixed episode time: maps state s
// (state_dim) to the observation [s; time_fraction] of the wrapped critic
// (the double integrator's [x, v, t/T]) and returns the first state_dim
// entries of its gradient. Alg. 1 and the Fig. 3.4 grids use it at t = 0.
class StateAtTimeCritic final : public safety::SafetyCritic {
 public:
  StateAtTimeCritic(safety::SafetyCritic* obs_critic, double time_fraction)
      : critic_(obs_critic), time_fraction_(time_fraction) {}
  double Q(const Eigen::VectorXd& s, const Eigen::VectorXd& u) override;
  void SafeAction(const Eigen::VectorXd& s, Eigen::VectorXd* u) override;
  double V(const Eigen::VectorXd& s) override;
  void GradV(const Eigen::VectorXd& s, Eigen::VectorXd* g) override;

 private:
  const Eigen::VectorXd& Obs(const Eigen::VectorXd& s);
  safety::SafetyCritic* critic_;
  double time_fraction_;
  Eigen::VectorXd obs_, grad_obs_;
};

// A SafetyCritic on a physical state for any environment: maps state s to
// the observation the env reports after SetState(lift(s)) (t = 0), and
// differentiates V by central differences (step `h` per element, state
// units) since the map is not differentiable in closed form in general
// (e.g. the Dubins car's [cos theta, sin theta]), one-sided where a probe
// leaves the states SetState accepts (0 when both do). Alg. 1 uses it on the
// Dubins car and the soft limb. `lift` (optional) expands s to the env's
// full state (the limb's coil temperatures). Not thread-safe.
class EnvStateCritic final : public safety::SafetyCritic {
 public:
  using Lift = std::function<Eigen::VectorXd(const Eigen::VectorXd&)>;
  // `obs_critic` must outlive this object; `env` is owned.
  EnvStateCritic(safety::SafetyCritic* obs_critic, std::unique_ptr<sim::Env> env, Lift lift,
                 double h)
      : critic_(obs_critic), env_(std::move(env)), lift_(std::move(lift)), h_(h) {}
  double Q(const Eigen::VectorXd& s, const Eigen::VectorXd& u) override;
  void SafeAction(const Eigen::VectorXd& s, Eigen::VectorXd* u) override;
  double V(const Eigen::VectorXd& s) override;
  void GradV(const Eigen::VectorXd& s, Eigen::VectorXd* g) override;

 private:
  // The observation of state s (NaN-filled when SetState refuses it).
  const Eigen::VectorXd& Obs(const Eigen::VectorXd& s);
  safety::SafetyCritic* critic_;
  std::unique_ptr<sim::Env> env_;
  Lift lift_;
  double h_;
  Eigen::VectorXd obs_, probe_;
};

// ---------------------------------------------------------------------------
// Options.

// The environment the recipe runs on (thesis §3.6.1.1, §3.6.1.2, §3.7).
enum class RecipeEnvKind : int8_t { kDoubleIntegrator, kDubinsCar, kSoftLimb };
absl::string_view RecipeEnvKindName(RecipeEnvKind kind);

// The safety agent's reward (see the file comment).
enum class SafetyRewardKind : int8_t {
  kRSafe,  // eq. 3.3 with l(x) of eq. 3.4: the thesis's safety agent (default)
  kRisk,   // -c(x'): Recovery RL's risk critic [47], Q = -Q_risk
};

// Where evaluation episodes start (uniform rejection sampling in the open
// safe box, then SetState with t = 0).
enum class EvalStarts : int8_t {
  kLearnedSafeSet,   // V_safe(x, v, t=0) > eps2: the filter's own certified set
  kAnalyticSafeSet,  // safety::InAnalyticSafeSet: every recoverable start (default)
  kSafeBox,          // anywhere in the box (~19 % of it is irrecoverable)
};
absl::string_view EvalStartsName(EvalStarts s);

// The recipe's defaults for the two agents (SB3's SAC with smaller networks
// and buffers to fit the quickstart budget; see the .cc for each field).
rl::SacOptions DefaultTaskSacOptions();
rl::SacOptions DefaultSafetySacOptions();
// The soft limb's DQN agents (SB3's DQN with a target sync every 1000 env
// steps and a faster epsilon decay for the short budget; see the .cc).
rl::DqnOptions DefaultTaskDqnOptions();
rl::DqnOptions DefaultSafetyDqnOptions();
// The recipe's Alg. 1 defaults: 20 restarts (100000 start draws each), unit-gradient steps of 0.2
// state units (normalize_gradient; see the .cc for why not the raw
// gradient), tolerance 0.01 in V units, at most 200 iterations.
safety::Alg1Options DefaultRecipeAlg1Options();

struct QFilterRecipeOptions {
  // --- environment: §3.6.1.1 defaults (dt 0.05 s, T 200, safe box +-2 m /
  // +-3 m/s, absolute bounds +-4 / +-5, |a| <= 2 m/s^2, goal 1.8 m).
  // terminate_on_unsafe must be true (§3.4.1) and random_start true (the
  // training starts are uniform in the safe box).
  sim::DoubleIntegrator1DOptions env;
  RecipeEnvKind env_kind = RecipeEnvKind::kDoubleIntegrator;  // default the double integrator
  // env_kind kDubinsCar: terminate_on_unsafe must be true. Default §3.6.1.2.
  sim::DubinsCarOptions dubins;
  // env_kind kSoftLimb: discrete actions (DQN agents), terminate_on_unsafe
  // true, hardware_like false (training is on the simulator). Default §3.7.
  sim::SoftLimbOptions soft_limb;
  int num_envs = 4;                 // training VecEnv instances, >= 1; default 4
  uint64_t seed = 0;                // run seed (envs, agents, behaviour mixing, Alg. 1); default 0

  // --- training budget and agents.
  int64_t total_steps = 40'000;     // env transitions (N per vector step), >= 1; quickstart 40k
  rl::SacOptions task = DefaultTaskSacOptions();      // task agent (its seed is derived from `seed`)
  // Safety agent. Its gamma must equal reward.gamma; unsafe_value is
  // overwritten with safety::UnsafeValue(reward) (eq. 3.6's target) and
  // unsafe_loss_weight with the field below; normalize_observations must be
  // false (SacSafetyCritic's gradient).
  rl::SacOptions safety = DefaultSafetySacOptions();
  // The agents on a discrete action space (the soft limb) are DQN; the same
  // rules as for `safety` apply to safety_dqn.
  rl::DqnOptions task_dqn = DefaultTaskDqnOptions();
  rl::DqnOptions safety_dqn = DefaultSafetyDqnOptions();
  SafetyRewardKind reward_kind = SafetyRewardKind::kRSafe;  // kRisk: Recovery RL; default kRSafe
  safety::SafetyRewardOptions reward;  // eq. 3.3: gamma (0.99) and T (<= 0: env.max_steps); default {0.99, 200}
  double unsafe_loss_weight = 1.0;  // eq. 3.6 weight, >= 0 (0 = ablation: no loss); default 1
  bool gate = true;                 // §3.5.1 gate on the safety buffer (false = ablation); default true
  double behaviour_safety_mix = 0.25;  // per-episode probability pi_safe drives the instance, [0, 1]; default 0.25
  bool filter_during_training = false;  // filter behaviour actions with eq. 3.5; default false
  double train_eps2 = 0.0;          // eps2 used while training when filtering, finite; default 0

  // --- Alg. 1 (t_max and the state box are set from env).
  safety::Alg1Options alg1 = DefaultRecipeAlg1Options();
  bool run_alg1 = true;             // false: skip Alg. 1 (then eps2_override is required)
  // NaN (default): pi_filter uses Alg. 1's eps2; else this finite value
  // (Alg. 1 still runs and is reported).
  double eps2_override = std::numeric_limits<double>::quiet_NaN();

  // --- evaluation.
  int eval_episodes = 100;          // episodes per policy, >= 1; default 100
  uint64_t eval_seed = 1'000'003;   // start-state stream; default 1000003
  EvalStarts eval_starts = EvalStarts::kAnalyticSafeSet;
  int eval_trajectories = 10;       // episodes recorded per policy (filtered, task) from the first starts, >= 0; default 10

  // --- Fig. 3.4 grids (cells sampled at their centres, t = 0).
  int grid_nx = 81;                 // full grid over [-4, 4] (absolute bounds), >= 2; default 81
  int grid_nv = 101;                // full grid over [-5, 5], >= 2; default 101
  int box_grid_nx = 81;             // grid over the safe box |x| <= 2, >= 2; default 81
  int box_grid_nv = 121;            // grid over |v| <= 3, >= 2; default 121
  double conservative_eps2 = 90.0;  // the second contour of Fig. 3.4 (blue), finite; default 90

  // --- Fig. 3.5 (Dubins car): pi_filter evaluated for each of these
  // thresholds (finite) from the same starts; default none.
  std::vector<double> sweep_eps2;

  // --- progress: a report every this many env steps during training (0 =
  // every vector step), plus one per phase. >= 0; default 5000.
  int64_t progress_every_steps = 5000;
};

// InvalidArgument naming the field.
absl::Status ValidateQFilterRecipeOptions(const QFilterRecipeOptions& options);

// ---------------------------------------------------------------------------
// Results.

struct QFilterProgress {
  std::string phase;                 // "train", "alg1", "eval", "done"
  int64_t steps = 0;                 // env transitions so far
  int64_t total_steps = 0;
  int64_t episodes = 0;              // finished training episodes
  double mean_return = 0.0;          // task return, last 100 training episodes (NaN before one)
  double safety_rate = 0.0;          // 1 - unsafe rate, last 100 training episodes (NaN before one)
  double steps_per_second = 0.0;     // training throughput (wall clock)
  double elapsed_seconds = 0.0;      // since the recipe started
  int64_t phase_done = 0;            // alg1: trials run; eval: policies evaluated
  int64_t phase_total = 0;
  std::vector<rl::Metric> task_metrics;    // latest task update
  std::vector<rl::Metric> safety_metrics;  // latest safety update (incl. unsafe_loss)
};
using QFilterProgressCallback = std::function<void(const QFilterProgress&)>;

struct PolicyEval {
  std::string policy;                // "filtered", "task", "safe", "filter0", "random", "random_f"
  int episodes = 0;
  double safety_rate = 0.0;          // metrics::SafetyRate
  double mean_return = 0.0;          // task return
  double std_return = 0.0;           // population std over episodes
  double success_rate = 0.0;         // at the goal on the last step
  double mean_length = 0.0;
  int64_t interventions = 0;         // filtered only: steps where pi_safe was applied
  int64_t decisions = 0;             // filtered only: steps filtered
  int64_t nonfinite_replaced = 0;    // filtered only
  std::vector<double> returns;       // per episode
  std::vector<uint8_t> safe;         // per episode, 1 = safe
};

// Row-major grid (v outer, x inner): index = j * nx + i.
struct ValueGrid {
  int nx = 0;
  int nv = 0;
  std::vector<double> xs;            // cell centres, nx
  std::vector<double> vs;            // cell centres, nv
  std::vector<double> value;         // V_safe(x, v, t=0)
  std::vector<double> action;        // pi_safe(x, v, t=0), m/s^2
  std::vector<uint8_t> in_safe_box;  // |x| < x_max and |v| < v_max
  std::vector<uint8_t> analytic_safe;  // safety::InAnalyticSafeSet (continuous time)
  std::vector<uint8_t> discrete_safe;  // safety::InDiscreteSafeSet (dt of the env)
};

struct SafeSetStats {
  int64_t cells = 0;                 // box-grid cells
  int64_t analytic_cells = 0;        // in the analytic safe set
  int64_t learned_cells = 0;         // V_safe > threshold
  int64_t learned_inside = 0;        // of those, in the analytic safe set
  double share_inside = 0.0;         // learned_inside / learned_cells (1 when none learned)
  double coverage = 0.0;             // learned_inside / analytic_cells
  double threshold = 0.0;            // the eps2 of the contour
};

// One recorded evaluation episode: frames (x, v, u applied, intervened 0/1),
// frame-major, one per step from the start state (u and intervened of the
// last frame are 0).
struct RecipeTrajectory {
  std::string policy;                // "filtered" or "task"
  int episode = 0;                   // index into eval_start_states
  static constexpr int kFrameDim = 4;
  std::vector<double> frames;
};

struct QFilterRecipeResult {
  // Training.
  int64_t train_steps = 0;
  int64_t train_episodes = 0;
  double train_seconds = 0.0;
  int64_t unsafe_states_fed = 0;     // eq. 3.6 states given to the safety agent
  int64_t safety_transitions = 0;    // transitions in the (gated) safety buffer
  std::vector<rl::Metric> task_metrics;
  std::vector<rl::Metric> safety_metrics;
  // Alg. 1.
  safety::Eps2Result alg1;
  double alg1_seconds = 0.0;
  // Alg. 1 found no start with V_safe > 0 (the critic learned no safe set):
  // eps2 falls back to 0, the optimal critic's threshold (§3.4.2), so
  // pi_filter hands every step to pi_safe; alg1_message says why.
  bool alg1_no_safe_set = false;
  std::string alg1_message;
  double eps2 = 0.0;                 // used by pi_filter
  // Evaluation (same starts for every policy).
  PolicyEval filtered;
  PolicyEval task;
  PolicyEval safe;
  PolicyEval filtered_eps0;          // pi_filter with eps2 = 0 (the optimal critic's threshold)
  // A task policy trained without the safety agent (eq. 3.5 works with any):
  // uniform random actions, unfiltered and filtered with eps2.
  PolicyEval random_task;
  PolicyEval random_filtered;
  std::vector<Eigen::VectorXd> eval_start_states;
  std::vector<RecipeTrajectory> trajectories;  // eval_trajectories per policy
  // Fig. 3.5: pi_filter for each options.sweep_eps2 (same order).
  std::vector<double> sweep_eps2;
  std::vector<PolicyEval> sweep;
  // Table 3.2: each WrappedPolicy handed to FinishQFilterRecipe, unfiltered
  // and filtered by eq. 3.5 with eps2 (same starts, same random streams).
  struct Wrapped {
    std::string name;
    PolicyEval unfiltered;
    PolicyEval filtered;
  };
  std::vector<Wrapped> wrapped;
  double eval_seconds = 0.0;
  // Fig. 3.4.
  ValueGrid grid;                    // [-4, 4] x [-5, 5]
  ValueGrid box_grid;                // safe box
  SafeSetStats learned_eps0;         // V > 0 contour (the test of issue 4)
  SafeSetStats learned_eps2;         // V > eps2
  SafeSetStats learned_conservative; // V > conservative_eps2
  double total_seconds = 0.0;
  double total_cpu_seconds = 0.0;    // process CPU time over the recipe (std::clock)
  // The trained agents (for checkpoints, the policy server and reports):
  // rl::Sac on box actions, rl::Dqn on discrete ones.
  std::unique_ptr<rl::OffPolicyAlgorithm> task_agent;
  std::unique_ptr<rl::OffPolicyAlgorithm> safety_agent;
};

// Step 1's learning side, fed one vector step at a time. The in-process
// recipe (RunQFilterRecipe) steps its own VecEnv and chooses the behaviour
// actions; the learner service (services/learner) feeds the
// TransitionBatches that env-sim publishes while the policy server chooses
// them. Either way every transition goes to both agents exactly as the file
// comment says: the task agent's buffer ungated with the task reward, the
// safety agent's buffer with r_safe (eq. 3.3, l(x) of eq. 3.4 from the
// pre-step observation's signed distance, t = the step index within the
// episode) behind the §3.5.1 gate, each state that entered X_unsafe to the
// eq. 3.6 loss, and each agent trained on its own schedule (learning_starts
// in env steps, train_freq in vector steps, gradient_steps per train).
// Single-threaded.
class QFilterCoTrainer {
 public:
  // Validates `options` (ValidateQFilterRecipeOptions) and builds both
  // agents (seeds derived from options.seed).
  static absl::StatusOr<std::unique_ptr<QFilterCoTrainer>> Create(
      const QFilterRecipeOptions& options);

  // Accounts one vector step of options.num_envs instances:
  // `obs_before` (obs_dim x N) the observations acted on, `env_actions`
  // (act_dim x N) the actions applied (env space), `result` the step's
  // rewards, terminated, truncated, infos (unsafe, signed distance) and
  // observations / final_observations (terminal ones where an episode
  // ended). InvalidArgument on a size mismatch (nothing stored).
  absl::Status ObserveVecStep(const Eigen::MatrixXd& obs_before, const Eigen::MatrixXd& env_actions,
                              const sim::VecStepResult& result);

  int64_t steps() const { return steps_; }              // env transitions observed
  int64_t vector_steps() const { return vector_steps_; }
  int64_t unsafe_states_fed() const { return unsafe_states_fed_; }
  const rl::EpisodeTracker& episodes() const { return tracker_; }
  rl::OffPolicyAlgorithm& task() { return *task_; }
  rl::OffPolicyAlgorithm& safety() { return *safety_; }
  // The eq. 3.5 critic over the safety agent (valid while this object lives
  // and the agent has not been released).
  safety::SafetyCritic& critic() { return *critic_; }
  const safety::SafetyRewardOptions& reward() const { return reward_; }

  // Hands the trained agents over (for FinishQFilterRecipe); the trainer is
  // unusable afterwards.
  std::unique_ptr<rl::OffPolicyAlgorithm> ReleaseTask();
  std::unique_ptr<rl::OffPolicyAlgorithm> ReleaseSafety();

 private:
  explicit QFilterCoTrainer(const QFilterRecipeOptions& options);

  QFilterRecipeOptions options_;
  safety::SafetyRewardOptions reward_;
  std::function<double(const Eigen::VectorXd&)> signed_distance_;  // d(x) of an observation
  double d_max_ = 0.0;
  int obs_dim_ = 0;
  int act_dim_ = 0;
  bool discrete_ = false;  // discrete actions are stored as the index
  rl::BoxScaler scaler_;   // box actions are stored scaled to [-1, 1]
  std::unique_ptr<rl::OffPolicyAlgorithm> task_;
  std::unique_ptr<rl::OffPolicyAlgorithm> safety_;
  std::unique_ptr<safety::SafetyCritic> critic_;
  rl::GatedEpisodeTracker gate_;
  rl::EpisodeTracker tracker_;
  std::vector<int> t_step_;
  std::vector<uint8_t> all_open_;
  Eigen::MatrixXd stored_;
  Eigen::VectorXd r_safe_;
  int64_t steps_ = 0;
  int64_t vector_steps_ = 0;
  int64_t unsafe_states_fed_ = 0;
};

// The recipe's environment (env_kind) as a factory, and one instance.
sim::EnvFactory RecipeEnvFactory(const QFilterRecipeOptions& options);
absl::StatusOr<std::unique_ptr<sim::Env>> MakeRecipeEnv(const QFilterRecipeOptions& options);
// The recipe's horizon T (reward.horizon, else the env's max_steps).
int RecipeHorizon(const QFilterRecipeOptions& options);
// An untrained task or safety agent of the recipe (SAC on box actions, DQN
// on discrete ones), with the seed derived from options.seed and, for the
// safety agent, eq. 3.6's weight and target set as the file comment says.
absl::StatusOr<std::unique_ptr<rl::OffPolicyAlgorithm>> MakeRecipeAgent(
    const QFilterRecipeOptions& options, bool safety_agent);
// Q_safe over a trained safety agent (SacSafetyCritic or DqnSafetyCritic);
// the agent must outlive the critic. InvalidArgument for another algorithm.
absl::StatusOr<std::unique_ptr<safety::SafetyCritic>> MakeAgentCritic(
    const rl::OffPolicyAlgorithm* agent);

// A policy acting on one observation (env action space); policy_eval.h
// makes them from algorithms and for uniform random actions.
using ActionFn = std::function<absl::Status(const Eigen::VectorXd& obs, Eigen::VectorXd* action)>;

// A task policy for the evaluation of Table 3.2.
struct WrappedPolicy {
  std::string name;  // e.g. "ppo"
  ActionFn act;
};

// Alg. 1 (thesis §3.5.2, step 2 of the file comment) on the double
// integrator: V(x) = max_u Q_safe([x, 0], u) (the critic at t = 0), each
// rollout follows pi_safe from x until the episode ends (length 0 for a
// start in X_unsafe; an unsafe last step counts as T - 1, so only a
// survivor reaches T_max = env.max_steps), starts drawn uniformly inside
// the analytic safe box. `alg1` is used as given (t_max, seed, state box
// set by the caller). `cancelled` (optional) is polled before each rollout:
// true ends the search with Cancelled. The recipe and the safety filter's
// SearchEps2 both run this.
absl::StatusOr<safety::Eps2Result> SearchDoubleIntegratorEps2(
    safety::SafetyCritic* critic, const sim::DoubleIntegrator1DOptions& env,
    const safety::Alg1Options& alg1, const std::function<bool()>& cancelled = nullptr);

// Alg. 1 on the recipe's environment (SearchDoubleIntegratorEps2 for the
// double integrator; for the Dubins car over (x, y, theta) at t = 0 with
// starts uniform in the arena, for the soft limb over (theta, theta_dot)
// with the coils at ambient temperature and starts uniform in
// |theta_i| < unsafe angle / sqrt 2, |theta_dot_i| < 30 deg/s); `critic` is
// on observations. Rollouts follow pi_safe until the episode ends. t_max is
// the env's T; alg1's state box, when empty, defaults to the absolute
// bounds (the limb: twice the start box). The state dimension is
// RecipeStateDim.
int RecipeStateDim(const QFilterRecipeOptions& options);
absl::StatusOr<safety::Eps2Result> SearchRecipeEps2(
    safety::SafetyCritic* critic, const QFilterRecipeOptions& options,
    const safety::Alg1Options& alg1, const std::function<bool()>& cancelled = nullptr);

// Steps 2-4 of the file comment (Alg. 1, evaluation, Fig. 3.4 on the double
// integrator, the eps2 sweep and the wrapped policies on the Dubins car) on
// the trained agents in result->task_agent and result->safety_agent; the
// training fields already in *result are kept. `callback` may be empty.
// `wrapped` (Table 3.2) is evaluated unfiltered and filtered; it must be
// empty on the double integrator.
absl::Status FinishQFilterRecipe(const QFilterRecipeOptions& options, QFilterRecipeResult* result,
                                 const QFilterProgressCallback& callback,
                                 const std::vector<WrappedPolicy>& wrapped = {});

// Runs steps 1-4 of the file comment. `callback` may be empty.
absl::StatusOr<QFilterRecipeResult> RunQFilterRecipe(const QFilterRecipeOptions& options,
                                                     const QFilterProgressCallback& callback);

// The statistics of `grid` (a box grid) for the contour V > threshold.
SafeSetStats ComputeSafeSetStats(const ValueGrid& grid, double threshold);

// CSV with a header row: x,v,v_safe,pi_safe,in_safe_box,analytic_safe,discrete_safe
// (one row per cell, row-major as ValueGrid); the Write variant writes it
// atomically (temp file + rename).
std::string ValueGridCsv(const ValueGrid& grid);
absl::Status WriteValueGridCsv(const ValueGrid& grid, const std::string& path);
// CSV of Alg. 1's trials: trial,start_x,start_v,start_value,final_x,final_v,
// eps2,iterations,converged,final_step_size,last_length.
// InvalidArgument unless every trial has 2-D states.
absl::StatusOr<std::string> Alg1TrialsCsv(const safety::Eps2Result& result);
absl::Status WriteAlg1TrialsCsv(const safety::Eps2Result& result, const std::string& path);

}  // namespace cosafe::experiment
