// env-sim against a fake policy side on an inproc bus: the test publishes
// the ActionBatches itself and checks every Observation and Transition
// against a VecEnv stepped directly with the same seed (bit for bit).
#include "services/env_sim/env_sim_service.h"

#include <algorithm>
#include <chrono>
#include <cstring>
#include <memory>
#include <optional>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "libs/sim/double_integrator_1d.h"
#include "libs/sim/vec_env.h"
#include "libs/transport/bus.h"

namespace cosafe::services {
namespace {

using ::testing::HasSubstr;
using transport::ActionBatch;
using transport::ObservationBatch;
using transport::TransitionBatch;

constexpr char kRun[] = "run-env";

sim::EnvFactory SmallDoubleIntegrator() {
  return []() -> absl::StatusOr<std::unique_ptr<sim::Env>> {
    sim::DoubleIntegrator1DOptions o;
    o.max_steps = 20;  // truncations (auto-reset) within the test
    auto env = sim::DoubleIntegrator1D::Create(o);
    if (!env.ok()) return env.status();
    return std::unique_ptr<sim::Env>(std::move(*env));
  };
}

bool SameBits(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  return a.rows() == b.rows() && a.cols() == b.cols() &&
         (a.size() == 0 || std::memcmp(a.data(), b.data(), sizeof(double) * a.size()) == 0);
}

struct Fixture {
  std::unique_ptr<transport::Bus> bus;
  std::unique_ptr<transport::Subscriber<ObservationBatch>> obs;
  std::unique_ptr<transport::Subscriber<TransitionBatch>> transitions;
  std::unique_ptr<transport::Publisher<ActionBatch>> actions;

