// PolicyServerGrpcHost on a real loopback server over an inproc bus: the
// test plays the learner (PolicyUpdates, checkpoints from
// experiment::MakeTaskAlgorithm) and the env side (ObservationBatches in,
// NominalActionBatches out) and checks every RPC's effect on the data plane,
// every validation code with the field it names, health, deadlines, and the
// binary's --listen mode.
#include "services/policy_server/policy_server_grpc.h"

#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <future>
#include <limits>
#include <memory>
#include <optional>
#include <regex>
#include <string>
#include <thread>
#include <vector>

#include "gmock/gmock.h"
#include "grpcpp/generic/generic_stub.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "libs/experiment/algorithm_factory.h"
#include "libs/experiment/q_filter_spec.h"
#include "libs/experiment/spec_yaml.h"
#include "libs/nn/checkpoint.h"
#include "libs/transport/bus.h"
#include "services/common/grpc_server.h"
#include "services/common/policy_loader.h"

extern char** environ;

namespace cosafe::services {
namespace {

using ::testing::HasSubstr;
namespace ev1 = ::cosafe::experiment::v1;
namespace pv1 = ::cosafe::policy::v1;

constexpr int kObsDim = 3;  // the double integrator's observation
constexpr uint64_t kSeed = 5;

ev1::ExperimentSpec SmallSpec(int width = 16) {
  ev1::ExperimentSpec spec;
  spec.set_name("small-sac");
  spec.mutable_environment()->mutable_double_integrator();
  ev1::Algorithm* a = spec.mutable_algorithm();
  a->set_kind(ev1::ALGORITHM_KIND_SAC);
  a->mutable_sac()->set_buffer_size(100);
  a->mutable_sac()->add_net_arch(width);
  a->mutable_sac()->add_net_arch(width);
  return spec;
}

pv1::PolicyServerConfig Config(const std::string& run_id) {
  pv1::PolicyServerConfig c;
  c.set_run_id(run_id);
  *c.mutable_algorithm() = SmallSpec().algorithm();
  *c.mutable_environment() = SmallSpec().environment();
  c.set_seed(kSeed);
  c.set_deterministic(true);
  return c;
}

// Framed checkpoint bytes of a task algorithm of `spec` built with `seed`
// (different seeds: different weights).
std::string CheckpointBytes(uint64_t seed, const ev1::ExperimentSpec& spec = SmallSpec()) {
  auto algo = experiment::MakeTaskAlgorithm(spec, seed);
  EXPECT_TRUE(algo.ok()) << algo.status();
  nn::ckpt_pb::Checkpoint ckpt = nn::NewCheckpoint((*algo)->name(), 0);
  EXPECT_TRUE((*algo)->SaveCheckpoint(&ckpt).ok());
  return nn::EncodeCheckpoint(ckpt);
}

// Deterministic actions of the weights in `bytes`, loaded into a fresh
// algorithm outside the server.
Eigen::MatrixXd ReferenceAct(const std::string& bytes, const Eigen::MatrixXd& obs) {
  auto ckpt = nn::DecodeCheckpoint(bytes);
  EXPECT_TRUE(ckpt.ok()) << ckpt.status();
  auto fresh = experiment::MakeTaskAlgorithm(SmallSpec(), 999);
  EXPECT_TRUE(fresh.ok());
  EXPECT_TRUE((*fresh)->LoadCheckpoint(*ckpt).ok());
  Eigen::MatrixXd a;
  EXPECT_TRUE((*fresh)->Act(obs, true, &a).ok());
  return a.cwiseMax(-2.0).cwiseMin(2.0);  // the double integrator's |a| <= 2
}

Eigen::MatrixXd RandomObs(int n, uint64_t seed) {
  core::RandomStream rng(seed);
  Eigen::MatrixXd o(kObsDim, n);
  for (Eigen::Index i = 0; i < o.size(); ++i) o.data()[i] = rng.Uniform(-1.5, 1.5);
  return o;
}

transport::PolicyUpdate Update(const std::string& run_id, uint64_t version,
                               const std::string& bytes) {
  transport::PolicyUpdate u;
  u.run_id = run_id;
  u.policy = "task";
  u.version = version;
  u.format = kCheckpointFormat;
  u.checkpoint.assign(bytes.begin(), bytes.end());
  return u;
}

class PolicyServerGrpcTest : public ::testing::Test {
 protected:
  void SetUp() override {
    static int domain = 7400;
    transport::BusOptions bo;
    bo.domain_id = ++domain;
    bus_ = std::move(transport::CreateBus("inproc", bo)).value();
    auto host = PolicyServerGrpcHost::Start(bus_.get(), "127.0.0.1:0");
    ASSERT_TRUE(host.ok()) << host.status();
    host_ = std::move(*host);
    ASSERT_GT(host_->port(), 0);
    stub_ =
        pv1::PolicyServer::NewStub(MakeServiceChannel(absl::StrCat("127.0.0.1:", host_->port())));
    obs_pub_ = std::move(bus_->CreatePublisher<transport::ObservationBatch>(
                             transport::kObservationTopic, "batch"))
                   .value();
    updates_ = std::move(bus_->CreatePublisher<transport::PolicyUpdate>(
                             transport::kPolicyUpdateTopic, "policy"))
                   .value();
    answers_ = std::move(bus_->CreateSubscriber<transport::NominalActionBatch>(
                             transport::kNominalActionTopic, "command"))
                   .value();
  }
  void TearDown() override {
    if (host_ != nullptr) host_->Shutdown();
  }

