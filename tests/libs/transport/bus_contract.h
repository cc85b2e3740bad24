// The transport contract every backend passes: a value-parameterised suite
// over backend names. A backend's test file includes this header and
// instantiates it:
//
//   INSTANTIATE_TEST_SUITE_P(Inproc, BusContractTest, ::testing::Values("inproc"));
//
// Tests wait for asynchronous delivery with bounded polling (WaitFor), so a
// networked backend passes them too; every wait has a timeout and every test
// can fail.
#pragma once

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>
#include <cstdint>
#include <functional>
#include <future>
#include <limits>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/transport/bus.h"
#include "libs/transport/messages.h"
#include "libs/transport/qos.h"

namespace cosafe::transport::testing {

inline ObservationBatch MakeObs(uint64_t step, int num_envs = 4, int obs_dim = 3,
                                const std::string& run_id = "run-1", uint32_t env_id = 0) {
  ObservationBatch b;
  b.run_id = run_id;
  b.env_id = env_id;
  b.step = step;
  b.obs = Eigen::MatrixXd::Constant(obs_dim, num_envs, static_cast<double>(step % 1000) * 0.5);
  b.episode_start.assign(static_cast<size_t>(num_envs), step == 0 ? 1 : 0);
  return b;
}

inline PolicyUpdate MakePolicy(uint64_t version, size_t bytes, const std::string& policy = "task",
                               const std::string& run_id = "run-1") {
  PolicyUpdate p;
  p.run_id = run_id;
  p.policy = policy;
  p.version = version;
  p.trained_steps = version * 1000;
  p.format = "cosafe.nn.v1";
  p.checkpoint.resize(bytes);
  for (size_t i = 0; i < bytes; ++i) {
    p.checkpoint[i] = static_cast<uint8_t>((i * 31 + version * 7) & 0xff);
  }
  return p;
}

// Polls `pred` every millisecond until it holds or `timeout` passes.
inline bool WaitFor(const std::function<bool()>& pred, absl::Duration timeout = absl::Seconds(10)) {
  const absl::Time end = absl::Now() + timeout;
  while (absl::Now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return pred();
}

// Runs `body` on a thread and fails the process if it does not finish in
// `limit` (a hang must be a failure, not a stuck test binary).
inline void RunBounded(absl::Duration limit, const std::function<void()>& body) {
  std::packaged_task<void()> task(body);
  std::future<void> done = task.get_future();
  std::thread t(std::move(task));
  if (done.wait_for(absl::ToChronoMilliseconds(limit)) != std::future_status::ready) {
    ADD_FAILURE() << "did not finish within " << absl::FormatDuration(limit) << " (deadlock?)";
    std::fprintf(stderr, "bounded section hung: aborting the test binary\n");
    std::_Exit(3);
  }
  t.join();
  done.get();
}

inline QosProfile ReliableQueue(int max_queue, absl::Duration blocking) {
  QosProfile q = QosProfile::Batch();
  q.name = "test-reliable";
  q.max_queue = max_queue;
  q.max_blocking_time = blocking;
  return q;
}

class BusContractTest : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    static std::atomic<int> next_domain{0};
    options_.domain_id = 10 + next_domain.fetch_add(1) % 200;
    options_.participant_name = "contract-test";
    auto bus = CreateBus(GetParam(), options_);
    ASSERT_TRUE(bus.ok()) << bus.status();
    bus_ = std::move(*bus);
  }
  void TearDown() override { bus_.reset(); }

  std::unique_ptr<Bus> NewBus() {
    auto bus = CreateBus(GetParam(), options_);
    EXPECT_TRUE(bus.ok()) << bus.status();
    return bus.ok() ? std::move(*bus) : nullptr;
  }

  BusOptions options_;
  std::unique_ptr<Bus> bus_;
};

TEST_P(BusContractTest, HundredThousandSamplesArriveInOrder) {
  constexpr uint64_t kN = 100'000;
  auto pub = bus_->CreatePublisher<ObservationBatch>("order", ReliableQueue(64, absl::Seconds(10)));
  auto sub = bus_->CreateSubscriber<ObservationBatch>("order", ReliableQueue(64, absl::Seconds(10)));
  ASSERT_TRUE(pub.ok()) << pub.status();
  ASSERT_TRUE(sub.ok()) << sub.status();
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }));

  uint64_t out_of_order = 0;
  uint64_t received = 0;
  std::thread consumer([&] {
    uint64_t expected = 0;
    while (received < kN) {
      std::optional<ObservationBatch> b = (*sub)->Take(absl::Seconds(10));
      if (!b) break;  // timeout: the count check below fails
      if (b->step != expected) ++out_of_order;
      expected = b->step + 1;
      ++received;
    }
  });
  uint64_t failed = 0;
  ObservationBatch b = MakeObs(0, 1, 1);
  for (uint64_t i = 0; i < kN; ++i) {
    b.step = i;
    if (!(*pub)->Publish(b).ok()) ++failed;
  }
  consumer.join();
  EXPECT_EQ(failed, 0u);
  EXPECT_EQ(received, kN);
  EXPECT_EQ(out_of_order, 0u);
  EXPECT_EQ((*sub)->stats().dropped, 0u);
  EXPECT_EQ((*pub)->stats().published, kN);
}

