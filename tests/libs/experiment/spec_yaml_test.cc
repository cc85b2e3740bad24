#include "libs/experiment/spec_yaml.h"

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/experiment/spec_validate.h"

namespace cosafe::experiment {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

const char kMinimal[] = R"(name: t
environment:
  double_integrator: {}
algorithm:
  kind: sac
)";

absl::StatusOr<LoadedSpec> Parse(const std::string& text, const LoadOptions& options = {}) {
  return ParseSpecYaml(text, "t.yaml", options);
}

std::string ErrorOf(const std::string& text, const LoadOptions& options = {}) {
  absl::StatusOr<LoadedSpec> r = Parse(text, options);
  EXPECT_FALSE(r.ok()) << "expected an error for:\n" << text;
  if (r.ok()) return "";
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument) << r.status();
  return std::string(r.status().message());
}

TEST(SpecYamlTest, EveryExampleLoadsAndValidates) {
  const std::filesystem::path dir = COSAFE_EXAMPLES_DIR;
  std::vector<std::string> names;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    if (entry.path().extension() != ".yaml") continue;
    names.push_back(entry.path().filename().string());
    absl::StatusOr<LoadedSpec> r = LoadSpecFile(entry.path().string());
    ASSERT_TRUE(r.ok()) << entry.path() << ": " << r.status();
    EXPECT_FALSE(r->spec.name().empty());
    // Every variant applies and validates too.
    for (const auto& [variant, unused] : r->spec.variants()) {
      LoadOptions options;
      options.variant = variant;
      absl::StatusOr<LoadedSpec> v = LoadSpecFile(entry.path().string(), options);
      EXPECT_TRUE(v.ok()) << entry.path() << " variant " << variant << ": " << v.status();
    }
  }
  EXPECT_THAT(names, ::testing::IsSupersetOf({"quickstart.yaml", "dubins_table_3_1_filtered.yaml", "dubins_table_3_2.yaml",
                                              "soft_limb_safety_filter.yaml",
                                              "cosafe_2agents.yaml"}));
}

TEST(SpecYamlTest, QuickstartHasTheThesisSetup) {
  absl::StatusOr<LoadedSpec> r = LoadSpecFile(std::string(COSAFE_EXAMPLES_DIR) + "/quickstart.yaml");
  ASSERT_TRUE(r.ok()) << r.status();
  const v1::ExperimentSpec& s = r->spec;
  EXPECT_TRUE(s.environment().has_double_integrator());
  EXPECT_EQ(s.algorithm().kind(), v1::ALGORITHM_KIND_SAC);
  EXPECT_EQ(s.safety().mode(), v1::SAFETY_MODE_Q_FILTER);
  EXPECT_EQ(s.safety().q_filter().agent(), v1::SAFETY_AGENT_KIND_SAC);
  EXPECT_TRUE(s.safety().q_filter().gate());
  EXPECT_GT(s.safety().q_filter().unsafe_loss_weight(), 0.0);
  ASSERT_TRUE(s.safety().q_filter().eps2().has_alg1());
  EXPECT_GE(s.safety().q_filter().eps2().alg1().restarts(), 20);
  EXPECT_EQ(s.evaluation().episodes(), 100);
  EXPECT_TRUE(s.output().report());
}

TEST(SpecYamlTest, ParsesScalarsEnumsListsAndMessages) {
  absl::StatusOr<LoadedSpec> r = Parse(R"(name: t
seeds: [1, 2, 3_000]
num_envs: 4
environment:
  soft_limb:
    action_mode: DISCRETE
    target_theta_deg: [5, -5.5]
    hardware_like: yes
algorithm:
  kind: ALGORITHM_KIND_DQN
  dqn:
    buffer_size: 1e5
    net_arch: [32, 32]
    activation: Tanh
safety:
  mode: q_filter
  q_filter:
    agent: dqn
    eps2: {fixed: 90}
budget: {total_steps: 1_000}
output:
  report: off
  report_dir: "out dir"
)");
  ASSERT_TRUE(r.ok()) << r.status();
  const v1::ExperimentSpec& s = r->spec;
  EXPECT_THAT(s.seeds(), ::testing::ElementsAre(1, 2, 3000));
  EXPECT_EQ(s.num_envs(), 4);
  EXPECT_EQ(s.environment().soft_limb().action_mode(), v1::SOFT_LIMB_ACTION_MODE_DISCRETE);
  EXPECT_THAT(s.environment().soft_limb().target_theta_deg(), ::testing::ElementsAre(5.0, -5.5));
  EXPECT_TRUE(s.environment().soft_limb().hardware_like());
  EXPECT_EQ(s.algorithm().dqn().buffer_size(), 100000);
  EXPECT_EQ(s.algorithm().dqn().activation(), v1::ACTIVATION_TANH);
  EXPECT_EQ(s.safety().q_filter().eps2().fixed(), 90.0);
  EXPECT_EQ(s.budget().total_steps(), 1000);
  EXPECT_TRUE(s.output().has_report());
  EXPECT_FALSE(s.output().report());
  EXPECT_EQ(s.output().report_dir(), "out dir");
  // Positions are recorded for keys.
  const SourceLocation* loc = r->sources.Find("environment.soft_limb.hardware_like");
  ASSERT_NE(loc, nullptr);
  EXPECT_EQ(loc->line, 8);
  EXPECT_EQ(loc->column, 5);
}

