// The spec of the Q-filter recipe: examples/quickstart.yaml converts to
// exactly the recipe configuration that q_filter_recipe_slow_test validated
// (so `cosafe run` trains what was measured), set fields override the
// recipe's defaults, and the factories rebuild agents that load the
// learner's checkpoints.
#include "libs/experiment/q_filter_spec.h"

#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/experiment/spec_yaml.h"
#include "libs/nn/checkpoint.h"
#include "libs/sim/double_integrator_1d.h"

namespace cosafe::experiment {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

absl::StatusOr<LoadedSpec> Quickstart(const LoadOptions& options = {}) {
  return LoadSpecFile(std::string(COSAFE_EXAMPLES_DIR) + "/quickstart.yaml", options);
}

TEST(QFilterSpecTest, QuickstartIsTheValidatedRecipe) {
  auto loaded = Quickstart();
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  ASSERT_TRUE(IsQFilterRecipeSpec(loaded->spec));
  auto o = ToQFilterRecipeOptions(loaded->spec, 1);
  ASSERT_TRUE(o.ok()) << o.status();
  const QFilterRecipeOptions d;  // the recipe's defaults
  EXPECT_EQ(o->seed, 1u);
  EXPECT_EQ(o->num_envs, d.num_envs);
  EXPECT_EQ(o->total_steps, d.total_steps);
  EXPECT_EQ(o->task.net_arch, d.task.net_arch);
  EXPECT_EQ(o->task.batch_size, d.task.batch_size);
  EXPECT_EQ(o->task.gradient_steps, d.task.gradient_steps);
  EXPECT_EQ(o->task.learning_rate, d.task.learning_rate);
  EXPECT_EQ(o->task.learning_starts, d.task.learning_starts);
  EXPECT_EQ(o->safety.net_arch, d.safety.net_arch);
  EXPECT_EQ(o->safety.gradient_steps, d.safety.gradient_steps);
  EXPECT_EQ(o->safety.unsafe_batch_size, d.safety.unsafe_batch_size);
  EXPECT_EQ(o->safety.gamma, d.reward.gamma);
  EXPECT_EQ(o->reward.gamma, d.reward.gamma);
  EXPECT_EQ(o->alg1.restarts, d.alg1.restarts);
  EXPECT_EQ(o->alg1.step_size, d.alg1.step_size);
  EXPECT_EQ(o->alg1.tolerance, d.alg1.tolerance);
  EXPECT_EQ(o->alg1.max_iterations, d.alg1.max_iterations);
  EXPECT_TRUE(o->alg1.normalize_gradient);
  EXPECT_TRUE(o->alg1.max_over_bracketed_only);
  EXPECT_TRUE(o->gate);
  EXPECT_EQ(o->unsafe_loss_weight, 1.0);
  EXPECT_TRUE(o->run_alg1);
  EXPECT_EQ(o->eval_episodes, 100);
}

TEST(QFilterSpecTest, SetFieldsOverrideAndFixedEps2SkipsTheSearch) {
  LoadOptions lo;
  lo.overrides = {"budget.total_steps=1234", "safety.q_filter.sac.net_arch=[8, 8]",
                  "safety.q_filter.eps2.fixed=2.5", "num_envs=2", "output.value_grid=17"};
  auto loaded = Quickstart(lo);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  auto o = ToQFilterRecipeOptions(loaded->spec, 9);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->total_steps, 1234);
  EXPECT_THAT(o->safety.net_arch, ElementsAre(8, 8));
  EXPECT_FALSE(o->run_alg1);
  EXPECT_EQ(o->eps2_override, 2.5);
  EXPECT_EQ(o->num_envs, 2);
  EXPECT_EQ(o->grid_nx, 17);
  EXPECT_EQ(o->grid_nv, 17);
}

TEST(QFilterSpecTest, OtherExperimentsAreNotTheRecipe) {
  auto loaded = LoadSpecFile(std::string(COSAFE_EXAMPLES_DIR) + "/cosafe_2agents.yaml");
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_FALSE(IsQFilterRecipeSpec(loaded->spec));
  EXPECT_THAT(ToQFilterRecipeOptions(loaded->spec, 0).status().message(),
              HasSubstr("not a Q-filter recipe"));
}

TEST(QFilterSpecTest, FactoriesRebuildAgentsThatLoadTheCheckpoints) {
  auto loaded = Quickstart();
  ASSERT_TRUE(loaded.ok());
  auto o = ToQFilterRecipeOptions(loaded->spec, 1);
  ASSERT_TRUE(o.ok());
  auto trainer = QFilterCoTrainer::Create(*o);
  ASSERT_TRUE(trainer.ok()) << trainer.status();
  nn::ckpt_pb::Checkpoint ckpt = nn::NewCheckpoint("sac", 0);
  ASSERT_TRUE((*trainer)->safety().SaveCheckpoint(&ckpt).ok());
  const std::string bytes = nn::EncodeCheckpoint(ckpt);

  const PolicyFactory policies = MakeQFilterPolicyFactory(*o);
  auto safety = policies("safety");
  ASSERT_TRUE(safety.ok()) << safety.status();
  EXPECT_TRUE((*safety)->LoadCheckpoint(ckpt).ok());
  auto task = policies("task");
  ASSERT_TRUE(task.ok());
  EXPECT_FALSE((*task)->LoadCheckpoint(ckpt).ok());  // different network shapes
  EXPECT_EQ(policies("other").status().code(), absl::StatusCode::kNotFound);

  // The critic built from the bytes equals the trainer's own critic.
  auto critic = MakeQFilterCriticFactory(*o)(bytes);
  ASSERT_TRUE(critic.ok()) << critic.status();
  const Eigen::Vector3d x(0.5, -1.0, 0.0);
  EXPECT_NEAR((*critic)->V(x), (*trainer)->critic().V(x), 1e-6);
  EXPECT_FALSE(MakeQFilterCriticFactory(*o)(bytes.substr(0, bytes.size() - 3)).ok());
}

