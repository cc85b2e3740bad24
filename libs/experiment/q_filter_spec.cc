#include "libs/experiment/q_filter_spec.h"

#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "google/protobuf/descriptor.h"
#include "google/protobuf/message.h"
#include "libs/core/status.h"
#include "libs/experiment/spec_convert.h"
#include "libs/nn/checkpoint.h"
#include "libs/sim/double_integrator_1d.h"

namespace cosafe::experiment {
namespace {

namespace pb = ::google::protobuf;

absl::Status Prefixed(absl::string_view prefix, const absl::Status& s) {
  if (s.ok()) return s;
  return absl::Status(s.code(), absl::StrCat(prefix, ": ", s.message()));
}

// A safety critic that owns its agent.
class OwningCritic final : public safety::SafetyCritic {
 public:
  OwningCritic(std::unique_ptr<rl::OffPolicyAlgorithm> agent,
               std::unique_ptr<safety::SafetyCritic> critic)
      : agent_(std::move(agent)), critic_(std::move(critic)) {}
  double Q(const Eigen::VectorXd& x, const Eigen::VectorXd& u) override { return critic_->Q(x, u); }
  void SafeAction(const Eigen::VectorXd& x, Eigen::VectorXd* u) override {
    critic_->SafeAction(x, u);
  }
  double V(const Eigen::VectorXd& x) override { return critic_->V(x); }
  void GradV(const Eigen::VectorXd& x, Eigen::VectorXd* g) override { critic_->GradV(x, g); }

