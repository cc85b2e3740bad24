// cosafe-loop-bench end to end, both vendors, inside netns-run (CTest runs
// this binary in a loopback-only namespace): three processes, a short run,
// ddsperf as reference when installed. The JSON last line must parse with
// finite, consistent figures and both children must have exited cleanly
// on SIGTERM (exit status 0).
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <string>

#include "gtest/gtest.h"
#include "tests/bench/flat_json.h"

namespace {

using cosafe::bench::testing::FlatJsonValue;
using cosafe::bench::testing::ParseFlatJson;

struct BenchRun {
  int exit = -1;
  std::string out;
};

BenchRun RunBench(const std::string& args) {
  BenchRun r;
  const std::string cmd = std::string(COSAFE_LOOP_BENCH) + " " + args;
  FILE* p = popen(cmd.c_str(), "r");
  if (p == nullptr) return r;
  std::array<char, 1024> buf{};
  while (fgets(buf.data(), static_cast<int>(buf.size()), p) != nullptr) r.out += buf.data();
  const int status = pclose(p);
  r.exit = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

std::string LastLine(const std::string& out) {
  std::string s = out;
  while (!s.empty() && s.back() == '\n') s.pop_back();
  const size_t nl = s.rfind('\n');
  return nl == std::string::npos ? s : s.substr(nl + 1);
}

class LoopBenchSystemTest : public ::testing::TestWithParam<const char*> {};

TEST_P(LoopBenchSystemTest, ShortRunPrintsFiniteJsonAndChildrenExit) {
  const std::string transport = GetParam();
  const bool ddsperf = access("/usr/bin/ddsperf", X_OK) == 0;
  const BenchRun r = RunBench("--transport " + transport + " --samples 300 --warmup 50" +
                              (ddsperf ? "" : " --no-ddsperf"));
  std::fprintf(stderr, "%s", r.out.c_str());
  ASSERT_EQ(r.exit, 0) << r.out;
  const std::string line = LastLine(r.out);
  auto j = ParseFlatJson(line);
  ASSERT_TRUE(j.has_value()) << "last line is not a JSON object: " << line;
  EXPECT_EQ((*j)["transport"].text, transport);
  EXPECT_EQ((*j)["samples"].number, 300);
  for (const char* key : {"median_us", "p99_us", "min_us", "mean_us", "max_us"}) {
    ASSERT_EQ((*j)[key].kind, FlatJsonValue::Kind::kNumber) << key;
    EXPECT_TRUE(std::isfinite((*j)[key].number) && (*j)[key].number > 0.0) << key;
  }
  EXPECT_LE((*j)["min_us"].number, (*j)["median_us"].number);
  EXPECT_LE((*j)["median_us"].number, (*j)["p99_us"].number);
  EXPECT_LE((*j)["p99_us"].number, (*j)["max_us"].number);
  EXPECT_EQ((*j)["policy_server_exit"].number, 0) << "policy server did not exit cleanly";
  EXPECT_EQ((*j)["safety_filter_exit"].number, 0) << "safety filter did not exit cleanly";
  if (ddsperf) {
    for (const char* key : {"ddsperf_median_us", "ddsperf_p99_us", "ratio_median"}) {
      ASSERT_EQ((*j)[key].kind, FlatJsonValue::Kind::kNumber) << key;
      EXPECT_TRUE(std::isfinite((*j)[key].number) && (*j)[key].number > 0.0) << key;
    }
    EXPECT_NEAR((*j)["ratio_median"].number,
                (*j)["median_us"].number / (*j)["ddsperf_median_us"].number, 0.01);
  }
}

INSTANTIATE_TEST_SUITE_P(BothVendors, LoopBenchSystemTest,
                         ::testing::Values("fastdds", "cyclonedds"));

// --json-only: exactly one line, the JSON object.
TEST(LoopBenchSystemTestJsonOnly, PrintsOneJsonLine) {
  const BenchRun r =
      RunBench("--transport cyclonedds --samples 20 --warmup 5 --no-ddsperf --json-only");
  ASSERT_EQ(r.exit, 0) << r.out;
  EXPECT_EQ(r.out.find('\n'), r.out.size() - 1) << "--json-only prints one line: " << r.out;
  auto j = ParseFlatJson(LastLine(r.out));
  ASSERT_TRUE(j.has_value()) << r.out;
  EXPECT_EQ((*j)["samples"].number, 20);
  EXPECT_EQ((*j)["ddsperf_median_us"].kind, FlatJsonValue::Kind::kNull);
}

}  // namespace
