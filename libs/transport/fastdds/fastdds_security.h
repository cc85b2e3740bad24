// DDS Security for the "fastdds" backend: the participant properties that
// switch on Fast DDS 2.9's builtin plugins (built with HAVE_SECURITY) for
// the credentials of BusOptions::security_dir / security_role
// (libs/transport/dds_security.h, deploy/security/make-dds-security.sh):
//
//   dds.sec.auth.plugin = builtin.PKI-DH
//     dds.sec.auth.builtin.PKI-DH.{identity_ca, identity_certificate, private_key}
//   dds.sec.access.plugin = builtin.Access-Permissions
//     dds.sec.access.builtin.Access-Permissions.{permissions_ca, governance, permissions}
//   dds.sec.crypto.plugin = builtin.AES-GCM-GMAC
//
// each a file:// URI with an absolute path. With security on, a participant
// whose plugins refuse the files (bad chain, bad signature, subject not in
// the permissions) is not created: the bus refuses to start; it never runs
// unsecured. The loopback checks of fastdds_qos.h apply unchanged.
#pragma once

#include "absl/status/status.h"
#include "absl/strings/string_view.h"
#include "fastdds/dds/domain/qos/DomainParticipantQos.hpp"
#include "libs/transport/dds_security.h"

namespace cosafe::transport::fastdds_backend {

// Adds the properties above for `files` to `qos`. InvalidArgument when
// `qos` (from `origin`, e.g. a profile file) already sets a dds.sec.*
// property: one source of security settings only.
absl::Status AddSecurityProperties(const DdsSecurityFiles& files, absl::string_view origin,
                                   eprosima::fastdds::dds::DomainParticipantQos* qos);

}  // namespace cosafe::transport::fastdds_backend
