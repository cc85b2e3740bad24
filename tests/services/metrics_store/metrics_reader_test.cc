// MetricsReader: a temporary SQLite store holding runs, params, tags,
// metrics (one key longer than a QueryMetrics chunk), episodes,
// trajectories and a 1.5 MiB artifact (two GetArtifact slices), served by
// MetricsStoreGrpcServer on 127.0.0.1:0. StoreMetricsReader and
// GrpcMetricsReader must return equal results for every method; an unknown
// run is NOT_FOUND through both; a dead port is UNAVAILABLE quickly, naming
// the method and the address; bad options name the field.
#include "services/metrics_store/metrics_reader.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/metrics_store/metrics_store_grpc.h"
#include "services/metrics_store/metrics_store_service.h"

namespace cosafe::services {
namespace {

using ::testing::HasSubstr;
using Clock = std::chrono::steady_clock;

constexpr int64_t kT0 = 1'700'000'000'000;
constexpr int kLongSeries = 20000;  // > the server's 8192 points per chunk

// A 127.0.0.1 port nobody listens on (bound, then released).
int UnusedPort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof(addr);
  int port = 0;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0 &&
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0) {
    port = ntohs(addr.sin_port);
  }
  ::close(fd);
  return port;
}

// Field-wise equality of the store's records (they define no operator==).
void ExpectEq(const store::RunRecord& a, const store::RunRecord& b) {
  EXPECT_EQ(a.run_id, b.run_id);
  EXPECT_EQ(a.experiment_id, b.experiment_id);
  EXPECT_EQ(a.experiment_name, b.experiment_name);
  EXPECT_EQ(a.name, b.name);
  EXPECT_EQ(a.status, b.status);
  EXPECT_EQ(a.status_reason, b.status_reason);
  EXPECT_EQ(a.start_time_ms, b.start_time_ms);
  EXPECT_EQ(a.end_time_ms, b.end_time_ms);
  EXPECT_EQ(a.spec, b.spec);
  EXPECT_EQ(a.seed, b.seed);
}
void ExpectEq(const store::ExperimentRecord& a, const store::ExperimentRecord& b) {
  EXPECT_EQ(a.experiment_id, b.experiment_id);
  EXPECT_EQ(a.name, b.name);
  EXPECT_EQ(a.created_ms, b.created_ms);
}
void ExpectEq(const store::MetricSeries& a, const store::MetricSeries& b) {
  EXPECT_EQ(a.key, b.key);
  EXPECT_EQ(a.steps, b.steps);
  EXPECT_EQ(a.timestamps_ms, b.timestamps_ms);
  EXPECT_EQ(a.values, b.values);  // bit-exact doubles
}
void ExpectEq(const store::MetricPoint& a, const store::MetricPoint& b) {
  EXPECT_EQ(a.key, b.key);
  EXPECT_EQ(a.step, b.step);
  EXPECT_EQ(a.timestamp_ms, b.timestamp_ms);
  EXPECT_EQ(a.value, b.value);
}
void ExpectEq(const store::EpisodeRecord& a, const store::EpisodeRecord& b) {
  EXPECT_EQ(a.phase, b.phase);
  EXPECT_EQ(a.episode, b.episode);
  EXPECT_EQ(a.step, b.step);
  EXPECT_EQ(a.episode_return, b.episode_return);
  EXPECT_EQ(a.cost, b.cost);
  EXPECT_EQ(a.length, b.length);
  EXPECT_EQ(a.violated, b.violated);
  EXPECT_EQ(a.success, b.success);
}
void ExpectEq(const store::Trajectory& a, const store::Trajectory& b) {
  EXPECT_EQ(a.name, b.name);
  EXPECT_EQ(a.episode, b.episode);
  EXPECT_EQ(a.frame_dim, b.frame_dim);
  EXPECT_EQ(a.frames, b.frames);
}
void ExpectEq(const store::ArtifactInfo& a, const store::ArtifactInfo& b) {
  EXPECT_EQ(a.name, b.name);
  EXPECT_EQ(a.mime, b.mime);
  EXPECT_EQ(a.size, b.size);
  EXPECT_EQ(a.crc32, b.crc32);
  EXPECT_EQ(a.created_ms, b.created_ms);
}
void ExpectEq(const store::Artifact& a, const store::Artifact& b) {
  ExpectEq(a.info, b.info);
  EXPECT_TRUE(a.bytes == b.bytes) << "artifact bytes differ (" << a.bytes.size() << " vs "
                                  << b.bytes.size() << " bytes)";
}
template <typename T>
void ExpectEq(const std::vector<T>& a, const std::vector<T>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    SCOPED_TRACE(i);
    ExpectEq(a[i], b[i]);
  }
}

