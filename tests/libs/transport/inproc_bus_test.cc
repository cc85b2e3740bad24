// The inproc backend: the shared contract suite plus what only an
// in-process bus can promise (domains, zero-copy, timing of back-pressure,
// self-destruction from a callback) and the backend registry.
#include "libs/transport/inproc_bus.h"

#include "absl/strings/str_cat.h"

#include "tests/libs/transport/bus_contract.h"

namespace cosafe::transport::testing {
namespace {

INSTANTIATE_TEST_SUITE_P(Inproc, BusContractTest, ::testing::Values("inproc"));

TEST(BusRegistry, UnknownBackendIsInvalidArgumentListingRegistered) {
  auto bus = CreateBus("nosuch");
  ASSERT_FALSE(bus.ok());
  EXPECT_TRUE(absl::IsInvalidArgument(bus.status()));
  EXPECT_THAT(std::string(bus.status().message()), ::testing::HasSubstr("'nosuch'"));
  EXPECT_THAT(std::string(bus.status().message()), ::testing::HasSubstr("inproc"));
  EXPECT_THAT(BusBackendNames(), ::testing::Contains("inproc"));
}

TEST(BusRegistry, RegisterRejectsDuplicatesAndEmpty) {
  EXPECT_TRUE(absl::IsAlreadyExists(RegisterBusBackend("inproc", &CreateInprocBus)));
  EXPECT_TRUE(absl::IsInvalidArgument(RegisterBusBackend("", &CreateInprocBus)));
  EXPECT_TRUE(absl::IsInvalidArgument(RegisterBusBackend("empty", BusFactory())));
  // The registry is process-wide: a fresh name per run (--gtest_repeat).
  static int run = 0;
  const std::string alias = absl::StrCat("inproc_alias_", run++);
  ASSERT_TRUE(RegisterBusBackend(alias, &CreateInprocBus).ok());
  EXPECT_TRUE(absl::IsAlreadyExists(RegisterBusBackend(alias, &CreateInprocBus)));
  auto bus = CreateBus(alias);
  ASSERT_TRUE(bus.ok()) << bus.status();
  EXPECT_EQ((*bus)->backend_name(), "inproc");
  EXPECT_THAT(BusBackendNames(), ::testing::Contains(alias));
}

TEST(BusRegistry, NegativeDomainIsInvalidArgument) {
  BusOptions o;
  o.domain_id = -1;
  EXPECT_TRUE(absl::IsInvalidArgument(CreateBus("inproc", o).status()));
}

TEST(InprocBus, BusesShareTopicsPerDomainOnly) {
  BusOptions d1;
  d1.domain_id = 301;
  BusOptions d2;
  d2.domain_id = 302;
  auto a = CreateBus("inproc", d1);
  auto b = CreateBus("inproc", d1);
  auto c = CreateBus("inproc", d2);
  ASSERT_TRUE(a.ok() && b.ok() && c.ok());
  auto pub = (*a)->CreatePublisher<ObservationBatch>("shared", "batch");
  auto same = (*b)->CreateSubscriber<ObservationBatch>("shared", "batch");
  auto other = (*c)->CreateSubscriber<ObservationBatch>("shared", "batch");
  ASSERT_TRUE(pub.ok() && same.ok() && other.ok());
  ASSERT_TRUE((*pub)->Publish(MakeObs(7)).ok());
  auto got = (*same)->Take(absl::Seconds(1));
  ASSERT_TRUE(got.has_value());
  EXPECT_EQ(got->step, 7u);
  EXPECT_FALSE((*other)->Take(absl::Milliseconds(10)).has_value());
  EXPECT_EQ((*pub)->matched_subscribers(), 1);
  // Stopping the subscriber's bus leaves the publisher's bus working.
  (*b)->Stop();
  EXPECT_TRUE((*pub)->Publish(MakeObs(8)).ok());
  EXPECT_EQ((*pub)->matched_subscribers(), 0);
}

TEST(InprocBus, SlowReliableSubscriberSlowsThePublisher) {
  BusOptions o;
  o.domain_id = 303;
  auto bus = CreateBus("inproc", o);
  ASSERT_TRUE(bus.ok());
  const QosProfile qos = ReliableQueue(4, absl::Seconds(10));
  std::atomic<int> n{0};
  auto sub = (*bus)->CreateCallbackSubscriber<ObservationBatch>(
      "bp", qos, [&](const ObservationBatch&) {
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
        n.fetch_add(1);
      });
  auto pub = (*bus)->CreatePublisher<ObservationBatch>("bp", qos);
  ASSERT_TRUE(sub.ok() && pub.ok());
  const absl::Time t0 = absl::Now();
  for (uint64_t i = 0; i < 50; ++i) ASSERT_TRUE((*pub)->Publish(MakeObs(i)).ok());
  // At most max_queue + 1 samples can be ahead of the callback: the other
  // ~45 waited for a 2 ms callback each.
  EXPECT_GE(absl::Now() - t0, absl::Milliseconds(80));
  ASSERT_TRUE(WaitFor([&] { return n.load() == 50; }));
}

TEST(InprocBus, SamplesAreSharedNotCopiedPerSubscriber) {
  BusOptions o;
  o.domain_id = 304;
  auto bus = CreateBus("inproc", o);
  ASSERT_TRUE(bus.ok());
  auto s1 = (*bus)->CreateSubscriber<PolicyUpdate>("zc", "policy");
  auto s2 = (*bus)->CreateSubscriber<PolicyUpdate>("zc", "policy");
  auto pub = (*bus)->CreatePublisher<PolicyUpdate>("zc", "policy");
  ASSERT_TRUE(s1.ok() && s2.ok() && pub.ok());
  auto sample = std::make_shared<PolicyUpdate>(MakePolicy(1, 1 << 20));
  const PolicyUpdate* raw = sample.get();
  ASSERT_TRUE((*pub)->Publish(std::move(sample)).ok());
  EXPECT_EQ((*s1)->TakeShared(absl::Seconds(1)).get(), raw);
  EXPECT_EQ((*s2)->TakeShared(absl::Seconds(1)).get(), raw);
}

TEST(InprocBus, DestroyingASubscriberUnblocksItsPublisher) {
  BusOptions o;
  o.domain_id = 305;
  auto bus = CreateBus("inproc", o);
  ASSERT_TRUE(bus.ok());
  RunBounded(absl::Seconds(10), [&] {
    const QosProfile qos = ReliableQueue(1, absl::Seconds(30));
    auto sub = (*bus)->CreateSubscriber<ObservationBatch>("unblock", qos);
    auto pub = (*bus)->CreatePublisher<ObservationBatch>("unblock", qos);
    ASSERT_TRUE(sub.ok() && pub.ok());
    ASSERT_TRUE((*pub)->Publish(MakeObs(0)).ok());
    absl::Status blocked_result = absl::UnknownError("not run");
    std::thread t([&] { blocked_result = (*pub)->Publish(MakeObs(1)); });
    std::this_thread::sleep_for(std::chrono::milliseconds(30));
    sub->reset();
    t.join();
    EXPECT_TRUE(blocked_result.ok()) << blocked_result;
  });
}

TEST(InprocBus, CallbackMayDestroyItsOwnSubscriber) {
  BusOptions o;
  o.domain_id = 306;
  auto bus = CreateBus("inproc", o);
  ASSERT_TRUE(bus.ok());
  RunBounded(absl::Seconds(10), [&] {
    std::unique_ptr<Subscriber<ObservationBatch>> sub;
    std::mutex mu;
    std::atomic<int> calls{0};
    auto created = (*bus)->CreateCallbackSubscriber<ObservationBatch>(
        "selfdestroy", "batch", [&](const ObservationBatch&) {
          calls.fetch_add(1);
          std::lock_guard<std::mutex> lock(mu);
          sub.reset();  // detaches its own delivery thread instead of self-joining
        });
    ASSERT_TRUE(created.ok());
    {
      std::lock_guard<std::mutex> lock(mu);
      sub = std::move(*created);
    }
    auto pub = (*bus)->CreatePublisher<ObservationBatch>("selfdestroy", "batch");
    ASSERT_TRUE(pub.ok());
    ASSERT_TRUE((*pub)->Publish(MakeObs(0)).ok());
    ASSERT_TRUE(WaitFor([&] { return calls.load() == 1; }));
    ASSERT_TRUE(WaitFor([&] { return (*pub)->matched_subscribers() == 0; }));
    EXPECT_TRUE((*pub)->Publish(MakeObs(1)).ok());
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(20));  // let the detached thread exit
}

TEST(InprocBus, TransientLocalHistoryDiesWithItsPublisher) {
  BusOptions o;
  o.domain_id = 307;
  auto bus = CreateBus("inproc", o);
  ASSERT_TRUE(bus.ok());
  {
    auto pub = (*bus)->CreatePublisher<PolicyUpdate>("gone", "policy");
    ASSERT_TRUE(pub.ok());
    ASSERT_TRUE((*pub)->Publish(MakePolicy(1, 16)).ok());
  }
  auto late = (*bus)->CreateSubscriber<PolicyUpdate>("gone", "policy");
  ASSERT_TRUE(late.ok());
  EXPECT_FALSE((*late)->Take(absl::Milliseconds(10)).has_value());
}

}  // namespace
}  // namespace cosafe::transport::testing
