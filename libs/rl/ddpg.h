// Deep Deterministic Policy Gradient (Lillicrap et al. 2016), Stable-Baselines3
// DDPG semantics: TD3's update (off_policy_deterministic.h) with one critic,
// policy_delay 1 and no target policy smoothing.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/rl/off_policy_deterministic.h"

namespace cosafe::rl {

struct DdpgOptions {
  double learning_rate = 1e-3;        // Adam lr of actor and critic; > 0; SB3 1e-3
  int64_t buffer_size = 1'000'000;    // replay capacity, transitions; >= 1; SB3 1e6
  int64_t learning_starts = 100;      // env steps of uniform random actions; >= 0; SB3 100
  int batch_size = 256;               // minibatch, transitions; >= 1; SB3 (>= 1.8) 256
  double tau = 0.005;                 // Polyak coefficient of the targets; in (0, 1]; SB3 0.005
  double gamma = 0.99;                // discount; in [0, 1]; SB3 0.99
  int train_freq = 1;                 // vector steps collected per Step; >= 1; SB3 1
  int gradient_steps = 1;             // gradient steps per Step; >= 0; SB3 1
  // Std of the Gaussian exploration noise on scaled actions, >= 0. SB3's
  // default is none (action_noise=None); 0.1 as in SB3's examples.
  double exploration_noise = 0.1;
  std::vector<int> net_arch = {400, 300};  // hidden widths of actor and critic; SB3 [400, 300]
  nn::Activation activation = nn::Activation::kRelu;  // hidden activation; SB3 relu
  bool normalize_observations = false;  // running mean/std on observations; SB3: no
  uint64_t seed = 0;                  // seed of every random stream; default 0
};

// InvalidArgument naming the field.
absl::Status ValidateDdpgOptions(const DdpgOptions& options);

class Ddpg : public DeterministicActorCritic {
 public:
  // obs_space: a box; action_space: a finite box.
  static absl::StatusOr<std::unique_ptr<Ddpg>> Create(const sim::Space& obs_space,
                                                      const sim::Space& action_space,
                                                      const DdpgOptions& options);
  std::string name() const override { return "ddpg"; }
  const DdpgOptions& options() const { return options_; }

 private:
  Ddpg(const sim::Space& obs_space, const sim::Space& action_space, const DdpgOptions& options);
  DdpgOptions options_;
};

}  // namespace cosafe::rl
