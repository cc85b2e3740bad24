// Fast DDS QoS for the "fastdds" backend: the loopback-only participant
// (DESIGN.md "Network rule", ../shared/notes/dds.md) and the mapping of a
// QosProfile (qos.h) to DataWriterQos / DataReaderQos.
//
// Participant: built IN CODE, never from Fast DDS's default QoS (which, read
// before profiles are loaded, is "every interface + multicast"):
// use_builtin_transports = false, one UDPv4 transport whitelisting
// 127.0.0.1, 127.0.0.1 locators for metatraffic unicast, default unicast and
// initial peers, no multicast locator anywhere, no shared memory. A profile
// file (BusOptions::profile_path) is loaded explicitly; it must define the
// participant profile kFastDdsParticipantProfile and loading must succeed,
// else the bus refuses to start with an error naming the file. Whatever its
// origin, the QoS handed to create_participant is checked first by
// CheckLoopbackOnly, because a Fast DDS mistake only logs: a wrong XML path
// falls back to defaults, and DEFAULT_FASTRTPS_PROFILES.xml in the working
// directory is loaded silently (it cannot change a QoS built here).
//
// Endpoints (writer / reader):
//   reliability  -> RELIABLE / BEST_EFFORT; the writer's max_blocking_time is
//                   one publish slice (kPublishSlice, or less): the backend
//                   retries a timed-out write until QosProfile::
//                   max_blocking_time, so Stop() can interrupt a blocked
//                   Publish within one slice (bus.h shutdown rules).
//   durability   -> VOLATILE / TRANSIENT_LOCAL.
//   history      -> writer: KEEP_LAST(depth) or KEEP_ALL; resource limits
//                   per instance only (depth, or KeepAllWriterHistory(
//                   max_queue) for keep-all, see below), any number of
//                   instances: Fast DDS 2.9 keeps an instance
//                   slot busy while it holds acknowledged samples, so a
//                   finite max_instances would block the next key forever.
//                   A transient-local writer therefore keeps depth (keep-
//                   last) or 2 x max_queue (keep-all) samples PER INSTANCE for
//                   late joiners (inproc caps the total at max_queue).
//                   reader: a reliable keep-all reader is KEEP_ALL with
//                   max_queue samples per instance: when full it stops
//                   acknowledging, which is how DDS back-pressures the writer
//                   (Publish -> DeadlineExceeded). Every other reader never
//                   back-pressures, so its DDS history is unbounded and the
//                   backend's own queue applies keep-last / drop rules and
//                   counts what it discards.
//   Keep-all writer and acknowledgements: a Fast DDS 2.9 writer keeps a
//   sample until every reliable reader acknowledged it, and readers
//   acknowledge only in answer to a heartbeat. With unlimited max_samples
//   (required by unlimited instances) its RTPS history is never "full", so
//   it piggybacks no heartbeat on the data (only every send-buffer-size
//   bytes, 4 MB here): acks come once per periodic heartbeat. With a writer
//   history of max_queue and a 5 ms heartbeat, any topic faster than
//   max_queue / 5 ms (3.2 kHz for "command") filled it and write blocked
//   until the next heartbeat's ack: 1-5 ms stalls on 5-10 % of the
//   distributed loop's steps (docs/BENCHMARKS.md, cosafe-loop-bench). Now
//   the writer holds kKeepAllWriterHistoryFactor x max_queue samples and
//   heartbeats every kHeartbeatPeriod, i.e. up to 16 kHz for "command"
//   before a write waits on an ack. Back-pressure still comes from the
//   reader (its history of max_queue stops acknowledging when full), so a
//   publisher facing a full reader blocks after at most 3 x max_queue
//   samples (the contract only bounds that from below). A much larger
//   writer history is worse: under sustained back-pressure the reader then
//   rejects most samples and each waits a heartbeat for its repair (a
//   256-sample slack cut a saturated 64-queue stream from ~12,000 to ~430
//   samples/s). The heartbeat runs only while samples are unacknowledged.
//   Data sharing off, XCDR1 (Fast DDS 2.9 speaks nothing else), payload
//   memory PREALLOCATED_WITH_REALLOC (sequences are unbounded), writer
//   heartbeat kHeartbeatPeriod (also: a back-pressured writer recovers
//   within one heartbeat once the reader has room again).
#pragma once

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "fastdds/dds/domain/qos/DomainParticipantQos.hpp"
#include "fastdds/dds/publisher/qos/DataWriterQos.hpp"
#include "fastdds/dds/subscriber/qos/DataReaderQos.hpp"
#include "libs/transport/bus.h"
#include "libs/transport/qos.h"

namespace cosafe::transport::fastdds_backend {

// Participant profile a profile file must define.
inline constexpr char kFastDdsParticipantProfile[] = "cosafe_participant";
// Longest single DataWriter::write wait; Publish loops over slices.
inline constexpr absl::Duration kPublishSlice = absl::Milliseconds(20);
inline constexpr absl::Duration kHeartbeatPeriod = absl::Milliseconds(2);
// A keep-all writer's history is this many times max_queue (see "Keep-all
// writer and acknowledgements" above).
inline constexpr int kKeepAllWriterHistoryFactor = 2;
// Participants per domain on one host reachable by the initial-peer
// announcements (participant ids 0..31).
inline constexpr uint32_t kMaxInitialPeersRange = 32;
// Socket buffers (bytes): room for a 1 MB PolicyUpdate burst of fragments.
inline constexpr uint32_t kSocketBufferBytes = 4u << 20;

// The built-in loopback-only participant QoS.
eprosima::fastdds::dds::DomainParticipantQos LoopbackParticipantQos(absl::string_view name);

// Loads `path` explicitly and returns its kFastDdsParticipantProfile.
// InvalidArgument naming the file if it is missing, unreadable, fails to
// parse, or lacks the profile.
absl::StatusOr<eprosima::fastdds::dds::DomainParticipantQos> ParticipantQosFromFile(
    const std::string& path);

// FailedPrecondition unless `qos` keeps the participant on loopback: no
// builtin transports, only UDPv4 transports whose interface whitelist is
// non-empty and all 127.0.0.0/8, SIMPLE discovery, non-empty metatraffic
// unicast / default unicast / initial-peer lists of UDPv4 loopback locators,
// no multicast or external locator. `origin` names where the QoS came from.
absl::Status CheckLoopbackOnly(const eprosima::fastdds::dds::DomainParticipantQos& qos,
                               absl::string_view origin);

// FailedPrecondition when an environment variable would make Fast DDS
// override the participant's discovery (ROS_DISCOVERY_SERVER,
// FASTDDS_ENVIRONMENT_FILE).
absl::Status CheckEnvironment();

// The participant QoS a bus with `options` gets: built-in or from the
// profile file, named options.participant_name, always checked; with
// options.security_dir set, plus the DDS Security properties of
// options.security_role (fastdds_security.h; an error naming the file when
// a credential is missing or unreadable).
absl::StatusOr<eprosima::fastdds::dds::DomainParticipantQos> EffectiveParticipantQos(
    const BusOptions& options);

// Per-instance history of a keep-all writer: kKeepAllWriterHistoryFactor x
// max_queue (saturating).
int KeepAllWriterHistory(int max_queue);

// True for a reader that back-pressures a reliable writer (reliable keep-all).
bool ReaderBlocksWriter(const QosProfile& reader);

eprosima::fastdds::dds::DataWriterQos WriterQos(const QosProfile& qos);
eprosima::fastdds::dds::DataReaderQos ReaderQos(const QosProfile& qos);

}  // namespace cosafe::transport::fastdds_backend
