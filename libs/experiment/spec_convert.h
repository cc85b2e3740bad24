// Conversion of an ExperimentSpec into the libraries' options structs.
//
// Every converter starts from the options struct's own defaults (the
// documented defaults of experiment.proto), overrides the fields the spec
// sets, and validates the result with the library's own check (the
// environment's Create, the algorithm's Validate*Options), returning its
// InvalidArgument prefixed with the spec path. They do not run
// ValidateSpec (spec_validate.h); a runner validates first.
//
// Converted now: the four environments (and an EnvFactory), PPO, SAC, DQN,
// TD3, DDPG, SAC-Lagrangian, the safety agent (SAC/DQN), r_safe's options,
// the ego CBF-QP, the decay-rate estimator, the trainer and evaluation
// options, and the eps2 setting. Not yet (no library counterpart):
// Recovery RL and the estimated-alpha source of the multi-agent world
// (Unimplemented).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/rl/ddpg.h"
#include "libs/rl/dqn.h"
#include "libs/rl/evaluate.h"
#include "libs/rl/ppo.h"
#include "libs/rl/sac.h"
#include "libs/rl/sac_lagrangian.h"
#include "libs/rl/td3.h"
#include "libs/rl/trainer.h"
#include "libs/safety/cbf_qp_filter.h"
#include "libs/safety/decay_rate_estimator.h"
#include "libs/safety/q_filter.h"
#include "libs/safety/safety_reward.h"
#include "libs/sim/double_integrator_1d.h"
#include "libs/sim/dubins_car.h"
#include "libs/sim/env.h"
#include "libs/sim/multi_agent_world.h"
#include "libs/sim/soft_limb.h"
#include "proto/cosafe/experiment/v1/experiment.pb.h"