TEST_P(BusContractTest, ReliableSlowSubscriberLosesNothing) {
  constexpr uint64_t kN = 400;
  const QosProfile qos = ReliableQueue(8, absl::Seconds(20));
  std::mutex mu;
  std::vector<uint64_t> steps;
  auto sub = bus_->CreateCallbackSubscriber<ObservationBatch>(
      "slow", qos, [&](const ObservationBatch& b) {
        std::this_thread::sleep_for(std::chrono::microseconds(200));
        std::lock_guard<std::mutex> lock(mu);
        steps.push_back(b.step);
      });
  auto pub = bus_->CreatePublisher<ObservationBatch>("slow", qos);
  ASSERT_TRUE(sub.ok()) << sub.status();
  ASSERT_TRUE(pub.ok()) << pub.status();
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }));
  for (uint64_t i = 0; i < kN; ++i) {
    absl::Status s = (*pub)->Publish(MakeObs(i));
    ASSERT_TRUE(s.ok()) << "sample " << i << ": " << s;
  }
  ASSERT_TRUE(WaitFor([&] {
    std::lock_guard<std::mutex> lock(mu);
    return steps.size() >= kN;
  }));
  std::lock_guard<std::mutex> lock(mu);
  ASSERT_EQ(steps.size(), kN);
  for (uint64_t i = 0; i < kN; ++i) ASSERT_EQ(steps[i], i);
  const SubscriberStats st = (*sub)->stats();
  EXPECT_EQ(st.dropped, 0u);
  EXPECT_EQ(st.rejected, 0u);
  EXPECT_EQ(st.delivered, kN);
}

TEST_P(BusContractTest, ReliablePublishFailsWithDeadlineExceededWhenQueueStaysFull) {
  const QosProfile qos = ReliableQueue(4, absl::Milliseconds(50));
  auto sub = bus_->CreateSubscriber<ObservationBatch>("full", qos);  // never reads
  auto pub = bus_->CreatePublisher<ObservationBatch>("full", qos);
  ASSERT_TRUE(sub.ok() && pub.ok());
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }));
  absl::Status last;
  int ok = 0;
  absl::Duration blocked;
  for (int i = 0; i < 1000 && last.ok(); ++i) {
    const absl::Time t0 = absl::Now();
    last = (*pub)->Publish(MakeObs(static_cast<uint64_t>(i)));
    blocked = absl::Now() - t0;
    if (last.ok()) ++ok;
  }
  EXPECT_TRUE(absl::IsDeadlineExceeded(last)) << last;
  EXPECT_GE(ok, qos.max_queue);
  EXPECT_GE(blocked, absl::Milliseconds(40));
  EXPECT_LT(blocked, absl::Seconds(5));
  EXPECT_EQ((*pub)->stats().timeouts, 1u);
  // Draining the queue makes room again.
  ASSERT_TRUE((*sub)->Take(absl::Seconds(5)).has_value());
  EXPECT_TRUE((*pub)->Publish(MakeObs(5000)).ok());
}

TEST_P(BusContractTest, BestEffortKeepLastDropsOldestAndCounts) {
  auto pub = bus_->CreatePublisher<ObservationBatch>("state", "state");
  auto sub = bus_->CreateSubscriber<ObservationBatch>("state", "state");
  ASSERT_TRUE(pub.ok() && sub.ok());
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }));
  for (uint64_t i = 0; i < 100; ++i) ASSERT_TRUE((*pub)->Publish(MakeObs(i)).ok());
  ASSERT_TRUE(WaitFor([&] { return (*sub)->stats().received == 100; }));
  std::optional<ObservationBatch> b = (*sub)->Take(absl::Seconds(1));
  ASSERT_TRUE(b.has_value());
  EXPECT_EQ(b->step, 99u);  // keep-last 1: the newest survives
  EXPECT_FALSE((*sub)->Take(absl::ZeroDuration()).has_value());
  EXPECT_EQ((*sub)->stats().dropped, 99u);
  EXPECT_EQ((*pub)->stats().timeouts, 0u);
}