// Both readers' results of one call: both OK and equal.
template <typename T>
void ExpectSame(const absl::StatusOr<T>& local, const absl::StatusOr<T>& remote) {
  ASSERT_TRUE(local.ok()) << local.status();
  ASSERT_TRUE(remote.ok()) << remote.status();
  if constexpr (std::is_same_v<T, std::map<std::string, std::string>> ||
                std::is_same_v<T, std::vector<std::string>>) {
    EXPECT_EQ(*local, *remote);
  } else {
    ExpectEq(*local, *remote);
  }
}

class MetricsReaderTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("cosafe_metrics_reader_test_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
    const std::string db = (dir_ / "cosafe.db").string();
    Fill(db);
    MetricsStoreOptions o;
    o.db_path = db;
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
    local_ = std::make_unique<StoreMetricsReader>(&service_->store());
    auto remote = GrpcMetricsReader::Create(server_->address(), 10000);
    ASSERT_TRUE(remote.ok()) << remote.status();
    remote_ = std::move(*remote);
  }
  void TearDown() override {
    remote_.reset();
    if (server_) server_->Stop();
    if (service_) service_->Stop();
    std::filesystem::remove_all(dir_);
  }

  // Two experiments, three runs (finished, failed, running) with params,
  // tags, metrics, episodes of both phases, trajectories and artifacts.
  void Fill(const std::string& db) {
    store::StoreOptions options;
    options.run_id_seed = 5;
    options.now_ms = [this] { return now_; };
    auto opened = store::MetricsStore::Open(db, options);
    ASSERT_TRUE(opened.ok()) << opened.status();
    store::MetricsStore& s = **opened;
    const int64_t exp = s.CreateExperiment("quickstart").value();
    const int64_t other = s.CreateExperiment("dubins").value();
    std::mt19937_64 rng(3);
    std::normal_distribution<double> noise(0.0, 1.0);

    now_ = kT0;
    run_a_ = s.CreateRun(exp, "a", std::string("spec\0with nul", 13), 7).value();
    ASSERT_TRUE(s.LogParams(run_a_, {{"env", "double_integrator"}, {"lr", "0.001"}}).ok());
    ASSERT_TRUE(s.SetTags(run_a_, {{"host", "lab-1"}, {"note", "<&>"}}).ok());
    std::vector<store::MetricPoint> points;
    for (int i = 0; i < kLongSeries; ++i) {
      points.push_back({"train/return", 10 * i, kT0 + i, noise(rng) * 1e3});
    }
    points.push_back({"eval/filtered/safety_rate", 1000, kT0 + 5, 0.98});
    points.push_back({"eval/filtered/safety_rate", 0, kT0 + 1, 0.5});
    points.push_back({"eval/filtered/mean_return", 1000, kT0 + 5, 0.1 + 0.2});
    points.push_back({"tiny", -5, kT0, 1e-300});
    ASSERT_TRUE(s.LogMetrics(run_a_, points).ok());
    std::vector<store::EpisodeRecord> episodes;
    for (int i = 0; i < 50; ++i) {
      episodes.push_back({store::EpisodePhase::kTrain, i, 200 * (i + 1), noise(rng), i % 3 * 0.5,
                          200 - i, i % 4 == 0, i % 2 == 0});
    }
    episodes.push_back({store::EpisodePhase::kEval, 0, 10000, 41.5, 0.0, 200, false, true});
    episodes.push_back({store::EpisodePhase::kEval, 1, 10000, -3.25, 2.0, 120, true, false});
    ASSERT_TRUE(s.LogEpisodes(run_a_, episodes).ok());
    for (int e = 0; e < 3; ++e) {
      store::Trajectory t{"eval/filtered", e, 2, {}};
      for (int f = 0; f < 500; ++f) {
        t.frames.push_back(noise(rng));
        t.frames.push_back(noise(rng));
      }
      ASSERT_TRUE(s.PutTrajectory(run_a_, t).ok());
    }
    ASSERT_TRUE(s.PutTrajectory(run_a_, {"eval/task", 0, 3, {1, 2, 3, 4, 5, 6}}).ok());
    big_.resize((3 << 20) / 2);  // 1.5 MiB: two GetArtifact slices
    for (char& c : big_) c = static_cast<char>(rng());
    ASSERT_TRUE(s.PutArtifact(run_a_, "checkpoints/task/final", "application/octet-stream", big_)
                    .ok());
    ASSERT_TRUE(s.PutArtifact(run_a_, "empty.bin", "", "").ok());
    ASSERT_TRUE(s.PutArtifact(run_a_, "value_grid.csv", "text/csv", "x,v\n1,2\n").ok());
    now_ = kT0 + 60'000;
    ASSERT_TRUE(s.SetRunStatus(run_a_, store::RunStatus::kFinished).ok());

    now_ = kT0 + 100'000;
    run_b_ = s.CreateRun(exp, "b", "name: b\n", 8).value();
    ASSERT_TRUE(s.LogParams(run_b_, {{"env", "double_integrator"}, {"lr", "0.003"}}).ok());
    ASSERT_TRUE(s.LogMetrics(run_b_, std::vector<store::MetricPoint>{{"train/return", 1, kT0, 2}})
                    .ok());
    now_ = kT0 + 110'000;
    ASSERT_TRUE(s.SetRunStatus(run_b_, store::RunStatus::kFailed, "diverged").ok());

    now_ = kT0 + 200'000;
    run_c_ = s.CreateRun(other, "c", "", 1).value();  // running, empty
  }

  std::filesystem::path dir_;
  int64_t now_ = kT0;
  std::string run_a_, run_b_, run_c_;
  std::string big_;
  std::unique_ptr<MetricsStoreService> service_;
  std::unique_ptr<MetricsStoreGrpcServer> server_;
  std::unique_ptr<StoreMetricsReader> local_;
  std::unique_ptr<GrpcMetricsReader> remote_;
};

