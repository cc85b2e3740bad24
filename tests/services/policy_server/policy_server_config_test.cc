// PolicyServerOptionsFromConfig: the options match what the embedded
// cluster builds from the same run (factories, spaces, seed stream), and
// every invalid field is refused with a message naming it.
#include "services/policy_server/policy_server_config.h"

#include <cmath>
#include <limits>
#include <memory>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "libs/experiment/spec_yaml.h"

namespace cosafe::services {
namespace {

using ::testing::HasSubstr;
namespace ev1 = ::cosafe::experiment::v1;
namespace pv1 = ::cosafe::policy::v1;

ev1::ExperimentSpec SmallSacSpec() {
  ev1::ExperimentSpec spec;
  spec.set_name("small-sac");
  spec.mutable_environment()->mutable_double_integrator()->set_max_acceleration(1.5);
  ev1::Algorithm* a = spec.mutable_algorithm();
  a->set_kind(ev1::ALGORITHM_KIND_SAC);
  a->mutable_sac()->set_buffer_size(100);
  a->mutable_sac()->add_net_arch(16);
  return spec;
}

pv1::PolicyServerConfig AlgorithmConfig() {
  pv1::PolicyServerConfig c;
  c.set_run_id("run-a");
  *c.mutable_algorithm() = SmallSacSpec().algorithm();
  *c.mutable_environment() = SmallSacSpec().environment();
  c.set_seed(42);
  return c;
}

TEST(PolicyServerConfig, AlgorithmAndEnvironmentBuildTheTaskPolicy) {
  pv1::PolicyServerConfig c = AlgorithmConfig();
  c.set_random_steps(7);
  c.set_deterministic(true);
  auto o = PolicyServerOptionsFromConfig(c);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->run_id, "run-a");
  EXPECT_EQ(o->primary_policy, "task");
  EXPECT_EQ(o->random_steps, 7);
  EXPECT_TRUE(o->deterministic);
  EXPECT_EQ(o->seed, core::DeriveSeed(42, 21));
  ASSERT_FALSE(o->action_space.is_discrete());
  ASSERT_EQ(o->action_space.dim(), 1);
  EXPECT_DOUBLE_EQ(o->action_space.high[0], 1.5);
  EXPECT_DOUBLE_EQ(o->action_space.low[0], -1.5);
  auto task = o->factory("task");
  ASSERT_TRUE(task.ok()) << task.status();
  EXPECT_EQ((*task)->name(), "sac");
  EXPECT_TRUE(absl::IsNotFound(o->factory("safety").status()));
}

TEST(PolicyServerConfig, QFilterSpecBuildsTaskAndSafety) {
  auto loaded =
      experiment::LoadSpecFile(std::string(COSAFE_SOURCE_DIR) + "/examples/quickstart.yaml");
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  pv1::PolicyServerConfig c;
  c.set_run_id("run-q");
  *c.mutable_spec() = loaded->spec;
  c.set_secondary_policy("safety");
  c.set_secondary_episode_probability(0.25);
  c.set_seed(3);
  auto o = PolicyServerOptionsFromConfig(c);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_TRUE(o->factory("task").ok());
  EXPECT_TRUE(o->factory("safety").ok());
  EXPECT_EQ(o->secondary_policy, "safety");
  EXPECT_DOUBLE_EQ(o->secondary_episode_probability, 0.25);
  EXPECT_EQ(o->seed, core::DeriveSeed(3, 21));
  // algorithm / environment equal to the spec's are accepted.
  *c.mutable_algorithm() = loaded->spec.algorithm();
  *c.mutable_environment() = loaded->spec.environment();
  EXPECT_TRUE(PolicyServerOptionsFromConfig(c).ok());
}

TEST(PolicyServerConfig, SpecAndDifferingFieldsAreRefused) {
  pv1::PolicyServerConfig c;
  c.set_run_id("run-s");
  *c.mutable_spec() = SmallSacSpec();
  ASSERT_TRUE(PolicyServerOptionsFromConfig(c).ok());
  *c.mutable_algorithm() = SmallSacSpec().algorithm();
  c.mutable_algorithm()->mutable_sac()->add_net_arch(8);
  auto s = PolicyServerOptionsFromConfig(c).status();
  EXPECT_TRUE(absl::IsInvalidArgument(s));
  EXPECT_THAT(s.message(), HasSubstr("PolicyServerConfig.algorithm"));
  c.clear_algorithm();
  c.mutable_environment()->mutable_dubins_car();
  s = PolicyServerOptionsFromConfig(c).status();
  EXPECT_TRUE(absl::IsInvalidArgument(s));
  EXPECT_THAT(s.message(), HasSubstr("PolicyServerConfig.environment"));
}

TEST(PolicyServerConfig, InvalidFieldsAreNamed) {
  struct Case {
    std::string field;
    void (*mutate)(pv1::PolicyServerConfig*);
  };
  const Case cases[] = {
      {"PolicyServerConfig.run_id", [](pv1::PolicyServerConfig* c) { c->clear_run_id(); }},
      {"PolicyServerConfig.run_id",
       [](pv1::PolicyServerConfig* c) { c->set_run_id(std::string(300, 'r')); }},
      {"PolicyServerConfig.algorithm", [](pv1::PolicyServerConfig* c) { c->clear_algorithm(); }},
      {"PolicyServerConfig.environment",
       [](pv1::PolicyServerConfig* c) { c->clear_environment(); }},
      {"PolicyServerConfig.secondary_policy",
       [](pv1::PolicyServerConfig* c) { c->set_secondary_policy("task"); }},
      {"PolicyServerConfig.secondary_episode_probability",
       [](pv1::PolicyServerConfig* c) {
         c->set_secondary_policy("safety");
         c->set_secondary_episode_probability(1.5);
       }},
      {"PolicyServerConfig.secondary_episode_probability",
       [](pv1::PolicyServerConfig* c) {
         c->set_secondary_policy("safety");
         c->set_secondary_episode_probability(std::numeric_limits<double>::quiet_NaN());
       }},
      {"PolicyServerConfig.secondary_episode_probability",
       [](pv1::PolicyServerConfig* c) { c->set_secondary_episode_probability(0.5); }},
      {"PolicyServerConfig.random_steps",
       [](pv1::PolicyServerConfig* c) { c->set_random_steps(-1); }},
      {"PolicyServerConfig.primary_policy",
       [](pv1::PolicyServerConfig* c) { c->set_primary_policy(std::string(257, 'p')); }},
  };
  for (const Case& k : cases) {
    pv1::PolicyServerConfig c = AlgorithmConfig();
    k.mutate(&c);
    const absl::Status s = PolicyServerOptionsFromConfig(c).status();
    EXPECT_TRUE(absl::IsInvalidArgument(s)) << k.field << ": " << s;
    EXPECT_THAT(s.message(), HasSubstr(k.field));
  }
}

}  // namespace
}  // namespace cosafe::services
