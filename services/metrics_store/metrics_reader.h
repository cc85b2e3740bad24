// MetricsReader: the read side of the metrics store, the same whether the
// data is a local SQLite file or a remote cosafe-metrics-store (issue 5:
// `cosafe runs|show|metrics|compare|report --server HOST:PORT`).
//
// The operations are exactly those of store::MetricsStore (libs/store/
// metrics_store.h) that the CLI's query commands, `cosafe report` and the
// learner's Experiments List/Get read, with the same types and semantics:
// an unknown run is NotFound, LatestMetric of a key without points is
// NotFound, QueryMetrics of an unknown key is an empty series, lists are in
// the store's order. Two readers over the same data return equal values
// for every call (tests/services/metrics_store/metrics_reader_test.cc).
//
// - StoreMetricsReader borrows (or owns) a store::MetricsStore and forwards.
// - GrpcMetricsReader speaks cosafe.metrics.v1.MetricsStore
//   (proto/cosafe/metrics/v1/metrics_service.proto) to a
//   MetricsStoreGrpcServer. Every call carries a deadline (a whole stream is
//   one call) and fails fast: no wait_for_ready, so a server that is down
//   gives Unavailable within a connection attempt, not a hang. Errors keep
//   the gRPC code and name the method and the address
//   ("metrics-store GetRun at 127.0.0.1:50051: ..."). Streamed replies are
//   reassembled: QueryMetrics column chunks into one series per key,
//   GetArtifact slices into the bytes, whose offsets, size and CRC-32 are
//   checked against the info (DataLoss naming the artifact otherwise).
//   Channels never use an HTTP proxy. Safe to share between threads (gRPC
//   stubs are).
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "libs/store/metrics_store.h"

namespace cosafe::services {

class MetricsReader {
 public:
  virtual ~MetricsReader() = default;

  // Where the data comes from, for messages: the database path or
  // "HOST:PORT" of the server.
  virtual const std::string& source() const = 0;

  // ---- experiments
  // NotFound for an unknown name.
  virtual absl::StatusOr<store::ExperimentRecord> GetExperiment(absl::string_view name) = 0;
  // By experiment id.
  virtual absl::StatusOr<std::vector<store::ExperimentRecord>> ListExperiments() = 0;

  // ---- runs
  // One run, spec included.
  virtual absl::StatusOr<store::RunRecord> GetRun(absl::string_view run_id) = 0;
  // Newest first; spec empty unless filter.include_spec.
  virtual absl::StatusOr<std::vector<store::RunRecord>> ListRuns(
      const store::RunFilter& filter) = 0;

  // ---- params and tags
  virtual absl::StatusOr<std::map<std::string, std::string>> GetParams(
      absl::string_view run_id) = 0;
  virtual absl::StatusOr<std::map<std::string, std::string>> GetTags(absl::string_view run_id) = 0;

  // ---- metrics
  // Sorted.
  virtual absl::StatusOr<std::vector<std::string>> MetricKeys(absl::string_view run_id) = 0;
  // `key`'s points with steps in `range`, by step; empty (key set) for an
  // unknown key.
  virtual absl::StatusOr<store::MetricSeries> QueryMetrics(absl::string_view run_id,
                                                           absl::string_view key,
                                                           store::StepRange range) = 0;
  // Every key's series, by key.
  virtual absl::StatusOr<std::vector<store::MetricSeries>> QueryRunMetrics(
      absl::string_view run_id) = 0;
  // The point with the highest step; NotFound if the key has none.
  virtual absl::StatusOr<store::MetricPoint> LatestMetric(absl::string_view run_id,
                                                          absl::string_view key) = 0;

  // ---- episodes, trajectories, artifacts
  // The phase's episodes by episode index.
  virtual absl::StatusOr<std::vector<store::EpisodeRecord>> GetEpisodes(
      absl::string_view run_id, store::EpisodePhase phase) = 0;
  // Every trajectory of the run, by (name, episode).
  virtual absl::StatusOr<std::vector<store::Trajectory>> GetTrajectories(
      absl::string_view run_id) = 0;
  // DataLoss if the bytes do not match their size or CRC-32.
  virtual absl::StatusOr<store::Artifact> GetArtifact(absl::string_view run_id,
                                                      absl::string_view name) = 0;
  // Info only, by name.
  virtual absl::StatusOr<std::vector<store::ArtifactInfo>> ListArtifacts(
      absl::string_view run_id) = 0;
};

// A MetricsReader over a local store.
class StoreMetricsReader final : public MetricsReader {
 public:
  // Borrows `store`, which must outlive the reader.
  explicit StoreMetricsReader(store::MetricsStore* store);
  // Owns `store`.
  explicit StoreMetricsReader(std::unique_ptr<store::MetricsStore> store);

  // The store's path.
  const std::string& source() const override;
  store::MetricsStore& store() { return *store_; }

