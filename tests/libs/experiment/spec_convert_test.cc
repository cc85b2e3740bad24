#include "libs/experiment/spec_convert.h"

#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/experiment/spec_validate.h"
#include "libs/experiment/spec_yaml.h"
#include "libs/rl/dqn.h"
#include "libs/rl/sac.h"

namespace cosafe::experiment {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

absl::StatusOr<LoadedSpec> Example(const std::string& name) {
  return LoadSpecFile(std::string(COSAFE_EXAMPLES_DIR) + "/" + name);
}

TEST(SpecConvertTest, DoubleIntegratorDefaultsAreTheThesisValues) {
  absl::StatusOr<sim::DoubleIntegrator1DOptions> o =
      ToDoubleIntegratorOptions(v1::DoubleIntegratorEnv());
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->dt, 0.05);
  EXPECT_EQ(o->max_steps, 200);
  EXPECT_EQ(o->safe_position, 2.0);
  EXPECT_EQ(o->safe_velocity, 3.0);
  EXPECT_EQ(o->max_position, 4.0);
  EXPECT_EQ(o->max_velocity, 5.0);
  EXPECT_EQ(o->max_acceleration, 2.0);
  EXPECT_EQ(o->goal_position, 1.8);
  EXPECT_TRUE(o->terminate_on_unsafe);
}

TEST(SpecConvertTest, OtherEnvironmentDefaults) {
  auto d = ToDubinsCarOptions(v1::DubinsCarEnv());
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_EQ(d->dt, 0.05);
  EXPECT_EQ(d->max_steps, 200);
  EXPECT_EQ(d->speed, 1.2);
  EXPECT_EQ(d->max_turn_rate, 3.0);
  EXPECT_EQ(d->keep_out_radius, 1.0);
  auto l = ToSoftLimbOptions(v1::SoftLimbEnv());
  ASSERT_TRUE(l.ok()) << l.status();
  EXPECT_EQ(l->decision_period_s, 0.1);
  EXPECT_EQ(l->sensor_period_s, 0.02);
  EXPECT_EQ(l->unsafe_angle_deg, 30.0);
  EXPECT_EQ(l->action_mode, sim::SoftLimbActionMode::kDiscrete);
  auto m = ToMultiAgentOptions(v1::MultiAgentEnv());
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ(m->num_agents, 2);
  EXPECT_EQ(m->dt, 0.05);
  EXPECT_EQ(m->max_steps, 400);
  EXPECT_EQ(m->frame_stack, 3);
  EXPECT_EQ(m->co_safe_epsilon, 0.1);
}

TEST(SpecConvertTest, SetFieldsOverrideDefaults) {
  v1::DoubleIntegratorEnv e;
  e.set_dt(0.1);
  e.set_random_start(false);
  e.set_start_position(0.5);
  auto o = ToDoubleIntegratorOptions(e);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->dt, 0.1);
  EXPECT_FALSE(o->random_start);
  EXPECT_EQ(o->start_position, 0.5);
  EXPECT_EQ(o->max_steps, 200);
  v1::SoftLimbEnv l;
  l.set_action_mode(v1::SOFT_LIMB_ACTION_MODE_CONTINUOUS);
  l.add_target_theta_deg(10.0);
  l.add_target_theta_deg(-5.0);
  auto lo = ToSoftLimbOptions(l);
  ASSERT_TRUE(lo.ok()) << lo.status();
  EXPECT_EQ(lo->action_mode, sim::SoftLimbActionMode::kContinuous);
  EXPECT_EQ(lo->target_theta_deg[0], 10.0);
  EXPECT_EQ(lo->target_theta_deg[1], -5.0);
}

