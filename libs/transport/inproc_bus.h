// The "inproc" backend: publishers hand shared pointers to bounded
// per-subscriber queues in the same process (no serialisation, no copy per
// subscriber).
//
// - Domains: buses created with the same BusOptions::domain_id share topics
//   (like DDS participants of one domain); a domain lives while any of its
//   buses does. A topic name carries one message type per domain.
// - Queues: one mutex + two condition variables per subscriber; a
//   publisher locks one subscriber queue at a time and never holds a topic
//   lock while waiting, so a slow subscriber back-pressures only publishers
//   that match it reliably with keep-all history.
// - QoS semantics are those of qos.h (DDS): keep-last replacement per
//   instance key, best-effort keep-all drops the incoming sample when full,
//   reliable keep-all blocks up to max_blocking_time.
// - Callback subscribers get one delivery thread each; callbacks of one
//   subscriber never run concurrently and run in arrival order.
// - Transient-local: each transient-local publisher keeps its history;
//   a transient-local subscriber joining later receives it (in publish order)
//   before any newer sample. The history dies with its publisher, as in DDS.
// - Validation runs once per published sample (not per subscriber); every
//   matched subscriber counts an invalid sample as rejected.
// - Shutdown: see bus.h. Stop() wakes blocked publishers and readers,
//   discards queued samples, then joins delivery threads (a callback that
//   destroys its own subscriber detaches its thread instead of self-joining).
#pragma once

#include <memory>

#include "absl/status/statusor.h"
#include "libs/transport/bus.h"

namespace cosafe::transport {

absl::StatusOr<std::unique_ptr<Bus>> CreateInprocBus(const BusOptions& options);

}  // namespace cosafe::transport
