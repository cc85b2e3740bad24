// The learner: the orchestrator of a run (DESIGN.md). Submit() validates an
// experiment and creates its runs (one per seed) in the metrics store;
// nothing is created or written when the spec is invalid. A worker thread
// executes the runs one after another:
//
//   1. configures the run's policy server, safety filter and env-sim
//      through ClusterControl and publishes the initial weights
//      (PolicyUpdate, transient-local: a late policy server still gets them);
//   2. consumes the TransitionBatches env-sim publishes, feeds the
//      algorithm's buffers and trains it, and publishes new weights every
//      policy_sync_every vector steps (the policy server answers with the
//      newest version it has: an actor/learner split as in distributed RL,
//      with a lag bounded by the transition queue);
//   3. logs training metrics and episodes to the metrics store (async);
//   4. stops the run's services and evaluates at the end; stores the
//      evaluation metrics, episodes, trajectories, artifacts (value grids,
//      Alg. 1 trials, checkpoints) and the final status.
//
// Two kinds of runs go through the pipeline:
//  * the Q-learning safety filter recipe (q_filter_spec.h): the task and
//    safety agents (SAC, or DQN on the soft limb) are co-trained by
//    experiment::QFilterCoTrainer from the pipeline's transitions; the
//    policy server drives each episode with the task policy or, with the
//    recipe's behaviour mix, the safety policy; Alg. 1, the evaluation, the
//    eps2 sweep (Fig. 3.5) and Fig. 3.4 are experiment::FinishQFilterRecipe.
//    Recovery RL (Table 3.1) is this recipe with the risk reward. Table
//    3.2's evaluation.wrap policies are trained here, in-process and
//    without the safety agent (experiment::TrainUnfilteredPolicy), before
//    the evaluation wraps them; on the soft limb the diamond sequence and
//    the hardware-like trials follow (limb_evaluation.h);
//  * any off-policy task algorithm (SAC, TD3, DDPG, DQN, SAC-Lagrangian) on
//    any environment with safety mode none and one training stage: the
//    algorithm learns through OffPolicyAlgorithm::ObserveVecStep (with
//    algorithm.unsafe_penalty added to its reward on the step that enters
//    X_unsafe: Table 3.1's Reward Penalty), the policy server explores with
//    its weights (uniform random for the algorithm's learning_starts), and
//    rl::Evaluate runs the final deterministic evaluation (eval/task/<stat>)
//    in the evaluation environment (spec_convert.h EvaluationEnvironment).
// Other experiments (PPO, which needs the behaviour policy's log-probs
// with each transition; a curriculum; cbf_qp or a q_filter that is not the
// recipe) are refused at Submit with Unimplemented naming what is missing.
//
// Metric keys written (step = env transitions):
//   train/mean_return, train/safety_rate, train/episodes,
//   train/steps_per_second, task/<m>, safety/<m> (agents' diagnostics),
//   eval/<policy>/<stat> (policy: filtered, task, safe, filter0, random,
//   random_f; stat: safety_rate, mean_return, std_return, success_rate,
//   mean_length, interventions, decisions), filter/eps2,
//   filter/conservative_eps2, alg1/eps2, alg1/trials, alg1/bracketed,
//   alg1/no_safe_set, safe_set/<eps0|eps2|conservative>/<share_inside|
//   coverage|cells> (double integrator), sweep/<k>/<eps2|mean_return|
//   std_return|safety_rate|intervention_rate>, wrap/<policy>/<safety_rate|
//   mean_return|intervention_rate|unfiltered_safety_rate|
//   unfiltered_mean_return> (policy: co_trained and each wrapped kind),
//   limb/<unfiltered|filtered>/<max_theta_deg|time_outside_fraction|
//   time_until_unsafe_s|interventions>, limb/hw/<k>/<eps2|
//   mean_time_to_unsafe_s|min_time_to_unsafe_s|max_time_to_unsafe_s|
//   safety_rate|mean_interventions>, pipeline/<counter>, time/<phase>_seconds.
// Artifacts: value_grid.csv, value_grid_box.csv (double integrator),
// alg1_trials.csv, limb_value_grid.csv, fig_3_7.svg, fig_3_8.svg (soft limb),
// checkpoints/task.ckpt, checkpoints/safety.ckpt. Trajectories:
// eval/filtered/<k>, eval/task/<k> (frames obs[0], obs[1], u, intervened),
// limb/unfiltered, limb/filtered, limb/hw/<k> (experiment::kLimbFrameDim).
#pragma once

#include <atomic>
#include <deque>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "libs/store/metrics_store.h"
#include "libs/transport/bus.h"
#include "proto/cosafe/experiment/v1/experiment.pb.h"
#include "services/common/service.h"
#include "services/learner/cluster_control.h"
#include "services/metrics_store/metrics_client.h"

