// The built `cosafe` binary reading one metrics database two ways: with
// --db PATH (the SQLite file) and with --server HOST:PORT (the same file
// served by MetricsStoreGrpcServer on 127.0.0.1 in this process). Every
// query command (runs, show, metrics, compare, report) must print exactly
// the same, errors included; the report pages are equal but for the footer
// naming the source. --server with --db is a usage error; a dead server is
// exit 1 quickly, naming the address.
#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_replace.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/store/metrics_store.h"
#include "services/common/grpc_security.h"
#include "services/metrics_store/metrics_store_grpc.h"
#include "services/metrics_store/metrics_store_service.h"
#include "tests/libs/store/store_test_util.h"

#ifndef COSAFE_CLI_BINARY
#error "COSAFE_CLI_BINARY (the path of the cosafe executable) must be defined"
#endif

extern char** environ;

namespace cosafe::cli {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;
using ::testing::StartsWith;
using Clock = std::chrono::steady_clock;

constexpr int64_t kT0 = 1'700'000'000'000;  // 2023-11-14 22:13:20 UTC

struct Result {
  int exit_code = -1;
  std::string out;
  std::string err;
};

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// A value grid in the learner's format (x inner, v outer), large enough
// (> 1 MiB) that GetArtifact sends it in two slices.
std::string ValueGridCsv(int nx, int nv) {
  std::string out = "x,v,v_safe,pi_safe,in_safe_box,analytic_safe,discrete_safe\n";
  for (int j = 0; j < nv; ++j) {
    const double v = -5.0 + 10.0 * (j + 0.5) / nv;
    for (int i = 0; i < nx; ++i) {
      const double x = -4.0 + 8.0 * (i + 0.5) / nx;
      const double s = x + v * std::fabs(v) / 4.0;
      const bool box = std::fabs(x) < 2 && std::fabs(v) < 3;
      const bool safe = box && std::fabs(s) <= 2;
      char line[200];
      std::snprintf(line, sizeof line, "%.9g,%.9g,%.12g,%.12g,%d,%d,%d\n", x, v,
                    80.0 * (1.0 - s * s / 4.0) - 10.0, -2.0 * std::tanh(s), box, safe, safe);
      out += line;
    }
  }
  return out;
}

class CliServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    setenv("TZ", "UTC", 1);  // the children format local times in UTC
    db_ = dir_.File("cosafe.db");
    Fill();
    services::MetricsStoreOptions o;
    o.db_path = db_;
    auto service = services::MetricsStoreService::Create(o);
    ASSERT_TRUE(service.ok()) << service.status();
    service_ = std::move(*service);
    ASSERT_TRUE(service_->Start().ok());
    services::MetricsStoreGrpcOptions g;
    g.shutdown_grace_ms = 200;
    auto server = services::MetricsStoreGrpcServer::Create(service_.get(), g);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = std::move(*server);
    ASSERT_TRUE(server_->Start().ok());
    address_ = server_->address();
  }
  void TearDown() override {
    if (server_) server_->Stop();
    if (service_) service_->Stop();
  }

  // Two finished runs and a failed one (so durations do not depend on the
  // clock) with params, tags, metrics, episodes, trajectories, artifacts.
  void Fill() {
    store::StoreOptions options;
    options.run_id_seed = 21;
    options.now_ms = [this] { return now_; };
    auto opened = store::MetricsStore::Open(db_, options);
    ASSERT_TRUE(opened.ok()) << opened.status();
    store::MetricsStore& s = **opened;
    const int64_t exp = s.CreateExperiment("quickstart").value();
    const int64_t other = s.CreateExperiment("dubins").value();
    std::mt19937_64 rng(9);
    std::normal_distribution<double> noise(0.0, 1.0);

    now_ = kT0;
    run_a_ = s.CreateRun(exp, "lr-small", "name: quickstart\n", 7).value();
    ASSERT_TRUE(s.LogParams(run_a_, {{"environment.double_integrator.goal_position", "1.8"},
                                     {"algorithm.sac.learning_rate", "0.001"}})
                    .ok());
    ASSERT_TRUE(s.SetTags(run_a_, {{"host", "lab-1"}}).ok());
    std::vector<store::MetricPoint> points;
    for (int i = 0; i < 12000; ++i) {  // more than one QueryMetrics chunk
      points.push_back({"train/mean_return", 10 * i, kT0 + i, 50.0 + 10.0 * noise(rng)});
    }
    for (int i = 0; i < 40; ++i) {
      points.push_back({"train/safety_rate", 3000 * i, kT0 + i, 0.5 + 0.01 * i});
      points.push_back({"task/loss", 3000 * i, kT0 + i, std::exp(-0.1 * i)});
    }
    points.push_back({"eval/filtered/safety_rate", 120000, kT0 + 50, 0.98});
    points.push_back({"eval/filtered/mean_return", 120000, kT0 + 50, 41.5});
    points.push_back({"eval/task/safety_rate", 120000, kT0 + 50, 0.61});
    points.push_back({"filter/eps2", 120000, kT0 + 50, -0.125});
    points.push_back({"loss,total", 30, kT0 + 3, 1e-300});
    ASSERT_TRUE(s.LogMetrics(run_a_, points).ok());
    std::vector<store::EpisodeRecord> episodes;
    for (int i = 0; i < 300; ++i) {
      episodes.push_back({store::EpisodePhase::kTrain, i, 400 * (i + 1), 40 + noise(rng),
                          i % 5 == 0 ? 1.0 : 0.0, 200, i % 5 == 0, i % 3 != 0});
    }
    episodes.push_back({store::EpisodePhase::kEval, 0, 120000, 41.0, 0.0, 200, false, true});
    episodes.push_back({store::EpisodePhase::kEval, 1, 120000, 42.0, 1.0, 200, true, true});
    ASSERT_TRUE(s.LogEpisodes(run_a_, episodes).ok());
    for (int e = 0; e < 4; ++e) {
      store::Trajectory t{"eval/filtered", e, 2, {}};
      double x = -1.0 + 0.5 * e, v = 0.5;
      for (int f = 0; f < 200; ++f) {
        t.frames.push_back(x);
        t.frames.push_back(v);
        x += 0.05 * v;
        v -= 0.05 * x;
      }
      ASSERT_TRUE(s.PutTrajectory(run_a_, t).ok());
    }
    grid_ = ValueGridCsv(200, 120);
    ASSERT_GT(grid_.size(), size_t{1} << 20);
    ASSERT_TRUE(s.PutArtifact(run_a_, "value_grid.csv", "text/csv", grid_).ok());
    ASSERT_TRUE(s.PutArtifact(run_a_, "checkpoint.bin", "application/octet-stream",
                              std::string(2048, 'x'))
                    .ok());
    now_ = kT0 + 83'000;
    ASSERT_TRUE(s.SetRunStatus(run_a_, store::RunStatus::kFinished).ok());

    now_ = kT0 + 100'000;
    run_b_ = s.CreateRun(exp, "lr-large", "name: quickstart\n", 8).value();
    ASSERT_TRUE(s.LogParams(run_b_, {{"environment.double_integrator.goal_position", "1.8"},
                                     {"algorithm.sac.learning_rate", "0.003"},
                                     {"extra", "1"}})
                    .ok());
    ASSERT_TRUE(s.LogMetrics(run_b_, std::vector<store::MetricPoint>{
                                         {"eval/filtered/safety_rate", 1000, kT0 + 101'000, 0.75},
                                         {"train/mean_return", 10, kT0 + 101'000, 3.0},
                                         {"only_b", 1, kT0 + 101'000, 1.0}})
                    .ok());
    now_ = kT0 + 150'000;
    ASSERT_TRUE(s.SetRunStatus(run_b_, store::RunStatus::kFinished).ok());

    now_ = kT0 + 200'000;
    run_c_ = s.CreateRun(other, "dubins-run", "", 1).value();
    now_ = kT0 + 201'500;
    ASSERT_TRUE(s.SetRunStatus(run_c_, store::RunStatus::kFailed, "diverged").ok());
  }

  // Runs `cosafe args...` in the temp dir, stdin closed, stdout and stderr
  // captured (posix_spawn: this process has gRPC threads).
  Result Cosafe(const std::vector<std::string>& args) {
    const std::string out_path = dir_.File("stdout.txt");
    const std::string err_path = dir_.File("stderr.txt");
    std::vector<std::string> storage = {COSAFE_CLI_BINARY};
    storage.insert(storage.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (std::string& a : storage) argv.push_back(a.data());
    argv.push_back(nullptr);
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_addopen(&actions, 1, out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC,
                                     0644);
    posix_spawn_file_actions_addopen(&actions, 2, err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC,
                                     0644);
    posix_spawn_file_actions_addchdir_np(&actions, dir_.path().c_str());
    pid_t pid = 0;
    const int rc = posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    Result r;
    EXPECT_EQ(rc, 0) << "posix_spawn " << argv[0];
    if (rc != 0) return r;
    int status = 0;
    EXPECT_EQ(waitpid(pid, &status, 0), pid);
    EXPECT_TRUE(WIFEXITED(status)) << "cosafe did not exit normally: " << status;
    if (WIFEXITED(status)) r.exit_code = WEXITSTATUS(status);
    r.out = ReadFile(out_path);
    r.err = ReadFile(err_path);
    return r;
  }

  // `args` run with --db and with --server: same exit code, same output.
  Result ExpectSameBothWays(const std::vector<std::string>& args) {
    std::vector<std::string> local = args;
    local.insert(local.end(), {"--db", db_});
    std::vector<std::string> remote = args;
    remote.insert(remote.end(), {"--server", address_});
    const Result a = Cosafe(local);
    const Result b = Cosafe(remote);
    EXPECT_EQ(a.exit_code, b.exit_code) << "--db: " << a.err << "\n--server: " << b.err;
    EXPECT_EQ(a.out, b.out);
    EXPECT_EQ(a.err, b.err);
    return a;
  }

  store::testing::TempDir dir_;
  std::string db_;
  int64_t now_ = kT0;
  std::string run_a_, run_b_, run_c_;
  std::string grid_;
  std::unique_ptr<services::MetricsStoreService> service_;
  std::unique_ptr<services::MetricsStoreGrpcServer> server_;
  std::string address_;
};

TEST_F(CliServerTest, QueryCommandsPrintTheSameWithDbAndWithServer) {
  const std::string a = run_a_.substr(0, 8);
  const std::string b = run_b_.substr(0, 8);
  const std::vector<std::vector<std::string>> commands = {
      {"runs"},
      {"runs", "--status", "finished"},
      {"runs", "--experiment", "dubins"},
      {"runs", "--limit", "2"},
      {"show", a},
      {"show", run_b_},
      {"show", run_c_.substr(0, 6)},
      {"metrics", a},
      {"metrics", a, "--key", "train/mean_return"},
      {"metrics", a, "--key", "train/safety_rate", "--key", "task/loss"},
      {"metrics", a, "--csv"},
      {"metrics", a, "--key", "loss,total", "--csv"},
      {"metrics", b},
      {"compare", a, b},
      {"compare", a, b, run_c_, "--key", "train/mean_return"},
  };
  for (const auto& command : commands) {
    SCOPED_TRACE(absl::StrCat(command[0], " ", command.size() > 1 ? command[1] : "",
                              command.size() > 2 ? " " + command[2] : ""));
    const Result r = ExpectSameBothWays(command);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_FALSE(r.out.empty());
  }
  // The outputs hold the data (not two equal empty pages).
  const Result show = ExpectSameBothWays({"show", a});
  EXPECT_THAT(show.out, HasSubstr("algorithm.sac.learning_rate"));
  EXPECT_THAT(show.out, HasSubstr("value_grid.csv"));
  const Result csv = ExpectSameBothWays({"metrics", a, "--key", "train/mean_return", "--csv"});
  EXPECT_EQ(std::count(csv.out.begin(), csv.out.end(), '\n'), 12001);
}

TEST_F(CliServerTest, ErrorsAreTheSameWithDbAndWithServer) {
  // Errors that do not name the source.
  Result r = ExpectSameBothWays({"metrics", run_a_.substr(0, 8), "--key", "no/such"});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("no metric 'no/such'"));
  r = ExpectSameBothWays({"show", "abc"});
  EXPECT_EQ(r.exit_code, 2);
  r = ExpectSameBothWays({"compare", run_a_, run_b_, "--key", "nowhere"});
  EXPECT_EQ(r.exit_code, 1);
  // An unknown run names the source it searched.
  r = Cosafe({"show", "ffffffffff", "--server", address_});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("no run id starts with 'ffffffffff'"));
  EXPECT_THAT(r.err, HasSubstr(address_));
  EXPECT_THAT(r.err, HasSubstr(run_a_));  // the newest runs
}

TEST_F(CliServerTest, ReportIsTheSameWithDbAndWithServer) {
  const std::string local_dir = dir_.File("report-db");
  const std::string remote_dir = dir_.File("report-server");
  const Result a = Cosafe({"report", run_a_.substr(0, 8), "-o", local_dir, "--db", db_});
  ASSERT_EQ(a.exit_code, 0) << a.err;
  const Result b = Cosafe({"report", run_a_.substr(0, 8), "-o", remote_dir, "--server", address_});
  ASSERT_EQ(b.exit_code, 0) << b.err;
  EXPECT_EQ(a.out, local_dir + "/index.html\n");
  EXPECT_EQ(b.out, remote_dir + "/index.html\n");
  const std::string local = ReadFile(local_dir + "/index.html");
  const std::string remote = ReadFile(remote_dir + "/index.html");
  // The value grid (> 1 MiB, two slices over gRPC) was read and plotted.
  EXPECT_THAT(remote, HasSubstr("Fig. 3.4"));
  EXPECT_THAT(remote, Not(HasSubstr("could not be read")));
  // Equal but for the footer naming the source.
  const std::string footer_db = absl::StrCat("Generated by cosafe report from ", db_, ".");
  const std::string footer_server = absl::StrCat("Generated by cosafe report from ", address_, ".");
  EXPECT_THAT(local, HasSubstr(footer_db));
  EXPECT_THAT(remote, HasSubstr(footer_server));
  EXPECT_GT(local.size(), 10000u);
  EXPECT_TRUE(absl::StrReplaceAll(local, {{footer_db, "SOURCE"}}) ==
              absl::StrReplaceAll(remote, {{footer_server, "SOURCE"}}))
      << "the reports differ beyond the footer";
}

TEST_F(CliServerTest, ServerExcludesDbAndADeadServerFailsQuickly) {
  Result r = Cosafe({"runs", "--db", db_, "--server", address_});
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_THAT(r.err, HasSubstr("excludes"));

  r = Cosafe({"runs", "--server", "no-port"});
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_THAT(r.err, HasSubstr("--server"));

  const std::string dead = address_;
  server_->Stop();
  const auto start = Clock::now();
  r = Cosafe({"show", run_a_, "--server", dead});
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_THAT(r.err, StartsWith("cosafe: error: "));
  EXPECT_THAT(r.err, HasSubstr(dead));
  EXPECT_LT(Clock::now() - start, std::chrono::seconds(5));
}

// The query commands over TLS (issue 9): a metrics store served with a
// certificate of deploy/security/make-grpc-certs.sh answers `--tls-ca` the
// same as --db; without --tls-ca the call fails with exit code 1, and an
// unreadable --tls-ca is a usage error naming the flag.
TEST_F(CliServerTest, QueriesOverTlsNeedTheCa) {
  const std::string certs = dir_.File("certs");
  const std::string script = std::string(COSAFE_SOURCE_DIR) + "/deploy/security/make-grpc-certs.sh";
  ASSERT_EQ(std::system((script + " " + certs + " >/dev/null").c_str()), 0);
  services::GrpcSecurityOptions tls;
  tls.tls_cert = certs + "/server.pem";
  tls.tls_key = certs + "/server.key";
  ASSERT_TRUE(services::SetProcessGrpcSecurity(tls).ok());
  services::MetricsStoreGrpcOptions g;
  g.shutdown_grace_ms = 200;
  auto secure = services::MetricsStoreGrpcServer::Create(service_.get(), g);
  ASSERT_TRUE(secure.ok()) << secure.status();
  ASSERT_TRUE((*secure)->Start().ok());
  ASSERT_TRUE(services::SetProcessGrpcSecurity({}).ok());
  const std::string address = (*secure)->address();

  const Result local = Cosafe({"show", run_a_, "--db", db_});
  const Result remote =
      Cosafe({"show", run_a_, "--server", address, "--tls-ca", certs + "/ca.pem"});
  EXPECT_EQ(remote.exit_code, 0) << remote.err;
  EXPECT_EQ(remote.out, local.out);

  const Result plain = Cosafe({"show", run_a_, "--server", address});
  EXPECT_EQ(plain.exit_code, 1) << plain.err;
  EXPECT_THAT(plain.err, HasSubstr(address));

  const Result missing =
      Cosafe({"runs", "--server", address, "--tls-ca", certs + "/missing.pem"});
  EXPECT_EQ(missing.exit_code, 2) << missing.err;
  EXPECT_THAT(missing.err, HasSubstr("--tls-ca"));
  (*secure)->Stop();
}

}  // namespace
}  // namespace cosafe::cli