  explicit Fixture(int domain, transport::QosProfile transition_qos = transport::QosProfile::Batch()) {
    transport::BusOptions bo;
    bo.domain_id = domain;
    bus = std::move(transport::CreateBus("inproc", bo)).value();
    obs = std::move(bus->CreateSubscriber<ObservationBatch>(transport::kObservationTopic, "batch"))
              .value();
    transitions = std::move(bus->CreateSubscriber<TransitionBatch>(transport::kTransitionTopic,
                                                                   transition_qos))
                      .value();
    actions =
        std::move(bus->CreatePublisher<ActionBatch>(transport::kActionTopic, "command")).value();
  }
};

EnvSimOptions Options(int num_envs, uint64_t seed, int64_t max_transitions) {
  EnvSimOptions o;
  o.run_id = kRun;
  o.env_id = 3;
  o.factory = SmallDoubleIntegrator();
  o.num_envs = num_envs;
  o.seed = seed;
  o.max_transitions = max_transitions;
  return o;
}

ActionBatch MakeAction(uint64_t step, const Eigen::MatrixXd& a, uint32_t env_id = 3) {
  ActionBatch b;
  b.run_id = kRun;
  b.env_id = env_id;
  b.step = step;
  b.policy_version = 7;
  b.action = a;
  b.intervened.assign(static_cast<size_t>(a.cols()), 0);
  for (Eigen::Index i = 0; i < a.cols(); i += 2) b.intervened[static_cast<size_t>(i)] = 1;
  return b;
}

TEST(EnvSimService, ObservationsAndTransitionsMatchADirectVecEnvBitForBit) {
  constexpr int kN = 3;
  constexpr int kSteps = 60;
  Fixture f(401);
  auto svc = EnvSimService::Create(f.bus.get(), Options(kN, 42, kN * kSteps));
  ASSERT_TRUE(svc.ok()) << svc.status();
  ASSERT_TRUE((*svc)->Start().ok());

  auto ref = std::move(sim::VecEnv::Create(SmallDoubleIntegrator(), {kN, 42})).value();
  Eigen::MatrixXd ref_obs;
  ASSERT_TRUE(ref->Reset(&ref_obs).ok());
  std::vector<uint8_t> ref_starts(kN, 1);
  sim::VecStepResult r;
  core::RandomStream rng(5);
  for (int k = 0; k < kSteps; ++k) {
    std::optional<ObservationBatch> o = f.obs->Take(absl::Seconds(5));
    ASSERT_TRUE(o.has_value()) << "step " << k;
    EXPECT_EQ(o->run_id, kRun);
    EXPECT_EQ(o->env_id, 3u);
    EXPECT_EQ(o->step, static_cast<uint64_t>(k));
    EXPECT_TRUE(SameBits(o->obs, ref_obs)) << "step " << k;
    EXPECT_EQ(o->episode_start, ref_starts) << "step " << k;

    Eigen::MatrixXd a(1, kN);
    for (int i = 0; i < kN; ++i) a(0, i) = rng.Uniform(-3.0, 3.0);  // beyond +-2: clipped
    ASSERT_TRUE(f.actions->Publish(MakeAction(static_cast<uint64_t>(k), a)).ok());
    Eigen::MatrixXd clipped = a;
    for (int i = 0; i < kN; ++i) clipped(0, i) = std::clamp(a(0, i), -2.0, 2.0);
    ASSERT_TRUE(ref->Step(clipped, &r).ok());

    std::optional<TransitionBatch> t = f.transitions->Take(absl::Seconds(5));
    ASSERT_TRUE(t.has_value()) << "step " << k;
    EXPECT_EQ(t->step, static_cast<uint64_t>(k));
    EXPECT_EQ(t->env_id, 3u);
    EXPECT_EQ(t->policy_version, 7u);
    EXPECT_TRUE(SameBits(t->obs, ref_obs));
    EXPECT_TRUE(SameBits(t->action, clipped));
    EXPECT_TRUE(SameBits(t->reward, r.rewards));
    EXPECT_EQ(t->terminated, r.terminated);
    EXPECT_EQ(t->truncated, r.truncated);
    for (int i = 0; i < kN; ++i) {
      const auto ui = static_cast<size_t>(i);
      const bool ended = r.terminated[ui] || r.truncated[ui];
      const Eigen::VectorXd next = ended ? r.final_observations.col(i) : r.observations.col(i);
      EXPECT_TRUE(SameBits(t->next_obs.col(i), next)) << "step " << k << " instance " << i;
      EXPECT_EQ(t->cost[i], r.infos[ui].cost);
      EXPECT_EQ(t->unsafe[ui], r.infos[ui].unsafe ? 1 : 0);
      EXPECT_EQ(t->signed_distance[i], r.infos[ui].signed_distance);
      EXPECT_EQ(t->intervened[ui], i % 2 == 0 ? 1 : 0);
      ref_starts[ui] = ended ? 1 : 0;
    }
    ref_obs = r.observations;
  }
  // max_transitions reached: no further observation, done.
  EXPECT_FALSE(f.obs->Take(absl::Milliseconds(200)).has_value());
  EXPECT_TRUE((*svc)->WaitUntilDone(absl::Seconds(5)).ok());
  const EnvSimStats s = (*svc)->stats();
  EXPECT_EQ(s.vector_steps, static_cast<uint64_t>(kSteps));
  EXPECT_EQ(s.transitions, static_cast<uint64_t>(kN * kSteps));
  EXPECT_EQ(s.episodes, static_cast<uint64_t>(ref->episodes_finished()));
  EXPECT_GE(s.episodes, 6u);  // T = 20: at least the truncations
  EXPECT_EQ(s.stale_actions, 0u);
  EXPECT_EQ(s.rejected_actions, 0u);
  (*svc)->Stop();
}

TEST(EnvSimService, StaleAndMismatchedActionsAreCountedAndIgnored) {
  Fixture f(402);
  auto svc = std::move(EnvSimService::Create(f.bus.get(), Options(2, 1, 0))).value();
  ASSERT_TRUE(svc->Start().ok());
  ASSERT_TRUE(f.obs->Take(absl::Seconds(5)).has_value());
  const Eigen::MatrixXd a = Eigen::MatrixXd::Constant(1, 2, 0.5);
  ASSERT_TRUE(f.actions->Publish(MakeAction(5, a)).ok());                           // stale step
  ASSERT_TRUE(f.actions->Publish(MakeAction(0, a, /*env_id=*/9)).ok());             // filtered by the bus
  ASSERT_TRUE(f.actions->Publish(MakeAction(0, Eigen::MatrixXd::Zero(1, 3))).ok());  // wrong size
  ASSERT_TRUE(f.actions->Publish(MakeAction(0, Eigen::MatrixXd::Zero(2, 2))).ok());  // wrong dim
  ActionBatch other_run = MakeAction(0, a);
  other_run.run_id = "another-run";
  ASSERT_TRUE(f.actions->Publish(other_run).ok());  // filtered by the bus
  EXPECT_FALSE(f.transitions->Take(absl::Milliseconds(300)).has_value());
  EnvSimStats s = svc->stats();
  EXPECT_EQ(s.stale_actions, 1u);
  EXPECT_EQ(s.rejected_actions, 2u);  // another env_id never reaches the service
  EXPECT_EQ(s.vector_steps, 0u);
  // The right action still moves the env.
  ASSERT_TRUE(f.actions->Publish(MakeAction(0, a)).ok());
  std::optional<TransitionBatch> t = f.transitions->Take(absl::Seconds(5));
  ASSERT_TRUE(t.has_value());
  EXPECT_EQ(t->step, 0u);
  std::optional<ObservationBatch> o = f.obs->Take(absl::Seconds(5));
  ASSERT_TRUE(o.has_value());
  EXPECT_EQ(o->step, 1u);
  // A duplicate of the answered step is stale now.
  ASSERT_TRUE(f.actions->Publish(MakeAction(0, a)).ok());
  EXPECT_FALSE(f.transitions->Take(absl::Milliseconds(200)).has_value());
  EXPECT_EQ(svc->stats().stale_actions, 2u);
  EXPECT_TRUE(absl::IsDeadlineExceeded(svc->WaitUntilDone(absl::Milliseconds(10))));
  svc->Stop();
  EXPECT_TRUE(absl::IsCancelled(svc->WaitUntilDone(absl::Seconds(1))));
}

TEST(EnvSimService, StopWithSamplesInFlightReturnsPromptly) {
  // A learner that never takes: its 2-sample queue fills and the env-sim is
  // back-pressured on the Transition publish.
  transport::QosProfile tiny = transport::QosProfile::Batch();
  tiny.max_queue = 2;
  Fixture f(403, tiny);
  auto svc = std::move(EnvSimService::Create(f.bus.get(), Options(4, 2, 0))).value();
  ASSERT_TRUE(svc->Start().ok());
  for (uint64_t k = 0; k < 3; ++k) {
    std::optional<ObservationBatch> o = f.obs->Take(absl::Seconds(5));
    ASSERT_TRUE(o.has_value()) << k;
    ASSERT_TRUE(f.actions->Publish(MakeAction(k, Eigen::MatrixXd::Zero(1, 4))).ok());
  }
  EXPECT_FALSE(f.obs->Take(absl::Milliseconds(300)).has_value());  // blocked on step 2's transition
  EXPECT_GT(svc->stats().publish_retries, 0u);
  const auto t0 = std::chrono::steady_clock::now();
  svc->Stop();
  const auto took = std::chrono::steady_clock::now() - t0;
  EXPECT_LT(took, std::chrono::milliseconds(500));
  EXPECT_EQ(svc->stats().vector_steps, 3u);  // step 2 moved the env, its transition is blocked
  EXPECT_TRUE(absl::IsCancelled(svc->WaitUntilDone(absl::Seconds(1))));
}

TEST(EnvSimService, BackPressureBeyondPublishTimeoutFailsTheService) {
  transport::QosProfile tiny = transport::QosProfile::Batch();
  tiny.max_queue = 1;
  Fixture f(404, tiny);
  EnvSimOptions o = Options(1, 3, 0);
  o.publish_timeout = absl::Milliseconds(200);
  auto svc = std::move(EnvSimService::Create(f.bus.get(), o)).value();
  ASSERT_TRUE(svc->Start().ok());
  for (uint64_t k = 0; k < 2; ++k) {
    ASSERT_TRUE(f.obs->Take(absl::Seconds(5)).has_value());
    ASSERT_TRUE(f.actions->Publish(MakeAction(k, Eigen::MatrixXd::Zero(1, 1))).ok());
  }
  const absl::Status s = svc->WaitUntilDone(absl::Seconds(5));
  EXPECT_TRUE(absl::IsDeadlineExceeded(s)) << s;
  EXPECT_THAT(std::string(s.message()), HasSubstr(transport::kTransitionTopic));
  ASSERT_TRUE(svc->Outcome().has_value());
  svc->Stop();
}

TEST(EnvSimService, ResendsTheObservationWhenNoActionArrives) {
  Fixture f(405);
  EnvSimOptions o = Options(1, 4, 0);
  o.resend_interval = absl::Milliseconds(100);
  auto svc = std::move(EnvSimService::Create(f.bus.get(), o)).value();
  ASSERT_TRUE(svc->Start().ok());
  std::optional<ObservationBatch> first = f.obs->Take(absl::Seconds(5));
  std::optional<ObservationBatch> again = f.obs->Take(absl::Seconds(5));
  ASSERT_TRUE(first.has_value());
  ASSERT_TRUE(again.has_value());
  EXPECT_EQ(again->step, 0u);
  EXPECT_TRUE(SameBits(first->obs, again->obs));
  EXPECT_EQ(again->episode_start, first->episode_start);
  EXPECT_GE(svc->stats().resent_observations, 1u);
  svc->Stop();
}

// Resends of one step back off: 100, 200, 400, 800 ms after the last one,
// so 1.7 s without an answer gives 4 resends (a fixed interval would give
// 17), and an answer resets the interval.
TEST(EnvSimService, ResendsOfOneStepBackOffAndAnAnswerResetsThem) {
  Fixture f(406);
  EnvSimOptions o = Options(1, 4, 0);
  o.resend_interval = absl::Milliseconds(100);
  auto svc = std::move(EnvSimService::Create(f.bus.get(), o)).value();
  ASSERT_TRUE(svc->Start().ok());
  absl::SleepFor(absl::Milliseconds(1700));
  const uint64_t resent = svc->stats().resent_observations;
  EXPECT_GE(resent, 3u);
  EXPECT_LE(resent, 5u) << "resends of one step must back off";
  while (f.obs->Take(absl::ZeroDuration()).has_value()) {
  }
  ASSERT_TRUE(f.actions->Publish(MakeAction(0, Eigen::MatrixXd::Zero(1, 1))).ok());
  std::optional<ObservationBatch> next = f.obs->Take(absl::Seconds(5));
  ASSERT_TRUE(next.has_value());
  EXPECT_EQ(next->step, 1u);
  // The next step is resent after 100 ms again, not after the backed-off 1.6 s.
  std::optional<ObservationBatch> again = f.obs->Take(absl::Milliseconds(600));
  ASSERT_TRUE(again.has_value()) << "the back-off must reset after an answer";
  EXPECT_EQ(again->step, 1u);
  svc->Stop();
}

TEST(EnvSimService, StartWaitsForTheLearnersSubscriptionAndFailsClearlyWithoutIt) {
  // No subscriber of the Transition topic on this domain: Start refuses.
  transport::BusOptions bo;
  bo.domain_id = 977;
  auto bus = std::move(transport::CreateBus("inproc", bo)).value();
  auto obs = std::move(bus->CreateSubscriber<ObservationBatch>(transport::kObservationTopic, "batch"))
                 .value();
  EnvSimOptions o = Options(2, 1, 0);
  o.match_timeout = absl::Milliseconds(100);
  auto lonely = std::move(EnvSimService::Create(bus.get(), o)).value();
  const absl::Status s = lonely->Start();
  EXPECT_TRUE(absl::IsFailedPrecondition(s)) << s;
  EXPECT_THAT(std::string(s.message()), HasSubstr("cosafe_transition"));
  EXPECT_FALSE(obs->Take(absl::Milliseconds(50)).has_value()) << "published before matching";
  // With the learner's subscription present, Start goes ahead.
  Fixture f(978);
  auto svc = std::move(EnvSimService::Create(f.bus.get(), o)).value();
  ASSERT_TRUE(svc->Start().ok());
  EXPECT_TRUE(f.obs->Take(absl::Seconds(5)).has_value());
  svc->Stop();
}

TEST(EnvSimService, OptionsAreValidatedNamingTheField) {
  Fixture f(406);
  EnvSimOptions o = Options(0, 0, 0);
  absl::Status s = EnvSimService::Create(f.bus.get(), o).status();
  EXPECT_TRUE(absl::IsInvalidArgument(s));
  EXPECT_THAT(std::string(s.message()), HasSubstr("EnvSimOptions.num_envs"));
  o = Options(1, 0, 0);
  o.run_id.clear();
  EXPECT_THAT(std::string(EnvSimService::Create(f.bus.get(), o).status().message()),
              HasSubstr("EnvSimOptions.run_id"));
  o = Options(1, 0, -1);
  EXPECT_THAT(std::string(EnvSimService::Create(f.bus.get(), o).status().message()),
              HasSubstr("EnvSimOptions.max_transitions"));
  o = Options(1, 0, 0);
  o.factory = nullptr;
  EXPECT_THAT(std::string(EnvSimService::Create(f.bus.get(), o).status().message()),
              HasSubstr("EnvSimOptions.factory"));
  o = Options(1, 0, 0);
  o.action_topic = "bad topic";
  EXPECT_THAT(std::string(EnvSimService::Create(f.bus.get(), o).status().message()),
              HasSubstr("EnvSimOptions.action_topic"));
  EXPECT_TRUE(absl::IsInvalidArgument(EnvSimService::Create(nullptr, Options(1, 0, 0)).status()));
  auto svc = std::move(EnvSimService::Create(f.bus.get(), Options(1, 0, 0))).value();
  ASSERT_TRUE(svc->Start().ok());
  EXPECT_TRUE(absl::IsFailedPrecondition(svc->Start()));
  svc->Stop();
  svc->Stop();  // idempotent
}

}  // namespace
}  // namespace cosafe::services
