#include "libs/transport/bus.h"

#include <map>
#include <mutex>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "libs/transport/inproc_bus.h"

namespace cosafe::transport {

bool SubscriberOptions::Accepts(MessageType type, const void* sample) const {
  if (!run_id_filter.empty() && RunIdOf(type, sample) != run_id_filter) return false;
  if (env_id_filter.has_value()) {
    const std::optional<uint32_t> env_id = EnvIdOf(type, sample);
    if (env_id.has_value() && *env_id != *env_id_filter) return false;
  }
  return true;
}

namespace {

struct Registry {
  std::mutex mu;
  std::map<std::string, BusFactory, std::less<>> factories;
};

Registry& GetRegistry() {
  static Registry* registry = [] {
    auto* r = new Registry;
    r->factories.emplace("inproc", &CreateInprocBus);
    return r;
  }();
  return *registry;
}

}  // namespace

absl::Status ValidateTopicName(absl::string_view name) {
  if (name.empty()) return absl::InvalidArgumentError("topic name must not be empty");
  if (name.size() > 200) {
    return absl::InvalidArgumentError(
        absl::StrCat("topic name has ", name.size(), " characters, at most 200"));
  }
  if (!absl::ascii_isalpha(static_cast<unsigned char>(name[0]))) {
    return absl::InvalidArgumentError(
        absl::StrCat("topic name '", name, "' must start with a letter"));
  }
  for (char c : name) {
    const auto u = static_cast<unsigned char>(c);
    if (!absl::ascii_isalnum(u) && c != '_') {
      return absl::InvalidArgumentError(
          absl::StrCat("topic name '", name, "' may hold only letters, digits and '_'"));
    }
  }
  return absl::OkStatus();
}

absl::Status Bus::ValidateSpec(absl::string_view topic, const QosProfile& qos) {
  COSAFE_RETURN_IF_ERROR(ValidateTopicName(topic));
  return qos.Validate();
}

absl::Status RegisterBusBackend(absl::string_view name, BusFactory factory) {
  if (name.empty()) return absl::InvalidArgumentError("backend name must not be empty");
  if (!factory) return absl::InvalidArgumentError("backend factory must not be empty");
  Registry& r = GetRegistry();
  std::lock_guard<std::mutex> lock(r.mu);
  if (r.factories.find(name) != r.factories.end()) {
    return absl::AlreadyExistsError(absl::StrCat("transport backend '", name, "' is already registered"));
  }
  r.factories.emplace(std::string(name), std::move(factory));
  return absl::OkStatus();
}

std::vector<std::string> BusBackendNames() {
  Registry& r = GetRegistry();
  std::lock_guard<std::mutex> lock(r.mu);
  std::vector<std::string> names;
  for (const auto& [name, factory] : r.factories) names.push_back(name);
  return names;
}

absl::StatusOr<std::unique_ptr<Bus>> CreateBus(absl::string_view backend,
                                               const BusOptions& options) {
  if (options.domain_id < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("BusOptions.domain_id must be >= 0, got ", options.domain_id));
  }
  BusFactory factory;
  {
    Registry& r = GetRegistry();
    std::lock_guard<std::mutex> lock(r.mu);
    auto it = r.factories.find(backend);
    if (it != r.factories.end()) factory = it->second;
  }
  if (!factory) {
    return absl::InvalidArgumentError(absl::StrCat("unknown transport backend '", backend,
                                                   "'; registered: ",
                                                   absl::StrJoin(BusBackendNames(), ", ")));
  }
  return factory(options);
}

}  // namespace cosafe::transport
