// Weight initialisers for MlpT, drawing from a core::RandomStream so that a
// run seed fixes every initial parameter bit for bit.
//
// Matrices are out x in (fan_out x fan_in), as in mlp.h. Biases are set to
// zero except by kTorchDefault, which reproduces torch.nn.Linear's default
// (weights and biases U(-1/sqrt(fan_in), 1/sqrt(fan_in))), the init SB3
// uses for SAC, TD3, DDPG and DQN networks.
#pragma once

#include "Eigen/Core"
#include "libs/core/random.h"
#include "libs/nn/mlp.h"

namespace cosafe::nn {

// Orthogonal init (torch.nn.init.orthogonal_): QR of a Gaussian matrix with
// the signs of R's diagonal folded into Q, scaled by `gain`. For a
// rows <= cols matrix the rows are orthonormal (W W^T = gain^2 I), else the
// columns (W^T W = gain^2 I).
template <typename Scalar>
void InitOrthogonal(Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>> w,
                    double gain, core::RandomStream& rng);
// Xavier/Glorot uniform: U(-a, a), a = gain * sqrt(6 / (fan_in + fan_out)).
template <typename Scalar>
void InitXavierUniform(Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>> w,
                       double gain, core::RandomStream& rng);
// He/Kaiming normal (fan_in mode): N(0, gain^2 / fan_in); gain sqrt(2) for relu.
template <typename Scalar>
void InitHeNormal(Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>> w,
                  double gain, core::RandomStream& rng);
// He/Kaiming uniform (fan_in mode): U(-a, a), a = gain * sqrt(3 / fan_in).
template <typename Scalar>
void InitHeUniform(Eigen::Ref<Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>> w,
                   double gain, core::RandomStream& rng);

enum class InitScheme : int8_t {
  kOrthogonal,     // SB3 ActorCriticPolicy (PPO, A2C) with ortho_init=True
  kXavierUniform,  // gains as given
  kHeNormal,
  kHeUniform,
  kTorchDefault,   // torch.nn.Linear default; gains ignored; biases uniform
};

// How to initialise a whole MLP: hidden layers with `hidden_gain`, the last
// layer with `output_gain`.
struct MlpInit {
  InitScheme scheme = InitScheme::kOrthogonal;
  double hidden_gain = 1.4142135623730951;  // sqrt(2), SB3
  double output_gain = 1.0;

  // SB3 PPO presets: hidden sqrt(2); policy head 0.01; value head 1.
  static MlpInit PpoPolicy() { return {InitScheme::kOrthogonal, 1.4142135623730951, 0.01}; }
  static MlpInit PpoValue() { return {InitScheme::kOrthogonal, 1.4142135623730951, 1.0}; }
  static MlpInit TorchDefault() { return {InitScheme::kTorchDefault, 1.0, 1.0}; }
};

// Initialises every layer of `net` (weights by `init`, biases zero except
// kTorchDefault) and zeroes its gradients. Layers are drawn in order, weight
// then bias, from `rng`.
template <typename Scalar>
void InitMlp(MlpT<Scalar>& net, const MlpInit& init, core::RandomStream& rng);

}  // namespace cosafe::nn
