#include "libs/experiment/spec_validate.h"

#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/experiment/spec_yaml.h"

namespace cosafe::experiment {
namespace {

using ::testing::HasSubstr;

v1::ExperimentSpec Minimal() {
  v1::ExperimentSpec s;
  s.set_name("t");
  s.mutable_environment()->mutable_double_integrator();
  s.mutable_algorithm()->set_kind(v1::ALGORITHM_KIND_SAC);
  return s;
}

// The issues' "path: message" lines.
std::vector<std::string> Issues(const v1::ExperimentSpec& spec) {
  std::vector<std::string> out;
  for (const SpecIssue& i : CheckSpec(spec)) out.push_back(absl::StrCat(i.path, ": ", i.message));
  return out;
}

MATCHER_P(HasIssue, text, "") {
  for (const std::string& s : arg) {
    if (s.find(text) != std::string::npos) return true;
  }
  *result_listener << "issues: " << ::testing::PrintToString(arg);
  return false;
}

TEST(SpecValidateTest, MinimalSpecIsValid) {
  EXPECT_TRUE(ValidateSpec(Minimal()).ok()) << ValidateSpec(Minimal());
}

TEST(SpecValidateTest, NameAndSeeds) {
  v1::ExperimentSpec s = Minimal();
  s.set_name("");
  EXPECT_THAT(Issues(s), HasIssue("name: required"));
  s.set_name("bad name!");
  EXPECT_THAT(Issues(s), HasIssue("name: must be 1..128"));
  s = Minimal();
  s.add_seeds(1);
  s.add_seeds(1);
  EXPECT_THAT(Issues(s), HasIssue("seeds[1]: duplicate seed 1"));
}

TEST(SpecValidateTest, DeclaredRanges) {
  v1::ExperimentSpec s = Minimal();
  s.mutable_environment()->mutable_double_integrator()->set_dt(0.0);
  EXPECT_THAT(Issues(s), HasIssue("environment.double_integrator.dt: must be > 0, got 0"));
  s = Minimal();
  s.set_num_envs(0);
  EXPECT_THAT(Issues(s), HasIssue("num_envs: must be >= 1"));
  s = Minimal();
  s.mutable_algorithm()->mutable_sac()->set_gamma(1.5);
  EXPECT_THAT(Issues(s), HasIssue("algorithm.sac.gamma: must be >= 0 and <= 1, got 1.5"));
  s = Minimal();
  s.mutable_algorithm()->mutable_sac()->add_net_arch(64);
  s.mutable_algorithm()->mutable_sac()->add_net_arch(0);
  EXPECT_THAT(Issues(s), HasIssue("algorithm.sac.net_arch[1]: must be >= 1, got 0"));
  s = Minimal();
  s.mutable_budget()->add_stages()->set_name("a");  // total_steps 0 = missing
  EXPECT_THAT(Issues(s), HasIssue("budget.stages[0].total_steps: must be >= 1, got 0"));
  s = Minimal();
  s.mutable_environment()->mutable_multi_agent()->set_alpha_min(-0.1);
  s.mutable_algorithm()->set_kind(v1::ALGORITHM_KIND_PPO);
  EXPECT_THAT(Issues(s), HasIssue("environment.multi_agent.alpha_min: must be >= 0 and <= 1"));
  s = Minimal();
  s.mutable_environment()->mutable_double_integrator()->set_goal_bonus(std::nan(""));
  EXPECT_THAT(Issues(s), HasIssue("environment.double_integrator.goal_bonus: must be finite"));
}

TEST(SpecValidateTest, EnvironmentRelations) {
  v1::ExperimentSpec s = Minimal();
  s.mutable_environment()->mutable_double_integrator()->set_max_position(1.0);
  EXPECT_THAT(Issues(s), HasIssue("environment.double_integrator.max_position: max_position (1) must be >= "
                                  "safe_position (2)"));
  s = Minimal();
  s.mutable_environment()->mutable_double_integrator()->set_goal_position(2.5);
  EXPECT_THAT(Issues(s), HasIssue("environment.double_integrator.goal_position"));
  s = Minimal();
  s.mutable_environment()->mutable_dubins_car()->set_keep_out_radius(3.0);
  EXPECT_THAT(Issues(s), HasIssue("environment.dubins_car.keep_out_radius"));
  s = Minimal();
  s.mutable_environment()->mutable_soft_limb()->add_target_theta_deg(1.0);
  s.mutable_environment()->mutable_soft_limb()->set_action_mode(v1::SOFT_LIMB_ACTION_MODE_CONTINUOUS);
  EXPECT_THAT(Issues(s), HasIssue("environment.soft_limb.target_theta_deg: needs 2 values"));
  s = Minimal();
  s.mutable_algorithm()->set_kind(v1::ALGORITHM_KIND_PPO);
  auto* ma = s.mutable_environment()->mutable_multi_agent();
  ma->set_num_agents(3);
  ma->set_num_observed(3);
  EXPECT_THAT(Issues(s), HasIssue("environment.multi_agent.num_observed: num_observed m (3) must be <= "
                                  "num_agents - 1 (2)"));
  ma->set_num_observed(2);
  ma->set_d_s_min(6.0);
  EXPECT_THAT(Issues(s), HasIssue("environment.multi_agent.d_s_min: d_s_min (6) must be <= d_s_max (5)"));
  ma->clear_d_s_min();
  ma->set_alpha_min(0.9);
  ma->set_alpha_max(0.5);
  EXPECT_THAT(Issues(s), HasIssue("environment.multi_agent.alpha_max"));
  ma->clear_alpha_min();
  ma->clear_alpha_max();
  EXPECT_TRUE(ValidateSpec(s).ok()) << ValidateSpec(s);
  ma->set_alpha_source(v1::ALPHA_SOURCE_ESTIMATED);  // a valid spec (conversion: Unimplemented)
  EXPECT_TRUE(ValidateSpec(s).ok()) << ValidateSpec(s);
  // The environment's own Create backs the spec's rules up.
  s = Minimal();
  s.mutable_environment()->mutable_soft_limb()->set_decision_period_s(0.03);
  s.mutable_environment()->mutable_soft_limb()->set_action_mode(v1::SOFT_LIMB_ACTION_MODE_CONTINUOUS);
  EXPECT_THAT(Issues(s), HasIssue("environment.soft_limb: "));
  s = Minimal();
  s.clear_environment();
  EXPECT_THAT(Issues(s), HasIssue("environment: choose one of"));
}

TEST(SpecValidateTest, AlgorithmRules) {
  v1::ExperimentSpec s = Minimal();
  s.mutable_algorithm()->clear_kind();
  EXPECT_THAT(Issues(s), HasIssue("algorithm.kind: required"));
  s = Minimal();
  s.mutable_algorithm()->mutable_ppo();
  EXPECT_THAT(Issues(s), HasIssue("algorithm.ppo: hyperparameters for ppo but algorithm.kind is sac"));
  s = Minimal();
  s.mutable_algorithm()->set_kind(v1::ALGORITHM_KIND_DQN);
  EXPECT_THAT(Issues(s), HasIssue("algorithm.kind: dqn needs a discrete action space"));
  s.mutable_environment()->mutable_soft_limb();  // discrete by default
  EXPECT_TRUE(ValidateSpec(s).ok()) << ValidateSpec(s);
  s.mutable_algorithm()->set_kind(v1::ALGORITHM_KIND_SAC);
  EXPECT_THAT(Issues(s), HasIssue("algorithm.kind: sac needs a continuous action space"));
  s = Minimal();
  s.mutable_algorithm()->set_kind(v1::ALGORITHM_KIND_PPO);
  s.mutable_algorithm()->mutable_ppo()->set_n_steps(16);
  s.mutable_algorithm()->mutable_ppo()->set_batch_size(64);
  s.set_num_envs(2);
  EXPECT_THAT(Issues(s), HasIssue("algorithm.ppo.batch_size: batch_size (64) must be <= n_steps * num_envs (32)"));
  s.set_num_envs(4);
  EXPECT_TRUE(ValidateSpec(s).ok()) << ValidateSpec(s);
  s = Minimal();
  s.mutable_algorithm()->mutable_sac()->set_log_std_min(3.0);
  EXPECT_THAT(Issues(s), HasIssue("algorithm.sac.log_std_min: log_std_min (3) must be < log_std_max (2)"));
  for (auto kind : {v1::ALGORITHM_KIND_TD3, v1::ALGORITHM_KIND_DDPG, v1::ALGORITHM_KIND_SAC_LAGRANGIAN,
                    v1::ALGORITHM_KIND_RECOVERY_RL, v1::ALGORITHM_KIND_RANDOM}) {
    s = Minimal();
    s.mutable_algorithm()->set_kind(kind);
    EXPECT_TRUE(ValidateSpec(s).ok()) << v1::AlgorithmKind_Name(kind) << ": " << ValidateSpec(s);
  }
}

TEST(SpecValidateTest, SafetyRules) {
  v1::ExperimentSpec s = Minimal();
  s.mutable_safety()->set_mode(v1::SAFETY_MODE_Q_FILTER);
  EXPECT_THAT(Issues(s), HasIssue("safety.q_filter: required with mode q_filter"));
  s.mutable_safety()->mutable_q_filter();
  EXPECT_THAT(Issues(s), HasIssue("safety.q_filter.agent: required"));
  s.mutable_safety()->mutable_q_filter()->set_agent(v1::SAFETY_AGENT_KIND_DQN);
  EXPECT_THAT(Issues(s), HasIssue("safety.q_filter.agent: dqn needs discrete actions"));
  s.mutable_safety()->mutable_q_filter()->set_agent(v1::SAFETY_AGENT_KIND_SAC);
  EXPECT_TRUE(ValidateSpec(s).ok()) << ValidateSpec(s);
  s.mutable_safety()->mutable_q_filter()->mutable_dqn();
  EXPECT_THAT(Issues(s), HasIssue("safety.q_filter.dqn: hyperparameters for dqn but agent is sac"));
  s.mutable_safety()->mutable_q_filter()->mutable_sac()->set_gamma(0.9);
  EXPECT_THAT(Issues(s), HasIssue("safety.q_filter.sac.gamma: must equal safety.q_filter.gamma (0.99)"));
  s.mutable_safety()->mutable_q_filter()->set_gamma(0.9);
  EXPECT_TRUE(ValidateSpec(s).ok()) << ValidateSpec(s);
  s.mutable_safety()->mutable_q_filter()->set_horizon(100);
  EXPECT_THAT(Issues(s), HasIssue("safety.q_filter.horizon: must equal the environment's max_steps (200)"));
  s.mutable_safety()->mutable_q_filter()->set_horizon(200);
  s.mutable_safety()->mutable_q_filter()->mutable_eps2()->set_fixed(std::numeric_limits<double>::infinity());
  EXPECT_THAT(Issues(s), HasIssue("safety.q_filter.eps2.fixed: must be finite"));
  s.mutable_safety()->mutable_q_filter()->mutable_eps2()->mutable_alg1()->set_restarts(0);
  EXPECT_THAT(Issues(s), HasIssue("safety.q_filter.eps2.alg1.restarts: must be >= 1"));
  // Mode and filter message disagree.
  s = Minimal();
  s.mutable_safety()->mutable_cbf_qp();
  EXPECT_THAT(Issues(s), HasIssue("safety.cbf_qp: is set but safety.mode is not cbf_qp"));
  s.mutable_safety()->set_mode(v1::SAFETY_MODE_CBF_QP);
  EXPECT_THAT(Issues(s), HasIssue("safety.mode: cbf_qp needs the multi_agent environment"));
  // Sweeps need a q_filter.
  s = Minimal();
  s.mutable_sweep()->add_eps2(1.0);
  EXPECT_THAT(Issues(s), HasIssue("sweep.eps2: an eps2 sweep needs safety.mode q_filter"));
}

TEST(SpecValidateTest, BudgetRules) {
  v1::ExperimentSpec s = Minimal();
  s.mutable_budget()->set_total_steps(10);
  s.mutable_budget()->add_stages()->set_total_steps(10);
  EXPECT_THAT(Issues(s), HasIssue("budget.total_steps: set either total_steps or stages"));
  s.mutable_budget()->clear_total_steps();
  s.mutable_budget()->mutable_stages(0)->set_lambda_progress(10.0);
  EXPECT_THAT(Issues(s), HasIssue("budget.stages[0].lambda_progress: applies to the multi_agent"));
}

TEST(SpecValidateTest, ValidateSpecListsEveryIssue) {
  v1::ExperimentSpec s = Minimal();
  s.set_num_envs(0);
  s.mutable_environment()->mutable_double_integrator()->set_dt(-1.0);
  absl::Status st = ValidateSpec(s);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(st.message(), HasSubstr("environment.double_integrator.dt: must be > 0"));
  EXPECT_THAT(st.message(), HasSubstr("\nnum_envs: must be >= 1"));
}

}  // namespace
}  // namespace cosafe::experiment

namespace cosafe::experiment {
namespace {

TEST(SpecValidateTest, WrappedPoliciesNeedTheDubinsQFilter) {
  v1::ExperimentSpec s = Minimal();
  s.mutable_evaluation()->add_wrap()->set_kind(v1::ALGORITHM_KIND_PPO);
  EXPECT_THAT(Issues(s), HasIssue("evaluation.wrap: wrapped policies (Table 3.2) need"));
  s.mutable_environment()->mutable_dubins_car();
  s.mutable_safety()->set_mode(v1::SAFETY_MODE_Q_FILTER);
  s.mutable_safety()->mutable_q_filter()->set_agent(v1::SAFETY_AGENT_KIND_SAC);
  EXPECT_TRUE(ValidateSpec(s).ok()) << ValidateSpec(s);
  s.mutable_evaluation()->add_wrap()->set_kind(v1::ALGORITHM_KIND_DQN);
  EXPECT_THAT(Issues(s), HasIssue("evaluation.wrap[1].kind: must be one of ppo, ddpg, td3, sac, random"));
}

}  // namespace
}  // namespace cosafe::experiment
