// policy-server: answers every ObservationBatch of a run with a
// NominalActionBatch computed by the run's current policy weights.
//
//   takes      ObservationBatch   (QoS "batch", worker thread)
//   takes      PolicyUpdate       (QoS "policy", loader thread; common/policy_loader.h)
//   publishes  NominalActionBatch (QoS "command")
//
// Weights. Each PolicyUpdate of the primary (or secondary) policy carries
// a framed checkpoint (nn::DecodeCheckpoint: magic, frame version, length
// and CRC-32 checked before parsing). The loader builds a fresh, untrained
// algorithm with `factory(policy)`, calls LoadCheckpoint, and publishes it
// with one atomic shared-pointer store; the worker picks the newest pointer
// up at the start of each batch, so every answer uses exactly one version
// of each policy and the worker never waits for a load. Versions not newer
// than the loaded one are ignored (stale_updates).
// Answer of one batch (one Act call per policy per batch):
//   1. Random warm-up (SB3's learning_starts): while fewer than random_steps
//      env transitions have been answered, the whole batch gets uniform
//      random actions over action_space (box: U[low, high) per element;
//      discrete: a uniform index), from the server's seeded stream.
//   2. Else, if the primary policy has not loaded yet, wait up to
//      policy_wait for it; still none: the batch is skipped (logged as
//      FailedPrecondition, counted in skipped_no_policy; the env-sim's
//      resend brings the observation back later).
//   3. Behaviour mix (the ch. 3 recipe): at each episode_start of instance i
//      (first sight of a step per env_id, so a re-sent batch draws nothing)
//      the instance's episode is assigned to the secondary policy with
//      probability secondary_episode_probability, drawn from the seeded
//      stream; secondary instances are answered by the secondary policy
//      once it has loaded (by the primary before).
//   4. Act(observations of the instances of each policy, deterministic);
//      box actions clipped to action_space. Non-finite outputs are passed on
//      (the safety filter replaces them; messages.h).
// The answer copies run_id, env_id, step and timestamp_ns of the
// observation; policy_version is the primary policy's version (0 for a
// warm-up batch answered before any weights arrived).
// Latency (stats): from taking the observation to publishing the answer,
// over the last 1024 batches.
// Control plane (the gRPC host, policy_server_grpc.h): LoadCheckpoint swaps
// a policy's weights exactly like a PolicyUpdate (same factory, same atomic
// store); PolicyUpdates and LoadCheckpoint calls are serialised, and each
// must carry a version newer than the slot's current one (an older
// PolicyUpdate after a LoadCheckpoint counts as stale). Infer acts on a
// private copy of the current weights (rebuilt from the slot's checkpoint
// when the version changes), so it never shares an algorithm with the
// worker thread and is not counted as an answered batch.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <unordered_map>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "libs/nn/checkpoint.h"
#include "libs/core/random.h"
#include "libs/rl/algorithm.h"
#include "libs/sim/space.h"
#include "libs/transport/bus.h"
#include "services/common/latency_ring.h"
#include "services/common/policy_loader.h"
#include "services/common/service.h"

namespace cosafe::services {

struct PolicyServerOptions {
  std::string run_id;  // the run served; non-empty (required)
  // Builds an untrained algorithm of the run's kind for the named policy
  // (LoadCheckpoint then loads the weights of a PolicyUpdate); required.
  using AlgorithmFactory =
      std::function<absl::StatusOr<std::unique_ptr<rl::Algorithm>>(const std::string& policy)>;
  AlgorithmFactory factory;
  std::string primary_policy = "task";  // PolicyUpdate.policy driving the answers; default "task"
  std::string secondary_policy;         // optional second policy ("" = none); default ""
  // Per instance and episode, probability that the episode is driven by the
  // secondary policy, in [0, 1] (> 0 needs secondary_policy); default 0.
  double secondary_episode_probability = 0.0;
  bool deterministic = false;  // Act mode (policy mode) instead of a sample; default false
  // Env transitions answered with uniform random actions first, >= 0; default 0.
  int64_t random_steps = 0;
  sim::Space action_space;  // the env's action space (required: random actions, sizes, clipping)
  uint64_t seed = 0;        // seed of the random-action and behaviour-mix streams; default 0
  // Longest wait for the primary policy's first weights, >= 0; default 10 s.
  absl::Duration policy_wait = absl::Seconds(10);
  // How long a refused (back-pressure) answer is retried, > 0; default 30 s.
  absl::Duration publish_timeout = absl::Seconds(30);
  std::string observation_topic = std::string(transport::kObservationTopic);
  std::string nominal_action_topic = std::string(transport::kNominalActionTopic);
  std::string policy_update_topic = std::string(transport::kPolicyUpdateTopic);
};

// InvalidArgument naming the field.
absl::Status ValidatePolicyServerOptions(const PolicyServerOptions& options);

struct PolicyServerStats {
  uint64_t answered = 0;            // observation batches answered
  uint64_t answered_transitions = 0;  // env transitions answered (num_envs per batch)
  uint64_t random_answered = 0;     // of the batches, answered with random actions
  uint64_t secondary_columns = 0;   // instance actions computed by the secondary policy
  uint64_t skipped_no_policy = 0;   // batches skipped: no primary weights within policy_wait
  uint64_t act_errors = 0;          // batches skipped: Act failed or returned a wrong shape
  uint64_t swaps = 0;               // weights swapped in (both policies; PolicyUpdate and LoadCheckpoint)
  uint64_t stale_updates = 0;       // PolicyUpdates not newer than the loaded version (ignored)
  uint64_t failed_loads = 0;        // PolicyUpdates that did not parse or load
  uint64_t primary_version = 0;     // loaded version of the primary policy (0 = none)
  uint64_t secondary_version = 0;   // loaded version of the secondary policy (0 = none)
  uint64_t publish_retries = 0;     // answers refused by back-pressure and retried
  double latency_p50_us = 0.0;      // take -> publish, microseconds, last 1024 batches
  double latency_p99_us = 0.0;
};

class PolicyServerService final : public Service {
 public:
  static absl::StatusOr<std::unique_ptr<PolicyServerService>> Create(transport::Bus* bus,
                                                                     PolicyServerOptions options);
  ~PolicyServerService() override;

