// The env-sim's gRPC host (services/env_sim/env_sim_grpc.h) on 127.0.0.1
// over an inproc bus: the test plays the policy/filter side itself
// (subscribes ObservationBatch, publishes ActionBatch) and checks every RPC
// against the data plane, the validation codes, health, a dead port, and
// the cosafe-env-sim binary in --listen mode.
#include "services/env_sim/env_sim_grpc.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <future>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "gmock/gmock.h"
#include "grpcpp/generic/generic_stub.h"
#include "gtest/gtest.h"
#include "libs/experiment/spec_convert.h"
#include "libs/sim/vec_env.h"
#include "libs/transport/bus.h"
#include "services/env_sim/env_sim_config.h"
#include "tests/proto/grpc_test_util.h"

extern char** environ;

namespace cosafe::services {
namespace {

namespace pb = ::cosafe::envsim::v1;
using ::testing::HasSubstr;
using transport::ActionBatch;
using transport::ObservationBatch;
using transport::TransitionBatch;

constexpr char kRun[] = "run-grpc";
constexpr int kEpisodeLength = 4;  // double integrator max_steps: truncations within the tests

pb::EnvSimConfig Config(int num_envs, uint64_t seed, int64_t max_steps, uint32_t env_id = 2) {
  pb::EnvSimConfig c;
  c.set_run_id(kRun);
  c.set_env_id(env_id);
  c.mutable_environment()->mutable_double_integrator()->set_max_steps(kEpisodeLength);
  c.set_num_envs(num_envs);
  c.set_seed(seed);
  c.set_max_steps(max_steps);
  return c;
}

bool SameBits(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  return a.rows() == b.rows() && a.cols() == b.cols() &&
         (a.size() == 0 || std::memcmp(a.data(), b.data(), sizeof(double) * a.size()) == 0);
}

std::unique_ptr<grpc::ClientContext> Context(int64_t ms = 10'000) {
  auto context = std::make_unique<grpc::ClientContext>();
  context->set_deadline(std::chrono::system_clock::now() + std::chrono::milliseconds(ms));
  return context;
}

// ---- EnvSimOptionsFromConfig ----------------------------------------------

TEST(EnvSimConfig, MapsEveryFieldAndAppliesTheDefaults) {
  pb::EnvSimConfig c;
  c.set_run_id("r1");
  c.set_env_id(5);
  c.mutable_environment()->mutable_double_integrator();
  c.set_seed(99);
  c.set_max_steps(300);
  absl::StatusOr<EnvSimOptions> o = EnvSimOptionsFromConfig(c);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->run_id, "r1");
  EXPECT_EQ(o->env_id, 5u);
  EXPECT_EQ(o->num_envs, 1);
  EXPECT_EQ(o->seed, 99u);
  EXPECT_EQ(o->max_transitions, 300);
  EXPECT_EQ(o->resend_interval, absl::Milliseconds(1000));
  ASSERT_TRUE(o->factory);

  c.set_num_envs(7);
  c.set_action_timeout_ms(25);
  o = EnvSimOptionsFromConfig(c);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->num_envs, 7);
  EXPECT_EQ(o->resend_interval, absl::Milliseconds(25));
}

TEST(EnvSimConfig, FactoryBuildsTheConfiguredEnvironmentLikeTheSpecConversion) {
  pb::EnvSimConfig c = Config(3, 11, 0);
  c.mutable_environment()->mutable_double_integrator()->set_max_acceleration(1.5);
  absl::StatusOr<EnvSimOptions> o = EnvSimOptionsFromConfig(c);
  ASSERT_TRUE(o.ok()) << o.status();
  auto ref_factory = experiment::MakeEnvFactory(c.environment());
  ASSERT_TRUE(ref_factory.ok());
  auto a = std::move(sim::VecEnv::Create(o->factory, {3, 11})).value();
  auto b = std::move(sim::VecEnv::Create(*ref_factory, {3, 11})).value();
  EXPECT_EQ(a->action_space().high[0], 1.5);
  Eigen::MatrixXd oa, ob;
  ASSERT_TRUE(a->Reset(&oa).ok());
  ASSERT_TRUE(b->Reset(&ob).ok());
  EXPECT_TRUE(SameBits(oa, ob));
}

