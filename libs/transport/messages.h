// The transport's own C++ message types, one per struct of idl/cosafe.idl.
//
// Services speak these structs; every backend converts them to and from its
// wire type (the inproc backend passes them by shared pointer). Field order
// and meaning follow the IDL; batches store one column per env instance
// (Eigen::MatrixXd(dim, num_envs), the layout of libs/sim/vec_env.h) and
// per-instance flags as std::vector<uint8_t> of 0/1, so the IDL's explicit
// num_envs / *_dim fields are the matrix sizes here.
//
// Validate() checks what a subscriber must never pass on: an empty or
// over-long id, sizes inconsistent with the batch's dimensions, non-finite
// values, flags other than 0/1, out-of-range duties. The error is
// InvalidArgument naming the field ("ObservationBatch.obs(2,5) must be
// finite, got nan"). Every subscriber validates every received sample and
// counts (never delivers) the bad ones. One exception: a
// NominalActionBatch may carry non-finite ACTION VALUES (its ids and sizes
// are still checked). A broken policy's NaN must reach the safety filter,
// whose job is to replace it by a safe action (safety_filter_service.h);
// the filter's ActionBatch, like every other message, is always finite.
#pragma once

#include <array>
#include <concepts>
#include <cstdint>
#include <span>
#include <optional>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace cosafe::transport {

// The closed set of topic types (each backend needs generated code per type).
enum class MessageType : uint8_t {
  kObservationBatch,
  kNominalActionBatch,
  kActionBatch,
  kTransitionBatch,
  kPolicyUpdate,
  kLimbState,
  kLimbCommand,
};

// The DDS type name both vendors generate from idl/cosafe.idl,
// e.g. "cosafe::ObservationBatch".
absl::string_view MessageTypeName(MessageType type);

inline constexpr size_t kMaxIdLength = 256;                     // run_id, device_id, policy
inline constexpr size_t kMaxCheckpointBytes = size_t{256} << 20;  // 256 MiB

struct ObservationBatch {
  static constexpr MessageType kType = MessageType::kObservationBatch;
  std::string run_id;                  // key, non-empty
  uint32_t env_id = 0;                 // key: batch id
  uint64_t step = 0;                   // vector-env step counter (0 after reset)
  int64_t timestamp_ns = 0;            // publisher steady clock, for latency
  Eigen::MatrixXd obs;                 // obs_dim x num_envs, both >= 1, finite
  std::vector<uint8_t> episode_start;  // num_envs, 1 where a new episode starts

  int num_envs() const { return static_cast<int>(obs.cols()); }
  int obs_dim() const { return static_cast<int>(obs.rows()); }
  absl::Status Validate() const;
  std::string InstanceKey() const;
};

struct NominalActionBatch {
  static constexpr MessageType kType = MessageType::kNominalActionBatch;
  std::string run_id;
  uint32_t env_id = 0;
  uint64_t step = 0;             // step of the ObservationBatch answered
  int64_t timestamp_ns = 0;      // copied from the ObservationBatch
  uint64_t policy_version = 0;   // PolicyUpdate.version used (0 = initial weights)
  Eigen::MatrixXd action;        // act_dim x num_envs, both >= 1; may be non-finite (see above)

  int num_envs() const { return static_cast<int>(action.cols()); }
  int act_dim() const { return static_cast<int>(action.rows()); }
  absl::Status Validate() const;
  std::string InstanceKey() const;
};

struct ActionBatch {
  static constexpr MessageType kType = MessageType::kActionBatch;
  std::string run_id;
  uint32_t env_id = 0;
  uint64_t step = 0;
  int64_t timestamp_ns = 0;
  uint64_t policy_version = 0;
  Eigen::MatrixXd action;            // act_dim x num_envs, finite
  std::vector<uint8_t> intervened;   // num_envs, 1 where the filter replaced the action

  int num_envs() const { return static_cast<int>(action.cols()); }
  int act_dim() const { return static_cast<int>(action.rows()); }
  absl::Status Validate() const;
  std::string InstanceKey() const;
};

struct TransitionBatch {
  static constexpr MessageType kType = MessageType::kTransitionBatch;
  std::string run_id;
  uint32_t env_id = 0;
  uint64_t step = 0;
  uint64_t policy_version = 0;
  Eigen::MatrixXd obs;                  // obs_dim x N
  Eigen::MatrixXd action;               // act_dim x N (applied action)
  Eigen::VectorXd reward;               // N
  Eigen::MatrixXd next_obs;             // obs_dim x N (terminal obs where an episode ended)
  std::vector<uint8_t> terminated;      // N
  std::vector<uint8_t> truncated;       // N
  Eigen::VectorXd cost;                 // N
  std::vector<uint8_t> unsafe;          // N
  Eigen::VectorXd signed_distance;      // N, finite
  std::vector<uint8_t> intervened;      // N

