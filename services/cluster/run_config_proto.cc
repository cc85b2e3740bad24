#include "services/cluster/run_config_proto.h"

namespace cosafe::services {

::cosafe::policy::v1::PolicyServerConfig ToPolicyServerConfig(const PolicyRunConfig& config) {
  ::cosafe::policy::v1::PolicyServerConfig out;
  out.set_run_id(config.run_id);
  *out.mutable_algorithm() = config.spec.algorithm();
  *out.mutable_environment() = config.spec.environment();
  out.set_primary_policy(config.primary_policy);
  out.set_secondary_policy(config.secondary_policy);
  out.set_secondary_episode_probability(config.secondary_episode_probability);
  out.set_deterministic(config.deterministic);
  out.set_random_steps(config.random_steps);
  out.set_seed(config.seed);
  *out.mutable_spec() = config.spec;
  return out;
}

::cosafe::safetyfilter::v1::SafetyFilterConfig ToSafetyFilterConfig(
    const SafetyFilterRunConfig& config) {
  ::cosafe::safetyfilter::v1::SafetyFilterConfig out;
  out.set_run_id(config.run_id);
  out.set_mode(config.mode);
  *out.mutable_environment() = config.spec.environment();
  out.set_eps2(config.eps2);
  if (config.mode == ::cosafe::experiment::v1::SAFETY_MODE_Q_FILTER) {
    // The pipeline's Q_safe is the recipe's safety critic: DQN on the soft
    // limb's discrete actions, SAC otherwise.
    const bool discrete =
        config.spec.environment().kind_case() ==
            ::cosafe::experiment::v1::Environment::kSoftLimb &&
        config.spec.environment().soft_limb().action_mode() !=
            ::cosafe::experiment::v1::SOFT_LIMB_ACTION_MODE_CONTINUOUS;
    out.set_critic_kind(discrete ? ::cosafe::experiment::v1::SAFETY_AGENT_KIND_DQN
                                 : ::cosafe::experiment::v1::SAFETY_AGENT_KIND_SAC);
  }
  *out.mutable_spec() = config.spec;
  out.set_seed(config.seed);
  return out;
}

::cosafe::envsim::v1::EnvSimConfig ToEnvSimConfig(const EnvSimRunConfig& config) {
  ::cosafe::envsim::v1::EnvSimConfig out;
  out.set_run_id(config.run_id);
  out.set_env_id(config.env_id);
  *out.mutable_environment() = config.spec.environment();
  out.set_num_envs(config.num_envs > 0
                       ? config.num_envs
                       : (config.spec.has_num_envs() ? config.spec.num_envs() : 1));
  out.set_seed(config.seed);
  out.set_max_steps(config.max_transitions);
  out.set_first_step(config.first_step);
  return out;
}

}  // namespace cosafe::services