  grpc::Status Configure(const pv1::PolicyServerConfig& config,
                         pv1::ConfigureResponse* response = nullptr) {
    pv1::ConfigureRequest request;
    *request.mutable_config() = config;
    pv1::ConfigureResponse ignored;
    return stub_->Configure(ContextWithDeadline(20000).get(), request,
                            response != nullptr ? response : &ignored);
  }
  grpc::Status Load(const std::string& run_id, const std::string& policy, const std::string& bytes,
                    uint64_t version, uint64_t* now = nullptr) {
    pv1::LoadCheckpointRequest request;
    request.set_run_id(run_id);
    request.set_policy(policy);
    request.set_checkpoint(bytes);
    request.set_version(version);
    pv1::LoadCheckpointResponse response;
    grpc::Status s = stub_->LoadCheckpoint(ContextWithDeadline(20000).get(), request, &response);
    if (now != nullptr) *now = response.version();
    return s;
  }
  pv1::PolicyServerStats Stats(const std::string& run_id, grpc::Status* status = nullptr) {
    pv1::GetStatsRequest request;
    request.set_run_id(run_id);
    pv1::PolicyServerStats stats;
    grpc::Status s = stub_->GetStats(ContextWithDeadline(5000).get(), request, &stats);
    if (status != nullptr) *status = s;
    EXPECT_TRUE(status != nullptr || s.ok()) << s.error_message();
    return stats;
  }
  grpc::Status Infer(const pv1::InferRequest& request, pv1::InferResponse* response) {
    return stub_->Infer(ContextWithDeadline(20000).get(), request, response);
  }
  // Polls GetStats until the task policy's version is `version`.
  bool WaitForVersion(const std::string& run_id, uint64_t version) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    while (std::chrono::steady_clock::now() < end) {
      const pv1::PolicyServerStats s = Stats(run_id);
      const auto it = s.policy_versions().find("task");
      if (it != s.policy_versions().end() && it->second == version) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return false;
  }
  void PublishObs(const std::string& run_id, uint64_t step, const Eigen::MatrixXd& obs) {
    auto b = std::make_shared<transport::ObservationBatch>();
    b->run_id = run_id;
    b->env_id = 1;
    b->step = step;
    b->timestamp_ns = 100 + static_cast<int64_t>(step);
    b->obs = obs;
    b->episode_start.assign(static_cast<size_t>(obs.cols()), step == 0 ? 1 : 0);
    ASSERT_TRUE(obs_pub_->Publish(*b).ok());
  }
  std::optional<transport::NominalActionBatch> NextAnswer(absl::Duration timeout) {
    return answers_->Take(timeout);
  }

