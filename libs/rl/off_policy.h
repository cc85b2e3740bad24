// Shared machinery of the off-policy algorithms (SAC, SAC-Lagrangian, TD3,
// DDPG, DQN): the collect-then-train Step of Stable-Baselines3's
// OffPolicyAlgorithm, the replay buffer, optional observation
// normalisation, the random streams, action scaling and checkpoint helpers.
//
// Step(ctx) (SB3 OffPolicyAlgorithm.learn / collect_rollouts):
//   repeat train_freq times (vector steps):
//     actions: uniform random while ctx.steps() < learning_starts, else the
//              algorithm's exploration policy (CollectActions);
//     ctx.StepEnv; store the N transitions (next_obs = final_observations
//     where an episode ended; truncation is not terminal); OnVecStep hook
//     (DQN's ε and target-network schedule).
//   then, if ctx.steps() > learning_starts: gradient_steps x (sample a batch
//   of batch_size, Update).
//
// Observation normalisation (optional, off by default as in SB3 where it is
// a VecNormalize wrapper): the running mean/std is updated with every vector
// step's pre-step observations; the buffer stores raw observations, and
// batches are normalised when sampled with the current statistics (SB3's
// VecNormalize + replay buffer behaviour). Act() normalises as well.
//
// Random streams, all derived from the algorithm's seed with
// core::DeriveSeed(seed, id): 1 network init, 2 minibatch sampling, 3
// exploration (random warm-up actions, Gaussian noise, ε-greedy, stochastic
// Act), 4 update noise (SAC's reparameterisation, TD3's target smoothing).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "libs/core/random.h"
#include "libs/nn/checkpoint.h"
#include "libs/nn/mlp.h"
#include "libs/nn/normalizer.h"
#include "libs/rl/algorithm.h"
#include "libs/rl/replay_buffer.h"
#include "libs/sim/space.h"

namespace cosafe::rl {

// The schedule fields every off-policy options struct has (each algorithm's
// options documents its own defaults).
struct OffPolicySchedule {
  int64_t buffer_size = 1'000'000;
  int64_t learning_starts = 100;
  int batch_size = 256;
  int train_freq = 1;
  int gradient_steps = 1;
  bool normalize_observations = false;
  uint64_t seed = 0;
};

// InvalidArgument naming the field.
absl::Status ValidateOffPolicySchedule(const OffPolicySchedule& s);

// Maps between a finite box [low, high] and [-1, 1]^d (SB3 scale_action /
// unscale_action).
class BoxScaler {
 public:
  BoxScaler() = default;
  explicit BoxScaler(const sim::Space& box);
  // env = low + (scaled + 1) / 2 (high - low), per column.
  void ToEnv(const Eigen::Ref<const Eigen::MatrixXf>& scaled, Eigen::MatrixXd* env) const;
  // scaled = 2 (env - low) / (high - low) - 1.
  void ToScaled(const Eigen::Ref<const Eigen::MatrixXd>& env, Eigen::MatrixXd* scaled) const;

 private:
  Eigen::VectorXd low_;
  Eigen::VectorXd half_range_;
};

// Writes [top; bottom] (rows) into `out` (pre-sized or resized on shape
// change). Allocation-free in steady state.
void StackRows(const Eigen::Ref<const Eigen::MatrixXf>& top,
               const Eigen::Ref<const Eigen::MatrixXf>& bottom, Eigen::MatrixXf* out);

// An MLP spec for the off-policy networks.
nn::MlpSpec MakeSpec(int in, const std::vector<int>& hidden, int out, nn::Activation hidden_act,
                     nn::Activation out_act = nn::Activation::kIdentity);

// InvalidArgument unless every width is >= 1 (and the list is non-empty).
absl::Status ValidateNetArch(absl::string_view field, const std::vector<int>& widths);

// InvalidArgument unless obs_space is a non-empty box and action_space a
// finite non-empty box with low < high (`algo` prefixes the message).
absl::Status ValidateContinuousSpaces(absl::string_view algo, const sim::Space& obs_space,
                                      const sim::Space& action_space);

class OffPolicyAlgorithm : public Algorithm {
 public:
  absl::Status BeginTraining(TrainContext& ctx) override;
  absl::Status Step(TrainContext& ctx) override;

  // One gradient step on a freshly sampled batch (FailedPrecondition when
  // the buffer is empty). Exposed for benchmarks and allocation tests.
  absl::Status TrainOnce();

