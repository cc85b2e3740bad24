// cosafe-health (services/common/health_probe_main.cc) run as a process
// against a real loopback gRPC server with the default grpc.health.v1
// service: the exit code is 0 for SERVING, 1 for NOT_SERVING or an unknown
// service name, 2 for a dead port, 64 for bad arguments, and --wait-ms
// keeps retrying until a status flips to SERVING or a late server comes up.
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "grpcpp/generic/async_generic_service.h"
#include "grpcpp/grpcpp.h"
#include "grpcpp/health_check_service_interface.h"
#include "gtest/gtest.h"

namespace {

constexpr char kService[] = "cosafe.metrics.v1.MetricsStore";

struct Probe {
  pid_t pid = -1;
  int out = -1;  // read end of the child's stdout+stderr
};

struct ProbeResult {
  int exit_code = -1;
  std::string output;
  double seconds = 0;
};

Probe StartProbe(const std::vector<std::string>& args) {
  int fds[2];
  Probe p;
  if (pipe(fds) != 0) return p;
  p.pid = fork();
  if (p.pid == 0) {
    dup2(fds[1], STDOUT_FILENO);
    dup2(fds[1], STDERR_FILENO);
    close(fds[0]);
    close(fds[1]);
    std::vector<std::string> all = {COSAFE_HEALTH_BINARY};
    all.insert(all.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (std::string& a : all) argv.push_back(a.data());
    argv.push_back(nullptr);
    execv(argv[0], argv.data());
    _exit(127);
  }
  close(fds[1]);
  p.out = fds[0];
  return p;
}

ProbeResult Finish(const Probe& p, std::chrono::steady_clock::time_point started) {
  ProbeResult r;
  char buf[512];
  ssize_t n = 0;
  while ((n = read(p.out, buf, sizeof(buf))) > 0) r.output.append(buf, static_cast<size_t>(n));
  close(p.out);
  int status = 0;
  waitpid(p.pid, &status, 0);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  return r;
}

ProbeResult RunProbe(const std::vector<std::string>& args) {
  const auto started = std::chrono::steady_clock::now();
  return Finish(StartProbe(args), started);
}

// A server with the default health service (plus a generic callback
// service answering UNIMPLEMENTED: a server needs one service of its own),
// on 127.0.0.1:`port` (0 = the OS picks; the bound port is returned in *bound).
struct HealthServer {
  std::unique_ptr<grpc::CallbackGenericService> generic;  // outlives `server`
  std::unique_ptr<grpc::Server> server;
};

HealthServer StartHealthServer(int port, int* bound) {
  HealthServer out;
  out.generic = std::make_unique<grpc::CallbackGenericService>();
  grpc::EnableDefaultHealthCheckService(true);
  grpc::ServerBuilder builder;
  builder.RegisterCallbackGenericService(out.generic.get());
  builder.AddListeningPort("127.0.0.1:" + std::to_string(port), grpc::InsecureServerCredentials(),
                           bound);
  out.server = builder.BuildAndStart();
  return out;
}

class HealthProbeTest : public ::testing::Test {
 protected:
  void SetUp() override {
    holder_ = StartHealthServer(0, &port_);
    server_ = holder_.server.get();
    ASSERT_NE(server_, nullptr);
    ASSERT_GT(port_, 0);
    server_->GetHealthCheckService()->SetServingStatus(kService, true);
    address_ = "127.0.0.1:" + std::to_string(port_);
  }
  void TearDown() override {
    if (server_ != nullptr) server_->Shutdown(std::chrono::system_clock::now());
  }
  void StopServer() {
    server_->Shutdown(std::chrono::system_clock::now());
    holder_ = HealthServer();
    server_ = nullptr;
  }
  HealthServer holder_;
  grpc::Server* server_ = nullptr;  // holder_.server
  int port_ = 0;
  std::string address_;
};

TEST_F(HealthProbeTest, ServingServerAndServiceExitZero) {
  ProbeResult whole = RunProbe({address_});
  EXPECT_EQ(whole.exit_code, 0) << whole.output;
  EXPECT_NE(whole.output.find("SERVING"), std::string::npos) << whole.output;

  ProbeResult named = RunProbe({address_, "--service", kService});
  EXPECT_EQ(named.exit_code, 0) << named.output;
  EXPECT_NE(named.output.find(kService), std::string::npos) << named.output;
  EXPECT_EQ(named.output.find('\n'), named.output.size() - 1) << "one line: " << named.output;
}

TEST_F(HealthProbeTest, NotServingAndUnknownServiceExitOne) {
  server_->GetHealthCheckService()->SetServingStatus(kService, false);
  ProbeResult down = RunProbe({address_, "--service", kService});
  EXPECT_EQ(down.exit_code, 1) << down.output;
  EXPECT_NE(down.output.find("NOT_SERVING"), std::string::npos) << down.output;

  ProbeResult unknown = RunProbe({address_, "--service", "no.such.Service"});
  EXPECT_EQ(unknown.exit_code, 1) << unknown.output;
  EXPECT_NE(unknown.output.find("SERVICE_UNKNOWN"), std::string::npos) << unknown.output;
}

TEST_F(HealthProbeTest, DeadPortExitsTwoQuickly) {
  StopServer();
  ProbeResult dead = RunProbe({address_, "--timeout-ms", "3000"});
  EXPECT_EQ(dead.exit_code, 2) << dead.output;
  EXPECT_NE(dead.output.find("UNAVAILABLE"), std::string::npos) << dead.output;
  EXPECT_LT(dead.seconds, 2.5) << "a refused connection must not wait for the deadline";

  ProbeResult waited = RunProbe({address_, "--wait-ms", "600"});
  EXPECT_EQ(waited.exit_code, 2) << waited.output;
  EXPECT_GE(waited.seconds, 0.5) << "--wait-ms keeps retrying";
  EXPECT_LT(waited.seconds, 5.0);
}

TEST_F(HealthProbeTest, WaitRetriesUntilTheStatusTurnsServing) {
  server_->GetHealthCheckService()->SetServingStatus(kService, false);
  const auto started = std::chrono::steady_clock::now();
  Probe probe = StartProbe({address_, "--service", kService, "--wait-ms", "10000"});
  std::this_thread::sleep_for(std::chrono::milliseconds(700));
  server_->GetHealthCheckService()->SetServingStatus(kService, true);
  ProbeResult r = Finish(probe, started);
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_GE(r.seconds, 0.6);
  EXPECT_LT(r.seconds, 5.0) << "must notice SERVING soon after the flip";
}

TEST_F(HealthProbeTest, WaitRetriesUntilALateServerComesUp) {
  StopServer();
  const auto started = std::chrono::steady_clock::now();
  Probe probe = StartProbe({address_, "--service", kService, "--wait-ms", "10000"});
  std::this_thread::sleep_for(std::chrono::milliseconds(1000));
  int bound = 0;
  holder_ = StartHealthServer(port_, &bound);
  server_ = holder_.server.get();
  ASSERT_NE(server_, nullptr) << "port " << port_ << " was taken meanwhile";
  ASSERT_EQ(bound, port_);
  server_->GetHealthCheckService()->SetServingStatus(kService, true);
  ProbeResult r = Finish(probe, started);
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_GE(r.seconds, 0.9);
  EXPECT_LT(r.seconds, 5.0) << "reconnect backoff must stay short";
}

TEST(HealthProbeArgsTest, BadArgumentsExitSixtyFour) {
  EXPECT_EQ(RunProbe({}).exit_code, 64);
  EXPECT_EQ(RunProbe({"localhost"}).exit_code, 64);
  EXPECT_EQ(RunProbe({"127.0.0.1:0"}).exit_code, 64);
  EXPECT_EQ(RunProbe({"127.0.0.1:70000"}).exit_code, 64);
  EXPECT_EQ(RunProbe({"127.0.0.1:50051", "--timeout-ms", "0"}).exit_code, 64);
  EXPECT_EQ(RunProbe({"127.0.0.1:50051", "--wait-ms", "-1"}).exit_code, 64);
}

}  // namespace