  std::unique_ptr<transport::Bus> bus_;
  std::unique_ptr<PolicyServerGrpcHost> host_;
  std::unique_ptr<pv1::PolicyServer::Stub> stub_;
  std::unique_ptr<transport::Publisher<transport::ObservationBatch>> obs_pub_;
  std::unique_ptr<transport::Publisher<transport::PolicyUpdate>> updates_;
  std::unique_ptr<transport::Subscriber<transport::NominalActionBatch>> answers_;
};

TEST_F(PolicyServerGrpcTest, ConfigureLoadsAnUpdatePublishedBeforeItAndAnswersWithIt) {
  const std::string bytes = CheckpointBytes(11);
  ASSERT_TRUE(updates_->Publish(Update("run-a", 3, bytes)).ok());
  pv1::ConfigureResponse configured;
  const grpc::Status s = Configure(Config("run-a"), &configured);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(configured.obs_dim(), kObsDim);
  EXPECT_EQ(configured.act_dim(), 1);
  ASSERT_TRUE(WaitForVersion("run-a", 3));
  EXPECT_EQ(Stats("run-a").swaps(), 1);

  const Eigen::MatrixXd obs = RandomObs(3, 1);
  PublishObs("run-a", 0, obs);
  auto answer = NextAnswer(absl::Seconds(10));
  ASSERT_TRUE(answer.has_value());
  EXPECT_EQ(answer->run_id, "run-a");
  EXPECT_EQ(answer->policy_version, 3u);
  const Eigen::MatrixXd expected = ReferenceAct(bytes, obs);
  ASSERT_EQ(answer->action.rows(), 1);
  ASSERT_EQ(answer->action.cols(), 3);
  EXPECT_LT((answer->action - expected).cwiseAbs().maxCoeff(), 1e-12);
  // A checkpoint of other weights does not give these actions.
  EXPECT_GT((ReferenceAct(CheckpointBytes(12), obs) - expected).cwiseAbs().maxCoeff(), 1e-6);

  // The latency is recorded just after the publish.
  pv1::PolicyServerStats stats = Stats("run-a");
  for (int i = 0; i < 500 && stats.latency_p50_us() == 0.0; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
    stats = Stats("run-a");
  }
  EXPECT_EQ(stats.run_id(), "run-a");
  EXPECT_EQ(stats.answered_batches(), 1);
  EXPECT_EQ(stats.answered_instances(), 3);
  EXPECT_GT(stats.latency_p50_us(), 0.0);
  EXPECT_GE(stats.latency_p99_us(), stats.latency_p50_us());

  pv1::InferRequest infer;
  infer.set_run_id("run-a");
  infer.set_obs_dim(kObsDim);
  infer.set_num_envs(3);
  for (Eigen::Index i = 0; i < obs.size(); ++i) infer.add_observations(obs.data()[i]);
  pv1::InferResponse inferred;
  const grpc::Status is = Infer(infer, &inferred);
  ASSERT_TRUE(is.ok()) << is.error_message();
  EXPECT_EQ(inferred.act_dim(), 1);
  EXPECT_EQ(inferred.num_envs(), 3);
  EXPECT_EQ(inferred.policy_version(), 3u);
  ASSERT_EQ(inferred.actions_size(), 3);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(inferred.actions(i), expected(0, i), 1e-12);
  EXPECT_EQ(Stats("run-a").answered_batches(), 1);  // Infer is not an answered batch
}

TEST_F(PolicyServerGrpcTest, ReleaseStopsTheRunsServerAndIsIdempotent) {
  pv1::ConfigureResponse configured;
  ASSERT_TRUE(Configure(Config("run-r"), &configured).ok());
  pv1::ReleaseRequest request;
  request.set_run_id("run-r");
  pv1::ReleaseResponse response;
  ASSERT_TRUE(stub_->Release(ContextWithDeadline(5000).get(), request, &response).ok());
  EXPECT_TRUE(response.released());
  grpc::Status status;
  (void)Stats("run-r", &status);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND);
  // Nothing answers the run's observations any more.
  PublishObs("run-r", 0, RandomObs(3, 1));
  EXPECT_FALSE(NextAnswer(absl::Milliseconds(300)).has_value());
  ASSERT_TRUE(stub_->Release(ContextWithDeadline(5000).get(), request, &response).ok());
  EXPECT_FALSE(response.released());
  request.clear_run_id();
  EXPECT_EQ(stub_->Release(ContextWithDeadline(5000).get(), request, &response).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
}

TEST_F(PolicyServerGrpcTest, LoadCheckpointSwapsWeightsAndChecksVersionsFramesAndShapes) {
  ASSERT_TRUE(Configure(Config("run-l")).ok());
  const std::string bytes = CheckpointBytes(21);
  uint64_t now = 0;
  grpc::Status s = Load("run-l", "task", bytes, 0, &now);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(now, 1u);
  s = Load("run-l", "task", CheckpointBytes(22), 5, &now);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(now, 5u);

  s = Load("run-l", "task", bytes, 5);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_THAT(s.error_message(), HasSubstr("LoadCheckpointRequest.version"));
  s = Load("run-l", "task", bytes, 2);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::FAILED_PRECONDITION);

