// cosafe-health (services/common/health_probe_main.cc) run as a process
// against a real loopback gRPC server with the default grpc.health.v1
// service: the exit code is 0 for SERVING, 1 for NOT_SERVING or an unknown
// service name, 2 for a dead port, 64 for bad arguments, and --wait-ms
// keeps retrying until a status flips to SERVING or a late server comes up.
// Over TLS (certificates from deploy/security/make-grpc-certs.sh): --tls-ca
// probes a TLS server, a plaintext probe of it is unreachable, and a server
// requiring client certificates answers only a probe with --tls-cert/--tls-key.
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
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

std::string ReadAll(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

class HealthProbeTlsTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    char tmpl[] = "/tmp/cosafe-health-tls-XXXXXX";
    ASSERT_NE(mkdtemp(tmpl), nullptr);
    dir_ = tmpl;
    const std::string script =
        std::string(COSAFE_SOURCE_DIR) + "/deploy/security/make-grpc-certs.sh";
    ASSERT_EQ(std::system((script + " " + dir_ + " >/dev/null").c_str()), 0);
  }
  static void TearDownTestSuite() { std::filesystem::remove_all(dir_); }
  void TearDown() override {
    if (server_ != nullptr) server_->Shutdown(std::chrono::system_clock::now());
  }
  // A TLS health server on 127.0.0.1; with `require_client_cert` it
  // verifies client certificates against the CA.
  std::string StartTlsServer(bool require_client_cert) {
    grpc::SslServerCredentialsOptions ssl(
        require_client_cert ? GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY
                            : GRPC_SSL_DONT_REQUEST_CLIENT_CERTIFICATE);
    ssl.pem_key_cert_pairs.push_back({ReadAll(dir_ + "/server.key"), ReadAll(dir_ + "/server.pem")});
    if (require_client_cert) ssl.pem_root_certs = ReadAll(dir_ + "/ca.pem");
    generic_ = std::make_unique<grpc::CallbackGenericService>();
    grpc::EnableDefaultHealthCheckService(true);
    grpc::ServerBuilder builder;
    builder.RegisterCallbackGenericService(generic_.get());
    int port = 0;
    builder.AddListeningPort("127.0.0.1:0", grpc::SslServerCredentials(ssl), &port);
    server_ = builder.BuildAndStart();
    EXPECT_NE(server_, nullptr);
    if (server_ == nullptr) return "";
    server_->GetHealthCheckService()->SetServingStatus(kService, true);
    return "127.0.0.1:" + std::to_string(port);
  }
  static std::string File(const std::string& name) { return dir_ + "/" + name; }

  static std::string dir_;
  std::unique_ptr<grpc::CallbackGenericService> generic_;
  std::unique_ptr<grpc::Server> server_;
};
std::string HealthProbeTlsTest::dir_;

TEST_F(HealthProbeTlsTest, TlsProbeOfATlsServerIsServingAndPlaintextIsNot) {
  const std::string address = StartTlsServer(/*require_client_cert=*/false);
  ASSERT_FALSE(address.empty());
  const ProbeResult tls = RunProbe({address, "--service", kService, "--tls-ca", File("ca.pem")});
  EXPECT_EQ(tls.exit_code, 0) << tls.output;
  const ProbeResult plain = RunProbe({address, "--service", kService});
  EXPECT_EQ(plain.exit_code, 2) << plain.output;
  // A CA that did not sign the server's certificate.
  const ProbeResult wrong_ca =
      RunProbe({address, "--service", kService, "--tls-ca", File("client.pem")});
  EXPECT_EQ(wrong_ca.exit_code, 2) << wrong_ca.output;
}

TEST_F(HealthProbeTlsTest, MutualTlsNeedsTheClientCertificate) {
  const std::string address = StartTlsServer(/*require_client_cert=*/true);
  ASSERT_FALSE(address.empty());
  const ProbeResult without = RunProbe({address, "--service", kService, "--tls-ca", File("ca.pem")});
  EXPECT_EQ(without.exit_code, 2) << without.output;
  const ProbeResult with =
      RunProbe({address, "--service", kService, "--tls-ca", File("ca.pem"), "--tls-cert",
                File("client.pem"), "--tls-key", File("client.key")});
  EXPECT_EQ(with.exit_code, 0) << with.output;
}

TEST_F(HealthProbeTlsTest, UnreadableTlsFilesAreBadArguments) {
  const ProbeResult r = RunProbe({"127.0.0.1:50051", "--tls-ca", File("missing.pem")});
  EXPECT_EQ(r.exit_code, 64) << r.output;
  EXPECT_NE(r.output.find("--tls-ca"), std::string::npos) << r.output;
  const ProbeResult half = RunProbe(
      {"127.0.0.1:50051", "--tls-ca", File("ca.pem"), "--tls-cert", File("client.pem")});
  EXPECT_EQ(half.exit_code, 64) << half.output;
}

}  // namespace
