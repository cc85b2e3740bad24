#include "services/limb_gateway/limb_critic.h"

#include <fstream>
#include <sstream>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/experiment/q_filter_recipe.h"
#include "libs/experiment/q_filter_spec.h"
#include "libs/experiment/spec_yaml.h"

namespace cosafe::services {
namespace {

absl::StatusOr<LoadedLimbCritic> Build(const experiment::v1::ExperimentSpec& spec,
                                       absl::string_view checkpoint, std::string source) {
  if (!experiment::IsQFilterRecipeSpec(spec)) {
    return absl::FailedPreconditionError(
        absl::StrCat(source, ": not a Q-filter experiment (safety.mode q_filter)"));
  }
  COSAFE_ASSIGN_OR_RETURN(const experiment::QFilterRecipeOptions recipe,
                          experiment::ToQFilterRecipeOptions(spec, 0));
  if (recipe.env_kind != experiment::RecipeEnvKind::kSoftLimb) {
    return absl::FailedPreconditionError(
        absl::StrCat(source, ": the experiment's environment is not the soft limb"));
  }
  LoadedLimbCritic out;
  out.limb = recipe.soft_limb;
  COSAFE_ASSIGN_OR_RETURN(out.critic, experiment::MakeQFilterCriticFactory(recipe)(checkpoint));
  out.source = std::move(source);
  return out;
}

}  // namespace

absl::StatusOr<LoadedLimbCritic> LoadLimbCriticFromRun(MetricsReader& reader,
                                                      const std::string& run_id) {
  COSAFE_ASSIGN_OR_RETURN(const store::RunRecord run, reader.GetRun(run_id));
  COSAFE_ASSIGN_OR_RETURN(const experiment::LoadedSpec loaded,
                          experiment::ParseSpecYaml(run.spec, absl::StrCat("run ", run_id, " spec")));
  COSAFE_ASSIGN_OR_RETURN(const store::Artifact ckpt, reader.GetArtifact(run_id, "checkpoints/safety.ckpt"));
  COSAFE_ASSIGN_OR_RETURN(
      LoadedLimbCritic out,
      Build(loaded.spec, ckpt.bytes, absl::StrCat("run ", run_id, " in ", reader.source())));
  COSAFE_ASSIGN_OR_RETURN(const auto tags, reader.GetTags(run_id));
  if (auto it = tags.find("eps2"); it != tags.end()) {
    double v = 0.0;
    if (!absl::SimpleAtod(it->second, &v) || !std::isfinite(v)) {
      return absl::DataLossError(absl::StrCat("run ", run_id, ": tag eps2 = \"", it->second, "\" is not a finite number"));
    }
    out.eps2 = v;
  }
  return out;
}

absl::StatusOr<LoadedLimbCritic> LoadLimbCriticFromFiles(const std::string& experiment_path,
                                                        const std::string& checkpoint_path) {
  COSAFE_ASSIGN_OR_RETURN(const experiment::LoadedSpec loaded, experiment::LoadSpecFile(experiment_path));
  std::ifstream in(checkpoint_path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("checkpoint ", checkpoint_path, ": cannot open"));
  std::ostringstream bytes;
  bytes << in.rdbuf();
  return Build(loaded.spec, bytes.str(), checkpoint_path);
}

}  // namespace cosafe::services
