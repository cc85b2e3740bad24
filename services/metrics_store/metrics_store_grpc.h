// The gRPC front end of the metrics store: serves cosafe.metrics.v1.
// MetricsStore (proto/cosafe/metrics/v1/metrics_service.proto) over a
// borrowed MetricsStoreService, plus the standard grpc.health.v1 health
// service and server reflection.
//
// Reads (Get*, List*, MetricKeys, QueryMetrics, LatestMetric) run on a
// second, read-only connection to the same file, so that queries do not
// queue behind the writers (issue 9: queries stay fast under 8 streaming
// clients); WAL gives them the last committed state.
//
// Every handler validates its request first (INVALID_ARGUMENT naming the
// proto field, e.g. "MetricBatch.points[3].value must be finite, got nan")
// so that a bad request writes nothing, then calls libs/store directly: a
// MetricBatch is one store transaction, committed before the next batch of
// the stream is read, so LogMetricsResponse counts only committed points.
// absl::Status codes map one to one onto grpc::StatusCode (the canonical
// codes share their numbers); the conversion happens only in the handlers.
//
// Streams follow the proto: QueryMetrics sends column chunks of at most
// max_points_per_chunk points, PutArtifact accumulates 1 MiB slices and
// writes once when the stream ends with the promised size (and CRC),
// GetArtifact sends the info with the first slice. A call cancelled by the
// client or by Stop() writes nothing further.
//
// Storage faults (issue 9) keep libs/store's codes and messages, which name
// the cause and say that nothing was written: a full disk is
// RESOURCE_EXHAUSTED ("... database or disk is full"), a read-only database
// (opened so, or a write-protected file) FAILED_PRECONDITION ("... is
// read-only ..."), SQLite busy/IO UNAVAILABLE. The failed transaction is
// rolled back, everything committed before stays, the server keeps serving
// (reads work) and logs the fault. A LogMetrics stream that fails part-way
// sends the number of its batches already committed as trailing metadata
// kBatchesWrittenKey, so that a retrying client resends only the rest.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "grpcpp/server.h"
#include "services/metrics_store/metrics_store_service.h"

namespace cosafe::services {

// Trailing metadata of a failed LogMetrics stream: its committed batches, decimal.
inline constexpr char kBatchesWrittenKey[] = "cosafe-batches-written";

struct MetricsStoreGrpcOptions {
  // HOST:PORT to bind; PORT 0 lets the OS choose (see port()). Default
  // "127.0.0.1:0": loopback only.
  std::string listen = "127.0.0.1:0";
  // Largest message sent or received, bytes; >= 2 MiB so that a 1 MiB
  // artifact slice plus its header fits. Default 16 MiB (large trajectories,
  // ListRuns with specs).
  int max_message_bytes = 16 << 20;
  // Time Stop() lets in-flight calls finish before cancelling them, ms,
  // >= 0. Default 1000.
  int64_t shutdown_grace_ms = 1000;
};

absl::Status ValidateMetricsStoreGrpcOptions(const MetricsStoreGrpcOptions& options);

class MetricsStoreGrpcServer {
 public:
  // `service` is borrowed and must outlive the server; its store serves
  // every call.
  static absl::StatusOr<std::unique_ptr<MetricsStoreGrpcServer>> Create(
      MetricsStoreService* service, MetricsStoreGrpcOptions options);
  ~MetricsStoreGrpcServer();
  MetricsStoreGrpcServer(const MetricsStoreGrpcServer&) = delete;
  MetricsStoreGrpcServer& operator=(const MetricsStoreGrpcServer&) = delete;

  // Binds and starts serving; Unavailable if the address cannot be bound,
  // FailedPrecondition on a second call.
  absl::Status Start();
  // Marks the health status NOT_SERVING, lets in-flight calls run for
  // shutdown_grace_ms, cancels the rest and returns once every handler has
  // returned. Idempotent; also run by the destructor.
  void Stop();
  // Blocks until Stop() (from another thread) has shut the server down.
  void Wait();

  // The bound port (the OS's choice for PORT 0); 0 before Start().
  int port() const { return port_; }
  // "HOST:PORT" with the bound port.
  std::string address() const;

 private:
  class Handlers;
  MetricsStoreGrpcServer(MetricsStoreService* service, MetricsStoreGrpcOptions options,
                         std::string host);

  MetricsStoreService* const service_;
  const MetricsStoreGrpcOptions options_;
  const std::string host_;
  std::unique_ptr<store::MetricsStore> read_store_;  // null: reads use the service's store
  std::unique_ptr<Handlers> handlers_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;
  bool stopped_ = false;
};

// Splits "HOST:PORT" (PORT 0..65535; "[v6]:PORT" accepted); InvalidArgument
// naming `field` otherwise.
absl::Status ParseHostPort(absl::string_view field, absl::string_view address, std::string* host,
                           int* port);

}  // namespace cosafe::services
