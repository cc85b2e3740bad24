// The co-safe PPO recipe (thesis ch. 2): options are validated with errors
// naming the field; a tiny two-stage run trains both stages, evaluates the
// baseline snapshot and the final ego on the same trials, reports progress,
// can be cancelled, and is deterministic; the baseline checkpoint acts like
// the policy at the end of stage 1. The spec of examples/cosafe_2agents.yaml
// converts to the thesis's set-up; the ego can also be filtered in training.
#include "libs/experiment/co_safe_recipe.h"

#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/experiment/co_safe_spec.h"
#include "libs/experiment/spec_yaml.h"

namespace cosafe::experiment {
namespace {

using ::testing::HasSubstr;

CoSafeRecipeOptions Tiny() {
  CoSafeRecipeOptions o;
  o.world.num_agents = 2;
  o.world.max_steps = 120;
  o.stages = {{"goal_reaching", 512, 1.0, false}, {"co_safe", 512, 10.0, true}};
  o.num_envs = 2;
  o.ppo.n_steps = 64;
  o.ppo.batch_size = 64;
  o.ppo.n_epochs = 2;
  o.ppo.policy_hidden = {16, 16};
  o.ppo.value_hidden = {16, 16};
  o.eval.world = o.world;
  o.eval.trials = 2;
  o.eval.seed = 77;
  o.seed = 3;
  return o;
}

TEST(CoSafeRecipeTest, OptionErrorsNameTheField) {
  struct Case {
    void (*mutate)(CoSafeRecipeOptions&);
    const char* field;
  };
  const std::vector<Case> cases = {
      {[](CoSafeRecipeOptions& o) { o.stages.clear(); }, "stages"},
      {[](CoSafeRecipeOptions& o) { o.stages[1].total_steps = 0; }, "stages[1].total_steps"},
      {[](CoSafeRecipeOptions& o) { o.stages[0].lambda_progress = std::nan(""); },
       "stages[0].lambda_progress"},
      {[](CoSafeRecipeOptions& o) { o.baseline_stage = 2; }, "baseline_stage"},
      {[](CoSafeRecipeOptions& o) { o.num_envs = 0; }, "num_envs"},
      {[](CoSafeRecipeOptions& o) { o.progress_every_steps = -1; }, "progress_every_steps"},
      {[](CoSafeRecipeOptions& o) { o.ppo.batch_size = 0; }, "ppo"},
      {[](CoSafeRecipeOptions& o) { o.eval.trials = 0; }, "eval"},
  };
  for (const Case& c : cases) {
    CoSafeRecipeOptions o = Tiny();
    c.mutate(o);
    const absl::Status s = ValidateCoSafeRecipeOptions(o);
    EXPECT_TRUE(absl::IsInvalidArgument(s)) << c.field << ": " << s;
    EXPECT_THAT(s.message(), HasSubstr(c.field));
    EXPECT_FALSE(RunCoSafeRecipe(o, nullptr).ok()) << c.field;
  }
  EXPECT_TRUE(ValidateCoSafeRecipeOptions(Tiny()).ok());
}

TEST(CoSafeRecipeTest, TinyRunTrainsBothStagesAndEvaluatesBothEgos) {
  std::vector<CoSafeProgress> reports;
  auto r = RunCoSafeRecipe(Tiny(), [&](const CoSafeProgress& p) {
    reports.push_back(p);
    return true;
  });
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_EQ(r->stages.size(), 2u);
  EXPECT_EQ(r->stages[0].name, "goal_reaching");
  EXPECT_GE(r->stages[0].steps, 512);
  EXPECT_GE(r->stages[1].steps, 512);
  EXPECT_EQ(r->train_steps, r->stages[0].steps + r->stages[1].steps);
  ASSERT_TRUE(r->has_baseline);
  ASSERT_EQ(r->baseline.trials.size(), 2u);
  ASSERT_EQ(r->co_safe.trials.size(), 2u);
  // Same trials for both egos: same scenarios, and the PD neighbours' solo
  // paths do not depend on the ego.
  for (size_t k = 0; k < 2; ++k) {
    EXPECT_EQ(r->baseline.trials[k].scenario_seed, r->co_safe.trials[k].scenario_seed);
    EXPECT_EQ(r->baseline.trials[k].solo[1], r->co_safe.trials[k].solo[1]);
  }
  EXPECT_NEAR(r->comparison.dtw_reduction_percent,
              100.0 * (r->baseline.mean_total_dtw - r->co_safe.mean_total_dtw) /
                  r->baseline.mean_total_dtw,
              1e-9);
  // Progress: every training report is a stage's, steps never go back, and
  // the two evaluation phases are announced.
  ASSERT_FALSE(reports.empty());
  int64_t last = 0;
  bool eval_baseline = false, eval_co_safe = false, stage2 = false;
  for (const CoSafeProgress& p : reports) {
    EXPECT_GE(p.steps, last);
    last = p.steps;
    EXPECT_EQ(p.total_steps, 1024);
    eval_baseline = eval_baseline || p.phase == "eval_baseline";
    eval_co_safe = eval_co_safe || p.phase == "eval_co_safe";
    stage2 = stage2 || (p.phase == "train" && p.stage_name == "co_safe");
  }
  EXPECT_TRUE(eval_baseline && eval_co_safe && stage2);
}

TEST(CoSafeRecipeTest, SameOptionsSameResult) {
  auto a = RunCoSafeRecipe(Tiny(), nullptr);
  auto b = RunCoSafeRecipe(Tiny(), nullptr);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->co_safe.mean_total_dtw, b->co_safe.mean_total_dtw);
  EXPECT_EQ(a->co_safe.mean_total_toc_s, b->co_safe.mean_total_toc_s);
  EXPECT_EQ(a->baseline.mean_total_dtw, b->baseline.mean_total_dtw);
  EXPECT_EQ(a->co_safe.trials[1].joint[0], b->co_safe.trials[1].joint[0]);
  CoSafeRecipeOptions other = Tiny();
  other.seed = 4;
  auto c = RunCoSafeRecipe(other, nullptr);
  ASSERT_TRUE(c.ok());
  EXPECT_NE(a->co_safe.trials[0].joint[0], c->co_safe.trials[0].joint[0]);
}

TEST(CoSafeRecipeTest, BaselineCheckpointActsLikeStageOnesPolicy) {
  CoSafeRecipeOptions one = Tiny();
  one.stages.resize(1);
  one.baseline_stage = -1;
  auto stage1 = RunCoSafeRecipe(one, nullptr);
  auto both = RunCoSafeRecipe(Tiny(), nullptr);
  ASSERT_TRUE(stage1.ok() && both.ok());
  EXPECT_FALSE(stage1->has_baseline);
  // The baseline of the two-stage run is the one-stage run's final policy.
  EXPECT_EQ(both->baseline.mean_total_dtw, stage1->co_safe.mean_total_dtw);
  auto world = sim::MultiAgentWorld::Create(one.world);
  ASSERT_TRUE(world.ok());
  auto loaded = rl::Ppo::Create((*world)->observation_space(), (*world)->action_space(),
                                stage1->ego->options());
  ASSERT_TRUE(loaded.ok());
  ASSERT_TRUE((*loaded)->LoadCheckpoint(both->baseline_checkpoint).ok());
  Eigen::MatrixXd obs = Eigen::MatrixXd::Constant((*world)->observation_dim(), 3, 0.4);
  obs(0, 1) = 0.9;
  Eigen::MatrixXd a1, a2;
  ASSERT_TRUE(stage1->ego->Act(obs, true, &a1).ok());
  ASSERT_TRUE((*loaded)->Act(obs, true, &a2).ok());
  EXPECT_EQ(a1, a2);
}

TEST(CoSafeRecipeTest, UnsetPpoFieldsTakeTheThesisNetworks) {
  LoadOptions o;
  o.overrides = {"algorithm.ppo={}"};
  auto spec = LoadSpecFile(std::string(COSAFE_EXAMPLES_DIR) + "/cosafe_2agents.yaml", o);
  ASSERT_TRUE(spec.ok()) << spec.status();
  auto r = ToCoSafeRecipeOptions(spec->spec, 0);
  ASSERT_TRUE(r.ok()) << r.status();
  const rl::PpoOptions d = DefaultCoSafePpoOptions();
  EXPECT_EQ(r->ppo.policy_hidden, (std::vector<int>{256, 256, 256}));
  EXPECT_EQ(r->ppo.value_hidden, d.value_hidden);
  EXPECT_EQ(r->ppo.n_steps, 1024);
  EXPECT_EQ(r->ppo.batch_size, 256);
  EXPECT_EQ(r->ppo.n_epochs, rl::PpoOptions{}.n_epochs);
}

TEST(CoSafeRecipeTest, FailingPolicyIsAnEvaluationErrorNotAStandingEgo) {
  sim::MultiAgentWorldOptions w;
  auto world = sim::MultiAgentWorld::Create(w);
  ASSERT_TRUE(world.ok());
  rl::PpoOptions p = Tiny().ppo;
  auto ppo = rl::Ppo::Create((*world)->observation_space(), (*world)->action_space(), p);
  ASSERT_TRUE(ppo.ok());
  const sim::EgoPolicy policy = EgoPolicyOf(ppo->get());
  const Eigen::VectorXd wrong = Eigen::VectorXd::Zero(3);  // not the observation's size
  const Eigen::VectorXd a = policy(wrong);
  ASSERT_EQ(a.size(), 2);
  EXPECT_FALSE(a.allFinite());
  const Eigen::VectorXd ok = policy(Eigen::VectorXd::Constant((*world)->observation_dim(), 0.5));
  EXPECT_TRUE(ok.allFinite());
  CoSafeEvalOptions eval;
  eval.trials = 1;
  const sim::EgoPolicy broken = [&](const Eigen::VectorXd&) { return policy(wrong); };
  auto r = EvaluateCoSafe(eval, broken);
  EXPECT_TRUE(absl::IsInvalidArgument(r.status())) << r.status();
  EXPECT_THAT(r.status().message(), HasSubstr("step 0"));
}

TEST(CoSafeRecipeTest, EgoFilteredInTrainingTrainsOnOtherRollouts) {
  CoSafeRecipeOptions filtered = Tiny();
  filtered.filter_ego_in_training = true;
  auto a = RunCoSafeRecipe(filtered, nullptr);
  auto b = RunCoSafeRecipe(Tiny(), nullptr);
  ASSERT_TRUE(a.ok() && b.ok()) << a.status() << b.status();
  EXPECT_NE(a->co_safe.trials[0].joint[0], b->co_safe.trials[0].joint[0]);
  EXPECT_FALSE(Tiny().filter_ego_in_training);  // the thesis's default
}

TEST(CoSafeRecipeTest, CallbackCancels) {
  int calls = 0;
  auto r = RunCoSafeRecipe(Tiny(), [&](const CoSafeProgress&) { return ++calls < 2; });
  EXPECT_TRUE(absl::IsCancelled(r.status())) << r.status();
  EXPECT_EQ(calls, 2);
}

TEST(CoSafeSpecTest, TwoAgentExampleIsTheThesisSetUp) {
  auto loaded = LoadSpecFile(std::string(COSAFE_EXAMPLES_DIR) + "/cosafe_2agents.yaml");
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  ASSERT_TRUE(IsCoSafeRecipeSpec(loaded->spec));
  auto o = ToCoSafeRecipeOptions(loaded->spec, 5);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->seed, 5u);
  EXPECT_EQ(o->world.num_agents, 2);
  ASSERT_EQ(o->stages.size(), 2u);
  EXPECT_EQ(o->stages[0].total_steps, 5'000'000);
  EXPECT_EQ(o->stages[0].lambda_progress, 1.0);
  EXPECT_FALSE(o->stages[0].use_safety_rewards);
  EXPECT_EQ(o->stages[1].lambda_progress, 10.0);
  EXPECT_TRUE(o->stages[1].use_safety_rewards);
  EXPECT_EQ(o->baseline_stage, 0);
  EXPECT_EQ(o->ppo.policy_hidden, (std::vector<int>{256, 256, 256}));
  EXPECT_EQ(o->ppo.value_hidden, (std::vector<int>{256, 256, 256}));
  EXPECT_EQ(o->eval.trials, 20);
  EXPECT_TRUE(o->eval.solo_reference);
  EXPECT_FALSE(o->world.filter_ego);
}