TEST(EnvSimConfig, EveryInvalidFieldIsRefusedByName) {
  struct Case {
    const char* what;
    std::function<void(pb::EnvSimConfig*)> mutate;
    const char* needle;
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const std::vector<Case> cases = {
      {"empty run_id", [](pb::EnvSimConfig* c) { c->clear_run_id(); }, "EnvSimConfig.run_id"},
      {"long run_id", [](pb::EnvSimConfig* c) { c->set_run_id(std::string(257, 'x')); },
       "EnvSimConfig.run_id"},
      {"no environment", [](pb::EnvSimConfig* c) { c->clear_environment(); },
       "EnvSimConfig.environment"},
      {"empty environment", [](pb::EnvSimConfig* c) { c->mutable_environment()->Clear(); },
       "EnvSimConfig.environment"},
      {"num_envs 0", [](pb::EnvSimConfig* c) { c->set_num_envs(0); }, "EnvSimConfig.num_envs"},
      {"num_envs 1025", [](pb::EnvSimConfig* c) { c->set_num_envs(1025); },
       "EnvSimConfig.num_envs"},
      {"max_steps -1", [](pb::EnvSimConfig* c) { c->set_max_steps(-1); },
       "EnvSimConfig.max_steps"},
      {"action_timeout_ms 0", [](pb::EnvSimConfig* c) { c->set_action_timeout_ms(0); },
       "EnvSimConfig.action_timeout_ms"},
      {"dt -1",
       [](pb::EnvSimConfig* c) {
         c->mutable_environment()->mutable_double_integrator()->set_dt(-1.0);
       },
       "EnvSimConfig.environment.double_integrator.dt"},
      {"dt nan",
       [nan](pb::EnvSimConfig* c) {
         c->mutable_environment()->mutable_double_integrator()->set_dt(nan);
       },
       "EnvSimConfig.environment.double_integrator.dt"},
      {"safe bound beyond the clip",
       [](pb::EnvSimConfig* c) {
         c->mutable_environment()->mutable_double_integrator()->set_safe_position(5.0);
       },
       "EnvSimConfig.environment.double_integrator"},
  };
  for (const Case& k : cases) {
    pb::EnvSimConfig c = Config(1, 0, 0);
    k.mutate(&c);
    absl::StatusOr<EnvSimOptions> o = EnvSimOptionsFromConfig(c);
    ASSERT_FALSE(o.ok()) << k.what;
    EXPECT_EQ(o.status().code(), absl::StatusCode::kInvalidArgument) << k.what;
    EXPECT_THAT(std::string(o.status().message()), HasSubstr(k.needle)) << k.what;
  }
}

// ---- EnvSimStateOf -----------------------------------------------------------

TEST(EnvSimStateOf, MapsTheLifecycle) {
  std::string m;
  const absl::Status ok = absl::OkStatus();
  EXPECT_EQ(EnvSimStateOf(false, false, ok, std::nullopt, &m), pb::ENV_SIM_STATE_CONFIGURED);
  EXPECT_EQ(EnvSimStateOf(false, true, ok, std::nullopt, &m), pb::ENV_SIM_STATE_STOPPED);
  EXPECT_EQ(EnvSimStateOf(true, false, ok, std::nullopt, &m), pb::ENV_SIM_STATE_RUNNING);
  EXPECT_EQ(EnvSimStateOf(true, false, ok, absl::OkStatus(), &m), pb::ENV_SIM_STATE_FINISHED);
  EXPECT_EQ(EnvSimStateOf(true, true, ok, absl::OkStatus(), &m), pb::ENV_SIM_STATE_FINISHED);
  EXPECT_EQ(EnvSimStateOf(true, true, ok, absl::CancelledError("stopped"), &m),
            pb::ENV_SIM_STATE_STOPPED);
  EXPECT_EQ(m, "");
  EXPECT_EQ(EnvSimStateOf(true, false, ok, absl::DeadlineExceededError("topic x full"), &m),
            pb::ENV_SIM_STATE_FAILED);
  EXPECT_THAT(m, HasSubstr("topic x full"));
  EXPECT_EQ(EnvSimStateOf(false, false, absl::InternalError("reset broke"), std::nullopt, &m),
            pb::ENV_SIM_STATE_FAILED);
  EXPECT_THAT(m, HasSubstr("reset broke"));
}

// ---- the host over gRPC ------------------------------------------------------

class EnvSimGrpcTest : public ::testing::Test {
 protected:
  void SetUp() override {
    static int next_domain = 7301;
    transport::BusOptions bo;
    bo.domain_id = next_domain++;
    bus_ = std::move(transport::CreateBus("inproc", bo)).value();
    absl::StatusOr<std::unique_ptr<EnvSimGrpcHost>> host = EnvSimGrpcHost::Start(bus_.get(),
                                                                                 "127.0.0.1:0");
    ASSERT_TRUE(host.ok()) << host.status();
    host_ = *std::move(host);
    ASSERT_GT(host_->port(), 0);
    stub_ = pb::EnvSim::NewStub(proto_test::LoopbackChannel(host_->port()));
    obs_ = std::move(bus_->CreateSubscriber<ObservationBatch>(transport::kObservationTopic, "batch"))
               .value();
    transitions_ = std::move(bus_->CreateSubscriber<TransitionBatch>(transport::kTransitionTopic,
                                                                     "batch"))
                       .value();
    actions_ = std::move(bus_->CreatePublisher<ActionBatch>(transport::kActionTopic, "command"))
                   .value();
  }
  void TearDown() override {
    if (host_) host_->Shutdown();
    host_.reset();
    if (bus_) bus_->Stop();
  }

  grpc::Status Configure(const pb::EnvSimConfig& config, pb::ConfigureResponse* response) {
    pb::ConfigureRequest request;
    *request.mutable_config() = config;
    return stub_->Configure(Context().get(), request, response);
  }
  grpc::Status StartSim(uint32_t env_id = 2, const std::string& run = kRun) {
    pb::StartRequest request;
    request.set_run_id(run);
    request.set_env_id(env_id);
    pb::StartResponse response;
    return stub_->Start(Context().get(), request, &response);
  }
  grpc::Status StopSim(pb::EnvSimStats* stats, uint32_t env_id = 2, const std::string& run = kRun) {
    pb::StopRequest request;
    request.set_run_id(run);
    request.set_env_id(env_id);
    pb::StopResponse response;
    grpc::Status s = stub_->Stop(Context().get(), request, &response);
    *stats = response.stats();
    return s;
  }
  pb::EnvSimStats Stats(uint32_t env_id = 2) {
    pb::GetStatsRequest request;
    request.set_run_id(kRun);
    request.set_env_id(env_id);
    pb::EnvSimStats stats;
    grpc::Status s = stub_->GetStats(Context().get(), request, &stats);
    EXPECT_TRUE(s.ok()) << s.error_message();
    return stats;
  }
  // Polls GetStats until `pred` holds (5 s at most).
  pb::EnvSimStats StatsWhen(const std::function<bool(const pb::EnvSimStats&)>& pred) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    pb::EnvSimStats s = Stats();
    while (!pred(s) && std::chrono::steady_clock::now() < end) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
      s = Stats();
    }
    return s;
  }
  absl::Status PublishAction(uint64_t step, const Eigen::MatrixXd& a, uint32_t env_id = 2) {
    ActionBatch b;
    b.run_id = kRun;
    b.env_id = env_id;
    b.step = step;
    b.policy_version = 4;
    b.action = a;
    b.intervened.assign(static_cast<size_t>(a.cols()), 0);
    return actions_->Publish(b);
  }

  std::unique_ptr<transport::Bus> bus_;
  std::unique_ptr<EnvSimGrpcHost> host_;
  std::unique_ptr<pb::EnvSim::Stub> stub_;
  std::unique_ptr<transport::Subscriber<ObservationBatch>> obs_;
  std::unique_ptr<transport::Subscriber<TransitionBatch>> transitions_;
  std::unique_ptr<transport::Publisher<ActionBatch>> actions_;
};

