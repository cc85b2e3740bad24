// The environment interface, with Gymnasium semantics.
//
// Reset(seed) starts an episode and writes the first observation;
// Step(action) advances one time step and writes {observation, reward,
// terminated, truncated, info}. `terminated` means the MDP reached a terminal
// state (e.g. entering the unsafe set where the environment ends episodes
// there); `truncated` means the time limit T was hit. Every environment
// reports in `info` the safety signals the thesis's methods need: the cost
// (1 when unsafe), the unsafe flag, and the signed distance d(x) to the
// unsafe set (positive inside the safe set; eq. 3.4 normalises it).
//
// Outputs are written into caller-owned structs so that the steady-state
// step allocates nothing. Bad actions (wrong size, non-finite, a discrete
// index out of range) are an InvalidArgument status and leave the state
// unchanged; out-of-range box actions are clipped and reported in info.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <utility>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "libs/sim/space.h"

namespace cosafe::sim {

struct StepInfo {
  double cost = 0.0;              // 1 when the new state is unsafe, else 0
  bool unsafe = false;            // the new state lies in X_unsafe
  double signed_distance = 0.0;   // d(x') to X_unsafe: > 0 safe, <= 0 unsafe
  bool goal_reached = false;      // the task's goal condition holds at x'
  bool action_clipped = false;    // the box action was outside its bounds
  double action_clip_amount = 0;  // largest per-element clip applied
};

struct StepResult {
  Eigen::VectorXd observation;
  double reward = 0.0;
  bool terminated = false;
  bool truncated = false;
  StepInfo info;
};

class Env {
 public:
  virtual ~Env() = default;

  // A short stable name, e.g. "double_integrator_1d".
  virtual std::string name() const = 0;
  virtual const Space& observation_space() const = 0;
  virtual const Space& action_space() const = 0;

  // Starts an episode from a start state drawn with `seed`.
  virtual absl::Status Reset(uint64_t seed, Eigen::VectorXd* observation) = 0;
  // Advances one step. Requires a Reset first (FailedPrecondition otherwise
  // and after the episode ended).
  virtual absl::Status Step(const Eigen::VectorXd& action, StepResult* result) = 0;

  // The full physical state (may differ from the observation, e.g. the
  // limb's coil temperatures); used by analytic checks and by Alg. 1, which
  // rolls the safety policy out from chosen states.
  virtual Eigen::VectorXd State() const = 0;
  // Sets the physical state and restarts the episode clock at t = 0.
  // InvalidArgument when the size is wrong or an element is non-finite.
  virtual absl::Status SetState(const Eigen::VectorXd& state, Eigen::VectorXd* observation) = 0;

  // Convenience wrapper returning the first observation by value.
  absl::StatusOr<Eigen::VectorXd> Reset(uint64_t seed) {
    Eigen::VectorXd observation;
    absl::Status status = Reset(seed, &observation);
    if (!status.ok()) return status;
    return observation;
  }
};

// Creates a fresh environment; VecEnv uses one to build its instances.
using EnvFactory = std::function<absl::StatusOr<std::unique_ptr<Env>>()>;

// The factory of environment type E with fixed options (E::Create(options)
// returning StatusOr<unique_ptr<E>>).
template <typename E, typename Options>
EnvFactory EnvFactoryFor(Options options) {
  return [options]() -> absl::StatusOr<std::unique_ptr<Env>> {
    absl::StatusOr<std::unique_ptr<E>> env = E::Create(options);
    if (!env.ok()) return env.status();
    return std::unique_ptr<Env>(std::move(*env));
  };
}

}  // namespace cosafe::sim
