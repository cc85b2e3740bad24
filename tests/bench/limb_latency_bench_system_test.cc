// cosafe-limb-latency-bench end to end on both DDS vendors (inside
// netns-run): the gateway answers at the sensor rate and the
// sensor-to-command latency is measured. The test's limit on p99 is loose
// (a loaded 2-core CI machine); the 5 ms target is checked by the benchmark
// itself (docs/BENCHMARKS.md).
#include <regex>
#include <string>

#include "gtest/gtest.h"
#include "tests/support/run_command.h"

namespace {

double Field(const std::string& out, const std::string& key) {
  std::smatch m;
  if (!std::regex_search(out, m, std::regex("\"" + key + "\": ([0-9.]+)"))) return -1.0;
  return std::stod(m[1]);
}

class LimbLatencyBench : public ::testing::TestWithParam<std::string> {};

TEST_P(LimbLatencyBench, AnswersEverySensorSampleAndMeasuresTheLatency) {
  const cosafe::testing::CommandResult r = cosafe::testing::RunCommand(
      std::string(COSAFE_LIMB_LATENCY_BENCH) + " --transport " + GetParam() +
      " --seconds 3 --p99-limit-ms 50");
  std::printf("%s\n", r.output.c_str());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_GT(Field(r.output, "rate_hz"), 40.0);  // 50 Hz sensor rate
  EXPECT_LT(Field(r.output, "rate_hz"), 60.0);
  EXPECT_GT(Field(r.output, "samples"), 100.0);
  const double median = Field(r.output, "median_ms");
  EXPECT_GT(median, 0.0);
  EXPECT_LT(median, 20.0);  // a loaded CI machine; the 5 ms p99 target is the benchmark's
}

INSTANTIATE_TEST_SUITE_P(Vendors, LimbLatencyBench, ::testing::Values("fastdds", "cyclonedds"));

}  // namespace