TEST(SpecConvertTest, MultiAgentPerAgentAMaxRangeMaps) {
  v1::MultiAgentEnv e;
  auto homogeneous = ToMultiAgentOptions(e);
  ASSERT_TRUE(homogeneous.ok()) << homogeneous.status();
  EXPECT_EQ(homogeneous->a_max_min, 0.0);  // 0 = a_max: every agent a_max
  EXPECT_EQ(homogeneous->a_max_max, 0.0);
  e.set_a_max(3.0);
  e.set_a_max_min(1.0);
  e.set_a_max_max(3.0);
  auto o = ToMultiAgentOptions(e);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->a_max, 3.0);
  EXPECT_EQ(o->a_max_min, 1.0);
  EXPECT_EQ(o->a_max_max, 3.0);
  e.set_a_max_max(3.5);  // beyond the ego's action space
  auto bad = ToMultiAgentOptions(e);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(bad.status().message(), HasSubstr("environment.multi_agent: a_max_max"));
  absl::StatusOr<LoadedSpec> r = Example("cosafe_heterogeneous.yaml");
  ASSERT_TRUE(r.ok()) << r.status();
  auto h = ToMultiAgentOptions(r->spec.environment().multi_agent());
  ASSERT_TRUE(h.ok()) << h.status();
  EXPECT_EQ(h->num_agents, 4);
  EXPECT_EQ(h->a_max, 3.0);
  EXPECT_EQ(h->a_max_min, 1.0);
  EXPECT_EQ(h->a_max_max, 3.0);
  EXPECT_EQ(h->d_s_min, 2.0);
  EXPECT_EQ(h->d_s_max, 5.0);
}

