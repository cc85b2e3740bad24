#include "libs/nn/checkpoint.h"

#include <array>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <set>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "libs/core/check.h"
#include "libs/core/status.h"

namespace cosafe::nn {
namespace {

constexpr std::array<uint32_t, 256> MakeCrcTable() {
  std::array<uint32_t, 256> table{};
  for (uint32_t i = 0; i < 256; ++i) {
    uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1U) != 0 ? 0xEDB88320U ^ (c >> 1) : c >> 1;
    table[i] = c;
  }
  return table;
}
constexpr std::array<uint32_t, 256> kCrcTable = MakeCrcTable();

void PutU32(uint32_t v, char* out) {
  for (int i = 0; i < 4; ++i) out[i] = static_cast<char>((v >> (8 * i)) & 0xFFU);
}
void PutU64(uint64_t v, char* out) {
  for (int i = 0; i < 8; ++i) out[i] = static_cast<char>((v >> (8 * i)) & 0xFFU);
}
uint32_t GetU32(const char* in) {
  uint32_t v = 0;
  for (int i = 0; i < 4; ++i) v |= uint32_t{static_cast<unsigned char>(in[i])} << (8 * i);
  return v;
}
uint64_t GetU64(const char* in) {
  uint64_t v = 0;
  for (int i = 0; i < 8; ++i) v |= uint64_t{static_cast<unsigned char>(in[i])} << (8 * i);
  return v;
}

ckpt_pb::Activation ActivationToProto(Activation a) {
  switch (a) {
    case Activation::kIdentity:
      return ckpt_pb::ACTIVATION_IDENTITY;
    case Activation::kTanh:
      return ckpt_pb::ACTIVATION_TANH;
    case Activation::kRelu:
      return ckpt_pb::ACTIVATION_RELU;
  }
  return ckpt_pb::ACTIVATION_UNSPECIFIED;
}

absl::StatusOr<Activation> ActivationFromProto(ckpt_pb::Activation a, absl::string_view field) {
  switch (a) {
    case ckpt_pb::ACTIVATION_IDENTITY:
      return Activation::kIdentity;
    case ckpt_pb::ACTIVATION_TANH:
      return Activation::kTanh;
    case ckpt_pb::ACTIVATION_RELU:
      return Activation::kRelu;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat(field, ": unknown or unspecified activation ", static_cast<int>(a)));
  }
}

absl::Status CheckFiniteFloats(const google::protobuf::RepeatedField<float>& values,
                               absl::string_view what) {
  for (int i = 0; i < values.size(); ++i) {
    if (!std::isfinite(values.Get(i))) {
      return absl::InvalidArgumentError(absl::StrCat(what, " value ", i, " is not finite"));
    }
  }
  return absl::OkStatus();
}

std::string ShapeString(const std::vector<int64_t>& shape) {
  return absl::StrCat("[", absl::StrJoin(shape, ", "), "]");
}

}  // namespace

uint32_t Crc32(absl::string_view bytes) {
  uint32_t c = 0xFFFFFFFFU;
  for (char ch : bytes) {
    c = kCrcTable[(c ^ static_cast<unsigned char>(ch)) & 0xFFU] ^ (c >> 8);
  }
  return c ^ 0xFFFFFFFFU;
}

ckpt_pb::MlpSpec SpecToProto(const MlpSpec& spec) {
  ckpt_pb::MlpSpec proto;
  proto.set_input_dim(spec.input_dim);
  for (int h : spec.hidden) proto.add_hidden_widths(h);
  proto.set_output_dim(spec.output_dim);
  proto.set_hidden_activation(ActivationToProto(spec.hidden_activation));
  proto.set_output_activation(ActivationToProto(spec.output_activation));
  return proto;
}

absl::StatusOr<MlpSpec> SpecFromProto(const ckpt_pb::MlpSpec& proto) {
  MlpSpec spec;
  spec.input_dim = proto.input_dim();
  spec.hidden.assign(proto.hidden_widths().begin(), proto.hidden_widths().end());
  spec.output_dim = proto.output_dim();
  COSAFE_ASSIGN_OR_RETURN(spec.hidden_activation,
                          ActivationFromProto(proto.hidden_activation(), "spec.hidden_activation"));
  COSAFE_ASSIGN_OR_RETURN(spec.output_activation,
                          ActivationFromProto(proto.output_activation(), "spec.output_activation"));
  COSAFE_RETURN_IF_ERROR(ValidateMlpSpec(spec));
  return spec;
}

