// The learner's per-run service configs (services/learner/cluster_control.h)
// as the control-plane messages of the services they configure
// (cosafe.policy.v1, cosafe.safetyfilter.v1, cosafe.envsim.v1). The remote
// cluster sends these over gRPC; the embedded cluster builds its services
// from the same messages, so both modes configure a run identically.
#pragma once

#include "proto/cosafe/envsim/v1/envsim_service.pb.h"
#include "proto/cosafe/policy/v1/policy_service.pb.h"
#include "proto/cosafe/safetyfilter/v1/safetyfilter_service.pb.h"
#include "services/learner/cluster_control.h"

namespace cosafe::services {

// The spec travels whole (PolicyServerConfig.spec), with its algorithm and
// environment copied into the message's own fields.
::cosafe::policy::v1::PolicyServerConfig ToPolicyServerConfig(const PolicyRunConfig& config);
// SafetyFilterConfig.spec/seed carry the run; eps2 and mode as given.
::cosafe::safetyfilter::v1::SafetyFilterConfig ToSafetyFilterConfig(
    const SafetyFilterRunConfig& config);
// num_envs: config.num_envs when > 0, else the spec's num_envs (default 1);
// max_steps = max_transitions.
::cosafe::envsim::v1::EnvSimConfig ToEnvSimConfig(const EnvSimRunConfig& config);

}  // namespace cosafe::services