  std::string corrupt = bytes;
  corrupt[corrupt.size() / 2] = static_cast<char>(corrupt[corrupt.size() / 2] ^ 0x5a);
  s = Load("run-l", "task", corrupt, 0);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::DATA_LOSS) << s.error_message();
  EXPECT_THAT(s.error_message(), HasSubstr("LoadCheckpointRequest.checkpoint"));
  s = Load("run-l", "task", bytes.substr(0, bytes.size() - 10), 0);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::DATA_LOSS) << s.error_message();

  s = Load("run-l", "task", CheckpointBytes(23, SmallSpec(8)), 0);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << s.error_message();
  EXPECT_THAT(s.error_message(), HasSubstr("LoadCheckpointRequest.checkpoint"));
  s = Load("run-l", "task", "", 0);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("LoadCheckpointRequest.checkpoint"));
  s = Load("run-l", "", bytes, 0);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("LoadCheckpointRequest.policy"));
  s = Load("run-l", "safety", bytes, 0);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_THAT(s.error_message(), HasSubstr("LoadCheckpointRequest.policy"));
  s = Load("nope", "task", bytes, 0);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_THAT(s.error_message(), HasSubstr("LoadCheckpointRequest.run_id"));
  s = Load("", "task", bytes, 0);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("LoadCheckpointRequest.run_id"));

  pv1::PolicyServerStats stats = Stats("run-l");
  EXPECT_EQ(stats.policy_versions().at("task"), 5u);
  EXPECT_EQ(stats.swaps(), 2);
  EXPECT_EQ(stats.rejected_updates(), 0);

  // A PolicyUpdate older than the loaded checkpoint is refused; a newer one swaps.
  ASSERT_TRUE(updates_->Publish(Update("run-l", 4, bytes)).ok());
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (Stats("run-l").rejected_updates() < 1 && std::chrono::steady_clock::now() < end) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  stats = Stats("run-l");
  EXPECT_EQ(stats.rejected_updates(), 1);
  EXPECT_EQ(stats.policy_versions().at("task"), 5u);
  ASSERT_TRUE(updates_->Publish(Update("run-l", 6, bytes)).ok());
  ASSERT_TRUE(WaitForVersion("run-l", 6));

  // The data plane answers with the newest weights.
  const Eigen::MatrixXd obs = RandomObs(2, 7);
  PublishObs("run-l", 0, obs);
  auto answer = NextAnswer(absl::Seconds(10));
  ASSERT_TRUE(answer.has_value());
  EXPECT_EQ(answer->policy_version, 6u);
  EXPECT_LT((answer->action - ReferenceAct(bytes, obs)).cwiseAbs().maxCoeff(), 1e-12);
}