TEST_F(EnvSimGrpcTest, ConfigureStartPlayStopMatchesADirectVecEnv) {
  constexpr int kN = 2;
  constexpr int kSteps = 10;
  pb::ConfigureResponse spaces;
  ASSERT_TRUE(Configure(Config(kN, 42, 0), &spaces).ok());
  EXPECT_EQ(spaces.num_envs(), kN);
  // The spaces of an instance built directly from the spec's environment.
  const sim::EnvFactory direct =
      std::move(experiment::MakeEnvFactory(Config(kN, 42, 0).environment())).value();
  const std::unique_ptr<sim::Env> one = std::move(direct()).value();
  const sim::Space& obs_space = one->observation_space();
  EXPECT_EQ(spaces.observation_space().kind(), pb::SPACE_KIND_BOX);
  ASSERT_EQ(spaces.observation_space().low_size(), obs_space.low.size());
  ASSERT_EQ(spaces.observation_space().high_size(), obs_space.high.size());
  for (int i = 0; i < spaces.observation_space().low_size(); ++i) {
    EXPECT_EQ(spaces.observation_space().low(i), obs_space.low[i]);
    EXPECT_EQ(spaces.observation_space().high(i), obs_space.high[i]);
  }
  EXPECT_EQ(spaces.action_space().kind(), pb::SPACE_KIND_BOX);
  ASSERT_EQ(spaces.action_space().low_size(), 1);
  EXPECT_EQ(spaces.action_space().low(0), -2.0);
  EXPECT_EQ(spaces.action_space().high(0), 2.0);

  // Configured, not stepping: nothing is published before Start.
  pb::EnvSimStats s = Stats();
  EXPECT_EQ(s.state(), pb::ENV_SIM_STATE_CONFIGURED);
  EXPECT_EQ(s.run_id(), kRun);
  EXPECT_EQ(s.env_id(), 2u);
  EXPECT_FALSE(obs_->Take(absl::Milliseconds(200)).has_value());

  ASSERT_TRUE(StartSim().ok());
  EXPECT_EQ(Stats().state(), pb::ENV_SIM_STATE_RUNNING);

  pb::EnvSimConfig config = Config(kN, 42, 0);
  auto ref = std::move(sim::VecEnv::Create(
                           std::move(experiment::MakeEnvFactory(config.environment())).value(),
                           {kN, 42}))
                 .value();
  Eigen::MatrixXd ref_obs;
  ASSERT_TRUE(ref->Reset(&ref_obs).ok());
  sim::VecStepResult r;
  int64_t ended = 0;
  for (int k = 0; k < kSteps; ++k) {
    std::optional<ObservationBatch> o = obs_->Take(absl::Seconds(5));
    ASSERT_TRUE(o.has_value()) << "step " << k;
    EXPECT_EQ(o->run_id, kRun);
    EXPECT_EQ(o->env_id, 2u);
    EXPECT_EQ(o->step, static_cast<uint64_t>(k));
    EXPECT_TRUE(SameBits(o->obs, ref_obs)) << "step " << k;
    Eigen::MatrixXd a(1, kN);
    for (int i = 0; i < kN; ++i) a(0, i) = 0.3 * (i + 1) * (k % 2 == 0 ? 1.0 : -1.0);
    ASSERT_TRUE(PublishAction(static_cast<uint64_t>(k), a).ok());
    ASSERT_TRUE(ref->Step(a, &r).ok());
    std::optional<TransitionBatch> t = transitions_->Take(absl::Seconds(5));
    ASSERT_TRUE(t.has_value()) << "step " << k;
    EXPECT_EQ(t->step, static_cast<uint64_t>(k));
    EXPECT_EQ(t->policy_version, 4u);
    EXPECT_TRUE(SameBits(t->obs, ref_obs));
    EXPECT_TRUE(SameBits(t->reward, r.rewards));
    for (int i = 0; i < kN; ++i) {
      ended += (t->terminated[static_cast<size_t>(i)] || t->truncated[static_cast<size_t>(i)]) ? 1 : 0;
    }
    ref_obs = r.observations;
  }
  // Episodes of 4 steps: at least kN * (kSteps / 4) ended.
  EXPECT_GE(ended, kN * (kSteps / kEpisodeLength));

  // A late answer (step 0) is stale; a wrong shape is rejected; neither steps.
  ASSERT_TRUE(PublishAction(0, Eigen::MatrixXd::Zero(1, kN)).ok());
  ASSERT_TRUE(PublishAction(kSteps, Eigen::MatrixXd::Zero(1, kN + 1)).ok());
  s = StatsWhen([](const pb::EnvSimStats& x) {
    return x.stale_actions() >= 1 && x.rejected_actions() >= 1;
  });
  EXPECT_EQ(s.state(), pb::ENV_SIM_STATE_RUNNING);
  EXPECT_EQ(s.vector_steps(), kSteps);
  EXPECT_EQ(s.transitions(), kN * kSteps);
  EXPECT_EQ(s.episodes(), ended);
  EXPECT_EQ(s.stale_actions(), 1);
  EXPECT_EQ(s.rejected_actions(), 1);
  EXPECT_EQ(s.observation_resends(), 0);
  EXPECT_GT(s.steps_per_second(), 0.0);
  EXPECT_TRUE(std::isfinite(s.steps_per_second()));
  EXPECT_EQ(s.message(), "");

  // Running: Configure and Start are FAILED_PRECONDITION.
  pb::ConfigureResponse ignored;
  grpc::Status st = Configure(Config(kN, 42, 0), &ignored);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << st.error_message();
  EXPECT_THAT(st.error_message(), HasSubstr(kRun));
  EXPECT_EQ(StartSim().error_code(), grpc::StatusCode::FAILED_PRECONDITION);

  pb::EnvSimStats final_stats;
  ASSERT_TRUE(StopSim(&final_stats).ok());
  EXPECT_EQ(final_stats.state(), pb::ENV_SIM_STATE_STOPPED);
  EXPECT_EQ(final_stats.transitions(), kN * kSteps);
  EXPECT_EQ(final_stats.episodes(), ended);
  // Stopped: nothing moves any more; Stop is idempotent.
  ASSERT_TRUE(PublishAction(kSteps, Eigen::MatrixXd::Zero(1, kN)).ok());
  EXPECT_FALSE(transitions_->Take(absl::Milliseconds(200)).has_value());
  ASSERT_TRUE(StopSim(&final_stats).ok());
  EXPECT_EQ(final_stats.state(), pb::ENV_SIM_STATE_STOPPED);
  EXPECT_EQ(final_stats.vector_steps(), kSteps);
  EXPECT_EQ(StartSim().error_code(), grpc::StatusCode::FAILED_PRECONDITION);

  // Configure of a stopped sim replaces it: fresh counters, new N.
  ASSERT_TRUE(Configure(Config(3, 1, 0), &spaces).ok());
  EXPECT_EQ(spaces.num_envs(), 3);
  s = Stats();
  EXPECT_EQ(s.state(), pb::ENV_SIM_STATE_CONFIGURED);
  EXPECT_EQ(s.transitions(), 0);
  while (obs_->Take(absl::Milliseconds(1)).has_value()) {  // the old sim's last observation
  }
  ASSERT_TRUE(StartSim().ok());
  std::optional<ObservationBatch> o = obs_->Take(absl::Seconds(5));
  ASSERT_TRUE(o.has_value());
  EXPECT_EQ(o->num_envs(), 3);
  EXPECT_EQ(o->step, 0u);
}

