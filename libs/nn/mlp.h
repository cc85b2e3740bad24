// Dense multi-layer perceptron with batched forward and backward passes.
//
// Conventions (every libs/nn and libs/rl API follows them):
//  * Batches are column-major: a batch of B samples of dimension d is a
//    d x B matrix, one column per sample. A single observation is d x 1.
//  * All parameters of a network live in ONE contiguous flat vector
//    (params()); gradients live in a second flat vector of the same layout
//    (grads()). Optimisers (Adam), gradient clipping, Polyak averaging and
//    checkpoints act on these flat vectors.
//  * Flat layout: for layer l = 0..L-1 in order, the weight matrix W_l
//    (out_l x in_l, column-major) followed by the bias b_l (out_l). Layer l
//    computes a_{l+1} = f_l(W_l a_l + b_l); f is the hidden activation for
//    every layer except the last, which uses the output activation.
//  * Activations of a pass are stored in a caller-owned MlpWorkspace, so
//    several passes through the same network can coexist (a critic on
//    (s, a) and on (s', a')); the network itself is not modified by
//    Forward, which is const.
//  * Steady state allocates nothing: a workspace is sized on the first pass
//    with a given batch size and reused; products are noalias() GEMMs.
//    Changing the batch size of a workspace reallocates it (keep one
//    workspace per batch size in hot loops).
//
// MlpT<double> exists for finite-difference gradient tests; Mlp (float) is
// what algorithms use.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace cosafe::nn {

enum class Activation : int8_t { kIdentity, kTanh, kRelu };

// "identity", "tanh", "relu".
absl::string_view ActivationName(Activation a);
absl::StatusOr<Activation> ParseActivation(absl::string_view name);

// Shape of an MLP: input_dim -> hidden[0] -> ... -> hidden[n-1] -> output_dim.
struct MlpSpec {
  int input_dim = 0;
  std::vector<int> hidden;
  int output_dim = 0;
  Activation hidden_activation = Activation::kTanh;
  Activation output_activation = Activation::kIdentity;

  friend bool operator==(const MlpSpec&, const MlpSpec&) = default;
};

// InvalidArgument naming the field when a dimension is < 1 (or absurdly
// large: more than 2^26 parameters).
absl::Status ValidateMlpSpec(const MlpSpec& spec);
// "64 -> [256, 256] tanh -> 2 identity", for error messages and logs.
std::string MlpSpecDebugString(const MlpSpec& spec);
// Number of scalars in the flat parameter vector of `spec` (no validation).
int64_t MlpParameterCount(const MlpSpec& spec);

// What Backward does with the parameter gradient buffer.
enum class ParamGrad : int8_t {
  kOverwrite,   // grads() = d loss / d params of this pass
  kAccumulate,  // grads() += d loss / d params (sum over several passes)
  kSkip,        // grads() untouched: only the input gradient is wanted
                // (SAC's actor loss backpropagates through a critic)
};

template <typename Scalar>
class MlpT;

// Per-pass storage: the input and post-activation output of every layer and
// the backward deltas. Owned by the caller; bound to one network shape.
template <typename Scalar>
class MlpWorkspaceT {
 public:
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;

  MlpWorkspaceT() = default;
  // Pre-sizes for `net` and batch size `batch` (optional: Forward sizes it).
  MlpWorkspaceT(const MlpT<Scalar>& net, Eigen::Index batch) { Resize(net, batch); }

  // Sizes the buffers for `net` and `batch`; a no-op if already sized so.
  void Resize(const MlpT<Scalar>& net, Eigen::Index batch);

  Eigen::Index batch() const { return batch_; }
  // Output of the last Forward (output_dim x batch).
  const Matrix& output() const { return acts_.back(); }
  // d loss / d input of the last Backward with want_input_grad
  // (input_dim x batch).
  const Matrix& input_grad() const { return input_grad_; }
  // Post-activation output of layer l (l = 0 is the input copy).
  const Matrix& activation(int l) const { return acts_[static_cast<size_t>(l)]; }

 private:
  friend class MlpT<Scalar>;
  Eigen::Index batch_ = -1;
  std::vector<Matrix> acts_;    // acts_[0] = input, acts_[l+1] = layer l output
  std::vector<Matrix> deltas_;  // deltas_[l] = d loss / d pre-activation of layer l
  Matrix input_grad_;
};

