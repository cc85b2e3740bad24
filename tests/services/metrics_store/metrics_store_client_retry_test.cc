// GrpcMetricsClient's retries (issue 9): a batch or call that fails with a
// transient error is resent with back-off until the store answers, a
// permanent error drops only its batch, an exhausted budget drops and counts
// everything queued, a partly committed stream is resent only from the
// failed batch on, CreateRun is sent once, and Flush and the destructor
// end within the budget. The server is started late on a port the client
// already dials, so every retry path runs against the real gRPC stack.
#include <chrono>
#include <future>
#include <string>
#include <thread>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/metrics_store/grpc_metrics_client.h"
#include "tests/libs/store/store_test_util.h"
#include "tests/services/metrics_store/metrics_store_fault_util.h"

namespace cosafe::services {
namespace {

using ::testing::HasSubstr;
using fault_test::CheckExactlyOnce;
using fault_test::Points;
using fault_test::RestartableStore;
using fault_test::UnusedPort;
using Clock = std::chrono::steady_clock;

GrpcMetricsClientOptions FastOptions(const std::string& target, int64_t budget_ms) {
  GrpcMetricsClientOptions o;
  o.target = target;
  o.call_deadline_ms = 2000;
  o.initial_retry_backoff_ms = 20;
  o.max_retry_backoff_ms = 200;
  o.max_reconnect_backoff_ms = 100;
  o.retry_budget_ms = budget_ms;
  return o;
}

// Creates the database with one run (through the library) and returns its id.
std::string CreateRunInDb(const std::string& db) {
  auto store = store::MetricsStore::Open(db);
  EXPECT_TRUE(store.ok()) << store.status();
  if (!store.ok()) return "";
  const int64_t exp = (*store)->GetOrCreateExperiment("retry").value();
  return (*store)->CreateRun(exp, "r", "", 1).value();
}

TEST(MetricsStoreClientRetryTest, OptionsAreValidatedNamingTheField) {
  GrpcMetricsClientOptions o = FastOptions("127.0.0.1:1", 1000);
  EXPECT_TRUE(ValidateGrpcMetricsClientOptions(o).ok());
  o.initial_retry_backoff_ms = 0;
  EXPECT_THAT(ValidateGrpcMetricsClientOptions(o).message(),
              HasSubstr("GrpcMetricsClientOptions.initial_retry_backoff_ms"));
  o = FastOptions("127.0.0.1:1", 1000);
  o.max_retry_backoff_ms = o.initial_retry_backoff_ms - 1;
  EXPECT_THAT(ValidateGrpcMetricsClientOptions(o).message(),
              HasSubstr("GrpcMetricsClientOptions.max_retry_backoff_ms"));
  o = FastOptions("127.0.0.1:1", -1);
  EXPECT_THAT(ValidateGrpcMetricsClientOptions(o).message(),
              HasSubstr("GrpcMetricsClientOptions.retry_budget_ms"));
  o.retry_budget_ms = 0;
  EXPECT_TRUE(ValidateGrpcMetricsClientOptions(o).ok());
  GrpcMetricsClientOptions defaults;
  EXPECT_EQ(defaults.initial_retry_backoff_ms, 100);
  EXPECT_EQ(defaults.max_retry_backoff_ms, 5000);
  EXPECT_EQ(defaults.retry_budget_ms, 120000);
}

TEST(MetricsStoreClientRetryTest, TransientCodesAreTheDocumentedOnes) {
  using C = absl::StatusCode;
  for (C c : {C::kUnavailable, C::kDeadlineExceeded, C::kResourceExhausted, C::kAborted,
              C::kCancelled}) {
    EXPECT_TRUE(IsTransientMetricsStoreError(c, false)) << absl::StatusCodeToString(c);
    EXPECT_TRUE(IsTransientMetricsStoreError(c, true)) << absl::StatusCodeToString(c);
  }
  EXPECT_TRUE(IsTransientMetricsStoreError(C::kFailedPrecondition, true));
  EXPECT_FALSE(IsTransientMetricsStoreError(C::kFailedPrecondition, false));
  for (C c : {C::kInvalidArgument, C::kNotFound, C::kAlreadyExists, C::kPermissionDenied,
              C::kUnauthenticated, C::kDataLoss, C::kInternal, C::kUnknown}) {
    EXPECT_FALSE(IsTransientMetricsStoreError(c, true)) << absl::StatusCodeToString(c);
  }
}

// Points sent before the server exists are delivered once it starts.
TEST(MetricsStoreClientRetryTest, BatchesWaitForAServerThatStartsLate) {
  store::testing::TempDir dir;
  const std::string db = dir.File("late.db");
  const std::string run = CreateRunInDb(db);
  const int port = UnusedPort();
  RestartableStore server(db, port);
  auto client = GrpcMetricsClient::Create(FastOptions(server.address(), 30000));
  ASSERT_TRUE(client.ok()) << client.status();
  for (int b = 0; b < 10; ++b) ASSERT_TRUE((*client)->LogMetricsAsync(run, Points("k", b * 100, 100)).ok());
  ASSERT_TRUE((*client)
                  ->LogEpisodesAsync(run, {store::EpisodeRecord{store::EpisodePhase::kTrain, 0, 10,
                                                                1.0, 0.0, 10, false, true}})
                  .ok());
  std::this_thread::sleep_for(std::chrono::milliseconds(600));
  EXPECT_GT((*client)->delivery_stats().retries, 0);
  EXPECT_EQ((*client)->delivery_stats().last_error.code(), absl::StatusCode::kUnavailable);
  ASSERT_TRUE(server.Start().ok());
  EXPECT_TRUE((*client)->Flush().ok());
  const DeliveryStats stats = (*client)->delivery_stats();
  EXPECT_EQ(stats.points_sent, 1000);
  EXPECT_EQ(stats.points_undelivered, 0);
  EXPECT_EQ(stats.episodes_sent, 1);
  EXPECT_EQ(stats.episodes_undelivered, 0);
  EXPECT_EQ(CheckExactlyOnce(server.store(), run, {{"k", 1000}}), "");
  EXPECT_EQ(server.store().GetEpisodes(run, store::EpisodePhase::kTrain)->size(), 1U);
}

// The budget bounds Flush; what was dropped is counted exactly and named.
TEST(MetricsStoreClientRetryTest, AnExhaustedBudgetDropsAndCountsEverythingQueued) {
  const int port = UnusedPort();
  auto client = GrpcMetricsClient::Create(FastOptions("127.0.0.1:" + std::to_string(port), 400));
  ASSERT_TRUE(client.ok()) << client.status();
  const std::string run(32, 'a');
  for (int b = 0; b < 5; ++b) ASSERT_TRUE((*client)->LogMetricsAsync(run, Points("k", b * 7, 7)).ok());
  ASSERT_TRUE((*client)->LogEpisodesAsync(run, {store::EpisodeRecord{}, store::EpisodeRecord{}}).ok());
  const auto start = Clock::now();
  const absl::Status flushed = (*client)->Flush();
  const auto took = Clock::now() - start;
  EXPECT_EQ(flushed.code(), absl::StatusCode::kUnavailable) << flushed;
  EXPECT_THAT(flushed.message(), HasSubstr("35 points and 2 episodes could not be delivered"));
  EXPECT_THAT(flushed.message(), HasSubstr("retry_budget_ms"));
  EXPECT_GE(took, std::chrono::milliseconds(350));
  EXPECT_LT(took, std::chrono::seconds(3));
  const DeliveryStats stats = (*client)->delivery_stats();
  EXPECT_EQ(stats.points_sent, 0);
  EXPECT_EQ(stats.points_undelivered, 35);
  EXPECT_EQ(stats.episodes_undelivered, 2);
  EXPECT_GT(stats.retries, 2);
  EXPECT_TRUE((*client)->Flush().ok());  // reported once
}

// A permanent error drops its batch only; a stream that failed part-way is
// resent from the failed batch on (the server's trailers say how far it got).
TEST(MetricsStoreClientRetryTest, APermanentErrorDropsOnlyItsBatchOfAPartlyCommittedStream) {
  store::testing::TempDir dir;
  const std::string db = dir.File("partial.db");
  const std::string run = CreateRunInDb(db);
  RestartableStore server(db, UnusedPort());
  auto client = GrpcMetricsClient::Create(FastOptions(server.address(), 30000));
  ASSERT_TRUE(client.ok()) << client.status();
  // Queued while the server is down, the three go out as one stream.
  ASSERT_TRUE((*client)->LogMetricsAsync(run, Points("a", 0, 10)).ok());
  ASSERT_TRUE((*client)->LogMetricsAsync(std::string(32, 'f'), Points("a", 0, 3)).ok());
  ASSERT_TRUE((*client)->LogMetricsAsync(run, Points("b", 0, 10)).ok());
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  ASSERT_TRUE(server.Start().ok());
  const absl::Status flushed = (*client)->Flush();
  EXPECT_EQ(flushed.code(), absl::StatusCode::kNotFound) << flushed;
  EXPECT_THAT(flushed.message(), HasSubstr("3 points and 0 episodes"));
  const DeliveryStats stats = (*client)->delivery_stats();
  EXPECT_EQ(stats.points_sent, 20);
  EXPECT_EQ(stats.points_undelivered, 3);
  EXPECT_EQ(stats.last_error.code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(CheckExactlyOnce(server.store(), run, {{"a", 10}, {"b", 10}}), "");
}

TEST(MetricsStoreClientRetryTest, SynchronousCallsRetryUntilTheServerAnswers) {
  store::testing::TempDir dir;
  const std::string db = dir.File("sync.db");
  const std::string run = CreateRunInDb(db);
  RestartableStore server(db, UnusedPort());
  auto client = GrpcMetricsClient::Create(FastOptions(server.address(), 30000));
  ASSERT_TRUE(client.ok()) << client.status();
  auto params = std::async(std::launch::async, [&] {
    return (*client)->LogParams(run, {{"lr", "0.1"}});
  });
  auto artifact = std::async(std::launch::async, [&] {
    return (*client)->PutArtifact(run, "ckpt", "application/octet-stream", std::string(5000, 'w'));
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  ASSERT_TRUE(server.Start().ok());
  EXPECT_TRUE(params.get().ok());
  EXPECT_TRUE(artifact.get().ok());
  EXPECT_TRUE((*client)->SetTags(run, {{"t", "1"}}).ok());
  EXPECT_TRUE((*client)->SetRunStatus(run, store::RunStatus::kFinished, "done").ok());
  EXPECT_GT((*client)->delivery_stats().retries, 0);
  EXPECT_EQ(server.store().GetParams(run)->at("lr"), "0.1");
  EXPECT_EQ(server.store().GetArtifact(run, "ckpt")->bytes, std::string(5000, 'w'));
  // A conflicting param is permanent: answered at once, not retried.
  const int64_t retries = (*client)->delivery_stats().retries;
  const absl::Status conflict = (*client)->LogParams(run, {{"lr", "0.2"}});
  EXPECT_EQ(conflict.code(), absl::StatusCode::kFailedPrecondition) << conflict;
  EXPECT_EQ((*client)->delivery_stats().retries, retries);
}

// CreateRun waits for the connection, then is sent once: one run, not two.
TEST(MetricsStoreClientRetryTest, CreateRunWaitsForTheConnectionAndCreatesOneRun) {
  store::testing::TempDir dir;
  const std::string db = dir.File("create.db");
  RestartableStore server(db, UnusedPort());
  auto client = GrpcMetricsClient::Create(FastOptions(server.address(), 30000));
  ASSERT_TRUE(client.ok()) << client.status();
  auto run = std::async(std::launch::async, [&] { return (*client)->CreateRun("e", "r", "", 7); });
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  ASSERT_TRUE(server.Start().ok());
  auto id = run.get();
  ASSERT_TRUE(id.ok()) << id.status();
  auto runs = server.store().ListRuns();
  ASSERT_TRUE(runs.ok());
  ASSERT_EQ(runs->size(), 1U);
  EXPECT_EQ((*runs)[0].run_id, *id);
}

TEST(MetricsStoreClientRetryTest, WithoutABudgetFailuresAreReportedAtOnce) {
  const int port = UnusedPort();
  auto client = GrpcMetricsClient::Create(FastOptions("127.0.0.1:" + std::to_string(port), 0));
  ASSERT_TRUE(client.ok());
  const auto start = Clock::now();
  EXPECT_EQ((*client)->CreateRun("e", "r", "", 0).status().code(), absl::StatusCode::kUnavailable);
  ASSERT_TRUE((*client)->LogMetricsAsync(std::string(32, 'a'), Points("k", 0, 4)).ok());
  const absl::Status flushed = (*client)->Flush();
  EXPECT_EQ(flushed.code(), absl::StatusCode::kUnavailable);
  EXPECT_THAT(flushed.message(), HasSubstr("4 points"));
  EXPECT_LT(Clock::now() - start, std::chrono::seconds(2));
  EXPECT_EQ((*client)->delivery_stats().retries, 0);
}

TEST(MetricsStoreClientRetryTest, TheDestructorEndsWithinTheBudget) {
  const int port = UnusedPort();
  auto client = GrpcMetricsClient::Create(FastOptions("127.0.0.1:" + std::to_string(port), 500));
  ASSERT_TRUE(client.ok());
  for (int b = 0; b < 50; ++b) {
    ASSERT_TRUE((*client)->LogMetricsAsync(std::string(32, 'a'), Points("k", b, 1)).ok());
  }
  const auto start = Clock::now();
  client->reset();
  EXPECT_LT(Clock::now() - start, std::chrono::seconds(3));
}

}  // namespace
}  // namespace cosafe::services
