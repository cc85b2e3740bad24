#include "libs/transport/dds_security.h"

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <system_error>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "libs/core/status.h"

namespace cosafe::transport {
namespace {

constexpr size_t kMaxCredentialBytes = size_t{1} << 20;

enum class Kind { kCertificate, kPrivateKey, kSigned };

bool ValidRole(absl::string_view role) {
  if (role.empty() || role.size() > 63 || role[0] < 'a' || role[0] > 'z') return false;
  for (char c : role) {
    if (!((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '-')) return false;
  }
  return true;
}

// The absolute path of `path` once it is a readable, non-empty file of `kind`.
absl::StatusOr<std::string> CheckFile(const std::filesystem::path& path, Kind kind,
                                      absl::string_view what) {
  const std::string shown = path.string();
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    return absl::NotFoundError(absl::StrCat("DDS Security ", what, " '", shown, "' is missing",
                                            ec ? absl::StrCat(" (", ec.message(), ")") : ""));
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    return absl::PermissionDeniedError(absl::StrCat("DDS Security ", what, " '", shown,
                                                    "' cannot be read: ", std::strerror(errno)));
  }
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) {
    return absl::PermissionDeniedError(
        absl::StrCat("DDS Security ", what, " '", shown, "': read error"));
  }
  const std::string s = std::move(text).str();
  if (s.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("DDS Security ", what, " '", shown, "' is empty"));
  }
  if (s.size() > kMaxCredentialBytes) {
    return absl::InvalidArgumentError(absl::StrCat("DDS Security ", what, " '", shown, "' has ",
                                                   s.size(), " bytes, at most ",
                                                   kMaxCredentialBytes));
  }
  bool shape_ok = false;
  absl::string_view expected;
  switch (kind) {
    case Kind::kCertificate:
      shape_ok = absl::StrContains(s, "-----BEGIN CERTIFICATE-----");
      expected = "a PEM certificate";
      break;
    case Kind::kPrivateKey:
      shape_ok = absl::StrContains(s, "-----BEGIN ") && absl::StrContains(s, "PRIVATE KEY-----");
      expected = "a PEM private key";
      break;
    case Kind::kSigned:
      shape_ok = absl::StrContains(s, "pkcs7-signature") || absl::StrContains(s, "pkcs7-mime");
      expected = "an S/MIME document signed by the permissions CA (openssl smime -sign)";
      break;
  }
  if (!shape_ok) {
    return absl::InvalidArgumentError(
        absl::StrCat("DDS Security ", what, " '", shown, "' is not ", expected));
  }
  return std::filesystem::absolute(path, ec).lexically_normal().string();
}

}  // namespace

std::string DefaultSecurityRole(absl::string_view binary) {
  constexpr absl::string_view kPrefix = "cosafe-";
  if (absl::StartsWith(binary, kPrefix)) binary.remove_prefix(kPrefix.size());
  return std::string(binary);
}

absl::StatusOr<std::optional<DdsSecurityFiles>> ResolveDdsSecurity(const BusOptions& options) {
  if (options.security_dir.empty()) return std::optional<DdsSecurityFiles>();
  if (!ValidRole(options.security_role)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "BusOptions.security_role must match [a-z][a-z0-9-]* (at most 63 characters) when "
        "BusOptions.security_dir is set, got '",
        options.security_role, "'"));
  }
  const std::filesystem::path dir(options.security_dir);
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) {
    return absl::NotFoundError(absl::StrCat(
        "BusOptions.security_dir '", options.security_dir,
        "' is not a directory (create it with deploy/security/make-dds-security.sh)"));
  }
  const std::filesystem::path role_dir = dir / options.security_role;
  if (!std::filesystem::is_directory(role_dir, ec)) {
    return absl::NotFoundError(absl::StrCat(
        "BusOptions.security_dir '", options.security_dir, "' has no credentials for role '",
        options.security_role, "' (missing directory '", role_dir.string(), "')"));
  }
  DdsSecurityFiles f;
  f.role = options.security_role;
  COSAFE_ASSIGN_OR_RETURN(f.identity_ca,
                          CheckFile(dir / "identity_ca.pem", Kind::kCertificate, "identity CA"));
  COSAFE_ASSIGN_OR_RETURN(f.permissions_ca, CheckFile(dir / "permissions_ca.pem",
                                                      Kind::kCertificate, "permissions CA"));
  COSAFE_ASSIGN_OR_RETURN(f.governance,
                          CheckFile(dir / "governance.p7s", Kind::kSigned, "governance"));
  COSAFE_ASSIGN_OR_RETURN(f.identity_certificate,
                          CheckFile(role_dir / "cert.pem", Kind::kCertificate,
                                    absl::StrCat("identity certificate of role '", f.role, "'")));
  COSAFE_ASSIGN_OR_RETURN(f.private_key,
                          CheckFile(role_dir / "key.pem", Kind::kPrivateKey,
                                    absl::StrCat("private key of role '", f.role, "'")));
  COSAFE_ASSIGN_OR_RETURN(f.permissions,
                          CheckFile(role_dir / "permissions.p7s", Kind::kSigned,
                                    absl::StrCat("permissions of role '", f.role, "'")));
  return std::optional<DdsSecurityFiles>(std::move(f));
}

}  // namespace cosafe::transport