TEST(SpecConvertTest, EnvironmentCreateRejectsBadOptionsWithThePath) {
  v1::DoubleIntegratorEnv e;
  e.set_dt(-1.0);
  auto o = ToDoubleIntegratorOptions(e);
  ASSERT_FALSE(o.ok());
  EXPECT_EQ(o.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(o.status().message(), HasSubstr("environment.double_integrator: "));
  // The estimated alpha source maps (the world's estimator options are checked).
  v1::MultiAgentEnv m;
  m.set_alpha_source(v1::ALPHA_SOURCE_ESTIMATED);
  auto estimated = ToMultiAgentOptions(m);
  ASSERT_TRUE(estimated.ok()) << estimated.status();
  EXPECT_EQ(estimated->alpha_source, sim::AlphaSource::kEstimated);
  m.mutable_alpha_estimator()->set_forgetting(0.0);
  auto bad = ToMultiAgentOptions(m);
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(bad.status().message(),
              HasSubstr("environment.multi_agent: alpha_estimator.forgetting"));
}

TEST(SpecConvertTest, EnvFactoryBuildsEveryEnvironment) {
  v1::Environment env;
  EXPECT_FALSE(MakeEnvFactory(env).ok());
  env.mutable_double_integrator();
  auto f = MakeEnvFactory(env);
  ASSERT_TRUE(f.ok()) << f.status();
  auto instance = (*f)();
  ASSERT_TRUE(instance.ok()) << instance.status();
  EXPECT_EQ((*instance)->name(), "double_integrator_1d");
  env.mutable_dubins_car();
  EXPECT_EQ((*(*MakeEnvFactory(env))())->name(), "dubins_car");
  env.mutable_soft_limb();
  EXPECT_EQ((*(*MakeEnvFactory(env))())->name(), "soft_limb");
  env.mutable_multi_agent()->set_num_agents(3);
  auto world = (*(*MakeEnvFactory(env))())->name();
  EXPECT_EQ(world, "multi_agent_world");
}

TEST(SpecConvertTest, CurriculumStageOverridesTheWorld) {
  absl::StatusOr<LoadedSpec> r = Example("cosafe_2agents.yaml");
  ASSERT_TRUE(r.ok()) << r.status();
  const std::vector<v1::CurriculumStage> stages = Stages(r->spec);
  ASSERT_EQ(stages.size(), 2u);
  auto s1 = ToMultiAgentOptions(r->spec.environment().multi_agent(), &stages[0]);
  auto s2 = ToMultiAgentOptions(r->spec.environment().multi_agent(), &stages[1]);
  ASSERT_TRUE(s1.ok() && s2.ok());
  EXPECT_EQ(s1->lambda_progress, 1.0);
  EXPECT_FALSE(s1->use_safety_rewards);
  EXPECT_EQ(s2->lambda_progress, 10.0);
  EXPECT_TRUE(s2->use_safety_rewards);
  auto t = ToTrainerOptions(r->spec, 1, 0);
  ASSERT_TRUE(t.ok()) << t.status();
  EXPECT_EQ(t->total_steps, 5000000);
  EXPECT_EQ(t->eval_seed, 1000u);
  EXPECT_FALSE(ToTrainerOptions(r->spec, 2, 0).ok());
  auto ppo = ToPpoOptions(r->spec.algorithm().ppo(), 7, r->spec.num_envs());
  ASSERT_TRUE(ppo.ok()) << ppo.status();
  EXPECT_THAT(ppo->policy_hidden, ElementsAre(256, 256, 256));
  EXPECT_EQ(ppo->n_steps, 1024);
  EXPECT_EQ(ppo->seed, 7u);
  auto cbf = ToCbfQpFilterOptions(r->spec.safety().cbf_qp(), r->spec.environment().multi_agent());
  ASSERT_TRUE(cbf.ok()) << cbf.status();
  EXPECT_EQ(cbf->dt, 0.05);
  EXPECT_EQ(cbf->a_box, 2.0);
}

TEST(SpecConvertTest, QuickstartConvertsToLibraryOptions) {
  absl::StatusOr<LoadedSpec> r = Example("quickstart.yaml");
  ASSERT_TRUE(r.ok()) << r.status();
  const v1::ExperimentSpec& s = r->spec;
  auto env = ToDoubleIntegratorOptions(s.environment().double_integrator());
  ASSERT_TRUE(env.ok());
  EXPECT_EQ(env->dt, 0.05);
  EXPECT_EQ(env->max_steps, 200);
  auto task = ToSacOptions(s.algorithm().sac(), 3);
  ASSERT_TRUE(task.ok()) << task.status();
  EXPECT_THAT(task->net_arch, ElementsAre(64, 64));
  EXPECT_EQ(task->batch_size, 256);
  EXPECT_EQ(task->seed, 3u);
  EXPECT_EQ(task->learning_rate, 3e-4);
  auto safe = ToSafetySacOptions(s.safety().q_filter(), 4);
  ASSERT_TRUE(safe.ok()) << safe.status();
  EXPECT_EQ(safe->gamma, 0.99);
  EXPECT_FALSE(ToSafetyDqnOptions(s.safety().q_filter(), 4).ok());
  auto reward = ToSafetyRewardOptions(s.safety().q_filter(), s.environment());
  ASSERT_TRUE(reward.ok()) << reward.status();
  EXPECT_EQ(reward->horizon, 200);
  EXPECT_EQ(reward->gamma, 0.99);
  auto q = ToQFilterSettings(s.safety().q_filter(), s.environment());
  ASSERT_TRUE(q.ok());
  EXPECT_TRUE(q->gate);
  EXPECT_EQ(q->unsafe_loss_weight, 1.0);
  EXPECT_FALSE(q->filter_during_training);
  auto eps2 = ToEps2Setting(s.safety().q_filter().eps2(), s.environment(), 5);
  ASSERT_TRUE(eps2.ok()) << eps2.status();
  EXPECT_TRUE(eps2->search);
  EXPECT_GE(eps2->alg1.restarts, 20);
  EXPECT_EQ(eps2->alg1.t_max, 200);
  EXPECT_EQ(eps2->alg1.seed, 5u);
  auto eval = ToEvalOptions(s, 11);
  ASSERT_TRUE(eval.ok());
  EXPECT_EQ(eval->episodes, 100);
  EXPECT_EQ(eval->seed, 11u);
  auto trainer = ToTrainerOptions(s, 0, 0);
  ASSERT_TRUE(trainer.ok()) << trainer.status();
  EXPECT_EQ(trainer->total_steps, 40000);
  EXPECT_EQ(trainer->eval_episodes, 100);
  // The options build real agents on the environment's spaces.
  auto f = MakeEnvFactory(s.environment());
  ASSERT_TRUE(f.ok());
  auto e = (*f)();
  ASSERT_TRUE(e.ok());
  EXPECT_TRUE(rl::Sac::Create((*e)->observation_space(), (*e)->action_space(), *task).ok());
  EXPECT_TRUE(rl::Sac::Create((*e)->observation_space(), (*e)->action_space(), *safe).ok());
}

TEST(SpecConvertTest, OffPolicyAlgorithmsAndDefaults) {
  EXPECT_THAT(ToSacOptions(v1::SacHyperparameters(), 0)->net_arch, ElementsAre(256, 256));
  EXPECT_EQ(ToDqnOptions(v1::DqnHyperparameters(), 0)->learning_rate, 1e-4);
  EXPECT_THAT(ToTd3Options(v1::Td3Hyperparameters(), 0)->net_arch, ElementsAre(400, 300));
  EXPECT_EQ(ToDdpgOptions(v1::DdpgHyperparameters(), 0)->exploration_noise, 0.1);
  v1::SacLagrangianHyperparameters lag;
  lag.set_cost_limit(0.01);
  auto l = ToSacLagrangianOptions(lag, 0, 150);
  ASSERT_TRUE(l.ok()) << l.status();
  EXPECT_EQ(l->episode_length, 150);
  EXPECT_EQ(l->cost_limit, 0.01);
  v1::SacHyperparameters bad;
  bad.set_tau(0.0);
  EXPECT_THAT(ToSacOptions(bad, 0).status().message(), HasSubstr("algorithm.sac: "));
  v1::DqnHyperparameters act;
  act.set_activation(v1::ACTIVATION_TANH);
  EXPECT_EQ(ToDqnOptions(act, 0)->activation, nn::Activation::kTanh);
}

TEST(SpecConvertTest, SoftLimbDqnSafetyAgent) {
  v1::QFilter q;
  q.set_agent(v1::SAFETY_AGENT_KIND_DQN);
  q.set_gamma(0.95);
  q.mutable_dqn()->set_batch_size(64);
  auto o = ToSafetyDqnOptions(q, 1);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->gamma, 0.95);
  EXPECT_EQ(o->batch_size, 64);
  v1::Environment env;
  env.mutable_soft_limb();
  auto e = (*(*MakeEnvFactory(env))());
  EXPECT_TRUE(rl::Dqn::Create(e->observation_space(), e->action_space(), *o).ok());
}