TEST(SpecYamlTest, EmptyMessageSelectsOneofMember) {
  absl::StatusOr<LoadedSpec> r = Parse("name: t\nenvironment:\n  dubins_car:\nalgorithm:\n  kind: random\n  random:\n");
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(r->spec.environment().has_dubins_car());
  EXPECT_TRUE(r->spec.algorithm().has_random());
}

TEST(SpecYamlTest, UnknownKeyNamesKeyLineAndSuggestion) {
  const std::string e = ErrorOf("name: t\nenviroment:\n  double_integrator: {}\n");
  EXPECT_THAT(e, HasSubstr("t.yaml:2:1"));
  EXPECT_THAT(e, HasSubstr("unknown key 'enviroment'"));
  EXPECT_THAT(e, HasSubstr("did you mean 'environment'?"));
  const std::string nested = ErrorOf(std::string(kMinimal) + "budget:\n  total_stpes: 10\n");
  EXPECT_THAT(nested, HasSubstr("t.yaml:7:3: budget.total_stpes: unknown key 'total_stpes'"));
  EXPECT_THAT(nested, HasSubstr("did you mean 'total_steps'"));
  const std::string far = ErrorOf(std::string(kMinimal) + "budget:\n  zzzzzzzzzz: 10\n");
  EXPECT_THAT(far, HasSubstr("known keys of Budget: total_steps, stages"));
}

TEST(SpecYamlTest, WrongTypeNamesKeyAndLine) {
  const std::string e = ErrorOf(
      "name: t\nenvironment:\n  double_integrator:\n    dt: fast\nalgorithm: {kind: sac}\n");
  EXPECT_THAT(e, HasSubstr("t.yaml:4:5: environment.double_integrator.dt: expected a number, got 'fast'"));
  EXPECT_THAT(ErrorOf("name: t\nseeds: 3\n"), HasSubstr("t.yaml:2:1: seeds: expected a list, got '3'"));
  EXPECT_THAT(ErrorOf("name: t\nnum_envs: 2.5\n"), HasSubstr("num_envs: expected an integer, got '2.5'"));
  EXPECT_THAT(ErrorOf("name: t\nnum_envs: 99999999999\n"),
              HasSubstr("num_envs: '99999999999' is out of range for a 32-bit integer"));
  EXPECT_THAT(ErrorOf("name: t\nseeds: [-1]\n"), HasSubstr("seeds[0]: '-1' is out of range for a non-negative 64-bit integer"));
  EXPECT_THAT(ErrorOf("name: t\nenvironment: dubins\n"),
              HasSubstr("t.yaml:2:1: environment: expected a mapping of Environment fields, got 'dubins'"));
  EXPECT_THAT(ErrorOf("name: t\noutput: {report: maybe}\n"),
              HasSubstr("output.report: expected true or false, got 'maybe'"));
  EXPECT_THAT(ErrorOf("name: t\nalgorithm: {kind: sacc}\n"),
              HasSubstr("algorithm.kind: expected one of ppo, sac, dqn"));
  EXPECT_THAT(ErrorOf("name: t\nalgorithm: {kind: sacc}\n"), HasSubstr("did you mean 'sac'?"));
  EXPECT_THAT(ErrorOf("name: t\nnum_envs: \"2\"\n"), HasSubstr("got the quoted string '2'"));
  EXPECT_THAT(ErrorOf("name: [a]\n"), HasSubstr("name: expected a string, got a list"));
  EXPECT_THAT(ErrorOf("name: t\nnum_envs:\n"), HasSubstr("num_envs: expected an integer, got nothing"));
}

