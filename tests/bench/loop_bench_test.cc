// cosafe-loop-bench's pieces: statistics, the ddsperf output parser, the
// JSON line, option validation, and the refusal outside a loopback-only
// namespace (this unit test runs in the host's namespace).
#include "bench/loop/loop_bench.h"

#include <sys/wait.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "gtest/gtest.h"
#include "tests/bench/flat_json.h"

namespace cosafe::bench {
namespace {

using testing::FlatJsonValue;
using testing::ParseFlatJson;

TEST(LoopBenchSummarize, NearestRankPercentiles) {
  std::vector<double> xs;
  for (int i = 100; i >= 1; --i) xs.push_back(static_cast<double>(i));  // 1..100, reversed
  absl::StatusOr<LatencySummary> s = Summarize(xs);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_EQ(s->count, 100);
  EXPECT_DOUBLE_EQ(s->min_us, 1.0);
  EXPECT_DOUBLE_EQ(s->max_us, 100.0);
  EXPECT_DOUBLE_EQ(s->mean_us, 50.5);
  EXPECT_DOUBLE_EQ(s->median_us, 50.0);
  EXPECT_DOUBLE_EQ(s->p90_us, 90.0);
  EXPECT_DOUBLE_EQ(s->p99_us, 99.0);
  absl::StatusOr<LatencySummary> one = Summarize({7.0});
  ASSERT_TRUE(one.ok());
  EXPECT_DOUBLE_EQ(one->p99_us, 7.0);
  EXPECT_FALSE(Summarize({}).ok());
  EXPECT_FALSE(Summarize({1.0, NAN}).ok());
}

// Real ddsperf 0.10 ping output (two statistics lines, CPU lines between).
constexpr char kPingOutput[] =
    "[29365] participant vm:29365: new (self)\n"
    "[29365] participant vm:29364: new\n"
    "[29365] 2.015  vm:29364 size 12 mean 15.272us min 10.930us 50% 13.300us 90% 15.183us "
    "99% 27.772us max 11227.249us cnt 32784\n"
    "[29365] 2.015  rss:7.6MB vcsw:23178 ivcsw:9518 recvUC:18%+30%\n"
    "[29365] 3.043  vm:29364 size 12 mean 12.734us min 11.071us 50% 12.153us 90% 13.034us "
    "99% 1.5ms max 478.955us cnt 40127\n"
    "[29365] 3.043  rss:8.0MB vcsw:20785 ivcsw:18328 ddsperf:1%+1% recvUC:13%+35%\n";

TEST(LoopBenchDdsperf, ParsesCountWeightedMedianAndP99) {
  absl::StatusOr<DdsperfSummary> s = ParseDdsperfPing(kPingOutput);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_EQ(s->intervals, 2);
  EXPECT_EQ(s->roundtrips, 32784 + 40127);
  const double w = 32784.0 + 40127.0;
  EXPECT_NEAR(s->median_us, (13.300 * 32784 + 12.153 * 40127) / w, 1e-9);
  EXPECT_NEAR(s->p99_us, (27.772 * 32784 + 1500.0 * 40127) / w, 1e-9);  // "1.5ms"
}

TEST(LoopBenchDdsperf, RejectsOutputWithoutStatisticsOrMalformed) {
  EXPECT_TRUE(absl::IsNotFound(ParseDdsperfPing("[1] participant vm:1: new (self)\n").status()));
  EXPECT_TRUE(absl::IsNotFound(ParseDdsperfPing("").status()));
  EXPECT_TRUE(
      absl::IsInvalidArgument(ParseDdsperfPing("x size 12 50% abcus 99% 3us cnt 5\n").status()));
  EXPECT_TRUE(absl::IsInvalidArgument(ParseDdsperfPing("x size 12 50% 2us cnt 5\n").status()));
}

LoopBenchResult SomeResult(bool with_ddsperf) {
  LoopBenchResult r;
  r.loop.count = 300;
  r.loop.min_us = 50;
  r.loop.mean_us = 80;
  r.loop.median_us = 75;
  r.loop.p90_us = 100;
  r.loop.p99_us = 1200;
  r.loop.max_us = 3000;
  if (with_ddsperf) r.ddsperf = DdsperfSummary{25.0, 300.0, 1000, 3};
  return r;
}

TEST(LoopBenchJson, FieldsRatiosAndTargets) {
  LoopBenchOptions o;
  o.transport = "fastdds";
  const std::string line = FormatJson(o, SomeResult(true));
  auto j = ParseFlatJson(line);
  ASSERT_TRUE(j.has_value()) << line;
  EXPECT_EQ((*j)["transport"].text, "fastdds");
  EXPECT_EQ((*j)["samples"].number, 300);
  EXPECT_DOUBLE_EQ((*j)["median_us"].number, 75.0);
  EXPECT_DOUBLE_EQ((*j)["p99_us"].number, 1200.0);
  EXPECT_DOUBLE_EQ((*j)["ddsperf_median_us"].number, 25.0);
  EXPECT_DOUBLE_EQ((*j)["ratio_median"].number, 3.0);
  EXPECT_DOUBLE_EQ((*j)["ratio_p99"].number, 4.0);
  EXPECT_EQ((*j)["target_median_met"].text, "false");  // 3.0 > 2.5
  EXPECT_EQ((*j)["target_p99_met"].text, "false");     // 1200 us >= 1 ms
  EXPECT_EQ(line.rfind("{\"transport\": ", 0), 0U);    // transport first

  auto none = ParseFlatJson(FormatJson(o, SomeResult(false)));
  ASSERT_TRUE(none.has_value());
  EXPECT_EQ((*none)["ddsperf_median_us"].kind, FlatJsonValue::Kind::kNull);
  EXPECT_EQ((*none)["ratio_median"].kind, FlatJsonValue::Kind::kNull);
  EXPECT_EQ((*none)["target_median_met"].kind, FlatJsonValue::Kind::kNull);
  EXPECT_FALSE(ParseFlatJson("{\"a\": 1,}").has_value());
  EXPECT_FALSE(ParseFlatJson("{\"a\": 1} x").has_value());
}

TEST(LoopBenchOptionsTest, ValidationNamesTheField) {
  LoopBenchOptions o;
  o.transport = "inproc";
  absl::Status s = ValidateLoopBenchOptions(o);
  EXPECT_TRUE(absl::IsInvalidArgument(s));
  EXPECT_NE(s.message().find("LoopBenchOptions.transport"), std::string::npos) << s;
  o.transport = "cyclonedds";
  o.samples = 0;
  s = ValidateLoopBenchOptions(o);
  EXPECT_NE(s.message().find("LoopBenchOptions.samples"), std::string::npos) << s;
  o.samples = 10;
  o.policy_server_bin = "/nonexistent/cosafe-policy-server";
  s = ValidateLoopBenchOptions(o);
  EXPECT_NE(s.message().find("LoopBenchOptions.policy_server_bin"), std::string::npos) << s;
}

TEST(LoopBenchNetwork, RefusesUnlessOnlyLoopback) {
  absl::StatusOr<std::vector<std::string>> names = NetworkInterfaces();
  ASSERT_TRUE(names.ok()) << names.status();
  ASSERT_FALSE(names->empty());
  const bool only_lo = *names == std::vector<std::string>{"lo"};
  const absl::Status s = CheckLoopbackOnlyNamespace();
  EXPECT_EQ(s.ok(), only_lo) << s;
  if (only_lo) GTEST_SKIP() << "this test runs in a loopback-only namespace";
  EXPECT_TRUE(absl::IsFailedPrecondition(s));
  // The binary refuses before it starts anything.
  const std::string cmd = std::string(COSAFE_LOOP_BENCH) + " --transport fastdds 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  std::string out;
  std::array<char, 512> buf{};
  while (fgets(buf.data(), static_cast<int>(buf.size()), p) != nullptr) out += buf.data();
  const int status = pclose(p);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 1) << out;
  EXPECT_NE(out.find("loopback-only network namespace"), std::string::npos) << out;
}

}  // namespace
}  // namespace cosafe::bench