ckpt_pb::Checkpoint NewCheckpoint(absl::string_view algorithm, int64_t step) {
  ckpt_pb::Checkpoint ckpt;
  ckpt.set_format_version(static_cast<ckpt_pb::FormatVersion>(kCheckpointFormatVersion));
  ckpt.mutable_metadata()->set_algorithm(std::string(algorithm));
  ckpt.mutable_metadata()->set_step(step);
  return ckpt;
}

void AddNetwork(absl::string_view name, const Mlp& net, ckpt_pb::Checkpoint* ckpt) {
  ckpt_pb::Network* n = ckpt->add_networks();
  n->set_name(std::string(name));
  *n->mutable_spec() = SpecToProto(net.spec());
  auto* params = n->mutable_parameters();
  params->Resize(static_cast<int>(net.num_params()), 0.0F);
  std::memcpy(params->mutable_data(), net.params().data(),
              static_cast<size_t>(net.num_params()) * sizeof(float));
}

void AddNormalizer(const RunningMeanStd& rms, ckpt_pb::Checkpoint* ckpt) {
  ckpt_pb::Normalizer* n = ckpt->mutable_normalizer();
  n->Clear();
  for (Eigen::Index i = 0; i < rms.mean().size(); ++i) n->add_mean(rms.mean()(i));
  for (Eigen::Index i = 0; i < rms.var().size(); ++i) n->add_var(rms.var()(i));
  n->set_count(rms.count());
  n->set_epsilon(rms.options().norm_epsilon);
  n->set_clip(rms.options().clip);
}

void AddTensor(absl::string_view name, std::vector<int64_t> shape, std::span<const float> values,
               ckpt_pb::Checkpoint* ckpt) {
  int64_t count = 1;
  for (int64_t s : shape) count *= s;
  COSAFE_CHECK(count == static_cast<int64_t>(values.size()),
               "AddTensor({}): shape holds {} values, got {}", std::string(name), count,
               values.size());
  ckpt_pb::Tensor* t = ckpt->add_tensors();
  t->set_name(std::string(name));
  for (int64_t s : shape) t->add_shape(s);
  t->mutable_values()->Add(values.begin(), values.end());
}