TEST_F(EnvSimGrpcTest, BudgetEndsFinishedWithExactlyMaxSteps) {
  constexpr int kN = 2;
  constexpr int kBudget = 6;  // 3 vector steps
  pb::ConfigureResponse spaces;
  ASSERT_TRUE(Configure(Config(kN, 3, kBudget), &spaces).ok());
  ASSERT_TRUE(StartSim().ok());
  int taken = 0;
  for (int k = 0; k < 10; ++k) {
    std::optional<ObservationBatch> o = obs_->Take(absl::Milliseconds(500));
    if (!o.has_value()) break;
    ASSERT_TRUE(PublishAction(o->step, Eigen::MatrixXd::Constant(1, kN, 0.5)).ok());
    ASSERT_TRUE(transitions_->Take(absl::Seconds(5)).has_value());
    ++taken;
  }
  EXPECT_EQ(taken, kBudget / kN);
  pb::EnvSimStats s =
      StatsWhen([](const pb::EnvSimStats& x) { return x.state() == pb::ENV_SIM_STATE_FINISHED; });
  EXPECT_EQ(s.state(), pb::ENV_SIM_STATE_FINISHED);
  EXPECT_EQ(s.transitions(), kBudget);
  EXPECT_EQ(s.vector_steps(), kBudget / kN);
  EXPECT_EQ(s.message(), "");
  pb::EnvSimStats final_stats;
  ASSERT_TRUE(StopSim(&final_stats).ok());
  EXPECT_EQ(final_stats.state(), pb::ENV_SIM_STATE_FINISHED);
  EXPECT_EQ(final_stats.transitions(), kBudget);
  // Finished is not running: Configure replaces it.
  ASSERT_TRUE(Configure(Config(kN, 3, kBudget), &spaces).ok());
  EXPECT_EQ(Stats().state(), pb::ENV_SIM_STATE_CONFIGURED);
}