  // Learning from experience collected elsewhere (the learner service: the
  // policy server acted with this algorithm's weights, env-sim stepped).
  // Accounts one vector step as Step() does after its env step: normaliser
  // update on `obs` (obs_dim x N, the observations acted on), storage with
  // the env-space `env_actions` converted to the stored form (box: scaled
  // to [-1, 1]; discrete: the index), the per-vector-step hook (DQN's
  // target sync and epsilon schedule), and every train_freq vector steps
  // gradient_steps updates once past learning_starts. `steps_done`: env
  // transitions including this step; `total_steps`: the budget (schedules).
  // InvalidArgument on a size mismatch (nothing stored).
  absl::Status ObserveVecStep(const Eigen::MatrixXd& obs, const Eigen::MatrixXd& env_actions,
                              const sim::VecStepResult& result, int64_t steps_done,
                              int64_t total_steps);
  // One gradient step on a given batch (already normalised if enabled).
  virtual absl::Status Update(const ReplayBatch& batch) = 0;
  // Eq. 3.6: stores states of X_unsafe (raw observations, obs_dim x N) for
  // the supervised unsafe-state loss of the safety agents that have one
  // (Sac, Dqn). FailedPrecondition here and wherever the loss is off.
  virtual absl::Status AddUnsafeStates(const Eigen::Ref<const Eigen::MatrixXd>& states) {
    (void)states;
    return absl::FailedPreconditionError(
        absl::StrCat(name(), ": no eq. 3.6 unsafe-state loss in this algorithm"));
  }
  // The per-vector-step schedule hook alone (DQN's target sync and epsilon;
  // a no-op for the actor-critics), for callers that store transitions and
  // call TrainOnce themselves (experiment::QFilterCoTrainer): `steps` env
  // transitions so far of `total_steps`, `num_envs` per vector step.
  void AdvanceSchedule(int64_t steps, int64_t total_steps, int num_envs) {
    OnVecStep(steps, total_steps, num_envs);
  }

  const ReplayBuffer& replay_buffer() const { return buffer_; }
  ReplayBuffer& mutable_replay_buffer() { return buffer_; }
  const OffPolicySchedule& schedule() const { return schedule_; }
  int64_t num_updates() const { return num_updates_; }
  const std::optional<nn::RunningMeanStd>& normalizer() const { return normalizer_; }
  const sim::Space& observation_space() const { return obs_space_; }
  const sim::Space& action_space() const { return act_space_; }

 protected:
  // Builds the buffer (action_dim = act_space.dim(); store_cost as given).
  OffPolicyAlgorithm(const sim::Space& obs_space, const sim::Space& act_space,
                     const OffPolicySchedule& schedule, bool store_cost);

  // The exploration actions for raw observations `obs` (obs_dim x N):
  // `env_actions` in the env action space, `stored` what the buffer keeps
  // (scaled [-1, 1] box actions, or the discrete index). `random` is true
  // during the learning_starts warm-up.
  virtual absl::Status CollectActions(TrainContext& ctx, const Eigen::MatrixXd& obs, bool random,
                                      Eigen::MatrixXd* env_actions, Eigen::MatrixXd* stored) = 0;
  // Called after each vector step (after the transitions were stored):
  // `steps` env transitions so far of `total_steps`, `num_envs` per step.
  virtual void OnVecStep(int64_t steps, int64_t total_steps, int num_envs) {
    (void)steps;
    (void)total_steps;
    (void)num_envs;
  }

  // Casts raw observations to float and normalises them if enabled.
  void PrepareObservations(const Eigen::MatrixXd& obs, Eigen::MatrixXf* out) const;
  // Uniform actions: box -> uniform in [-1, 1] (stored) and its env image;
  // discrete -> uniform index (both).
  void RandomActions(int n, Eigen::MatrixXd* env_actions, Eigen::MatrixXd* stored);

  // Normaliser into / out of a checkpoint (no-op when disabled).
  void SaveNormalizer(nn::ckpt_pb::Checkpoint* ckpt) const;
  absl::Status LoadNormalizer(const nn::ckpt_pb::Checkpoint& ckpt);

  sim::Space obs_space_;
  sim::Space act_space_;
  OffPolicySchedule schedule_;
  BoxScaler scaler_;  // box actions only
  ReplayBuffer buffer_;
  int64_t external_vec_steps_ = 0;  // ObserveVecStep calls
  std::optional<nn::RunningMeanStd> normalizer_;
  core::RandomStream init_rng_;
  core::RandomStream sample_rng_;
  core::RandomStream explore_rng_;
  core::RandomStream update_rng_;
  int64_t num_updates_ = 0;

 private:
  ReplayBatch batch_;
  Eigen::MatrixXd obs_before_;
  Eigen::MatrixXf obs_f_;
  Eigen::MatrixXd env_actions_;
  Eigen::MatrixXd stored_actions_;
};

}  // namespace cosafe::rl
