// Twin Delayed DDPG (Fujimoto et al. 2018), Stable-Baselines3 TD3 semantics;
// the update is documented in off_policy_deterministic.h.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/rl/off_policy_deterministic.h"

namespace cosafe::rl {

struct Td3Options {
  double learning_rate = 1e-3;        // Adam lr of actor and critics; > 0; SB3 1e-3
  int64_t buffer_size = 1'000'000;    // replay capacity, transitions; >= 1; SB3 1e6
  int64_t learning_starts = 100;      // env steps of uniform random actions; >= 0; SB3 100
  int batch_size = 256;               // minibatch, transitions; >= 1; SB3 (>= 1.8) 256
  double tau = 0.005;                 // Polyak coefficient of the targets; in (0, 1]; SB3 0.005
  double gamma = 0.99;                // discount; in [0, 1]; SB3 0.99
  int train_freq = 1;                 // vector steps collected per Step; >= 1; SB3 1
  int gradient_steps = 1;             // gradient steps per Step; >= 0; SB3 1
  int policy_delay = 2;               // critic updates per actor/target update; >= 1; SB3 2
  double target_policy_noise = 0.2;   // std of the target smoothing noise (scaled actions); >= 0; SB3 0.2
  double target_noise_clip = 0.5;     // clip of that noise; >= 0; SB3 0.5
  // Std of the Gaussian exploration noise on scaled actions, >= 0. SB3's
  // default is no action noise (action_noise=None), with which TD3 barely
  // explores; 0.1 is the value of the TD3 paper and of SB3's examples.
  double exploration_noise = 0.1;
  std::vector<int> net_arch = {400, 300};  // hidden widths of actor and critics; SB3 [400, 300]
  nn::Activation activation = nn::Activation::kRelu;  // hidden activation; SB3 relu
  int n_critics = 2;                  // twin critics; >= 1; SB3 2
  bool normalize_observations = false;  // running mean/std on observations; SB3: no
  uint64_t seed = 0;                  // seed of every random stream; default 0
};

// InvalidArgument naming the field.
absl::Status ValidateTd3Options(const Td3Options& options);

class Td3 : public DeterministicActorCritic {
 public:
  // obs_space: a box; action_space: a finite box.
  static absl::StatusOr<std::unique_ptr<Td3>> Create(const sim::Space& obs_space,
                                                     const sim::Space& action_space,
                                                     const Td3Options& options);
  std::string name() const override { return "td3"; }
  const Td3Options& options() const { return options_; }

 private:
  Td3(const sim::Space& obs_space, const sim::Space& action_space, const Td3Options& options);
  Td3Options options_;
};

}  // namespace cosafe::rl