TEST_F(EnvSimGrpcTest, ActionTimeoutResendsTheObservation) {
  pb::EnvSimConfig c = Config(1, 0, 0);
  c.set_action_timeout_ms(50);
  pb::ConfigureResponse spaces;
  ASSERT_TRUE(Configure(c, &spaces).ok());
  ASSERT_TRUE(StartSim().ok());
  std::optional<ObservationBatch> first = obs_->Take(absl::Seconds(5));
  ASSERT_TRUE(first.has_value());
  std::optional<ObservationBatch> again = obs_->Take(absl::Seconds(5));
  ASSERT_TRUE(again.has_value());
  EXPECT_EQ(again->step, 0u);
  EXPECT_TRUE(SameBits(again->obs, first->obs));
  EXPECT_GE(Stats().observation_resends(), 1);
}

TEST_F(EnvSimGrpcTest, TwoEnvIdsOfOneRunAreSeparateSims) {
  pb::ConfigureResponse spaces;
  ASSERT_TRUE(Configure(Config(1, 0, 0, 0), &spaces).ok());
  ASSERT_TRUE(Configure(Config(2, 0, 0, 1), &spaces).ok());
  ASSERT_TRUE(StartSim(1).ok());
  EXPECT_EQ(Stats(0).state(), pb::ENV_SIM_STATE_CONFIGURED);
  EXPECT_EQ(Stats(1).state(), pb::ENV_SIM_STATE_RUNNING);
  std::optional<ObservationBatch> o = obs_->Take(absl::Seconds(5));
  ASSERT_TRUE(o.has_value());
  EXPECT_EQ(o->env_id, 1u);
  EXPECT_EQ(o->num_envs(), 2);
}

