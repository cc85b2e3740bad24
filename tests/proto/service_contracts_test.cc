// The gRPC service contracts (proto/cosafe/<area>/v1/*_service.proto):
// every service exists with exactly the expected methods and streaming
// kinds, packages are cosafe.<area>.v1, every enum's zero value is
// <PREFIX>_UNSPECIFIED, every field, enum value, method and service carries
// a comment, and a generated stub talks to a real grpc::Server on 127.0.0.1.
#include <algorithm>
#include <cctype>
#include <chrono>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "google/protobuf/descriptor.h"
#include "google/protobuf/descriptor.pb.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "proto/cosafe/checkpoint/v1/checkpoint.pb.h"
#include "proto/cosafe/envsim/v1/envsim_service.grpc.pb.h"
#include "proto/cosafe/experiment/v1/experiment.pb.h"
#include "proto/cosafe/experiments/v1/experiments_service.grpc.pb.h"
#include "proto/cosafe/limb/v1/limb_service.grpc.pb.h"
#include "proto/cosafe/metrics/v1/metrics_service.grpc.pb.h"
#include "proto/cosafe/policy/v1/policy_service.grpc.pb.h"
#include "proto/cosafe/safetyfilter/v1/safetyfilter_service.grpc.pb.h"
#include "tests/proto/grpc_test_util.h"

