// Quality of service for transport endpoints, by name.
//
// The fields are the subset of DDS QoS the services rely on, with DDS
// semantics, so the inproc backend behaves like the DDS ones:
// - reliability: kReliable never loses a sample on a matched pair; with
//   history kKeepAll a subscriber whose queue holds max_queue samples makes
//   Publish wait up to max_blocking_time (back-pressure), then fail with
//   DeadlineExceeded. kBestEffort never blocks: a full queue drops (counted).
// - durability: kTransientLocal publishers keep their newest samples (depth
//   per instance for keep-last, max_queue for keep-all) and hand them to
//   transient-local subscribers that join later.
// - history: kKeepLast(depth) keeps the newest `depth` samples per instance
//   (instance = the message's key, e.g. (run_id, env_id)), replacing the
//   oldest of that instance (counted as dropped); kKeepAll keeps everything
//   up to max_queue.
// Matching follows DDS: a reliable subscriber does not match a best-effort
// publisher, a transient-local subscriber does not match a volatile one
// (a warning is logged; nothing is delivered between them).
#pragma once

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"

namespace cosafe::transport {

enum class Reliability { kBestEffort, kReliable };
enum class Durability { kVolatile, kTransientLocal };
enum class HistoryKind { kKeepLast, kKeepAll };

struct QosProfile {
  std::string name = "custom";                          // for messages only
  Reliability reliability = Reliability::kReliable;     // default reliable
  Durability durability = Durability::kVolatile;        // default volatile
  HistoryKind history = HistoryKind::kKeepAll;          // default keep-all
  int depth = 1;                                        // keep-last depth per instance, >= 1
  int max_queue = 64;                                   // samples per subscriber queue, >= depth
  absl::Duration max_blocking_time = absl::Seconds(1);  // back-pressure wait, >= 0

  // InvalidArgument naming the field: depth/max_queue < 1, depth > max_queue,
  // negative max_blocking_time.
  absl::Status Validate() const;

  // Presets (also by name through QosProfileByName):
  // "state":   best-effort, volatile, keep-last 1 (the newest state wins).
  // "command": reliable, volatile, keep-all, max_queue 16, 100 ms blocking.
  // "batch":   reliable, volatile, keep-all, max_queue 64, 1 s blocking.
  // "policy":  reliable, transient-local, keep-last 1, max_queue 16, 1 s
  //            blocking (a late joiner gets the newest weights per policy).
  static QosProfile State();
  static QosProfile Command();
  static QosProfile Batch();
  static QosProfile Policy();
};

// One of the presets above; an unknown name is InvalidArgument listing them.
absl::StatusOr<QosProfile> QosProfileByName(absl::string_view name);
std::vector<std::string> QosProfileNames();

// DDS request/offer matching: true when a subscriber with `reader` QoS
// receives from a publisher with `writer` QoS.
bool QosCompatible(const QosProfile& writer, const QosProfile& reader);

std::string QosToString(const QosProfile& qos);

}  // namespace cosafe::transport