template <typename Scalar>
class MlpT {
 public:
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  using ConstMatrixMap = Eigen::Map<const Matrix>;
  using VectorMap = Eigen::Map<Vector>;
  using ConstVectorMap = Eigen::Map<const Vector>;
  using Workspace = MlpWorkspaceT<Scalar>;

  // Checks the spec (COSAFE_CHECK: use Create for user-supplied specs).
  // Parameters and gradients start at zero: call an initialiser (init.h).
  explicit MlpT(const MlpSpec& spec);
  static absl::StatusOr<MlpT> Create(const MlpSpec& spec);

  MlpT(const MlpT&) = default;
  MlpT& operator=(const MlpT&) = default;
  MlpT(MlpT&&) noexcept = default;
  MlpT& operator=(MlpT&&) noexcept = default;

  const MlpSpec& spec() const { return spec_; }
  int input_dim() const { return spec_.input_dim; }
  int output_dim() const { return spec_.output_dim; }
  int num_layers() const { return static_cast<int>(layers_.size()); }
  int layer_in(int l) const { return layers_[static_cast<size_t>(l)].in; }
  int layer_out(int l) const { return layers_[static_cast<size_t>(l)].out; }
  Activation layer_activation(int l) const { return layers_[static_cast<size_t>(l)].act; }
  Eigen::Index num_params() const { return params_.size(); }

  // The flat parameter and gradient vectors (layout in the file comment).
  Vector& params() { return params_; }
  const Vector& params() const { return params_; }
  Vector& grads() { return grads_; }
  const Vector& grads() const { return grads_; }
  void ZeroGrads() { grads_.setZero(); }

  // Views of layer l's weight (out x in) and bias (out) inside params() /
  // grads().
  Eigen::Map<Matrix> weight(int l);
  ConstMatrixMap weight(int l) const;
  VectorMap bias(int l);
  ConstVectorMap bias(int l) const;
  Eigen::Map<Matrix> weight_grad(int l);
  VectorMap bias_grad(int l);
  // Offset of layer l's weight / bias in the flat vector.
  Eigen::Index weight_offset(int l) const { return layers_[static_cast<size_t>(l)].w_off; }
  Eigen::Index bias_offset(int l) const { return layers_[static_cast<size_t>(l)].b_off; }

  // Forward pass of a batch (input_dim x B); returns ws.output()
  // (output_dim x B). The input is copied into the workspace, so the caller
  // may reuse its buffer before Backward. `input` binds without a copy to a
  // Matrix, a Map or a block of whole columns; other expressions are
  // evaluated into a temporary (which allocates).
  const Matrix& Forward(const Eigen::Ref<const Matrix>& input, Workspace& ws) const;

  // Backward pass for the Forward last run with `ws`: `output_grad` is
  // d loss / d output (output_dim x B, same B). Parameter gradients go to
  // grads() as `mode` says; with `want_input_grad`, d loss / d input is left
  // in ws.input_grad(). The loss is whatever the caller differentiates: for
  // a mean over the batch, scale output_grad by 1/B.
  void Backward(const Eigen::Ref<const Matrix>& output_grad, Workspace& ws,
                ParamGrad mode = ParamGrad::kOverwrite, bool want_input_grad = false);

  // Same as Backward but never touches grads(): a const network can pass
  // gradients to its input (critic held const by an actor update).
  void BackwardInputOnly(const Eigen::Ref<const Matrix>& output_grad, Workspace& ws) const;

 private:
  struct Layer {
    int in = 0;
    int out = 0;
    Activation act = Activation::kIdentity;
    Eigen::Index w_off = 0;
    Eigen::Index b_off = 0;
  };
  template <bool kParamGrads>
  void BackwardImpl(const Eigen::Ref<const Matrix>& output_grad, Workspace& ws, ParamGrad mode,
                    bool want_input_grad, Vector* grads) const;

  friend class MlpWorkspaceT<Scalar>;
  MlpSpec spec_;
  std::vector<Layer> layers_;
  Vector params_;
  Vector grads_;
};

using Mlp = MlpT<float>;
using MlpWorkspace = MlpWorkspaceT<float>;

extern template class MlpT<float>;
extern template class MlpT<double>;
extern template class MlpWorkspaceT<float>;
extern template class MlpWorkspaceT<double>;

}  // namespace cosafe::nn
