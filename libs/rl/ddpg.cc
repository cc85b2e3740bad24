#include "libs/rl/ddpg.h"

#include "libs/core/status.h"

namespace cosafe::rl {
namespace {

DeterministicActorCriticConfig ConfigOf(const DdpgOptions& o) {
  DeterministicActorCriticConfig c;
  c.learning_rate = o.learning_rate;
  c.tau = o.tau;
  c.gamma = o.gamma;
  c.net_arch = o.net_arch;
  c.activation = o.activation;
  c.n_critics = 1;
  c.policy_delay = 1;
  c.target_policy_noise = 0.0;
  c.target_noise_clip = 0.0;
  c.exploration_noise = o.exploration_noise;
  return c;
}

OffPolicySchedule ScheduleOf(const DdpgOptions& o) {
  return {o.buffer_size, o.learning_starts, o.batch_size, o.train_freq, o.gradient_steps,
          o.normalize_observations, o.seed};
}

}  // namespace

absl::Status ValidateDdpgOptions(const DdpgOptions& options) {
  COSAFE_RETURN_IF_ERROR(ValidateOffPolicySchedule(ScheduleOf(options)));
  return ValidateDeterministicActorCriticConfig(ConfigOf(options));
}

absl::StatusOr<std::unique_ptr<Ddpg>> Ddpg::Create(const sim::Space& obs_space,
                                                   const sim::Space& action_space,
                                                   const DdpgOptions& options) {
  COSAFE_RETURN_IF_ERROR(ValidateDdpgOptions(options));
  COSAFE_RETURN_IF_ERROR(ValidateContinuousSpaces("ddpg", obs_space, action_space));
  return std::unique_ptr<Ddpg>(new Ddpg(obs_space, action_space, options));
}

Ddpg::Ddpg(const sim::Space& obs_space, const sim::Space& action_space,
           const DdpgOptions& options)
    : DeterministicActorCritic(obs_space, action_space, ScheduleOf(options), ConfigOf(options)),
      options_(options) {}

}  // namespace cosafe::rl