absl::Status ValidateCheckpoint(const ckpt_pb::Checkpoint& ckpt) {
  if (ckpt.format_version() != kCheckpointFormatVersion) {
    return absl::FailedPreconditionError(
        absl::StrCat("checkpoint format version mismatch: file has version ",
                     static_cast<int>(ckpt.format_version()), ", this build reads version ",
                     kCheckpointFormatVersion));
  }
  std::set<std::string> names;
  for (int i = 0; i < ckpt.networks_size(); ++i) {
    const ckpt_pb::Network& n = ckpt.networks(i);
    const std::string what = absl::StrCat("network '", n.name(), "'");
    if (n.name().empty()) {
      return absl::InvalidArgumentError(absl::StrCat("checkpoint network ", i, " has no name"));
    }
    if (!names.insert(n.name()).second) {
      return absl::InvalidArgumentError(absl::StrCat("checkpoint: duplicate ", what));
    }
    absl::StatusOr<MlpSpec> spec = SpecFromProto(n.spec());
    if (!spec.ok()) return core::Annotate(spec.status(), what);
    const int64_t expected = MlpParameterCount(*spec);
    if (n.parameters_size() != expected) {
      return absl::InvalidArgumentError(
          absl::StrCat(what, " shape mismatch: spec ", MlpSpecDebugString(*spec), " needs ",
                       expected, " parameters, checkpoint holds ", n.parameters_size()));
    }
    COSAFE_RETURN_IF_ERROR(CheckFiniteFloats(n.parameters(), absl::StrCat(what, " parameter")));
  }
  if (ckpt.has_normalizer()) {
    const ckpt_pb::Normalizer& n = ckpt.normalizer();
    if (n.mean_size() < 1 || n.mean_size() != n.var_size()) {
      return absl::InvalidArgumentError(absl::StrCat("checkpoint normalizer: mean has ",
                                                     n.mean_size(), " entries, var ", n.var_size()));
    }
    for (int i = 0; i < n.mean_size(); ++i) {
      if (!std::isfinite(n.mean(i)) || !std::isfinite(n.var(i)) || n.var(i) < 0.0) {
        return absl::InvalidArgumentError(
            absl::StrCat("checkpoint normalizer: entry ", i, " is not finite (or var < 0)"));
      }
    }
    if (!std::isfinite(n.count()) || n.count() <= 0.0 || !std::isfinite(n.epsilon()) ||
        n.epsilon() < 0.0 || std::isnan(n.clip())) {
      return absl::InvalidArgumentError("checkpoint normalizer: bad count, epsilon or clip");
    }
  }
  std::set<std::string> tensor_names;
  for (const ckpt_pb::Tensor& t : ckpt.tensors()) {
    const std::string what = absl::StrCat("tensor '", t.name(), "'");
    if (t.name().empty()) return absl::InvalidArgumentError("checkpoint tensor without a name");
    if (!tensor_names.insert(t.name()).second) {
      return absl::InvalidArgumentError(absl::StrCat("checkpoint: duplicate ", what));
    }
    int64_t count = 1;
    for (int64_t s : t.shape()) {
      if (s < 0 || s > (int64_t{1} << 31)) {
        return absl::InvalidArgumentError(absl::StrCat(what, ": bad dimension ", s));
      }
      // A repeated field holds at most INT_MAX values: a larger product is
      // refused before it can overflow (found by fuzz_checkpoint).
      if (s != 0 && count > std::numeric_limits<int>::max() / s) {
        return absl::InvalidArgumentError(absl::StrCat(what, ": shape holds more values than a checkpoint can"));
      }
      count *= s;
    }
    if (count != t.values_size()) {
      return absl::InvalidArgumentError(absl::StrCat(what, " shape mismatch: shape holds ", count,
                                                     " values, checkpoint has ", t.values_size()));
    }
    COSAFE_RETURN_IF_ERROR(CheckFiniteFloats(t.values(), what));
  }
  return absl::OkStatus();
}

const ckpt_pb::Network* FindNetwork(const ckpt_pb::Checkpoint& ckpt, absl::string_view name) {
  for (const ckpt_pb::Network& n : ckpt.networks()) {
    if (n.name() == name) return &n;
  }
  return nullptr;
}

const ckpt_pb::Tensor* FindTensor(const ckpt_pb::Checkpoint& ckpt, absl::string_view name) {
  for (const ckpt_pb::Tensor& t : ckpt.tensors()) {
    if (t.name() == name) return &t;
  }
  return nullptr;
}

absl::StatusOr<Mlp> LoadNetworkAs(const ckpt_pb::Checkpoint& ckpt, absl::string_view name) {
  const ckpt_pb::Network* n = FindNetwork(ckpt, name);
  if (n == nullptr) {
    return absl::NotFoundError(absl::StrCat("checkpoint has no network '", name, "'"));
  }
  absl::StatusOr<MlpSpec> spec = SpecFromProto(n->spec());
  if (!spec.ok()) return core::Annotate(spec.status(), absl::StrCat("network '", name, "'"));
  Mlp net(*spec);
  COSAFE_RETURN_IF_ERROR(LoadNetwork(ckpt, name, &net));
  return net;
}

absl::Status LoadNetwork(const ckpt_pb::Checkpoint& ckpt, absl::string_view name, Mlp* net) {
  const ckpt_pb::Network* n = FindNetwork(ckpt, name);
  if (n == nullptr) {
    return absl::NotFoundError(absl::StrCat("checkpoint has no network '", name, "'"));
  }
  const std::string what = absl::StrCat("network '", name, "'");
  absl::StatusOr<MlpSpec> spec = SpecFromProto(n->spec());
  if (!spec.ok()) return core::Annotate(spec.status(), what);
  if (!(*spec == net->spec())) {
    return absl::FailedPreconditionError(
        absl::StrCat(what, " shape mismatch: checkpoint has ", MlpSpecDebugString(*spec),
                     ", expected ", MlpSpecDebugString(net->spec())));
  }
  if (n->parameters_size() != net->num_params()) {
    return absl::InvalidArgumentError(absl::StrCat(what, " shape mismatch: ", n->parameters_size(),
                                                   " parameters, spec needs ", net->num_params()));
  }
  COSAFE_RETURN_IF_ERROR(CheckFiniteFloats(n->parameters(), absl::StrCat(what, " parameter")));
  std::memcpy(net->params().data(), n->parameters().data(),
              static_cast<size_t>(net->num_params()) * sizeof(float));
  net->ZeroGrads();
  return absl::OkStatus();
}

