// grpc_security.h over real sockets on 127.0.0.1: TLS, mutual TLS, the
// bearer token on mutating calls, the listening rule, and the mutating /
// read classification checked against every service descriptor of
// proto/cosafe/*/v1/*.proto. Certificates come from
// deploy/security/make-grpc-certs.sh, run into a temporary directory.
#include "services/common/grpc_security.h"

#include <gtest/gtest.h>
#include <stdlib.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <string>

#include "google/protobuf/descriptor.h"
#include "proto/cosafe/envsim/v1/envsim_service.grpc.pb.h"
#include "proto/cosafe/experiments/v1/experiments_service.grpc.pb.h"
#include "proto/cosafe/limb/v1/limb_service.grpc.pb.h"
#include "proto/cosafe/metrics/v1/metrics_service.grpc.pb.h"
#include "proto/cosafe/policy/v1/policy_service.grpc.pb.h"
#include "proto/cosafe/safetyfilter/v1/safetyfilter_service.grpc.pb.h"
#include "services/common/grpc_server.h"

namespace cosafe::services {
namespace {

namespace sf = ::cosafe::safetyfilter::v1;

// A SafetyFilter service whose handlers only count the calls that reached them.
class CountingFilter final : public sf::SafetyFilter::Service {
 public:
  grpc::Status Release(grpc::ServerContext*, const sf::ReleaseRequest*,
                       sf::ReleaseResponse*) override {
    ++mutating_calls;
    return grpc::Status::OK;
  }
  grpc::Status GetStats(grpc::ServerContext*, const sf::GetStatsRequest* request,
                        sf::SafetyFilterStats* response) override {
    response->set_run_id(request->run_id());
    return grpc::Status::OK;
  }
  std::atomic<int> mutating_calls{0};
};

std::string g_dir;  // certificates and tokens of the test suite

std::string File(const std::string& name) { return g_dir + "/" + name; }

class GrpcSecurityTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    char tmpl[] = "/tmp/cosafe-grpc-security-XXXXXX";
    ASSERT_NE(mkdtemp(tmpl), nullptr);
    g_dir = tmpl;
    const std::string script = std::string(COSAFE_SOURCE_DIR) + "/deploy/security/make-grpc-certs.sh";
    ASSERT_EQ(std::system((script + " " + g_dir + "/tls >/dev/null").c_str()), 0);
    // A second, unrelated CA (its certificates must not be accepted).
    ASSERT_EQ(std::system((script + " " + g_dir + "/other >/dev/null").c_str()), 0);
    // Idempotent: a second run keeps the files.
    const auto before = std::filesystem::last_write_time(g_dir + "/tls/server.pem");
    ASSERT_EQ(std::system((script + " " + g_dir + "/tls >/dev/null").c_str()), 0);
    ASSERT_EQ(std::filesystem::last_write_time(g_dir + "/tls/server.pem"), before);
    std::ofstream(File("wrong-token")) << "not-the-token\n";
    std::ofstream(File("empty-token")) << "  \n";
  }
  static void TearDownTestSuite() { std::filesystem::remove_all(g_dir); }

  void TearDown() override {
    ASSERT_TRUE(SetProcessGrpcSecurity({}).ok());
    ASSERT_TRUE(SetProcessGrpcClientSecurity({}).ok());
  }

  static GrpcSecurityOptions TlsServer() {
    GrpcSecurityOptions o;
    o.tls_cert = File("tls/server.pem");
    o.tls_key = File("tls/server.key");
    o.token_file = File("tls/token");
    return o;
  }
  static GrpcClientSecurityOptions TlsClient(const std::string& token_file) {
    GrpcClientSecurityOptions o;
    o.tls_ca = File("tls/ca.pem");
    o.token_file = token_file;
    return o;
  }

  void Start(const GrpcSecurityOptions& security) {
    absl::StatusOr<StartedGrpcServer> started =
        StartGrpcServer("127.0.0.1:0", {&service_}, {sf::SafetyFilter::service_full_name()},
                        kMaxGrpcMessageBytes, security);
    ASSERT_TRUE(started.ok()) << started.status();
    started_ = std::move(*started);
  }
  std::string Address() const { return "127.0.0.1:" + std::to_string(started_.port); }