TEST_F(EnvSimGrpcTest, ReleaseStopsAndForgetsTheSimAndIsIdempotent) {
  pb::ConfigureResponse spaces;
  ASSERT_TRUE(Configure(Config(1, 0, 0, 1), &spaces).ok());
  ASSERT_TRUE(StartSim(1).ok());
  pb::ReleaseRequest request;
  request.set_run_id(kRun);
  request.set_env_id(1);
  pb::ReleaseResponse response;
  ASSERT_TRUE(stub_->Release(Context().get(), request, &response).ok());
  EXPECT_TRUE(response.released());
  pb::GetStatsRequest stats;
  stats.set_run_id(kRun);
  stats.set_env_id(1);
  pb::EnvSimStats out;
  EXPECT_EQ(stub_->GetStats(Context().get(), stats, &out).error_code(),
            grpc::StatusCode::NOT_FOUND);
  ASSERT_TRUE(stub_->Release(Context().get(), request, &response).ok());
  EXPECT_FALSE(response.released());
  request.clear_run_id();
  EXPECT_EQ(stub_->Release(Context().get(), request, &response).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
}

TEST_F(EnvSimGrpcTest, InvalidRequestsNameTheFieldAndUnknownSimsAreNotFound) {
  pb::ConfigureResponse response;
  pb::ConfigureRequest empty;
  grpc::Status st = stub_->Configure(Context().get(), empty, &response);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(st.error_message(), HasSubstr("ConfigureRequest.config"));

  pb::EnvSimConfig c = Config(1, 0, 0);
  c.clear_run_id();
  st = Configure(c, &response);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(st.error_message(), HasSubstr("EnvSimConfig.run_id"));
  c = Config(1, 0, 0);
  c.set_num_envs(0);
  st = Configure(c, &response);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(st.error_message(), HasSubstr("EnvSimConfig.num_envs"));
  c = Config(1, 0, 0);
  c.mutable_environment()->mutable_double_integrator()->set_dt(
      std::numeric_limits<double>::infinity());
  st = Configure(c, &response);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(st.error_message(), HasSubstr("EnvSimConfig.environment.double_integrator.dt"));
  // Nothing was configured by the refused calls.
  pb::GetStatsRequest get;
  get.set_run_id(kRun);
  get.set_env_id(2);
  pb::EnvSimStats stats;
  EXPECT_EQ(stub_->GetStats(Context().get(), get, &stats).error_code(),
            grpc::StatusCode::NOT_FOUND);

  st = StartSim(2, "");
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(st.error_message(), HasSubstr("StartRequest.run_id"));
  st = StopSim(&stats, 2, "");
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(st.error_message(), HasSubstr("StopRequest.run_id"));
  get.clear_run_id();
  st = stub_->GetStats(Context().get(), get, &stats);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(st.error_message(), HasSubstr("GetStatsRequest.run_id"));

  st = StartSim(2, "no-such-run");
  EXPECT_EQ(st.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_THAT(st.error_message(), HasSubstr("no-such-run"));
  EXPECT_EQ(StopSim(&stats, 2, "no-such-run").error_code(), grpc::StatusCode::NOT_FOUND);
  // A configured run, another env_id: NOT_FOUND.
  ASSERT_TRUE(Configure(Config(1, 0, 0), &response).ok());
  EXPECT_EQ(StartSim(9).error_code(), grpc::StatusCode::NOT_FOUND);
}

grpc::ByteBuffer ToBuffer(const std::string& bytes) {
  grpc::Slice slice(bytes);
  return grpc::ByteBuffer(&slice, 1);
}

std::string FromBuffer(const grpc::ByteBuffer& buffer) {
  std::vector<grpc::Slice> slices;
  std::string out;
  if (!buffer.Dump(&slices).ok()) return out;
  for (const grpc::Slice& s : slices) out.append(reinterpret_cast<const char*>(s.begin()), s.size());
  return out;
}

TEST_F(EnvSimGrpcTest, HealthIsServingForTheService) {
  // grpc.health.v1.HealthCheckRequest{service} (field 1); the callback API,
  // as the generic async unary helpers trip GCC 12's -Wnull-dereference.
  const std::string service = pb::EnvSim::service_full_name();
  EXPECT_EQ(service, "cosafe.envsim.v1.EnvSim");
  const std::string request = std::string("\x0a", 1) + static_cast<char>(service.size()) + service;
  grpc::GenericStub stub(proto_test::LoopbackChannel(host_->port()));
  auto context = Context();
  const grpc::ByteBuffer request_buffer = ToBuffer(request);
  grpc::ByteBuffer reply;
  std::promise<grpc::Status> done;
  stub.UnaryCall(context.get(), "/grpc.health.v1.Health/Check", grpc::StubOptions(),
                 &request_buffer, &reply,
                 [&done](grpc::Status status) { done.set_value(std::move(status)); });
  const grpc::Status status = done.get_future().get();
  ASSERT_TRUE(status.ok()) << status.error_message();
  EXPECT_EQ(FromBuffer(reply), std::string("\x08\x01", 2));  // SERVING
}

TEST_F(EnvSimGrpcTest, ShutdownStopsTheRunningSims) {
  pb::ConfigureResponse spaces;
  ASSERT_TRUE(Configure(Config(1, 0, 0), &spaces).ok());
  ASSERT_TRUE(StartSim().ok());
  ASSERT_TRUE(obs_->Take(absl::Seconds(5)).has_value());
  host_->Shutdown();
  host_->Shutdown();  // idempotent
  ASSERT_TRUE(PublishAction(0, Eigen::MatrixXd::Zero(1, 1)).ok());
  EXPECT_FALSE(transitions_->Take(absl::Milliseconds(200)).has_value());
}

TEST(EnvSimGrpcClient, DeadPortIsUnavailableQuickly) {
  transport::BusOptions bo;
  bo.domain_id = 7399;
  auto bus = std::move(transport::CreateBus("inproc", bo)).value();
  int port = 0;
  {
    auto host = std::move(EnvSimGrpcHost::Start(bus.get(), "127.0.0.1:0")).value();
    port = host->port();
    host->Shutdown();
  }
  auto stub = pb::EnvSim::NewStub(proto_test::LoopbackChannel(port));
  pb::GetStatsRequest request;
  request.set_run_id(kRun);
  pb::EnvSimStats stats;
  const auto before = std::chrono::steady_clock::now();
  const grpc::Status st = stub->GetStats(Context(500).get(), request, &stats);
  const auto took = std::chrono::steady_clock::now() - before;
  EXPECT_EQ(st.error_code(), grpc::StatusCode::UNAVAILABLE) << st.error_message();
  EXPECT_LT(took, std::chrono::seconds(2));
  bus->Stop();
}

// ---- the binary in --listen mode --------------------------------------------

#ifdef COSAFE_ENV_SIM_BIN
struct Child {
  pid_t pid = -1;
  int out = -1;  // the child's stdout and stderr
};

Child Spawn(const std::vector<std::string>& args) {
  int fds[2];
  EXPECT_EQ(pipe(fds), 0);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, fds[1], 1);
  posix_spawn_file_actions_adddup2(&actions, fds[1], 2);
  posix_spawn_file_actions_addclose(&actions, fds[0]);
  std::vector<char*> argv;
  for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  Child c;
  EXPECT_EQ(posix_spawn(&c.pid, argv[0], &actions, nullptr, argv.data(), environ), 0) << args[0];
  posix_spawn_file_actions_destroy(&actions);
  close(fds[1]);
  c.out = fds[0];
  return c;
}

// Reads the child's output until it contains `needle` or `timeout_ms` pass.
std::string ReadUntil(int fd, const std::string& needle, int timeout_ms) {
  std::string out;
  const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
  char buf[4096];
  while (out.find(needle) == std::string::npos) {
    const auto left =
        std::chrono::duration_cast<std::chrono::milliseconds>(end - std::chrono::steady_clock::now())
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

int WaitExit(pid_t pid, int timeout_ms) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
  while (std::chrono::steady_clock::now() < end) {
    int status = 0;
    if (waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : -2;
    usleep(10'000);
  }
  kill(pid, SIGKILL);
  waitpid(pid, nullptr, 0);
  return -1;
}

TEST(EnvSimBinary, ListenModeServesConfigureAndExitsZeroOnSigterm) {
  Child c = Spawn({COSAFE_ENV_SIM_BIN, "--listen", "127.0.0.1:0", "--domain", "7398"});
  const std::string line = ReadUntil(c.out, "\n", 10'000);
  const std::string marker = "listening on 127.0.0.1:";
  const size_t at = line.find(marker);
  ASSERT_NE(at, std::string::npos) << line;
  EXPECT_THAT(line, HasSubstr("cosafe.envsim.v1.EnvSim"));
  const int port = std::atoi(line.c_str() + at + marker.size());
  ASSERT_GT(port, 0) << line;

  auto stub = pb::EnvSim::NewStub(proto_test::LoopbackChannel(port));
  pb::ConfigureRequest request;
  *request.mutable_config() = Config(4, 0, 0);
  pb::ConfigureResponse response;
  const grpc::Status st = stub->Configure(Context().get(), request, &response);
  ASSERT_TRUE(st.ok()) << st.error_message();
  EXPECT_EQ(response.num_envs(), 4);
  pb::GetStatsRequest get;
  get.set_run_id(kRun);
  get.set_env_id(2);
  pb::EnvSimStats stats;
  ASSERT_TRUE(stub->GetStats(Context().get(), get, &stats).ok());
  EXPECT_EQ(stats.state(), pb::ENV_SIM_STATE_CONFIGURED);

  ASSERT_EQ(kill(c.pid, SIGTERM), 0);
  EXPECT_EQ(WaitExit(c.pid, 10'000), 0);
  close(c.out);
}
#endif  // COSAFE_ENV_SIM_BIN

}  // namespace
}  // namespace cosafe::services
