#include "libs/transport/cyclonedds/cyclonedds_domain.h"

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <optional>
#include <sstream>
#include <string>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "libs/core/logging.h"
#include "libs/core/status.h"

namespace cosafe::transport::cyclonedds {
namespace {

constexpr size_t kMaxProfileBytes = size_t{1} << 20;
constexpr size_t kMaxCapturedLog = 2000;

std::string StripXmlComments(absl::string_view text) {
  std::string out;
  out.reserve(text.size());
  size_t pos = 0;
  while (pos < text.size()) {
    const size_t open = text.find("<!--", pos);
    const size_t end = open == absl::string_view::npos ? text.size() : open;
    out.append(text.data() + pos, end - pos);
    if (open == absl::string_view::npos) break;
    const size_t close = text.find("-->", open + 4);
    if (close == absl::string_view::npos) break;
    pos = close + 3;
  }
  return out;
}

bool IsSpace(char c) { return absl::ascii_isspace(static_cast<unsigned char>(c)); }

// The value of attribute `name` in an element's attribute text, if any.
std::optional<std::string> AttributeValue(absl::string_view attributes, absl::string_view name) {
  auto skip_spaces = [&](size_t i) {
    while (i < attributes.size() && IsSpace(attributes[i])) ++i;
    return i;
  };
  for (size_t pos = attributes.find(name); pos != absl::string_view::npos;
       pos = attributes.find(name, pos + name.size())) {
    if (pos == 0 || !IsSpace(attributes[pos - 1])) continue;  // e.g. xsi:id
    size_t i = skip_spaces(pos + name.size());
    if (i >= attributes.size() || attributes[i] != '=') continue;
    i = skip_spaces(i + 1);
    if (i >= attributes.size() || (attributes[i] != '"' && attributes[i] != '\'')) continue;
    const size_t close = attributes.find(attributes[i], i + 1);
    if (close == absl::string_view::npos) return std::nullopt;
    return std::string(attributes.substr(i + 1, close - i - 1));
  }
  return std::nullopt;
}

// Whether some <Domain ...> element makes Cyclone apply the file to
// `domain_id` (no id, id="any", or the same id; an ${ENV} reference is
// given the benefit of the doubt).
bool HasDomainElementFor(absl::string_view xml, int domain_id) {
  size_t pos = 0;
  while ((pos = xml.find("<Domain", pos)) != absl::string_view::npos) {
    pos += 7;
    if (pos >= xml.size()) break;
    const char next = xml[pos];
    if (next != '>' && next != '/' && !IsSpace(next)) {
      continue;  // another element, e.g. <DomainTag>
    }
    const size_t end = xml.find('>', pos);
    const absl::string_view attributes =
        xml.substr(pos, end == absl::string_view::npos ? absl::string_view::npos : end - pos);
    const std::optional<std::string> id = AttributeValue(attributes, "id");
    if (!id.has_value()) return true;
    const std::string value(absl::StripAsciiWhitespace(*id));
    if (absl::EqualsIgnoreCase(value, "any") || value.find("${") != std::string::npos ||
        value == std::to_string(domain_id)) {
      return true;
    }
  }
  return false;
}

absl::StatusOr<std::string> ReadProfile(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    return absl::NotFoundError(absl::StrCat("cyclonedds profile '", path, "' cannot be read: ",
                                            ec ? ec.message() : "not a regular file"));
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    return absl::NotFoundError(
        absl::StrCat("cyclonedds profile '", path, "' cannot be read: ", std::strerror(errno)));
  }
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) {
    return absl::DataLossError(absl::StrCat("cyclonedds profile '", path, "': read error"));
  }
  std::string s = std::move(text).str();
  if (s.size() > kMaxProfileBytes) {
    return absl::InvalidArgumentError(absl::StrCat("cyclonedds profile '", path, "' has ", s.size(),
                                                   " bytes, at most ", kMaxProfileBytes));
  }
  return s;
}