  absl::StatusOr<store::ExperimentRecord> GetExperiment(absl::string_view name) override;
  absl::StatusOr<std::vector<store::ExperimentRecord>> ListExperiments() override;
  absl::StatusOr<store::RunRecord> GetRun(absl::string_view run_id) override;
  absl::StatusOr<std::vector<store::RunRecord>> ListRuns(const store::RunFilter& filter) override;
  absl::StatusOr<std::map<std::string, std::string>> GetParams(absl::string_view run_id) override;
  absl::StatusOr<std::map<std::string, std::string>> GetTags(absl::string_view run_id) override;
  absl::StatusOr<std::vector<std::string>> MetricKeys(absl::string_view run_id) override;
  absl::StatusOr<store::MetricSeries> QueryMetrics(absl::string_view run_id, absl::string_view key,
                                                   store::StepRange range) override;
  absl::StatusOr<std::vector<store::MetricSeries>> QueryRunMetrics(
      absl::string_view run_id) override;
  absl::StatusOr<store::MetricPoint> LatestMetric(absl::string_view run_id,
                                                  absl::string_view key) override;
  absl::StatusOr<std::vector<store::EpisodeRecord>> GetEpisodes(absl::string_view run_id,
                                                                store::EpisodePhase phase) override;
  absl::StatusOr<std::vector<store::Trajectory>> GetTrajectories(absl::string_view run_id) override;
  absl::StatusOr<store::Artifact> GetArtifact(absl::string_view run_id,
                                              absl::string_view name) override;
  absl::StatusOr<std::vector<store::ArtifactInfo>> ListArtifacts(absl::string_view run_id) override;

 private:
  std::unique_ptr<store::MetricsStore> owned_;
  store::MetricsStore* const store_;
};

struct GrpcMetricsReaderOptions {
  // The server, HOST:PORT (PORT 1..65535); required. An IPv4 literal host
  // is dialled directly (no name resolution).
  std::string target;
  // Deadline of every call (a whole stream counts as one call), ms, >= 1.
  // Default 10000.
  int64_t call_deadline_ms = 10000;
  // Largest message received, bytes, >= 2 MiB (a 1 MiB artifact slice plus
  // its header). Default 16 MiB, as the server's.
  int max_message_bytes = 16 << 20;
  // Longest wait between reconnection attempts, ms, >= 100. Default 1000.
  int max_reconnect_backoff_ms = 1000;
};

absl::Status ValidateGrpcMetricsReaderOptions(const GrpcMetricsReaderOptions& options);

// A MetricsReader over cosafe.metrics.v1 (see the top of this file).
class GrpcMetricsReader final : public MetricsReader {
 public:
  // Creates the (lazily connected) channel; nothing is sent until the
  // first call. InvalidArgument naming the field for bad options.
  static absl::StatusOr<std::unique_ptr<GrpcMetricsReader>> Create(
      GrpcMetricsReaderOptions options);
  // Create({.target = address, .call_deadline_ms = deadline_ms}).
  static absl::StatusOr<std::unique_ptr<GrpcMetricsReader>> Create(const std::string& address,
                                                                   int64_t deadline_ms);
  ~GrpcMetricsReader() override;
  GrpcMetricsReader(const GrpcMetricsReader&) = delete;
  GrpcMetricsReader& operator=(const GrpcMetricsReader&) = delete;

  // The target, HOST:PORT.
  const std::string& source() const override;

  absl::StatusOr<store::ExperimentRecord> GetExperiment(absl::string_view name) override;
  absl::StatusOr<std::vector<store::ExperimentRecord>> ListExperiments() override;
  absl::StatusOr<store::RunRecord> GetRun(absl::string_view run_id) override;
  absl::StatusOr<std::vector<store::RunRecord>> ListRuns(const store::RunFilter& filter) override;
  absl::StatusOr<std::map<std::string, std::string>> GetParams(absl::string_view run_id) override;
  absl::StatusOr<std::map<std::string, std::string>> GetTags(absl::string_view run_id) override;
  absl::StatusOr<std::vector<std::string>> MetricKeys(absl::string_view run_id) override;
  absl::StatusOr<store::MetricSeries> QueryMetrics(absl::string_view run_id, absl::string_view key,
                                                   store::StepRange range) override;
  absl::StatusOr<std::vector<store::MetricSeries>> QueryRunMetrics(
      absl::string_view run_id) override;
  absl::StatusOr<store::MetricPoint> LatestMetric(absl::string_view run_id,
                                                  absl::string_view key) override;
  absl::StatusOr<std::vector<store::EpisodeRecord>> GetEpisodes(absl::string_view run_id,
                                                                store::EpisodePhase phase) override;
  absl::StatusOr<std::vector<store::Trajectory>> GetTrajectories(absl::string_view run_id) override;
  absl::StatusOr<store::Artifact> GetArtifact(absl::string_view run_id,
                                              absl::string_view name) override;
  absl::StatusOr<std::vector<store::ArtifactInfo>> ListArtifacts(absl::string_view run_id) override;

 private:
  class Impl;  // the stub; keeps gRPC headers out of this one
  GrpcMetricsReader(GrpcMetricsReaderOptions options, std::unique_ptr<Impl> impl);
  // Every series of `run_id` streamed for `key` ("" = every key) in `range`.
  absl::StatusOr<std::vector<store::MetricSeries>> StreamMetrics(absl::string_view run_id,
                                                                 absl::string_view key,
                                                                 store::StepRange range);

  const GrpcMetricsReaderOptions options_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace cosafe::services
