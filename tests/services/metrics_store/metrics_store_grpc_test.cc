// The metrics store over gRPC on 127.0.0.1: writes through GrpcMetricsClient
// (async metrics and episodes, a 3 MB artifact streamed in slices) read back
// through the raw cosafe.metrics.v1 stub must equal what the store holds;
// bad requests are INVALID_ARGUMENT naming the field and write nothing; an
// unknown run is NOT_FOUND; health is SERVING; a missing server is
// UNAVAILABLE quickly; Stop() during a client stream ends the call cleanly.
#include "services/metrics_store/metrics_store_grpc.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <future>
#include <limits>
#include <map>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "gmock/gmock.h"
#include "grpcpp/generic/generic_stub.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "proto/cosafe/metrics/v1/metrics_service.grpc.pb.h"
#include "services/metrics_store/grpc_metrics_client.h"
#include "services/metrics_store/metrics_store_service.h"
#include "tests/proto/grpc_test_util.h"

namespace cosafe::services {
namespace {

namespace pb = cosafe::metrics::v1;
using ::testing::HasSubstr;
using Clock = std::chrono::steady_clock;

std::string TempDb(const std::string& name) {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() /
      ("cosafe_metrics_store_grpc_test_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir / name);
  return (dir / name / "cosafe.db").string();
}

// A 127.0.0.1 port nobody listens on (bound, then released).
int UnusedPort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  socklen_t len = sizeof(addr);
  int port = 0;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0 &&
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0) {
    port = ntohs(addr.sin_port);
  }
  ::close(fd);
  return port;
}

std::vector<store::MetricPoint> Points(const std::string& key, int64_t first, int count) {
  std::vector<store::MetricPoint> p;
  for (int i = 0; i < count; ++i) {
    const int64_t step = first + i;
    p.push_back({key, step, 1'700'000'000'000 + step,
                 std::sin(0.01 * static_cast<double>(step)) * static_cast<double>(step)});
  }
  return p;
}

class MetricsStoreGrpcTest : public ::testing::Test {
 protected:
  void SetUp() override {
    MetricsStoreOptions o;
    o.db_path = TempDb(::testing::UnitTest::GetInstance()->current_test_info()->name());
    auto service = MetricsStoreService::Create(o);
    ASSERT_TRUE(service.ok()) << service.status();
    service_ = std::move(*service);
    ASSERT_TRUE(service_->Start().ok());
    MetricsStoreGrpcOptions g;
    g.shutdown_grace_ms = 200;
    auto server = MetricsStoreGrpcServer::Create(service_.get(), g);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = std::move(*server);
    ASSERT_TRUE(server_->Start().ok());
    ASSERT_GT(server_->port(), 0);
    EXPECT_EQ(server_->address(), "127.0.0.1:" + std::to_string(server_->port()));
    GrpcMetricsClientOptions c;
    c.target = server_->address();
    auto client = GrpcMetricsClient::Create(c);
    ASSERT_TRUE(client.ok()) << client.status();
    client_ = std::move(*client);
    stub_ = pb::MetricsStore::NewStub(proto_test::LoopbackChannel(server_->port()));
  }
  void TearDown() override {
    client_.reset();
    if (server_) server_->Stop();
    if (service_) service_->Stop();
  }
  store::MetricsStore& store() { return service_->store(); }
  std::unique_ptr<grpc::ClientContext> Context() {
    auto context = std::make_unique<grpc::ClientContext>();
    proto_test::SetDeadline(*context, std::chrono::seconds(10));
    return context;
  }
  std::string NewRun() {
    auto run = client_->CreateRun("exp", "run", "", 1);
    EXPECT_TRUE(run.ok()) << run.status();
    return run.ok() ? *run : "";
  }

