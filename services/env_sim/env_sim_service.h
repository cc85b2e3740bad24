// env-sim: steps a vectorised environment on behalf of a run and speaks the
// data flow of DESIGN.md over a transport::Bus:
//
//   publishes  ObservationBatch (QoS "batch")   step k: obs before acting
//   takes      ActionBatch      (QoS "command") the filtered action for step k
//   publishes  TransitionBatch  (QoS "batch")   one per vector step, to the learner
//
// Protocol (one worker thread, read-style subscriber):
//   Start: VecEnv::Create(factory, {num_envs, seed}), Reset, wait until the
//     observation topic has a matched subscriber, publish ObservationBatch
//     step 0 with episode_start all 1.
//   On the ActionBatch of (env_id, current step) with act_dim x num_envs:
//     VecEnv::Step, publish one TransitionBatch with
//       obs        the observation the action answered (pre-step),
//       action     the applied action (box actions clipped to the space, as
//                  the environment applies them),
//       reward, terminated, truncated, cost, unsafe, signed_distance,
//       next_obs   the terminal observation where an instance ended (then
//                  auto-reset), else the next observation,
//       intervened, policy_version  copied from the ActionBatch;
//     then ObservationBatch step+1 (episode_start = 1 where an instance
//     auto-reset).
//   ActionBatches of another step (stale, duplicated) are counted in
//   stale_actions; with wrong sizes, or refused by the environment (e.g. a
//   discrete index out of range) in rejected_actions; either way ignored
//   (the env does not move). Actions of another env_id never reach the
//   service (its subscription filters them: env-sims of one run share the
//   Action topic, and must not fill each other's queues).
//   With max_transitions > 0 the service stops publishing once that many env
//   transitions (num_envs per vector step) are done; WaitUntilDone then
//   returns OK.
// Back-pressure: both topics are reliable keep-all. A Transition publish
// that the learner's full queue refuses is retried until publish_timeout
// (the learner's flow control), then the service fails
// (WaitUntilDone returns DeadlineExceeded naming the topic). Observation
// publishes are retried the same way.
// Lost observations: if no valid ActionBatch for the current step arrives
// within resend_interval, the current ObservationBatch is published again
// (counted in resent_observations; the late answers to the first copy are
// then stale), so a policy server that joined late or restarted picks the
// run up again. Each further resend of the same step waits twice as long
// (up to 16 x resend_interval): an overloaded pipeline whose steps take
// longer than resend_interval must not be flooded with duplicates, each of
// which costs a policy inference and a filter decision.
// Determinism: for a seed and a sequence of actions the observations and
// transitions are bit for bit those of a VecEnv stepped directly.
// Threads: the worker owns the VecEnv; stats() reads atomics only.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "libs/sim/env.h"
#include "libs/sim/vec_env.h"
#include "libs/transport/bus.h"
#include "services/common/service.h"

