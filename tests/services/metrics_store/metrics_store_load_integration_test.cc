// Load on the metrics store (issue 9): 8 GrpcMetricsClients stream metric
// points into one MetricsStoreGrpcServer for COSAFE_LOAD_SECONDS (default
// 60) while a 9th thread issues the queries the CLI makes (GrpcMetricsReader
// QueryMetrics of one run and key over a step range, LatestMetric,
// MetricKeys). Afterwards every point is in the database exactly once, no
// client reports anything undelivered, and the queries' p99 latency is
// under 100 ms. The ingest rate, query count and p50/p99 are printed for
// docs/RELIABILITY_METRICS.md.
//
// Each client sends, every 10 ms, one batch of kKeys keys x kStepsPerBatch
// steps (COSAFE_LOAD_POINTS_PER_BATCH overrides the steps): a learner
// logging its per-update metrics at 100 Hz, 5000 points/s per client by
// default.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "services/metrics_store/grpc_metrics_client.h"
#include "services/metrics_store/metrics_reader.h"
#include "tests/libs/store/store_test_util.h"
#include "tests/services/metrics_store/metrics_store_fault_util.h"

namespace cosafe::services {
namespace {

using fault_test::CheckExactlyOnce;
using fault_test::Points;
using fault_test::RestartableStore;
using fault_test::UnusedPort;
using Clock = std::chrono::steady_clock;

constexpr int kClients = 8;
constexpr int kKeys = 5;
const char* const kKeyNames[kKeys] = {"loss", "cost", "return", "lambda", "entropy"};

int64_t EnvInt(const char* name, int64_t fallback) {
  const char* v = std::getenv(name);
  if (v == nullptr || *v == '\0') return fallback;
  return std::strtoll(v, nullptr, 10);
}

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t at = std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size())));
  return v[at];
}

TEST(MetricsStoreLoadTest, EightClientsStreamWhileQueriesStayFast) {
  const int64_t seconds = EnvInt("COSAFE_LOAD_SECONDS", 60);
  const int64_t per_batch = EnvInt("COSAFE_LOAD_POINTS_PER_BATCH", 10);
  ASSERT_GE(seconds, 1);
  ASSERT_GE(per_batch, 1);
  store::testing::TempDir dir;
  RestartableStore server(dir.File("load.db"), UnusedPort());
  ASSERT_TRUE(server.Start().ok());

  std::vector<std::unique_ptr<GrpcMetricsClient>> clients;
  std::vector<std::string> runs;
  for (int c = 0; c < kClients; ++c) {
    GrpcMetricsClientOptions o;
    o.target = server.address();
    auto client = GrpcMetricsClient::Create(o);
    ASSERT_TRUE(client.ok()) << client.status();
    auto run = (*client)->CreateRun("load", "client-" + std::to_string(c), "", c);
    ASSERT_TRUE(run.ok()) << run.status();
    runs.push_back(*run);
    clients.push_back(std::move(*client));
  }

  std::atomic<bool> stop{false};
  std::vector<int64_t> steps(kClients, 0);
  std::vector<int64_t> refused(kClients, 0);
  std::vector<std::thread> writers;
  const auto start = Clock::now();
  const auto end = start + std::chrono::seconds(seconds);
  for (int c = 0; c < kClients; ++c) {
    writers.emplace_back([&, c] {
      auto next = Clock::now();
      while (Clock::now() < end) {
        std::vector<store::MetricPoint> batch;
        for (const char* key : kKeyNames) {
          for (store::MetricPoint& p : Points(key, steps[c], per_batch)) batch.push_back(p);
        }
        if (clients[c]->LogMetricsAsync(runs[c], std::move(batch)).ok()) {
          steps[c] += per_batch;
        } else {
          ++refused[c];  // queue full: not enqueued, the same steps go again
        }
        next += std::chrono::milliseconds(10);
        std::this_thread::sleep_until(next);
      }
    });
  }

  // The CLI's reads of a live run, as fast as they come back.
  std::vector<double> latencies_ms;
  int64_t query_errors = 0;
  std::thread reader_thread([&] {
    auto reader = GrpcMetricsReader::Create(server.address(), 10000);
    ASSERT_TRUE(reader.ok());
    core::RandomStream rng(20261224);
    int64_t i = 0;
    while (!stop.load()) {
      const std::string& run = runs[rng.NextU64() % kClients];
      const std::string key = kKeyNames[rng.NextU64() % kKeys];
      const auto t0 = Clock::now();
      bool ok = true;
      switch (i++ % 4) {
        case 0:
        case 1: {
          // The last 1000 steps logged so far (a plot's window).
          store::StepRange range;
          auto latest = (*reader)->LatestMetric(run, key);
          const int64_t top = latest.ok() ? latest->step : 0;
          range.min_step = std::max<int64_t>(0, top - 999);
          range.max_step = top;
          ok = (*reader)->QueryMetrics(run, key, range).ok();
          break;
        }
        case 2: ok = (*reader)->MetricKeys(run).ok(); break;
        default: {
          // NotFound before the run's first point is an answer, not an error.
          auto latest = (*reader)->LatestMetric(run, key);
          ok = latest.ok() || latest.status().code() == absl::StatusCode::kNotFound;
        }
      }
      latencies_ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
      if (!ok) ++query_errors;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
  });

  for (std::thread& t : writers) t.join();
  const auto sent = Clock::now();
  for (auto& client : clients) EXPECT_TRUE(client->Flush().ok());
  const auto drained = Clock::now();
  stop = true;
  reader_thread.join();

  int64_t points = 0;
  int64_t retries = 0;
  int64_t undelivered = 0;
  for (int c = 0; c < kClients; ++c) {
    const DeliveryStats stats = clients[c]->delivery_stats();
    points += stats.points_sent;
    retries += stats.retries;
    undelivered += stats.points_undelivered;
    EXPECT_EQ(stats.points_sent, kKeys * steps[c]) << "client " << c;
    std::map<std::string, int64_t> expected;
    for (const char* key : kKeyNames) expected[key] = steps[c];
    EXPECT_EQ(CheckExactlyOnce(server.store(), runs[c], expected), "") << "client " << c;
  }
  EXPECT_EQ(undelivered, 0);
  const double ingest_s = std::chrono::duration<double>(drained - start).count();
  const double p50 = Percentile(latencies_ms, 0.50);
  const double p99 = Percentile(latencies_ms, 0.99);
  const double max = Percentile(latencies_ms, 1.0);
  int64_t refusals = 0;
  for (int64_t r : refused) refusals += r;
  std::printf(
      "[metrics-store load] %d clients x %lld s: %lld points in %.1f s (flush %.2f s after the "
      "last send) = %.0f points/s; %lld retries, %lld undelivered, %lld queue-full refusals; "
      "%zu queries (%lld errors): p50 %.2f ms, p99 %.2f ms, max %.2f ms\n",
      kClients, static_cast<long long>(seconds), static_cast<long long>(points), ingest_s,
      std::chrono::duration<double>(drained - sent).count(), static_cast<double>(points) / ingest_s,
      static_cast<long long>(retries), static_cast<long long>(undelivered),
      static_cast<long long>(refusals), latencies_ms.size(), static_cast<long long>(query_errors),
      p50, p99, max);
  std::fflush(stdout);
  EXPECT_EQ(query_errors, 0);
  EXPECT_GT(latencies_ms.size(), 100U);
  EXPECT_LT(p99, 100.0);
}

}  // namespace
}  // namespace cosafe::services
