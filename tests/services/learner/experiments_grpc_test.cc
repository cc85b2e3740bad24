// The Experiments API on 127.0.0.1: Submit (YAML with a variant and
// overrides), Watch to the end, Get, List and Cancel against an embedded
// cluster; validation at the edge (INVALID_ARGUMENT naming the key, nothing
// created); a learner that is down is UNAVAILABLE quickly, not a hang.
#include "services/learner/experiments_grpc.h"

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/embedded/embedded_cluster.h"

namespace cosafe::services {
namespace {

using ::testing::HasSubstr;
namespace pb = ::cosafe::experiments::v1;

std::shared_ptr<grpc::Channel> Loopback(int port) {
  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_ENABLE_HTTP_PROXY, 0);
  return grpc::CreateCustomChannel("ipv4:127.0.0.1:" + std::to_string(port),
                                   grpc::InsecureChannelCredentials(), args);
}

void Deadline(grpc::ClientContext& c, int seconds) {
  c.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(seconds));
}

std::string Quickstart() {
  std::ifstream in(COSAFE_SOURCE_DIR "/examples/quickstart.yaml");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

class ExperimentsGrpcTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::filesystem::path dir = std::filesystem::temp_directory_path() /
                                      ("cosafe_experiments_grpc_" + std::to_string(::getpid()));
    std::filesystem::remove_all(dir);
    EmbeddedOptions o;
    o.db_path = (dir / "cosafe.db").string();
    auto c = EmbeddedCluster::Create(o);
    ASSERT_TRUE(c.ok()) << c.status();
    cluster_ = std::move(*c);
    ASSERT_TRUE(cluster_->Start().ok());
    reader_ = std::make_unique<StoreMetricsReader>(&cluster_->metrics().store());
    ExperimentsServerOptions so;
    so.watch_interval_ms = 50;
    auto s = ExperimentsGrpcServer::Start(&cluster_->learner(), reader_.get(), so);
    ASSERT_TRUE(s.ok()) << s.status();
    server_ = std::move(*s);
    stub_ = pb::Experiments::NewStub(Loopback(server_->port()));
  }
  void TearDown() override {
    server_->Shutdown();
    cluster_->Stop();
  }
  std::unique_ptr<EmbeddedCluster> cluster_;
  std::unique_ptr<StoreMetricsReader> reader_;
  std::unique_ptr<ExperimentsGrpcServer> server_;
  std::unique_ptr<pb::Experiments::Stub> stub_;
};

TEST_F(ExperimentsGrpcTest, SubmitWatchGetListOfAQuickRun) {
  pb::SubmitRequest req;
  req.set_yaml(Quickstart());
  req.set_variant("quick");
  req.add_overrides("budget.total_steps=1200");
  req.add_overrides("safety.q_filter.eps2.fixed=1.0");
  req.add_overrides("output.value_grid=11");
  pb::SubmitResponse resp;
  grpc::ClientContext c1;
  Deadline(c1, 10);
  grpc::Status s = stub_->Submit(&c1, req, &resp);
  ASSERT_TRUE(s.ok()) << s.error_message();
  ASSERT_EQ(resp.run_ids_size(), 1);
  EXPECT_EQ(resp.resolved_spec().budget().total_steps(), 1200);
  const std::string run = resp.run_ids(0);

  grpc::ClientContext c2;
  Deadline(c2, 240);
  pb::WatchRequest w;
  w.set_run_id(run);
  auto reader = stub_->Watch(&c2, w);
  pb::RunProgress p;
  int messages = 0;
  int64_t last_steps = -1;
  pb::RunProgress last;
  while (reader->Read(&p)) {
    ++messages;
    EXPECT_GE(p.steps(), last_steps);
    last_steps = p.steps();
    last = p;
  }
  ASSERT_TRUE(reader->Finish().ok());
  EXPECT_GE(messages, 2);
  EXPECT_EQ(last.status(), ::cosafe::metrics::v1::RUN_STATUS_FINISHED);
  EXPECT_EQ(last.phase(), pb::RUN_PHASE_DONE);
  EXPECT_EQ(last.steps(), 1200);

  grpc::ClientContext c3;
  Deadline(c3, 10);
  pb::GetRequest g;
  g.set_run_id(run);
  pb::RunInfo info;
  ASSERT_TRUE(stub_->Get(&c3, g, &info).ok());
  EXPECT_EQ(info.status(), ::cosafe::metrics::v1::RUN_STATUS_FINISHED);
  EXPECT_EQ(info.experiment_name(), "quickstart");
  EXPECT_TRUE(info.has_end_time_ms());

  grpc::ClientContext c4;
  Deadline(c4, 10);
  pb::ListRequest l;
  l.set_experiment_name("quickstart");
  pb::ListResponse list;
  ASSERT_TRUE(stub_->List(&c4, l, &list).ok());
  ASSERT_EQ(list.runs_size(), 1);
  EXPECT_EQ(list.runs(0).run_id(), run);
}

