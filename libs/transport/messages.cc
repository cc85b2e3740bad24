#include "libs/transport/messages.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"

namespace cosafe::transport {
namespace {

absl::Status RequireId(absl::string_view field, const std::string& value) {
  if (value.empty()) return absl::InvalidArgumentError(absl::StrCat(field, " must not be empty"));
  if (value.size() > kMaxIdLength) {
    return absl::InvalidArgumentError(absl::StrCat(field, " has ", value.size(),
                                                   " characters, at most ", kMaxIdLength));
  }
  if (value.find('\0') != std::string::npos) {
    return absl::InvalidArgumentError(absl::StrCat(field, " must not contain NUL"));
  }
  return absl::OkStatus();
}

absl::Status RequireBatchMatrix(absl::string_view field, const Eigen::MatrixXd& m) {
  if (m.rows() < 1 || m.cols() < 1) {
    return absl::InvalidArgumentError(absl::StrCat(field, " is ", m.rows(), "x", m.cols(),
                                                   ", needs at least one row and one column"));
  }
  return absl::OkStatus();
}

absl::Status RequireShape(absl::string_view field, const Eigen::MatrixXd& m, Eigen::Index rows,
                          Eigen::Index cols, absl::string_view dims) {
  if (m.rows() != rows || m.cols() != cols) {
    return absl::InvalidArgumentError(absl::StrCat(field, " is ", m.rows(), "x", m.cols(),
                                                   ", expected ", rows, "x", cols, " (", dims,
                                                   ")"));
  }
  return absl::OkStatus();
}

absl::Status RequireFiniteMatrix(absl::string_view field, const Eigen::MatrixXd& m) {
  if (m.allFinite()) return absl::OkStatus();
  for (Eigen::Index c = 0; c < m.cols(); ++c) {
    for (Eigen::Index r = 0; r < m.rows(); ++r) {
      if (!std::isfinite(m(r, c))) {
        return absl::InvalidArgumentError(
            absl::StrCat(field, "(", r, ",", c, ") must be finite, got ", m(r, c)));
      }
    }
  }
  return absl::OkStatus();
}

absl::Status RequireVector(absl::string_view field, const Eigen::VectorXd& v, Eigen::Index n) {
  if (v.size() != n) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " has ", v.size(), " entries, expected num_envs = ", n));
  }
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!std::isfinite(v[i])) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, "[", i, "] must be finite, got ", v[i]));
    }
  }
  return absl::OkStatus();
}

absl::Status RequireFlags(absl::string_view field, const std::vector<uint8_t>& flags,
                          Eigen::Index n) {
  if (static_cast<Eigen::Index>(flags.size()) != n) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " has ", flags.size(), " entries, expected num_envs = ", n));
  }
  for (size_t i = 0; i < flags.size(); ++i) {
    if (flags[i] > 1) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, "[", i, "] must be 0 or 1, got ", static_cast<int>(flags[i])));
    }
  }
  return absl::OkStatus();
}

absl::Status RequireFiniteScalar(absl::string_view field, double value) {
  if (std::isfinite(value)) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(field, " must be finite, got ", value));
}

absl::Status RequireDuties(absl::string_view field, const std::array<double, 4>& duty) {
  for (size_t i = 0; i < duty.size(); ++i) {
    if (!(std::isfinite(duty[i]) && duty[i] >= 0.0 && duty[i] <= 1.0)) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, "[", i, "] must be in [0, 1], got ", duty[i]));
    }
  }
  return absl::OkStatus();
}

std::string BatchKey(const std::string& run_id, uint32_t env_id) {
  return absl::StrCat(run_id, "\x1f", env_id);
}

std::string StringKey(const std::string& run_id, const std::string& id) {
  return absl::StrCat(run_id, "\x1f", id);
}

}  // namespace

absl::string_view MessageTypeName(MessageType type) {
  switch (type) {
    case MessageType::kObservationBatch: return "cosafe::ObservationBatch";
    case MessageType::kNominalActionBatch: return "cosafe::NominalActionBatch";
    case MessageType::kActionBatch: return "cosafe::ActionBatch";
    case MessageType::kTransitionBatch: return "cosafe::TransitionBatch";
    case MessageType::kPolicyUpdate: return "cosafe::PolicyUpdate";
    case MessageType::kLimbState: return "cosafe::LimbState";
    case MessageType::kLimbCommand: return "cosafe::LimbCommand";
  }
  return "cosafe::<unknown>";
}

