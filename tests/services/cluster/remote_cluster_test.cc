// RemoteClusterControl against the real service hosts (EnvSim, PolicyServer,
// SafetyFilter gRPC hosts on 127.0.0.1:0 over one inproc bus): a run is
// configured and steps (policy server in random warm-up, filter none), its
// stats come back, a policy server that lost the run (as after a restart)
// is configured again by the watchdog, and StopRun releases every service
// so that none of them knows the run any more. Also the option checks and
// ResolveAll.
#include "services/cluster/remote_cluster.h"

#include <atomic>
#include <chrono>
#include <thread>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/experiment/spec_yaml.h"
#include "libs/transport/bus.h"
#include "services/common/grpc_server.h"
#include "services/env_sim/env_sim_grpc.h"
#include "services/policy_server/policy_server_grpc.h"
#include "services/safety_filter/safety_filter_grpc.h"

namespace cosafe::services {
namespace {

using ::testing::HasSubstr;

template <typename Pred>
bool WaitFor(Pred pred, int ms = 5000) {
  const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(ms);
  while (std::chrono::steady_clock::now() < until) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return pred();
}

TEST(RemoteClusterOptionsTest, EveryAddressIsCheckedNamingTheField) {
  RemoteClusterOptions o;
  o.policy_server = "127.0.0.1:1";
  o.safety_filter = "127.0.0.1:2";
  o.env_sims = {"127.0.0.1:3"};
  EXPECT_TRUE(ValidateRemoteClusterOptions(o).ok());
  RemoteClusterOptions bad = o;
  bad.policy_server.clear();
  EXPECT_THAT(std::string(ValidateRemoteClusterOptions(bad).message()),
              HasSubstr("policy_server"));
  bad = o;
  bad.env_sims = {"127.0.0.1:3", "127.0.0.1:99999"};
  const absl::Status port = ValidateRemoteClusterOptions(bad);
  EXPECT_TRUE(absl::IsInvalidArgument(port));
  EXPECT_THAT(std::string(port.message()), HasSubstr("env_sims[1]"));
  bad.env_sims = {"127.0.0.1:0"};
  EXPECT_FALSE(ValidateRemoteClusterOptions(bad).ok());
  bad.env_sims = {"no-port"};
  EXPECT_FALSE(ValidateRemoteClusterOptions(bad).ok());
  bad.env_sims.clear();
  EXPECT_FALSE(ValidateRemoteClusterOptions(bad).ok());
  bad = o;
  bad.watchdog_period_ms = 1;
  EXPECT_FALSE(ValidateRemoteClusterOptions(bad).ok());
}

TEST(ResolveAllTest, LiteralsResolveToThemselvesAndNamesToIpv4Only) {
  auto literal = ResolveAll("127.0.0.1:5");
  ASSERT_TRUE(literal.ok()) << literal.status();
  EXPECT_EQ(*literal, std::vector<std::string>{"127.0.0.1:5"});
  auto local = ResolveAll("localhost:7");
  ASSERT_TRUE(local.ok()) << local.status();
  EXPECT_THAT(*local, ::testing::Contains("127.0.0.1:7"));
  for (const std::string& a : *local) EXPECT_EQ(a.find('['), std::string::npos) << a;
  EXPECT_TRUE(absl::IsNotFound(ResolveAll("no-such-host.invalid:1").status()));
  EXPECT_TRUE(absl::IsInvalidArgument(ResolveAll("127.0.0.1").status()));
}

class RemoteClusterTest : public ::testing::Test {
 protected:
  void SetUp() override {
    transport::BusOptions bo;
    bo.domain_id = 4711;
    bus_ = std::move(transport::CreateBus("inproc", bo)).value();
    env_ = std::move(EnvSimGrpcHost::Start(bus_.get(), "127.0.0.1:0")).value();
    policy_ = std::move(PolicyServerGrpcHost::Start(bus_.get(), "127.0.0.1:0")).value();
    filter_ = std::move(SafetyFilterGrpcHost::Start(bus_.get(), "127.0.0.1:0")).value();
    RemoteClusterOptions o;
    o.policy_server = "127.0.0.1:" + std::to_string(policy_->port());
    o.safety_filter = "127.0.0.1:" + std::to_string(filter_->port());
    o.env_sims = {"127.0.0.1:" + std::to_string(env_->port())};
    o.watchdog_period_ms = 50;
    cluster_ = std::move(RemoteClusterControl::Create(o)).value();
    policy_stub_ = ::cosafe::policy::v1::PolicyServer::NewStub(MakeServiceChannel(o.policy_server));
    env_stub_ = ::cosafe::envsim::v1::EnvSim::NewStub(MakeServiceChannel(o.env_sims[0]));
    filter_stub_ =
        ::cosafe::safetyfilter::v1::SafetyFilter::NewStub(MakeServiceChannel(o.safety_filter));
    experiment::LoadOptions load;
    load.variant = "quick";
    spec_ = std::move(experiment::LoadSpecFile(std::string(COSAFE_SOURCE_DIR) +
                                                   "/examples/quickstart.yaml",
                                               load))
                .value()
                .spec;
  }
  void TearDown() override {
    cluster_.reset();
    env_->Shutdown();
    policy_->Shutdown();
    filter_->Shutdown();
    bus_->Stop();
  }
  grpc::StatusCode PolicyStats(const std::string& run) {
    ::cosafe::policy::v1::GetStatsRequest r;
    r.set_run_id(run);
    ::cosafe::policy::v1::PolicyServerStats out;
    return policy_stub_->GetStats(ContextWithDeadline(2000).get(), r, &out).error_code();
  }
  grpc::StatusCode FilterStats(const std::string& run) {
    ::cosafe::safetyfilter::v1::GetStatsRequest r;
    r.set_run_id(run);
    ::cosafe::safetyfilter::v1::SafetyFilterStats out;
    return filter_stub_->GetStats(ContextWithDeadline(2000).get(), r, &out).error_code();
  }
  grpc::StatusCode EnvStats(const std::string& run) {
    ::cosafe::envsim::v1::GetStatsRequest r;
    r.set_run_id(run);
    ::cosafe::envsim::v1::EnvSimStats out;
    return env_stub_->GetStats(ContextWithDeadline(2000).get(), r, &out).error_code();
  }

