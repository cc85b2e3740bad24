// cosafe-loop-bench: the distributed loop's step latency next to Cyclone's
// ddsperf ping/pong (loop_bench.h). Run it in a loopback-only namespace:
//   tools/netns-run build/release/bench/loop/cosafe-loop-bench --transport fastdds
// Prints a table, then as its last line one JSON object. Exit 0 when the
// bench ran (targets missed or not), 1 on any error.
#include <cstdio>
#include <string>

#include "CLI/CLI.hpp"
#include "bench/loop/loop_bench.h"

int main(int argc, char** argv) {
  CLI::App app{
      "cosafe-loop-bench: env-sim -> policy-server -> safety-filter -> env-sim step "
      "latency over DDS, with ddsperf ping/pong as the reference"};
  cosafe::bench::LoopBenchOptions options;
  options.policy_server_bin = COSAFE_POLICY_SERVER_BIN;
  options.safety_filter_bin = COSAFE_SAFETY_FILTER_BIN;
  options.experiment = std::string(COSAFE_SOURCE_DIR) + "/examples/quickstart.yaml";
  options.ddsperf = "/usr/bin/ddsperf";
  std::string bin_dir;
  bool no_ddsperf = false;
  bool json_only = false;
  app.add_option("--transport", options.transport, "fastdds or cyclonedds")
      ->required()
      ->check(CLI::IsMember({"fastdds", "cyclonedds"}));
  app.add_option("--samples", options.samples, "measured steps")->capture_default_str();
  app.add_option("--warmup", options.warmup, "unmeasured steps first")->capture_default_str();
  app.add_option("--num-envs", options.num_envs, "envs per ObservationBatch")
      ->capture_default_str();
  app.add_option("--domain", options.domain, "DDS domain id")->capture_default_str();
  app.add_option("--bin-dir", bin_dir,
                 "directory holding cosafe-policy-server and cosafe-safety-filter (default: "
                 "the ones of this build)");
  app.add_option("--experiment", options.experiment, "experiment YAML for the services")
      ->capture_default_str();
  app.add_option("--ddsperf", options.ddsperf, "Cyclone's ddsperf")->capture_default_str();
  app.add_flag("--no-ddsperf", no_ddsperf, "skip the ddsperf reference run");
  app.add_flag("--allow-host-network", options.allow_host_network,
               "run outside a loopback-only network namespace");
  app.add_option("--log-dir", options.log_dir,
                 "where the children's output goes (default: a new /tmp directory)");
  app.add_option("--raw-csv", options.raw_csv,
                 "write every measured step's round trip (step,round_trip_us) to FILE");
  app.add_flag("--json-only", json_only, "print only the JSON line");
  CLI11_PARSE(app, argc, argv);
  if (!bin_dir.empty()) {
    options.policy_server_bin = bin_dir + "/cosafe-policy-server";
    options.safety_filter_bin = bin_dir + "/cosafe-safety-filter";
  }
  if (no_ddsperf) options.ddsperf.clear();

  absl::StatusOr<cosafe::bench::LoopBenchResult> result = cosafe::bench::RunLoopBench(options);
  if (!result.ok()) {
    std::fprintf(stderr, "cosafe-loop-bench: %s\n", result.status().ToString().c_str());
    return 1;
  }
  if (!json_only) std::printf("%s", cosafe::bench::FormatTable(options, *result).c_str());
  std::printf("%s\n", cosafe::bench::FormatJson(options, *result).c_str());
  return 0;
}
