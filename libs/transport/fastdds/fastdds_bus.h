// The "fastdds" transport backend: one Bus = one Fast DDS 2.9
// DomainParticipant on BusOptions::domain_id, loopback only (fastdds_qos.h),
// with the types of idl/cosafe.idl (fastddsgen, fastdds_convert.h).
//
//   COSAFE_RETURN_IF_ERROR(RegisterFastDdsBackend());  // once, from main()
//   COSAFE_ASSIGN_OR_RETURN(auto bus, CreateBus("fastdds", options));
//
// Semantics are those of bus.h and qos.h (the shared contract suite), by
// this design:
// - Receiving: the DDS listener (a Fast DDS thread) only takes samples from
//   the DataReader into the subscriber's queue: it converts, validates
//   (bad samples are counted as rejected, never delivered), filters by
//   run_id, and applies keep-last / best-effort drops (counted). It never
//   blocks: when another thread is already draining the reader it leaves a
//   note and returns. SubscriberStats count what reached the subscriber: a
//   best-effort sample lost on the wire is in neither received nor dropped.
//   A callback subscriber's callback runs on a thread of its own (one per
//   subscriber, in arrival order); an exception it throws is caught, logged
//   and counted.
// - Large samples: Fast DDS 2.9 fragments a sample bigger than a datagram
//   in synchronous publish mode too (a 1 MiB PolicyUpdate is tested), so
//   writers stay synchronous; socket buffers are kSocketBufferBytes.
// - Back-pressure: a reliable keep-all subscriber takes from DDS only while
//   its queue has room; the DDS reader (max_queue samples) then fills and
//   stops acknowledging, the writer's keep-all history fills, and Publish
//   waits in slices of kPublishSlice up to max_blocking_time before
//   returning DeadlineExceeded. Up to about 3 x max_queue samples per
//   instance can be in flight before Publish blocks (writer history, DDS
//   reader, queue), and the writer learns of room again at its next
//   heartbeat (kHeartbeatPeriod), which bounds a back-pressured stream to
//   about max_queue samples per heartbeat.
// - Shutdown (Stop, also run by the destructor): publishers are closed first
//   (a blocked Publish returns Cancelled within one slice), then
//   subscribers (queued samples discarded, a running callback finishes, the
//   delivery thread is joined), then every DDS entity is deleted
//   (delete_contained_entities, delete_participant). Handles may outlive
//   the bus.
// - Intra-process delivery is switched off process-wide (Fast DDS library
//   setting): buses of one process talk over UDP loopback like separate
//   processes do, so tests exercise the real wire path.
// - Shared memory is never enabled (no /dev/shm/fastrtps_* segments).
// - Fast DDS keeps XML profiles process-wide: a process should use one
//   profile file (loaded once, then reused by every bus naming it).
// - DDS Security (BusOptions::security_dir / security_role,
//   fastdds_security.h): the participant authenticates, is access
//   controlled and encrypts with the role's credentials, or is not created;
//   an endpoint its permissions do not grant is PermissionDenied. Several
//   buses of one process may run different roles.
#pragma once

#include <memory>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/transport/bus.h"

namespace cosafe::transport {

// Registers the "fastdds" backend with RegisterBusBackend. Idempotent; an
// error only when another factory already took the name.
absl::Status RegisterFastDdsBackend();

// The factory registered as "fastdds". InvalidArgument for bad options or a
// profile file that does not load (the message names the file); NotFound /
// PermissionDenied / InvalidArgument naming a missing or bad DDS Security
// credential;
// FailedPrecondition when the participant QoS is not loopback-only;
// Unavailable when Fast DDS cannot create the participant.
absl::StatusOr<std::unique_ptr<Bus>> CreateFastDdsBus(const BusOptions& options);

}  // namespace cosafe::transport