TEST_P(BusContractTest, BestEffortSlowCallbackDropsButNeverBlocksOrReorders) {
  constexpr uint64_t kN = 2000;
  std::mutex mu;
  std::vector<uint64_t> steps;
  auto sub = bus_->CreateCallbackSubscriber<ObservationBatch>(
      "state_slow", "state", [&](const ObservationBatch& b) {
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
        std::lock_guard<std::mutex> lock(mu);
        steps.push_back(b.step);
      });
  auto pub = bus_->CreatePublisher<ObservationBatch>("state_slow", "state");
  ASSERT_TRUE(pub.ok() && sub.ok());
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }));
  const absl::Time t0 = absl::Now();
  for (uint64_t i = 0; i < kN; ++i) ASSERT_TRUE((*pub)->Publish(MakeObs(i)).ok());
  EXPECT_LT(absl::Now() - t0, absl::Seconds(1));  // 2000 x 1 ms would be 2 s if it blocked
  ASSERT_TRUE(WaitFor([&] {
    const SubscriberStats s = (*sub)->stats();
    return s.received == kN && s.delivered + s.dropped == kN;
  }));
  const SubscriberStats st = (*sub)->stats();
  EXPECT_GT(st.dropped, 0u);
  ASSERT_TRUE(WaitFor([&] {
    std::lock_guard<std::mutex> lock(mu);
    return steps.size() == st.delivered;
  }));
  std::lock_guard<std::mutex> lock(mu);
  for (size_t i = 1; i < steps.size(); ++i) ASSERT_LT(steps[i - 1], steps[i]);
  EXPECT_EQ(steps.back(), kN - 1);
}

TEST_P(BusContractTest, KeepLastDepthPerInstance) {
  QosProfile q = QosProfile::Batch();
  q.name = "keep-last-3";
  q.history = HistoryKind::kKeepLast;
  q.depth = 3;
  q.max_queue = 32;
  auto pub = bus_->CreatePublisher<ObservationBatch>("kl", q);
  auto sub = bus_->CreateSubscriber<ObservationBatch>("kl", q);
  ASSERT_TRUE(pub.ok() && sub.ok());
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }));
  for (uint64_t i = 0; i < 10; ++i) {
    ASSERT_TRUE((*pub)->Publish(MakeObs(i, 2, 2, "run-1", /*env_id=*/0)).ok());
    ASSERT_TRUE((*pub)->Publish(MakeObs(100 + i, 2, 2, "run-1", /*env_id=*/1)).ok());
  }
  ASSERT_TRUE(WaitFor([&] { return (*sub)->stats().received == 20; }));
  std::vector<ObservationBatch> got = (*sub)->TakeAll();
  ASSERT_EQ(got.size(), 6u);
  std::vector<uint64_t> env0, env1;
  for (const auto& b : got) (b.env_id == 0 ? env0 : env1).push_back(b.step);
  EXPECT_THAT(env0, ::testing::ElementsAre(7u, 8u, 9u));
  EXPECT_THAT(env1, ::testing::ElementsAre(107u, 108u, 109u));
  EXPECT_EQ((*sub)->stats().dropped, 14u);
}

TEST_P(BusContractTest, TransientLocalLateJoinerGetsNewestPolicyUpdate) {
  constexpr size_t kBytes = size_t{1} << 20;
  auto pub = bus_->CreatePublisher<PolicyUpdate>("policy", "policy");
  ASSERT_TRUE(pub.ok()) << pub.status();
  for (uint64_t v = 1; v <= 5; ++v) ASSERT_TRUE((*pub)->Publish(MakePolicy(v, kBytes, "task")).ok());
  for (uint64_t v = 1; v <= 3; ++v) ASSERT_TRUE((*pub)->Publish(MakePolicy(v, 64, "safety")).ok());

  // A late joiner on another bus of the same domain (another "process").
  std::unique_ptr<Bus> other = NewBus();
  ASSERT_NE(other, nullptr);
  auto late = other->CreateSubscriber<PolicyUpdate>("policy", "policy");
  ASSERT_TRUE(late.ok()) << late.status();
  std::vector<PolicyUpdate> got;
  ASSERT_TRUE(WaitFor([&] {
    for (auto& p : (*late)->TakeAll()) got.push_back(std::move(p));
    return got.size() >= 2;
  }));
  EXPECT_FALSE((*late)->Take(absl::Milliseconds(50)).has_value());  // keep-last 1 per policy
  ASSERT_EQ(got.size(), 2u);
  for (const PolicyUpdate& p : got) {
    if (p.policy == "task") {
      EXPECT_EQ(p.version, 5u);
      EXPECT_EQ(p.checkpoint, MakePolicy(5, kBytes, "task").checkpoint);
    } else {
      EXPECT_EQ(p.policy, "safety");
      EXPECT_EQ(p.version, 3u);
    }
  }
  // Live samples follow the history.
  ASSERT_TRUE((*pub)->Publish(MakePolicy(6, kBytes, "task")).ok());
  std::optional<PolicyUpdate> next = (*late)->Take(absl::Seconds(5));
  ASSERT_TRUE(next.has_value());
  EXPECT_EQ(next->version, 6u);

  // A volatile subscriber joining late gets no history.
  QosProfile vol = QosProfile::Policy();
  vol.durability = Durability::kVolatile;
  auto volatile_sub = bus_->CreateSubscriber<PolicyUpdate>("policy", vol);
  ASSERT_TRUE(volatile_sub.ok());
  EXPECT_FALSE((*volatile_sub)->Take(absl::Milliseconds(100)).has_value());
}

