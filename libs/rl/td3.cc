#include "libs/rl/td3.h"

#include "libs/core/status.h"

namespace cosafe::rl {
namespace {

DeterministicActorCriticConfig ConfigOf(const Td3Options& o) {
  DeterministicActorCriticConfig c;
  c.learning_rate = o.learning_rate;
  c.tau = o.tau;
  c.gamma = o.gamma;
  c.net_arch = o.net_arch;
  c.activation = o.activation;
  c.n_critics = o.n_critics;
  c.policy_delay = o.policy_delay;
  c.target_policy_noise = o.target_policy_noise;
  c.target_noise_clip = o.target_noise_clip;
  c.exploration_noise = o.exploration_noise;
  return c;
}

OffPolicySchedule ScheduleOf(const Td3Options& o) {
  return {o.buffer_size, o.learning_starts, o.batch_size, o.train_freq, o.gradient_steps,
          o.normalize_observations, o.seed};
}

}  // namespace

absl::Status ValidateTd3Options(const Td3Options& options) {
  COSAFE_RETURN_IF_ERROR(ValidateOffPolicySchedule(ScheduleOf(options)));
  return ValidateDeterministicActorCriticConfig(ConfigOf(options));
}

absl::StatusOr<std::unique_ptr<Td3>> Td3::Create(const sim::Space& obs_space,
                                                 const sim::Space& action_space,
                                                 const Td3Options& options) {
  COSAFE_RETURN_IF_ERROR(ValidateTd3Options(options));
  COSAFE_RETURN_IF_ERROR(ValidateContinuousSpaces("td3", obs_space, action_space));
  return std::unique_ptr<Td3>(new Td3(obs_space, action_space, options));
}

Td3::Td3(const sim::Space& obs_space, const sim::Space& action_space, const Td3Options& options)
    : DeterministicActorCritic(obs_space, action_space, ScheduleOf(options), ConfigOf(options)),
      options_(options) {}

}  // namespace cosafe::rl
