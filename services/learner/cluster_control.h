// What the learner asks of the other services for one run.
//
// The configs are spec-level (the experiment's own messages plus a few
// knobs), so that the distributed implementation (issue 5) can send them
// over gRPC (cosafe.envsim.v1, cosafe.policy.v1, cosafe.safetyfilter.v1);
// the embedded implementation (services/embedded) converts them and builds
// the service objects on its in-process bus.
#pragma once

#include <cstdint>
#include <functional>
#include <string>

#include "absl/status/status.h"
#include "proto/cosafe/experiment/v1/experiment.pb.h"

namespace cosafe::services {

struct PolicyRunConfig {
  std::string run_id;
  ::cosafe::experiment::v1::ExperimentSpec spec;  // the run's experiment (policies' shapes)
  uint64_t seed = 0;                              // run seed (exploration streams derive from it)
  std::string primary_policy = "task";            // answers every instance by default
  std::string secondary_policy;                   // optional per-episode alternative; "" = none
  double secondary_episode_probability = 0.0;     // per instance and episode, [0, 1]; default 0
  bool deterministic = false;                     // policy mode (evaluation) vs sample (training)
  int64_t random_steps = 0;                       // uniform random answers for the first N env steps
};

struct SafetyFilterRunConfig {
  std::string run_id;
  ::cosafe::experiment::v1::ExperimentSpec spec;
  uint64_t seed = 0;
  ::cosafe::experiment::v1::SafetyMode mode = ::cosafe::experiment::v1::SAFETY_MODE_NONE;
  double eps2 = 0.0;                              // q_filter: eq. 3.5 threshold, finite
};

struct EnvSimRunConfig {
  std::string run_id;
  uint32_t env_id = 0;
  ::cosafe::experiment::v1::ExperimentSpec spec;  // environment and num_envs
  uint64_t seed = 0;                              // VecEnv seed
  int num_envs = 0;                               // instances of this env-sim; 0 = the spec's num_envs
  int64_t max_transitions = 0;                    // env transitions to run, >= 1
  uint64_t first_step = 0;                        // vector step of the first observation; default 0
  // Called once the env-sim is configured (its Transition publisher
  // exists) and before it starts stepping; an error aborts the start. The
  // learner waits here until its Transition subscription has matched the
  // new publisher: the env-sim's own match check can be satisfied by the
  // subscription of a learner process that died (DDS keeps it until its
  // lease expires), and a volatile topic would lose what the new learner
  // had not matched yet. Empty = no wait.
  std::function<absl::Status()> before_start;
};

// Counters of a run's services (zero where a service is not running).
struct RunServiceStats {
  uint64_t env_vector_steps = 0;
  uint64_t env_stale_actions = 0;
  uint64_t policy_answered = 0;
  uint64_t policy_swaps = 0;
  uint64_t filter_decisions = 0;
  uint64_t filter_interventions = 0;
  uint64_t filter_nonfinite_replaced = 0;
};

class ClusterControl {
 public:
  virtual ~ClusterControl() = default;
  // Start the run's services; the learner starts the policy server and the
  // safety filter before env-sim (whose first observation needs them).
  // InvalidArgument on a config the service refuses; AlreadyExists when the
  // run already has that service.
  virtual absl::Status StartPolicyServer(const PolicyRunConfig& config) = 0;
  virtual absl::Status StartSafetyFilter(const SafetyFilterRunConfig& config) = 0;
  virtual absl::Status StartEnvSim(const EnvSimRunConfig& config) = 0;
  // Fault recovery (issue 9): when env-sim `config.env_id` no longer has
  // the run (its process was restarted and came back idle), configures and
  // starts it again with `config` (the learner sets first_step to the next
  // step it expects from that env_id and max_transitions to what is left)
  // and returns true. False when the env-sim still has the run or cannot be
  // reached yet (the caller asks again later). Default: false (embedded:
  // the services live and die with the learner's process).
  virtual bool RecoverEnvSim(const EnvSimRunConfig& config) {
    (void)config;
    return false;
  }
  // Stops and removes every service of the run (idempotent).
  virtual void StopRun(const std::string& run_id) = 0;
  virtual RunServiceStats Stats(const std::string& run_id) = 0;
  // Env-sim processes a run's environment is split over (>= 1): the
  // learner starts env_id 0..count-1, each with its share of the instances,
  // and joins their transitions (transition_joiner.h).
  virtual int EnvSimCount() const { return 1; }
};

}  // namespace cosafe::services