TEST_P(BusContractTest, InvalidSamplesAreRejectedCountedAndNeverDelivered) {
  std::atomic<int> callbacks{0};
  auto cb_sub = bus_->CreateCallbackSubscriber<ObservationBatch>(
      "valid", "batch", [&](const ObservationBatch&) { callbacks.fetch_add(1); });
  auto sub = bus_->CreateSubscriber<ObservationBatch>("valid", "batch");
  auto pub = bus_->CreatePublisher<ObservationBatch>("valid", "batch");
  ASSERT_TRUE(cb_sub.ok() && sub.ok() && pub.ok());
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 2; }));

  ObservationBatch nan = MakeObs(1);
  nan.obs(1, 2) = std::numeric_limits<double>::quiet_NaN();
  ObservationBatch no_run = MakeObs(2);
  no_run.run_id.clear();
  ObservationBatch bad_size = MakeObs(3);
  bad_size.episode_start.pop_back();
  for (const auto& b : {nan, no_run, bad_size}) {
    EXPECT_TRUE((*pub)->Publish(b).ok());  // publishing does not validate; subscribers do
  }
  ASSERT_TRUE((*pub)->Publish(MakeObs(4)).ok());

  std::optional<ObservationBatch> got = (*sub)->Take(absl::Seconds(5));
  ASSERT_TRUE(got.has_value());
  EXPECT_EQ(got->step, 4u);
  EXPECT_FALSE((*sub)->Take(absl::Milliseconds(20)).has_value());
  ASSERT_TRUE(WaitFor([&] { return callbacks.load() == 1; }));
  for (const SubscriberStats& st : {(*sub)->stats(), (*cb_sub)->stats()}) {
    EXPECT_EQ(st.rejected, 3u);
    EXPECT_EQ(st.delivered, 1u);
    EXPECT_EQ(st.received, 4u);
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  EXPECT_EQ(callbacks.load(), 1);
}

// Issue 9, bad input over the wire: for every topic type, a subscriber of
// run "run-1" delivers the good sample only. Samples with a non-finite
// value or wrong sizes (a field that does not match the batch's shape) are
// rejected and counted; a valid sample of an unknown run is filtered and
// counted. Nothing bad reaches the application.
template <Message T>
void ExpectBadSamplesRefused(Bus& bus, const std::string& topic, const T& good,
                             const std::vector<T>& bad, T other_run) {
  SubscriberOptions only_run_1;
  only_run_1.run_id_filter = "run-1";
  auto sub = bus.CreateSubscriber<T>(topic, "batch", only_run_1);
  auto pub = bus.CreatePublisher<T>(topic, "batch");
  ASSERT_TRUE(sub.ok() && pub.ok()) << topic;
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; })) << topic;
  ASSERT_TRUE(good.Validate().ok()) << topic << ": " << good.Validate();
  ASSERT_TRUE(other_run.Validate().ok()) << topic;
  for (const T& b : bad) {
    ASSERT_FALSE(b.Validate().ok()) << topic << ": a bad sample validates";
    ASSERT_TRUE((*pub)->Publish(b).ok()) << topic;
  }
  ASSERT_TRUE((*pub)->Publish(other_run).ok()) << topic;
  ASSERT_TRUE((*pub)->Publish(good).ok()) << topic;
  std::optional<T> got = (*sub)->Take(absl::Seconds(5));
  ASSERT_TRUE(got.has_value()) << topic << ": the good sample was not delivered";
  EXPECT_EQ(got->run_id, "run-1") << topic;
  EXPECT_FALSE((*sub)->Take(absl::Milliseconds(50)).has_value()) << topic;
  const SubscriberStats st = (*sub)->stats();
  EXPECT_EQ(st.rejected, bad.size()) << topic;
  EXPECT_EQ(st.filtered, 1u) << topic;
  EXPECT_EQ(st.delivered, 1u) << topic;
}