TEST(QFilterSpecTest, SpecParamsFlattenTheSetFields) {
  auto loaded = Quickstart();
  ASSERT_TRUE(loaded.ok());
  const auto params = SpecParams(loaded->spec);
  EXPECT_EQ(params.at("name"), "quickstart");
  EXPECT_EQ(params.at("budget.total_steps"), "40000");
  EXPECT_EQ(params.at("algorithm.sac.net_arch"), "[64, 64]");
  EXPECT_EQ(params.at("safety.mode"), "SAFETY_MODE_Q_FILTER");
  EXPECT_EQ(params.at("seeds"), "[1]");
  EXPECT_EQ(params.at("variants.quick.set"),
            "[budget.total_steps=3000, evaluation.episodes=10, "
            "safety.q_filter.eps2.alg1.restarts=4]");
  EXPECT_EQ(params.count("environment.double_integrator.safe_position"), 0u);  // unset
}

absl::StatusOr<LoadedSpec> Example(const std::string& name, const LoadOptions& options = {}) {
  return LoadSpecFile(std::string(COSAFE_EXAMPLES_DIR) + "/" + name, options);
}

TEST(QFilterSpecTest, ChapterThreeFilesMapToTheirRecipes) {
  // The filtered rows, Table 3.2 and the soft limb are the recipe; the
  // baselines without a safety agent are the off-policy pipeline.
  for (const char* name : {"dubins_table_3_1_filtered.yaml", "dubins_table_3_1_recovery_rl.yaml",
                           "dubins_table_3_2.yaml", "soft_limb_safety_filter.yaml"}) {
    auto loaded = Example(name);
    ASSERT_TRUE(loaded.ok()) << name << ": " << loaded.status();
    EXPECT_TRUE(IsQFilterRecipeSpec(loaded->spec)) << name;
    EXPECT_TRUE(ToQFilterRecipeOptions(loaded->spec, 3).ok()) << name;
  }
  for (const char* name : {"dubins_table_3_1_unconstrained.yaml",
                           "dubins_table_3_1_reward_penalty.yaml", "dubins_table_3_1_lr.yaml"}) {
    auto loaded = Example(name);
    ASSERT_TRUE(loaded.ok()) << name << ": " << loaded.status();
    EXPECT_FALSE(IsQFilterRecipeSpec(loaded->spec)) << name;
  }
  auto filtered = Example("dubins_table_3_1_filtered.yaml");
  auto o = ToQFilterRecipeOptions(filtered->spec, 3);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->env_kind, RecipeEnvKind::kDubinsCar);
  EXPECT_TRUE(o->dubins.random_start);
  EXPECT_EQ(o->reward_kind, SafetyRewardKind::kRSafe);
  EXPECT_EQ(o->sweep_eps2.size(), static_cast<size_t>(filtered->spec.sweep().eps2_size()));
  EXPECT_EQ(o->reward.horizon, 200);
}

TEST(QFilterSpecTest, RecoveryRlIsTheRecipeWithTheRiskCritic) {
  auto loaded = Example("dubins_table_3_1_recovery_rl.yaml");
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  auto o = ToQFilterRecipeOptions(loaded->spec, 0);
  ASSERT_TRUE(o.ok()) << o.status();
  const v1::RecoveryRlHyperparameters& rr = loaded->spec.algorithm().recovery_rl();
  EXPECT_EQ(o->reward_kind, SafetyRewardKind::kRisk);
  EXPECT_EQ(o->reward.gamma, rr.gamma_risk());
  EXPECT_EQ(o->safety.gamma, rr.gamma_risk());
  EXPECT_EQ(o->eps2_override, -rr.eps_risk());  // Q_risk > eps_risk  <=>  Q < -eps_risk
  EXPECT_EQ(o->train_eps2, -rr.eps_risk());
  EXPECT_TRUE(o->filter_during_training);
  EXPECT_FALSE(o->run_alg1);
  EXPECT_EQ(o->unsafe_loss_weight, 0.0);
  EXPECT_EQ(o->behaviour_safety_mix, 0.0);
  // Offline pre-training of Q_risk is not there: refused, named.
  v1::ExperimentSpec spec = loaded->spec;
  spec.mutable_algorithm()->mutable_recovery_rl()->set_offline_steps(100);
  EXPECT_THAT(ToQFilterRecipeOptions(spec, 0).status().message(), HasSubstr("offline_steps"));
}

TEST(QFilterSpecTest, SoftLimbIsDqnOnBothAgents) {
  auto loaded = Example("soft_limb_safety_filter.yaml");
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  auto o = ToQFilterRecipeOptions(loaded->spec, 0);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->env_kind, RecipeEnvKind::kSoftLimb);
  EXPECT_EQ(o->reward.horizon, 300);
  EXPECT_EQ(o->safety_dqn.net_arch, (std::vector<int>{128, 128}));
  EXPECT_EQ(o->safety_dqn.gamma, o->reward.gamma);
  auto task = MakeQFilterPolicyFactory(*o)("task");
  ASSERT_TRUE(task.ok()) << task.status();
  EXPECT_EQ((*task)->name(), "dqn");
  // A SAC safety agent on the limb's discrete actions is not the recipe.
  v1::ExperimentSpec spec = loaded->spec;
  spec.mutable_safety()->mutable_q_filter()->set_agent(v1::SAFETY_AGENT_KIND_SAC);
  EXPECT_FALSE(IsQFilterRecipeSpec(spec));
}

}  // namespace
}  // namespace cosafe::experiment