TEST_F(ExperimentsGrpcTest, BadRequestsAreInvalidArgumentAndCreateNothing) {
  std::string yaml = Quickstart();
  yaml.replace(yaml.find("algorithm:"), 10, "algoritm:");
  pb::SubmitRequest req;
  req.set_yaml(yaml);
  pb::SubmitResponse resp;
  grpc::ClientContext c1;
  Deadline(c1, 10);
  grpc::Status s = stub_->Submit(&c1, req, &resp);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("algoritm"));

  pb::SubmitRequest over;
  over.set_yaml(Quickstart());
  over.add_overrides("budget.total_steps=-3");
  grpc::ClientContext c2;
  Deadline(c2, 10);
  s = stub_->Submit(&c2, over, &resp);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("total_steps"));

  pb::SubmitRequest empty;
  grpc::ClientContext c3;
  Deadline(c3, 10);
  EXPECT_EQ(stub_->Submit(&c3, empty, &resp).error_code(), grpc::StatusCode::INVALID_ARGUMENT);

  pb::SubmitRequest dry;
  dry.set_yaml(Quickstart());
  dry.set_validate_only(true);
  grpc::ClientContext c4;
  Deadline(c4, 10);
  pb::SubmitResponse dry_resp;
  ASSERT_TRUE(stub_->Submit(&c4, dry, &dry_resp).ok());
  EXPECT_EQ(dry_resp.run_ids_size(), 0);
  EXPECT_EQ(dry_resp.seeds_size(), 1);

  EXPECT_TRUE(cluster_->metrics().store().ListRuns()->empty());
  grpc::ClientContext c5;
  Deadline(c5, 10);
  pb::GetRequest g;
  g.set_run_id("0123456789abcdef0123456789abcdef");
  pb::RunInfo info;
  EXPECT_EQ(stub_->Get(&c5, g, &info).error_code(), grpc::StatusCode::NOT_FOUND);
  grpc::ClientContext c6;
  Deadline(c6, 10);
  pb::CancelRequest cancel;
  cancel.set_run_id("nope");
  pb::CancelResponse cr;
  EXPECT_EQ(stub_->Cancel(&c6, cancel, &cr).error_code(), grpc::StatusCode::NOT_FOUND);
}

TEST_F(ExperimentsGrpcTest, CancelEndsARunningRun) {
  pb::SubmitRequest req;
  req.set_yaml(Quickstart());
  pb::SubmitResponse resp;
  grpc::ClientContext c1;
  Deadline(c1, 10);
  ASSERT_TRUE(stub_->Submit(&c1, req, &resp).ok());
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  grpc::ClientContext c2;
  Deadline(c2, 60);
  pb::CancelRequest cancel;
  cancel.set_run_id(resp.run_ids(0));
  pb::CancelResponse cr;
  ASSERT_TRUE(stub_->Cancel(&c2, cancel, &cr).ok());
  EXPECT_EQ(cr.status(), ::cosafe::metrics::v1::RUN_STATUS_CANCELLED);
}

TEST(ExperimentsGrpcDownTest, ALearnerThatIsDownIsUnavailableQuickly) {
  auto stub = pb::Experiments::NewStub(Loopback(1));  // nothing listens on port 1
  grpc::ClientContext c;
  Deadline(c, 5);
  pb::GetRequest g;
  g.set_run_id("x");
  pb::RunInfo info;
  const auto start = std::chrono::steady_clock::now();
  const grpc::Status s = stub->Get(&c, g, &info);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAVAILABLE) << s.error_message();
  EXPECT_LT(seconds, 2.0);
}

}  // namespace
}  // namespace cosafe::services