TEST_P(BusContractTest, EveryTypeRefusesBadSamplesAndOtherRuns) {
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  const auto other = [](auto sample) {
    sample.run_id = "unknown-run";
    return sample;
  };
  {
    ObservationBatch good = MakeObs(1);
    good.run_id = "run-1";
    ObservationBatch nan = good, size = good;
    nan.obs(0, 0) = kNaN;
    size.episode_start.pop_back();
    ExpectBadSamplesRefused(*bus_, "bad_obs", good, {nan, size}, other(good));
  }
  {
    NominalActionBatch good;
    good.run_id = "run-1";
    good.action = Eigen::MatrixXd::Zero(2, 4);
    NominalActionBatch empty = good, no_rows = good;
    empty.action.resize(2, 0);
    no_rows.action.resize(0, 4);
    ExpectBadSamplesRefused(*bus_, "bad_nominal", good, {empty, no_rows}, other(good));
  }
  {
    ActionBatch good;
    good.run_id = "run-1";
    good.action = Eigen::MatrixXd::Zero(2, 4);
    good.intervened = {0, 1, 0, 0};
    ActionBatch nan = good, size = good;
    nan.action(1, 2) = kNaN;
    size.intervened.push_back(0);
    ExpectBadSamplesRefused(*bus_, "bad_action", good, {nan, size}, other(good));
  }
  {
    TransitionBatch good;
    good.run_id = "run-1";
    good.Resize(3, 2, 1);
    good.obs.setZero();
    good.action.setZero();
    good.reward.setZero();
    good.next_obs.setZero();
    good.cost.setZero();
    good.signed_distance.setConstant(1.0);
    TransitionBatch nan = good, size = good;
    nan.reward[1] = std::numeric_limits<double>::infinity();
    size.next_obs.resize(2, 2);
    size.next_obs.setZero();
    ExpectBadSamplesRefused(*bus_, "bad_transition", good, {nan, size}, other(good));
  }
  {
    PolicyUpdate good = MakePolicy(1, 64);
    good.run_id = "run-1";
    PolicyUpdate empty = good, version = good;
    empty.checkpoint.clear();
    version.version = 0;
    ExpectBadSamplesRefused(*bus_, "bad_policy", good, {empty, version}, other(good));
  }
  {
    LimbState good;
    good.run_id = "run-1";
    good.device_id = "limb0";
    LimbState nan = good, duty = good;
    nan.theta_x = kNaN;
    duty.coil_duty[2] = 1.5;
    ExpectBadSamplesRefused(*bus_, "bad_limb_state", good, {nan, duty}, other(good));
  }
  {
    LimbCommand good;
    good.run_id = "run-1";
    good.device_id = "limb0";
    good.discrete_action = 2;
    good.timeout_ms = 200;
    LimbCommand nan = good, timeout = good;
    nan.discrete_action = LimbCommand::kNoDiscreteAction;
    nan.coil_duty[0] = kNaN;
    timeout.timeout_ms = 0;
    ExpectBadSamplesRefused(*bus_, "bad_limb_command", good, {nan, timeout}, other(good));
  }
}

TEST_P(BusContractTest, MatchedPublishersCountsThePublishersOfTheTopic) {
  auto sub = bus_->CreateSubscriber<ObservationBatch>("matched_pubs", "batch");
  ASSERT_TRUE(sub.ok());
  EXPECT_EQ((*sub)->matched_publishers(), 0);
  std::unique_ptr<Bus> other = NewBus();
  ASSERT_NE(other, nullptr);
  auto a = bus_->CreatePublisher<ObservationBatch>("matched_pubs", "batch");
  auto b = other->CreatePublisher<ObservationBatch>("matched_pubs", "batch");
  auto elsewhere = bus_->CreatePublisher<ObservationBatch>("matched_pubs_other", "batch");
  ASSERT_TRUE(a.ok() && b.ok() && elsewhere.ok());
  EXPECT_TRUE(WaitFor([&] { return (*sub)->matched_publishers() == 2; }))
      << (*sub)->matched_publishers();
  a->reset();
  EXPECT_TRUE(WaitFor([&] { return (*sub)->matched_publishers() == 1; }))
      << (*sub)->matched_publishers();
}

