// safety-filter: turns the policy server's nominal actions into the actions
// the env-sim applies, through one of three filters:
//
//   takes      NominalActionBatch (QoS "command")
//   takes      ObservationBatch   (QoS "batch"; modes cbf_qp and q_filter)
//   takes      PolicyUpdate       (QoS "policy"; q_filter: the critic's weights)
//   publishes  ActionBatch        (QoS "command"), intervened flag per instance
//
// Modes (per instance i of a batch, x = its observation, u = its nominal
// action):
//   none      u passes unchanged.
//   q_filter  eq. 3.5 (safety::QSafetyFilter): u passes when
//             Q_safe(x, u) > eps2, else pi_safe(x) = argmax_u Q_safe(x, u)
//             replaces it (intervened). The critic is built by
//             critic_factory from the newest PolicyUpdate of critic_policy
//             (loader thread, atomic swap, older versions ignored). Before
//             any critic has loaded, u passes unfiltered and the instance
//             is counted in unfiltered_no_critic: a run that needs the
//             filter from its first step publishes the critic before
//             starting the env-sim (the update is transient-local).
//   cbf_qp    the ego's CBF-QP of §2.3 (safety::CbfQpFilter) against the
//             neighbours of the multi-agent observation (§2.4.1 layout,
//             sim/multi_agent_world.h): the newest frame is de-normalised
//             with `world` (p = o * field_size, v = 2 v_max o - v_max);
//             the ego's model is {ego_safety_distance, world.a_max} with its
//             observed alpha_e, neighbours are the slots with mask 1.
//             intervened = the QP changed the action (or it was replaced).
//             Velocities beyond +-obs_v_max are clipped by the observation,
//             so the filter sees at most obs_v_max.
// Non-finite actions are never published: a nominal action with a NaN/inf
// element is replaced by the safety action (q_filter: pi_safe(x); cbf_qp:
// the QP solved with a_nom = 0; none, or q_filter without a critic:
// fallback_action), counted in nonfinite_replaced and flagged intervened;
// any output still non-finite (a broken critic) becomes fallback_action.
// Box actions are clipped to action_space; a discrete action that is not a
// valid index is replaced by fallback_action (counted as nonfinite_replaced).
// Matching: the worker takes a nominal batch, then the observation batch of
// the same (env_id, step) from a window of the newest observation_window
// batches (the observation is published before the policy server sees it,
// so it is normally there); if it has not arrived it waits up to
// match_timeout, then drops the nominal batch (unmatched_nominal; the
// env-sim's resend recovers). Memory is bounded by the window.
// Outside the DDS loop, FilterOne decides one action (the Filter RPC) with
// the same rule, counted in decisions/interventions/nonfinite_replaced; it
// uses its own instance of the current critic (critics keep scratch
// buffers), built from the same PolicyUpdate, and its own QP, behind a
// mutex that only FilterOne callers take: the worker never waits for it.
// Threads: one worker (both read-style subscribers) and the loader; stats()
// and SetEps2 use atomics only.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "libs/safety/cbf_qp_filter.h"
#include "libs/safety/pairwise_cbf.h"
#include "libs/safety/q_filter.h"
#include "libs/sim/multi_agent_world.h"
#include "libs/sim/space.h"
#include "libs/transport/bus.h"
#include "services/common/latency_ring.h"
#include "services/common/policy_loader.h"
#include "services/common/service.h"