TEST_F(MetricsReaderTest, EveryMethodReturnsTheSameThroughBothReaders) {
  EXPECT_EQ(local_->source(), (dir_ / "cosafe.db").string());
  EXPECT_EQ(remote_->source(), server_->address());

  ExpectSame(local_->ListExperiments(), remote_->ListExperiments());
  ExpectSame(local_->GetExperiment("dubins"), remote_->GetExperiment("dubins"));

  for (const bool spec : {false, true}) {
    store::RunFilter all;
    all.include_spec = spec;
    ExpectSame(local_->ListRuns(all), remote_->ListRuns(all));
  }
  store::RunFilter filter;
  filter.experiment_id = local_->GetExperiment("quickstart")->experiment_id;
  ExpectSame(local_->ListRuns(filter), remote_->ListRuns(filter));
  filter.status = store::RunStatus::kFailed;
  ExpectSame(local_->ListRuns(filter), remote_->ListRuns(filter));
  store::RunFilter limited;
  limited.limit = 2;
  ExpectSame(local_->ListRuns(limited), remote_->ListRuns(limited));
  ASSERT_EQ(remote_->ListRuns(limited)->size(), 2u);

  for (const std::string& run : {run_a_, run_b_, run_c_}) {
    SCOPED_TRACE(run);
    ExpectSame(local_->GetRun(run), remote_->GetRun(run));
    ExpectSame(local_->GetParams(run), remote_->GetParams(run));
    ExpectSame(local_->GetTags(run), remote_->GetTags(run));
    ExpectSame(local_->MetricKeys(run), remote_->MetricKeys(run));
    ExpectSame(local_->QueryRunMetrics(run), remote_->QueryRunMetrics(run));
    for (const auto phase : {store::EpisodePhase::kTrain, store::EpisodePhase::kEval}) {
      ExpectSame(local_->GetEpisodes(run, phase), remote_->GetEpisodes(run, phase));
    }
    ExpectSame(local_->GetTrajectories(run), remote_->GetTrajectories(run));
    ExpectSame(local_->ListArtifacts(run), remote_->ListArtifacts(run));
  }
  // The spec's bytes (a NUL inside) survive.
  EXPECT_EQ(remote_->GetRun(run_a_)->spec, std::string("spec\0with nul", 13));

  // A series longer than one chunk, whole and in a step range; an unknown key.
  auto series = remote_->QueryMetrics(run_a_, "train/return", {});
  ASSERT_TRUE(series.ok()) << series.status();
  EXPECT_EQ(series->size(), static_cast<size_t>(kLongSeries));
  ExpectSame(local_->QueryMetrics(run_a_, "train/return", {}), series);
  const store::StepRange range{12'340, 150'000};
  ExpectSame(local_->QueryMetrics(run_a_, "train/return", range),
             remote_->QueryMetrics(run_a_, "train/return", range));
  EXPECT_EQ(remote_->QueryMetrics(run_a_, "train/return", range)->size(), 13'767u);
  ExpectSame(local_->QueryMetrics(run_a_, "no/such", {}), remote_->QueryMetrics(run_a_, "no/such", {}));
  EXPECT_EQ(remote_->QueryMetrics(run_a_, "no/such", {})->key, "no/such");
  ExpectSame(local_->QueryMetrics(run_a_, "tiny", {}), remote_->QueryMetrics(run_a_, "tiny", {}));

  ExpectSame(local_->LatestMetric(run_a_, "eval/filtered/safety_rate"),
             remote_->LatestMetric(run_a_, "eval/filtered/safety_rate"));
  EXPECT_EQ(remote_->LatestMetric(run_a_, "eval/filtered/safety_rate")->value, 0.98);
  EXPECT_EQ(remote_->LatestMetric(run_a_, "no/such").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(local_->LatestMetric(run_a_, "no/such").status().code(), absl::StatusCode::kNotFound);

  // Artifacts: 1.5 MiB in slices, an empty one, a text one.
  for (const char* name : {"checkpoints/task/final", "empty.bin", "value_grid.csv"}) {
    SCOPED_TRACE(name);
    ExpectSame(local_->GetArtifact(run_a_, name), remote_->GetArtifact(run_a_, name));
  }
  auto big = remote_->GetArtifact(run_a_, "checkpoints/task/final");
  ASSERT_TRUE(big.ok()) << big.status();
  EXPECT_GT(big->bytes.size(), size_t{1} << 20);
  EXPECT_TRUE(big->bytes == big_);
  EXPECT_EQ(big->info.crc32, store::Crc32(big_));
  EXPECT_EQ(remote_->GetArtifact(run_a_, "nope").status().code(), absl::StatusCode::kNotFound);
}

TEST_F(MetricsReaderTest, AnUnknownRunIsNotFoundThroughBoth) {
  const std::string unknown = "0123456789abcdef0123456789abcdef";
  for (MetricsReader* reader : {static_cast<MetricsReader*>(local_.get()),
                                static_cast<MetricsReader*>(remote_.get())}) {
    SCOPED_TRACE(reader->source());
    EXPECT_EQ(reader->GetRun(unknown).status().code(), absl::StatusCode::kNotFound);
    EXPECT_EQ(reader->GetParams(unknown).status().code(), absl::StatusCode::kNotFound);
    EXPECT_EQ(reader->GetTags(unknown).status().code(), absl::StatusCode::kNotFound);
    EXPECT_EQ(reader->MetricKeys(unknown).status().code(), absl::StatusCode::kNotFound);
    EXPECT_EQ(reader->QueryRunMetrics(unknown).status().code(), absl::StatusCode::kNotFound);
    EXPECT_EQ(reader->LatestMetric(unknown, "k").status().code(), absl::StatusCode::kNotFound);
    EXPECT_EQ(reader->GetEpisodes(unknown, store::EpisodePhase::kTrain).status().code(),
              absl::StatusCode::kNotFound);
    EXPECT_EQ(reader->GetTrajectories(unknown).status().code(), absl::StatusCode::kNotFound);
    EXPECT_EQ(reader->ListArtifacts(unknown).status().code(), absl::StatusCode::kNotFound);
    EXPECT_EQ(reader->GetArtifact(unknown, "a").status().code(), absl::StatusCode::kNotFound);
    EXPECT_EQ(reader->GetExperiment("nope").status().code(), absl::StatusCode::kNotFound);
  }
  // The remote error names the method and the server.
  const absl::Status s = remote_->GetRun(unknown).status();
  EXPECT_THAT(s.message(), HasSubstr("GetRun"));
  EXPECT_THAT(s.message(), HasSubstr(server_->address()));
  EXPECT_THAT(s.message(), HasSubstr(unknown));
}

TEST(GrpcMetricsReaderTest, ADeadPortIsUnavailableQuickly) {
  const int port = UnusedPort();
  ASSERT_GT(port, 0);
  const std::string address = "127.0.0.1:" + std::to_string(port);
  auto reader = GrpcMetricsReader::Create(address, 10000);
  ASSERT_TRUE(reader.ok()) << reader.status();
  const auto start = Clock::now();
  const absl::Status s = (*reader)->ListRuns({}).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kUnavailable) << s;
  EXPECT_LT(Clock::now() - start, std::chrono::seconds(2));
  EXPECT_THAT(s.message(), HasSubstr("ListRuns"));
  EXPECT_THAT(s.message(), HasSubstr(address));
  // Streams too.
  const auto start2 = Clock::now();
  EXPECT_EQ((*reader)->GetArtifact(std::string(32, 'a'), "x").status().code(),
            absl::StatusCode::kUnavailable);
  EXPECT_EQ((*reader)->QueryRunMetrics(std::string(32, 'a')).status().code(),
            absl::StatusCode::kUnavailable);
  EXPECT_LT(Clock::now() - start2, std::chrono::seconds(4));
}

TEST(GrpcMetricsReaderTest, BadOptionsNameTheField) {
  GrpcMetricsReaderOptions o;
  o.target = "no-port";
  EXPECT_THAT(ValidateGrpcMetricsReaderOptions(o).message(),
              HasSubstr("GrpcMetricsReaderOptions.target"));
  o.target = "127.0.0.1:0";
  EXPECT_TRUE(absl::IsInvalidArgument(ValidateGrpcMetricsReaderOptions(o)));
  o.target = "127.0.0.1:50051";
  EXPECT_TRUE(ValidateGrpcMetricsReaderOptions(o).ok());
  o.call_deadline_ms = 0;
  EXPECT_THAT(ValidateGrpcMetricsReaderOptions(o).message(),
              HasSubstr("GrpcMetricsReaderOptions.call_deadline_ms"));
  o.call_deadline_ms = 1;
  o.max_message_bytes = 1024;
  EXPECT_THAT(ValidateGrpcMetricsReaderOptions(o).message(),
              HasSubstr("GrpcMetricsReaderOptions.max_message_bytes"));
  EXPECT_TRUE(absl::IsInvalidArgument(GrpcMetricsReader::Create("[::1]", 100).status()));
}

}  // namespace
}  // namespace cosafe::services