  int num_envs() const { return static_cast<int>(obs.cols()); }
  int obs_dim() const { return static_cast<int>(obs.rows()); }
  int act_dim() const { return static_cast<int>(action.rows()); }
  absl::Status Validate() const;
  std::string InstanceKey() const;
  // Sizes every field for N instances (values left uninitialised / zero flags).
  void Resize(int num_envs, int obs_dim, int act_dim);
};

struct PolicyUpdate {
  static constexpr MessageType kType = MessageType::kPolicyUpdate;
  std::string run_id;               // key
  std::string policy;               // key: "task", "safety", ...
  uint64_t version = 0;             // >= 1, increasing per (run_id, policy)
  uint64_t trained_steps = 0;
  std::string format;               // checkpoint format tag (may be empty)
  std::vector<uint8_t> checkpoint;  // 1 .. kMaxCheckpointBytes bytes

  absl::Status Validate() const;
  std::string InstanceKey() const;
};

struct LimbState {
  static constexpr MessageType kType = MessageType::kLimbState;
  std::string run_id;
  std::string device_id;             // key
  int64_t timestamp_ns = 0;
  uint64_t sequence_number = 0;
  double theta_x = 0.0;              // rad
  double theta_y = 0.0;
  double theta_dot_x = 0.0;          // rad/s
  double theta_dot_y = 0.0;
  std::array<double, 4> coil_duty{};  // each in [0, 1]
  uint32_t fault_flags = 0;

  absl::Status Validate() const;
  std::string InstanceKey() const;
};

struct LimbCommand {
  static constexpr MessageType kType = MessageType::kLimbCommand;
  static constexpr int32_t kNoDiscreteAction = -1;
  std::string run_id;
  std::string device_id;             // key
  uint64_t sequence_number = 0;
  int64_t issued_timestamp_ns = 0;
  int32_t discrete_action = kNoDiscreteAction;  // >= -1; -1 = use coil_duty
  std::array<double, 4> coil_duty{};            // each in [0, 1]
  uint32_t timeout_ms = 0;                       // > 0

  absl::Status Validate() const;
  std::string InstanceKey() const;
};

// A type that can travel on a Bus.
template <typename T>
concept Message = requires(const T& t) {
  { T::kType } -> std::convertible_to<MessageType>;
  { t.Validate() } -> std::same_as<absl::Status>;
  { t.InstanceKey() } -> std::same_as<std::string>;
  { t.run_id } -> std::convertible_to<const std::string&>;
};

template <typename T>
struct TypeTag {
  using type = T;
};

// Calls f(TypeTag<T>{}) for the struct T of `type` and returns its result;
// the backends' single dispatch point from a runtime type to a struct.
template <typename F>
decltype(auto) VisitMessageType(MessageType type, F&& f) {
  switch (type) {
    case MessageType::kObservationBatch: return f(TypeTag<ObservationBatch>{});
    case MessageType::kNominalActionBatch: return f(TypeTag<NominalActionBatch>{});
    case MessageType::kActionBatch: return f(TypeTag<ActionBatch>{});
    case MessageType::kTransitionBatch: return f(TypeTag<TransitionBatch>{});
    case MessageType::kPolicyUpdate: return f(TypeTag<PolicyUpdate>{});
    case MessageType::kLimbState: return f(TypeTag<LimbState>{});
    case MessageType::kLimbCommand: break;
  }
  return f(TypeTag<LimbCommand>{});
}

// Type-erased access for backends: `sample` points at the struct of `type`.
absl::Status ValidateSample(MessageType type, const void* sample);
const std::string& RunIdOf(MessageType type, const void* sample);
// The sample's env_id, for the types that carry one (nullopt otherwise).
std::optional<uint32_t> EnvIdOf(MessageType type, const void* sample);
std::string InstanceKeyOf(MessageType type, const void* sample);

// Wire-conversion helpers for the DDS backends: a column-major sequence of
// rows*cols values into a matrix (InvalidArgument naming `field` when the
// length disagrees), and back.
absl::StatusOr<Eigen::MatrixXd> MatrixFromColumnMajor(absl::string_view field,
                                                      std::span<const double> data, uint32_t rows,
                                                      uint32_t cols);
std::span<const double> ColumnMajorData(const Eigen::MatrixXd& m);

}  // namespace cosafe::transport
