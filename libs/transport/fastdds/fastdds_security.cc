#include "libs/transport/fastdds/fastdds_security.h"

#include <string>
#include <utility>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "fastrtps/config.h"

#if !HAVE_SECURITY
#error "the fastdds backend needs Fast DDS built with security (HAVE_SECURITY)"
#endif

namespace cosafe::transport::fastdds_backend {

namespace dds = eprosima::fastdds::dds;

absl::Status AddSecurityProperties(const DdsSecurityFiles& files, absl::string_view origin,
                                   dds::DomainParticipantQos* qos) {
  for (const auto& p : qos->properties().properties()) {
    if (absl::StartsWith(p.name(), "dds.sec.")) {
      return absl::InvalidArgumentError(absl::StrCat(
          "Fast DDS participant QoS from ", origin, " already sets the security property '",
          p.name(), "'; with BusOptions.security_dir the bus sets every dds.sec.* property"));
    }
  }
  auto uri = [](const std::string& path) { return absl::StrCat("file://", path); };
  const std::vector<std::pair<std::string, std::string>> props = {
      {"dds.sec.auth.plugin", "builtin.PKI-DH"},
      {"dds.sec.auth.builtin.PKI-DH.identity_ca", uri(files.identity_ca)},
      {"dds.sec.auth.builtin.PKI-DH.identity_certificate", uri(files.identity_certificate)},
      {"dds.sec.auth.builtin.PKI-DH.private_key", uri(files.private_key)},
      {"dds.sec.access.plugin", "builtin.Access-Permissions"},
      {"dds.sec.access.builtin.Access-Permissions.permissions_ca", uri(files.permissions_ca)},
      {"dds.sec.access.builtin.Access-Permissions.governance", uri(files.governance)},
      {"dds.sec.access.builtin.Access-Permissions.permissions", uri(files.permissions)},
      {"dds.sec.crypto.plugin", "builtin.AES-GCM-GMAC"},
  };
  for (const auto& [name, value] : props) qos->properties().properties().emplace_back(name, value);
  return absl::OkStatus();
}

}  // namespace cosafe::transport::fastdds_backend