namespace cosafe::services {

struct EnvSimOptions {
  std::string run_id;             // the run served; non-empty, <= transport::kMaxIdLength (required)
  uint32_t env_id = 0;            // this vector env's batch id within the run; default 0
  sim::EnvFactory factory;        // builds each instance (required)
  int num_envs = 1;               // instances N, >= 1; default 1
  uint64_t seed = 0;              // VecEnv seed (instance i: DeriveSeed(seed, i)); default 0
  // Env transitions (N per vector step) after which no observation is
  // published any more; 0 = unbounded; >= 0. Default 0.
  int64_t max_transitions = 0;
  // Vector step number of the first observation (a restarted env-sim
  // continues its run's step sequence); default 0.
  uint64_t first_step = 0;
  // How long a publish refused by back-pressure is retried before the
  // service fails; > 0. Default 30 s.
  absl::Duration publish_timeout = absl::Seconds(30);
  // No valid action for this long: publish the current observation again;
  // 0 = never; >= 0. Default 5 s.
  absl::Duration resend_interval = absl::Seconds(5);
  // Start waits up to this long until the Transition and Observation
  // publishers each match a subscriber (the learner; the policy server),
  // so that no transition is published before DDS discovery matched the
  // learner (a volatile topic drops samples nobody matched yet); none
  // matched in time is FailedPrecondition. 0 = no wait (one-run mode,
  // inproc); >= 0. Default 0; the gRPC host sets 5 s.
  absl::Duration match_timeout = absl::ZeroDuration();
  std::string observation_topic = std::string(transport::kObservationTopic);  // default cosafe_observation
  std::string action_topic = std::string(transport::kActionTopic);            // default cosafe_action
  std::string transition_topic = std::string(transport::kTransitionTopic);    // default cosafe_transition
};

// InvalidArgument naming the field.
absl::Status ValidateEnvSimOptions(const EnvSimOptions& options);

struct EnvSimStats {
  uint64_t vector_steps = 0;         // VecEnv::Step calls
  uint64_t transitions = 0;          // env transitions (N per vector step)
  uint64_t episodes = 0;             // episodes finished, over all instances
  uint64_t stale_actions = 0;        // ActionBatches of another step (ignored)
  uint64_t rejected_actions = 0;     // wrong sizes or refused by the env (ignored); other env_ids are filtered by the bus
  uint64_t publish_retries = 0;      // publishes refused by back-pressure and retried
  uint64_t resent_observations = 0;  // observation batches published again (resend_interval)
  uint64_t step = 0;                 // current vector step (the one awaiting its action)
};

class EnvSimService final : public Service {
 public:
  // Validates the options and creates the endpoints; the VecEnv is built by
  // Start. `bus` must outlive the service.
  static absl::StatusOr<std::unique_ptr<EnvSimService>> Create(transport::Bus* bus,
                                                               EnvSimOptions options);
  ~EnvSimService() override;

  std::string name() const override { return "env-sim"; }
  // Builds and resets the VecEnv (its errors are returned here), then starts
  // the worker, which publishes step 0.
  absl::Status Start() override;
  void Stop() override;

  // OK once max_transitions are done; the worker's error if it failed;
  // DeadlineExceeded if neither happened within `timeout` (also with
  // max_transitions = 0, until the worker fails).
  absl::Status WaitUntilDone(absl::Duration timeout);
  // The worker's outcome once it has ended (OK: max_transitions done;
  // Cancelled: stopped), nullopt while it runs or before Start.
  std::optional<absl::Status> Outcome() const;

  EnvSimStats stats() const;
  // Wall-clock time the worker has run: from Start to its end (to now while
  // it runs); zero before Start. The denominator of a steps-per-second rate.
  absl::Duration RunningTime() const;
  const EnvSimOptions& options() const { return options_; }
  // The topics served, for logs.
  std::string Describe() const;

 private:
  explicit EnvSimService(EnvSimOptions options);
  void Run();
  absl::Status RunLoop();
  absl::Status PublishObservation(const Eigen::MatrixXd& obs, const std::vector<uint8_t>& starts);
  void Finish(absl::Status status);

  EnvSimOptions options_;
  std::unique_ptr<transport::Publisher<transport::ObservationBatch>> obs_pub_;
  std::unique_ptr<transport::Publisher<transport::TransitionBatch>> transition_pub_;
  std::unique_ptr<transport::Subscriber<transport::ActionBatch>> action_sub_;
  std::unique_ptr<sim::VecEnv> env_;  // owned by the worker after Start
  Eigen::MatrixXd first_obs_;         // Reset's observations, handed to the worker

  std::atomic<bool> started_{false};
  std::atomic<bool> stop_{false};
  std::thread worker_;

  mutable std::mutex done_mu_;
  std::condition_variable done_cv_;
  bool finished_ = false;           // guarded by done_mu_
  absl::Status result_;             // guarded by done_mu_

  std::atomic<uint64_t> vector_steps_{0};
  std::atomic<uint64_t> transitions_{0};
  std::atomic<uint64_t> episodes_{0};
  std::atomic<uint64_t> stale_{0};
  std::atomic<uint64_t> rejected_{0};
  std::atomic<uint64_t> retries_{0};
  std::atomic<uint64_t> resent_{0};
  std::atomic<uint64_t> step_{0};
  std::atomic<int64_t> start_ns_{0};  // steady clock at Start; 0 before
  std::atomic<int64_t> end_ns_{0};    // steady clock when the worker ended; 0 before
};

}  // namespace cosafe::services