namespace cosafe::proto_test {
namespace {

namespace gpb = google::protobuf;
namespace exps = cosafe::experiments::v1;

enum class Kind { kUnary, kClientStream, kServerStream, kBidi };

Kind KindOf(const gpb::MethodDescriptor& m) {
  if (m.client_streaming()) return m.server_streaming() ? Kind::kBidi : Kind::kClientStream;
  return m.server_streaming() ? Kind::kServerStream : Kind::kUnary;
}

struct ExpectedService {
  const gpb::FileDescriptor* file;      // the generated file (linked into the test)
  std::string area;                     // cosafe.<area>.v1
  std::string full_name;                // as the generated stub names it
  std::map<std::string, Kind> methods;  // exactly these
};

std::vector<ExpectedService> ExpectedServices() {
  using K = Kind;
  return {
      {exps::SubmitRequest::descriptor()->file(),
       "experiments",
       exps::Experiments::service_full_name(),
       {{"Submit", K::kUnary},
        {"Watch", K::kServerStream},
        {"Cancel", K::kUnary},
        {"List", K::kUnary},
        {"Get", K::kUnary}}},
      {envsim::v1::EnvSimConfig::descriptor()->file(),
       "envsim",
       envsim::v1::EnvSim::service_full_name(),
       {{"Configure", K::kUnary},
        {"Start", K::kUnary},
        {"Stop", K::kUnary},
        {"GetStats", K::kUnary},
        {"Release", K::kUnary}}},
      {policy::v1::PolicyServerConfig::descriptor()->file(),
       "policy",
       policy::v1::PolicyServer::service_full_name(),
       {{"Configure", K::kUnary},
        {"LoadCheckpoint", K::kUnary},
        {"GetStats", K::kUnary},
        {"Infer", K::kUnary},
        {"Release", K::kUnary}}},
      {safetyfilter::v1::SafetyFilterConfig::descriptor()->file(),
       "safetyfilter",
       safetyfilter::v1::SafetyFilter::service_full_name(),
       {{"Configure", K::kUnary},
        {"SetEps2", K::kUnary},
        {"SearchEps2", K::kUnary},
        {"GetStats", K::kUnary},
        {"Filter", K::kUnary},
        {"Release", K::kUnary}}},
      {metrics::v1::MetricPoint::descriptor()->file(),
       "metrics",
       metrics::v1::MetricsStore::service_full_name(),
       {{"CreateExperiment", K::kUnary},
        {"GetOrCreateExperiment", K::kUnary},
        {"GetExperiment", K::kUnary},
        {"ListExperiments", K::kUnary},
        {"CreateRun", K::kUnary},
        {"SetRunStatus", K::kUnary},
        {"GetRun", K::kUnary},
        {"ListRuns", K::kUnary},
        {"LogParams", K::kUnary},
        {"GetParams", K::kUnary},
        {"SetTags", K::kUnary},
        {"GetTags", K::kUnary},
        {"LogMetrics", K::kClientStream},
        {"MetricKeys", K::kUnary},
        {"QueryMetrics", K::kServerStream},
        {"LatestMetric", K::kUnary},
        {"LogEpisodes", K::kUnary},
        {"GetEpisodes", K::kUnary},
        {"PutTrajectory", K::kUnary},
        {"GetTrajectories", K::kServerStream},
        {"PutArtifact", K::kClientStream},
        {"GetArtifact", K::kServerStream},
        {"ListArtifacts", K::kUnary}}},
      {limb::v1::LimbState::descriptor()->file(),
       "limb",
       limb::v1::LimbGateway::service_full_name(),
       {{"GetStatus", K::kUnary},
        {"SendCommand", K::kUnary},
        {"SetSafeState", K::kUnary},
        {"Configure", K::kUnary},
        {"Activate", K::kUnary},
        {"Deactivate", K::kUnary},
        {"EmergencyStop", K::kUnary},
        {"RunSequence", K::kUnary},
        {"StreamState", K::kServerStream}}},
  };
}

// Every generated cosafe file the build compiles (services and messages).
std::vector<const gpb::FileDescriptor*> AllGeneratedFiles() {
  std::vector<const gpb::FileDescriptor*> files = {
      experiment::v1::ExperimentSpec::descriptor()->file(),
      checkpoint::v1::Checkpoint::descriptor()->file()};
  for (const ExpectedService& s : ExpectedServices()) files.push_back(s.file);
  return files;
}

TEST(ServiceContracts, EveryServiceHasExactlyTheExpectedMethodsAndStreamingKinds) {
  for (const ExpectedService& expected : ExpectedServices()) {
    SCOPED_TRACE(expected.full_name);
    ASSERT_EQ(expected.file->service_count(), 1) << expected.file->name();
    const gpb::ServiceDescriptor* service = expected.file->service(0);
    EXPECT_EQ(service->full_name(), expected.full_name);
    std::map<std::string, Kind> actual;
    for (int i = 0; i < service->method_count(); ++i) {
      actual[service->method(i)->name()] = KindOf(*service->method(i));
    }
    EXPECT_EQ(actual, expected.methods);
  }
}

TEST(ServiceContracts, StreamingMethodsCarryTheDocumentedMessages) {
  const gpb::ServiceDescriptor* experiments = exps::SubmitRequest::descriptor()->file()->service(0);
  EXPECT_EQ(experiments->FindMethodByName("Watch")->output_type(), exps::RunProgress::descriptor());
  EXPECT_EQ(experiments->FindMethodByName("Submit")
                ->input_type()
                ->FindFieldByName("spec")
                ->message_type(),
            experiment::v1::ExperimentSpec::descriptor());
  const gpb::ServiceDescriptor* store = metrics::v1::MetricPoint::descriptor()->file()->service(0);
  EXPECT_EQ(store->FindMethodByName("LogMetrics")->input_type(),
            metrics::v1::MetricBatch::descriptor());
  EXPECT_EQ(store->FindMethodByName("LogMetrics")->output_type(),
            metrics::v1::LogMetricsResponse::descriptor());
  EXPECT_EQ(store->FindMethodByName("QueryMetrics")->output_type(),
            metrics::v1::MetricSeriesChunk::descriptor());
  EXPECT_EQ(store->FindMethodByName("GetArtifact")->output_type(),
            metrics::v1::GetArtifactChunk::descriptor());
  const gpb::ServiceDescriptor* limb = limb::v1::LimbState::descriptor()->file()->service(0);
  EXPECT_EQ(limb->FindMethodByName("StreamState")->output_type(),
            limb::v1::LimbState::descriptor());
}

TEST(ServiceContracts, PackagesAreCosafeAreaV1AndMatchTheirPath) {
  for (const ExpectedService& expected : ExpectedServices()) {
    EXPECT_EQ(expected.file->package(), "cosafe." + expected.area + ".v1");
    EXPECT_EQ(expected.file->name(),
              "cosafe/" + expected.area + "/v1/" + expected.area + "_service.proto");
  }
  for (const gpb::FileDescriptor* file : AllGeneratedFiles()) {
    std::string dir = file->name().substr(0, file->name().rfind('/'));
    std::replace(dir.begin(), dir.end(), '/', '.');
    EXPECT_EQ(file->package(), dir) << file->name();
    EXPECT_EQ(file->syntax(), gpb::FileDescriptor::SYNTAX_PROTO3) << file->name();
  }
}

// "SoftLimbActionMode" -> "SOFT_LIMB_ACTION_MODE".
std::string UpperSnake(const std::string& camel) {
  std::string out;
  for (size_t i = 0; i < camel.size(); ++i) {
    const unsigned char c = static_cast<unsigned char>(camel[i]);
    if (std::isupper(c) && i > 0) out += '_';
    out += static_cast<char>(std::toupper(c));
  }
  return out;
}

void ForEachEnum(const gpb::Descriptor& message,
                 const std::function<void(const gpb::EnumDescriptor&)>& f) {
  for (int i = 0; i < message.enum_type_count(); ++i) f(*message.enum_type(i));
  for (int i = 0; i < message.nested_type_count(); ++i) ForEachEnum(*message.nested_type(i), f);
}

void ForEachEnum(const gpb::FileDescriptor& file,
                 const std::function<void(const gpb::EnumDescriptor&)>& f) {
  for (int i = 0; i < file.enum_type_count(); ++i) f(*file.enum_type(i));
  for (int i = 0; i < file.message_type_count(); ++i) ForEachEnum(*file.message_type(i), f);
}

TEST(ServiceContracts, EveryEnumStartsWithItsPrefixedUnspecifiedZero) {
  EXPECT_EQ(UpperSnake("SoftLimbActionMode"), "SOFT_LIMB_ACTION_MODE");
  int enums = 0;
  for (const gpb::FileDescriptor* file : AllGeneratedFiles()) {
    ForEachEnum(*file, [&](const gpb::EnumDescriptor& e) {
      ++enums;
      SCOPED_TRACE(e.full_name());
      const std::string prefix = UpperSnake(e.name()) + "_";
      ASSERT_GT(e.value_count(), 0);
      EXPECT_EQ(e.value(0)->number(), 0);
      EXPECT_EQ(e.value(0)->name(), prefix + "UNSPECIFIED");
      for (int i = 0; i < e.value_count(); ++i) {
        EXPECT_EQ(e.value(i)->name().rfind(prefix, 0), 0u) << e.value(i)->name();
      }
    });
  }
  // RunStatus, EpisodePhase, RunPhase, EnvSimState, SpaceKind, LimbFault and
  // the experiment/checkpoint enums: the walk really saw them.
  EXPECT_GE(enums, 16);
}

// The descriptor set protoc wrote with --include_source_info, as a pool.
class DescriptorSetTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::ifstream in(COSAFE_DESCRIPTOR_SET, std::ios::binary);
    ASSERT_TRUE(in) << COSAFE_DESCRIPTOR_SET;
    std::stringstream bytes;
    bytes << in.rdbuf();
    ASSERT_TRUE(set_.ParseFromString(bytes.str()));
    for (const gpb::FileDescriptorProto& file : set_.file()) {  // imports come first
      ASSERT_NE(pool_.BuildFile(file), nullptr) << file.name();
    }
  }
  gpb::FileDescriptorSet set_;
  gpb::DescriptorPool pool_;
};

