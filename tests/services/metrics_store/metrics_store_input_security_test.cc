// Bad input at the metrics store's gRPC edge (issue: reliability and
// security): a message above the configured maximum is refused before it
// reaches a handler and writes nothing; strings that look like SQL in
// names, params, tags and metric keys are stored verbatim and change
// nothing but their own row (every statement binds its parameters).
#include <chrono>
#include <filesystem>
#include <map>
#include <string>

#include "absl/strings/str_cat.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "proto/cosafe/metrics/v1/metrics_service.grpc.pb.h"
#include "services/metrics_store/metrics_store_grpc.h"
#include "services/metrics_store/metrics_store_service.h"
#include "tests/proto/grpc_test_util.h"

namespace cosafe::services {
namespace {

namespace pb = cosafe::metrics::v1;

class MetricsStoreInputTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string file = "cosafe-input-";
    file.append(::testing::UnitTest::GetInstance()->current_test_info()->name());
    file.append(".db");
    db_ = (std::filesystem::temp_directory_path() / file).string();
    std::filesystem::remove(db_);
    MetricsStoreOptions o;
    o.db_path = db_;
    auto service = MetricsStoreService::Create(o);
    ASSERT_TRUE(service.ok()) << service.status();
    service_ = std::move(*service);
    ASSERT_TRUE(service_->Start().ok());
    MetricsStoreGrpcOptions g;
    g.shutdown_grace_ms = 200;
    g.max_message_bytes = 2 << 20;  // 2 MiB, the smallest the store accepts
    auto server = MetricsStoreGrpcServer::Create(service_.get(), g);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = std::move(*server);
    ASSERT_TRUE(server_->Start().ok());
    grpc::ChannelArguments args;
    args.SetInt(GRPC_ARG_ENABLE_HTTP_PROXY, 0);
    args.SetMaxSendMessageSize(8 << 20);  // the client may send more than the server takes
    stub_ = pb::MetricsStore::NewStub(grpc::CreateCustomChannel(
        "ipv4:127.0.0.1:" + std::to_string(server_->port()), grpc::InsecureChannelCredentials(), args));
  }
  void TearDown() override {
    if (server_) server_->Stop();
    if (service_) service_->Stop();
    std::filesystem::remove(db_);
  }
  std::unique_ptr<grpc::ClientContext> Ctx() {
    auto c = std::make_unique<grpc::ClientContext>();
    proto_test::SetDeadline(*c, std::chrono::seconds(10));
    return c;
  }
  std::string CreateRun(const std::string& experiment, const std::string& name) {
    pb::GetOrCreateExperimentRequest er;
    er.set_name(experiment);
    pb::Experiment e;
    EXPECT_TRUE(stub_->GetOrCreateExperiment(Ctx().get(), er, &e).ok());
    pb::CreateRunRequest rr;
    rr.set_experiment_id(e.experiment_id());
    rr.set_name(name);
    pb::Run run;
    const grpc::Status s = stub_->CreateRun(Ctx().get(), rr, &run);
    EXPECT_TRUE(s.ok()) << s.error_message();
    return run.run_id();
  }

  std::string db_;
  std::unique_ptr<MetricsStoreService> service_;
  std::unique_ptr<MetricsStoreGrpcServer> server_;
  std::unique_ptr<pb::MetricsStore::Stub> stub_;
};