TEST(SpecYamlTest, OutOfRangeValueNamesKeyAndLine) {
  const std::string e = ErrorOf(
      "name: t\nenvironment:\n  double_integrator:\n    dt: -0.05\nalgorithm: {kind: sac}\n");
  EXPECT_THAT(e, HasSubstr("t.yaml:4:5: environment.double_integrator.dt: must be > 0, got -0.05"));
  const std::string g = ErrorOf(std::string(kMinimal) +
                                "safety:\n  mode: q_filter\n  q_filter:\n    agent: sac\n    gamma: 1.5\n");
  EXPECT_THAT(g, HasSubstr("t.yaml:10:5: safety.q_filter.gamma: must be > 0 and < 1, got 1.5"));
  const std::string n = ErrorOf(std::string(kMinimal) + "num_envs: 0\n");
  EXPECT_THAT(n, HasSubstr("t.yaml:6:1: num_envs: must be >= 1 and <= 1024, got 0"));
  const std::string inf = ErrorOf(std::string(kMinimal) +
                                  "safety:\n  mode: q_filter\n  q_filter:\n    agent: sac\n"
                                  "    eps2: {fixed: .inf}\n");
  EXPECT_THAT(inf, HasSubstr("safety.q_filter.eps2.fixed: must be finite"));
}

TEST(SpecYamlTest, TwoOneofMembersAreRejected) {
  const std::string e = ErrorOf(
      "name: t\nenvironment:\n  double_integrator: {}\n  dubins_car: {}\nalgorithm: {kind: sac}\n");
  EXPECT_THAT(e, HasSubstr("t.yaml:4:3: environment.dubins_car: 'dubins_car' and 'double_integrator' "
                           "are alternatives"));
  const std::string eps = ErrorOf(std::string(kMinimal) +
                                  "safety:\n  mode: q_filter\n  q_filter:\n    agent: sac\n"
                                  "    eps2:\n      fixed: 1\n      alg1: {}\n");
  EXPECT_THAT(eps, HasSubstr("safety.q_filter.eps2.alg1: 'alg1' and 'fixed' are alternatives"));
}

TEST(SpecYamlTest, DuplicateKeyIsRejected) {
  const std::string e = ErrorOf("name: t\nnum_envs: 1\nnum_envs: 2\n");
  EXPECT_THAT(e, HasSubstr("t.yaml:3:1: num_envs: duplicate key 'num_envs' (first set at line 2)"));
  EXPECT_THAT(ErrorOf("name: t\nvariants: {a: {}, a: {}}\n"), HasSubstr("variants[a]: duplicate key 'a'"));
}

TEST(SpecYamlTest, MalformedYamlReportsYamlCppPosition) {
  const std::string e = ErrorOf("name: t\nenvironment:\n  double_integrator: {dt: 0.1\n");
  EXPECT_THAT(e, HasSubstr("t.yaml:"));
  EXPECT_THAT(e, HasSubstr("malformed YAML"));
  const std::string tab = ErrorOf("name: t\nseeds: [1, 2\nnum_envs: 3\n");
  EXPECT_THAT(tab, HasSubstr("malformed YAML"));
  EXPECT_THAT(ErrorOf("a: b: c\n"), HasSubstr("t.yaml:1:"));
  EXPECT_THAT(ErrorOf(""), HasSubstr("t.yaml: the document is empty"));
  EXPECT_THAT(ErrorOf("name: a\n---\nname: b\n"), HasSubstr("expected one YAML document, found another"));
  EXPECT_THAT(ErrorOf("- a\n- b\n"), HasSubstr("expected a mapping of ExperimentSpec fields, got a list"));
  EXPECT_THAT(ErrorOf(std::string("name: t\0", 8)), HasSubstr("NUL"));
}

TEST(SpecYamlTest, SemanticErrorsPointAtTheKeysLine) {
  const std::string e = ErrorOf(R"(name: t
environment:
  multi_agent:
    num_agents: 2
    num_observed: 3
algorithm:
  kind: ppo
)");
  EXPECT_THAT(e, HasSubstr("t.yaml:5:5: environment.multi_agent.num_observed: num_observed m (3) must be "
                           "<= num_agents - 1 (1)"));
  const std::string dqn = ErrorOf("name: t\nenvironment: {dubins_car: {}}\nalgorithm:\n  kind: dqn\n");
  EXPECT_THAT(dqn, HasSubstr("t.yaml:4:3: algorithm.kind: dqn needs a discrete action space"));
  const std::string missing = ErrorOf("name: t\nenvironment: {dubins_car: {}}\n");
  EXPECT_THAT(missing, HasSubstr("t.yaml: algorithm.kind: required"));
}