bool HasComment(const gpb::SourceLocation& loc) {
  auto nonblank = [](const std::string& s) {
    return std::any_of(s.begin(), s.end(), [](unsigned char c) { return !std::isspace(c); });
  };
  return nonblank(loc.leading_comments) || nonblank(loc.trailing_comments);
}

template <typename D>
void ExpectCommented(const D& d, std::vector<std::string>* missing) {
  gpb::SourceLocation loc;
  if (!d.GetSourceLocation(&loc) || !HasComment(loc)) missing->push_back(d.full_name());
}

void CollectUncommented(const gpb::Descriptor& m, std::vector<std::string>* missing) {
  for (int i = 0; i < m.field_count(); ++i) ExpectCommented(*m.field(i), missing);
  for (int i = 0; i < m.enum_type_count(); ++i) {
    for (int j = 0; j < m.enum_type(i)->value_count(); ++j)
      ExpectCommented(*m.enum_type(i)->value(j), missing);
  }
  for (int i = 0; i < m.nested_type_count(); ++i) {
    if (!m.nested_type(i)->options().map_entry()) CollectUncommented(*m.nested_type(i), missing);
  }
}

TEST_F(DescriptorSetTest, HoldsEveryCompiledFileWithSourceComments) {
  for (const gpb::FileDescriptor* generated : AllGeneratedFiles()) {
    const gpb::FileDescriptor* file = pool_.FindFileByName(generated->name());
    ASSERT_NE(file, nullptr) << generated->name();
    EXPECT_EQ(file->message_type_count(), generated->message_type_count()) << file->name();
    EXPECT_EQ(file->service_count(), generated->service_count()) << file->name();
  }
}

