// N instances of one environment stepped together, with auto-reset and
// per-instance seeds (Gymnasium's SyncVectorEnv / SB3's DummyVecEnv).
//
// Layout: one column per instance. observations is obs_dim x N, actions
// act_dim x N. When instance i ends (terminated or truncated) its terminal
// observation goes to final_observations.col(i) and observations.col(i)
// already holds the first observation of its next episode.
//
// Seeds: instance i draws the seed of each of its episodes from the stream
// DeriveSeed(options.seed, i), so a run seed reproduces every instance's
// episodes bit for bit, independently of N.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "libs/core/random.h"
#include "libs/sim/env.h"

namespace cosafe::sim {

struct VecEnvOptions {
  int num_envs = 1;   // number of instances N, >= 1; default 1
  uint64_t seed = 0;  // run seed from which every instance's stream derives; default 0
};

struct VecStepResult {
  Eigen::MatrixXd observations;        // obs_dim x N, after auto-reset
  Eigen::VectorXd rewards;             // N
  std::vector<uint8_t> terminated;     // N, 1 where the episode terminated
  std::vector<uint8_t> truncated;      // N, 1 where the time limit was hit
  std::vector<StepInfo> infos;         // N
  Eigen::MatrixXd final_observations;  // obs_dim x N; valid where terminated|truncated
};

class VecEnv {
 public:
  static absl::StatusOr<std::unique_ptr<VecEnv>> Create(const EnvFactory& factory,
                                                        const VecEnvOptions& options);

  int num_envs() const { return static_cast<int>(envs_.size()); }
  const Space& observation_space() const { return envs_.front()->observation_space(); }
  const Space& action_space() const { return envs_.front()->action_space(); }
  Env& env(int i) { return *envs_[static_cast<size_t>(i)]; }
  // Episodes finished so far, summed over instances.
  int64_t episodes_finished() const { return episodes_finished_; }

  // Resets every instance with its next episode seed.
  absl::Status Reset(Eigen::MatrixXd* observations);
  // Steps every instance. All actions are validated before any instance
  // moves, so a bad column leaves every instance untouched.
  absl::Status Step(const Eigen::MatrixXd& actions, VecStepResult* result);

 private:
  explicit VecEnv(std::vector<std::unique_ptr<Env>> envs, uint64_t seed);
  uint64_t NextEpisodeSeed(int i) { return streams_[static_cast<size_t>(i)].NextU64(); }

  std::vector<std::unique_ptr<Env>> envs_;
  std::vector<core::RandomStream> streams_;
  Eigen::VectorXd action_scratch_;
  Eigen::VectorXd obs_scratch_;
  StepResult step_scratch_;
  bool reset_done_ = false;
  int64_t episodes_finished_ = 0;
};

}  // namespace cosafe::sim
