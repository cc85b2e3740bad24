// cosafe-loop-bench: the step latency of the distributed control loop
// (issue "distributed mode", Benchmarks), measured against Cyclone's own
// round-trip tool.
//
// Three processes: this one plays env-sim (it publishes an ObservationBatch
// on kObservationTopic and takes the ActionBatch of the same step from
// kActionTopic, on a transport::Bus of the chosen DDS backend with the
// built-in loopback-only profile); it spawns cosafe-policy-server (random
// warm-up actions for the whole run, so it answers without a learner) and
// cosafe-safety-filter (mode none) in their one-run mode. One step at a
// time: the next observation is published only after the previous step's
// action arrived, so each sample is one full round trip
// env-sim -> policy-server -> safety-filter -> env-sim (three DDS hops).
// Afterwards, optionally, `ddsperf pong` and `ddsperf ping` (Cyclone's
// two-hop ping-pong) run on the same machine for about as long, with the
// same loopback-only configuration, as the reference.
//
// Network rule: it refuses to run unless the process's network namespace
// holds only `lo` (run it under tools/netns-run), unless
// allow_host_network. The interfaces are listed with if_nameindex(3)
// (netlink of the caller's namespace): /sys/class/net is not remounted by
// `unshare --net` and still lists the host's interfaces there.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"

namespace cosafe::bench {

struct LoopBenchOptions {
  std::string transport;             // "fastdds" or "cyclonedds"; required
  int samples = 2000;                // measured steps, >= 1; default 2000
  int warmup = 200;                  // unmeasured steps before them, >= 0; default 200
  int num_envs = 4;                  // env columns per ObservationBatch, 1..1024; default 4
  int domain = 0;                    // DDS domain id of all three processes, 0..232; default 0
  std::string run_id = "loopbench";  // run id of the samples, non-empty; default "loopbench"
  std::string policy_server_bin;     // path of cosafe-policy-server; required
  std::string safety_filter_bin;     // path of cosafe-safety-filter; required
  std::string experiment;  // experiment YAML the children and the obs shape come from; required
  std::string ddsperf;     // path of Cyclone's ddsperf; "" = skip the reference run
  bool allow_host_network = false;  // run outside a loopback-only namespace; default false
  absl::Duration ready_timeout = absl::Seconds(30);  // until the loop first answers, > 0
  absl::Duration step_timeout = absl::Seconds(2);    // per step, > 0
  absl::Duration stop_timeout = absl::Seconds(10);  // SIGTERM -> SIGKILL per child, > 0
  std::string log_dir;    // children's stdout+stderr files; "" = a new /tmp directory
  std::string raw_csv;    // "step,round_trip_us" of every measured step; "" = none
};

// InvalidArgument naming the first bad field.
absl::Status ValidateLoopBenchOptions(const LoopBenchOptions& options);

// Round-trip statistics in microseconds; percentiles by nearest rank.
struct LatencySummary {
  int64_t count = 0;
  double min_us = 0.0;
  double mean_us = 0.0;
  double median_us = 0.0;
  double p90_us = 0.0;
  double p99_us = 0.0;
  double max_us = 0.0;
};

// InvalidArgument for an empty or non-finite input.
absl::StatusOr<LatencySummary> Summarize(std::vector<double> samples_us);

// ddsperf ping's round-trip figures: ping prints one line per second,
// "... size 12 mean 15.3us min 10.9us 50% 13.3us 90% 15.2us 99% 27.8us max
// 11227.2us cnt 32784". Over the run: the cnt-weighted mean of the
// per-second medians and of the per-second 99th percentiles (ddsperf gives
// no whole-run percentiles).
struct DdsperfSummary {
  double median_us = 0.0;
  double p99_us = 0.0;
  int64_t roundtrips = 0;  // sum of cnt
  int intervals = 0;       // statistics lines used
};

// NotFound when `output` holds no statistics line; InvalidArgument for a
// malformed one.
absl::StatusOr<DdsperfSummary> ParseDdsperfPing(absl::string_view output);

// The network interfaces of the caller's namespace (if_nameindex).
absl::StatusOr<std::vector<std::string>> NetworkInterfaces();

// FailedPrecondition, listing them, unless the only interface is "lo".
absl::Status CheckLoopbackOnlyNamespace();

struct LoopBenchResult {
  LatencySummary loop;
  double loop_seconds = 0.0;   // wall time of warm-up + measured steps
  int policy_server_exit = 0;  // exit status; -signal when signalled
  int safety_filter_exit = 0;
  std::optional<DdsperfSummary> ddsperf;  // absent without options.ddsperf
  int ddsperf_seconds = 0;                // -D of the ping run
  std::string log_dir;                    // where the children's output went
  std::vector<double> round_trips_us;     // every measured step, in order
};

// Runs the bench (see the file comment). Errors: FailedPrecondition outside
// a loopback-only namespace, Unavailable when the loop never answered
// within ready_timeout or a child died, DeadlineExceeded when a step got no
// action within step_timeout; the children are stopped in every case.
absl::StatusOr<LoopBenchResult> RunLoopBench(const LoopBenchOptions& options);

// Human-readable table (several lines, ends with a newline).
std::string FormatTable(const LoopBenchOptions& options, const LoopBenchResult& result);

// One line of JSON (no newline): transport, samples, median_us, p99_us,
// ddsperf_median_us, ddsperf_p99_us, ratio_median (null without ddsperf),
// then ratio_p99, min/mean/p90/max_us, warmup, num_envs, the children's exit
// statuses and whether the targets (median <= 2.5x ddsperf's,
// p99 < 1000 us) are met.
std::string FormatJson(const LoopBenchOptions& options, const LoopBenchResult& result);

// The targets.
inline constexpr double kTargetMedianRatio = 2.5;
inline constexpr double kTargetP99Us = 1000.0;

}  // namespace cosafe::bench
