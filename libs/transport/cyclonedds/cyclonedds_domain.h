// Cyclone DDS domains: the configuration every participant runs with, and a
// process-wide registry of the domains this backend created.
//
// Network rule (DESIGN.md): a domain is never created with Cyclone's
// defaults (every interface, multicast). Either
// - the built-in loopback configuration (LoopbackConfigXml: interface
//   127.0.0.1, no multicast, unicast peer 127.0.0.1, participant index
//   auto up to 30 participants per host), or
// - the file BusOptions.profile_path names, read by us and handed to
//   Cyclone as XML. It is refused, naming the file, when it cannot be
//   read, when Cyclone would not apply it (no <Domain> element for this
//   domain id: Cyclone then silently uses its defaults), when it leaves the
//   interface or multicast choice to Cyclone's defaults (no
//   General/Interfaces/NetworkInterface or General/AllowMulticast), or when
//   Cyclone rejects it (its log messages are quoted in the error).
// Cyclone allows one domain instance per domain id and process, so buses on
// the same id share it (reference counted; deleted with the last bus); a
// second bus asking for a different configuration is refused.
#pragma once

#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "dds/dds.h"
#include "libs/transport/bus.h"
#include "libs/transport/messages.h"

namespace cosafe::transport::cyclonedds {

// Largest domain id whose RTPS ports (7400 + 250 * id + 10 + 2 * 30)
// still fit in 16 bits with 31 participant indices.
inline constexpr int kMaxDomainId = 232;

// Participants per host the built-in configuration allows (indices 0..30).
inline constexpr int kMaxAutoParticipantIndex = 30;

// The built-in loopback-only configuration (identical in effect to
// deploy/dds/cyclonedds_loopback.xml).
std::string LoopbackConfigXml();

struct DomainConfig {
  std::string xml;     // handed to dds_create_domain
  std::string source;  // "built-in loopback" or the profile path (for messages)
  // DDS Security identity of the participants: "" (none) or "role 'R' of
  // 'DIR'" (BusOptions.security_role / security_dir). Cyclone DDS 0.10's
  // access-control plugin keeps ONE local permission set per domain
  // instance (ACCESS_CONTROL_USE_ONE_PERMISSION in access_control.c): a
  // second local participant with other credentials would silently get the
  // first one's rights, and an unsecured participant cannot join a secured
  // domain instance. So every bus of one domain id in one process must have
  // the same identity; Acquire refuses another (FailedPrecondition).
  std::string security;
};

// The configuration for `options` (see the file comment). InvalidArgument
// for a domain id out of range, NotFound / InvalidArgument naming the
// profile file otherwise.
absl::StatusOr<DomainConfig> ResolveDomainConfig(const BusOptions& options);

// The checks ResolveDomainConfig applies to a profile's text (exposed for
// tests). `path` only names the file in messages.
absl::Status CheckProfileText(absl::string_view text, int domain_id, absl::string_view path);

// One reference to a process-wide Cyclone domain; the domain is deleted
// when the last lease goes. Also keeps the domain's topic -> type table
// (a topic name carries one type per domain, as in the inproc backend).
class DomainLease {
 public:
  // Creates the domain with `config` or joins the one this process already
  // created with the same configuration (FailedPrecondition for another
  // configuration or DDS Security identity, or a domain created outside
  // this registry).
  static absl::StatusOr<std::unique_ptr<DomainLease>> Acquire(int domain_id,
                                                              const DomainConfig& config);
  ~DomainLease();
  DomainLease(const DomainLease&) = delete;
  DomainLease& operator=(const DomainLease&) = delete;

  int domain_id() const { return domain_id_; }

  // Records that `topic` carries `type` in this domain; InvalidArgument
  // naming both types if it already carries another.
  absl::Status ClaimTopic(const std::string& topic, MessageType type);

 private:
  explicit DomainLease(int domain_id) : domain_id_(domain_id) {}
  const int domain_id_;
};

}  // namespace cosafe::transport::cyclonedds