TEST_F(MetricsStoreInputTest, AMessageAboveTheConfiguredMaximumIsRefusedAndWritesNothing) {
  const std::string run = CreateRun("exp", "run");
  pb::LogParamsRequest big;
  big.set_run_id(run);
  for (int i = 0; i < 60; ++i) (*big.mutable_params())[absl::StrCat("p", i)] = std::string(60000, 'x');
  ASSERT_GT(big.ByteSizeLong(), size_t{2} << 20);
  pb::LogParamsResponse out;
  const grpc::Status s = stub_->LogParams(Ctx().get(), big, &out);
  std::printf("LogParams of %zu bytes against a 2 MiB limit: %d %s\n", big.ByteSizeLong(),
              static_cast<int>(s.error_code()), s.error_message().c_str());
  EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  pb::GetParamsRequest get;
  get.set_run_id(run);
  pb::GetParamsResponse params;
  ASSERT_TRUE(stub_->GetParams(Ctx().get(), get, &params).ok());
  EXPECT_TRUE(params.params().empty());
  // A message under the limit still works.
  pb::LogParamsRequest small;
  small.set_run_id(run);
  (*small.mutable_params())["ok"] = "1";
  EXPECT_TRUE(stub_->LogParams(Ctx().get(), small, &out).ok());
}

TEST_F(MetricsStoreInputTest, StringsThatLookLikeSqlChangeNothingButTheirOwnRow) {
  const std::string bystander = CreateRun("exp", "bystander");
  pb::LogParamsRequest lp;
  lp.set_run_id(bystander);
  (*lp.mutable_params())["lr"] = "0.001";
  pb::LogParamsResponse lp_out;
  ASSERT_TRUE(stub_->LogParams(Ctx().get(), lp, &lp_out).ok());

  const std::string evil_experiment = "exp'); DROP TABLE runs; --";
  const std::string evil_name = "run\"; DELETE FROM params WHERE 1=1; --";
  const std::string run = CreateRun(evil_experiment, evil_name);
  ASSERT_FALSE(run.empty());
  pb::LogParamsRequest evil_params;
  evil_params.set_run_id(run);
  const std::map<std::string, std::string> kv = {
      {"k' OR '1'='1", "v'); UPDATE params SET value='pwned'; --"},
      {"lr", "'; DROP TABLE metric_points; --"}};
  for (const auto& [k, v] : kv) (*evil_params.mutable_params())[k] = v;
  ASSERT_TRUE(stub_->LogParams(Ctx().get(), evil_params, &lp_out).ok());
  pb::SetTagsRequest tags;
  tags.set_run_id(run);
  (*tags.mutable_tags())["eps2'; DELETE FROM tags; --"] = "1); DROP TABLE tags; --";
  pb::SetTagsResponse tags_out;
  ASSERT_TRUE(stub_->SetTags(Ctx().get(), tags, &tags_out).ok());

  // Stored verbatim.
  pb::GetParamsRequest gp;
  gp.set_run_id(run);
  pb::GetParamsResponse got;
  ASSERT_TRUE(stub_->GetParams(Ctx().get(), gp, &got).ok());
  EXPECT_EQ(got.params().size(), kv.size());
  for (const auto& [k, v] : kv) EXPECT_EQ(got.params().at(k), v);
  pb::GetRunRequest gr;
  gr.set_run_id(run);
  pb::Run rec;
  ASSERT_TRUE(stub_->GetRun(Ctx().get(), gr, &rec).ok());
  EXPECT_EQ(rec.name(), evil_name);
  EXPECT_EQ(rec.experiment_name(), evil_experiment);
  // Nothing else changed: the bystander run and its param are intact, every table still answers.
  gp.set_run_id(bystander);
  ASSERT_TRUE(stub_->GetParams(Ctx().get(), gp, &got).ok());
  ASSERT_EQ(got.params().size(), 1);
  EXPECT_EQ(got.params().at("lr"), "0.001");
  pb::ListRunsRequest lr;
  pb::ListRunsResponse runs;
  ASSERT_TRUE(stub_->ListRuns(Ctx().get(), lr, &runs).ok());
  EXPECT_EQ(runs.runs_size(), 2);
  pb::GetTagsRequest gt;
  gt.set_run_id(run);
  pb::GetTagsResponse got_tags;
  ASSERT_TRUE(stub_->GetTags(Ctx().get(), gt, &got_tags).ok());
  EXPECT_EQ(got_tags.tags().at("eps2'; DELETE FROM tags; --"), "1); DROP TABLE tags; --");
}

}  // namespace
}  // namespace cosafe::services