TEST_F(PolicyServerGrpcTest, ConfigureAgainReplacesTheRunsServer) {
  ASSERT_TRUE(Configure(Config("run-r")).ok());
  ASSERT_TRUE(Load("run-r", "task", CheckpointBytes(31), 4).ok());
  EXPECT_EQ(Stats("run-r").policy_versions().at("task"), 4u);
  ASSERT_TRUE(Configure(Config("run-r")).ok());
  pv1::PolicyServerStats stats = Stats("run-r");
  EXPECT_EQ(stats.policy_versions().at("task"), 0u);  // a fresh server: no weights yet
  EXPECT_EQ(stats.swaps(), 0);

  // Only the new server answers (one answer per batch).
  const std::string bytes = CheckpointBytes(32);
  uint64_t now = 0;
  ASSERT_TRUE(Load("run-r", "task", bytes, 0, &now).ok());
  EXPECT_EQ(now, 1u);
  const Eigen::MatrixXd obs = RandomObs(1, 3);
  PublishObs("run-r", 0, obs);
  auto answer = NextAnswer(absl::Seconds(10));
  ASSERT_TRUE(answer.has_value());
  EXPECT_EQ(answer->policy_version, 1u);
  EXPECT_LT((answer->action - ReferenceAct(bytes, obs)).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_FALSE(NextAnswer(absl::Milliseconds(300)).has_value());
  EXPECT_EQ(Stats("run-r").answered_batches(), 1);
}

TEST_F(PolicyServerGrpcTest, ConfigureWithSpecAndItsValidation) {
  pv1::PolicyServerConfig c;
  c.set_run_id("run-s");
  *c.mutable_spec() = SmallSpec();
  pv1::ConfigureResponse r;
  grpc::Status s = Configure(c, &r);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(r.obs_dim(), kObsDim);
  EXPECT_TRUE(Load("run-s", "task", CheckpointBytes(41), 0).ok());

  c.mutable_algorithm()->set_kind(ev1::ALGORITHM_KIND_PPO);
  s = Configure(c);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("PolicyServerConfig.algorithm"));

  pv1::ConfigureRequest empty;
  pv1::ConfigureResponse ignored;
  s = stub_->Configure(ContextWithDeadline(5000).get(), empty, &ignored);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("ConfigureRequest.config"));

  pv1::PolicyServerConfig bad = Config("");
  s = Configure(bad);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("PolicyServerConfig.run_id"));
  bad = Config("run-b");
  bad.set_secondary_policy("safety");  // the task factory has no "safety"
  s = Configure(bad);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("PolicyServerConfig.secondary_policy"));
  bad = Config("run-b");
  bad.set_secondary_policy("safety");
  bad.set_secondary_episode_probability(std::numeric_limits<double>::infinity());
  s = Configure(bad);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("PolicyServerConfig.secondary_episode_probability"));
  grpc::Status st;
  Stats("run-b", &st);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::NOT_FOUND);  // nothing was configured
  EXPECT_THAT(st.error_message(), HasSubstr("GetStatsRequest.run_id"));
  Stats("", &st);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
}

// The Q-filter recipe's spec (examples/quickstart.yaml) builds "task" and
// "safety" as the embedded cluster does; each takes its own checkpoint.
TEST_F(PolicyServerGrpcTest, QFilterSpecServesTaskAndSafety) {
  auto loaded =
      experiment::LoadSpecFile(std::string(COSAFE_SOURCE_DIR) + "/examples/quickstart.yaml");
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  pv1::PolicyServerConfig c;
  c.set_run_id("run-q");
  *c.mutable_spec() = loaded->spec;
  c.set_secondary_policy("safety");
  c.set_secondary_episode_probability(0.5);
  c.set_seed(kSeed);
  const auto start = std::chrono::steady_clock::now();
  grpc::Status s = Configure(c);
  ASSERT_TRUE(s.ok()) << s.error_message();
  std::printf("Configure (Q-filter recipe): %.1f ms\n",
              std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
                  .count());
  pv1::PolicyServerStats stats = Stats("run-q");
  EXPECT_EQ(stats.policy_versions().at("task"), 0u);
  EXPECT_EQ(stats.policy_versions().at("safety"), 0u);

  auto recipe = experiment::ToQFilterRecipeOptions(loaded->spec, 77);
  ASSERT_TRUE(recipe.ok()) << recipe.status();
  auto safety = experiment::MakeQFilterPolicyFactory(*recipe)("safety");
  ASSERT_TRUE(safety.ok()) << safety.status();
  nn::ckpt_pb::Checkpoint ckpt = nn::NewCheckpoint((*safety)->name(), 0);
  ASSERT_TRUE((*safety)->SaveCheckpoint(&ckpt).ok());
  uint64_t now = 0;
  s = Load("run-q", "safety", nn::EncodeCheckpoint(ckpt), 0, &now);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(now, 1u);
  stats = Stats("run-q");
  EXPECT_EQ(stats.policy_versions().at("safety"), 1u);
  EXPECT_EQ(stats.policy_versions().at("task"), 0u);

  pv1::InferRequest infer;
  infer.set_run_id("run-q");
  infer.set_policy("safety");
  infer.set_obs_dim(kObsDim);
  infer.set_num_envs(1);
  for (double v : {0.5, -0.2, 0.1}) infer.add_observations(v);
  pv1::InferResponse response;
  s = Infer(infer, &response);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(response.policy_version(), 1u);
  infer.clear_policy();  // the primary ("task") has no weights yet
  EXPECT_EQ(Infer(infer, &response).error_code(), grpc::StatusCode::FAILED_PRECONDITION);
}