TEST(SpecYamlTest, HostileInputsAreRejectedNotFatal) {
  // Deep nesting: yaml-cpp's depth guard or the loader's own limit.
  EXPECT_THAT(ErrorOf("name: t\nseeds: " + std::string(100000, '[') + "\n"), HasSubstr("t.yaml"));
  std::string dashes = "name: t\nseeds:\n";
  for (int i = 0; i < 3000; ++i) dashes += "- ";
  dashes += "1\n";
  EXPECT_THAT(ErrorOf(dashes), HasSubstr("t.yaml"));
  // Alias expansion (a "billion laughs" over variants) is capped.
  std::string bomb = std::string(kMinimal) + "variants:\n  v0: &v\n    set: [";
  for (int i = 0; i < 1000; ++i) bomb += "description=x, ";
  bomb += "description=y]\n";
  for (int i = 1; i < 2000; ++i) bomb += absl::StrCat("  v", i, ": *v\n");
  EXPECT_THAT(ErrorOf(bomb), HasSubstr("aliases expanding"));
  // Control bytes in keys are escaped in messages.
  EXPECT_THAT(ErrorOf("name: t\nna\x01me: x\n"), HasSubstr("na\\x01me"));
}

TEST(SpecYamlTest, LoadSpecFileErrors) {
  EXPECT_EQ(LoadSpecFile("/nonexistent/x.yaml").status().code(), absl::StatusCode::kNotFound);
  const std::string path = ::testing::TempDir() + "/spec_yaml_test_big.yaml";
  {
    std::ofstream out(path);
    out << "name: t\ndescription: \"" << std::string(kMaxSpecBytes + 10, 'x') << "\"\n";
  }
  absl::StatusOr<LoadedSpec> r = LoadSpecFile(path);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("larger than the limit"));
  std::filesystem::remove(path);
}

// ---- overrides ----------------------------------------------------------------

TEST(SpecOverrideTest, ParseOverride) {
  auto kv = ParseOverride("algorithm.sac.learning_rate=1e-3");
  ASSERT_TRUE(kv.ok());
  EXPECT_EQ(kv->first, "algorithm.sac.learning_rate");
  EXPECT_EQ(kv->second, "1e-3");
  auto eq = ParseOverride("description=a=b");
  ASSERT_TRUE(eq.ok());
  EXPECT_EQ(eq->second, "a=b");
  EXPECT_THAT(ParseOverride("novalue").status().message(), HasSubstr("expected key=value"));
  EXPECT_THAT(ParseOverride("=3").status().message(), HasSubstr("empty key"));
}

TEST(SpecOverrideTest, SetsScalarsListsMessagesAndIndexedElements) {
  v1::ExperimentSpec spec;
  ASSERT_TRUE(ApplyOverride(&spec, "algorithm.sac.learning_rate", "1e-3").ok());
  EXPECT_EQ(spec.algorithm().sac().learning_rate(), 1e-3);
  ASSERT_TRUE(ApplyOverride(&spec, "algorithm.kind", "sac").ok());
  EXPECT_EQ(spec.algorithm().kind(), v1::ALGORITHM_KIND_SAC);
  ASSERT_TRUE(ApplyOverride(&spec, "seeds", "[4, 5, 6]").ok());
  EXPECT_THAT(spec.seeds(), ::testing::ElementsAre(4, 5, 6));
  ASSERT_TRUE(ApplyOverride(&spec, "seeds[1]", "9").ok());
  ASSERT_TRUE(ApplyOverride(&spec, "seeds[3]", "7").ok());  // index == size appends
  EXPECT_THAT(spec.seeds(), ::testing::ElementsAre(4, 9, 6, 7));
  ASSERT_TRUE(ApplyOverride(&spec, "environment.double_integrator", "{dt: 0.1}").ok());
  EXPECT_EQ(spec.environment().double_integrator().dt(), 0.1);
  // Selecting another oneof member replaces the previous one.
  ASSERT_TRUE(ApplyOverride(&spec, "environment.dubins_car.speed", "1.0").ok());
  EXPECT_TRUE(spec.environment().has_dubins_car());
  ASSERT_TRUE(ApplyOverride(&spec, "budget.stages", "[{total_steps: 10}]").ok());
  ASSERT_TRUE(ApplyOverride(&spec, "budget.stages[0].total_steps", "20").ok());
  ASSERT_TRUE(ApplyOverride(&spec, "budget.stages[1]", "{name: b, total_steps: 5}").ok());
  ASSERT_EQ(spec.budget().stages_size(), 2);
  EXPECT_EQ(spec.budget().stages(0).total_steps(), 20);
  EXPECT_EQ(spec.budget().stages(1).name(), "b");
  ASSERT_TRUE(ApplyOverride(&spec, "variants[fast].description", "quick one").ok());
  EXPECT_EQ(spec.variants().at("fast").description(), "quick one");
  ASSERT_TRUE(ApplyOverride(&spec, "description", "").ok());
}

