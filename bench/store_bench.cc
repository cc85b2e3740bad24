// Metrics store benchmarks (a file database in a temporary directory, WAL,
// synchronous=NORMAL, as in production).
//
// BM_StoreInsertMetrics/keys:K: LogMetrics batches of 10,000 new points
//   spread over K keys, one transaction per batch; items are metric points.
//   Target: >= 500,000 points/s.
// BM_StoreQueryRun: QueryMetrics of one key holding 1,000,000 points of one
//   run (populated once); time is per query, items are points. Target:
//   under 1 s per query.
#include <stdlib.h>

#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <system_error>
#include <vector>

#include "absl/strings/str_cat.h"
#include "benchmark/benchmark.h"
#include "libs/store/metrics_store.h"

namespace {

using cosafe::store::MetricPoint;
using cosafe::store::MetricsStore;

// A temporary directory removed at exit.
class BenchDir {
 public:
  BenchDir() {
    std::string templ = (std::filesystem::temp_directory_path() / "cosafe_store_bench_XXXXXX");
    if (::mkdtemp(templ.data()) != nullptr) path_ = templ;
  }
  ~BenchDir() {
    std::error_code ec;
    if (!path_.empty()) std::filesystem::remove_all(path_, ec);
  }
  BenchDir(const BenchDir&) = delete;
  BenchDir& operator=(const BenchDir&) = delete;
  bool ok() const { return !path_.empty(); }
  std::string File(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

struct OpenStore {
  std::unique_ptr<MetricsStore> store;
  std::string run;
};

absl::StatusOr<OpenStore> MakeStore(const std::string& path) {
  auto store = MetricsStore::Open(path);
  if (!store.ok()) return store.status();
  auto exp = (*store)->GetOrCreateExperiment("bench");
  if (!exp.ok()) return exp.status();
  auto run = (*store)->CreateRun(*exp, "bench", "", 0);
  if (!run.ok()) return run.status();
  return OpenStore{std::move(*store), std::move(*run)};
}

constexpr int64_t kBatch = 10000;

void BM_StoreInsertMetrics(benchmark::State& state) {
  const auto keys = static_cast<int64_t>(state.range(0));
  BenchDir dir;
  if (!dir.ok()) {
    state.SkipWithError("mkdtemp failed");
    return;
  }
  auto opened = MakeStore(dir.File("insert.db"));
  if (!opened.ok()) {
    const std::string error = opened.status().ToString();
    state.SkipWithError(error.c_str());
    return;
  }
  std::vector<MetricPoint> points(static_cast<size_t>(kBatch));
  const int64_t per_key = kBatch / keys;
  for (int64_t i = 0; i < kBatch; ++i) {
    points[static_cast<size_t>(i)].key = absl::StrCat("train/metric_", i / per_key);
  }
  int64_t base = 0;
  for (auto _ : state) {
    for (int64_t i = 0; i < kBatch; ++i) {
      MetricPoint& p = points[static_cast<size_t>(i)];
      p.step = base + i % per_key;
      p.timestamp_ms = 1'700'000'000'000 + p.step;
      p.value = 0.001 * static_cast<double>(p.step);
    }
    base += per_key;
    const absl::Status s = opened->store->LogMetrics(opened->run, points);
    if (!s.ok()) {
      const std::string error = s.ToString();
      state.SkipWithError(error.c_str());
      return;
    }
  }
  state.SetItemsProcessed(state.iterations() * kBatch);
}
BENCHMARK(BM_StoreInsertMetrics)->ArgName("keys")->Arg(1)->Arg(10)->Unit(benchmark::kMillisecond);

constexpr int64_t kQueryPoints = 1'000'000;

// Populated on first use, kept for every repetition, removed at exit.
struct QueryFixture {
  BenchDir dir;
  OpenStore opened;
  std::string error;
  QueryFixture() {
    auto made = MakeStore(dir.File("query.db"));
    if (!made.ok()) {
      error = made.status().ToString();
      return;
    }
    opened = std::move(*made);
    std::vector<MetricPoint> points(static_cast<size_t>(kBatch));
    for (auto& p : points) p.key = "train/return";
    for (int64_t base = 0; base < kQueryPoints; base += kBatch) {
      for (int64_t i = 0; i < kBatch; ++i) {
        MetricPoint& p = points[static_cast<size_t>(i)];
        p.step = base + i;
        p.timestamp_ms = 1'700'000'000'000 + p.step;
        p.value = 0.5 * static_cast<double>(p.step);
      }
      if (auto s = opened.store->LogMetrics(opened.run, points); !s.ok()) {
        error = s.ToString();
        return;
      }
    }
    // Other keys of the same run, so the query must pick its range.
    std::vector<MetricPoint> other(static_cast<size_t>(kBatch));
    for (int64_t i = 0; i < kBatch; ++i) {
      other[static_cast<size_t>(i)] = {i % 2 == 0 ? "train/loss" : "eval/return", i, 0, 1.0};
    }
    if (auto s = opened.store->LogMetrics(opened.run, other); !s.ok()) error = s.ToString();
  }
};

void BM_StoreQueryRun(benchmark::State& state) {
  static QueryFixture fixture;  // destroyed (and its directory removed) at exit
  if (!fixture.error.empty()) {
    state.SkipWithError(fixture.error.c_str());
    return;
  }
  for (auto _ : state) {
    auto series = fixture.opened.store->QueryMetrics(fixture.opened.run, "train/return");
    if (!series.ok() || static_cast<int64_t>(series->size()) != kQueryPoints) {
      const std::string error = series.ok() ? "wrong point count" : series.status().ToString();
      state.SkipWithError(error.c_str());
      return;
    }
    benchmark::DoNotOptimize(series->values.data());
  }
  state.SetItemsProcessed(state.iterations() * kQueryPoints);
}
BENCHMARK(BM_StoreQueryRun)->Unit(benchmark::kMillisecond);

}  // namespace