absl::Status ObservationBatch::Validate() const {
  COSAFE_RETURN_IF_ERROR(RequireId("ObservationBatch.run_id", run_id));
  COSAFE_RETURN_IF_ERROR(RequireBatchMatrix("ObservationBatch.obs", obs));
  COSAFE_RETURN_IF_ERROR(RequireFlags("ObservationBatch.episode_start", episode_start, obs.cols()));
  return RequireFiniteMatrix("ObservationBatch.obs", obs);
}
std::string ObservationBatch::InstanceKey() const { return BatchKey(run_id, env_id); }

absl::Status NominalActionBatch::Validate() const {
  COSAFE_RETURN_IF_ERROR(RequireId("NominalActionBatch.run_id", run_id));
  // Non-finite action values are the safety filter's job (messages.h).
  return RequireBatchMatrix("NominalActionBatch.action", action);
}
std::string NominalActionBatch::InstanceKey() const { return BatchKey(run_id, env_id); }

absl::Status ActionBatch::Validate() const {
  COSAFE_RETURN_IF_ERROR(RequireId("ActionBatch.run_id", run_id));
  COSAFE_RETURN_IF_ERROR(RequireBatchMatrix("ActionBatch.action", action));
  COSAFE_RETURN_IF_ERROR(RequireFlags("ActionBatch.intervened", intervened, action.cols()));
  return RequireFiniteMatrix("ActionBatch.action", action);
}
std::string ActionBatch::InstanceKey() const { return BatchKey(run_id, env_id); }

absl::Status TransitionBatch::Validate() const {
  COSAFE_RETURN_IF_ERROR(RequireId("TransitionBatch.run_id", run_id));
  COSAFE_RETURN_IF_ERROR(RequireBatchMatrix("TransitionBatch.obs", obs));
  COSAFE_RETURN_IF_ERROR(RequireBatchMatrix("TransitionBatch.action", action));
  const Eigen::Index n = obs.cols();
  COSAFE_RETURN_IF_ERROR(
      RequireShape("TransitionBatch.action", action, action.rows(), n, "act_dim x num_envs"));
  COSAFE_RETURN_IF_ERROR(
      RequireShape("TransitionBatch.next_obs", next_obs, obs.rows(), n, "obs_dim x num_envs"));
  COSAFE_RETURN_IF_ERROR(RequireFlags("TransitionBatch.terminated", terminated, n));
  COSAFE_RETURN_IF_ERROR(RequireFlags("TransitionBatch.truncated", truncated, n));
  COSAFE_RETURN_IF_ERROR(RequireFlags("TransitionBatch.unsafe", unsafe, n));
  COSAFE_RETURN_IF_ERROR(RequireFlags("TransitionBatch.intervened", intervened, n));
  COSAFE_RETURN_IF_ERROR(RequireFiniteMatrix("TransitionBatch.obs", obs));
  COSAFE_RETURN_IF_ERROR(RequireFiniteMatrix("TransitionBatch.action", action));
  COSAFE_RETURN_IF_ERROR(RequireFiniteMatrix("TransitionBatch.next_obs", next_obs));
  COSAFE_RETURN_IF_ERROR(RequireVector("TransitionBatch.reward", reward, n));
  COSAFE_RETURN_IF_ERROR(RequireVector("TransitionBatch.cost", cost, n));
  return RequireVector("TransitionBatch.signed_distance", signed_distance, n);
}
std::string TransitionBatch::InstanceKey() const { return BatchKey(run_id, env_id); }

void TransitionBatch::Resize(int n, int obs_d, int act_d) {
  obs.resize(obs_d, n);
  action.resize(act_d, n);
  reward.resize(n);
  next_obs.resize(obs_d, n);
  const auto un = static_cast<size_t>(n);
  terminated.assign(un, 0);
  truncated.assign(un, 0);
  cost.resize(n);
  unsafe.assign(un, 0);
  signed_distance.resize(n);
  intervened.assign(un, 0);
}

