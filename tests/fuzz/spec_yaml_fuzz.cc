// libFuzzer target: experiment files (libs/experiment/spec_yaml.h) from
// arbitrary bytes, through everything `cosafe run FILE` does before it
// builds anything: yaml-cpp, the reflection mapping onto ExperimentSpec,
// the variant and the overrides, ValidateSpec, and the conversions of a
// validated spec into library options (spec_convert.h).
//
// Leading comment lines choose the load options, so the mutator reaches
// ApplyVariant and ApplyOverride too (YAML ignores them):
//   #variant NAME     LoadOptions.variant = NAME
//   #set KEY=VALUE    appended to LoadOptions.overrides
// Aborts when ParseSpecYaml fails without a message, reports a code other
// than the documented ones, or accepts a spec that ValidateLoadedSpec then
// rejects; crashes, leaks, hangs and UB are reported by the sanitizers.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "absl/status/status.h"
#include "absl/strings/match.h"
#include "absl/strings/string_view.h"
#include "absl/strings/strip.h"
#include "libs/experiment/spec_convert.h"
#include "libs/experiment/spec_yaml.h"

namespace cosafe::experiment {
namespace {

void Check(bool ok) {
  if (!ok) std::abort();
}

// Reads the leading "#variant" / "#set" lines into `options`.
void ReadOptionLines(absl::string_view text, LoadOptions* options) {
  while (absl::StartsWith(text, "#")) {
    const size_t end = text.find('\n');
    const absl::string_view line = text.substr(0, end);
    absl::string_view rest = line;
    if (absl::ConsumePrefix(&rest, "#variant ")) {
      options->variant = std::string(rest);
    } else if (absl::ConsumePrefix(&rest, "#set ")) {
      options->overrides.emplace_back(rest);
    }
    if (end == absl::string_view::npos) return;
    text.remove_prefix(end + 1);
  }
}

// What the runner converts a validated spec into (errors are fine: some
// combinations are only rejected here).
void Convert(const v1::ExperimentSpec& spec) {
  const EnvFacts facts = DescribeEnvironment(spec.environment());
  (void)MakeEnvFactory(spec.environment());
  (void)EvaluationEnvironment(spec.environment());
  const uint64_t seed = RunSeeds(spec).front();
  const v1::Algorithm& a = spec.algorithm();
  switch (a.hyperparameters_case()) {
    case v1::Algorithm::kPpo:
      (void)ToPpoOptions(a.ppo(), seed, spec.num_envs() > 0 ? spec.num_envs() : 1);
      break;
    case v1::Algorithm::kSac:
      (void)ToSacOptions(a.sac(), seed);
      break;
    case v1::Algorithm::kDqn:
      (void)ToDqnOptions(a.dqn(), seed);
      break;
    case v1::Algorithm::kTd3:
      (void)ToTd3Options(a.td3(), seed);
      break;
    case v1::Algorithm::kDdpg:
      (void)ToDdpgOptions(a.ddpg(), seed);
      break;
    case v1::Algorithm::kSacLagrangian:
      (void)ToSacLagrangianOptions(a.sac_lagrangian(), seed, facts.max_steps);
      break;
    default:
      break;
  }
  if (spec.safety().has_q_filter()) {
    const v1::QFilter& q = spec.safety().q_filter();
    (void)ToSafetySacOptions(q, seed);
    (void)ToSafetyDqnOptions(q, seed);
    (void)ToSafetyRewardOptions(q, spec.environment());
    (void)ToQFilterSettings(q, spec.environment());
    (void)ToEps2Setting(q.eps2(), spec.environment(), seed);
  }
  if (spec.safety().has_cbf_qp() && spec.environment().has_multi_agent()) {
    (void)ToCbfQpFilterOptions(spec.safety().cbf_qp(), spec.environment().multi_agent());
  }
  const size_t stages = Stages(spec).size();
  for (size_t i = 0; i < stages && i < 8; ++i) {
    (void)ToTrainerOptions(spec, static_cast<int>(i), seed);
  }
  (void)ToEvalOptions(spec, seed);
}

}  // namespace
}  // namespace cosafe::experiment

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace ex = ::cosafe::experiment;
  const absl::string_view yaml(reinterpret_cast<const char*>(data), size);
  ex::LoadOptions options;
  ex::ReadOptionLines(yaml, &options);
  const absl::StatusOr<ex::LoadedSpec> loaded = ex::ParseSpecYaml(yaml, "fuzz.yaml", options);
  if (!loaded.ok()) {
    const absl::StatusCode code = loaded.status().code();
    ex::Check(!loaded.status().message().empty());
    ex::Check(code == absl::StatusCode::kInvalidArgument || code == absl::StatusCode::kNotFound);
    return 0;
  }
  ex::Check(ex::ValidateLoadedSpec(*loaded).ok());
  ex::Convert(loaded->spec);
  return 0;
}
