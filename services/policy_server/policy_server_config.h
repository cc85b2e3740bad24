// The policy server's per-run options from its control-plane config
// (cosafe.policy.v1.PolicyServerConfig, proto/cosafe/policy/v1/
// policy_service.proto), built exactly as the embedded cluster builds them
// from a PolicyRunConfig (services/embedded/embedded_cluster.cc), so that a
// run behaves the same embedded and distributed:
//   - spec set: the Q-filter recipe ("task" and "safety" SAC agents,
//     MakeQFilterPolicyFactory) when IsQFilterRecipeSpec, else the task
//     algorithm (MakeTaskPolicyFactory) of the spec;
//   - spec unset: a spec made of `algorithm` and `environment` alone, and
//     the task algorithm;
//   - action space from the spec's environment; the random streams seeded
//     with DeriveSeed(seed, kPolicyServerSeedStream).
#pragma once

#include <cstdint>

#include "absl/status/statusor.h"
#include "proto/cosafe/experiment/v1/experiment.pb.h"
#include "proto/cosafe/policy/v1/policy_service.pb.h"
#include "services/policy_server/policy_server_service.h"

namespace cosafe::services {

// Seed stream of the policy server's random-action and behaviour-mix
// streams within a run (the embedded cluster's kPolicyServerStream).
inline constexpr uint64_t kPolicyServerSeedStream = 21;

// The experiment the run's policies are built from: `spec` when set (after
// checking that `algorithm` / `environment` are unset or equal to the
// spec's), else one made of `algorithm` and `environment`.
// InvalidArgument naming the field ("PolicyServerConfig.algorithm differs
// from PolicyServerConfig.spec.algorithm").
absl::StatusOr<::cosafe::experiment::v1::ExperimentSpec> PolicyServerSpecFromConfig(
    const ::cosafe::policy::v1::PolicyServerConfig& config);

// Every field validated (InvalidArgument naming it, e.g.
// "PolicyServerConfig.run_id is empty"; non-finite numbers rejected); the
// result passes ValidatePolicyServerOptions. Builds the environment once
// (for the action space) but no algorithm.
absl::StatusOr<PolicyServerOptions> PolicyServerOptionsFromConfig(
    const ::cosafe::policy::v1::PolicyServerConfig& config);

}  // namespace cosafe::services