  std::unique_ptr<MetricsStoreService> service_;
  std::unique_ptr<MetricsStoreGrpcServer> server_;
  std::unique_ptr<GrpcMetricsClient> client_;
  std::unique_ptr<pb::MetricsStore::Stub> stub_;
};

TEST_F(MetricsStoreGrpcTest, WritesThroughTheClientReadBackThroughTheStubEqualTheStore) {
  auto run = client_->CreateRun("exp", "run-1", "spec: 1", 42);
  ASSERT_TRUE(run.ok()) << run.status();
  EXPECT_EQ(run->size(), 32u);
  ASSERT_TRUE(client_->LogParams(*run, {{"lr", "0.001"}, {"algo", "sac"}}).ok());
  ASSERT_TRUE(client_->SetTags(*run, {{"host", "a"}}).ok());
  ASSERT_TRUE(client_->SetTags(*run, {{"host", "b"}}).ok());  // last write wins
  ASSERT_TRUE(client_->SetRunStatus(*run, store::RunStatus::kFinished, "done").ok());

  // 10k points: 7500 of one key and 2500 of another, in 500-point batches.
  for (int b = 0; b < 15; ++b) {
    ASSERT_TRUE(client_->LogMetricsAsync(*run, Points("train/loss", b * 500, 500)).ok());
    if (b % 3 == 0) {
      ASSERT_TRUE(client_->LogMetricsAsync(*run, Points("train/cost", b / 3 * 500, 500)).ok());
    }
  }
  std::vector<store::EpisodeRecord> episodes;
  for (int i = 0; i < 5; ++i) {
    store::EpisodeRecord e;
    e.phase = i < 3 ? store::EpisodePhase::kTrain : store::EpisodePhase::kEval;
    e.episode = i;
    e.step = 100 * i;
    e.episode_return = 1.5 * i;
    e.cost = 0.25 * i;
    e.length = 10 + i;
    e.violated = i % 2 == 1;
    e.success = i == 4;
    episodes.push_back(e);
  }
  ASSERT_TRUE(client_->LogEpisodesAsync(*run, episodes).ok());
  ASSERT_TRUE(client_->PutTrajectory(*run, {"eval/filtered", 3, 2, {1, 2, 3, 4, 5, 6}}).ok());

  std::string blob(3 * 1024 * 1024 + 17, '\0');
  std::mt19937 rng(7);
  for (char& ch : blob) ch = static_cast<char>(rng() & 0xff);
  ASSERT_TRUE(
      client_->PutArtifact(*run, "checkpoints/final", "application/octet-stream", blob).ok());
  ASSERT_TRUE(client_->Flush().ok());

  // Run, params, tags.
  pb::GetRunRequest rr;
  rr.set_run_id(*run);
  pb::Run got_run;
  ASSERT_TRUE(stub_->GetRun(Context().get(), rr, &got_run).ok());
  EXPECT_EQ(got_run.name(), "run-1");
  EXPECT_EQ(got_run.experiment_name(), "exp");
  EXPECT_EQ(got_run.spec(), "spec: 1");
  EXPECT_EQ(got_run.seed(), 42u);
  EXPECT_EQ(got_run.status(), pb::RUN_STATUS_FINISHED);
  EXPECT_TRUE(got_run.has_end_time_ms());
  pb::GetParamsRequest pr;
  pr.set_run_id(*run);
  pb::GetParamsResponse params;
  ASSERT_TRUE(stub_->GetParams(Context().get(), pr, &params).ok());
  EXPECT_EQ((std::map<std::string, std::string>(params.params().begin(), params.params().end())),
            (std::map<std::string, std::string>{{"algo", "sac"}, {"lr", "0.001"}}));
  pb::GetTagsRequest tr;
  tr.set_run_id(*run);
  pb::GetTagsResponse tags;
  ASSERT_TRUE(stub_->GetTags(Context().get(), tr, &tags).ok());
  ASSERT_EQ(tags.tags().size(), 1u);
  EXPECT_EQ(tags.tags().at("host"), "b");

  // Metric keys.
  pb::MetricKeysRequest kr;
  kr.set_run_id(*run);
  pb::MetricKeysResponse keys;
  ASSERT_TRUE(stub_->MetricKeys(Context().get(), kr, &keys).ok());
  auto store_keys = store().MetricKeys(*run);
  ASSERT_TRUE(store_keys.ok());
  EXPECT_EQ(std::vector<std::string>(keys.keys().begin(), keys.keys().end()), *store_keys);
  EXPECT_EQ(*store_keys, (std::vector<std::string>{"train/cost", "train/loss"}));

  // Every key, in chunks of at most 1000 points, ordered by key then step.
  pb::QueryMetricsRequest qr;
  qr.set_run_id(*run);
  qr.set_max_points_per_chunk(1000);
  auto context = Context();
  auto reader = stub_->QueryMetrics(context.get(), qr);
  std::vector<store::MetricSeries> streamed;
  pb::MetricSeriesChunk chunk;
  int chunks = 0;
  while (reader->Read(&chunk)) {
    ++chunks;
    ASSERT_LE(chunk.steps_size(), 1000);
    ASSERT_EQ(chunk.steps_size(), chunk.values_size());
    ASSERT_EQ(chunk.steps_size(), chunk.timestamps_ms_size());
    if (streamed.empty() || streamed.back().key != chunk.key()) {
      streamed.push_back({chunk.key(), {}, {}, {}});
    }
    store::MetricSeries& s = streamed.back();
    s.steps.insert(s.steps.end(), chunk.steps().begin(), chunk.steps().end());
    s.timestamps_ms.insert(s.timestamps_ms.end(), chunk.timestamps_ms().begin(),
                           chunk.timestamps_ms().end());
    s.values.insert(s.values.end(), chunk.values().begin(), chunk.values().end());
  }
  ASSERT_TRUE(reader->Finish().ok());
  EXPECT_EQ(chunks, 3 + 8);  // 2500 points -> 3 chunks, 7500 -> 8
  ASSERT_EQ(streamed.size(), 2u);
  size_t total = 0;
  for (const store::MetricSeries& s : streamed) {
    auto direct = store().QueryMetrics(*run, s.key);
    ASSERT_TRUE(direct.ok());
    EXPECT_EQ(s.steps, direct->steps) << s.key;
    EXPECT_EQ(s.timestamps_ms, direct->timestamps_ms) << s.key;
    EXPECT_EQ(s.values, direct->values) << s.key;
    total += s.size();
  }
  EXPECT_EQ(total, 10000u);
  // Independent of the store: the values are what was sent.
  EXPECT_EQ(streamed[1].values[7499], Points("train/loss", 7499, 1)[0].value);

  // One key, a step range.
  pb::QueryMetricsRequest one;
  one.set_run_id(*run);
  one.set_key("train/loss");
  one.set_min_step(100);
  one.set_max_step(199);
  auto context2 = Context();
  auto reader2 = stub_->QueryMetrics(context2.get(), one);
  std::vector<int64_t> steps;
  while (reader2->Read(&chunk))
    steps.insert(steps.end(), chunk.steps().begin(), chunk.steps().end());
  ASSERT_TRUE(reader2->Finish().ok());
  ASSERT_EQ(steps.size(), 100u);
  EXPECT_EQ(steps.front(), 100);
  EXPECT_EQ(steps.back(), 199);

  // Episodes.
  for (auto [phase, store_phase] :
       {std::pair{pb::EPISODE_PHASE_TRAIN, store::EpisodePhase::kTrain},
        std::pair{pb::EPISODE_PHASE_EVAL, store::EpisodePhase::kEval}}) {
    pb::GetEpisodesRequest er;
    er.set_run_id(*run);
    er.set_phase(phase);
    pb::GetEpisodesResponse got;
    ASSERT_TRUE(stub_->GetEpisodes(Context().get(), er, &got).ok());
    auto direct = store().GetEpisodes(*run, store_phase);
    ASSERT_TRUE(direct.ok());
    ASSERT_EQ(got.episodes_size(), static_cast<int>(direct->size()));
    for (int i = 0; i < got.episodes_size(); ++i) {
      const store::EpisodeRecord& d = (*direct)[static_cast<size_t>(i)];
      EXPECT_EQ(got.episodes(i).episode(), d.episode);
      EXPECT_EQ(got.episodes(i).step(), d.step);
      EXPECT_EQ(got.episodes(i).episode_return(), d.episode_return);
      EXPECT_EQ(got.episodes(i).cost(), d.cost);
      EXPECT_EQ(got.episodes(i).length(), d.length);
      EXPECT_EQ(got.episodes(i).violated(), d.violated);
      EXPECT_EQ(got.episodes(i).success(), d.success);
      EXPECT_EQ(got.episodes(i).phase(), phase);
    }
    EXPECT_EQ(direct->size(), phase == pb::EPISODE_PHASE_TRAIN ? 3u : 2u);
  }

  // Trajectories.
  pb::GetTrajectoriesRequest gt;
  gt.set_run_id(*run);
  gt.set_name("eval/filtered");
  gt.set_episode(3);
  auto context3 = Context();
  auto traj_reader = stub_->GetTrajectories(context3.get(), gt);
  pb::Trajectory traj;
  ASSERT_TRUE(traj_reader->Read(&traj));
  EXPECT_EQ(traj.frame_dim(), 2);
  EXPECT_EQ(std::vector<double>(traj.frames().begin(), traj.frames().end()),
            (std::vector<double>{1, 2, 3, 4, 5, 6}));
  EXPECT_FALSE(traj_reader->Read(&traj));
  ASSERT_TRUE(traj_reader->Finish().ok());

  // Artifacts: the list equals the store's, the bytes round-trip exactly.
  pb::ListArtifactsRequest lr;
  lr.set_run_id(*run);
  pb::ListArtifactsResponse listed;
  ASSERT_TRUE(stub_->ListArtifacts(Context().get(), lr, &listed).ok());
  auto direct_list = store().ListArtifacts(*run);
  ASSERT_TRUE(direct_list.ok());
  ASSERT_EQ(listed.artifacts_size(), 1);
  ASSERT_EQ(direct_list->size(), 1u);
  EXPECT_EQ(listed.artifacts(0).name(), (*direct_list)[0].name);
  EXPECT_EQ(listed.artifacts(0).size(), static_cast<int64_t>(blob.size()));
  EXPECT_EQ(listed.artifacts(0).crc32(), (*direct_list)[0].crc32);
  EXPECT_EQ(listed.artifacts(0).crc32(), store::Crc32(blob));
  EXPECT_EQ(listed.artifacts(0).mime(), "application/octet-stream");

  pb::GetArtifactRequest ar;
  ar.set_run_id(*run);
  ar.set_name("checkpoints/final");
  auto context4 = Context();
  auto art_reader = stub_->GetArtifact(context4.get(), ar);
  pb::GetArtifactChunk piece;
  std::string got_bytes;
  int pieces = 0;
  while (art_reader->Read(&piece)) {
    EXPECT_EQ(piece.has_info(), pieces == 0);
    if (pieces == 0) {
      EXPECT_EQ(piece.info().size(), static_cast<int64_t>(blob.size()));
    }
    EXPECT_EQ(piece.offset(), static_cast<int64_t>(got_bytes.size()));
    EXPECT_LE(piece.data().size(), 1u << 20);
    got_bytes += piece.data();
    ++pieces;
  }
  ASSERT_TRUE(art_reader->Finish().ok());
  EXPECT_EQ(pieces, 4);
  EXPECT_TRUE(got_bytes == blob) << "artifact bytes differ (" << got_bytes.size() << " vs "
                                 << blob.size() << ")";
}

TEST_F(MetricsStoreGrpcTest, InvalidRequestsNameTheFieldAndWriteNothing) {
  const std::string run = NewRun();
  {
    pb::LogMetricsResponse response;
    auto context = Context();
    auto writer = stub_->LogMetrics(context.get(), &response);
    pb::MetricBatch batch;
    batch.add_points()->set_key("k");
    writer->Write(batch);
    writer->WritesDone();
    const grpc::Status s = writer->Finish();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(s.error_message(), HasSubstr("MetricBatch.run_id"));
  }
  {
    pb::LogMetricsResponse response;
    auto context = Context();
    auto writer = stub_->LogMetrics(context.get(), &response);
    pb::MetricBatch batch;
    batch.set_run_id(run);
    pb::MetricPoint* ok = batch.add_points();
    ok->set_key("good");
    ok->set_value(1.0);
    pb::MetricPoint* bad = batch.add_points();
    bad->set_key("bad");
    bad->set_step(1);
    bad->set_value(std::numeric_limits<double>::quiet_NaN());
    writer->Write(batch);
    writer->WritesDone();
    const grpc::Status s = writer->Finish();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(s.error_message(), HasSubstr("MetricBatch.points[1].value"));
  }
  // Through the client: the error surfaces at Flush.
  ASSERT_TRUE(client_
                  ->LogMetricsAsync(run, {{"good", 0, 0, 1.0},
                                          {"bad", 1, 0, std::numeric_limits<double>::infinity()}})
                  .ok());
  const absl::Status flushed = client_->Flush();
  EXPECT_EQ(flushed.code(), absl::StatusCode::kInvalidArgument) << flushed;
  EXPECT_THAT(flushed.message(), HasSubstr("value"));
  EXPECT_TRUE(client_->Flush().ok());  // the error was reported once

  pb::LogEpisodesRequest er;
  er.set_run_id(run);
  pb::Episode* e = er.add_episodes();
  e->set_phase(pb::EPISODE_PHASE_TRAIN);
  e->set_cost(std::numeric_limits<double>::quiet_NaN());
  pb::LogEpisodesResponse eresp;
  const grpc::Status es = stub_->LogEpisodes(Context().get(), er, &eresp);
  EXPECT_EQ(es.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(es.error_message(), HasSubstr("LogEpisodesRequest.episodes[0].cost"));

  pb::GetRunRequest empty_run;
  pb::Run out;
  const grpc::Status gs = stub_->GetRun(Context().get(), empty_run, &out);
  EXPECT_EQ(gs.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(gs.error_message(), HasSubstr("GetRunRequest.run_id"));

  auto keys = store().MetricKeys(run);
  ASSERT_TRUE(keys.ok());
  EXPECT_TRUE(keys->empty()) << ::testing::PrintToString(*keys);
  auto episodes = store().GetEpisodes(run, store::EpisodePhase::kTrain);
  ASSERT_TRUE(episodes.ok());
  EXPECT_TRUE(episodes->empty());
}

TEST_F(MetricsStoreGrpcTest, ArtifactWithAWrongSizeIsRefusedAndNotWritten) {
  const std::string run = NewRun();
  pb::ArtifactInfo info;
  auto context = Context();
  auto writer = stub_->PutArtifact(context.get(), &info);
  pb::PutArtifactChunk chunk;
  chunk.mutable_header()->set_run_id(run);
  chunk.mutable_header()->set_name("a");
  chunk.mutable_header()->set_size(10);
  chunk.set_data("12345");
  writer->Write(chunk);
  writer->WritesDone();
  const grpc::Status s = writer->Finish();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("PutArtifactHeader.size"));
  auto list = store().ListArtifacts(run);
  ASSERT_TRUE(list.ok());
  EXPECT_TRUE(list->empty());
}

TEST_F(MetricsStoreGrpcTest, UnknownRunIsNotFound) {
  const std::string unknown(32, 'a');
  EXPECT_EQ(client_->LogParams(unknown, {{"a", "b"}}).code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client_->PutArtifact(unknown, "x", "", "bytes").code(), absl::StatusCode::kNotFound);
  ASSERT_TRUE(client_->LogMetricsAsync(unknown, {{"k", 0, 0, 1.0}}).ok());
  EXPECT_EQ(client_->Flush().code(), absl::StatusCode::kNotFound);

  pb::GetRunRequest rr;
  rr.set_run_id(unknown);
  pb::Run run;
  EXPECT_EQ(stub_->GetRun(Context().get(), rr, &run).error_code(), grpc::StatusCode::NOT_FOUND);
  pb::QueryMetricsRequest qr;
  qr.set_run_id(unknown);
  auto context = Context();
  auto reader = stub_->QueryMetrics(context.get(), qr);
  pb::MetricSeriesChunk chunk;
  EXPECT_FALSE(reader->Read(&chunk));
  EXPECT_EQ(reader->Finish().error_code(), grpc::StatusCode::NOT_FOUND);
}

grpc::ByteBuffer ToBuffer(const std::string& bytes) {
  grpc::Slice slice(bytes);
  return grpc::ByteBuffer(&slice, 1);
}

std::string FromBuffer(const grpc::ByteBuffer& buffer) {
  std::vector<grpc::Slice> slices;
  std::string out;
  if (!buffer.Dump(&slices).ok()) return out;
  for (const grpc::Slice& s : slices)
    out.append(reinterpret_cast<const char*>(s.begin()), s.size());
  return out;
}

TEST_F(MetricsStoreGrpcTest, HealthIsServingForTheService) {
  // grpc.health.v1.HealthCheckRequest{service} (field 1); the callback API,
  // as the generic async unary helpers trip GCC 12's -Wnull-dereference.
  const std::string service = pb::MetricsStore::service_full_name();
  const std::string request = std::string("\x0a", 1) + static_cast<char>(service.size()) + service;
  grpc::GenericStub stub(proto_test::LoopbackChannel(server_->port()));
  auto context = Context();
  const grpc::ByteBuffer request_buffer = ToBuffer(request);
  grpc::ByteBuffer reply;
  std::promise<grpc::Status> done;
  stub.UnaryCall(context.get(), "/grpc.health.v1.Health/Check", grpc::StubOptions(),
                 &request_buffer, &reply,
                 [&done](grpc::Status status) { done.set_value(std::move(status)); });
  const grpc::Status status = done.get_future().get();
  ASSERT_TRUE(status.ok()) << status.error_message();
  EXPECT_EQ(FromBuffer(reply), std::string("\x08\x01", 2));  // SERVING
}

// Waits for the next completion; it must carry `tag`. Returns its ok flag.
bool Await(grpc::CompletionQueue& cq, intptr_t tag) {
  void* got = nullptr;
  bool ok = false;
  EXPECT_TRUE(cq.Next(&got, &ok));
  EXPECT_EQ(reinterpret_cast<intptr_t>(got), tag);
  return ok;
}

TEST_F(MetricsStoreGrpcTest, ReflectionListsTheService) {
  grpc::GenericStub stub(proto_test::LoopbackChannel(server_->port()));
  grpc::CompletionQueue cq;
  auto context = Context();
  auto call = stub.PrepareCall(
      context.get(), "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo", &cq);
  call->StartCall(reinterpret_cast<void*>(1));
  ASSERT_TRUE(Await(cq, 1));
  call->Write(ToBuffer(std::string("\x3a\x01*", 3)), reinterpret_cast<void*>(2));  // list_services
  ASSERT_TRUE(Await(cq, 2));
  grpc::ByteBuffer reply;
  call->Read(&reply, reinterpret_cast<void*>(3));
  ASSERT_TRUE(Await(cq, 3));
  call->WritesDone(reinterpret_cast<void*>(4));
  ASSERT_TRUE(Await(cq, 4));
  grpc::Status status;
  call->Finish(&status, reinterpret_cast<void*>(5));
  ASSERT_TRUE(Await(cq, 5));
  EXPECT_TRUE(status.ok()) << status.error_message();
  cq.Shutdown();
  void* tag = nullptr;
  bool ok = false;
  while (cq.Next(&tag, &ok)) {
  }
  EXPECT_THAT(FromBuffer(reply), HasSubstr(pb::MetricsStore::service_full_name()));
  EXPECT_THAT(FromBuffer(reply), HasSubstr("grpc.health.v1.Health"));
}

TEST(MetricsStoreGrpcClientTest, AMissingServerIsUnavailableQuickly) {
  const int port = UnusedPort();
  ASSERT_GT(port, 0);
  GrpcMetricsClientOptions o;
  o.target = "127.0.0.1:" + std::to_string(port);
  o.retry_budget_ms = 0;  // fail fast: no retries (metrics_store_client_retry_test covers them)
  auto client = GrpcMetricsClient::Create(o);
  ASSERT_TRUE(client.ok()) << client.status();
  auto start = Clock::now();
  auto run = (*client)->CreateRun("exp", "run", "", 0);
  EXPECT_EQ(run.status().code(), absl::StatusCode::kUnavailable) << run.status();
  EXPECT_LT(Clock::now() - start, std::chrono::seconds(2));

  start = Clock::now();
  ASSERT_TRUE((*client)->LogMetricsAsync(std::string(32, 'a'), {{"k", 0, 0, 1.0}}).ok());
  EXPECT_EQ((*client)->Flush().code(), absl::StatusCode::kUnavailable);
  EXPECT_LT(Clock::now() - start, std::chrono::seconds(2));
}

TEST(MetricsStoreGrpcOptionsTest, BadOptionsNameTheField) {
  MetricsStoreGrpcOptions g;
  g.listen = "no-port";
  EXPECT_THAT(ValidateMetricsStoreGrpcOptions(g).message(),
              HasSubstr("MetricsStoreGrpcOptions.listen"));
  g.listen = "127.0.0.1:70000";
  EXPECT_EQ(ValidateMetricsStoreGrpcOptions(g).code(), absl::StatusCode::kInvalidArgument);
  g.listen = "127.0.0.1:0";
  EXPECT_TRUE(ValidateMetricsStoreGrpcOptions(g).ok());
  GrpcMetricsClientOptions c;
  c.target = "127.0.0.1:0";
  EXPECT_THAT(ValidateGrpcMetricsClientOptions(c).message(),
              HasSubstr("GrpcMetricsClientOptions.target"));
  c.target = "127.0.0.1:1";
  c.call_deadline_ms = 0;
  EXPECT_THAT(ValidateGrpcMetricsClientOptions(c).message(),
              HasSubstr("GrpcMetricsClientOptions.call_deadline_ms"));
  EXPECT_EQ(MetricsStoreGrpcServer::Create(nullptr, {}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST_F(MetricsStoreGrpcTest, StopWhileAClientStreamsEndsTheCallCleanly) {
  const std::string run = NewRun();
  pb::LogMetricsResponse response;
  auto context = Context();
  auto writer = stub_->LogMetrics(context.get(), &response);
  for (int b = 0; b < 3; ++b) {
    pb::MetricBatch batch;
    batch.set_run_id(run);
    for (const store::MetricPoint& p : Points("k", b * 10, 10)) {
      pb::MetricPoint* out = batch.add_points();
      out->set_key(p.key);
      out->set_step(p.step);
      out->set_value(p.value);
    }
    ASSERT_TRUE(writer->Write(batch));
  }
  // The server commits each batch as it reads it.
  const auto deadline = Clock::now() + std::chrono::seconds(5);
  size_t committed = 0;
  while (Clock::now() < deadline) {
    auto series = store().QueryMetrics(run, "k");
    ASSERT_TRUE(series.ok());
    committed = series->size();
    if (committed == 30) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ASSERT_EQ(committed, 30u);

  // The stream stays open; Stop cancels it after the grace period.
  const auto start = Clock::now();
  std::thread stopper([this] { server_->Stop(); });
  const grpc::Status s = writer->Finish();
  stopper.join();
  EXPECT_LT(Clock::now() - start, std::chrono::seconds(3));
  EXPECT_FALSE(s.ok());
  EXPECT_TRUE(s.error_code() == grpc::StatusCode::CANCELLED ||
              s.error_code() == grpc::StatusCode::UNAVAILABLE)
      << s.error_code() << " " << s.error_message();
  auto series = store().QueryMetrics(run, "k");
  ASSERT_TRUE(series.ok());
  EXPECT_EQ(series->size(), 30u);

  // Afterwards a client without retries fails fast instead of hanging.
  GrpcMetricsClientOptions fast;
  fast.target = server_->address();
  fast.retry_budget_ms = 0;
  auto fast_client = GrpcMetricsClient::Create(fast);
  ASSERT_TRUE(fast_client.ok());
  const auto after = Clock::now();
  EXPECT_EQ((*fast_client)->LogParams(run, {{"a", "b"}}).code(), absl::StatusCode::kUnavailable);
  ASSERT_TRUE((*fast_client)->LogMetricsAsync(run, Points("k", 100, 10)).ok());
  EXPECT_EQ((*fast_client)->Flush().code(), absl::StatusCode::kUnavailable);
  EXPECT_LT(Clock::now() - after, std::chrono::seconds(2));
}

}  // namespace
}  // namespace cosafe::services