  std::unique_ptr<sf::SafetyFilter::Stub> Stub(const GrpcClientSecurityOptions& client) {
    grpc::ChannelArguments args;
    args.SetInt(GRPC_ARG_ENABLE_HTTP_PROXY, 0);
    absl::StatusOr<std::shared_ptr<grpc::Channel>> channel =
        MakeSecureChannel(Address(), client, args);
    EXPECT_TRUE(channel.ok()) << channel.status();
    return sf::SafetyFilter::NewStub(*channel);
  }
  static grpc::StatusCode Release(sf::SafetyFilter::Stub* stub) {
    auto context = ContextWithDeadline(5000);
    sf::ReleaseRequest request;
    request.set_run_id("r");
    sf::ReleaseResponse response;
    return stub->Release(context.get(), request, &response).error_code();
  }
  static grpc::StatusCode GetStats(sf::SafetyFilter::Stub* stub) {
    auto context = ContextWithDeadline(5000);
    sf::GetStatsRequest request;
    request.set_run_id("r");
    sf::SafetyFilterStats response;
    return stub->GetStats(context.get(), request, &response).error_code();
  }

  CountingFilter service_;
  StartedGrpcServer started_;
};

TEST_F(GrpcSecurityTest, TlsServerChecksTheTokenOnMutatingCallsOnly) {
  Start(TlsServer());
  auto good = Stub(TlsClient(File("tls/token")));
  EXPECT_EQ(Release(good.get()), grpc::StatusCode::OK);
  EXPECT_EQ(service_.mutating_calls.load(), 1);

  auto none = Stub(TlsClient(""));
  EXPECT_EQ(Release(none.get()), grpc::StatusCode::UNAUTHENTICATED);
  auto wrong = Stub(TlsClient(File("wrong-token")));
  EXPECT_EQ(Release(wrong.get()), grpc::StatusCode::UNAUTHENTICATED);
  auto other = Stub(TlsClient(File("other/token")));
  EXPECT_EQ(Release(other.get()), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(service_.mutating_calls.load(), 1) << "a rejected call reached its handler";

  EXPECT_EQ(GetStats(none.get()), grpc::StatusCode::OK);
  EXPECT_EQ(GetStats(good.get()), grpc::StatusCode::OK);
}

TEST_F(GrpcSecurityTest, ClientsThatDoNotSpeakTheServersTlsFail) {
  Start(TlsServer());
  GrpcClientSecurityOptions plaintext;
  plaintext.token_file = File("tls/token");
  auto plain = Stub(plaintext);
  EXPECT_NE(GetStats(plain.get()), grpc::StatusCode::OK);
  EXPECT_NE(Release(plain.get()), grpc::StatusCode::OK);

  GrpcClientSecurityOptions wrong_ca = TlsClient(File("tls/token"));
  wrong_ca.tls_ca = File("other/ca.pem");
  auto untrusted = Stub(wrong_ca);
  EXPECT_NE(GetStats(untrusted.get()), grpc::StatusCode::OK);
  EXPECT_EQ(service_.mutating_calls.load(), 0);
}

TEST_F(GrpcSecurityTest, MutualTlsRequiresAClientCertificateOfTheCa) {
  GrpcSecurityOptions server = TlsServer();
  server.tls_client_ca = File("tls/ca.pem");
  Start(server);

  auto anonymous = Stub(TlsClient(File("tls/token")));
  EXPECT_NE(GetStats(anonymous.get()), grpc::StatusCode::OK);

  GrpcClientSecurityOptions foreign = TlsClient(File("tls/token"));
  foreign.tls_cert = File("other/client.pem");
  foreign.tls_key = File("other/client.key");
  auto stranger = Stub(foreign);
  EXPECT_NE(GetStats(stranger.get()), grpc::StatusCode::OK);
  EXPECT_EQ(service_.mutating_calls.load(), 0);

  GrpcClientSecurityOptions client = TlsClient(File("tls/token"));
  client.tls_cert = File("tls/client.pem");
  client.tls_key = File("tls/client.key");
  auto member = Stub(client);
  EXPECT_EQ(GetStats(member.get()), grpc::StatusCode::OK);
  EXPECT_EQ(Release(member.get()), grpc::StatusCode::OK);
  EXPECT_EQ(service_.mutating_calls.load(), 1);
}

TEST_F(GrpcSecurityTest, LoopbackPlaintextServerChecksTheTokenToo) {
  GrpcSecurityOptions server;
  server.token_file = File("tls/token");
  Start(server);
  GrpcClientSecurityOptions client;
  auto none = Stub(client);
  EXPECT_EQ(GetStats(none.get()), grpc::StatusCode::OK);
  EXPECT_EQ(Release(none.get()), grpc::StatusCode::UNAUTHENTICATED);
  client.token_file = File("tls/token");
  auto good = Stub(client);
  EXPECT_EQ(Release(good.get()), grpc::StatusCode::OK);
  EXPECT_EQ(service_.mutating_calls.load(), 1);
}

TEST_F(GrpcSecurityTest, DefaultsAreLoopbackPlaintextWithoutToken) {
  Start(ProcessGrpcSecurity());
  auto stub = sf::SafetyFilter::NewStub(MakeServiceChannel(Address()));
  EXPECT_EQ(Release(stub.get()), grpc::StatusCode::OK);
  EXPECT_EQ(GetStats(stub.get()), grpc::StatusCode::OK);
}

TEST_F(GrpcSecurityTest, ProcessOptionsReachStartGrpcServerAndMakeServiceChannel) {
  ASSERT_TRUE(SetProcessGrpcSecurity(TlsServer()).ok());
  // The default argument: what the service hosts (EnvSimGrpcHost, ...) use.
  absl::StatusOr<StartedGrpcServer> started =
      StartGrpcServer("127.0.0.1:0", {&service_}, {sf::SafetyFilter::service_full_name()});
  ASSERT_TRUE(started.ok()) << started.status();
  started_ = std::move(*started);

  auto plain = sf::SafetyFilter::NewStub(MakeServiceChannel(Address()));
  EXPECT_NE(GetStats(plain.get()), grpc::StatusCode::OK);

  ASSERT_TRUE(SetProcessGrpcClientSecurity(TlsClient(File("tls/token"))).ok());
  EXPECT_EQ(ProcessGrpcClientSecurity().tls_ca, File("tls/ca.pem"));
  auto secure = sf::SafetyFilter::NewStub(MakeServiceChannel(Address()));
  EXPECT_EQ(Release(secure.get()), grpc::StatusCode::OK);
  EXPECT_EQ(service_.mutating_calls.load(), 1);
}

TEST_F(GrpcSecurityTest, ListeningRule) {
  const GrpcSecurityOptions plaintext;
  for (const char* listen : {"0.0.0.0:0", "[::]:0", ":0", "10.1.2.3:50061", "learner:50061"}) {
    const absl::Status s = CheckListenAddress(listen, plaintext);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << listen;
    EXPECT_NE(s.message().find("--listen"), absl::string_view::npos) << s;
    EXPECT_NE(s.message().find("--insecure"), absl::string_view::npos) << s;
  }
  // StartGrpcServer refuses before binding anything.
  absl::StatusOr<StartedGrpcServer> refused =
      StartGrpcServer("0.0.0.0:0", {&service_}, {sf::SafetyFilter::service_full_name()},
                      kMaxGrpcMessageBytes, plaintext);
  EXPECT_EQ(refused.status().code(), absl::StatusCode::kInvalidArgument);
  for (const char* listen : {"127.0.0.1:0", "127.0.0.2:50061", "localhost:0", "[::1]:0"}) {
    EXPECT_TRUE(CheckListenAddress(listen, plaintext).ok()) << listen;
  }
  GrpcSecurityOptions insecure;
  insecure.insecure = true;
  EXPECT_TRUE(CheckListenAddress("0.0.0.0:50061", insecure).ok());
  EXPECT_TRUE(CheckListenAddress("0.0.0.0:50061", TlsServer()).ok());
  // A token on plaintext across the network would be readable by anyone on it.
  insecure.token_file = File("tls/token");
  EXPECT_EQ(CheckListenAddress("0.0.0.0:50061", insecure).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_FALSE(CheckListenAddress("nocolon", plaintext).ok());
}

TEST(GrpcSecurity, LoopbackHosts) {
  for (const char* h : {"127.0.0.1", "127.9.8.7", "localhost", "LocalHost", "::1", "[::1]"}) {
    EXPECT_TRUE(IsLoopbackHost(h)) << h;
  }
  for (const char* h : {"", "0.0.0.0", "::", "[::]", "10.0.0.1", "128.0.0.1", "127.0.0.1.evil",
                        "localhost.evil", "::2"}) {
    EXPECT_FALSE(IsLoopbackHost(h)) << h;
  }
}

TEST_F(GrpcSecurityTest, ValidationNamesTheFlag) {
  const auto message_of = [](const GrpcSecurityOptions& o) {
    return std::string(ValidateGrpcSecurityOptions(o).message());
  };
  GrpcSecurityOptions o;
  EXPECT_TRUE(ValidateGrpcSecurityOptions(o).ok());
  EXPECT_TRUE(ValidateGrpcSecurityOptions(TlsServer()).ok());
  o.tls_cert = File("tls/server.pem");
  EXPECT_NE(message_of(o).find("--tls-key"), std::string::npos);
  o = {};
  o.tls_key = File("tls/server.key");
  EXPECT_NE(message_of(o).find("--tls-cert"), std::string::npos);
  o = {};
  o.tls_client_ca = File("tls/ca.pem");
  EXPECT_NE(message_of(o).find("--tls-client-ca"), std::string::npos);
  o = TlsServer();
  o.tls_cert = File("missing.pem");
  EXPECT_NE(message_of(o).find("--tls-cert: cannot read"), std::string::npos);
  o = TlsServer();
  o.tls_key = File("tls/token");
  EXPECT_NE(message_of(o).find("--tls-key"), std::string::npos) << "not PEM";
  o = TlsServer();
  o.token_file = File("empty-token");
  EXPECT_NE(message_of(o).find("--token-file"), std::string::npos);
  EXPECT_FALSE(SetProcessGrpcSecurity(o).ok());
  EXPECT_TRUE(ProcessGrpcSecurity().token_file.empty()) << "kept the previous options";

  GrpcClientSecurityOptions c;
  c.tls_cert = File("tls/client.pem");
  c.tls_key = File("tls/client.key");
  EXPECT_NE(ValidateGrpcClientSecurityOptions(c).message().find("--tls-ca"),
            absl::string_view::npos);
  c.tls_ca = File("missing.pem");
  EXPECT_NE(ValidateGrpcClientSecurityOptions(c).message().find("--tls-ca"),
            absl::string_view::npos);
  c.tls_ca = File("tls/ca.pem");
  EXPECT_TRUE(ValidateGrpcClientSecurityOptions(c).ok());
  c.token_file = File("missing-token");
  EXPECT_FALSE(SetProcessGrpcClientSecurity(c).ok());
}

TEST(GrpcSecurity, BearerTokenComparison) {
  EXPECT_TRUE(BearerTokenMatches("abc123", "Bearer abc123"));
  EXPECT_FALSE(BearerTokenMatches("abc123", "Bearer abc124"));
  EXPECT_FALSE(BearerTokenMatches("abc123", "Bearer abc12"));
  EXPECT_FALSE(BearerTokenMatches("abc123", "Bearer abc1234"));
  EXPECT_FALSE(BearerTokenMatches("abc123", "abc123"));
  EXPECT_FALSE(BearerTokenMatches("abc123", "Basic abc123"));
  EXPECT_FALSE(BearerTokenMatches("abc123", "Bearer "));
  EXPECT_FALSE(BearerTokenMatches("", "Bearer "));
}

TEST(GrpcSecurity, ReadTokenFileTrims) {
  char tmpl[] = "/tmp/cosafe-token-XXXXXX";
  const int fd = mkstemp(tmpl);
  ASSERT_GE(fd, 0);
  close(fd);
  std::ofstream(tmpl) << "\n  s3cret \n";
  absl::StatusOr<std::string> token = ReadTokenFile(tmpl, "--token-file");
  ASSERT_TRUE(token.ok()) << token.status();
  EXPECT_EQ(*token, "s3cret");
  std::filesystem::remove(tmpl);
}

// Every RPC of every cosafe service, classified by hand from its proto
// comment (what the call does), independently of kRpcRules.
const std::map<std::string, RpcKind>& ExpectedKinds() {
  using K = RpcKind;
  static const auto* kinds = new std::map<std::string, RpcKind>{
      {"cosafe.envsim.v1.EnvSim/Configure", K::kMutating},
      {"cosafe.envsim.v1.EnvSim/Start", K::kMutating},
      {"cosafe.envsim.v1.EnvSim/Stop", K::kMutating},
      {"cosafe.envsim.v1.EnvSim/GetStats", K::kRead},
      {"cosafe.envsim.v1.EnvSim/Release", K::kMutating},
      {"cosafe.experiments.v1.Experiments/Submit", K::kMutating},
      {"cosafe.experiments.v1.Experiments/Watch", K::kRead},
      {"cosafe.experiments.v1.Experiments/Cancel", K::kMutating},
      {"cosafe.experiments.v1.Experiments/List", K::kRead},
      {"cosafe.experiments.v1.Experiments/Get", K::kRead},
      {"cosafe.limb.v1.LimbGateway/GetStatus", K::kRead},
      {"cosafe.limb.v1.LimbGateway/SendCommand", K::kMutating},
      {"cosafe.limb.v1.LimbGateway/SetSafeState", K::kMutating},
      {"cosafe.limb.v1.LimbGateway/StreamState", K::kRead},
      {"cosafe.limb.v1.LimbGateway/Configure", K::kMutating},
      {"cosafe.limb.v1.LimbGateway/Activate", K::kMutating},
      {"cosafe.limb.v1.LimbGateway/Deactivate", K::kMutating},
      {"cosafe.limb.v1.LimbGateway/EmergencyStop", K::kMutating},
      {"cosafe.limb.v1.LimbGateway/RunSequence", K::kMutating},
      {"cosafe.metrics.v1.MetricsStore/CreateExperiment", K::kMutating},
      {"cosafe.metrics.v1.MetricsStore/GetOrCreateExperiment", K::kMutating},
      {"cosafe.metrics.v1.MetricsStore/GetExperiment", K::kRead},
      {"cosafe.metrics.v1.MetricsStore/ListExperiments", K::kRead},
      {"cosafe.metrics.v1.MetricsStore/CreateRun", K::kMutating},
      {"cosafe.metrics.v1.MetricsStore/SetRunStatus", K::kMutating},
      {"cosafe.metrics.v1.MetricsStore/GetRun", K::kRead},
      {"cosafe.metrics.v1.MetricsStore/ListRuns", K::kRead},
      {"cosafe.metrics.v1.MetricsStore/LogParams", K::kMutating},
      {"cosafe.metrics.v1.MetricsStore/GetParams", K::kRead},
      {"cosafe.metrics.v1.MetricsStore/SetTags", K::kMutating},
      {"cosafe.metrics.v1.MetricsStore/GetTags", K::kRead},
      {"cosafe.metrics.v1.MetricsStore/LogMetrics", K::kMutating},
      {"cosafe.metrics.v1.MetricsStore/MetricKeys", K::kRead},
      {"cosafe.metrics.v1.MetricsStore/QueryMetrics", K::kRead},
      {"cosafe.metrics.v1.MetricsStore/LatestMetric", K::kRead},
      {"cosafe.metrics.v1.MetricsStore/LogEpisodes", K::kMutating},
      {"cosafe.metrics.v1.MetricsStore/GetEpisodes", K::kRead},
      {"cosafe.metrics.v1.MetricsStore/PutTrajectory", K::kMutating},
      {"cosafe.metrics.v1.MetricsStore/GetTrajectories", K::kRead},
      {"cosafe.metrics.v1.MetricsStore/PutArtifact", K::kMutating},
      {"cosafe.metrics.v1.MetricsStore/GetArtifact", K::kRead},
      {"cosafe.metrics.v1.MetricsStore/ListArtifacts", K::kRead},
      {"cosafe.policy.v1.PolicyServer/Configure", K::kMutating},
      {"cosafe.policy.v1.PolicyServer/LoadCheckpoint", K::kMutating},
      {"cosafe.policy.v1.PolicyServer/GetStats", K::kRead},
      {"cosafe.policy.v1.PolicyServer/Infer", K::kRead},
      {"cosafe.policy.v1.PolicyServer/Release", K::kMutating},
      {"cosafe.safetyfilter.v1.SafetyFilter/Configure", K::kMutating},
      {"cosafe.safetyfilter.v1.SafetyFilter/SetEps2", K::kMutating},
      // Minutes of CPU and (apply = true) sets eps2.
      {"cosafe.safetyfilter.v1.SafetyFilter/SearchEps2", K::kMutating},
      {"cosafe.safetyfilter.v1.SafetyFilter/GetStats", K::kRead},
      // Counted in the run's stats.
      {"cosafe.safetyfilter.v1.SafetyFilter/Filter", K::kMutating},
      {"cosafe.safetyfilter.v1.SafetyFilter/Release", K::kMutating},
  };
  return *kinds;
}

TEST(GrpcSecurity, EveryRpcOfEveryServiceIsClassified) {
  // Every service of every service file (a message of each file pulls its
  // descriptor in).
  std::set<std::string> seen;
  for (const google::protobuf::FileDescriptor* file :
       {::cosafe::envsim::v1::ConfigureRequest::descriptor()->file(),
        ::cosafe::experiments::v1::SubmitRequest::descriptor()->file(),
        ::cosafe::limb::v1::GetStatusRequest::descriptor()->file(),
        ::cosafe::metrics::v1::CreateRunRequest::descriptor()->file(),
        ::cosafe::policy::v1::ConfigureRequest::descriptor()->file(),
        ::cosafe::safetyfilter::v1::ConfigureRequest::descriptor()->file()}) {
    ASSERT_GE(file->service_count(), 1) << file->name();
    for (int s = 0; s < file->service_count(); ++s) {
      const google::protobuf::ServiceDescriptor* d = file->service(s);
      for (int i = 0; i < d->method_count(); ++i) {
        const std::string name = d->full_name() + "/" + d->method(i)->name();
        seen.insert(name);
        const auto expected = ExpectedKinds().find(name);
        ASSERT_NE(expected, ExpectedKinds().end()) << name << " is not classified in this test";
        EXPECT_EQ(ClassifyRpc("/" + name), expected->second) << name;
        EXPECT_EQ(ClassifyRpc(name), expected->second) << name;
      }
    }
  }
  EXPECT_EQ(seen.size(), ExpectedKinds().size()) << "the test names an RPC that no longer exists";
  for (const char* read : {"/grpc.health.v1.Health/Check", "/grpc.health.v1.Health/Watch",
                           "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo"}) {
    EXPECT_EQ(ClassifyRpc(read), RpcKind::kRead) << read;
  }
  EXPECT_EQ(ClassifyRpc("/cosafe.future.v1.Thing/Reset"), RpcKind::kMutating) << "deny by default";
  EXPECT_EQ(ClassifyRpc(""), RpcKind::kMutating);
}

}  // namespace
}  // namespace cosafe::services
