// safety-filter against a fake env side and a fake policy server on an
// inproc bus: the test publishes ObservationBatches and
// NominalActionBatches and checks every ActionBatch. The q_filter critic is
// an analytic fake, Q(x, u) = 1 - |x + u|; cbf_qp is checked against the
// CbfQpFilter run directly on the true states.
#include "services/safety_filter/safety_filter_service.h"

#include <cmath>
#include <limits>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/sim/multi_agent_world.h"
#include "libs/transport/bus.h"

namespace cosafe::services {
namespace {

using ::testing::HasSubstr;
using transport::ActionBatch;
using transport::NominalActionBatch;
using transport::ObservationBatch;
using transport::PolicyUpdate;

constexpr char kRun[] = "run-filter";
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Q(x, u) = 1 - |x + u| on 1-D x and u in [-1, 1]; pi_safe(x) = clamp(-x).
class AnalyticCritic final : public safety::SafetyCritic {
 public:
  double Q(const Eigen::VectorXd& x, const Eigen::VectorXd& u) override {
    return 1.0 - std::abs(x[0] + u[0]);
  }
  void SafeAction(const Eigen::VectorXd& x, Eigen::VectorXd* u) override {
    u->resize(1);
    (*u)[0] = std::clamp(-x[0], -1.0, 1.0);
  }
  double V(const Eigen::VectorXd& x) override {
    Eigen::VectorXd u;
    SafeAction(x, &u);
    return Q(x, u);
  }
  void GradV(const Eigen::VectorXd& x, Eigen::VectorXd* g) override {
    *g = Eigen::VectorXd::Zero(x.size());
  }
};

sim::Space Box1() { return sim::Space::Box(Eigen::VectorXd::Constant(1, -1.0), Eigen::VectorXd::Constant(1, 1.0)); }

struct Fixture {
  std::unique_ptr<transport::Bus> bus;
  std::unique_ptr<transport::Publisher<ObservationBatch>> obs;
  std::unique_ptr<transport::Publisher<NominalActionBatch>> nominal;
  std::unique_ptr<transport::Publisher<PolicyUpdate>> updates;
  std::unique_ptr<transport::Subscriber<ActionBatch>> actions;

  explicit Fixture(int domain) {
    transport::BusOptions bo;
    bo.domain_id = domain;
    bus = std::move(transport::CreateBus("inproc", bo)).value();
    obs = std::move(bus->CreatePublisher<ObservationBatch>(transport::kObservationTopic, "batch"))
              .value();
    nominal = std::move(bus->CreatePublisher<NominalActionBatch>(transport::kNominalActionTopic,
                                                                 "command"))
                  .value();
    updates = std::move(bus->CreatePublisher<PolicyUpdate>(transport::kPolicyUpdateTopic, "policy"))
                  .value();
    actions =
        std::move(bus->CreateSubscriber<ActionBatch>(transport::kActionTopic, "command")).value();
  }

  // Publishes the observation (unless empty) and the nominal action of
  // `step`, and takes the filter's answer.
  std::optional<ActionBatch> Filter(uint64_t step, const Eigen::MatrixXd& x,
                                    const Eigen::MatrixXd& u,
                                    absl::Duration wait = absl::Seconds(5)) {
    if (x.size() > 0) {
      ObservationBatch o;
      o.run_id = kRun;
      o.step = step;
      o.obs = x;
      o.episode_start.assign(static_cast<size_t>(x.cols()), 0);
      EXPECT_TRUE(obs->Publish(o).ok());
    }
    NominalActionBatch n;
    n.run_id = kRun;
    n.step = step;
    n.timestamp_ns = 77;
    n.policy_version = 4;
    n.action = u;
    EXPECT_TRUE(nominal->Publish(n).ok());
    return actions->Take(wait);
  }

