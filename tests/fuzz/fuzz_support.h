// Shared by the checkpoint fuzzer and the seed writer of tests/fuzz: the
// algorithms the checkpoint fuzzer loads into and the checkpoint framing.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/string_view.h"
#include "libs/rl/algorithm.h"

namespace cosafe::fuzz {

// One small untrained algorithm of every kind MakeTaskAlgorithm builds
// (PPO, SAC, DQN, TD3, DDPG, SAC-Lagrangian), each with a 4-unit hidden
// layer and an observation normaliser, so that their checkpoints are a few
// hundred bytes. COSAFE_CHECKs that each one builds.
struct FuzzAlgorithm {
  std::unique_ptr<rl::Algorithm> algorithm;
  int obs_dim = 0;  // of its environment's observation space
};
std::vector<FuzzAlgorithm> MakeFuzzAlgorithms();

// The framed checkpoint (nn/checkpoint.h) of `payload`: header with the
// right length and CRC, so the fuzzer mutates the protobuf itself.
std::string FrameCheckpointPayload(absl::string_view payload);

}  // namespace cosafe::fuzz