TEST(CoSafeSpecTest, OtherSpecsAndUnsupportedSettingsAreRefused) {
  auto quickstart = LoadSpecFile(std::string(COSAFE_EXAMPLES_DIR) + "/quickstart.yaml");
  ASSERT_TRUE(quickstart.ok());
  EXPECT_FALSE(IsCoSafeRecipeSpec(quickstart->spec));
  EXPECT_THAT(ToCoSafeRecipeOptions(quickstart->spec, 0).status().message(),
              HasSubstr("not a co-safe recipe"));
  LoadOptions train_filtered;
  train_filtered.overrides = {"safety.cbf_qp.apply=training_and_evaluation"};
  auto filtered = LoadSpecFile(std::string(COSAFE_EXAMPLES_DIR) + "/cosafe_2agents.yaml",
                               train_filtered);
  ASSERT_TRUE(filtered.ok()) << filtered.status();
  auto filtered_options = ToCoSafeRecipeOptions(filtered->spec, 0);
  ASSERT_TRUE(filtered_options.ok()) << filtered_options.status();
  EXPECT_TRUE(filtered_options->filter_ego_in_training);
  for (const char* bad : {"safety={mode: none}", "evaluation.deterministic=false",
                          "evaluation.seeds=[1, 2]", "evaluation.every_steps=1000",
                          "evaluation.unfiltered_baseline=true"}) {
    LoadOptions o;
    o.overrides = {bad};
    auto spec = LoadSpecFile(std::string(COSAFE_EXAMPLES_DIR) + "/cosafe_2agents.yaml", o);
    ASSERT_TRUE(spec.ok()) << bad << ": " << spec.status();
    const std::string field = std::string(bad).substr(0, std::string(bad).find('='));
    const absl::Status st = ToCoSafeRecipeOptions(spec->spec, 0).status();
    EXPECT_TRUE(absl::IsInvalidArgument(st)) << bad << ": " << st;
    EXPECT_THAT(st.message(), HasSubstr(field)) << bad;
  }
  LoadOptions bad_stage;
  bad_stage.overrides = {"evaluation.baseline_stage=2"};
  auto bad = LoadSpecFile(std::string(COSAFE_EXAMPLES_DIR) + "/cosafe_2agents.yaml", bad_stage);
  ASSERT_TRUE(bad.ok()) << bad.status();
  EXPECT_THAT(ToCoSafeRecipeOptions(bad->spec, 0).status().message(),
              HasSubstr("evaluation.baseline_stage"));
}

}  // namespace
}  // namespace cosafe::experiment
