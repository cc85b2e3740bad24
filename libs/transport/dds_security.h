// DDS Security credentials of one participant (OMG DDS Security 1.1 builtin
// plugins: PKI-DH authentication, Access-Permissions access control,
// AES-GCM-GMAC cryptography), resolved from BusOptions::security_dir and
// security_role as deploy/security/make-dds-security.sh lays them out:
//
//   DIR/identity_ca.pem  DIR/permissions_ca.pem  DIR/governance.p7s
//   DIR/ROLE/cert.pem    DIR/ROLE/key.pem        DIR/ROLE/permissions.p7s
//
// Both DDS backends take the paths from here, so a secured bus either gets
// every file or refuses to start with an error naming the missing one; it
// never falls back to an unsecured participant. The checks are shallow
// (readable, non-empty, the PEM / S/MIME envelope expected): the vendors'
// plugins verify signatures and chains when the participant is created.
// No DDS header here (libs/transport stays vendor-free).
#pragma once

#include <optional>
#include <string>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "libs/transport/bus.h"

namespace cosafe::transport {

struct DdsSecurityFiles {
  std::string role;                  // e.g. "safety-filter"
  std::string identity_ca;           // absolute paths
  std::string identity_certificate;
  std::string private_key;
  std::string permissions_ca;
  std::string governance;
  std::string permissions;
};

// nullopt when options.security_dir is empty (security off). Otherwise the
// six files of options.security_role: InvalidArgument for an empty or
// malformed role (it must match [a-z][a-z0-9-]*), NotFound for a missing
// directory or file, PermissionDenied for an unreadable one,
// InvalidArgument for an empty file or one that is not PEM / S/MIME. Every
// message names the BusOptions field and the file.
absl::StatusOr<std::optional<DdsSecurityFiles>> ResolveDdsSecurity(const BusOptions& options);

// "cosafe-safety-filter" -> "safety-filter": the role a service binary runs
// as by default (its name without the "cosafe-" prefix).
std::string DefaultSecurityRole(absl::string_view binary);

}  // namespace cosafe::transport
