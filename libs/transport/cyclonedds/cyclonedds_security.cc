#include "libs/transport/cyclonedds/cyclonedds_security.h"

#include <filesystem>
#include <system_error>
#include <utility>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "dds/features.h"
#include "libs/core/status.h"

#if !defined(DDS_HAS_SECURITY)
#error "the cyclonedds backend needs Cyclone DDS built with DDS Security (DDS_HAS_SECURITY)"
#endif

namespace cosafe::transport::cyclonedds {

absl::StatusOr<std::string> SecurityPluginPath(absl::string_view name) {
#if defined(COSAFE_CYCLONEDDS_SECURITY_LIBDIR)
  const std::string dir = COSAFE_CYCLONEDDS_SECURITY_LIBDIR;
#else
  const std::string dir;
#endif
  if (dir.empty()) {
    // Not found at build time: Cyclone searches the loader path for the
    // name without a directory (libdds_security_NAME.so).
    return absl::StrCat("dds_security_", name);
  }
  std::string path = absl::StrCat(dir, "/libdds_security_", name, ".so");
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    return absl::NotFoundError(absl::StrCat("Cyclone DDS Security plugin '", path,
                                            "' is missing (package libddsc0debian / cyclonedds)"));
  }
  return path;
}

absl::Status AddSecurityProperties(const DdsSecurityFiles& files, dds_qos_t* qos) {
  COSAFE_ASSIGN_OR_RETURN(std::string auth, SecurityPluginPath("auth"));
  COSAFE_ASSIGN_OR_RETURN(std::string ac, SecurityPluginPath("ac"));
  COSAFE_ASSIGN_OR_RETURN(std::string crypto, SecurityPluginPath("crypto"));
  auto uri = [](const std::string& path) { return absl::StrCat("file:", path); };
  const std::vector<std::pair<std::string, std::string>> props = {
      {"dds.sec.auth.library.path", auth},
      {"dds.sec.auth.library.init", "init_authentication"},
      {"dds.sec.auth.library.finalize", "finalize_authentication"},
      {"dds.sec.access.library.path", ac},
      {"dds.sec.access.library.init", "init_access_control"},
      {"dds.sec.access.library.finalize", "finalize_access_control"},
      {"dds.sec.crypto.library.path", crypto},
      {"dds.sec.crypto.library.init", "init_crypto"},
      {"dds.sec.crypto.library.finalize", "finalize_crypto"},
      {"dds.sec.auth.identity_ca", uri(files.identity_ca)},
      {"dds.sec.auth.identity_certificate", uri(files.identity_certificate)},
      {"dds.sec.auth.private_key", uri(files.private_key)},
      {"dds.sec.access.permissions_ca", uri(files.permissions_ca)},
      {"dds.sec.access.governance", uri(files.governance)},
      {"dds.sec.access.permissions", uri(files.permissions)},
  };
  for (const auto& [name, value] : props) dds_qset_prop(qos, name.c_str(), value.c_str());
  return absl::OkStatus();
}

absl::Status CheckNoConfigSecurity(absl::string_view xml, absl::string_view source) {
  if (absl::StrContains(xml, "<Security")) {
    return absl::InvalidArgumentError(absl::StrCat(
        "cyclonedds configuration '", source,
        "' has a <Security> element; with BusOptions.security_dir the bus sets DDS Security "
        "itself (remove one of the two)"));
  }
  return absl::OkStatus();
}

}  // namespace cosafe::transport::cyclonedds