absl::StatusOr<RunningMeanStd> LoadNormalizer(const ckpt_pb::Checkpoint& ckpt) {
  if (!ckpt.has_normalizer()) return absl::NotFoundError("checkpoint has no normalizer");
  const ckpt_pb::Normalizer& n = ckpt.normalizer();
  if (n.mean_size() < 1) return absl::InvalidArgumentError("checkpoint normalizer is empty");
  NormalizerOptions options;
  options.clip = n.clip();
  options.norm_epsilon = n.epsilon();
  if (!std::isfinite(options.norm_epsilon) || options.norm_epsilon < 0.0) {
    return absl::InvalidArgumentError("checkpoint normalizer: bad epsilon");
  }
  RunningMeanStd rms(n.mean_size(), options);
  COSAFE_RETURN_IF_ERROR(LoadNormalizerInto(ckpt, &rms));
  return rms;
}

absl::Status LoadNormalizerInto(const ckpt_pb::Checkpoint& ckpt, RunningMeanStd* rms) {
  if (!ckpt.has_normalizer()) return absl::NotFoundError("checkpoint has no normalizer");
  const ckpt_pb::Normalizer& n = ckpt.normalizer();
  if (n.mean_size() != rms->dim() || n.var_size() != rms->dim()) {
    return absl::FailedPreconditionError(
        absl::StrCat("normalizer shape mismatch: checkpoint has dim ", n.mean_size(), " (var ",
                     n.var_size(), "), expected ", rms->dim()));
  }
  const Eigen::Map<const Eigen::VectorXd> mean(n.mean().data(), n.mean_size());
  const Eigen::Map<const Eigen::VectorXd> var(n.var().data(), n.var_size());
  return core::Annotate(rms->SetState(mean, var, n.count()), "checkpoint");
}

absl::Status LoadTensor(const ckpt_pb::Checkpoint& ckpt, absl::string_view name,
                        const std::vector<int64_t>& expected_shape, std::span<float> out) {
  const ckpt_pb::Tensor* t = FindTensor(ckpt, name);
  if (t == nullptr) return absl::NotFoundError(absl::StrCat("checkpoint has no tensor '", name, "'"));
  const std::vector<int64_t> shape(t->shape().begin(), t->shape().end());
  if (shape != expected_shape) {
    return absl::FailedPreconditionError(absl::StrCat("tensor '", name, "' shape mismatch: checkpoint has ",
                                                      ShapeString(shape), ", expected ",
                                                      ShapeString(expected_shape)));
  }
  if (static_cast<size_t>(t->values_size()) != out.size()) {
    return absl::InvalidArgumentError(absl::StrCat("tensor '", name, "' holds ", t->values_size(),
                                                   " values, destination has ", out.size()));
  }
  COSAFE_RETURN_IF_ERROR(CheckFiniteFloats(t->values(), absl::StrCat("tensor '", name, "'")));
  if (!out.empty()) std::memcpy(out.data(), t->values().data(), out.size() * sizeof(float));
  return absl::OkStatus();
}

std::string EncodeCheckpoint(const ckpt_pb::Checkpoint& ckpt) {
  std::string payload;
  COSAFE_CHECK(ckpt.SerializeToString(&payload), "EncodeCheckpoint: serialisation failed");
  std::string out(kCheckpointHeaderSize, '\0');
  std::memcpy(out.data(), kCheckpointMagic, 4);
  PutU32(kCheckpointFrameVersion, out.data() + 4);
  PutU64(payload.size(), out.data() + 8);
  PutU32(Crc32(payload), out.data() + 16);
  out += payload;
  return out;
}