TEST_F(DescriptorSetTest, EveryServiceMethodFieldAndEnumValueIsCommented) {
  for (const ExpectedService& expected : ExpectedServices()) {
    const gpb::FileDescriptor* file = pool_.FindFileByName(expected.file->name());
    ASSERT_NE(file, nullptr);
    std::vector<std::string> missing;
    for (int i = 0; i < file->service_count(); ++i) {
      ExpectCommented(*file->service(i), &missing);
      for (int j = 0; j < file->service(i)->method_count(); ++j) {
        ExpectCommented(*file->service(i)->method(j), &missing);
      }
    }
    for (int i = 0; i < file->enum_type_count(); ++i) {
      for (int j = 0; j < file->enum_type(i)->value_count(); ++j) {
        ExpectCommented(*file->enum_type(i)->value(j), &missing);
      }
    }
    for (int i = 0; i < file->message_type_count(); ++i)
      CollectUncommented(*file->message_type(i), &missing);
    EXPECT_TRUE(missing.empty()) << file->name()
                                 << " lacks comments on: " << ::testing::PrintToString(missing);
  }
}

// A trivial Experiments: Get knows no run, Watch streams a finished run.
class TestExperiments final : public exps::Experiments::Service {
 public:
  grpc::Status Get(grpc::ServerContext*, const exps::GetRequest* request, exps::RunInfo*) override {
    return grpc::Status(grpc::StatusCode::NOT_FOUND, "run " + request->run_id() + " not found");
  }
  grpc::Status Watch(grpc::ServerContext*, const exps::WatchRequest* request,
                     grpc::ServerWriter<exps::RunProgress>* writer) override {
    for (int64_t steps : {0, 500, 1000}) {
      exps::RunProgress progress;
      progress.set_run_id(request->run_id());
      progress.set_steps(steps);
      progress.set_total_steps(1000);
      const bool done = steps == 1000;
      progress.set_phase(done ? exps::RUN_PHASE_DONE : exps::RUN_PHASE_TRAINING);
      progress.set_status(done ? metrics::v1::RUN_STATUS_FINISHED
                               : metrics::v1::RUN_STATUS_RUNNING);
      if (!writer->Write(progress)) return grpc::Status(grpc::StatusCode::CANCELLED, "client gone");
    }
    return grpc::Status::OK;
  }
};

