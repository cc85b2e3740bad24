// DDS Security for the "cyclonedds" backend: the participant QoS properties
// (dds_qset_prop) that load Cyclone DDS 0.10's builtin plugins
// (libdds_security_auth / _ac / _crypto, found at build time, Debian:
// /usr/lib/<arch>/libddsc0debian/) with the credentials of
// BusOptions::security_dir / security_role (libs/transport/dds_security.h):
//
//   dds.sec.{auth,access,crypto}.library.{path,init,finalize}
//   dds.sec.auth.{identity_ca, identity_certificate, private_key}
//   dds.sec.access.{permissions_ca, governance, permissions}
//
// the credential values being file: URIs with absolute paths. Security is
// per participant (the domain configuration stays the loopback one), so a
// secured and an unsecured bus can share a process and a domain id. A
// participant whose plugins refuse the files is not created: the bus
// refuses to start, quoting Cyclone's log; it never runs unsecured.
#pragma once

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "dds/dds.h"
#include "libs/transport/dds_security.h"

namespace cosafe::transport::cyclonedds {

// Path of the Cyclone plugin library `name` ("auth", "ac", "crypto");
// NotFound naming the file when the build found it but it is gone.
absl::StatusOr<std::string> SecurityPluginPath(absl::string_view name);

// Sets the properties above on `qos`.
absl::Status AddSecurityProperties(const DdsSecurityFiles& files, dds_qos_t* qos);

// InvalidArgument naming `source` when a domain configuration has its own
// <Security> element (one source of security settings only).
absl::Status CheckNoConfigSecurity(absl::string_view xml, absl::string_view source);

}  // namespace cosafe::transport::cyclonedds