// Collects Cyclone's log messages while a domain is being created (and
// still prints them, as Cyclone's default sink would).
struct LogCapture {
  std::string text;
};

void CaptureLog(void* arg, const dds_log_data_t* data) {
  std::string line(data->message, data->size);
  absl::StripTrailingAsciiWhitespace(&line);
  std::fprintf(stderr, "cyclonedds: %s\n", line.c_str());
  auto* capture = static_cast<LogCapture*>(arg);
  if (line.empty() || capture->text.size() >= kMaxCapturedLog) return;
  if (!capture->text.empty()) capture->text += "; ";
  capture->text += line;
}

struct DomainEntry {
  dds_entity_t handle = 0;
  std::string xml;
  std::string source;
  std::string security;
  int refs = 0;
  std::map<std::string, MessageType> topics;
};

struct Registry {
  std::mutex mu;
  std::map<int, DomainEntry> domains;  // guarded by mu
};

Registry& GetRegistry() {
  static auto* registry = new Registry;
  return *registry;
}

}  // namespace

std::string LoopbackConfigXml() {
  return absl::StrCat(
      "<CycloneDDS><Domain id=\"any\">"
      "<General>"
      "<Interfaces><NetworkInterface address=\"127.0.0.1\" multicast=\"false\"/></Interfaces>"
      "<AllowMulticast>false</AllowMulticast>"
      "</General>"
      "<Discovery>"
      "<ParticipantIndex>auto</ParticipantIndex>"
      "<MaxAutoParticipantIndex>",
      kMaxAutoParticipantIndex,
      "</MaxAutoParticipantIndex>"
      "<Peers><Peer address=\"127.0.0.1\"/></Peers>"
      "</Discovery>"
      "</Domain></CycloneDDS>");
}

absl::Status CheckProfileText(absl::string_view text, int domain_id, absl::string_view path) {
  const std::string xml = StripXmlComments(text);
  if (xml.find("<CycloneDDS") == std::string::npos) {
    return absl::InvalidArgumentError(
        absl::StrCat("cyclonedds profile '", path, "' has no <CycloneDDS> element"));
  }
  if (!HasDomainElementFor(xml, domain_id)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "cyclonedds profile '", path, "' has no <Domain> element for domain ", domain_id,
        " (id=\"any\" or id=\"", domain_id,
        "\"); Cyclone would ignore the file and use its defaults (every interface, multicast)"));
  }
  if (xml.find("<NetworkInterface") == std::string::npos) {
    return absl::InvalidArgumentError(absl::StrCat(
        "cyclonedds profile '", path,
        "' must choose the interface (General/Interfaces/NetworkInterface); Cyclone's default "
        "uses every interface"));
  }
  if (xml.find("<AllowMulticast") == std::string::npos) {
    return absl::InvalidArgumentError(
        absl::StrCat("cyclonedds profile '", path,
                     "' must set General/AllowMulticast; Cyclone's default multicasts discovery"));
  }
  return absl::OkStatus();
}

absl::StatusOr<DomainConfig> ResolveDomainConfig(const BusOptions& options) {
  if (options.domain_id < 0 || options.domain_id > kMaxDomainId) {
    return absl::InvalidArgumentError(
        absl::StrCat("BusOptions.domain_id must be in [0, ", kMaxDomainId,
                     "] for cyclonedds (RTPS port mapping), got ", options.domain_id));
  }
  std::string security;
  if (!options.security_dir.empty()) {
    std::error_code ec;
    std::filesystem::path dir = std::filesystem::weakly_canonical(options.security_dir, ec);
    if (ec) dir = options.security_dir;
    security = absl::StrCat("role '", options.security_role, "' of '", dir.string(), "'");
  }
  if (options.profile_path.empty()) {
    return DomainConfig{LoopbackConfigXml(), "built-in loopback", std::move(security)};
  }
  auto text = ReadProfile(options.profile_path);
  if (!text.ok()) return text.status();
  COSAFE_RETURN_IF_ERROR(CheckProfileText(*text, options.domain_id, options.profile_path));
  return DomainConfig{*std::move(text), options.profile_path, std::move(security)};
}