namespace cosafe::experiment {


// ---- environments ----------------------------------------------------------

absl::StatusOr<sim::DoubleIntegrator1DOptions> ToDoubleIntegratorOptions(
    const v1::DoubleIntegratorEnv& env);
absl::StatusOr<sim::DubinsCarOptions> ToDubinsCarOptions(const v1::DubinsCarEnv& env);
absl::StatusOr<sim::SoftLimbOptions> ToSoftLimbOptions(const v1::SoftLimbEnv& env);
// `stage` (optional) overrides lambda_progress / use_safety_rewards.
// alpha_source estimated: sim::AlphaSource::kEstimated with the world's
// estimator defaults under the set alpha_estimator fields.
absl::StatusOr<sim::MultiAgentWorldOptions> ToMultiAgentOptions(
    const v1::MultiAgentEnv& env, const v1::CurriculumStage* stage = nullptr);

// A factory creating fresh instances of the chosen environment (options
// converted and validated once, here). InvalidArgument when no environment
// is chosen.
absl::StatusOr<sim::EnvFactory> MakeEnvFactory(const v1::Environment& env,
                                               const v1::CurriculumStage* stage = nullptr);

// The environment evaluation episodes run in: `env` with its training-only
// fields cleared (dubins_car.train_random_start).
v1::Environment EvaluationEnvironment(const v1::Environment& env);

// Facts about the chosen environment, from the spec alone (no Create).
struct EnvFacts {
  std::string key;               // "double_integrator", ...; "" when none is chosen
  int max_steps = 0;             // episode length T
  bool discrete_actions = false; // the action space is Discrete(n)
};
EnvFacts DescribeEnvironment(const v1::Environment& env);

// ---- algorithms ------------------------------------------------------------

absl::StatusOr<rl::PpoOptions> ToPpoOptions(const v1::PpoHyperparameters& hp, uint64_t seed,
                                            int num_envs);
absl::StatusOr<rl::SacOptions> ToSacOptions(const v1::SacHyperparameters& hp, uint64_t seed);
absl::StatusOr<rl::DqnOptions> ToDqnOptions(const v1::DqnHyperparameters& hp, uint64_t seed);
absl::StatusOr<rl::Td3Options> ToTd3Options(const v1::Td3Hyperparameters& hp, uint64_t seed);
absl::StatusOr<rl::DdpgOptions> ToDdpgOptions(const v1::DdpgHyperparameters& hp, uint64_t seed);
// episode_length defaults to `env_max_steps`.
absl::StatusOr<rl::SacLagrangianOptions> ToSacLagrangianOptions(
    const v1::SacLagrangianHyperparameters& hp, uint64_t seed, int env_max_steps);

// ---- safety ----------------------------------------------------------------

// The safety agent's options: its hyperparameters with gamma = q_filter.gamma
// (default 0.99). InvalidArgument when the agent is not of that kind.
absl::StatusOr<rl::SacOptions> ToSafetySacOptions(const v1::QFilter& q_filter, uint64_t seed);
absl::StatusOr<rl::DqnOptions> ToSafetyDqnOptions(const v1::QFilter& q_filter, uint64_t seed);
// r_safe (eq. 3.3): gamma and horizon T (default: the environment's max_steps).
absl::StatusOr<safety::SafetyRewardOptions> ToSafetyRewardOptions(const v1::QFilter& q_filter,
                                                                  const v1::Environment& env);

// Resolved q_filter knobs with defaults applied.
struct QFilterSettings {
  double gamma = 0.99;
  int horizon = 0;
  bool gate = true;
  double unsafe_loss_weight = 1.0;
  bool filter_during_training = false;
};
absl::StatusOr<QFilterSettings> ToQFilterSettings(const v1::QFilter& q_filter,
                                                  const v1::Environment& env);

// eps2: fixed, or searched with Alg. 1 (the default when eps2 is unset).
struct Eps2Setting {
  bool search = true;
  double fixed = 0.0;         // when !search
  safety::Alg1Options alg1;   // when search: t_max = the environment's max_steps
};
// `seed` becomes alg1.seed. The state box of Alg1Options is left empty (the
// runner knows the environment's safe box).
absl::StatusOr<Eps2Setting> ToEps2Setting(const v1::Eps2& eps2, const v1::Environment& env,
                                          uint64_t seed);

// The ego's CBF-QP for the multi-agent world (dt, a_max from the environment).
absl::StatusOr<safety::CbfQpFilterOptions> ToCbfQpFilterOptions(const v1::CbfQpFilter& filter,
                                                                const v1::MultiAgentEnv& env);
absl::StatusOr<safety::DecayRateEstimatorOptions> ToDecayRateEstimatorOptions(
    const v1::AlphaEstimator& estimator);

// ---- budget and evaluation -------------------------------------------------

// The run seeds (seeds, or [0]).
std::vector<uint64_t> RunSeeds(const v1::ExperimentSpec& spec);
// Stages of the run: budget.stages, or one stage of budget.total_steps
// (default 100000) named "train".
std::vector<v1::CurriculumStage> Stages(const v1::ExperimentSpec& spec);
// Trainer options of stage `stage` (0-based; evaluation cadence and episodes
// from the spec; eval_seed = the first evaluation seed or `run_seed`).
absl::StatusOr<rl::TrainerOptions> ToTrainerOptions(const v1::ExperimentSpec& spec, int stage,
                                                    uint64_t run_seed);
// Final-evaluation options for one evaluation seed stream.
absl::StatusOr<rl::EvalOptions> ToEvalOptions(const v1::ExperimentSpec& spec, uint64_t eval_seed);

// The options structs with the spec's fields applied over their defaults,
// unvalidated (spec_validate.h checks relations on them).
namespace internal {
sim::DoubleIntegrator1DOptions FillDoubleIntegrator(const v1::DoubleIntegratorEnv& env);
sim::DubinsCarOptions FillDubinsCar(const v1::DubinsCarEnv& env);
sim::SoftLimbOptions FillSoftLimb(const v1::SoftLimbEnv& env);
// alpha_source is always kKnown here.
sim::MultiAgentWorldOptions FillMultiAgent(const v1::MultiAgentEnv& env,
                                           const v1::CurriculumStage* stage);
// The spec's set fields applied over `base` (recipes with their own defaults).
rl::SacOptions FillSacOver(const v1::SacHyperparameters& hp, uint64_t seed, rl::SacOptions base);
rl::DqnOptions FillDqnOver(const v1::DqnHyperparameters& hp, uint64_t seed, rl::DqnOptions base);
safety::Alg1Options FillAlg1Over(const v1::Alg1Search& alg1, safety::Alg1Options base);
}  // namespace internal

}  // namespace cosafe::experiment