 private:
  std::unique_ptr<rl::OffPolicyAlgorithm> agent_;
  std::unique_ptr<safety::SafetyCritic> critic_;
};

std::string ScalarText(const pb::Message& m, const pb::FieldDescriptor* f, int index) {
  const pb::Reflection* r = m.GetReflection();
  const bool rep = f->is_repeated();
  switch (f->cpp_type()) {
    case pb::FieldDescriptor::CPPTYPE_INT32:
      return absl::StrCat(rep ? r->GetRepeatedInt32(m, f, index) : r->GetInt32(m, f));
    case pb::FieldDescriptor::CPPTYPE_INT64:
      return absl::StrCat(rep ? r->GetRepeatedInt64(m, f, index) : r->GetInt64(m, f));
    case pb::FieldDescriptor::CPPTYPE_UINT32:
      return absl::StrCat(rep ? r->GetRepeatedUInt32(m, f, index) : r->GetUInt32(m, f));
    case pb::FieldDescriptor::CPPTYPE_UINT64:
      return absl::StrCat(rep ? r->GetRepeatedUInt64(m, f, index) : r->GetUInt64(m, f));
    case pb::FieldDescriptor::CPPTYPE_DOUBLE:
      return absl::StrCat(rep ? r->GetRepeatedDouble(m, f, index) : r->GetDouble(m, f));
    case pb::FieldDescriptor::CPPTYPE_FLOAT:
      return absl::StrCat(rep ? r->GetRepeatedFloat(m, f, index) : r->GetFloat(m, f));
    case pb::FieldDescriptor::CPPTYPE_BOOL:
      return (rep ? r->GetRepeatedBool(m, f, index) : r->GetBool(m, f)) ? "true" : "false";
    case pb::FieldDescriptor::CPPTYPE_ENUM:
      return (rep ? r->GetRepeatedEnum(m, f, index) : r->GetEnum(m, f))->name();
    case pb::FieldDescriptor::CPPTYPE_STRING:
      return rep ? r->GetRepeatedString(m, f, index) : r->GetString(m, f);
    case pb::FieldDescriptor::CPPTYPE_MESSAGE:
      break;
  }
  return "";
}

void Flatten(const pb::Message& m, const std::string& prefix,
             std::map<std::string, std::string>* out) {
  std::vector<const pb::FieldDescriptor*> fields;
  m.GetReflection()->ListFields(m, &fields);
  const pb::Reflection* r = m.GetReflection();
  for (const pb::FieldDescriptor* f : fields) {
    const std::string path = prefix.empty() ? f->name() : absl::StrCat(prefix, ".", f->name());
    if (f->is_map()) {
      for (int i = 0; i < r->FieldSize(m, f); ++i) {
        const pb::Message& entry = r->GetRepeatedMessage(m, f, i);
        const pb::FieldDescriptor* key = entry.GetDescriptor()->FindFieldByName("key");
        const pb::FieldDescriptor* value = entry.GetDescriptor()->FindFieldByName("value");
        const std::string entry_path = absl::StrCat(path, ".", ScalarText(entry, key, 0));
        if (value->cpp_type() == pb::FieldDescriptor::CPPTYPE_MESSAGE) {
          Flatten(entry.GetReflection()->GetMessage(entry, value), entry_path, out);
        } else {
          (*out)[entry_path] = ScalarText(entry, value, 0);
        }
      }
    } else if (f->cpp_type() == pb::FieldDescriptor::CPPTYPE_MESSAGE) {
      if (f->is_repeated()) {
        for (int i = 0; i < r->FieldSize(m, f); ++i) {
          Flatten(r->GetRepeatedMessage(m, f, i), absl::StrCat(path, "[", i, "]"), out);
        }
      } else {
        const pb::Message& sub = r->GetMessage(m, f);
        std::vector<const pb::FieldDescriptor*> sub_fields;
        sub.GetReflection()->ListFields(sub, &sub_fields);
        if (sub_fields.empty()) {
          (*out)[path] = "{}";  // selected oneof member with every default
        } else {
          Flatten(sub, path, out);
        }
      }
    } else if (f->is_repeated()) {
      std::vector<std::string> items;
      for (int i = 0; i < r->FieldSize(m, f); ++i) items.push_back(ScalarText(m, f, i));
      (*out)[path] = absl::StrCat("[", absl::StrJoin(items, ", "), "]");
    } else {
      (*out)[path] = ScalarText(m, f, 0);
    }
  }
}

}  // namespace

namespace {

bool IsRecoveryRlSpec(const v1::ExperimentSpec& spec) {
  const v1::SafetyMode mode = spec.safety().mode();
  return spec.environment().kind_case() == v1::Environment::kDubinsCar &&
         spec.algorithm().kind() == v1::ALGORITHM_KIND_RECOVERY_RL &&
         (mode == v1::SAFETY_MODE_UNSPECIFIED || mode == v1::SAFETY_MODE_NONE) &&
         spec.algorithm().checkpoint().empty();
}

}  // namespace

bool IsQFilterRecipeSpec(const v1::ExperimentSpec& spec) {
  if (IsRecoveryRlSpec(spec)) return true;
  if (spec.safety().mode() != v1::SAFETY_MODE_Q_FILTER ||
      !spec.safety().q_filter().checkpoint().empty() || !spec.algorithm().checkpoint().empty()) {
    return false;
  }
  const v1::SafetyAgentKind agent = spec.safety().q_filter().agent();
  switch (spec.environment().kind_case()) {
    case v1::Environment::kDoubleIntegrator:
    case v1::Environment::kDubinsCar:
      return spec.algorithm().kind() == v1::ALGORITHM_KIND_SAC && agent == v1::SAFETY_AGENT_KIND_SAC;
    case v1::Environment::kSoftLimb:
      return spec.algorithm().kind() == v1::ALGORITHM_KIND_DQN &&
             agent == v1::SAFETY_AGENT_KIND_DQN &&
             spec.environment().soft_limb().action_mode() !=
                 v1::SOFT_LIMB_ACTION_MODE_CONTINUOUS;
    default:
      return false;
  }
}

absl::StatusOr<QFilterRecipeOptions> ToQFilterRecipeOptions(const v1::ExperimentSpec& spec,
                                                            uint64_t run_seed) {
  if (!IsQFilterRecipeSpec(spec)) {
    return absl::InvalidArgumentError(
        "not a Q-filter recipe: needs safety.mode q_filter (no checkpoints) with "
        "environment.double_integrator or dubins_car, algorithm.kind sac and "
        "safety.q_filter.agent sac; or environment.soft_limb (discrete), algorithm.kind dqn and "
        "agent dqn; or environment.dubins_car with algorithm.kind recovery_rl");
  }
  QFilterRecipeOptions o;
  const v1::Environment& env = spec.environment();
  switch (env.kind_case()) {
    case v1::Environment::kDubinsCar: {
      o.env_kind = RecipeEnvKind::kDubinsCar;
      COSAFE_ASSIGN_OR_RETURN(o.dubins, ToDubinsCarOptions(env.dubins_car()));
      break;
    }
    case v1::Environment::kSoftLimb: {
      o.env_kind = RecipeEnvKind::kSoftLimb;
      COSAFE_ASSIGN_OR_RETURN(o.soft_limb, ToSoftLimbOptions(env.soft_limb()));
      break;
    }
    default: {
      COSAFE_ASSIGN_OR_RETURN(o.env, ToDoubleIntegratorOptions(env.double_integrator()));
      break;
    }
  }
  if (spec.has_num_envs()) o.num_envs = spec.num_envs();
  o.seed = run_seed;
  const std::vector<v1::CurriculumStage> stages = Stages(spec);
  if (stages.size() != 1) {
    return absl::InvalidArgumentError("budget.stages: the Q-filter recipe has one training stage");
  }
  if (spec.budget().has_total_steps()) o.total_steps = spec.budget().total_steps();
  const int env_max_steps = DescribeEnvironment(env).max_steps;
  if (IsRecoveryRlSpec(spec)) {
    // Recovery RL [47] (see q_filter_recipe.h): the recovery agent is the
    // safety agent with the risk reward, switching at eps_risk during
    // training and evaluation; no Alg. 1, no eq. 3.6, no behaviour mix.
    const v1::RecoveryRlHyperparameters& rr = spec.algorithm().recovery_rl();
    o.reward_kind = SafetyRewardKind::kRisk;
    o.task = internal::FillSacOver(rr.task(), 0, DefaultTaskSacOptions());
    COSAFE_RETURN_IF_ERROR(Prefixed("algorithm.recovery_rl.task", rl::ValidateSacOptions(o.task)));
    o.safety = internal::FillSacOver(rr.recovery(), 0, DefaultSafetySacOptions());
    if (!rr.risk_net_arch().empty()) {
      o.safety.net_arch.assign(rr.risk_net_arch().begin(), rr.risk_net_arch().end());
    }
    o.reward.gamma = rr.has_gamma_risk() ? rr.gamma_risk() : 0.8;
    o.reward.horizon = env_max_steps;
    o.safety.gamma = o.reward.gamma;
    COSAFE_RETURN_IF_ERROR(
        Prefixed("algorithm.recovery_rl.recovery", rl::ValidateSacOptions(o.safety)));
    if (rr.offline_steps() > 0) {
      return absl::UnimplementedError(
          "algorithm.recovery_rl.offline_steps: offline pre-training of Q_risk on a violation "
          "dataset is not implemented (the risk critic learns online; leave it 0)");
    }
    const double eps_risk = rr.has_eps_risk() ? rr.eps_risk() : 0.3;
    o.unsafe_loss_weight = 0.0;
    o.gate = false;
    o.behaviour_safety_mix = 0.0;
    o.filter_during_training = true;
    o.train_eps2 = -eps_risk;
    o.run_alg1 = false;
    o.eps2_override = -eps_risk;
  } else {
    const v1::QFilter& qf = spec.safety().q_filter();
    COSAFE_ASSIGN_OR_RETURN(o.reward, ToSafetyRewardOptions(qf, env));
    if (o.env_kind == RecipeEnvKind::kSoftLimb) {
      o.task_dqn = internal::FillDqnOver(spec.algorithm().dqn(), 0, DefaultTaskDqnOptions());
      COSAFE_RETURN_IF_ERROR(Prefixed("algorithm.dqn", rl::ValidateDqnOptions(o.task_dqn)));
      o.safety_dqn = internal::FillDqnOver(qf.dqn(), 0, DefaultSafetyDqnOptions());
      o.safety_dqn.gamma = o.reward.gamma;
      COSAFE_RETURN_IF_ERROR(
          Prefixed("safety.q_filter.dqn", rl::ValidateDqnOptions(o.safety_dqn)));
    } else {
      o.task = internal::FillSacOver(spec.algorithm().sac(), 0, DefaultTaskSacOptions());
      COSAFE_RETURN_IF_ERROR(Prefixed("algorithm.sac", rl::ValidateSacOptions(o.task)));
      o.safety = internal::FillSacOver(qf.sac(), 0, DefaultSafetySacOptions());
      o.safety.gamma = o.reward.gamma;
      COSAFE_RETURN_IF_ERROR(Prefixed("safety.q_filter.sac", rl::ValidateSacOptions(o.safety)));
    }
    COSAFE_ASSIGN_OR_RETURN(const QFilterSettings settings, ToQFilterSettings(qf, env));
    o.gate = settings.gate;
    o.unsafe_loss_weight = settings.unsafe_loss_weight;
    o.filter_during_training = settings.filter_during_training;
    if (qf.has_behaviour_safety_mix()) o.behaviour_safety_mix = qf.behaviour_safety_mix();
    if (qf.eps2().source_case() == v1::Eps2::kFixed) {
      COSAFE_ASSIGN_OR_RETURN(const Eps2Setting eps2, ToEps2Setting(qf.eps2(), env, 0));
      o.run_alg1 = false;
      o.eps2_override = eps2.fixed;
    } else {
      o.alg1 = internal::FillAlg1Over(qf.eps2().alg1(), DefaultRecipeAlg1Options());
    }
  }
  const v1::Evaluation& ev = spec.evaluation();
  if (ev.has_episodes()) o.eval_episodes = ev.episodes();
  if (ev.seeds_size() > 0) o.eval_seed = ev.seeds(0);
  if (spec.output().has_value_grid()) {
    o.grid_nx = o.grid_nv = spec.output().value_grid();
  }
  if (o.env_kind != RecipeEnvKind::kDoubleIntegrator) {
    o.sweep_eps2.assign(spec.sweep().eps2().begin(), spec.sweep().eps2().end());
  } else if (spec.sweep().eps2_size() > 0) {
    return absl::InvalidArgumentError(
        "sweep.eps2: the eps2 sweep (Fig. 3.5) runs on the Dubins car, not the double integrator");
  }
  COSAFE_RETURN_IF_ERROR(ValidateQFilterRecipeOptions(o));
  return o;
}

PolicyFactory MakeQFilterPolicyFactory(const QFilterRecipeOptions& options) {
  return [options](const std::string& policy) -> absl::StatusOr<std::unique_ptr<rl::Algorithm>> {
    if (policy != "task" && policy != "safety") {
      return absl::NotFoundError(absl::StrCat("the Q-filter recipe has policies \"task\" and "
                                              "\"safety\", not \"", policy, "\""));
    }
    COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<rl::OffPolicyAlgorithm> agent,
                            MakeRecipeAgent(options, policy == "safety"));
    return std::unique_ptr<rl::Algorithm>(std::move(agent));
  };
}

SafetyCriticFactory MakeQFilterCriticFactory(const QFilterRecipeOptions& options) {
  return [options](absl::string_view bytes)
             -> absl::StatusOr<std::unique_ptr<safety::SafetyCritic>> {
    COSAFE_ASSIGN_OR_RETURN(const nn::ckpt_pb::Checkpoint ckpt, nn::DecodeCheckpoint(bytes));
    COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<rl::OffPolicyAlgorithm> agent,
                            MakeRecipeAgent(options, /*safety_agent=*/true));
    COSAFE_RETURN_IF_ERROR(agent->LoadCheckpoint(ckpt));
    COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<safety::SafetyCritic> critic,
                            MakeAgentCritic(agent.get()));
    return std::unique_ptr<safety::SafetyCritic>(
        new OwningCritic(std::move(agent), std::move(critic)));
  };
}

std::map<std::string, std::string> SpecParams(const v1::ExperimentSpec& spec) {
  std::map<std::string, std::string> out;
  Flatten(spec, "", &out);
  return out;
}

}  // namespace cosafe::experiment