TEST_F(PolicyServerGrpcTest, InferValidatesSizesAndValues) {
  ASSERT_TRUE(Configure(Config("run-i")).ok());
  pv1::InferRequest good;
  good.set_run_id("run-i");
  good.set_obs_dim(kObsDim);
  good.set_num_envs(2);
  for (double v : {0.1, 0.2, -0.3, 0.4, 0.0, -0.5}) good.add_observations(v);
  pv1::InferResponse response;
  grpc::Status s = Infer(good, &response);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << s.error_message();

  const std::string bytes = CheckpointBytes(51);
  ASSERT_TRUE(Load("run-i", "task", bytes, 0).ok());
  s = Infer(good, &response);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(response.policy_version(), 1u);
  // A sample (deterministic = false) stays inside the action box and differs
  // from the mode for some instance.
  pv1::InferRequest sampled = good;
  sampled.set_deterministic(false);
  pv1::InferResponse sample;
  ASSERT_TRUE(Infer(sampled, &sample).ok());
  ASSERT_EQ(sample.actions_size(), 2);
  bool differs = false;
  for (int i = 0; i < 2; ++i) {
    EXPECT_LE(std::abs(sample.actions(i)), 2.0);
    differs = differs || std::abs(sample.actions(i) - response.actions(i)) > 1e-9;
  }
  EXPECT_TRUE(differs);

  struct Case {
    std::string field;
    grpc::StatusCode code;
    void (*mutate)(pv1::InferRequest*);
  };
  const Case cases[] = {
      {"InferRequest.observations[3]", grpc::StatusCode::INVALID_ARGUMENT,
       [](pv1::InferRequest* r) { r->set_observations(3, std::nan("")); }},
      {"InferRequest.observations[0]", grpc::StatusCode::INVALID_ARGUMENT,
       [](pv1::InferRequest* r) {
         r->set_observations(0, std::numeric_limits<double>::infinity());
       }},
      {"InferRequest.observations", grpc::StatusCode::INVALID_ARGUMENT,
       [](pv1::InferRequest* r) { r->add_observations(1.0); }},
      {"InferRequest.obs_dim", grpc::StatusCode::INVALID_ARGUMENT,
       [](pv1::InferRequest* r) {
         r->set_obs_dim(2);
         r->set_num_envs(3);
       }},
      {"InferRequest.num_envs", grpc::StatusCode::INVALID_ARGUMENT,
       [](pv1::InferRequest* r) { r->set_num_envs(0); }},
      {"InferRequest.num_envs", grpc::StatusCode::INVALID_ARGUMENT,
       [](pv1::InferRequest* r) { r->set_num_envs(1025); }},
      {"InferRequest.run_id", grpc::StatusCode::NOT_FOUND,
       [](pv1::InferRequest* r) { r->set_run_id("nope"); }},
      {"InferRequest.run_id", grpc::StatusCode::INVALID_ARGUMENT,
       [](pv1::InferRequest* r) { r->clear_run_id(); }},
      {"InferRequest.policy", grpc::StatusCode::NOT_FOUND,
       [](pv1::InferRequest* r) { r->set_policy("safety"); }},
  };
  for (const Case& k : cases) {
    pv1::InferRequest r = good;
    k.mutate(&r);
    s = Infer(r, &response);
    EXPECT_EQ(s.error_code(), k.code) << k.field << ": " << s.error_message();
    EXPECT_THAT(s.error_message(), HasSubstr(k.field));
  }
  EXPECT_EQ(Stats("run-i").answered_batches(), 0);
}

// grpc.health.v1.Health/Check by raw bytes (Debian ships no health.proto).
TEST_F(PolicyServerGrpcTest, HealthIsServingForTheServiceName) {
  const std::string name = "cosafe.policy.v1.PolicyServer";
  const std::string request = std::string("\x0a", 1) + static_cast<char>(name.size()) + name;
  grpc::GenericStub stub(MakeServiceChannel(absl::StrCat("127.0.0.1:", host_->port())));
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  grpc::Slice slice(request);
  const grpc::ByteBuffer request_buffer(&slice, 1);
  grpc::ByteBuffer reply;
  std::promise<grpc::Status> done;
  stub.UnaryCall(&context, "/grpc.health.v1.Health/Check", grpc::StubOptions(), &request_buffer,
                 &reply, [&done](grpc::Status status) { done.set_value(std::move(status)); });
  const grpc::Status status = done.get_future().get();
  ASSERT_TRUE(status.ok()) << status.error_message();
  std::vector<grpc::Slice> slices;
  ASSERT_TRUE(reply.Dump(&slices).ok());
  std::string bytes;
  for (const grpc::Slice& s : slices)
    bytes.append(reinterpret_cast<const char*>(s.begin()), s.size());
  EXPECT_EQ(bytes, std::string("\x08\x01", 2));  // status: SERVING
}