TEST(ServiceContractsGrpc, GeneratedStubReachesARealServerOnLoopback) {
  TestExperiments service;
  LoopbackServer server = StartLoopbackServer(&service);
  ASSERT_NE(server.server, nullptr);
  ASSERT_GT(server.port, 0);
  auto stub = exps::Experiments::NewStub(LoopbackChannel(server.port));

  {
    grpc::ClientContext context;
    SetDeadline(context, std::chrono::seconds(10));
    exps::GetRequest request;
    request.set_run_id("0123abcd");
    exps::RunInfo reply;
    const grpc::Status status = stub->Get(&context, request, &reply);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND);
    EXPECT_EQ(status.error_message(), "run 0123abcd not found");
  }
  {
    // A method the implementation does not override.
    grpc::ClientContext context;
    SetDeadline(context, std::chrono::seconds(10));
    exps::ListResponse reply;
    EXPECT_EQ(stub->List(&context, exps::ListRequest(), &reply).error_code(),
              grpc::StatusCode::UNIMPLEMENTED);
  }
  {
    grpc::ClientContext context;
    SetDeadline(context, std::chrono::seconds(10));
    exps::WatchRequest request;
    request.set_run_id("r1");
    std::unique_ptr<grpc::ClientReader<exps::RunProgress>> reader = stub->Watch(&context, request);
    std::vector<int64_t> steps;
    exps::RunProgress progress;
    while (reader->Read(&progress)) {
      EXPECT_EQ(progress.run_id(), "r1");
      steps.push_back(progress.steps());
    }
    EXPECT_TRUE(reader->Finish().ok());
    EXPECT_EQ(steps, (std::vector<int64_t>{0, 500, 1000}));
    EXPECT_EQ(progress.status(), metrics::v1::RUN_STATUS_FINISHED);
  }
  server.server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(2));
}

// A port that was just bound and released (nothing listens there now).
int ReleasedPort() {
  TestExperiments service;
  LoopbackServer server = StartLoopbackServer(&service);
  const int port = server.port;
  if (server.server) {
    server.server->Shutdown(std::chrono::system_clock::now());
    server.server->Wait();
  }
  return port;
}

TEST(ServiceContractsGrpc, NoServerIsUnavailableWithinTheDeadline) {
  const int port = ReleasedPort();
  ASSERT_GT(port, 0);
  auto stub = exps::Experiments::NewStub(LoopbackChannel(port));
  constexpr auto kDeadline = std::chrono::seconds(5);
  grpc::ClientContext context;
  SetDeadline(context, kDeadline);
  exps::GetRequest request;
  request.set_run_id("r1");
  exps::RunInfo reply;
  const auto start = std::chrono::steady_clock::now();
  const grpc::Status status = stub->Get(&context, request, &reply);
  const auto elapsed = std::chrono::steady_clock::now() - start;
  EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE) << status.error_message();
  EXPECT_LT(elapsed, kDeadline);  // fails fast (connection refused), not at the deadline
}

TEST(ServiceContractsGrpc, WaitForReadyWithoutServerHitsTheDeadline) {
  const int port = ReleasedPort();
  ASSERT_GT(port, 0);
  auto stub = exps::Experiments::NewStub(LoopbackChannel(port));
  constexpr auto kDeadline = std::chrono::milliseconds(300);
  grpc::ClientContext context;
  context.set_wait_for_ready(true);
  SetDeadline(context, kDeadline);
  exps::RunInfo reply;
  const auto start = std::chrono::steady_clock::now();
  const grpc::Status status = stub->Get(&context, exps::GetRequest(), &reply);
  const auto elapsed = std::chrono::steady_clock::now() - start;
  EXPECT_EQ(status.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED) << status.error_message();
  EXPECT_GE(elapsed, kDeadline - std::chrono::milliseconds(50));
  EXPECT_LT(elapsed, std::chrono::seconds(5));
}

}  // namespace
}  // namespace cosafe::proto_test
