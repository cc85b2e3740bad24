// The "cyclonedds" transport backend: a Bus over Cyclone DDS 0.10 (C API),
// one DDS participant per Bus, types generated from idl/cosafe.idl.
//
//   COSAFE_RETURN_IF_ERROR(cosafe::transport::RegisterCycloneDdsBackend());
//   COSAFE_ASSIGN_OR_RETURN(auto bus, CreateBus("cyclonedds", options));
//
// Configuration (network rule, DESIGN.md): every domain runs either the
// built-in loopback-only configuration or the profile file
// BusOptions.profile_path names; a file that cannot be read, would leave
// Cyclone on its defaults, or that Cyclone rejects refuses the bus, naming
// the file (cyclonedds_domain.h). Buses on one domain id in one process
// share one Cyclone domain instance.
//
// DDS Security (BusOptions::security_dir / security_role,
// cyclonedds_security.h): the participant authenticates, is access
// controlled and encrypts with the role's credentials, or is not created
// (the error quotes Cyclone's log); an endpoint its permissions do not
// grant is PermissionDenied. Cyclone 0.10 allows ONE security identity per
// domain id and process (cyclonedds_domain.h): a bus with another role, or
// none, on that domain id is refused.
//
// QoS (qos.h) maps onto DDS QoS:
// - reliability / durability as named; reliable max_blocking_time is the
//   writer's DDS max_blocking_time;
// - writer history: keep-last(depth), or keep-all; a transient-local
//   keep-all writer keeps the newest max_queue samples per instance for
//   late joiners (DDS keep-all would grow without bound);
// - reader: the DDS reader is keep-all and is drained on every arrival
//   into the subscriber's own queue, which applies keep-last per instance,
//   max_queue and the drop counting of qos.h exactly as the inproc backend.
//   A reliable keep-all subscriber is the exception: of its max_queue
//   samples, L = max(1, max_queue / 2) wait in the DDS reader (resource
//   limits max_samples = max_samples_per_instance = L) and max_queue - L in
//   its queue, so a full subscriber back-pressures DDS writers natively:
//   Publish returns DeadlineExceeded after max_blocking_time. Its
//   statistics count a sample when it leaves the DDS reader.
//   A writer in the same process that waits for room polls every 10 ms
//   (Cyclone's local-delivery retry), so it moves at most about max_queue
//   samples per 10 ms while it outruns the subscriber.
// - writers are pinned to XCDR1 (interop with Fast DDS 2.9, @final types).
// Publish refuses (InvalidArgument, naming the field) a flag byte other
// than 0/1, which Cyclone cannot serialise as a DDS boolean; every other
// invalid content is published and rejected by the subscribers.
//
// Threads: Cyclone's data-available listener (for a writer in the same
// process: the publishing thread itself) only takes samples from the DDS
// reader, converts and validates them and hands them to the queue. A
// callback-style subscriber runs its callback on a thread of its own (one
// per subscriber, in arrival order; exceptions caught and counted).
//
// Shutdown: as bus.h. Stop() closes every endpoint, discards queued
// samples and empties the DDS readers (so a writer blocked on one of this
// bus's subscribers resumes; its Publish returns Cancelled), waits for
// running callbacks, then deletes readers, writers, topics and the
// participant. A Publish blocked on a subscriber of ANOTHER bus or process
// cannot be interrupted through DDS: it returns (Cancelled) when that
// subscriber makes room or max_blocking_time ends, and Stop() waits for it.
#pragma once

#include <memory>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/transport/bus.h"

namespace cosafe::transport {

// Registers the "cyclonedds" backend with RegisterBusBackend. Idempotent
// (later calls return OK); call it from main() before CreateBus.
absl::Status RegisterCycloneDdsBackend();

// The factory registered under "cyclonedds".
absl::StatusOr<std::unique_ptr<Bus>> CreateCycloneDdsBus(const BusOptions& options);

}  // namespace cosafe::transport