TEST(PolicyServerGrpcClient, DeadPortIsUnavailableQuickly) {
  transport::BusOptions bo;
  bo.domain_id = 7399;
  auto bus = std::move(transport::CreateBus("inproc", bo)).value();
  auto host = PolicyServerGrpcHost::Start(bus.get(), "127.0.0.1:0");
  ASSERT_TRUE(host.ok()) << host.status();
  const int port = (*host)->port();
  (*host)->Shutdown();
  host->reset();
  auto stub = pv1::PolicyServer::NewStub(MakeServiceChannel(absl::StrCat("127.0.0.1:", port)));
  pv1::GetStatsRequest request;
  request.set_run_id("r");
  pv1::PolicyServerStats stats;
  const auto start = std::chrono::steady_clock::now();
  const grpc::Status s = stub->GetStats(ContextWithDeadline(500).get(), request, &stats);
  const auto took = std::chrono::steady_clock::now() - start;
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAVAILABLE) << s.error_message();
  EXPECT_LT(took, std::chrono::milliseconds(1500));
}

#ifdef COSAFE_POLICY_SERVER_BIN
// Reads `fd` until `needle` appears or `timeout_ms` pass.
std::string ReadUntil(int fd, const std::string& needle, int timeout_ms) {
  std::string out;
  const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
  char buf[4096];
  while (out.find(needle) == std::string::npos) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
                          end - std::chrono::steady_clock::now())
                          .count();
    if (left <= 0) break;
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, static_cast<int>(left)) <= 0) break;
    const ssize_t n = read(fd, buf, sizeof(buf));
    if (n <= 0) break;
    out.append(buf, static_cast<size_t>(n));
  }
  return out;
}

TEST(PolicyServerBinary, ListenModeServesAndStopsOnSigterm) {
  int fds[2];
  ASSERT_EQ(pipe(fds), 0);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, fds[1], 1);
  posix_spawn_file_actions_adddup2(&actions, fds[1], 2);
  posix_spawn_file_actions_addclose(&actions, fds[0]);
  std::vector<std::string> args = {
      COSAFE_POLICY_SERVER_BIN, "--listen", "127.0.0.1:0", "--log-level", "warn", "--domain", "77"};
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid = -1;
  ASSERT_EQ(posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ), 0);
  posix_spawn_file_actions_destroy(&actions);
  close(fds[1]);
  const std::string out = ReadUntil(fds[0], "runs are configured", 10000);
  std::smatch m;
  const std::regex re("listening on 127\\.0\\.0\\.1:([0-9]+)");
  ASSERT_TRUE(std::regex_search(out, m, re)) << out;
  const std::string address = "127.0.0.1:" + m[1].str();

  auto stub = pv1::PolicyServer::NewStub(MakeServiceChannel(address));
  pv1::ConfigureRequest request;
  *request.mutable_config() = Config("bin-run");
  pv1::ConfigureResponse response;
  grpc::Status s = stub->Configure(ContextWithDeadline(20000).get(), request, &response);
  EXPECT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(response.obs_dim(), kObsDim);
  pv1::GetStatsRequest stats_request;
  stats_request.set_run_id("bin-run");
  pv1::PolicyServerStats stats;
  s = stub->GetStats(ContextWithDeadline(5000).get(), stats_request, &stats);
  EXPECT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(stats.run_id(), "bin-run");

  ASSERT_EQ(kill(pid, SIGTERM), 0);
  int status = 0;
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  pid_t done = 0;
  while ((done = waitpid(pid, &status, WNOHANG)) == 0 && std::chrono::steady_clock::now() < end) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  if (done != pid) {
    kill(pid, SIGKILL);
    waitpid(pid, &status, 0);
    FAIL() << "no exit after SIGTERM";
  }
  close(fds[0]);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
}
#endif

}  // namespace
}  // namespace cosafe::services
