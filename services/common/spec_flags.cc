#include "services/common/spec_flags.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/experiment/spec_convert.h"
#include "libs/experiment/spec_yaml.h"
#include "libs/sim/double_integrator_1d.h"

namespace cosafe::services {
namespace {

namespace v1 = ::cosafe::experiment::v1;

absl::Status NotWired(const v1::ExperimentSpec& spec, absl::string_view what) {
  return absl::UnimplementedError(absl::StrCat(
      what, " for experiment '", spec.name(),
      "': only Q-filter recipe specs (environment.double_integrator, algorithm.kind sac, "
      "safety.mode q_filter with a sac agent) are wired so far"));
}

}  // namespace

void AddSpecFlags(CLI::App* app, SpecFlags* flags) {
  app->add_option("--experiment", flags->experiment, "experiment YAML (examples/*.yaml)");
  app->add_option("--variant", flags->variant, "variant of the experiment to apply");
  app->add_option("--set", flags->overrides, "override key=value (repeatable)");
  app->add_option("--env", flags->env,
                  "without --experiment: double_integrator, dubins_car, soft_limb or multi_agent")
      ->capture_default_str();
}

absl::StatusOr<v1::ExperimentSpec> LoadSpecFromFlags(const SpecFlags& flags) {
  if (!flags.experiment.empty()) {
    experiment::LoadOptions load;
    load.variant = flags.variant;
    load.overrides = flags.overrides;
    COSAFE_ASSIGN_OR_RETURN(experiment::LoadedSpec loaded,
                            experiment::LoadSpecFile(flags.experiment, load));
    return std::move(loaded.spec);
  }
  v1::ExperimentSpec spec;
  spec.set_name(absl::StrCat("cli_", flags.env));
  v1::Environment* env = spec.mutable_environment();
  if (flags.env == "double_integrator") {
    env->mutable_double_integrator();
  } else if (flags.env == "dubins_car") {
    env->mutable_dubins_car();
  } else if (flags.env == "soft_limb") {
    env->mutable_soft_limb();
  } else if (flags.env == "multi_agent") {
    env->mutable_multi_agent();
  } else {
    return absl::InvalidArgumentError(absl::StrCat(
        "--env '", flags.env, "': double_integrator, dubins_car, soft_limb or multi_agent"));
  }
  for (const std::string& o : flags.overrides) {
    COSAFE_ASSIGN_OR_RETURN(auto kv, experiment::ParseOverride(o));
    COSAFE_RETURN_IF_ERROR(experiment::ApplyOverride(&spec, kv.first, kv.second));
  }
  return spec;
}

uint64_t FirstRunSeed(const v1::ExperimentSpec& spec) { return experiment::RunSeeds(spec).front(); }

absl::StatusOr<sim::EnvFactory> EnvFactoryForSpec(const v1::ExperimentSpec& spec,
                                                  uint64_t run_seed) {
  if (experiment::IsQFilterRecipeSpec(spec)) {
    COSAFE_ASSIGN_OR_RETURN(experiment::QFilterRecipeOptions recipe,
                            experiment::ToQFilterRecipeOptions(spec, run_seed));
    sim::EnvFactory factory = experiment::RecipeEnvFactory(recipe);
    COSAFE_RETURN_IF_ERROR(factory().status());
    return factory;
  }
  return experiment::MakeEnvFactory(spec.environment());
}

absl::StatusOr<EnvSpaces> SpacesOf(const sim::EnvFactory& factory) {
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<sim::Env> env, factory());
  return EnvSpaces{env->observation_space(), env->action_space()};
}

absl::StatusOr<experiment::PolicyFactory> AlgorithmFactoryForSpec(
    const v1::ExperimentSpec& spec, uint64_t run_seed) {
  if (!experiment::IsQFilterRecipeSpec(spec)) return NotWired(spec, "policy factory");
  COSAFE_ASSIGN_OR_RETURN(experiment::QFilterRecipeOptions recipe,
                          experiment::ToQFilterRecipeOptions(spec, run_seed));
  return experiment::MakeQFilterPolicyFactory(recipe);
}

absl::StatusOr<BehaviourDefaults> BehaviourForSpec(const v1::ExperimentSpec& spec,
                                                   uint64_t run_seed) {
  BehaviourDefaults out;
  if (!experiment::IsQFilterRecipeSpec(spec)) return out;
  COSAFE_ASSIGN_OR_RETURN(experiment::QFilterRecipeOptions recipe,
                          experiment::ToQFilterRecipeOptions(spec, run_seed));
  out.random_steps = recipe.env_kind == experiment::RecipeEnvKind::kSoftLimb
                         ? recipe.task_dqn.learning_starts
                         : recipe.task.learning_starts;
  out.secondary_policy = "safety";
  out.secondary_probability = recipe.behaviour_safety_mix;
  return out;
}

absl::StatusOr<UpdateCriticFactory> CriticFactoryForSpec(
    const v1::ExperimentSpec& spec, uint64_t run_seed) {
  if (!experiment::IsQFilterRecipeSpec(spec)) return NotWired(spec, "safety critic factory");
  COSAFE_ASSIGN_OR_RETURN(experiment::QFilterRecipeOptions recipe,
                          experiment::ToQFilterRecipeOptions(spec, run_seed));
  experiment::SafetyCriticFactory bytes_factory = experiment::MakeQFilterCriticFactory(recipe);
  return UpdateCriticFactory(
      [bytes_factory](const transport::PolicyUpdate& update) {
        return bytes_factory(absl::string_view(
            reinterpret_cast<const char*>(update.checkpoint.data()), update.checkpoint.size()));
      });
}

}  // namespace cosafe::services
