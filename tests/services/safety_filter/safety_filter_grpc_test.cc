// The SafetyFilter gRPC host on 127.0.0.1 over an inproc bus: the test plays
// the env-sim and policy server (publishes ObservationBatch /
// NominalActionBatch, takes ActionBatch) and the learner (publishes the
// safety agent's checkpoint as a PolicyUpdate). Q_FILTER uses the Q-filter
// recipe of examples/quickstart.yaml (T shortened to 40 steps) with the
// untrained safety agent of seed 5; every filtered action is compared with
// eq. 3.5 evaluated on an independently built critic from the same bytes,
// and Alg. 1's trial eps2 with V(final_state) of that critic. Also: every
// validation code with the field in the message, NOT_FOUND for unknown runs,
// UNIMPLEMENTED for what is not wired, health SERVING, a dead port answering
// UNAVAILABLE quickly, and the binary's --listen mode.
#include "services/safety_filter/safety_filter_grpc.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <future>
#include <limits>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "gmock/gmock.h"
#include "grpcpp/generic/generic_stub.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "libs/experiment/q_filter_recipe.h"
#include "libs/experiment/q_filter_spec.h"
#include "libs/experiment/spec_yaml.h"
#include "libs/nn/checkpoint.h"
#include "libs/experiment/spec_convert.h"
#include "libs/safety/cbf_qp_filter.h"
#include "libs/safety/q_filter.h"
#include "libs/sim/multi_agent_world.h"
#include "libs/transport/bus.h"
#include "proto/cosafe/safetyfilter/v1/safetyfilter_service.grpc.pb.h"
#include "services/common/policy_loader.h"
#include "tests/proto/grpc_test_util.h"

extern char** environ;

namespace cosafe::services {
namespace {

namespace sf = ::cosafe::safetyfilter::v1;
namespace v1 = ::cosafe::experiment::v1;
using ::testing::HasSubstr;
using Clock = std::chrono::steady_clock;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr uint64_t kSeed = 5;

v1::ExperimentSpec RecipeSpec() {
  experiment::LoadOptions lo;
  lo.overrides = {"environment.double_integrator.max_steps=40"};
  auto loaded =
      experiment::LoadSpecFile(std::string(COSAFE_SOURCE_DIR) + "/examples/quickstart.yaml", lo);
  EXPECT_TRUE(loaded.ok()) << loaded.status();
  return loaded.ok() ? loaded->spec : v1::ExperimentSpec();
}

// The untrained safety agent's framed checkpoint (what the learner publishes).
std::string SafetyCheckpoint(const v1::ExperimentSpec& spec) {
  auto recipe = experiment::ToQFilterRecipeOptions(spec, kSeed);
  EXPECT_TRUE(recipe.ok()) << recipe.status();
  auto agent = experiment::MakeQFilterPolicyFactory(*recipe)("safety");
  EXPECT_TRUE(agent.ok()) << agent.status();
  nn::ckpt_pb::Checkpoint ckpt = nn::NewCheckpoint((*agent)->name(), 0);
  EXPECT_TRUE((*agent)->SaveCheckpoint(&ckpt).ok());
  return nn::EncodeCheckpoint(ckpt);
}

// Q_safe built independently of the service from the same bytes.
std::unique_ptr<safety::SafetyCritic> IndependentCritic(const v1::ExperimentSpec& spec,
                                                        const std::string& bytes) {
  auto recipe = experiment::ToQFilterRecipeOptions(spec, kSeed);
  auto critic = experiment::MakeQFilterCriticFactory(*recipe)(bytes);
  EXPECT_TRUE(critic.ok()) << critic.status();
  return critic.ok() ? std::move(*critic) : nullptr;
}

int UnusedPort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof(addr);
  int port = 0;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0 &&
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0) {
    port = ntohs(addr.sin_port);
  }
  ::close(fd);
  return port;
}