namespace cosafe::services {

struct LearnerOptions {
  absl::Duration transition_timeout = absl::Seconds(60);  // no transition this long: the run fails; default 60 s
  int64_t policy_sync_every = 8;       // vector steps between PolicyUpdates, >= 1; default 8
  int64_t metrics_every_steps = 1000;  // env steps between training metric logs, >= 1; default 1000
  int eval_trajectories = 10;          // evaluation trajectories stored per policy, >= 0; default 10
  // Tagged on every run it creates as tag "learner" (issue 9): a learner
  // restarted with the same id after a crash recognises its RUNNING runs
  // (DistributedLearner marks them FAILED with the reason). "" = no tag;
  // default "".
  std::string instance_id;
};

absl::Status ValidateLearnerOptions(const LearnerOptions& options);

// A run's progress (also the Experiments API's Watch stream, issue 5).
struct RunProgress {
  std::string run_id;
  std::string phase = "queued";   // queued, train, alg1, eval, done
  store::RunStatus status = store::RunStatus::kRunning;
  std::string message;            // the failure or cancellation reason
  int64_t steps = 0;              // env transitions trained on
  int64_t total_steps = 0;
  int64_t episodes = 0;           // finished training episodes
  double mean_return = std::numeric_limits<double>::quiet_NaN();  // last 100 training episodes (NaN before one)
  double safety_rate = std::numeric_limits<double>::quiet_NaN();  // 1 - unsafe rate of the last 100 (NaN before one)
  double steps_per_second = 0.0;  // training throughput (wall clock)
  double elapsed_seconds = 0.0;   // since the run started
  double eta_seconds = std::numeric_limits<double>::quiet_NaN();  // training time left at the current rate (NaN unknown)
  int64_t phase_done = 0;         // alg1: trials; eval: policies evaluated
  int64_t phase_total = 0;
};

using ProgressCallback = std::function<void(const RunProgress&)>;

class LearnerService final : public Service {
 public:
  // `bus`, `cluster` and `metrics` must outlive the service.
  static absl::StatusOr<std::unique_ptr<LearnerService>> Create(transport::Bus* bus,
                                                                ClusterControl* cluster,
                                                                MetricsClient* metrics,
                                                                LearnerOptions options = {});
  ~LearnerService() override;

  std::string name() const override { return "learner"; }
  absl::Status Start() override;
  // Cancels the running run (marked CANCELLED) and every queued one; joins.
  void Stop() override;

  // The checks Submit runs, without creating anything: ValidateSpec and the
  // conversion of every seed's run. Returns the env steps of one run.
  static absl::StatusOr<int64_t> CheckSpec(const ::cosafe::experiment::v1::ExperimentSpec& spec);

  // Validates `spec` (ValidateSpec and the conversion of every seed's run),
  // then creates one run per seed (spec_text stored verbatim as the run's
  // spec, with the flattened spec as params) and queues them. Returns the
  // run ids in seed order.
  absl::StatusOr<std::vector<std::string>> Submit(
      const ::cosafe::experiment::v1::ExperimentSpec& spec, const std::string& spec_text);
  // Cancels a queued or running run (NotFound for an unknown id;
  // FailedPrecondition when it already ended).
  absl::Status Cancel(const std::string& run_id);
  absl::StatusOr<RunProgress> GetProgress(const std::string& run_id) const;
  // Waits until the run ended: OK when FINISHED, else its error
  // (DeadlineExceeded when `timeout` passes first).
  absl::Status Wait(const std::string& run_id, absl::Duration timeout);
  // Called on the learner's thread at each progress report (set before Submit).
  void SetProgressCallback(ProgressCallback callback);

 private:
  struct Run {
    std::string run_id;
    ::cosafe::experiment::v1::ExperimentSpec spec;
    uint64_t seed = 0;
    RunProgress progress;
    absl::Status final_status;
    bool ended = false;
    std::atomic<bool> cancel{false};
  };

  LearnerService(transport::Bus* bus, ClusterControl* cluster, MetricsClient* metrics,
                 LearnerOptions options);
  void WorkerLoop();
  absl::Status Execute(Run& run);
  absl::Status ExecuteQFilter(Run& run);
  absl::Status ExecuteCoSafe(Run& run);
  absl::Status ExecuteOffPolicy(Run& run);
  void Report(Run& run, const RunProgress& progress);

  transport::Bus* bus_;
  ClusterControl* cluster_;
  MetricsClient* metrics_;
  LearnerOptions options_;
  ProgressCallback callback_;

  mutable absl::Mutex mu_;
  std::map<std::string, std::shared_ptr<Run>> runs_ ABSL_GUARDED_BY(mu_);
  std::deque<std::shared_ptr<Run>> queue_ ABSL_GUARDED_BY(mu_);
  bool started_ ABSL_GUARDED_BY(mu_) = false;
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  std::thread worker_;
};

}  // namespace cosafe::services
