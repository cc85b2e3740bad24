// Checkpoints: networks, an optional observation normaliser, named extra
// tensors and metadata in one versioned protobuf message
// (proto/cosafe/checkpoint/v1/checkpoint.proto), plus a framed binary
// encoding for files, SQLite blobs and PolicyUpdate samples.
//
// Framed encoding (all integers little-endian):
//   bytes 0..3   magic "CSCK"
//   bytes 4..7   frame version (1)
//   bytes 8..15  payload length N (uint64)
//   bytes 16..19 CRC-32 (IEEE 802.3, zlib's crc32) of the payload
//   bytes 20..   payload: the serialised Checkpoint message (N bytes)
// A decoder refuses, each with its own message: a short header or payload
// ("truncated"), a bad magic, an unknown frame version, trailing bytes, a
// checksum mismatch, an unparsable payload, an unknown format_version, and
// any content ValidateCheckpoint rejects (bad spec, parameter count not
// matching the spec, non-finite values, duplicate names, ...).
//
// Typical use:
//   auto ckpt = NewCheckpoint("ppo", step);
//   AddNetwork("actor", actor, &ckpt);
//   AddNormalizer(obs_rms, &ckpt);
//   AddTensor("log_std", {2}, AsSpan(log_std), &ckpt);
//   COSAFE_RETURN_IF_ERROR(WriteCheckpointFile(path, ckpt));
//   ...
//   COSAFE_ASSIGN_OR_RETURN(auto loaded, ReadCheckpointFile(path));
//   COSAFE_RETURN_IF_ERROR(LoadNetwork(loaded, "actor", &actor));  // spec must match
//
// Networks are stored as float32 (Mlp); values round-trip bit for bit.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "libs/nn/mlp.h"
#include "libs/nn/normalizer.h"
#include "proto/cosafe/checkpoint/v1/checkpoint.pb.h"

namespace cosafe::nn {

namespace ckpt_pb = ::cosafe::checkpoint::v1;

// The format_version this build writes and reads.
inline constexpr int kCheckpointFormatVersion = 1;
inline constexpr char kCheckpointMagic[4] = {'C', 'S', 'C', 'K'};
inline constexpr uint32_t kCheckpointFrameVersion = 1;
inline constexpr size_t kCheckpointHeaderSize = 20;

// CRC-32 (IEEE, reflected, init/xorout 0xFFFFFFFF), same as zlib crc32().
uint32_t Crc32(absl::string_view bytes);

// Spec <-> proto.
ckpt_pb::MlpSpec SpecToProto(const MlpSpec& spec);
// InvalidArgument for an unknown activation or an invalid spec.
absl::StatusOr<MlpSpec> SpecFromProto(const ckpt_pb::MlpSpec& proto);

// A checkpoint with format_version set and the given metadata.
ckpt_pb::Checkpoint NewCheckpoint(absl::string_view algorithm = "", int64_t step = 0);

// Appends network `name` (spec + flat parameters). Names must be unique
// (ValidateCheckpoint checks).
void AddNetwork(absl::string_view name, const Mlp& net, ckpt_pb::Checkpoint* ckpt);
// Sets the normaliser.
void AddNormalizer(const RunningMeanStd& rms, ckpt_pb::Checkpoint* ckpt);
// Appends a named tensor; values.size() must equal the product of shape
// (COSAFE_CHECK). Row-major by convention; a vector has shape {n}.
void AddTensor(absl::string_view name, std::vector<int64_t> shape, std::span<const float> values,
               ckpt_pb::Checkpoint* ckpt);

// Version, specs, parameter counts, finiteness, shapes, unique names.
absl::Status ValidateCheckpoint(const ckpt_pb::Checkpoint& ckpt);

// Finds a network / tensor by name (nullptr if absent).
const ckpt_pb::Network* FindNetwork(const ckpt_pb::Checkpoint& ckpt, absl::string_view name);
const ckpt_pb::Tensor* FindTensor(const ckpt_pb::Checkpoint& ckpt, absl::string_view name);

// Copies network `name` into `net`, whose spec must equal the stored one
// (FailedPrecondition naming both specs otherwise; NotFound if absent;
// InvalidArgument for non-finite parameters). `net` is untouched on error.
// Gradients are zeroed.
absl::Status LoadNetwork(const ckpt_pb::Checkpoint& ckpt, absl::string_view name, Mlp* net);
// Builds network `name` from its stored spec.
absl::StatusOr<Mlp> LoadNetworkAs(const ckpt_pb::Checkpoint& ckpt, absl::string_view name);
// The stored normaliser (NotFound if the checkpoint has none).
absl::StatusOr<RunningMeanStd> LoadNormalizer(const ckpt_pb::Checkpoint& ckpt);
// Restores into `rms`, whose dim must match (options of `rms` are kept).
absl::Status LoadNormalizerInto(const ckpt_pb::Checkpoint& ckpt, RunningMeanStd* rms);
// Copies tensor `name` into `out`; its shape must equal `expected_shape`.
absl::Status LoadTensor(const ckpt_pb::Checkpoint& ckpt, absl::string_view name,
                        const std::vector<int64_t>& expected_shape, std::span<float> out);

// Framed bytes (see the file comment) and back. Decode validates.
std::string EncodeCheckpoint(const ckpt_pb::Checkpoint& ckpt);
absl::StatusOr<ckpt_pb::Checkpoint> DecodeCheckpoint(absl::string_view bytes);

// Files: the write goes to "<path>.tmp" then is renamed over `path`, so a
// crash never leaves a half-written checkpoint under the final name.
absl::Status WriteCheckpointFile(const std::string& path, const ckpt_pb::Checkpoint& ckpt);
absl::StatusOr<ckpt_pb::Checkpoint> ReadCheckpointFile(const std::string& path);

}  // namespace cosafe::nn
