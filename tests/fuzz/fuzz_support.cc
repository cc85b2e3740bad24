#include "tests/fuzz/fuzz_support.h"

#include <cstring>
#include <utility>

#include "libs/core/check.h"
#include "libs/experiment/algorithm_factory.h"
#include "libs/experiment/spec_convert.h"
#include "libs/experiment/spec_yaml.h"
#include "libs/nn/checkpoint.h"

namespace cosafe::fuzz {
namespace {

// Environment + algorithm of each fuzz algorithm (validation is off: the
// rest of an experiment file does not matter here).
constexpr const char* kAlgorithmSpecs[] = {
    "environment: {double_integrator: {}}\n"
    "algorithm: {kind: ppo, ppo: {policy_hidden: [4], value_hidden: [4],"
    " normalize_observations: true}}\n",
    "environment: {double_integrator: {}}\n"
    "algorithm: {kind: sac, sac: {net_arch: [4], normalize_observations: true}}\n",
    "environment: {soft_limb: {}}\n"
    "algorithm: {kind: dqn, dqn: {net_arch: [4], normalize_observations: true}}\n",
    "environment: {double_integrator: {}}\n"
    "algorithm: {kind: td3, td3: {net_arch: [4], normalize_observations: true}}\n",
    "environment: {double_integrator: {}}\n"
    "algorithm: {kind: ddpg, ddpg: {net_arch: [4], normalize_observations: true}}\n",
    "environment: {double_integrator: {}}\n"
    "algorithm: {kind: sac_lagrangian, sac_lagrangian: {sac: {net_arch: [4],"
    " normalize_observations: true}}}\n",
};

void PutLe(uint64_t v, int bytes, char* out) {
  for (int i = 0; i < bytes; ++i) out[i] = static_cast<char>((v >> (8 * i)) & 0xFFU);
}

}  // namespace

std::vector<FuzzAlgorithm> MakeFuzzAlgorithms() {
  std::vector<FuzzAlgorithm> out;
  experiment::LoadOptions options;
  options.validate = false;
  for (const char* yaml : kAlgorithmSpecs) {
    auto loaded = experiment::ParseSpecYaml(yaml, "fuzz_algorithms.yaml", options);
    COSAFE_CHECK(loaded.ok(), "fuzz algorithm spec: {}", loaded.status().ToString());
    auto algorithm = experiment::MakeTaskAlgorithm(loaded->spec, /*run_seed=*/1);
    COSAFE_CHECK(algorithm.ok(), "fuzz algorithm: {}", algorithm.status().ToString());
    auto factory = experiment::MakeEnvFactory(loaded->spec.environment());
    COSAFE_CHECK(factory.ok(), "fuzz environment: {}", factory.status().ToString());
    auto env = (*factory)();
    COSAFE_CHECK(env.ok(), "fuzz environment: {}", env.status().ToString());
    out.push_back({*std::move(algorithm), (*env)->observation_space().dim()});
  }
  return out;
}

std::string FrameCheckpointPayload(absl::string_view payload) {
  std::string out(nn::kCheckpointHeaderSize, '\0');
  std::memcpy(out.data(), nn::kCheckpointMagic, 4);
  PutLe(nn::kCheckpointFrameVersion, 4, out.data() + 4);
  PutLe(payload.size(), 8, out.data() + 8);
  PutLe(nn::Crc32(payload), 4, out.data() + 16);
  out.append(payload.data(), payload.size());
  return out;
}

}  // namespace cosafe::fuzz