TEST(SpecConvertTest, SeedsAndStagesDefaults) {
  v1::ExperimentSpec s;
  EXPECT_THAT(RunSeeds(s), ElementsAre(0u));
  s.add_seeds(5);
  s.add_seeds(6);
  EXPECT_THAT(RunSeeds(s), ElementsAre(5u, 6u));
  ASSERT_EQ(Stages(s).size(), 1u);
  EXPECT_EQ(Stages(s)[0].total_steps(), 100000);
  EXPECT_EQ(Stages(s)[0].name(), "train");
  v1::Eps2 fixed;
  fixed.set_fixed(90.0);
  v1::Environment env;
  env.mutable_soft_limb();
  auto e = ToEps2Setting(fixed, env, 0);
  ASSERT_TRUE(e.ok());
  EXPECT_FALSE(e->search);
  EXPECT_EQ(e->fixed, 90.0);
  auto d = ToEps2Setting(v1::Eps2(), env, 0);
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_TRUE(d->search);
  EXPECT_EQ(d->alg1.restarts, 20);
  EXPECT_EQ(d->alg1.t_max, 300);  // the soft limb's T
}

TEST(SpecConvertTest, RoundTripsThroughProtoBinary) {
  for (const char* name : {"quickstart.yaml", "dubins_table_3_1_filtered.yaml", "cosafe_2agents.yaml"}) {
    absl::StatusOr<LoadedSpec> r = Example(name);
    ASSERT_TRUE(r.ok()) << name << ": " << r.status();
    std::string bytes;
    ASSERT_TRUE(r->spec.SerializeToString(&bytes));
    v1::ExperimentSpec back;
    ASSERT_TRUE(back.ParseFromString(bytes));
    std::string again;
    ASSERT_TRUE(back.SerializeToString(&again));
    EXPECT_EQ(back.DebugString(), r->spec.DebugString()) << name;
    EXPECT_TRUE(ValidateSpec(back).ok()) << name;
    // Presence survives: unset optionals stay unset.
    EXPECT_EQ(back.environment().has_double_integrator() &&
                  back.environment().double_integrator().has_goal_bonus(),
              false);
  }
}

}  // namespace
}  // namespace cosafe::experiment