  void PublishCritic(uint64_t version) {
    PolicyUpdate p;
    p.run_id = kRun;
    p.policy = "safety";
    p.version = version;
    p.checkpoint = {1};  // the fake factory ignores the bytes
    ASSERT_TRUE(updates->Publish(p).ok());
  }
};

template <typename Pred>
bool WaitFor(Pred pred, absl::Duration timeout = absl::Seconds(5)) {
  const absl::Time end = absl::Now() + timeout;
  while (absl::Now() < end) {
    if (pred()) return true;
    absl::SleepFor(absl::Milliseconds(2));
  }
  return pred();
}

SafetyFilterOptions QFilterOptions(double eps2) {
  SafetyFilterOptions o;
  o.run_id = kRun;
  o.mode = SafetyFilterMode::kQFilter;
  o.eps2 = eps2;
  o.critic_factory = [](const PolicyUpdate&) -> absl::StatusOr<std::unique_ptr<safety::SafetyCritic>> {
    return std::unique_ptr<safety::SafetyCritic>(new AnalyticCritic());
  };
  o.action_space = Box1();
  return o;
}

Eigen::MatrixXd Row(std::vector<double> v) {
  Eigen::MatrixXd m(1, static_cast<Eigen::Index>(v.size()));
  for (size_t i = 0; i < v.size(); ++i) m(0, static_cast<Eigen::Index>(i)) = v[i];
  return m;
}

TEST(SafetyFilterService, ModeNonePassesThroughAndReplacesNonFinite) {
  Fixture f(601);
  SafetyFilterOptions o;
  o.run_id = kRun;
  o.action_space = sim::Space::Box(Eigen::Vector2d(-1.0, 0.0), Eigen::Vector2d(1.0, 4.0));
  auto svc = std::move(SafetyFilterService::Create(f.bus.get(), o)).value();
  ASSERT_TRUE(svc->Start().ok());
  Eigen::MatrixXd u(2, 3);
  u << 0.5, -0.25, 3.0,  //
      1.0, 2.0, kNaN;
  std::optional<ActionBatch> a = f.Filter(0, Eigen::MatrixXd(), u);  // no observation needed
  ASSERT_TRUE(a.has_value());
  EXPECT_EQ(a->step, 0u);
  EXPECT_EQ(a->timestamp_ns, 77);
  EXPECT_EQ(a->policy_version, 4u);
  EXPECT_EQ(a->action(0, 0), 0.5);
  EXPECT_EQ(a->action(1, 0), 1.0);
  EXPECT_EQ(a->action(0, 1), -0.25);
  EXPECT_EQ(a->action(1, 1), 2.0);
  EXPECT_EQ(a->action(0, 2), 0.0);  // non-finite column: the box centre
  EXPECT_EQ(a->action(1, 2), 2.0);
  EXPECT_EQ(a->intervened, (std::vector<uint8_t>{0, 0, 1}));
  const SafetyFilterStats s = svc->stats();
  EXPECT_EQ(s.decisions, 3u);
  EXPECT_EQ(s.interventions, 1u);
  EXPECT_EQ(s.nonfinite_replaced, 1u);
  EXPECT_EQ(s.batches, 1u);
  svc->Stop();
}

TEST(SafetyFilterService, QFilterIntervenesExactlyWhenQIsAtMostEps2) {
  Fixture f(602);
  constexpr double kEps2 = 0.5;
  auto svc = std::move(SafetyFilterService::Create(f.bus.get(), QFilterOptions(kEps2))).value();
  ASSERT_TRUE(svc->Start().ok());
  f.PublishCritic(1);
  ASSERT_TRUE(WaitFor([&] { return svc->stats().critic_version == 1; }));
  // Q = 1 - |x + u|: 1.0, 0.6, 0.5 (= eps2: intervene), 0.2, 0.9, 0.0
  const Eigen::MatrixXd x = Row({0.0, 0.2, 0.25, -0.5, 0.6, -0.3});
  const Eigen::MatrixXd u = Row({0.0, 0.2, 0.25, -0.3, -0.5, -0.7});
  std::optional<ActionBatch> a = f.Filter(0, x, u);
  ASSERT_TRUE(a.has_value());
  int expected_interventions = 0;
  for (int i = 0; i < x.cols(); ++i) {
    const double q = 1.0 - std::abs(x(0, i) + u(0, i));
    const bool intervene = q <= kEps2;  // eq. 3.5
    expected_interventions += intervene ? 1 : 0;
    const double expected = intervene ? std::clamp(-x(0, i), -1.0, 1.0) : u(0, i);
    EXPECT_EQ(a->action(0, i), expected) << i;
    EXPECT_EQ(a->intervened[static_cast<size_t>(i)], intervene ? 1 : 0) << i;
  }
  EXPECT_EQ(expected_interventions, 3);
  EXPECT_EQ(svc->stats().interventions, 3u);
  EXPECT_EQ(svc->stats().decisions, 6u);
  EXPECT_EQ(svc->stats().unfiltered_no_critic, 0u);
  svc->Stop();
}

TEST(SafetyFilterService, QFilterReplacesNonFiniteBySafeActionAndSetEps2RejectsNaN) {
  Fixture f(603);
  auto svc = std::move(SafetyFilterService::Create(f.bus.get(), QFilterOptions(0.0))).value();
  ASSERT_TRUE(svc->Start().ok());
  f.PublishCritic(1);
  ASSERT_TRUE(WaitFor([&] { return svc->stats().critic_version == 1; }));
  std::optional<ActionBatch> a = f.Filter(0, Row({0.4, 0.1}), Row({kNaN, 0.2}));
  ASSERT_TRUE(a.has_value());
  EXPECT_EQ(a->action(0, 0), -0.4);  // pi_safe(x)
  EXPECT_EQ(a->action(0, 1), 0.2);   // Q = 0.7 > 0
  EXPECT_EQ(a->intervened, (std::vector<uint8_t>{1, 0}));
  EXPECT_EQ(svc->stats().nonfinite_replaced, 1u);

  EXPECT_TRUE(absl::IsInvalidArgument(svc->SetEps2(kNaN).status()));
  EXPECT_TRUE(
      absl::IsInvalidArgument(svc->SetEps2(std::numeric_limits<double>::infinity()).status()));
  EXPECT_EQ(svc->eps2(), 0.0);
  const absl::StatusOr<double> previous = svc->SetEps2(0.75);
  ASSERT_TRUE(previous.ok());
  EXPECT_EQ(*previous, 0.0);
  EXPECT_EQ(svc->eps2(), 0.75);
  a = f.Filter(1, Row({0.4, 0.1}), Row({0.0, 0.2}));  // Q = 0.6 and 0.7, both <= 0.75 now
  ASSERT_TRUE(a.has_value());
  EXPECT_EQ(a->action(0, 0), -0.4);
  EXPECT_EQ(a->action(0, 1), -0.1);
  EXPECT_EQ(a->intervened, (std::vector<uint8_t>{1, 1}));
  svc->Stop();
}

TEST(SafetyFilterService, QFilterWithoutCriticPassesThroughAndCounts) {
  Fixture f(604);
  auto svc = std::move(SafetyFilterService::Create(f.bus.get(), QFilterOptions(0.9))).value();
  ASSERT_TRUE(svc->Start().ok());
  std::optional<ActionBatch> a = f.Filter(0, Row({0.9, 0.0}), Row({0.9, kNaN}));
  ASSERT_TRUE(a.has_value());
  EXPECT_EQ(a->action(0, 0), 0.9);  // unfiltered (Q would be < 0.9)
  EXPECT_EQ(a->action(0, 1), 0.0);  // non-finite: fallback (box centre)
  EXPECT_EQ(a->intervened, (std::vector<uint8_t>{0, 1}));
  const SafetyFilterStats s = svc->stats();
  EXPECT_EQ(s.unfiltered_no_critic, 2u);
  EXPECT_EQ(s.nonfinite_replaced, 1u);
  // A late critic takes over from the next batch; an older version is ignored.
  f.PublishCritic(2);
  ASSERT_TRUE(WaitFor([&] { return svc->stats().critic_version == 2; }));
  f.PublishCritic(1);
  ASSERT_TRUE(WaitFor([&] { return svc->stats().stale_updates == 1; }));
  a = f.Filter(1, Row({0.9}), Row({0.9}));
  ASSERT_TRUE(a.has_value());
  EXPECT_EQ(a->action(0, 0), -0.9);
  EXPECT_EQ(svc->stats().critic_version, 2u);
  svc->Stop();
}

TEST(SafetyFilterService, NominalWithoutObservationIsDroppedAfterTheMatchTimeout) {
  Fixture f(605);
  SafetyFilterOptions o = QFilterOptions(0.0);
  o.match_timeout = absl::Milliseconds(50);
  auto svc = std::move(SafetyFilterService::Create(f.bus.get(), o)).value();
  ASSERT_TRUE(svc->Start().ok());
  EXPECT_FALSE(f.Filter(0, Eigen::MatrixXd(), Row({0.1}), absl::Milliseconds(300)).has_value());
  EXPECT_EQ(svc->stats().unmatched_nominal, 1u);
  // Observations of other steps stay in the window and match later.
  ObservationBatch later;
  later.run_id = kRun;
  later.step = 2;
  later.obs = Row({0.3});
  later.episode_start = {0};
  ASSERT_TRUE(f.obs->Publish(later).ok());
  std::optional<ActionBatch> a = f.Filter(1, Row({0.2}), Row({0.1}));
  ASSERT_TRUE(a.has_value());
  EXPECT_EQ(a->step, 1u);
  a = f.Filter(2, Eigen::MatrixXd(), Row({0.1}));
  ASSERT_TRUE(a.has_value());
  EXPECT_EQ(a->step, 2u);
  // Wrong sizes are rejected, not filtered.
  EXPECT_FALSE(f.Filter(3, Row({0.2, 0.3}), Row({0.1}), absl::Milliseconds(300)).has_value());
  EXPECT_EQ(svc->stats().rejected_nominal, 1u);
  svc->Stop();
}

// The multi-agent world of ch. 2 with two agents, fixed D_s and alpha.
sim::MultiAgentWorldOptions World() {
  sim::MultiAgentWorldOptions w;
  w.num_agents = 2;
  w.d_s_min = w.d_s_max = 2.0;
  w.alpha_min = w.alpha_max = 0.5;
  return w;
}

Eigen::VectorXd ObservationOf(const sim::Scenario& scenario) {
  auto world = std::move(sim::MultiAgentWorld::Create(World())).value();
  Eigen::VectorXd obs;
  EXPECT_TRUE(world->ResetToScenario(scenario, &obs).ok());
  return obs;
}

sim::Scenario TwoAgents(Eigen::Vector2d p0, Eigen::Vector2d v0, Eigen::Vector2d g0,
                        Eigen::Vector2d p1, Eigen::Vector2d v1, Eigen::Vector2d g1) {
  sim::Scenario s;
  s.agents.resize(2);
  s.agents[0] = {p0, g0, v0, 2.0, 0.5};
  s.agents[1] = {p1, g1, v1, 2.0, 0.5};
  return s;
}

TEST(SafetyFilterService, CbfQpIntervenesHeadOnAndNotWhenFarApart) {
  Fixture f(606);
  SafetyFilterOptions o;
  o.run_id = kRun;
  o.mode = SafetyFilterMode::kCbfQp;
  o.world = World();
  o.cbf_qp.dt = o.world.dt;
  o.cbf_qp.a_box = o.world.a_max;
  o.action_space = sim::Space::Box(Eigen::Vector2d(-2.0, -2.0), Eigen::Vector2d(2.0, 2.0));
  auto svc = std::move(SafetyFilterService::Create(f.bus.get(), o)).value();
  ASSERT_TRUE(svc->Start().ok());

  const sim::Scenario head_on = TwoAgents({6, 10}, {3, 0}, {16, 10}, {13, 10}, {-3, 0}, {4, 10});
  const sim::Scenario far = TwoAgents({2, 2}, {0, 0}, {6, 2}, {18, 18}, {0, 0}, {14, 18});
  Eigen::MatrixXd x(ObservationOf(head_on).size(), 3);
  x.col(0) = ObservationOf(head_on);
  x.col(1) = ObservationOf(far);
  x.col(2) = ObservationOf(head_on);
  Eigen::MatrixXd u(2, 3);
  u << 2.0, 1.0, kNaN,  //
      0.0, 0.5, 0.0;
  std::optional<ActionBatch> a = f.Filter(0, x, u);
  ASSERT_TRUE(a.has_value());
  EXPECT_EQ(a->intervened, (std::vector<uint8_t>{1, 0, 1}));
  EXPECT_EQ(a->action(0, 1), 1.0);
  EXPECT_EQ(a->action(1, 1), 0.5);

  // Independent computation: the QP on the true states.
  auto qp = std::move(safety::CbfQpFilter::Create(o.cbf_qp)).value();
  safety::AgentState2D ego{head_on.agents[0].start, head_on.agents[0].velocity};
  std::vector<safety::AgentState2D> others{{head_on.agents[1].start, head_on.agents[1].velocity}};
  const safety::SafetyModel model{2.0, o.world.a_max};
  const safety::Qp2Solution braking =
      qp.Filter(ego, model, 0.5, others, Eigen::Vector2d(2.0, 0.0));
  EXPECT_NEAR(a->action(0, 0), braking.a[0], 1e-9);
  EXPECT_NEAR(a->action(1, 0), braking.a[1], 1e-9);
  EXPECT_LT(a->action(0, 0), 0.0);  // brakes instead of accelerating into the neighbour
  const safety::Qp2Solution from_zero = qp.Filter(ego, model, 0.5, others, Eigen::Vector2d::Zero());
  EXPECT_NEAR(a->action(0, 2), from_zero.a[0], 1e-9);  // NaN: the QP with a_nom = 0
  EXPECT_NEAR(a->action(1, 2), from_zero.a[1], 1e-9);
  SafetyFilterStats s = svc->stats();
  EXPECT_EQ(s.interventions, 2u);
  EXPECT_EQ(s.nonfinite_replaced, 1u);

  // FilterOne (its own QP instance) gives the same answers.
  auto one = svc->FilterOne(x.col(0), Eigen::Vector2d(2.0, 0.0));
  ASSERT_TRUE(one.ok()) << one.status();
  EXPECT_TRUE(one->intervened);
  EXPECT_NEAR(one->action[0], braking.a[0], 1e-9);
  EXPECT_NEAR(one->action[1], braking.a[1], 1e-9);
  one = svc->FilterOne(x.col(0), Eigen::Vector2d(kNaN, 0.0));
  ASSERT_TRUE(one.ok());
  EXPECT_TRUE(one->nominal_nonfinite);
  EXPECT_NEAR(one->action[0], from_zero.a[0], 1e-9);
  EXPECT_NEAR(one->action[1], from_zero.a[1], 1e-9);
  EXPECT_TRUE(absl::IsInvalidArgument(
      svc->FilterOne(Eigen::VectorXd::Zero(3), Eigen::Vector2d::Zero()).status()));
  s = svc->stats();
  EXPECT_EQ(s.decisions, 5u);
  EXPECT_EQ(s.interventions, 4u);
  EXPECT_EQ(s.nonfinite_replaced, 2u);
  svc->Stop();
}

TEST(SafetyFilterService, OptionsAreValidatedNamingTheField) {
  Fixture f(607);
  SafetyFilterOptions o = QFilterOptions(kNaN);
  absl::Status s = SafetyFilterService::Create(f.bus.get(), o).status();
  EXPECT_TRUE(absl::IsInvalidArgument(s));
  EXPECT_THAT(std::string(s.message()), HasSubstr("SafetyFilterOptions.eps2"));
  o = QFilterOptions(0.0);
  o.critic_factory = nullptr;
  EXPECT_THAT(std::string(SafetyFilterService::Create(f.bus.get(), o).status().message()),
              HasSubstr("SafetyFilterOptions.critic_factory"));
  o = QFilterOptions(0.0);
  o.fallback_action = Eigen::VectorXd::Constant(1, 3.0);
  EXPECT_THAT(std::string(SafetyFilterService::Create(f.bus.get(), o).status().message()),
              HasSubstr("SafetyFilterOptions.fallback_action"));
  o = QFilterOptions(0.0);
  o.mode = SafetyFilterMode::kCbfQp;  // needs a 2-D box
  EXPECT_THAT(std::string(SafetyFilterService::Create(f.bus.get(), o).status().message()),
              HasSubstr("SafetyFilterOptions.action_space"));
  o = QFilterOptions(0.0);
  o.action_space = sim::Space();
  EXPECT_THAT(std::string(SafetyFilterService::Create(f.bus.get(), o).status().message()),
              HasSubstr("SafetyFilterOptions.action_space"));
  EXPECT_TRUE(SafetyFilterModeFromName("q_filter").ok());
  EXPECT_TRUE(absl::IsInvalidArgument(SafetyFilterModeFromName("qp").status()));
}

TEST(SafetyFilterService, FilterOneAppliesEq35CountsAndValidates) {
  Fixture f(608);
  SafetyFilterOptions o = QFilterOptions(0.5);
  o.observation_dim = 1;
  auto svc = std::move(SafetyFilterService::Create(f.bus.get(), o)).value();
  ASSERT_TRUE(svc->Start().ok());
  const Eigen::VectorXd x = Eigen::VectorXd::Constant(1, 0.2);
  EXPECT_TRUE(absl::IsFailedPrecondition(
      svc->FilterOne(x, Eigen::VectorXd::Constant(1, 0.0)).status()));  // no critic yet
  EXPECT_FALSE(svc->current_critic().has_value());
  f.PublishCritic(3);
  ASSERT_TRUE(WaitFor([&] { return svc->critic_version() == 3; }));
  ASSERT_TRUE(svc->current_critic().has_value());
  EXPECT_EQ(svc->current_critic()->version, 3u);

  // Q(0.2, 0.2) = 0.6 > 0.5: passes.
  auto r = svc->FilterOne(x, Eigen::VectorXd::Constant(1, 0.2));
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_FALSE(r->intervened);
  EXPECT_EQ(r->action[0], 0.2);
  EXPECT_DOUBLE_EQ(r->q_nominal, 0.6);
  EXPECT_EQ(r->critic_version, 3u);
  // Q(0.2, 0.4) = 0.4 <= 0.5: pi_safe(x) = -0.2.
  r = svc->FilterOne(x, Eigen::VectorXd::Constant(1, 0.4));
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE(r->intervened);
  EXPECT_EQ(r->action[0], -0.2);
  EXPECT_DOUBLE_EQ(r->q_nominal, 0.4);
  // Non-finite nominal: replaced by pi_safe(x), flagged, q unset (NaN).
  r = svc->FilterOne(x, Eigen::VectorXd::Constant(1, kNaN));
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE(r->intervened);
  EXPECT_TRUE(r->nominal_nonfinite);
  EXPECT_EQ(r->action[0], -0.2);
  EXPECT_TRUE(std::isnan(r->q_nominal));
  const SafetyFilterStats s = svc->stats();
  EXPECT_EQ(s.decisions, 3u);
  EXPECT_EQ(s.interventions, 2u);
  EXPECT_EQ(s.nonfinite_replaced, 1u);
  EXPECT_EQ(s.batches, 0u);

  auto bad = svc->FilterOne(Eigen::VectorXd::Zero(2), Eigen::VectorXd::Zero(1));
  EXPECT_TRUE(absl::IsInvalidArgument(bad.status()));
  EXPECT_THAT(bad.status().message(), HasSubstr("FilterRequest.state"));
  bad = svc->FilterOne(Eigen::VectorXd::Constant(1, kNaN), Eigen::VectorXd::Zero(1));
  EXPECT_TRUE(absl::IsInvalidArgument(bad.status()));
  EXPECT_THAT(bad.status().message(), HasSubstr("FilterRequest.state[0]"));
  bad = svc->FilterOne(x, Eigen::VectorXd::Zero(2));
  EXPECT_TRUE(absl::IsInvalidArgument(bad.status()));
  EXPECT_THAT(bad.status().message(), HasSubstr("FilterRequest.nominal_action"));
  EXPECT_EQ(svc->stats().decisions, 3u);
  svc->Stop();
}

TEST(SafetyFilterService, InitialCriticIsLoadedAtCreateAsVersionOne) {
  Fixture f(609);
  SafetyFilterOptions o = QFilterOptions(0.0);
  o.initial_critic = {1, 2, 3};
  auto svc = std::move(SafetyFilterService::Create(f.bus.get(), o)).value();
  EXPECT_EQ(svc->critic_version(), 1u);
  ASSERT_TRUE(svc->current_critic().has_value());
  EXPECT_EQ(svc->current_critic()->update->checkpoint, (std::vector<uint8_t>{1, 2, 3}));
  o.critic_factory =
      [](const PolicyUpdate&) -> absl::StatusOr<std::unique_ptr<safety::SafetyCritic>> {
    return absl::DataLossError("bad bytes");
  };
  auto failed = SafetyFilterService::Create(f.bus.get(), o);
  EXPECT_TRUE(absl::IsDataLoss(failed.status()));
  EXPECT_THAT(failed.status().message(), HasSubstr("initial_critic"));
  SafetyFilterOptions none;
  none.run_id = kRun;
  none.action_space = Box1();
  none.initial_critic = {1};
  EXPECT_TRUE(absl::IsInvalidArgument(SafetyFilterService::Create(f.bus.get(), none).status()));
}

}  // namespace
}  // namespace cosafe::services