namespace cosafe::services {

enum class SafetyFilterMode { kNone, kCbfQp, kQFilter };

// "none", "cbf_qp", "q_filter".
absl::string_view SafetyFilterModeName(SafetyFilterMode mode);
// InvalidArgument listing the names for an unknown one.
absl::StatusOr<SafetyFilterMode> SafetyFilterModeFromName(absl::string_view name);

struct SafetyFilterOptions {
  std::string run_id;                              // the run served; non-empty (required)
  SafetyFilterMode mode = SafetyFilterMode::kNone;  // default none
  double eps2 = 0.0;                               // q_filter: eq. 3.5 threshold, finite; default 0
  std::string critic_policy = "safety";            // q_filter: PolicyUpdate.policy of Q_safe; default "safety"
  // q_filter (required there): builds the critic from an update; the
  // returned object owns whatever it needs (e.g. the agent it wraps).
  using CriticFactory = std::function<absl::StatusOr<std::unique_ptr<safety::SafetyCritic>>(
      const transport::PolicyUpdate& update)>;
  CriticFactory critic_factory;
  // cbf_qp: the QP (dt, a_box should be the world's dt and a_max).
  safety::CbfQpFilterOptions cbf_qp;
  // cbf_qp: the world whose observations arrive (layout, de-normalisation,
  // a_max of the ego's model).
  sim::MultiAgentWorldOptions world;
  // cbf_qp: D_s of the ego's model, m, > 0; NaN (default) = world.d_s_max
  // (the ego's own D_s is not in the observation; the largest is the safe
  // choice).
  double ego_safety_distance = std::numeric_limits<double>::quiet_NaN();
  sim::Space action_space;          // the env's action space (required; outputs clipped to it)
  // Values of an observation (FilterOne's state), >= 0; 0 (default) = not
  // checked (then FilterOne accepts any size in mode none).
  int observation_dim = 0;
  // q_filter: Q_safe's framed checkpoint bytes (the PolicyUpdate.checkpoint
  // format), loaded by Create as critic version 1 before any PolicyUpdate
  // arrives (a later update of any version replaces it); empty (default) =
  // wait for the first update.
  std::vector<uint8_t> initial_critic;
  // In place of a non-finite action where no safety action exists: act_dim
  // finite values inside the space; empty (default) = the box centre
  // (discrete: index 0).
  Eigen::VectorXd fallback_action;
  int observation_window = 16;      // observation batches kept for matching, >= 1; default 16
  absl::Duration match_timeout = absl::Milliseconds(200);  // wait for a missing observation, >= 0
  absl::Duration publish_timeout = absl::Seconds(30);      // back-pressure retry limit, > 0
  std::string observation_topic = std::string(transport::kObservationTopic);
  std::string nominal_action_topic = std::string(transport::kNominalActionTopic);
  std::string action_topic = std::string(transport::kActionTopic);
  std::string policy_update_topic = std::string(transport::kPolicyUpdateTopic);
};

// InvalidArgument naming the field.
absl::Status ValidateSafetyFilterOptions(const SafetyFilterOptions& options);

struct SafetyFilterStats {
  uint64_t batches = 0;               // ActionBatches filtered (handed to the publisher)
  uint64_t decisions = 0;             // instance actions filtered (every mode)
  uint64_t interventions = 0;         // of those, replaced or changed (intervened = 1)
  uint64_t nonfinite_replaced = 0;    // non-finite (or invalid discrete) actions replaced
  uint64_t unfiltered_no_critic = 0;  // q_filter: passed before a critic had loaded
  uint64_t unmatched_nominal = 0;     // nominal batches dropped: no observation within match_timeout
  uint64_t rejected_nominal = 0;      // nominal batches of the wrong size (or observation size)
  uint64_t critic_version = 0;        // critic version in use (0 = none)
  uint64_t swaps = 0;                 // critics swapped in
  uint64_t stale_updates = 0;         // critic updates not newer than the loaded one
  uint64_t failed_loads = 0;          // critic updates the factory failed on
  uint64_t publish_retries = 0;       // publishes refused by back-pressure and retried
  double latency_p50_us = 0.0;        // take nominal -> publish, microseconds, last 1024 batches
  double latency_p99_us = 0.0;
};

// FilterOne's answer.
struct FilterOneResult {
  Eigen::VectorXd action;          // the action to apply, act_dim values
  bool intervened = false;         // not the nominal action (replaced or changed)
  bool nominal_nonfinite = false;  // the nominal action had a NaN/inf
  // q_filter: Q_safe(x, nominal); NaN when the nominal was not finite or
  // in another mode.
  double q_nominal = std::numeric_limits<double>::quiet_NaN();
  uint64_t critic_version = 0;     // q_filter: the critic version used
};

// The critic in use: its version and the update it was built from (a
// snapshot; SearchEps2 builds a private instance with critic_factory).
struct CriticSource {
  uint64_t version = 0;
  std::shared_ptr<const transport::PolicyUpdate> update;
};

class SafetyFilterService final : public Service {
 public:
  static absl::StatusOr<std::unique_ptr<SafetyFilterService>> Create(transport::Bus* bus,
                                                                     SafetyFilterOptions options);
  ~SafetyFilterService() override;

  std::string name() const override { return "safety-filter"; }
  absl::Status Start() override;
  void Stop() override;

  // Sets eps2 for the following batches (thread-safe) and returns the value
  // it replaced; InvalidArgument for a non-finite value (eps2 unchanged).
  absl::StatusOr<double> SetEps2(double eps2);
  double eps2() const { return eps2_.load(std::memory_order_relaxed); }

  // Decides one action outside the DDS loop (thread-safe), counted in the
  // stats like a batch column. InvalidArgument naming the field for a state
  // of the wrong size (observation_dim; cbf_qp: the world's observation) or
  // with a non-finite value (the index), or a nominal action that is not
  // act_dim values; FailedPrecondition in q_filter before a critic arrived.
  // A non-finite nominal is replaced by the safety action and flagged.
  absl::StatusOr<FilterOneResult> FilterOne(const Eigen::VectorXd& state,
                                            const Eigen::VectorXd& nominal);