absl::StatusOr<ckpt_pb::Checkpoint> DecodeCheckpoint(absl::string_view bytes) {
  if (bytes.size() < kCheckpointHeaderSize) {
    return absl::DataLossError(absl::StrCat("checkpoint truncated: ", bytes.size(),
                                            " bytes, the header alone needs ",
                                            kCheckpointHeaderSize));
  }
  if (std::memcmp(bytes.data(), kCheckpointMagic, 4) != 0) {
    return absl::InvalidArgumentError("not a cosafe checkpoint: bad magic (expected \"CSCK\")");
  }
  const uint32_t frame_version = GetU32(bytes.data() + 4);
  if (frame_version != kCheckpointFrameVersion) {
    return absl::FailedPreconditionError(
        absl::StrCat("checkpoint frame version mismatch: file has version ", frame_version,
                     ", this build reads version ", kCheckpointFrameVersion));
  }
  const uint64_t length = GetU64(bytes.data() + 8);
  const uint64_t available = bytes.size() - kCheckpointHeaderSize;
  if (length > available) {
    return absl::DataLossError(absl::StrCat("checkpoint truncated: header declares ", length,
                                            " payload bytes, only ", available, " present"));
  }
  if (length < available) {
    return absl::DataLossError(absl::StrCat("checkpoint corrupted: ", available - length,
                                            " unexpected bytes after the payload"));
  }
  const absl::string_view payload = bytes.substr(kCheckpointHeaderSize);
  const uint32_t stored_crc = GetU32(bytes.data() + 16);
  const uint32_t crc = Crc32(payload);
  if (crc != stored_crc) {
    return absl::DataLossError(absl::StrCat("checkpoint corrupted: bad checksum (CRC-32 stored ",
                                            stored_crc, ", computed ", crc, ")"));
  }
  ckpt_pb::Checkpoint ckpt;
  if (!ckpt.ParseFromArray(payload.data(), static_cast<int>(payload.size()))) {
    return absl::DataLossError("checkpoint corrupted: payload does not parse as a Checkpoint");
  }
  COSAFE_RETURN_IF_ERROR(ValidateCheckpoint(ckpt));
  return ckpt;
}

absl::Status WriteCheckpointFile(const std::string& path, const ckpt_pb::Checkpoint& ckpt) {
  const std::string bytes = EncodeCheckpoint(ckpt);
  const std::string tmp = path + ".tmp";
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (f == nullptr) {
    return absl::PermissionDeniedError(
        absl::StrCat("cannot open '", tmp, "' for writing: ", std::strerror(errno)));
  }
  const size_t written = std::fwrite(bytes.data(), 1, bytes.size(), f);
  const bool ok = written == bytes.size() && std::fflush(f) == 0;
  const int err = errno;
  if (std::fclose(f) != 0 || !ok) {
    std::remove(tmp.c_str());
    return absl::InternalError(
        absl::StrCat("writing checkpoint '", tmp, "' failed: ", std::strerror(err)));
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const int rename_err = errno;
    std::remove(tmp.c_str());
    return absl::InternalError(absl::StrCat("renaming '", tmp, "' to '", path,
                                            "' failed: ", std::strerror(rename_err)));
  }
  return absl::OkStatus();
}

absl::StatusOr<ckpt_pb::Checkpoint> ReadCheckpointFile(const std::string& path) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (f == nullptr) {
    return absl::NotFoundError(
        absl::StrCat("cannot open checkpoint '", path, "': ", std::strerror(errno)));
  }
  std::string bytes;
  std::array<char, 1 << 16> chunk;
  size_t n = 0;
  while ((n = std::fread(chunk.data(), 1, chunk.size(), f)) > 0) bytes.append(chunk.data(), n);
  const bool failed = std::ferror(f) != 0;
  std::fclose(f);
  if (failed) return absl::InternalError(absl::StrCat("reading checkpoint '", path, "' failed"));
  absl::StatusOr<ckpt_pb::Checkpoint> ckpt = DecodeCheckpoint(bytes);
  if (!ckpt.ok()) return core::Annotate(ckpt.status(), absl::StrCat("loading '", path, "'"));
  return ckpt;
}

}  // namespace cosafe::nn
