// The env-sim's options from its gRPC configuration (EnvSimConfig of
// proto/cosafe/envsim/v1/envsim_service.proto), the same conversion the
// embedded cluster applies to a run's spec, so that embedded and
// distributed runs step identical environments.
//
//   run_id, env_id          -> EnvSimOptions.run_id, env_id
//   environment             -> factory (experiment::MakeEnvFactory), after
//                              the spec's own environment checks
//   num_envs (1..1024)      -> num_envs; default 1 when unset
//   seed                    -> seed
//   max_steps (>= 0)        -> max_transitions (0 = until Stop)
//   action_timeout_ms (>=1) -> resend_interval; default 1000 ms when unset
//   (always)                -> match_timeout = kHostedMatchTimeout
#pragma once

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "proto/cosafe/envsim/v1/envsim_service.pb.h"
#include "services/env_sim/env_sim_service.h"

namespace cosafe::services {

// Largest EnvSimConfig.num_envs accepted (the proto's range).
inline constexpr int kMaxEnvSimInstances = 1024;
// EnvSimOptions.match_timeout of a configured sim: Start waits this long
// for the learner's and the policy server's subscriptions to match.
inline constexpr absl::Duration kHostedMatchTimeout = absl::Seconds(5);
// EnvSimConfig.action_timeout_ms when unset, ms.
inline constexpr int kDefaultActionTimeoutMs = 1000;

// InvalidArgument naming the EnvSimConfig field (e.g. "EnvSimConfig.run_id is
// empty", "EnvSimConfig.environment.double_integrator.dt: must be > 0, got
// -1"); otherwise options that pass ValidateEnvSimOptions.
absl::StatusOr<EnvSimOptions> EnvSimOptionsFromConfig(const cosafe::envsim::v1::EnvSimConfig& config);

}  // namespace cosafe::services