  std::string name() const override { return "policy-server"; }
  absl::Status Start() override;
  void Stop() override;

  PolicyServerStats stats() const;
  const PolicyServerOptions& options() const { return options_; }

  // The loaded version of `policy` (0 = no weights yet, also for a policy
  // the server does not hold). Thread-safe.
  uint64_t version(const std::string& policy) const;

  // Swaps `policy`'s weights for the framed checkpoint `bytes` (as a
  // PolicyUpdate of that version would). version 0 = current + 1. NotFound
  // for a policy that is neither primary nor secondary; DataLoss for a
  // corrupt frame; InvalidArgument when the networks do not fit the
  // policy; FailedPrecondition when `version` is not newer than the
  // current one. Returns the version now loaded. Thread-safe.
  absl::StatusOr<uint64_t> LoadCheckpoint(const std::string& policy, absl::string_view bytes,
                                          uint64_t version);

  struct InferResult {
    Eigen::MatrixXd actions;  // act_dim x B, box actions clipped to action_space
    uint64_t version = 0;     // version of the weights used
  };
  // Actions of `policy` ("" = the primary) for `observations` (obs_dim x
  // B, finite; the caller checks sizes). NotFound for an unknown policy,
  // FailedPrecondition before the policy's first weights. Not counted in
  // stats. Thread-safe (calls are serialised among themselves).
  absl::StatusOr<InferResult> Infer(const std::string& policy, const Eigen::MatrixXd& observations,
                                    bool deterministic);
  std::string Describe() const;

 private:
  // One loaded policy version; used by the worker thread only once stored.
  struct PolicySlot {
    std::unique_ptr<rl::Algorithm> algorithm;
    uint64_t version = 0;
    std::shared_ptr<const nn::ckpt_pb::Checkpoint> checkpoint;  // what `algorithm` loaded
  };
  // Per env_id bookkeeping of the behaviour mix.
  struct EnvState {
    bool seen = false;
    uint64_t last_step = 0;
    std::vector<uint8_t> secondary;  // per instance: this episode is the secondary's
  };

  explicit PolicyServerService(PolicyServerOptions options);
  absl::Status LoadPolicy(const transport::PolicyUpdate& update,
                          std::atomic<std::shared_ptr<PolicySlot>>* slot);
  // The slot of `policy`, or null when the server does not hold it.
  std::atomic<std::shared_ptr<PolicySlot>>* SlotOf(const std::string& policy);
  // Builds a fresh algorithm of `policy` holding `ckpt`'s weights.
  absl::StatusOr<std::shared_ptr<PolicySlot>> BuildSlot(
      const std::string& policy, std::shared_ptr<const nn::ckpt_pb::Checkpoint> ckpt);
  // Stores `next` into `slot` when next->version is newer (load_mu_ held).
  absl::Status SwapIn(std::atomic<std::shared_ptr<PolicySlot>>* slot,
                      std::shared_ptr<PolicySlot> next);
  void Run();
  // Answers one batch; an error is fatal only when Cancelled (stopping).
  absl::Status Answer(const transport::ObservationBatch& obs);
  void RandomActions(int num_envs, Eigen::MatrixXd* actions);
  absl::Status ActColumns(PolicySlot& slot, const Eigen::MatrixXd& obs,
                          const std::vector<int>& columns, Eigen::MatrixXd* out);

  PolicyServerOptions options_;
  std::unique_ptr<transport::Subscriber<transport::ObservationBatch>> obs_sub_;
  std::unique_ptr<transport::Publisher<transport::NominalActionBatch>> nominal_pub_;
  std::unique_ptr<PolicyLoader> loader_;
  std::atomic<std::shared_ptr<PolicySlot>> primary_;
  std::atomic<std::shared_ptr<PolicySlot>> secondary_;
  std::mutex first_mu_;               // only for the first-weights wait
  std::condition_variable first_cv_;
  std::mutex load_mu_;                // serialises the version check + store of every swap
  std::mutex infer_mu_;               // Infer calls and their private algorithms
  struct InferCopy {
    std::unique_ptr<rl::Algorithm> algorithm;
    uint64_t version = 0;
  };
  std::map<std::string, InferCopy> infer_copies_;  // guarded by infer_mu_

  // Worker-thread state.
  core::RandomStream random_stream_;
  core::RandomStream mix_stream_;
  std::unordered_map<uint32_t, EnvState> envs_;
  std::vector<int> primary_cols_, secondary_cols_;
  Eigen::MatrixXd gather_obs_, gather_act_, act_scratch_;

  std::atomic<bool> started_{false};
  std::atomic<bool> stop_{false};
  std::thread worker_;

  std::atomic<uint64_t> answered_{0};
  std::atomic<uint64_t> answered_transitions_{0};
  std::atomic<uint64_t> random_answered_{0};
  std::atomic<uint64_t> secondary_columns_{0};
  std::atomic<uint64_t> skipped_{0};
  std::atomic<uint64_t> act_errors_{0};
  std::atomic<uint64_t> retries_{0};
  std::atomic<uint64_t> checkpoint_swaps_{0};  // LoadCheckpoint calls that swapped
  std::atomic<uint64_t> late_stale_{0};        // PolicyUpdates older than a LoadCheckpoint
  LatencyRing<1024> latency_;
};

}  // namespace cosafe::services
