#include "libs/transport/qos.h"

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace cosafe::transport {

absl::Status QosProfile::Validate() const {
  if (depth < 1) {
    return absl::InvalidArgumentError(absl::StrCat("qos '", name, "': depth must be >= 1, got ", depth));
  }
  if (max_queue < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("qos '", name, "': max_queue must be >= 1, got ", max_queue));
  }
  if (history == HistoryKind::kKeepLast && depth > max_queue) {
    return absl::InvalidArgumentError(absl::StrCat("qos '", name, "': depth (", depth,
                                                   ") must be <= max_queue (", max_queue, ")"));
  }
  if (max_blocking_time < absl::ZeroDuration()) {
    return absl::InvalidArgumentError(absl::StrCat("qos '", name,
                                                   "': max_blocking_time must be >= 0, got ",
                                                   absl::FormatDuration(max_blocking_time)));
  }
  return absl::OkStatus();
}

QosProfile QosProfile::State() {
  return {.name = "state",
          .reliability = Reliability::kBestEffort,
          .durability = Durability::kVolatile,
          .history = HistoryKind::kKeepLast,
          .depth = 1,
          .max_queue = 16,
          .max_blocking_time = absl::ZeroDuration()};
}

QosProfile QosProfile::Command() {
  return {.name = "command",
          .reliability = Reliability::kReliable,
          .durability = Durability::kVolatile,
          .history = HistoryKind::kKeepAll,
          .depth = 1,
          .max_queue = 16,
          .max_blocking_time = absl::Milliseconds(100)};
}

QosProfile QosProfile::Batch() {
  return {.name = "batch",
          .reliability = Reliability::kReliable,
          .durability = Durability::kVolatile,
          .history = HistoryKind::kKeepAll,
          .depth = 1,
          .max_queue = 64,
          .max_blocking_time = absl::Seconds(1)};
}

QosProfile QosProfile::Policy() {
  return {.name = "policy",
          .reliability = Reliability::kReliable,
          .durability = Durability::kTransientLocal,
          .history = HistoryKind::kKeepLast,
          .depth = 1,
          .max_queue = 16,
          .max_blocking_time = absl::Seconds(1)};
}

std::vector<std::string> QosProfileNames() { return {"batch", "command", "policy", "state"}; }

absl::StatusOr<QosProfile> QosProfileByName(absl::string_view name) {
  if (name == "state") return QosProfile::State();
  if (name == "command") return QosProfile::Command();
  if (name == "batch") return QosProfile::Batch();
  if (name == "policy") return QosProfile::Policy();
  return absl::InvalidArgumentError(absl::StrCat("unknown QoS profile '", name,
                                                 "'; known: ", absl::StrJoin(QosProfileNames(), ", ")));
}

bool QosCompatible(const QosProfile& writer, const QosProfile& reader) {
  if (reader.reliability == Reliability::kReliable &&
      writer.reliability != Reliability::kReliable) {
    return false;
  }
  if (reader.durability == Durability::kTransientLocal &&
      writer.durability != Durability::kTransientLocal) {
    return false;
  }
  return true;
}

std::string QosToString(const QosProfile& qos) {
  return absl::StrCat(
      qos.name, "{", qos.reliability == Reliability::kReliable ? "reliable" : "best-effort", ", ",
      qos.durability == Durability::kTransientLocal ? "transient-local" : "volatile", ", ",
      qos.history == HistoryKind::kKeepLast ? absl::StrCat("keep-last ", qos.depth) : "keep-all",
      ", max_queue ", qos.max_queue, ", max_blocking ", absl::FormatDuration(qos.max_blocking_time),
      "}");
}

}  // namespace cosafe::transport