TEST(SpecOverrideTest, ErrorsNameTheOverrideAndPath) {
  v1::ExperimentSpec spec;
  spec.set_name("keep");
  auto msg = [&](absl::string_view k, absl::string_view v) {
    absl::Status st = ApplyOverride(&spec, k, v);
    EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument) << k << "=" << v;
    return std::string(st.message());
  };
  EXPECT_THAT(msg("algorithm.sac.learning_rate", "fast"),
              HasSubstr("--set algorithm.sac.learning_rate=fast: algorithm.sac.learning_rate: expected a "
                        "number, got 'fast'"));
  EXPECT_THAT(msg("algoritm.kind", "sac"), HasSubstr("algoritm: unknown key 'algoritm' (did you mean 'algorithm'?)"));
  EXPECT_THAT(msg("seeds[5]", "1"), HasSubstr("seeds[5]: index out of range"));
  EXPECT_THAT(msg("name.x", "1"), HasSubstr("name: not a message"));
  EXPECT_THAT(msg("budget.stages.total_steps", "1"), HasSubstr("budget.stages: a list: give an index"));
  EXPECT_THAT(msg("num_envs[0]", "1"), HasSubstr("num_envs: not a list"));
  EXPECT_THAT(msg("a..b", "1"), HasSubstr("bad key path"));
  EXPECT_THAT(msg("seeds", "[1, 2"), HasSubstr("malformed YAML"));
  EXPECT_THAT(msg("environment", "{double_integrator: {}, dubins_car: {}}"),
              HasSubstr("are alternatives"));
  EXPECT_EQ(spec.name(), "keep");  // unchanged by failed overrides
  EXPECT_FALSE(spec.has_algorithm());
}

TEST(SpecOverrideTest, LoadAppliesOverridesAndMapsErrorsToThem) {
  LoadOptions options;
  options.overrides = {"budget.total_steps=123", "algorithm.sac.batch_size=64"};
  absl::StatusOr<LoadedSpec> r = Parse(kMinimal, options);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->spec.budget().total_steps(), 123);
  EXPECT_EQ(r->spec.algorithm().sac().batch_size(), 64);
  options.overrides = {"budget.total_steps=0"};
  const std::string e = ErrorOf(kMinimal, options);
  EXPECT_THAT(e, HasSubstr("--set budget.total_steps=0: budget.total_steps: must be >= 1, got 0"));
  options.overrides = {"budget.total_steps"};
  EXPECT_THAT(ErrorOf(kMinimal, options), HasSubstr("expected key=value"));
}

TEST(SpecOverrideTest, Variants) {
  const std::string text = std::string(kMinimal) +
                           "variants:\n  quick:\n    set: [budget.total_steps=7, num_envs=2]\n"
                           "  broken:\n    set: [num_envs=0]\n";
  // The broken variant makes the file invalid, naming the variant.
  EXPECT_THAT(ErrorOf(text), HasSubstr("variants[broken]: the varied spec is invalid: num_envs: must be >= 1"));
  const std::string ok_text = std::string(kMinimal) +
                              "variants:\n  quick:\n    set: [budget.total_steps=7, num_envs=2]\n";
  LoadOptions options;
  options.variant = "quick";
  absl::StatusOr<LoadedSpec> r = Parse(ok_text, options);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->spec.budget().total_steps(), 7);
  EXPECT_EQ(r->spec.num_envs(), 2);
  options.variant = "nope";
  absl::StatusOr<LoadedSpec> missing = Parse(ok_text, options);
  EXPECT_EQ(missing.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(missing.status().message(), HasSubstr("variants: quick"));
}

TEST(SpecSourceMapTest, FindFallsBackToAncestors) {
  SpecSourceMap map;
  map.Record("budget", {"f", 3, 1});
  map.Record("budget.stages[0]", {"f", 5, 5});
  EXPECT_EQ(map.Find("budget.stages[0].total_steps")->line, 5);
  EXPECT_EQ(map.Find("budget.stages[1].total_steps")->line, 3);
  EXPECT_EQ(map.Find("environment"), nullptr);
  map.EraseSubtree("budget.stages");
  EXPECT_EQ(map.Find("budget.stages[0]")->line, 3);
  EXPECT_EQ(map.size(), 1u);
}

}  // namespace
}  // namespace cosafe::experiment