  std::unique_ptr<transport::Bus> bus_;
  std::unique_ptr<EnvSimGrpcHost> env_;
  std::unique_ptr<PolicyServerGrpcHost> policy_;
  std::unique_ptr<SafetyFilterGrpcHost> filter_;
  std::unique_ptr<RemoteClusterControl> cluster_;
  std::unique_ptr<::cosafe::policy::v1::PolicyServer::Stub> policy_stub_;
  std::unique_ptr<::cosafe::envsim::v1::EnvSim::Stub> env_stub_;
  std::unique_ptr<::cosafe::safetyfilter::v1::SafetyFilter::Stub> filter_stub_;
  ::cosafe::experiment::v1::ExperimentSpec spec_;
};

TEST_F(RemoteClusterTest, RunStepsIsRepairedAfterARestartAndIsReleasedEverywhere) {
  ASSERT_TRUE(cluster_->WaitUntilReachable(5000).ok());
  ASSERT_EQ(cluster_->EnvSimCount(), 1);
  const std::string run = "remote-run";
  // The learner's side of the Transition topic (env-sim waits for it).
  transport::SubscriberOptions only_run;
  only_run.run_id_filter = run;
  std::atomic<int64_t> taken{0};
  auto transitions = std::move(bus_->CreateCallbackSubscriber<transport::TransitionBatch>(
                                   transport::kTransitionTopic, "batch",
                                   transport::Callback<transport::TransitionBatch>(
                                       [&](const transport::TransitionBatch&) { ++taken; }),
                                   only_run))
                         .value();
  PolicyRunConfig policy;
  policy.run_id = run;
  policy.spec = spec_;
  policy.seed = 1;
  policy.random_steps = 1'000'000;  // answers without weights
  ASSERT_TRUE(cluster_->StartPolicyServer(policy).ok());
  SafetyFilterRunConfig filter;
  filter.run_id = run;
  filter.spec = spec_;
  ASSERT_TRUE(cluster_->StartSafetyFilter(filter).ok());
  EnvSimRunConfig env;
  env.run_id = run;
  env.spec = spec_;
  env.num_envs = 2;
  env.max_transitions = 1'000'000;
  ASSERT_TRUE(cluster_->StartEnvSim(env).ok());
  ASSERT_TRUE(WaitFor([&] { return taken.load() > 0; }, 10000));
  ASSERT_TRUE(WaitFor([&] { return cluster_->Stats(run).env_vector_steps > 5; }));
  const RunServiceStats stats = cluster_->Stats(run);
  EXPECT_GT(stats.policy_answered, 0u);
  EXPECT_GT(stats.filter_decisions, 0u);

  // The policy server forgets the run (as a restarted process would): the
  // watchdog configures it again and the loop keeps stepping.
  ::cosafe::policy::v1::ReleaseRequest release;
  release.set_run_id(run);
  ::cosafe::policy::v1::ReleaseResponse released;
  ASSERT_TRUE(policy_stub_->Release(ContextWithDeadline(2000).get(), release, &released).ok());
  ASSERT_TRUE(WaitFor([&] { return cluster_->reconfigures() >= 1; }));
  EXPECT_EQ(PolicyStats(run), grpc::StatusCode::OK);
  const uint64_t before = cluster_->Stats(run).env_vector_steps;
  EXPECT_TRUE(WaitFor([&] { return cluster_->Stats(run).env_vector_steps > before + 5; }));

  // StopRun releases everything, and nothing configures the run again.
  cluster_->StopRun(run);
  EXPECT_EQ(PolicyStats(run), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(FilterStats(run), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(EnvStats(run), grpc::StatusCode::NOT_FOUND);
  const int64_t reconfigures = cluster_->reconfigures();
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  EXPECT_EQ(cluster_->reconfigures(), reconfigures);
  EXPECT_EQ(PolicyStats(run), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(cluster_->Stats(run).env_vector_steps, 0u);
}

TEST_F(RemoteClusterTest, AnEnvIdWithoutAnEnvSimIsRefusedAndAFailedStartIsStillReleased) {
  ASSERT_EQ(cluster_->EnvSimCount(), 1);
  EnvSimRunConfig env;
  env.run_id = "no-learner";
  env.spec = spec_;
  env.env_id = 3;
  env.max_transitions = 10;
  EXPECT_TRUE(absl::IsInvalidArgument(cluster_->StartEnvSim(env)));
  // env_id 0 configures, but Start finds no learner subscribed (FailedPrecondition
  // after the match wait); StopRun still releases the configured sim.
  env.env_id = 0;
  const absl::Status started = cluster_->StartEnvSim(env);
  EXPECT_FALSE(started.ok());
  EXPECT_THAT(std::string(started.message()), HasSubstr("cosafe_transition"));
  EXPECT_EQ(EnvStats("no-learner"), grpc::StatusCode::OK);
  cluster_->StopRun("no-learner");
  EXPECT_EQ(EnvStats("no-learner"), grpc::StatusCode::NOT_FOUND);
}

}  // namespace
}  // namespace cosafe::services
