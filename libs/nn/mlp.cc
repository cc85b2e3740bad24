#include "libs/nn/mlp.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "libs/core/check.h"

namespace cosafe::nn {

absl::string_view ActivationName(Activation a) {
  switch (a) {
    case Activation::kIdentity:
      return "identity";
    case Activation::kTanh:
      return "tanh";
    case Activation::kRelu:
      return "relu";
  }
  return "unknown";
}

absl::StatusOr<Activation> ParseActivation(absl::string_view name) {
  if (name == "identity" || name == "linear") return Activation::kIdentity;
  if (name == "tanh") return Activation::kTanh;
  if (name == "relu") return Activation::kRelu;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown activation '", name, "' (expected identity, tanh or relu)"));
}

int64_t MlpParameterCount(const MlpSpec& spec) {
  int64_t total = 0;
  int64_t in = spec.input_dim;
  for (int h : spec.hidden) {
    total += (in + 1) * h;
    in = h;
  }
  total += (in + 1) * spec.output_dim;
  return total;
}

absl::Status ValidateMlpSpec(const MlpSpec& spec) {
  constexpr int kMaxDim = 1 << 20;
  if (spec.input_dim < 1 || spec.input_dim > kMaxDim) {
    return absl::InvalidArgumentError(
        absl::StrCat("mlp spec: input_dim must be in [1, ", kMaxDim, "], got ", spec.input_dim));
  }
  if (spec.output_dim < 1 || spec.output_dim > kMaxDim) {
    return absl::InvalidArgumentError(
        absl::StrCat("mlp spec: output_dim must be in [1, ", kMaxDim, "], got ", spec.output_dim));
  }
  for (size_t i = 0; i < spec.hidden.size(); ++i) {
    if (spec.hidden[i] < 1 || spec.hidden[i] > kMaxDim) {
      return absl::InvalidArgumentError(absl::StrCat("mlp spec: hidden[", i, "] must be in [1, ",
                                                     kMaxDim, "], got ", spec.hidden[i]));
    }
  }
  constexpr int64_t kMaxParams = int64_t{1} << 26;
  if (MlpParameterCount(spec) > kMaxParams) {
    return absl::InvalidArgumentError(absl::StrCat("mlp spec: ", MlpParameterCount(spec),
                                                   " parameters exceed the limit ", kMaxParams));
  }
  return absl::OkStatus();
}

std::string MlpSpecDebugString(const MlpSpec& spec) {
  return absl::StrCat(spec.input_dim, " -> [", absl::StrJoin(spec.hidden, ", "), "] ",
                      ActivationName(spec.hidden_activation), " -> ", spec.output_dim, " ",
                      ActivationName(spec.output_activation));
}

// ---------------------------------------------------------------- workspace

template <typename Scalar>
void MlpWorkspaceT<Scalar>::Resize(const MlpT<Scalar>& net, Eigen::Index batch) {
  const size_t layers = static_cast<size_t>(net.num_layers());
  bool same = batch == batch_ && acts_.size() == layers + 1 && deltas_.size() == layers &&
              acts_[0].rows() == net.input_dim();
  for (size_t l = 0; same && l < layers; ++l) {
    same = acts_[l + 1].rows() == net.layer_out(static_cast<int>(l));
  }
  if (same) return;
  acts_.resize(layers + 1);
  deltas_.resize(layers);
  acts_[0].resize(net.input_dim(), batch);
  for (size_t l = 0; l < layers; ++l) {
    acts_[l + 1].resize(net.layer_out(static_cast<int>(l)), batch);
    deltas_[l].resize(net.layer_out(static_cast<int>(l)), batch);
  }
  input_grad_.resize(net.input_dim(), batch);
  batch_ = batch;
}

// ---------------------------------------------------------------- network

template <typename Scalar>
MlpT<Scalar>::MlpT(const MlpSpec& spec) : spec_(spec) {
  const absl::Status status = ValidateMlpSpec(spec);
  COSAFE_CHECK(status.ok(), "{}", status.ToString());
  Eigen::Index offset = 0;
  int in = spec.input_dim;
  const size_t n = spec.hidden.size() + 1;
  layers_.reserve(n);
  for (size_t l = 0; l < n; ++l) {
    Layer layer;
    layer.in = in;
    layer.out = l + 1 < n ? spec.hidden[l] : spec.output_dim;
    layer.act = l + 1 < n ? spec.hidden_activation : spec.output_activation;
    layer.w_off = offset;
    offset += Eigen::Index{layer.in} * layer.out;
    layer.b_off = offset;
    offset += layer.out;
    layers_.push_back(layer);
    in = layer.out;
  }
  params_ = Vector::Zero(offset);
  grads_ = Vector::Zero(offset);
}

template <typename Scalar>
absl::StatusOr<MlpT<Scalar>> MlpT<Scalar>::Create(const MlpSpec& spec) {
  const absl::Status status = ValidateMlpSpec(spec);
  if (!status.ok()) return status;
  return MlpT(spec);
}

template <typename Scalar>
Eigen::Map<typename MlpT<Scalar>::Matrix> MlpT<Scalar>::weight(int l) {
  const Layer& L = layers_[static_cast<size_t>(l)];
  return Eigen::Map<Matrix>(params_.data() + L.w_off, L.out, L.in);
}
template <typename Scalar>
typename MlpT<Scalar>::ConstMatrixMap MlpT<Scalar>::weight(int l) const {
  const Layer& L = layers_[static_cast<size_t>(l)];
  return ConstMatrixMap(params_.data() + L.w_off, L.out, L.in);
}
template <typename Scalar>
typename MlpT<Scalar>::VectorMap MlpT<Scalar>::bias(int l) {
  const Layer& L = layers_[static_cast<size_t>(l)];
  return VectorMap(params_.data() + L.b_off, L.out);
}
template <typename Scalar>
typename MlpT<Scalar>::ConstVectorMap MlpT<Scalar>::bias(int l) const {
  const Layer& L = layers_[static_cast<size_t>(l)];
  return ConstVectorMap(params_.data() + L.b_off, L.out);
}
template <typename Scalar>
Eigen::Map<typename MlpT<Scalar>::Matrix> MlpT<Scalar>::weight_grad(int l) {
  const Layer& L = layers_[static_cast<size_t>(l)];
  return Eigen::Map<Matrix>(grads_.data() + L.w_off, L.out, L.in);
}
template <typename Scalar>
typename MlpT<Scalar>::VectorMap MlpT<Scalar>::bias_grad(int l) {
  const Layer& L = layers_[static_cast<size_t>(l)];
  return VectorMap(grads_.data() + L.b_off, L.out);
}

namespace {

// z <- f(z + b) column by column. Per-column vector expressions: Eigen's
// colwise() broadcast does not vectorise the fused tanh (2x slower).
template <typename Matrix, typename Bias>
void BiasActivate(Activation act, const Bias& b, Matrix& z) {
  using Scalar = typename Matrix::Scalar;
  for (Eigen::Index j = 0; j < z.cols(); ++j) {
    auto col = z.col(j).array();
    switch (act) {
      case Activation::kIdentity:
        col += b.array();
        break;
      case Activation::kTanh:
        col = (col + b.array()).tanh();
        break;
      case Activation::kRelu:
        col = (col + b.array()).max(Scalar(0));
        break;
    }
  }
}

// d <- d * f'(.) where `a` is the post-activation output f(z).
template <typename Matrix>
void MultiplyDerivative(Activation act, const Matrix& a, Matrix& d) {
  using Scalar = typename Matrix::Scalar;
  switch (act) {
    case Activation::kIdentity:
      break;
    case Activation::kTanh:
      d.array() *= Scalar(1) - a.array().square();
      break;
    case Activation::kRelu:
      d.array() = (a.array() > Scalar(0)).select(d.array(), Scalar(0));
      break;
  }
}

}  // namespace

template <typename Scalar>
const typename MlpT<Scalar>::Matrix& MlpT<Scalar>::Forward(const Eigen::Ref<const Matrix>& input,
                                                           Workspace& ws) const {
  COSAFE_CHECK(input.rows() == spec_.input_dim, "Mlp::Forward: input has {} rows, network expects {}",
               input.rows(), spec_.input_dim);
  ws.Resize(*this, input.cols());
  ws.acts_[0] = input;
  if (input.cols() == 1) {
    // Single sample: compile-time vector types select Eigen's GEMV kernel
    // directly (the runtime GEMM -> GEMV dispatch costs ~25 % here).
    for (size_t l = 0; l < layers_.size(); ++l) {
      const Layer& L = layers_[l];
      VectorMap z(ws.acts_[l + 1].data(), L.out);
      const ConstVectorMap a(ws.acts_[l].data(), L.in);
      z.noalias() = weight(static_cast<int>(l)) * a;
      BiasActivate(L.act, bias(static_cast<int>(l)), z);
    }
    return ws.acts_.back();
  }
  for (size_t l = 0; l < layers_.size(); ++l) {
    const Layer& L = layers_[l];
    Matrix& z = ws.acts_[l + 1];
    z.noalias() = weight(static_cast<int>(l)) * ws.acts_[l];
    BiasActivate(L.act, bias(static_cast<int>(l)), z);
  }
  return ws.acts_.back();
}

template <typename Scalar>
template <bool kParamGrads>
void MlpT<Scalar>::BackwardImpl(const Eigen::Ref<const Matrix>& output_grad, Workspace& ws,
                                ParamGrad mode, bool want_input_grad, Vector* grads) const {
  const size_t n = layers_.size();
  COSAFE_CHECK(ws.deltas_.size() == n && ws.batch_ == output_grad.cols() &&
                   output_grad.rows() == spec_.output_dim,
               "Mlp::Backward: output_grad is {}x{}, the workspace holds a forward pass of batch {}",
               output_grad.rows(), output_grad.cols(), ws.batch_);
  ws.deltas_[n - 1] = output_grad;
  MultiplyDerivative(layers_[n - 1].act, ws.acts_[n], ws.deltas_[n - 1]);
  for (size_t li = n; li-- > 0;) {
    const Layer& L = layers_[li];
    const Matrix& delta = ws.deltas_[li];
    const Matrix& layer_input = ws.acts_[li];
    if constexpr (kParamGrads) {
      Eigen::Map<Matrix> dw(grads->data() + L.w_off, L.out, L.in);
      VectorMap db(grads->data() + L.b_off, L.out);
      if (mode == ParamGrad::kOverwrite) {
        dw.noalias() = delta * layer_input.transpose();
        db.noalias() = delta.rowwise().sum();
      } else {
        dw.noalias() += delta * layer_input.transpose();
        db.noalias() += delta.rowwise().sum();
      }
    }
    if (li > 0) {
      Matrix& prev = ws.deltas_[li - 1];
      prev.noalias() = weight(static_cast<int>(li)).transpose() * delta;
      MultiplyDerivative(layers_[li - 1].act, ws.acts_[li], prev);
    } else if (want_input_grad) {
      ws.input_grad_.noalias() = weight(0).transpose() * delta;
    }
  }
}

template <typename Scalar>
void MlpT<Scalar>::Backward(const Eigen::Ref<const Matrix>& output_grad, Workspace& ws,
                            ParamGrad mode, bool want_input_grad) {
  if (mode == ParamGrad::kSkip) {
    BackwardImpl<false>(output_grad, ws, mode, want_input_grad, nullptr);
  } else {
    BackwardImpl<true>(output_grad, ws, mode, want_input_grad, &grads_);
  }
}

template <typename Scalar>
void MlpT<Scalar>::BackwardInputOnly(const Eigen::Ref<const Matrix>& output_grad,
                                     Workspace& ws) const {
  BackwardImpl<false>(output_grad, ws, ParamGrad::kSkip, true, nullptr);
}

template class MlpT<float>;
template class MlpT<double>;
template class MlpWorkspaceT<float>;
template class MlpWorkspaceT<double>;

}  // namespace cosafe::nn
