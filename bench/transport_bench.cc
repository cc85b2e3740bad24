// Transport benchmarks (inproc backend).
// BM_InprocPubSub/N: reliable "batch" QoS, one publisher -> one read-style
//   subscriber taking on its own thread; an ObservationBatch of N envs x 8
//   obs (N = 1 is the "small" sample); items = samples delivered.
// BM_InprocPublishTake: the same pair on one thread (Publish then Take):
//   the bus's own cost per sample without a thread hand-off.
// BM_InprocPolicyFanout: a 1 MB PolicyUpdate to 3 subscribers (shared, not
//   copied); items = samples published.
// BM_InprocRoundTrip (Observation -> policy-server -> safety-filter) belongs
// to the services and lands with them.
#include <atomic>
#include <memory>
#include <thread>

#include "benchmark/benchmark.h"
#include "libs/transport/bus.h"
#include "libs/transport/messages.h"

namespace {

using cosafe::transport::Bus;
using cosafe::transport::CreateBus;
using cosafe::transport::ObservationBatch;
using cosafe::transport::PolicyUpdate;

std::unique_ptr<Bus> MakeBus(int domain) {
  cosafe::transport::BusOptions options;
  options.domain_id = domain;
  auto bus = CreateBus("inproc", options);
  return bus.ok() ? std::move(*bus) : nullptr;
}

ObservationBatch SmallObs(int num_envs) {
  ObservationBatch b;
  b.run_id = "bench";
  b.obs = Eigen::MatrixXd::Constant(8, num_envs, 0.25);
  b.episode_start.assign(static_cast<size_t>(num_envs), 0);
  return b;
}

void BM_InprocPubSub(benchmark::State& state) {
  std::unique_ptr<Bus> bus = MakeBus(901);
  auto pub = bus->CreatePublisher<ObservationBatch>("bench_obs", "batch");
  auto sub = bus->CreateSubscriber<ObservationBatch>("bench_obs", "batch");
  if (!pub.ok() || !sub.ok()) {
    state.SkipWithError("bus setup failed");
    return;
  }
  std::atomic<bool> stop{false};
  std::atomic<int64_t> taken{0};
  std::thread consumer([&] {
    while (!stop.load(std::memory_order_relaxed)) {
      if (auto s = (*sub)->TakeShared(absl::Milliseconds(10))) {
        benchmark::DoNotOptimize(s->step);
        taken.fetch_add(1, std::memory_order_relaxed);
      }
    }
  });
  const ObservationBatch sample = SmallObs(static_cast<int>(state.range(0)));
  int64_t published = 0;
  for (auto _ : state) {
    if (!(*pub)->Publish(sample).ok()) {
      state.SkipWithError("publish failed");
      break;
    }
    ++published;
  }
  while (taken.load() < published) std::this_thread::yield();  // count only delivered samples
  stop = true;
  consumer.join();
  state.SetItemsProcessed(taken.load());
}
BENCHMARK(BM_InprocPubSub)->Arg(1)->Arg(64)->UseRealTime();

void BM_InprocPublishTake(benchmark::State& state) {
  std::unique_ptr<Bus> bus = MakeBus(902);
  auto pub = bus->CreatePublisher<ObservationBatch>("bench_obs1", "batch");
  auto sub = bus->CreateSubscriber<ObservationBatch>("bench_obs1", "batch");
  if (!pub.ok() || !sub.ok()) {
    state.SkipWithError("bus setup failed");
    return;
  }
  const ObservationBatch sample = SmallObs(1);
  for (auto _ : state) {
    (void)(*pub)->Publish(sample);
    auto s = (*sub)->TakeShared(absl::ZeroDuration());
    benchmark::DoNotOptimize(s);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_InprocPublishTake);

void BM_InprocPolicyFanout(benchmark::State& state) {
  std::unique_ptr<Bus> bus = MakeBus(903);
  auto pub = bus->CreatePublisher<PolicyUpdate>("bench_policy", "policy");
  std::vector<std::unique_ptr<cosafe::transport::Subscriber<PolicyUpdate>>> subs;
  for (int i = 0; i < 3; ++i) {
    auto s = bus->CreateSubscriber<PolicyUpdate>("bench_policy", "policy");
    if (!s.ok()) break;
    subs.push_back(std::move(*s));
  }
  if (!pub.ok() || subs.size() != 3) {
    state.SkipWithError("bus setup failed");
    return;
  }
  auto sample = std::make_shared<PolicyUpdate>();
  sample->run_id = "bench";
  sample->policy = "task";
  sample->version = 1;
  sample->checkpoint.assign(size_t{1} << 20, 7);
  for (auto _ : state) {
    (void)(*pub)->Publish(sample);  // shared: the bus never copies the 1 MB
    for (auto& s : subs) benchmark::DoNotOptimize(s->TakeShared(absl::ZeroDuration()));
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_InprocPolicyFanout);

}  // namespace