  // The critic in use; nullopt before one arrived (or outside q_filter).
  std::optional<CriticSource> current_critic() const;
  // Its version; 0 = none.
  uint64_t critic_version() const;

  SafetyFilterStats stats() const;
  const SafetyFilterOptions& options() const { return options_; }
  std::string Describe() const;

 private:
  struct CriticSlot {
    std::unique_ptr<safety::SafetyCritic> critic;  // the worker's instance
    uint64_t version = 0;
    std::shared_ptr<const transport::PolicyUpdate> update;  // what it was built from
  };
  // Buffers of one filtering thread (the worker, or FilterOne's callers).
  struct Scratch {
    Eigen::VectorXd x, u, out;
    std::vector<safety::AgentState2D> others;
    safety::CbfQpFilter* cbf = nullptr;  // cbf_qp: this thread's QP (it keeps scratch rows)
  };

  explicit SafetyFilterService(SafetyFilterOptions options);
  absl::Status Init(transport::Bus* bus);
  absl::Status LoadCritic(const transport::PolicyUpdate& update);
  void Run();
  // The observation of (env_id, step), from the window or waited for.
  std::shared_ptr<const transport::ObservationBatch> MatchObservation(uint32_t env_id,
                                                                      uint64_t step);
  void Remember(std::shared_ptr<const transport::ObservationBatch> obs);
  absl::Status Process(const transport::NominalActionBatch& nominal);
  // Filters column i into out->action.col(i); returns intervened.
  bool FilterColumn(const transport::NominalActionBatch& nominal,
                    const transport::ObservationBatch* obs, int i, safety::SafetyCritic* critic,
                    double eps2, transport::ActionBatch* out);
  // The rule of the file comment on s->u (the nominal action, replaced by
  // the action to apply) at state s->x; counts nonfinite_replaced. Returns
  // intervened; *q_nominal = Q_safe(x, nominal) in q_filter with a critic.
  bool FilterInPlace(safety::SafetyCritic* critic, double eps2, Scratch* s, double* q_nominal);
  bool FilterCbfQp(Scratch* s, bool nominal_finite);
  bool IsValidAction(const Eigen::VectorXd& u) const;

  SafetyFilterOptions options_;
  std::atomic<double> eps2_;
  std::unique_ptr<transport::Subscriber<transport::NominalActionBatch>> nominal_sub_;
  std::unique_ptr<transport::Subscriber<transport::ObservationBatch>> obs_sub_;  // null in mode none
  std::unique_ptr<transport::Publisher<transport::ActionBatch>> action_pub_;
  std::unique_ptr<PolicyLoader> loader_;  // q_filter only
  std::atomic<std::shared_ptr<CriticSlot>> critic_;

  // cbf_qp layout (from the world) and QP.
  std::unique_ptr<safety::CbfQpFilter> cbf_;
  safety::SafetyModel ego_model_;
  int frame_dim_ = 0;
  int newest_frame_offset_ = 0;
  int num_observed_ = 0;
  int world_obs_dim_ = 0;

  // Worker-thread state.
  std::vector<std::shared_ptr<const transport::ObservationBatch>> window_;
  size_t window_next_ = 0;
  Scratch scratch_;

  // FilterOne's critic instance (rebuilt when the version changes) and buffers.
  absl::Mutex filter_one_mu_;
  std::unique_ptr<safety::SafetyCritic> one_critic_ ABSL_GUARDED_BY(filter_one_mu_);
  uint64_t one_version_ ABSL_GUARDED_BY(filter_one_mu_) = 0;
  Scratch one_scratch_ ABSL_GUARDED_BY(filter_one_mu_);
  std::unique_ptr<safety::CbfQpFilter> one_cbf_ ABSL_GUARDED_BY(filter_one_mu_);

  std::atomic<bool> started_{false};
  std::atomic<bool> stop_{false};
  std::thread worker_;

  std::atomic<uint64_t> batches_{0};
  std::atomic<uint64_t> decisions_{0};
  std::atomic<uint64_t> interventions_{0};
  std::atomic<uint64_t> nonfinite_{0};
  std::atomic<uint64_t> no_critic_{0};
  std::atomic<uint64_t> unmatched_{0};
  std::atomic<uint64_t> rejected_{0};
  std::atomic<uint64_t> retries_{0};
  LatencyRing<1024> latency_;
};

}  // namespace cosafe::services
