// libFuzzer target: checkpoint loading (libs/nn/checkpoint.h) from
// arbitrary bytes, as a policy server does with a checkpoint file, a
// SQLite blob or a PolicyUpdate sample:
//   1. DecodeCheckpoint on the input as it is (header, length, CRC paths);
//   2. DecodeCheckpoint on the input framed with a valid header and CRC
//      (FrameCheckpointPayload), so that mutations reach the protobuf
//      parser and ValidateCheckpoint instead of dying at the CRC;
//   3. for an accepted checkpoint: every network, tensor and the
//      normaliser loaded by name (LoadNetworkAs, LoadTensor,
//      LoadNormalizer), then LoadCheckpoint of one small algorithm of each
//      kind (rl::Algorithm, fuzz_support.h) and, when that succeeds, one
//      deterministic Act on a zero observation.
// Aborts when an accepted checkpoint does not re-encode to a checkpoint
// that decodes to the same message, or when a load of an accepted
// checkpoint by its own names and shapes fails; crashes, leaks, hangs and
// UB are reported by the sanitizers.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/strings/string_view.h"
#include "google/protobuf/io/coded_stream.h"
#include "google/protobuf/stubs/logging.h"
#include "google/protobuf/io/zero_copy_stream_impl_lite.h"
#include "libs/nn/checkpoint.h"
#include "tests/fuzz/fuzz_strict.h"
#include "tests/fuzz/fuzz_support.h"

namespace cosafe::fuzz {
namespace {

void Check(bool ok) {
  if (!ok) std::abort();
}

std::string Deterministic(const nn::ckpt_pb::Checkpoint& ckpt) {
  std::string out;
  google::protobuf::io::StringOutputStream stream(&out);
  google::protobuf::io::CodedOutputStream coded(&stream);
  coded.SetSerializationDeterministic(true);
  Check(ckpt.SerializeToCodedStream(&coded));
  coded.Trim();
  return out;
}

// Known bug (crash-validate_tensor_shape_overflow): ValidateCheckpoint
// multiplies a tensor's dimensions, each allowed up to 2^31, in int64
// without an overflow check (checkpoint.cc, "count *= s"), signed overflow
// for e.g. shape [2^31, 2^31, 4]. True when `payload` parses to a
// checkpoint with such a tensor (the decoder would reach the overflow).
bool HitsShapeOverflow(absl::string_view payload) {
  nn::ckpt_pb::Checkpoint ckpt;
  if (!ckpt.ParseFromArray(payload.data(), static_cast<int>(payload.size()))) return false;
  for (const nn::ckpt_pb::Tensor& t : ckpt.tensors()) {
    int64_t count = 1;
    for (int64_t s : t.shape()) {
      if (s < 0 || s > (int64_t{1} << 31)) break;
      if (__builtin_mul_overflow(count, s, &count)) return true;
    }
  }
  return false;
}

std::vector<FuzzAlgorithm>& Algorithms() {
  static auto* algorithms = new std::vector<FuzzAlgorithm>(MakeFuzzAlgorithms());
  return *algorithms;
}

void LoadEverything(const nn::ckpt_pb::Checkpoint& ckpt) {
  // Round trip: the framed encoding of an accepted checkpoint is accepted
  // and carries the same message.
  const absl::StatusOr<nn::ckpt_pb::Checkpoint> again = nn::DecodeCheckpoint(nn::EncodeCheckpoint(ckpt));
  Check(again.ok());
  Check(Deterministic(*again) == Deterministic(ckpt));

  for (const nn::ckpt_pb::Network& n : ckpt.networks()) {
    // Names are unique (ValidateCheckpoint), so this finds `n`.
    Check(nn::LoadNetworkAs(ckpt, n.name()).ok());
  }
  for (const nn::ckpt_pb::Tensor& t : ckpt.tensors()) {
    if (nn::FindTensor(ckpt, t.name()) != &t) continue;
    // Known bug (crash-load_empty_tensor_memcpy_null): LoadTensor of an
    // empty tensor (a 0 dimension; ValidateCheckpoint accepts it) into an
    // empty span calls memcpy(nullptr, nullptr, 0), undefined behaviour.
    if (t.values_size() == 0 && !Strict()) continue;
    std::vector<float> values(static_cast<size_t>(t.values_size()));
    const std::vector<int64_t> shape(t.shape().begin(), t.shape().end());
    Check(nn::LoadTensor(ckpt, t.name(), shape, values).ok());
  }
  if (ckpt.has_normalizer()) (void)nn::LoadNormalizer(ckpt);

  for (FuzzAlgorithm& a : Algorithms()) {
    if (!a.algorithm->LoadCheckpoint(ckpt).ok()) continue;
    const Eigen::MatrixXd obs = Eigen::MatrixXd::Zero(a.obs_dim, 1);
    Eigen::MatrixXd actions;
    (void)a.algorithm->Act(obs, /*deterministic=*/true, &actions);
  }
}

}  // namespace
}  // namespace cosafe::fuzz

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  // Invalid UTF-8 in string fields is a parse failure; protobuf also logs
  // each one, which would be most of the output (and time).
  google::protobuf::SetLogHandler(nullptr);
  (void)cosafe::fuzz::Algorithms();
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace fz = ::cosafe::fuzz;
  const absl::string_view bytes(reinterpret_cast<const char*>(data), size);
  const bool strict = fz::Strict();
  if (bytes.size() < cosafe::nn::kCheckpointHeaderSize || strict ||
      !fz::HitsShapeOverflow(bytes.substr(cosafe::nn::kCheckpointHeaderSize))) {
    if (auto ckpt = cosafe::nn::DecodeCheckpoint(bytes); ckpt.ok()) fz::LoadEverything(*ckpt);
  }
  if (strict || !fz::HitsShapeOverflow(bytes)) {
    if (auto ckpt = cosafe::nn::DecodeCheckpoint(fz::FrameCheckpointPayload(bytes)); ckpt.ok()) {
      fz::LoadEverything(*ckpt);
    }
  }
  return 0;
}