TEST_P(BusContractTest, EverySubscriberGetsEverySample) {
  constexpr uint64_t kN = 1000;
  const QosProfile qos = ReliableQueue(32, absl::Seconds(10));
  std::vector<std::unique_ptr<Subscriber<ActionBatch>>> readers;
  for (int i = 0; i < 2; ++i) {
    auto s = bus_->CreateSubscriber<ActionBatch>("fanout", qos);
    ASSERT_TRUE(s.ok());
    readers.push_back(std::move(*s));
  }
  std::atomic<uint64_t> cb_count{0};
  std::atomic<uint64_t> cb_next{0};
  std::atomic<bool> cb_ordered{true};
  auto cb = bus_->CreateCallbackSubscriber<ActionBatch>("fanout", qos, [&](const ActionBatch& a) {
    if (a.step != cb_next.load()) cb_ordered = false;
    cb_next = a.step + 1;
    cb_count.fetch_add(1);
  });
  auto pub = bus_->CreatePublisher<ActionBatch>("fanout", qos);
  ASSERT_TRUE(cb.ok() && pub.ok());
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 3; }));

  std::vector<std::vector<uint64_t>> got(readers.size());
  std::vector<std::thread> threads;
  for (size_t r = 0; r < readers.size(); ++r) {
    threads.emplace_back([&, r] {
      while (got[r].size() < kN) {
        auto a = readers[r]->Take(absl::Seconds(10));
        if (!a) return;
        got[r].push_back(a->step);
      }
    });
  }
  ActionBatch a;
  a.run_id = "run-1";
  a.action = Eigen::MatrixXd::Zero(2, 3);
  a.intervened.assign(3, 0);
  for (uint64_t i = 0; i < kN; ++i) {
    a.step = i;
    ASSERT_TRUE((*pub)->Publish(a).ok());
  }
  for (auto& t : threads) t.join();
  for (const auto& g : got) {
    ASSERT_EQ(g.size(), kN);
    for (uint64_t i = 0; i < kN; ++i) ASSERT_EQ(g[i], i);
  }
  ASSERT_TRUE(WaitFor([&] { return cb_count.load() == kN; }));
  EXPECT_TRUE(cb_ordered.load());
}

TEST_P(BusContractTest, RunIdFilterDeliversOnlyThatRun) {
  SubscriberOptions only_a;
  only_a.run_id_filter = "run-A";
  auto sub = bus_->CreateSubscriber<ObservationBatch>("runs", "batch", only_a);
  auto all = bus_->CreateSubscriber<ObservationBatch>("runs", "batch");
  auto pub = bus_->CreatePublisher<ObservationBatch>("runs", "batch");
  ASSERT_TRUE(sub.ok() && all.ok() && pub.ok());
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 2; }));
  for (uint64_t i = 0; i < 10; ++i) {
    ASSERT_TRUE((*pub)->Publish(MakeObs(i, 1, 1, i % 2 == 0 ? "run-A" : "run-B")).ok());
  }
  ASSERT_TRUE(WaitFor([&] { return (*sub)->stats().received == 10; }));
  std::vector<ObservationBatch> got = (*sub)->TakeAll();
  ASSERT_EQ(got.size(), 5u);
  for (const auto& b : got) EXPECT_EQ(b.run_id, "run-A");
  EXPECT_EQ((*sub)->stats().filtered, 5u);
  ASSERT_TRUE(WaitFor([&] { return (*all)->stats().received == 10; }));
  EXPECT_EQ((*all)->TakeAll().size(), 10u);
}

