// Semantic validation of an ExperimentSpec: every declared field range (the
// (range) option of experiment.proto, checked generically by reflection),
// every double finite, required fields, and the cross-field rules:
//   name: 1..128 of [A-Za-z0-9_.-]; seeds distinct; an environment is chosen;
//   environment: safe bounds within absolute bounds, goals and fixed starts
//     inside the safe set, keep-out disc inside the arena, soft-limb target
//     of 2 values, multi-agent m <= N-1, d_s_min <= d_s_max, alpha_min <=
//     alpha_max, obs_h_min < obs_h_max; then the environment's own Create;
//   algorithm: kind set; hyperparameters (if given) match the kind; DQN needs
//     a discrete action space, PPO/SAC/TD3/DDPG/SAC-Lagrangian/Recovery RL a
//     continuous one; PPO batch_size <= n_steps * num_envs; then the
//     algorithm's own options validator;
//   safety: the filter message matches the mode; cbf_qp needs multi_agent; a
//     q_filter needs a safety agent whose kind fits the action space (SAC:
//     continuous, DQN: discrete), whose hyperparameters match it and whose
//     gamma (if set) equals q_filter.gamma; horizon (if set) equals the
//     environment's max_steps; eps2.fixed finite;
//   budget: total_steps and stages not both; stage overrides of
//     lambda_progress / use_safety_rewards need multi_agent;
//   sweep: needs safety.mode q_filter; values finite;
//   variants: each override applies and the varied spec is valid.
#pragma once

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "proto/cosafe/experiment/v1/experiment.pb.h"

namespace cosafe::experiment {


struct SpecIssue {
  std::string path;     // key path, e.g. "environment.double_integrator.dt" ("" = whole spec)
  std::string message;  // e.g. "must be > 0, got -1"
};

// Every issue found, in field order.
std::vector<SpecIssue> CheckSpec(const v1::ExperimentSpec& spec);

// OK, or InvalidArgument listing every issue as "path: message", one a line.
absl::Status ValidateSpec(const v1::ExperimentSpec& spec);

}  // namespace cosafe::experiment