absl::Status PolicyUpdate::Validate() const {
  COSAFE_RETURN_IF_ERROR(RequireId("PolicyUpdate.run_id", run_id));
  COSAFE_RETURN_IF_ERROR(RequireId("PolicyUpdate.policy", policy));
  if (version < 1) return absl::InvalidArgumentError("PolicyUpdate.version must be >= 1, got 0");
  if (checkpoint.empty()) {
    return absl::InvalidArgumentError("PolicyUpdate.checkpoint must not be empty");
  }
  if (checkpoint.size() > kMaxCheckpointBytes) {
    return absl::InvalidArgumentError(absl::StrCat("PolicyUpdate.checkpoint has ",
                                                   checkpoint.size(), " bytes, at most ",
                                                   kMaxCheckpointBytes));
  }
  if (format.size() > kMaxIdLength) {
    return absl::InvalidArgumentError(
        absl::StrCat("PolicyUpdate.format has ", format.size(), " characters, at most ",
                     kMaxIdLength));
  }
  return absl::OkStatus();
}
std::string PolicyUpdate::InstanceKey() const { return StringKey(run_id, policy); }

absl::Status LimbState::Validate() const {
  COSAFE_RETURN_IF_ERROR(RequireId("LimbState.run_id", run_id));
  COSAFE_RETURN_IF_ERROR(RequireId("LimbState.device_id", device_id));
  COSAFE_RETURN_IF_ERROR(RequireFiniteScalar("LimbState.theta_x", theta_x));
  COSAFE_RETURN_IF_ERROR(RequireFiniteScalar("LimbState.theta_y", theta_y));
  COSAFE_RETURN_IF_ERROR(RequireFiniteScalar("LimbState.theta_dot_x", theta_dot_x));
  COSAFE_RETURN_IF_ERROR(RequireFiniteScalar("LimbState.theta_dot_y", theta_dot_y));
  return RequireDuties("LimbState.coil_duty", coil_duty);
}
std::string LimbState::InstanceKey() const { return StringKey(run_id, device_id); }

absl::Status LimbCommand::Validate() const {
  COSAFE_RETURN_IF_ERROR(RequireId("LimbCommand.run_id", run_id));
  COSAFE_RETURN_IF_ERROR(RequireId("LimbCommand.device_id", device_id));
  if (discrete_action < kNoDiscreteAction) {
    return absl::InvalidArgumentError(absl::StrCat(
        "LimbCommand.discrete_action must be >= -1 (-1 = none), got ", discrete_action));
  }
  COSAFE_RETURN_IF_ERROR(RequireDuties("LimbCommand.coil_duty", coil_duty));
  if (timeout_ms == 0) return absl::InvalidArgumentError("LimbCommand.timeout_ms must be > 0");
  return absl::OkStatus();
}
std::string LimbCommand::InstanceKey() const { return StringKey(run_id, device_id); }

absl::Status ValidateSample(MessageType type, const void* sample) {
  return VisitMessageType(type, [sample](auto tag) {
    using T = typename decltype(tag)::type;
    return static_cast<const T*>(sample)->Validate();
  });
}

const std::string& RunIdOf(MessageType type, const void* sample) {
  return VisitMessageType(type, [sample](auto tag) -> const std::string& {
    using T = typename decltype(tag)::type;
    return static_cast<const T*>(sample)->run_id;
  });
}

std::optional<uint32_t> EnvIdOf(MessageType type, const void* sample) {
  return VisitMessageType(type, [sample](auto tag) -> std::optional<uint32_t> {
    using T = typename decltype(tag)::type;
    if constexpr (requires(const T& t) { t.env_id; }) {
      return static_cast<const T*>(sample)->env_id;
    } else {
      return std::nullopt;
    }
  });
}

std::string InstanceKeyOf(MessageType type, const void* sample) {
  return VisitMessageType(type, [sample](auto tag) {
    using T = typename decltype(tag)::type;
    return static_cast<const T*>(sample)->InstanceKey();
  });
}

absl::StatusOr<Eigen::MatrixXd> MatrixFromColumnMajor(absl::string_view field,
                                                      std::span<const double> data, uint32_t rows,
                                                      uint32_t cols) {
  const uint64_t expected = uint64_t{rows} * uint64_t{cols};
  if (data.size() != expected) {
    return absl::InvalidArgumentError(absl::StrCat(field, " has ", data.size(),
                                                   " values, expected ", rows, "x", cols, " = ",
                                                   expected));
  }
  Eigen::MatrixXd m(static_cast<Eigen::Index>(rows), static_cast<Eigen::Index>(cols));
  if (expected > 0) std::copy(data.begin(), data.end(), m.data());
  return m;
}

std::span<const double> ColumnMajorData(const Eigen::MatrixXd& m) {
  return {m.data(), static_cast<size_t>(m.size())};
}

}  // namespace cosafe::transport