absl::StatusOr<std::unique_ptr<DomainLease>> DomainLease::Acquire(int domain_id,
                                                                  const DomainConfig& config) {
  Registry& r = GetRegistry();
  std::lock_guard<std::mutex> lock(r.mu);
  auto it = r.domains.find(domain_id);
  if (it != r.domains.end()) {
    if (it->second.xml != config.xml) {
      return absl::FailedPreconditionError(absl::StrCat(
          "cyclonedds domain ", domain_id, " already runs in this process with the configuration '",
          it->second.source, "'; a bus with '", config.source, "' cannot join it"));
    }
    if (it->second.security != config.security) {
      auto describe = [](const std::string& s) {
        return s.empty() ? std::string("without DDS Security") : absl::StrCat("with DDS Security as ", s);
      };
      return absl::FailedPreconditionError(absl::StrCat(
          "cyclonedds domain ", domain_id, " already runs in this process ",
          describe(it->second.security), "; a bus ", describe(config.security),
          " cannot join it: Cyclone DDS 0.10 keeps one local permission set per domain "
          "(its access-control plugin would give this bus the other one's rights), so use "
          "another process or domain id"));
    }
    ++it->second.refs;
    return std::unique_ptr<DomainLease>(new DomainLease(domain_id));
  }
  LogCapture capture;
  dds_set_log_sink(&CaptureLog, &capture);
  const dds_entity_t handle =
      dds_create_domain(static_cast<dds_domainid_t>(domain_id), config.xml.c_str());
  dds_set_log_sink(nullptr, nullptr);
  if (handle == DDS_RETCODE_PRECONDITION_NOT_MET) {
    return absl::FailedPreconditionError(absl::StrCat(
        "cyclonedds domain ", domain_id,
        " already exists in this process but was not created by the cyclonedds backend "
        "(its configuration is unknown)"));
  }
  if (handle < 0) {
    const std::string detail =
        capture.text.empty() ? std::string(dds_strretcode(handle)) : capture.text;
    return absl::InvalidArgumentError(absl::StrCat("Cyclone DDS rejected the configuration '",
                                                   config.source, "' for domain ", domain_id, ": ",
                                                   detail));
  }
  DomainEntry& entry = r.domains[domain_id];
  entry.handle = handle;
  entry.xml = config.xml;
  entry.source = config.source;
  entry.security = config.security;
  entry.refs = 1;
  COSAFE_LOG_DEBUG("transport(cyclonedds): domain {} created from {}", domain_id, config.source);
  return std::unique_ptr<DomainLease>(new DomainLease(domain_id));
}

DomainLease::~DomainLease() {
  Registry& r = GetRegistry();
  std::lock_guard<std::mutex> lock(r.mu);
  auto it = r.domains.find(domain_id_);
  if (it == r.domains.end() || --it->second.refs > 0) return;
  const dds_return_t rc = dds_delete(it->second.handle);
  if (rc < 0) {
    COSAFE_LOG_WARN("transport(cyclonedds): deleting domain {}: {}", domain_id_,
                    dds_strretcode(rc));
  }
  r.domains.erase(it);
}

absl::Status DomainLease::ClaimTopic(const std::string& topic, MessageType type) {
  Registry& r = GetRegistry();
  std::lock_guard<std::mutex> lock(r.mu);
  DomainEntry& entry = r.domains.at(domain_id_);
  auto [it, inserted] = entry.topics.emplace(topic, type);
  if (!inserted && it->second != type) {
    return absl::InvalidArgumentError(absl::StrCat("topic '", topic, "' carries ",
                                                   MessageTypeName(it->second), ", not ",
                                                   MessageTypeName(type)));
  }
  return absl::OkStatus();
}

}  // namespace cosafe::transport::cyclonedds