TEST_P(BusContractTest, EnvIdFilterDeliversOnlyThatEnvIdAndOthersNeverFillTheQueue) {
  // A blocking keep-all subscriber of env_id 1 that nobody takes from: the
  // env_id 0 samples are filtered and never occupy its queue, so the writer
  // is never held back by them.
  SubscriberOptions only_1;
  only_1.run_id_filter = "run-A";
  only_1.env_id_filter = 1;
  auto sub = bus_->CreateSubscriber<ObservationBatch>("envs", "batch", only_1);
  auto pub = bus_->CreatePublisher<ObservationBatch>("envs", "batch");
  ASSERT_TRUE(sub.ok() && pub.ok());
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }));
  constexpr uint64_t kOthers = 200;  // > the "batch" queue of 64
  for (uint64_t i = 0; i < kOthers; ++i) {
    ASSERT_TRUE((*pub)->Publish(MakeObs(i, 1, 1, "run-A", 0)).ok()) << i;
  }
  ASSERT_TRUE((*pub)->Publish(MakeObs(0, 1, 1, "run-A", 1)).ok());
  ASSERT_TRUE((*pub)->Publish(MakeObs(0, 1, 1, "run-B", 1)).ok());
  ASSERT_TRUE(WaitFor([&] { return (*sub)->stats().received == kOthers + 2; }));
  std::vector<ObservationBatch> got = (*sub)->TakeAll();
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got[0].env_id, 1u);
  EXPECT_EQ(got[0].run_id, "run-A");
  EXPECT_EQ((*sub)->stats().filtered, kOthers + 1);
  // Types without an env_id pass the env_id filter.
  SubscriberOptions any_policy;
  any_policy.env_id_filter = 7;
  auto policies = bus_->CreateSubscriber<PolicyUpdate>("envs_policy", "policy", any_policy);
  auto policy_pub = bus_->CreatePublisher<PolicyUpdate>("envs_policy", "policy");
  ASSERT_TRUE(policies.ok() && policy_pub.ok());
  ASSERT_TRUE(WaitFor([&] { return (*policy_pub)->matched_subscribers() == 1; }));
  ASSERT_TRUE((*policy_pub)->Publish(MakePolicy(1, 64)).ok());
  EXPECT_TRUE((*policies)->Take(absl::Seconds(5)).has_value());
}

TEST_P(BusContractTest, CallbackExceptionsAreCountedAndDeliveryContinues) {
  std::atomic<int> calls{0};
  auto sub = bus_->CreateCallbackSubscriber<ObservationBatch>(
      "throws", "batch", [&](const ObservationBatch& b) {
        calls.fetch_add(1);
        if (b.step % 2 == 1) throw std::runtime_error("odd step");
      });
  auto pub = bus_->CreatePublisher<ObservationBatch>("throws", "batch");
  ASSERT_TRUE(sub.ok() && pub.ok());
  ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 1; }));
  for (uint64_t i = 0; i < 10; ++i) ASSERT_TRUE((*pub)->Publish(MakeObs(i)).ok());
  ASSERT_TRUE(WaitFor([&] { return calls.load() == 10; }));
  ASSERT_TRUE(WaitFor([&] { return (*sub)->stats().callback_errors == 5; }));
  EXPECT_EQ((*sub)->stats().delivered, 10u);
}

TEST_P(BusContractTest, TopicCarriesOneType) {
  auto pub = bus_->CreatePublisher<ObservationBatch>("typed", "batch");
  ASSERT_TRUE(pub.ok());
  auto wrong = bus_->CreateSubscriber<ActionBatch>("typed", "batch");
  ASSERT_FALSE(wrong.ok());
  EXPECT_TRUE(absl::IsInvalidArgument(wrong.status())) << wrong.status();
  EXPECT_THAT(std::string(wrong.status().message()), ::testing::HasSubstr("cosafe::ObservationBatch"));
}

TEST_P(BusContractTest, BadTopicNameOrQosIsInvalidArgument) {
  for (const char* name : {"", "1abc", "has space", "a/b"}) {
    auto p = bus_->CreatePublisher<ObservationBatch>(name, "batch");
    EXPECT_TRUE(absl::IsInvalidArgument(p.status())) << "'" << name << "': " << p.status();
  }
  auto unknown = bus_->CreateSubscriber<ObservationBatch>("ok_name", "fastest");
  EXPECT_TRUE(absl::IsInvalidArgument(unknown.status()));
  EXPECT_THAT(std::string(unknown.status().message()), ::testing::HasSubstr("policy"));
  QosProfile bad = QosProfile::Batch();
  bad.max_queue = 0;
  auto p = bus_->CreatePublisher<ObservationBatch>("ok_name", bad);
  EXPECT_TRUE(absl::IsInvalidArgument(p.status()));
  EXPECT_THAT(std::string(p.status().message()), ::testing::HasSubstr("max_queue"));
}

TEST_P(BusContractTest, IncompatibleQosDoesNotMatch) {
  auto pub = bus_->CreatePublisher<ObservationBatch>("incompat", "state");  // best-effort
  auto sub = bus_->CreateSubscriber<ObservationBatch>("incompat", "batch");  // reliable
  ASSERT_TRUE(pub.ok() && sub.ok());
  ASSERT_TRUE((*pub)->Publish(MakeObs(1)).ok());
  EXPECT_EQ((*pub)->matched_subscribers(), 0);
  EXPECT_FALSE((*sub)->Take(absl::Milliseconds(50)).has_value());
}