template <typename Pred>
bool WaitFor(Pred pred, std::chrono::milliseconds timeout = std::chrono::seconds(10)) {
  const auto end = Clock::now() + timeout;
  while (Clock::now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return pred();
}

class SafetyFilterGrpcTest : public ::testing::Test {
 protected:
  void SetUp() override {
    static int domain = 7100;
    transport::BusOptions bo;
    bo.domain_id = domain++;
    bus_ = std::move(transport::CreateBus("inproc", bo)).value();
    auto host = SafetyFilterGrpcHost::Start(bus_.get(), "127.0.0.1:0");
    ASSERT_TRUE(host.ok()) << host.status();
    host_ = std::move(*host);
    ASSERT_GT(host_->port(), 0);
    channel_ = proto_test::LoopbackChannel(host_->port());
    stub_ = sf::SafetyFilter::NewStub(channel_);
    obs_ = std::move(bus_->CreatePublisher<transport::ObservationBatch>(
                         transport::kObservationTopic, "batch"))
               .value();
    nominal_ = std::move(bus_->CreatePublisher<transport::NominalActionBatch>(
                             transport::kNominalActionTopic, "command"))
                   .value();
    updates_ = std::move(bus_->CreatePublisher<transport::PolicyUpdate>(
                             transport::kPolicyUpdateTopic, "policy"))
                   .value();
    actions_ = std::move(bus_->CreateSubscriber<transport::ActionBatch>(transport::kActionTopic,
                                                                        "command"))
                   .value();
  }
  void TearDown() override {
    if (host_) host_->Shutdown();
    if (bus_) bus_->Stop();
  }

  std::unique_ptr<grpc::ClientContext> Ctx(int seconds = 30) {
    auto c = std::make_unique<grpc::ClientContext>();
    proto_test::SetDeadline(*c, std::chrono::seconds(seconds));
    return c;
  }
  grpc::Status Configure(const sf::SafetyFilterConfig& config, sf::ConfigureResponse* r) {
    sf::ConfigureRequest req;
    *req.mutable_config() = config;
    return stub_->Configure(Ctx().get(), req, r);
  }
  grpc::Status Configure(const sf::SafetyFilterConfig& config) {
    sf::ConfigureResponse r;
    return Configure(config, &r);
  }
  sf::SafetyFilterStats Stats(const std::string& run) {
    sf::GetStatsRequest req;
    req.set_run_id(run);
    sf::SafetyFilterStats s;
    EXPECT_TRUE(stub_->GetStats(Ctx().get(), req, &s).ok());
    return s;
  }
  grpc::Status Filter(const std::string& run, std::vector<double> x, std::vector<double> u,
                      sf::FilterResponse* r) {
    sf::FilterRequest req;
    req.set_run_id(run);
    for (double v : x) req.add_state(v);
    for (double v : u) req.add_nominal_action(v);
    return stub_->Filter(Ctx().get(), req, r);
  }
  // Plays env-sim + policy server for one step of one instance.
  std::optional<transport::ActionBatch> DataPlane(const std::string& run, uint64_t step,
                                                  const Eigen::VectorXd& x,
                                                  const Eigen::VectorXd& u) {
    if (x.size() > 0) {
      transport::ObservationBatch o;
      o.run_id = run;
      o.step = step;
      o.obs = x;
      o.episode_start.assign(1, 0);
      EXPECT_TRUE(obs_->Publish(o).ok());
    }
    transport::NominalActionBatch n;
    n.run_id = run;
    n.step = step;
    n.action = u;
    EXPECT_TRUE(nominal_->Publish(n).ok());
    return actions_->Take(absl::Seconds(10));
  }
  void PublishCritic(const std::string& run, const std::string& bytes, uint64_t version) {
    transport::PolicyUpdate p;
    p.run_id = run;
    p.policy = "safety";
    p.version = version;
    p.format = kCheckpointFormat;
    p.checkpoint.assign(bytes.begin(), bytes.end());
    ASSERT_TRUE(updates_->Publish(p).ok());
  }
  static sf::SafetyFilterConfig NoneConfig(const std::string& run) {
    sf::SafetyFilterConfig c;
    c.set_run_id(run);
    c.mutable_environment()->mutable_double_integrator();
    return c;
  }
  sf::SafetyFilterConfig QConfig(const std::string& run) {
    sf::SafetyFilterConfig c;
    c.set_run_id(run);
    c.set_mode(v1::SAFETY_MODE_Q_FILTER);
    c.set_critic_kind(v1::SAFETY_AGENT_KIND_SAC);
    *c.mutable_spec() = spec_;
    c.set_seed(kSeed);
    c.set_eps2(0.25);
    return c;
  }

  v1::ExperimentSpec spec_ = RecipeSpec();
  std::unique_ptr<transport::Bus> bus_;
  std::unique_ptr<SafetyFilterGrpcHost> host_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<sf::SafetyFilter::Stub> stub_;
  std::unique_ptr<transport::Publisher<transport::ObservationBatch>> obs_;
  std::unique_ptr<transport::Publisher<transport::NominalActionBatch>> nominal_;
  std::unique_ptr<transport::Publisher<transport::PolicyUpdate>> updates_;
  std::unique_ptr<transport::Subscriber<transport::ActionBatch>> actions_;
};

#define EXPECT_CODE(status, code, substring)                                 \
  do {                                                                       \
    const grpc::Status s_ = (status);                                        \
    EXPECT_EQ(s_.error_code(), grpc::StatusCode::code) << s_.error_message(); \
    EXPECT_THAT(s_.error_message(), HasSubstr(substring));                   \
  } while (0)

TEST_F(SafetyFilterGrpcTest, NoneModePassesThroughOnTheBusAndFilterReplacesNonFinite) {
  sf::ConfigureResponse cr;
  ASSERT_TRUE(Configure(NoneConfig("r-none"), &cr).ok());
  EXPECT_EQ(cr.state_dim(), 3);  // [x, v, t/T]
  EXPECT_EQ(cr.act_dim(), 1);
  EXPECT_EQ(cr.critic_version(), 0u);
  auto a = DataPlane("r-none", 0, Eigen::VectorXd(), Eigen::VectorXd::Constant(1, 0.75));
  ASSERT_TRUE(a.has_value());
  EXPECT_EQ(a->action(0, 0), 0.75);
  EXPECT_EQ(a->intervened, (std::vector<uint8_t>{0}));
  a = DataPlane("r-none", 1, Eigen::VectorXd(), Eigen::VectorXd::Constant(1, 5.0));
  ASSERT_TRUE(a.has_value());
  EXPECT_EQ(a->action(0, 0), 2.0);  // clipped to |a| <= 2

  sf::FilterResponse fr;
  ASSERT_TRUE(Filter("r-none", {0.1, 0.2, 0.0}, {kNaN}, &fr).ok());
  EXPECT_TRUE(fr.nominal_nonfinite());
  EXPECT_TRUE(fr.intervened());
  ASSERT_EQ(fr.action_size(), 1);
  EXPECT_EQ(fr.action(0), 0.0);  // the box centre
  EXPECT_FALSE(fr.has_q_nominal());
  ASSERT_TRUE(Filter("r-none", {0.1, 0.2, 0.0}, {-1.5}, &fr).ok());
  EXPECT_FALSE(fr.intervened());
  EXPECT_EQ(fr.action(0), -1.5);

  const sf::SafetyFilterStats s = Stats("r-none");
  EXPECT_EQ(s.run_id(), "r-none");
  EXPECT_EQ(s.mode(), v1::SAFETY_MODE_NONE);
  EXPECT_EQ(s.decisions(), 4);
  EXPECT_EQ(s.interventions(), 1);
  EXPECT_EQ(s.nonfinite_replaced(), 1);
  EXPECT_DOUBLE_EQ(s.intervention_rate(), 0.25);
  EXPECT_EQ(s.batches(), 2);
  EXPECT_EQ(s.rejected_batches(), 0);

  // Configure again: replaced, counters restart at 0.
  ASSERT_TRUE(Configure(NoneConfig("r-none")).ok());
  EXPECT_EQ(Stats("r-none").decisions(), 0);
  a = DataPlane("r-none", 2, Eigen::VectorXd(), Eigen::VectorXd::Constant(1, 0.5));
  ASSERT_TRUE(a.has_value());
  EXPECT_EQ(a->step, 2u);
  EXPECT_FALSE(actions_->Take(absl::Milliseconds(200)).has_value());  // one filter answered
  EXPECT_EQ(Stats("r-none").batches(), 1);
}

TEST_F(SafetyFilterGrpcTest, ReleaseStopsTheRunsFilterAndIsIdempotent) {
  ASSERT_TRUE(Configure(NoneConfig("r-release")).ok());
  sf::ReleaseRequest req;
  req.set_run_id("r-release");
  sf::ReleaseResponse r;
  ASSERT_TRUE(stub_->Release(Ctx().get(), req, &r).ok());
  EXPECT_TRUE(r.released());
  sf::GetStatsRequest stats;
  stats.set_run_id("r-release");
  sf::SafetyFilterStats out;
  EXPECT_EQ(stub_->GetStats(Ctx().get(), stats, &out).error_code(), grpc::StatusCode::NOT_FOUND);
  ASSERT_TRUE(stub_->Release(Ctx().get(), req, &r).ok());
  EXPECT_FALSE(r.released());
  req.clear_run_id();
  EXPECT_EQ(stub_->Release(Ctx().get(), req, &r).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
}

TEST_F(SafetyFilterGrpcTest, QFilterFollowsEq35OnTheCriticAndSearchEps2RunsAlg1) {
  const std::string run = "r-q";
  sf::ConfigureResponse cr;
  ASSERT_TRUE(Configure(QConfig(run), &cr).ok());
  EXPECT_EQ(cr.state_dim(), 3);
  EXPECT_EQ(cr.act_dim(), 1);
  EXPECT_EQ(cr.critic_version(), 0u);

  // Before a critic: Filter and SearchEps2 are FAILED_PRECONDITION.
  sf::FilterResponse fr;
  EXPECT_CODE(Filter(run, {0.0, 0.0, 0.0}, {0.0}, &fr), FAILED_PRECONDITION, "no critic");
  sf::SearchEps2Request sr;
  sr.set_run_id(run);
  sf::SearchEps2Response sresp;
  EXPECT_CODE(stub_->SearchEps2(Ctx().get(), sr, &sresp), FAILED_PRECONDITION, "no critic");
  // SetEps2 returns the configured value.
  sf::SetEps2Request er;
  er.set_run_id(run);
  er.set_eps2(-0.5);
  sf::SetEps2Response eresp;
  ASSERT_TRUE(stub_->SetEps2(Ctx().get(), er, &eresp).ok());
  EXPECT_EQ(eresp.previous_eps2(), 0.25);
  EXPECT_EQ(Stats(run).eps2(), -0.5);

  const std::string bytes = SafetyCheckpoint(spec_);
  PublishCritic(run, bytes, 7);
  ASSERT_TRUE(WaitFor([&] { return Stats(run).critic_version() == 7u; }));
  std::unique_ptr<safety::SafetyCritic> critic = IndependentCritic(spec_, bytes);
  ASSERT_NE(critic, nullptr);

  // Filter RPC and the data plane against eq. 3.5 on the independent critic,
  // at thresholds on both sides of Q(x, u).
  const Eigen::Vector3d x(0.5, -0.4, 0.0);
  const Eigen::VectorXd u = Eigen::VectorXd::Constant(1, 1.2);
  const double q = critic->Q(x, u);
  Eigen::VectorXd safe;
  critic->SafeAction(x, &safe);
  ASSERT_TRUE(std::isfinite(q));
  uint64_t step = 0;
  int decisions = 0;
  int interventions = 0;
  for (const double eps2 : {q - 0.01, q + 0.01}) {
    er.set_eps2(eps2);
    ASSERT_TRUE(stub_->SetEps2(Ctx().get(), er, &eresp).ok());
    const bool intervene = q <= eps2;
    ASSERT_TRUE(Filter(run, {x[0], x[1], x[2]}, {u[0]}, &fr).ok());
    EXPECT_EQ(fr.intervened(), intervene);
    EXPECT_FALSE(fr.nominal_nonfinite());
    ASSERT_TRUE(fr.has_q_nominal());
    EXPECT_NEAR(fr.q_nominal(), q, 1e-9);
    EXPECT_EQ(fr.critic_version(), 7u);
    EXPECT_NEAR(fr.action(0), intervene ? safe[0] : u[0], 1e-9);
    auto a = DataPlane(run, step++, x, u);
    ASSERT_TRUE(a.has_value());
    EXPECT_EQ(a->intervened[0], intervene ? 1 : 0);
    EXPECT_NEAR(a->action(0, 0), intervene ? safe[0] : u[0], 1e-9);
    decisions += 2;
    interventions += intervene ? 2 : 0;
  }
  // Non-finite nominal: pi_safe(x), flagged, no q.
  ASSERT_TRUE(Filter(run, {x[0], x[1], x[2]}, {kNaN}, &fr).ok());
  EXPECT_TRUE(fr.nominal_nonfinite());
  EXPECT_TRUE(fr.intervened());
  EXPECT_FALSE(fr.has_q_nominal());
  EXPECT_NEAR(fr.action(0), safe[0], 1e-9);
  ++decisions;
  ++interventions;
  sf::SafetyFilterStats s = Stats(run);
  EXPECT_EQ(s.mode(), v1::SAFETY_MODE_Q_FILTER);
  EXPECT_EQ(s.decisions(), decisions);
  EXPECT_EQ(s.interventions(), interventions);
  EXPECT_EQ(s.nonfinite_replaced(), 1);
  EXPECT_EQ(s.batches(), 2);

  // Alg. 1 with small options while the data plane keeps answering.
  sr.mutable_options()->set_restarts(8);
  sr.mutable_options()->set_max_iterations(20);
  sr.mutable_options()->set_step_size(0.3);
  sr.mutable_options()->set_normalize_gradient(true);
  sr.set_seed(11);
  sr.set_apply(true);
  std::future<grpc::Status> search = std::async(std::launch::async, [&] {
    return stub_->SearchEps2(Ctx(120).get(), sr, &sresp);
  });
  for (int i = 0; i < 5; ++i) {
    auto a = DataPlane(run, step++, x, u);
    ASSERT_TRUE(a.has_value()) << "the data plane stalled during SearchEps2";
  }
  const grpc::Status ss = search.get();
  ASSERT_TRUE(ss.ok()) << ss.error_message();
  ASSERT_EQ(sresp.trials_size(), 8);
  EXPECT_EQ(sresp.critic_version(), 7u);
  EXPECT_TRUE(sresp.applied());
  EXPECT_GE(sresp.elapsed_seconds(), 0.0);
  experiment::StateAtTimeCritic critic_t0(critic.get(), 0.0);
  double best = -std::numeric_limits<double>::infinity();
  int converged = 0;
  int bracketed = 0;
  int longest_trial = 0;
  for (const sf::Alg1Trial& t : sresp.trials()) {
    ASSERT_EQ(t.start_size(), 2);
    ASSERT_EQ(t.final_state_size(), 2);
    EXPECT_TRUE(std::isfinite(t.eps2()));
    EXPECT_GT(t.start_value(), 0.0);  // line 1: V(start) > 0
    EXPECT_GE(t.iterations(), 1);
    EXPECT_LE(t.iterations(), 20);
    EXPECT_GE(t.start_draws(), 1);
    EXPECT_GE(t.last_length(), 0);
    EXPECT_LE(t.last_length(), 40);
    const Eigen::Vector2d start(t.start(0), t.start(1));
    const Eigen::Vector2d final_state(t.final_state(0), t.final_state(1));
    EXPECT_NEAR(t.start_value(), critic_t0.V(start), 1e-6);
    EXPECT_NEAR(t.eps2(), critic_t0.V(final_state), 1e-6);  // line 21
    best = std::max(best, t.eps2());
    longest_trial = std::max(longest_trial, t.iterations());
    converged += t.converged() ? 1 : 0;
    bracketed += t.bracketed() ? 1 : 0;
  }
  EXPECT_GT(longest_trial, 1);  // the search moved x (gradient steps and rollouts)
  EXPECT_EQ(sresp.eps2_all(), best);
  EXPECT_EQ(sresp.eps2(), best);  // max over every trial (bracketed_only off)
  EXPECT_FALSE(sresp.bracketed_only());
  EXPECT_EQ(sresp.trials(sresp.best_trial()).eps2(), best);
  EXPECT_EQ(sresp.converged_trials(), converged);
  EXPECT_EQ(sresp.bracketed_trials(), bracketed);
  EXPECT_EQ(Stats(run).eps2(), sresp.eps2());

  // Same seed again (apply off): the same result; eps2 unchanged.
  sf::SearchEps2Response again;
  sr.set_apply(false);
  ASSERT_TRUE(stub_->SearchEps2(Ctx(120).get(), sr, &again).ok());
  EXPECT_EQ(again.eps2(), sresp.eps2());
  EXPECT_FALSE(again.applied());

  // Validation of SearchEps2 / SetEps2 / Filter.
  sr.mutable_options()->set_restarts(0);
  EXPECT_CODE(stub_->SearchEps2(Ctx().get(), sr, &again), INVALID_ARGUMENT,
              "SearchEps2Request.options.restarts");
  sr.mutable_options()->set_restarts(1);
  sr.add_state_low(-1.0);
  EXPECT_CODE(stub_->SearchEps2(Ctx().get(), sr, &again), INVALID_ARGUMENT,
              "SearchEps2Request.state_low");
  er.set_eps2(kNaN);
  EXPECT_CODE(stub_->SetEps2(Ctx().get(), er, &eresp), INVALID_ARGUMENT, "SetEps2Request.eps2");
  EXPECT_CODE(Filter(run, {0.0, kNaN, 0.0}, {0.0}, &fr), INVALID_ARGUMENT,
              "FilterRequest.state[1]");
  EXPECT_CODE(Filter(run, {0.0, 0.0}, {0.0}, &fr), INVALID_ARGUMENT, "FilterRequest.state");
  EXPECT_CODE(Filter(run, {0.0, 0.0, 0.0}, {0.0, 1.0}, &fr), INVALID_ARGUMENT,
              "FilterRequest.nominal_action");
}

TEST_F(SafetyFilterGrpcTest, CriticCheckpointIsLoadedAtConfigureFromAPath) {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() /
      ("cosafe_safety_filter_grpc_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string good = (dir / "safety.ckpt").string();
  const std::string bad = (dir / "garbage.ckpt").string();
  const std::string bytes = SafetyCheckpoint(spec_);
  std::ofstream(good, std::ios::binary) << bytes;
  std::ofstream(bad, std::ios::binary) << "not a checkpoint";

  sf::SafetyFilterConfig c = QConfig("r-ckpt");
  c.set_critic_checkpoint(good);
  sf::ConfigureResponse cr;
  ASSERT_TRUE(Configure(c, &cr).ok());
  EXPECT_EQ(cr.critic_version(), 1u);
  std::unique_ptr<safety::SafetyCritic> critic = IndependentCritic(spec_, bytes);
  const Eigen::Vector3d x(-1.0, 0.5, 0.0);
  sf::FilterResponse fr;
  ASSERT_TRUE(Filter("r-ckpt", {x[0], x[1], x[2]}, {0.3}, &fr).ok());
  ASSERT_TRUE(fr.has_q_nominal());
  EXPECT_NEAR(fr.q_nominal(), critic->Q(x, Eigen::VectorXd::Constant(1, 0.3)), 1e-9);
  EXPECT_EQ(fr.critic_version(), 1u);
  // A later PolicyUpdate replaces it.
  PublishCritic("r-ckpt", bytes, 2);
  ASSERT_TRUE(WaitFor([&] { return Stats("r-ckpt").critic_version() == 2u; }));

  c.set_critic_checkpoint((dir / "missing.ckpt").string());
  EXPECT_CODE(Configure(c), NOT_FOUND, (dir / "missing.ckpt").string());
  c.set_critic_checkpoint(bad);
  const grpc::Status s = Configure(c);
  EXPECT_FALSE(s.ok());
  EXPECT_THAT(s.error_message(), HasSubstr(bad));
  c.set_critic_checkpoint("run:abc");
  EXPECT_CODE(Configure(c), UNIMPLEMENTED, "metrics store");
  EXPECT_EQ(Stats("r-ckpt").critic_version(), 2u);  // failed Configures kept the run
  std::filesystem::remove_all(dir);
}

TEST_F(SafetyFilterGrpcTest, CbfQpIsWiredForTheMultiAgentWorld) {
  sf::SafetyFilterConfig c;
  c.set_run_id("r-cbf");
  c.set_mode(v1::SAFETY_MODE_CBF_QP);
  v1::MultiAgentEnv* env = c.mutable_environment()->mutable_multi_agent();
  env->set_num_agents(2);
  env->set_d_s_min(2.0);
  env->set_d_s_max(2.0);
  env->set_alpha_min(0.5);
  env->set_alpha_max(0.5);
  sf::ConfigureResponse cr;
  ASSERT_TRUE(Configure(c, &cr).ok());
  EXPECT_EQ(cr.act_dim(), 2);

  // Head-on: the ego at (6, 10) moving +3 m/s towards a neighbour at (13, 10).
  auto world_options = experiment::ToMultiAgentOptions(*env);
  ASSERT_TRUE(world_options.ok());
  auto world = std::move(sim::MultiAgentWorld::Create(*world_options)).value();
  sim::Scenario head_on;
  head_on.agents.resize(2);
  head_on.agents[0] = {{6, 10}, {16, 10}, {3, 0}, 2.0, 0.5};
  head_on.agents[1] = {{13, 10}, {4, 10}, {-3, 0}, 2.0, 0.5};
  Eigen::VectorXd obs;
  ASSERT_TRUE(world->ResetToScenario(head_on, &obs).ok());
  ASSERT_EQ(cr.state_dim(), obs.size());
  std::vector<double> state(obs.data(), obs.data() + obs.size());
  sf::FilterResponse fr;
  ASSERT_TRUE(Filter("r-cbf", state, {2.0, 0.0}, &fr).ok());
  ASSERT_EQ(fr.action_size(), 2);
  // Independent computation: the QP on the true states.
  auto qp_options = experiment::ToCbfQpFilterOptions(v1::CbfQpFilter(), *env);
  ASSERT_TRUE(qp_options.ok());
  auto qp = std::move(safety::CbfQpFilter::Create(*qp_options)).value();
  const std::vector<safety::AgentState2D> others{{{13, 10}, {-3, 0}}};
  const safety::Qp2Solution braking = qp.Filter({{6, 10}, {3, 0}}, {2.0, world_options->a_max},
                                                0.5, others, Eigen::Vector2d(2.0, 0.0));
  EXPECT_TRUE(fr.intervened());
  EXPECT_NEAR(fr.action(0), braking.a[0], 1e-9);
  EXPECT_NEAR(fr.action(1), braking.a[1], 1e-9);
  EXPECT_LT(fr.action(0), 0.0);  // brakes
  EXPECT_FALSE(fr.has_q_nominal());
  EXPECT_EQ(Stats("r-cbf").mode(), v1::SAFETY_MODE_CBF_QP);
  EXPECT_EQ(Stats("r-cbf").interventions(), 1);
  // On the double integrator: INVALID_ARGUMENT.
  c.mutable_environment()->mutable_double_integrator();
  EXPECT_CODE(Configure(c), INVALID_ARGUMENT, "environment.multi_agent");
}

TEST_F(SafetyFilterGrpcTest, ConfigureValidatesEveryFieldAndUnknownRunsAreNotFound) {
  sf::ConfigureRequest empty;
  sf::ConfigureResponse cr;
  EXPECT_CODE(stub_->Configure(Ctx().get(), empty, &cr), INVALID_ARGUMENT,
              "ConfigureRequest.config");
  sf::SafetyFilterConfig c = NoneConfig("");
  EXPECT_CODE(Configure(c), INVALID_ARGUMENT, "SafetyFilterConfig.run_id");
  c.set_run_id(std::string(300, 'r'));
  EXPECT_CODE(Configure(c), INVALID_ARGUMENT, "SafetyFilterConfig.run_id");
  c = NoneConfig("r");
  c.set_eps2(std::numeric_limits<double>::infinity());
  EXPECT_CODE(Configure(c), INVALID_ARGUMENT, "SafetyFilterConfig.eps2");
  c = NoneConfig("r");
  c.set_mode(static_cast<v1::SafetyMode>(42));
  EXPECT_CODE(Configure(c), INVALID_ARGUMENT, "SafetyFilterConfig.mode");
  c = NoneConfig("r");
  c.mutable_cbf_qp();
  EXPECT_CODE(Configure(c), INVALID_ARGUMENT, "SafetyFilterConfig.cbf_qp");
  c = NoneConfig("r");
  c.clear_environment();
  EXPECT_CODE(Configure(c), INVALID_ARGUMENT, "SafetyFilterConfig.environment");
  c = NoneConfig("r");
  c.set_critic_policy(std::string(300, 'p'));
  EXPECT_CODE(Configure(c), INVALID_ARGUMENT, "SafetyFilterConfig.critic_policy");
  c = NoneConfig("r");
  c.set_critic_checkpoint("/tmp/x");
  EXPECT_CODE(Configure(c), INVALID_ARGUMENT, "SafetyFilterConfig.critic_checkpoint");

  c = QConfig("r");
  c.mutable_environment()->mutable_double_integrator()->set_dt(0.1);  // differs from the spec's
  EXPECT_CODE(Configure(c), INVALID_ARGUMENT, "SafetyFilterConfig.environment");
  c = QConfig("r");
  c.clear_critic_kind();
  EXPECT_CODE(Configure(c), INVALID_ARGUMENT, "SafetyFilterConfig.critic_kind");
  c = QConfig("r");
  c.set_critic_kind(v1::SAFETY_AGENT_KIND_DQN);  // DQN on the double integrator's box actions
  EXPECT_CODE(Configure(c), INVALID_ARGUMENT, "SafetyFilterConfig.critic_kind");
  c = QConfig("r");
  c.clear_spec();
  c.mutable_environment()->mutable_double_integrator();
  EXPECT_CODE(Configure(c), UNIMPLEMENTED, "SafetyFilterConfig.spec");

  // Unknown runs: NOT_FOUND from every per-run RPC; empty ids INVALID_ARGUMENT.
  sf::GetStatsRequest gr;
  gr.set_run_id("nope");
  sf::SafetyFilterStats st;
  EXPECT_CODE(stub_->GetStats(Ctx().get(), gr, &st), NOT_FOUND, "nope");
  gr.clear_run_id();
  EXPECT_CODE(stub_->GetStats(Ctx().get(), gr, &st), INVALID_ARGUMENT, "GetStatsRequest.run_id");
  sf::SetEps2Request er;
  er.set_run_id("nope");
  sf::SetEps2Response eresp;
  EXPECT_CODE(stub_->SetEps2(Ctx().get(), er, &eresp), NOT_FOUND, "nope");
  sf::SearchEps2Request sr;
  sr.set_run_id("nope");
  sf::SearchEps2Response sresp;
  EXPECT_CODE(stub_->SearchEps2(Ctx().get(), sr, &sresp), NOT_FOUND, "nope");
  sf::FilterResponse fr;
  EXPECT_CODE(Filter("nope", {0.0, 0.0, 0.0}, {0.0}, &fr), NOT_FOUND, "nope");

  // SetEps2 / SearchEps2 on a NONE run: FAILED_PRECONDITION.
  ASSERT_TRUE(Configure(NoneConfig("r-none")).ok());
  er.set_run_id("r-none");
  EXPECT_CODE(stub_->SetEps2(Ctx().get(), er, &eresp), FAILED_PRECONDITION, "SAFETY_MODE_Q_FILTER");
  sr.set_run_id("r-none");
  EXPECT_CODE(stub_->SearchEps2(Ctx().get(), sr, &sresp), FAILED_PRECONDITION,
              "SAFETY_MODE_Q_FILTER");
}

// grpc.health.v1.HealthCheckRequest{service = name}; the callback API as in
// tests/proto/grpc_builtin_services_test.cc.
grpc::Status HealthCheck(const std::shared_ptr<grpc::Channel>& channel, const std::string& name,
                         std::string* reply) {
  grpc::GenericStub stub(channel);
  grpc::ClientContext context;
  proto_test::SetDeadline(context, std::chrono::seconds(10));
  const std::string request = std::string("\x0a", 1) + static_cast<char>(name.size()) + name;
  grpc::Slice slice(request);
  grpc::ByteBuffer request_buffer(&slice, 1);
  grpc::ByteBuffer response;
  std::promise<grpc::Status> done;
  stub.UnaryCall(&context, "/grpc.health.v1.Health/Check", grpc::StubOptions(), &request_buffer,
                 &response, [&done](grpc::Status status) { done.set_value(std::move(status)); });
  grpc::Status status = done.get_future().get();
  std::vector<grpc::Slice> slices;
  reply->clear();
  if (status.ok() && response.Dump(&slices).ok()) {
    for (const grpc::Slice& s : slices) {
      reply->append(reinterpret_cast<const char*>(s.begin()), s.size());
    }
  }
  return status;
}

TEST_F(SafetyFilterGrpcTest, HealthIsServingAndADeadPortIsUnavailableQuickly) {
  std::string reply;
  ASSERT_TRUE(HealthCheck(channel_, kSafetyFilterServiceName, &reply).ok());
  EXPECT_EQ(reply, std::string("\x08\x01", 2));  // SERVING

  auto dead = sf::SafetyFilter::NewStub(proto_test::LoopbackChannel(UnusedPort()));
  grpc::ClientContext context;
  proto_test::SetDeadline(context, std::chrono::milliseconds(500));
  sf::GetStatsRequest req;
  req.set_run_id("r");
  sf::SafetyFilterStats st;
  const auto start = Clock::now();
  const grpc::Status s = dead->GetStats(&context, req, &st);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAVAILABLE) << s.error_message();
  EXPECT_LT(Clock::now() - start, std::chrono::seconds(2));
}

#ifdef COSAFE_SAFETY_FILTER_BIN
TEST(SafetyFilterBinary, ListenModeServesGrpcAndExitsZeroOnSigterm) {
  int fds[2];
  ASSERT_EQ(pipe(fds), 0);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, fds[1], 1);
  posix_spawn_file_actions_adddup2(&actions, fds[1], 2);
  posix_spawn_file_actions_addclose(&actions, fds[0]);
  std::vector<std::string> args = {COSAFE_SAFETY_FILTER_BIN, "--listen", "127.0.0.1:0",
                                   "--domain", "7199"};
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid = -1;
  ASSERT_EQ(posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ), 0);
  posix_spawn_file_actions_destroy(&actions);
  close(fds[1]);

  std::string out;
  const auto end = Clock::now() + std::chrono::seconds(20);
  const std::string needle = "listening on 127.0.0.1:";
  while (Clock::now() < end) {
    const size_t at = out.find(needle);
    if (at != std::string::npos && out.find_first_not_of("0123456789", at + needle.size()) !=
                                       std::string::npos) {
      break;
    }
    pollfd p{fds[0], POLLIN, 0};
    if (poll(&p, 1, 200) <= 0) continue;
    char buf[4096];
    const ssize_t n = read(fds[0], buf, sizeof(buf));
    if (n <= 0) break;
    out.append(buf, static_cast<size_t>(n));
  }
  const size_t at = out.find(needle);
  ASSERT_NE(at, std::string::npos) << out;
  const int port = std::stoi(out.substr(at + needle.size()));
  ASSERT_GT(port, 0) << out;

  auto stub = sf::SafetyFilter::NewStub(proto_test::LoopbackChannel(port));
  sf::ConfigureRequest req;
  req.mutable_config()->set_run_id("r-bin");
  req.mutable_config()->mutable_environment()->mutable_double_integrator();
  grpc::ClientContext context;
  proto_test::SetDeadline(context, std::chrono::seconds(10));
  sf::ConfigureResponse resp;
  const grpc::Status s = stub->Configure(&context, req, &resp);
  EXPECT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(resp.act_dim(), 1);

  kill(pid, SIGTERM);
  int status = 0;
  const auto wait_end = Clock::now() + std::chrono::seconds(10);
  bool exited = false;
  while (Clock::now() < wait_end) {
    if (waitpid(pid, &status, WNOHANG) == pid) {
      exited = true;
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  if (!exited) {
    kill(pid, SIGKILL);
    waitpid(pid, &status, 0);
  }
  close(fds[0]);
  ASSERT_TRUE(exited) << out;
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0) << out;
}
#endif

}  // namespace
}  // namespace cosafe::services
