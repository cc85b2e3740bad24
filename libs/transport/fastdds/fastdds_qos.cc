#include "libs/transport/fastdds/fastdds_qos.h"

#include <arpa/inet.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <limits>
#include <memory>
#include <mutex>
#include <optional>
#include <system_error>

#include "absl/strings/str_cat.h"
#include "fastdds/dds/domain/DomainParticipantFactory.hpp"
#include "fastdds/rtps/common/Locator.h"
#include "fastdds/rtps/transport/UDPv4TransportDescriptor.h"
#include "fastrtps/utils/IPLocator.h"
#include "libs/core/logging.h"
#include "libs/transport/dds_security.h"
#include "libs/transport/fastdds/fastdds_security.h"
#include "libs/transport/netns_guard.h"

namespace cosafe::transport::fastdds_backend {
namespace {

namespace dds = eprosima::fastdds::dds;
namespace rtps = eprosima::fastrtps::rtps;
using eprosima::fastdds::rtps::UDPv4TransportDescriptor;
using eprosima::fastrtps::Duration_t;
using eprosima::fastrtps::types::ReturnCode_t;

constexpr char kLoopback[] = "127.0.0.1";

rtps::Locator_t LoopbackLocator() {
  rtps::Locator_t l;
  l.kind = LOCATOR_KIND_UDPv4;
  l.port = 0;  // 0: Fast DDS fills in the well-known port of the domain / participant
  rtps::IPLocator::setIPv4(l, kLoopback);
  return l;
}

Duration_t ToDuration(absl::Duration d) {
  if (d < absl::ZeroDuration()) d = absl::ZeroDuration();
  const int64_t ns = absl::ToInt64Nanoseconds(d);
  return Duration_t(static_cast<int32_t>(ns / 1'000'000'000),
                    static_cast<uint32_t>(ns % 1'000'000'000));
}

// 127.0.0.0/8, or a veth subnet of an isolated network namespace (the
// partition tests' own namespaces; libs/transport/netns_guard.h).
bool IsLoopbackAddress(const std::string& text) { return IsLoopbackOrIsolatedVethAddress(text); }

std::string Describe(const rtps::Locator_t& l) {
  if (l.kind == LOCATOR_KIND_UDPv4) {
    return absl::StrCat("UDPv4 ", rtps::IPLocator::toIPv4string(l), ":", l.port);
  }
  return absl::StrCat("locator of kind ", l.kind);
}

// Every locator of `list` is UDPv4 on 127.0.0.0/8 and not multicast; the
// list is non-empty when `required`.
absl::Status CheckLocators(const rtps::LocatorList_t& list, absl::string_view what, bool required,
                           absl::string_view origin) {
  if (required && list.empty()) {
    return absl::FailedPreconditionError(
        absl::StrCat("Fast DDS participant QoS from ", origin, ": ", what,
                     " is empty (it must list 127.0.0.1, else Fast DDS picks every interface)"));
  }
  for (const rtps::Locator_t& l : list) {
    if (l.kind != LOCATOR_KIND_UDPv4 || rtps::IPLocator::isMulticast(l) ||
        !IsLoopbackAddress(rtps::IPLocator::toIPv4string(l))) {
      return absl::FailedPreconditionError(absl::StrCat(
          "Fast DDS participant QoS from ", origin, ": ", what, " holds ", Describe(l),
          "; only UDPv4 127.0.0.0/8 is allowed (or, in an isolated network namespace, a veth "
          "subnet)"));
    }
  }
  return absl::OkStatus();
}

absl::Status RequireNoLocators(const rtps::LocatorList_t& list, absl::string_view what,
                               absl::string_view origin) {
  if (list.empty()) return absl::OkStatus();
  return absl::FailedPreconditionError(absl::StrCat("Fast DDS participant QoS from ", origin, ": ",
                                                    what, " must be empty, holds ",
                                                    Describe(*list.begin())));
}

// Limits per instance only (0 = unlimited). Fast DDS 2.9 never frees an
// instance slot of a writer history while it holds (even acknowledged)
// samples, and requires max_samples unlimited when max_instances is, so a
// finite instance count would make a writer refuse every new key forever
// once that many keys hold samples.
void SetLimits(dds::ResourceLimitsQosPolicy& rl, int per_instance) {
  rl.max_samples = 0;
  rl.max_instances = 0;
  rl.max_samples_per_instance = std::max(per_instance, 0);
  rl.allocated_samples = per_instance > 0 ? std::min(per_instance, 16) : 16;
}

}  // namespace

dds::DomainParticipantQos LoopbackParticipantQos(absl::string_view name) {
  dds::DomainParticipantQos qos;  // constructor defaults, never the factory's default QoS
  qos.name(std::string(name));
  qos.transport().use_builtin_transports = false;
  auto udp = std::make_shared<UDPv4TransportDescriptor>();
  udp->interfaceWhiteList = {kLoopback};
  udp->maxInitialPeersRange = kMaxInitialPeersRange;
  udp->sendBufferSize = kSocketBufferBytes;
  udp->receiveBufferSize = kSocketBufferBytes;
  qos.transport().user_transports = {udp};
  qos.transport().send_socket_buffer_size = kSocketBufferBytes;
  qos.transport().listen_socket_buffer_size = kSocketBufferBytes;

  rtps::BuiltinAttributes& builtin = qos.wire_protocol().builtin;
  builtin.discovery_config.discoveryProtocol = rtps::DiscoveryProtocol_t::SIMPLE;
  builtin.avoid_builtin_multicast = true;
  builtin.metatrafficUnicastLocatorList.clear();
  builtin.metatrafficUnicastLocatorList.push_back(LoopbackLocator());
  builtin.metatrafficMulticastLocatorList.clear();
  builtin.initialPeersList.clear();
  builtin.initialPeersList.push_back(LoopbackLocator());
  qos.wire_protocol().default_unicast_locator_list.clear();
  qos.wire_protocol().default_unicast_locator_list.push_back(LoopbackLocator());
  qos.wire_protocol().default_multicast_locator_list.clear();
  return qos;
}

absl::StatusOr<dds::DomainParticipantQos> ParticipantQosFromFile(const std::string& path) {
  // Fast DDS keeps loaded XML profiles process-wide and refuses a second
  // definition of a profile name, so each file is loaded once.
  static std::mutex* mu = new std::mutex;
  static auto* loaded = new std::vector<std::string>;
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    return absl::InvalidArgumentError(
        absl::StrCat("BusOptions.profile_path: Fast DDS profile file '", path,
                     "' does not exist or is not a regular file; refusing to start"));
  }
  dds::DomainParticipantFactory* factory = dds::DomainParticipantFactory::get_instance();
  std::lock_guard<std::mutex> lock(*mu);
  if (std::find(loaded->begin(), loaded->end(), path) == loaded->end()) {
    if (factory->load_XML_profiles_file(path) != ReturnCode_t::RETCODE_OK) {
      return absl::InvalidArgumentError(absl::StrCat(
          "BusOptions.profile_path: Fast DDS could not load profile file '", path,
          "' (malformed XML, or a profile or transport id already defined by another file "
          "loaded in this process); refusing to start"));
    }
    loaded->push_back(path);
  }
  dds::DomainParticipantQos qos;
  if (factory->get_participant_qos_from_profile(kFastDdsParticipantProfile, qos) !=
      ReturnCode_t::RETCODE_OK) {
    return absl::InvalidArgumentError(absl::StrCat(
        "BusOptions.profile_path: Fast DDS profile file '", path,
        "' defines no participant profile '", kFastDdsParticipantProfile, "'; refusing to start"));
  }
  return qos;
}

absl::Status CheckLoopbackOnly(const dds::DomainParticipantQos& qos, absl::string_view origin) {
  const std::string prefix = absl::StrCat("Fast DDS participant QoS from ", origin, ": ");
  if (qos.transport().use_builtin_transports) {
    return absl::FailedPreconditionError(absl::StrCat(
        prefix,
        "builtin transports are enabled (UDPv4 on every interface, multicast discovery, "
        "shared memory); refusing to start"));
  }
  if (qos.transport().user_transports.empty()) {
    return absl::FailedPreconditionError(absl::StrCat(prefix, "no transport is configured"));
  }
  for (const auto& t : qos.transport().user_transports) {
    const auto* udp = dynamic_cast<const UDPv4TransportDescriptor*>(t.get());
    if (udp == nullptr) {
      return absl::FailedPreconditionError(absl::StrCat(
          prefix, "only UDPv4 transports are allowed (no TCP, UDPv6 or shared memory)"));
    }
    if (udp->interfaceWhiteList.empty()) {
      return absl::FailedPreconditionError(
          absl::StrCat(prefix,
                       "a UDPv4 transport has an empty interfaceWhiteList (= every interface); it "
                       "must whitelist 127.0.0.1"));
    }
    for (const std::string& itf : udp->interfaceWhiteList) {
      if (!IsLoopbackAddress(itf)) {
        return absl::FailedPreconditionError(
            absl::StrCat(prefix, "UDPv4 interfaceWhiteList holds '", itf,
                         "', a non-loopback interface; only 127.0.0.0/8 is allowed (or, "
                         "in an isolated network namespace, a veth subnet)"));
      }
    }
  }
  const rtps::BuiltinAttributes& builtin = qos.wire_protocol().builtin;
  if (builtin.discovery_config.discoveryProtocol != rtps::DiscoveryProtocol_t::SIMPLE) {
    return absl::FailedPreconditionError(
        absl::StrCat(prefix, "only SIMPLE discovery is allowed (no discovery server)"));
  }
  COSAFE_RETURN_IF_ERROR(CheckLocators(builtin.metatrafficUnicastLocatorList,
                                       "metatrafficUnicastLocatorList", true, origin));
  COSAFE_RETURN_IF_ERROR(CheckLocators(builtin.initialPeersList, "initialPeersList", true, origin));
  COSAFE_RETURN_IF_ERROR(CheckLocators(qos.wire_protocol().default_unicast_locator_list,
                                       "defaultUnicastLocatorList", true, origin));
  COSAFE_RETURN_IF_ERROR(RequireNoLocators(builtin.metatrafficMulticastLocatorList,
                                           "metatrafficMulticastLocatorList", origin));
  COSAFE_RETURN_IF_ERROR(RequireNoLocators(qos.wire_protocol().default_multicast_locator_list,
                                           "defaultMulticastLocatorList", origin));
  if (!builtin.metatraffic_external_unicast_locators.empty() ||
      !qos.wire_protocol().default_external_unicast_locators.empty()) {
    return absl::FailedPreconditionError(absl::StrCat(prefix, "external locators are not allowed"));
  }
  return absl::OkStatus();
}

absl::Status CheckEnvironment() {
  for (const char* var : {"ROS_DISCOVERY_SERVER", "FASTDDS_ENVIRONMENT_FILE"}) {
    const char* value = std::getenv(var);
    if (value != nullptr && value[0] != '\0') {
      return absl::FailedPreconditionError(
          absl::StrCat("environment variable ", var, "='", value,
                       "' would make Fast DDS override the loopback-only discovery; unset it"));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<dds::DomainParticipantQos> EffectiveParticipantQos(const BusOptions& options) {
  COSAFE_RETURN_IF_ERROR(CheckEnvironment());
  // Load the default XML files now (the factory would on the first
  // create_participant): they may set library settings, never our QoS.
  dds::DomainParticipantFactory* factory = dds::DomainParticipantFactory::get_instance();
  if (factory->load_profiles() != ReturnCode_t::RETCODE_OK) {
    COSAFE_LOG_WARN(
        "transport(fastdds): Fast DDS failed to load its default XML profiles "
        "(DEFAULT_FASTRTPS_PROFILES.xml / FASTRTPS_DEFAULT_PROFILES_FILE); they are not used");
  }
  dds::DomainParticipantQos qos;
  std::string origin;
  if (options.profile_path.empty()) {
    qos = LoopbackParticipantQos(options.participant_name);
    origin = "the built-in loopback profile";
  } else {
    COSAFE_ASSIGN_OR_RETURN(qos, ParticipantQosFromFile(options.profile_path));
    qos.name(options.participant_name);
    origin = absl::StrCat("profile file '", options.profile_path, "'");
  }
  COSAFE_RETURN_IF_ERROR(CheckLoopbackOnly(qos, origin));
  COSAFE_ASSIGN_OR_RETURN(std::optional<DdsSecurityFiles> security, ResolveDdsSecurity(options));
  if (security.has_value()) {
    COSAFE_RETURN_IF_ERROR(AddSecurityProperties(*security, origin, &qos));
  }
  return qos;
}

int KeepAllWriterHistory(int max_queue) {
  return std::min(max_queue, std::numeric_limits<int>::max() / kKeepAllWriterHistoryFactor) *
         kKeepAllWriterHistoryFactor;
}

bool ReaderBlocksWriter(const QosProfile& reader) {
  return reader.reliability == Reliability::kReliable && reader.history == HistoryKind::kKeepAll;
}

dds::DataWriterQos WriterQos(const QosProfile& q) {
  dds::DataWriterQos w;
  const bool reliable = q.reliability == Reliability::kReliable;
  w.reliability().kind =
      reliable ? dds::RELIABLE_RELIABILITY_QOS : dds::BEST_EFFORT_RELIABILITY_QOS;
  w.reliability().max_blocking_time = ToDuration(std::min(q.max_blocking_time, kPublishSlice));
  w.durability().kind = q.durability == Durability::kTransientLocal
                            ? dds::TRANSIENT_LOCAL_DURABILITY_QOS
                            : dds::VOLATILE_DURABILITY_QOS;
  if (q.history == HistoryKind::kKeepLast) {
    w.history().kind = dds::KEEP_LAST_HISTORY_QOS;
    w.history().depth = q.depth;
    SetLimits(w.resource_limits(), /*per_instance=*/q.depth);
  } else {
    w.history().kind = dds::KEEP_ALL_HISTORY_QOS;
    SetLimits(w.resource_limits(), /*per_instance=*/KeepAllWriterHistory(q.max_queue));
  }
  w.publish_mode().kind = dds::SYNCHRONOUS_PUBLISH_MODE;
  w.data_sharing().off();
  w.representation().m_value = {dds::XCDR_DATA_REPRESENTATION};
  w.endpoint().history_memory_policy =
      eprosima::fastrtps::rtps::PREALLOCATED_WITH_REALLOC_MEMORY_MODE;
  w.reliable_writer_qos().times.heartbeatPeriod = ToDuration(kHeartbeatPeriod);
  w.reliable_writer_qos().times.nackResponseDelay = ToDuration(absl::ZeroDuration());
  return w;
}

dds::DataReaderQos ReaderQos(const QosProfile& q) {
  dds::DataReaderQos r;
  r.reliability().kind = q.reliability == Reliability::kReliable ? dds::RELIABLE_RELIABILITY_QOS
                                                                 : dds::BEST_EFFORT_RELIABILITY_QOS;
  r.durability().kind = q.durability == Durability::kTransientLocal
                            ? dds::TRANSIENT_LOCAL_DURABILITY_QOS
                            : dds::VOLATILE_DURABILITY_QOS;
  r.history().kind = dds::KEEP_ALL_HISTORY_QOS;
  if (ReaderBlocksWriter(q)) {
    SetLimits(r.resource_limits(), /*per_instance=*/q.max_queue);
  } else {
    // The listener drains the DDS history at once; the backend's queue
    // applies the QoS and counts what it drops.
    SetLimits(r.resource_limits(), /*per_instance=*/0);
  }
  r.reliable_reader_qos().times.heartbeatResponseDelay = ToDuration(absl::ZeroDuration());
  r.data_sharing().off();
  r.type_consistency().representation.m_value = {dds::XCDR_DATA_REPRESENTATION};
  r.endpoint().history_memory_policy =
      eprosima::fastrtps::rtps::PREALLOCATED_WITH_REALLOC_MEMORY_MODE;
  return r;
}

}  // namespace cosafe::transport::fastdds_backend