TEST_P(BusContractTest, StoppedBusRefusesAndWakes) {
  auto pub = bus_->CreatePublisher<ObservationBatch>("stop", "batch");
  auto sub = bus_->CreateSubscriber<ObservationBatch>("stop", "batch");
  ASSERT_TRUE(pub.ok() && sub.ok());
  std::thread reader([&] {
    const absl::Time t0 = absl::Now();
    EXPECT_FALSE((*sub)->Take(absl::Seconds(30)).has_value());
    EXPECT_LT(absl::Now() - t0, absl::Seconds(10));
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  bus_->Stop();
  reader.join();
  EXPECT_TRUE(absl::IsCancelled((*pub)->Publish(MakeObs(1)))) << (*pub)->Publish(MakeObs(1));
  EXPECT_TRUE(absl::IsFailedPrecondition(
      bus_->CreatePublisher<ObservationBatch>("stop2", "batch").status()));
  bus_->Stop();  // idempotent
  bus_.reset();  // handles outlive the bus
  EXPECT_FALSE((*sub)->Take(absl::ZeroDuration()).has_value());
}

// Destroys the bus while a publisher thread is publishing (back-pressured)
// and a slow callback is running; everything must wind down in bounded time.
TEST_P(BusContractTest, CleanShutdownWithSamplesInFlight) {
  RunBounded(absl::Seconds(20), [&] {
    const QosProfile qos = ReliableQueue(8, absl::Seconds(30));
    std::atomic<int> in_callback{0};
    std::atomic<uint64_t> callbacks{0};
    auto sub = bus_->CreateCallbackSubscriber<ObservationBatch>(
        "inflight", qos, [&](const ObservationBatch&) {
          in_callback.fetch_add(1);
          std::this_thread::sleep_for(std::chrono::milliseconds(20));
          callbacks.fetch_add(1);
          in_callback.fetch_sub(1);
        });
    auto pub = bus_->CreatePublisher<ObservationBatch>("inflight", qos);
    ASSERT_TRUE(sub.ok() && pub.ok());
    std::atomic<uint64_t> published{0};
    absl::Status last;
    std::thread publisher([&] {
      for (uint64_t i = 0;; ++i) {
        absl::Status s = (*pub)->Publish(MakeObs(i));
        if (!s.ok()) {
          last = s;
          return;
        }
        published.fetch_add(1);
      }
    });
    EXPECT_TRUE(WaitFor([&] { return callbacks.load() >= 2 && published.load() > 8; }));
    bus_.reset();  // Stop + destroy with a full queue, a blocked publisher and a running callback
    const uint64_t after_stop = callbacks.load();
    EXPECT_EQ(in_callback.load(), 0);  // Stop waited for the running callback
    publisher.join();
    EXPECT_TRUE(absl::IsCancelled(last)) << last;
    std::this_thread::sleep_for(std::chrono::milliseconds(60));
    EXPECT_EQ(callbacks.load(), after_stop);  // no callback after Stop returned
    sub->reset();
    pub->reset();
  });
}

// A callback that publishes (back-pressured) on another topic of the same bus
// while the bus stops: no deadlock.
TEST_P(BusContractTest, ShutdownWhileCallbackIsBlockedPublishing) {
  RunBounded(absl::Seconds(20), [&] {
    const QosProfile qos = ReliableQueue(2, absl::Seconds(30));
    auto downstream_pub = bus_->CreatePublisher<ActionBatch>("chain_b", qos);
    auto downstream_sub = bus_->CreateSubscriber<ActionBatch>("chain_b", qos);  // never reads
    ASSERT_TRUE(downstream_pub.ok() && downstream_sub.ok());
    std::atomic<int> forwarded{0};
    auto relay = bus_->CreateCallbackSubscriber<ObservationBatch>(
        "chain_a", qos, [&](const ObservationBatch& o) {
          ActionBatch a;
          a.run_id = o.run_id;
          a.step = o.step;
          a.action = Eigen::MatrixXd::Zero(1, o.num_envs());
          a.intervened.assign(static_cast<size_t>(o.num_envs()), 0);
          if ((*downstream_pub)->Publish(a).ok()) forwarded.fetch_add(1);
        });
    auto pub = bus_->CreatePublisher<ObservationBatch>("chain_a", qos);
    ASSERT_TRUE(relay.ok() && pub.ok());
    for (uint64_t i = 0; i < 4; ++i) ASSERT_TRUE((*pub)->Publish(MakeObs(i)).ok());
    // inproc: the third forward blocks (downstream queue of 2). A DDS backend
    // buffers more per key (writer history + reader + queue), so it may
    // forward all four before it blocks: wait for at least two.
    ASSERT_TRUE(WaitFor([&] { return forwarded.load() >= 2; }));
    bus_->Stop();
  });
}

}  // namespace cosafe::transport::testing
