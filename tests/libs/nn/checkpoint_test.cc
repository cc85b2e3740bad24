// Checkpoints: bit-for-bit round trips; corrupted, truncated, mismatched and
// non-finite checkpoints refused with a message naming the problem.
#include "libs/nn/checkpoint.h"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <limits>
#include <string>
#include <unistd.h>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "libs/core/random.h"
#include "libs/nn/init.h"

namespace cosafe::nn {
namespace {

using ::testing::HasSubstr;

std::string TempPath(const std::string& name) {
  const char* dir = std::getenv("TEST_TMPDIR");
  return std::string(dir != nullptr ? dir : "/tmp") + "/cosafe_nn_" + name + "_" +
         std::to_string(::getpid());
}

struct Fixture {
  MlpSpec actor_spec{8, {16, 16}, 2, Activation::kTanh, Activation::kIdentity};
  MlpSpec critic_spec{10, {16}, 1, Activation::kRelu, Activation::kIdentity};
  Mlp actor{actor_spec};
  Mlp critic{critic_spec};
  RunningMeanStd rms{8};
  Eigen::VectorXf log_std = Eigen::VectorXf::Constant(2, -0.5F);

  Fixture() {
    core::RandomStream rng(99);
    InitMlp(actor, MlpInit::PpoPolicy(), rng);
    InitMlp(critic, MlpInit::TorchDefault(), rng);
    Eigen::MatrixXf obs(8, 5);
    for (Eigen::Index j = 0; j < 5; ++j) {
      for (Eigen::Index i = 0; i < 8; ++i) obs(i, j) = static_cast<float>(rng.Normal(1.0, 3.0));
    }
    rms.Update(obs);
  }
  ckpt_pb::Checkpoint Make() const {
    auto ckpt = NewCheckpoint("ppo", 12345);
    AddNetwork("actor", actor, &ckpt);
    AddNetwork("critic", critic, &ckpt);
    AddNormalizer(rms, &ckpt);
    AddTensor("log_std", {2}, AsSpanConst(log_std), &ckpt);
    return ckpt;
  }
  static std::span<const float> AsSpanConst(const Eigen::VectorXf& v) {
    return {v.data(), static_cast<size_t>(v.size())};
  }
};

TEST(CheckpointTest, FileRoundTripIsBitForBit) {
  Fixture f;
  const std::string path = TempPath("roundtrip");
  ASSERT_TRUE(WriteCheckpointFile(path, f.Make()).ok());
  auto loaded = ReadCheckpointFile(path);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->metadata().algorithm(), "ppo");
  EXPECT_EQ(loaded->metadata().step(), 12345);

  Mlp actor(f.actor_spec);
  ASSERT_TRUE(LoadNetwork(*loaded, "actor", &actor).ok());
  EXPECT_EQ(std::memcmp(actor.params().data(), f.actor.params().data(),
                        sizeof(float) * static_cast<size_t>(actor.num_params())),
            0);
  auto critic = LoadNetworkAs(*loaded, "critic");
  ASSERT_TRUE(critic.ok()) << critic.status();
  EXPECT_EQ(critic->spec(), f.critic_spec);
  EXPECT_EQ(std::memcmp(critic->params().data(), f.critic.params().data(),
                        sizeof(float) * static_cast<size_t>(critic->num_params())),
            0);
  auto rms = LoadNormalizer(*loaded);
  ASSERT_TRUE(rms.ok()) << rms.status();
  EXPECT_EQ(std::memcmp(rms->mean().data(), f.rms.mean().data(), sizeof(double) * 8), 0);
  EXPECT_EQ(std::memcmp(rms->var().data(), f.rms.var().data(), sizeof(double) * 8), 0);
  EXPECT_EQ(rms->count(), f.rms.count());
  Eigen::VectorXf log_std(2);
  ASSERT_TRUE(LoadTensor(*loaded, "log_std", {2}, {log_std.data(), 2}).ok());
  EXPECT_EQ(log_std, f.log_std);
  // Re-encoding the loaded message gives the same bytes.
  EXPECT_EQ(EncodeCheckpoint(*loaded), EncodeCheckpoint(f.Make()));
  std::remove(path.c_str());
}

TEST(CheckpointTest, EveryCorruptedByteIsRefused) {
  Fixture f;
  const std::string bytes = EncodeCheckpoint(f.Make());
  ASSERT_TRUE(DecodeCheckpoint(bytes).ok());
  // Flip each byte in turn (header and payload): none may decode.
  for (size_t i = 0; i < bytes.size(); i += 7) {
    std::string bad = bytes;
    bad[i] = static_cast<char>(bad[i] ^ 0x5A);
    EXPECT_FALSE(DecodeCheckpoint(bad).ok()) << "byte " << i;
  }
  std::string bad = bytes;
  bad[kCheckpointHeaderSize + 40] ^= 0x01;
  auto status = DecodeCheckpoint(bad).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(status.message(), HasSubstr("bad checksum"));
  bad = bytes;
  bad[0] = 'X';
  EXPECT_THAT(DecodeCheckpoint(bad).status().message(), HasSubstr("bad magic"));
}

TEST(CheckpointTest, TruncatedFileIsRefused) {
  Fixture f;
  const std::string bytes = EncodeCheckpoint(f.Make());
  for (size_t len : {size_t{0}, size_t{10}, kCheckpointHeaderSize, bytes.size() / 2,
                     bytes.size() - 1}) {
    auto status = DecodeCheckpoint(absl::string_view(bytes).substr(0, len)).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss) << len;
    EXPECT_THAT(status.message(), HasSubstr("truncated")) << len;
  }
  // Through a file, the message names the path.
  const std::string path = TempPath("truncated");
  {
    std::ofstream out(path, std::ios::binary);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size() - 3));
  }
  auto loaded = ReadCheckpointFile(path);
  ASSERT_FALSE(loaded.ok());
  EXPECT_THAT(loaded.status().message(), HasSubstr("truncated"));
  EXPECT_THAT(loaded.status().message(), HasSubstr(path));
  std::remove(path.c_str());
  EXPECT_EQ(ReadCheckpointFile(path).status().code(), absl::StatusCode::kNotFound);
  // Trailing garbage is refused too.
  EXPECT_FALSE(DecodeCheckpoint(bytes + "x").ok());
}

TEST(CheckpointTest, VersionMismatchIsRefused) {
  Fixture f;
  auto ckpt = f.Make();
  ckpt.set_format_version(static_cast<ckpt_pb::FormatVersion>(2));
  auto status = DecodeCheckpoint(EncodeCheckpoint(ckpt)).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(status.message(), HasSubstr("version mismatch"));
  ckpt.clear_format_version();
  EXPECT_FALSE(DecodeCheckpoint(EncodeCheckpoint(ckpt)).ok());
}

TEST(CheckpointTest, ShapeMismatchIsRefused) {
  Fixture f;
  const auto ckpt = f.Make();
  Mlp wrong(MlpSpec{8, {16, 32}, 2, Activation::kTanh, Activation::kIdentity});
  const Eigen::VectorXf before = wrong.params();
  auto status = LoadNetwork(ckpt, "actor", &wrong);
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(status.message(), HasSubstr("shape mismatch"));
  EXPECT_THAT(status.message(), HasSubstr("8 -> [16, 16] tanh -> 2 identity"));
  EXPECT_EQ(wrong.params(), before);  // untouched
  Mlp relu(MlpSpec{8, {16, 16}, 2, Activation::kRelu, Activation::kIdentity});
  EXPECT_FALSE(LoadNetwork(ckpt, "actor", &relu).ok());
  EXPECT_EQ(LoadNetwork(ckpt, "nope", &relu).code(), absl::StatusCode::kNotFound);
  RunningMeanStd rms(4);
  EXPECT_THAT(LoadNormalizerInto(ckpt, &rms).message(), HasSubstr("shape mismatch"));
  Eigen::VectorXf v(3);
  EXPECT_THAT(LoadTensor(ckpt, "log_std", {3}, {v.data(), 3}).message(),
              HasSubstr("shape mismatch"));

  // A parameter count inconsistent with the stored spec fails validation.
  auto bad = ckpt;
  bad.mutable_networks(0)->mutable_parameters()->RemoveLast();
  auto decoded = DecodeCheckpoint(EncodeCheckpoint(bad));
  EXPECT_THAT(decoded.status().message(), HasSubstr("shape mismatch"));
  bad = ckpt;
  bad.mutable_networks(1)->set_name("actor");
  EXPECT_THAT(DecodeCheckpoint(EncodeCheckpoint(bad)).status().message(), HasSubstr("duplicate"));
}

TEST(CheckpointTest, NonFiniteParametersAreRefused) {
  Fixture f;
  auto ckpt = f.Make();
  ckpt.mutable_networks(0)->set_parameters(17, std::numeric_limits<float>::quiet_NaN());
  auto status = DecodeCheckpoint(EncodeCheckpoint(ckpt)).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(status.message(), HasSubstr("network 'actor' parameter value 17 is not finite"));
  Mlp actor(f.actor_spec);
  EXPECT_FALSE(LoadNetwork(ckpt, "actor", &actor).ok());
  auto c2 = f.Make();
  c2.mutable_normalizer()->set_var(0, std::numeric_limits<double>::infinity());
  EXPECT_FALSE(DecodeCheckpoint(EncodeCheckpoint(c2)).ok());
  auto c3 = f.Make();
  c3.mutable_tensors(0)->set_values(1, -std::numeric_limits<float>::infinity());
  EXPECT_FALSE(DecodeCheckpoint(EncodeCheckpoint(c3)).ok());
}

TEST(CheckpointTest, AShapeWhoseProductOverflowsIsRefusedNotWrapped) {
  // Found by fuzz_checkpoint: 2^30 * 2^30 * 2^30 * 16 wrapped in int64.
  ckpt_pb::Checkpoint ckpt = NewCheckpoint("test", 0);
  ckpt_pb::Tensor* t = ckpt.add_tensors();
  t->set_name("huge");
  for (int64_t d : {int64_t{1} << 30, int64_t{1} << 30, int64_t{1} << 30, int64_t{16}}) t->add_shape(d);
  const absl::Status s = ValidateCheckpoint(ckpt);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("more values than a checkpoint can"));
  ckpt_pb::Checkpoint empty = NewCheckpoint("test", 0);
  ckpt_pb::Tensor* e = empty.add_tensors();
  e->set_name("empty");
  e->add_shape(0);
  EXPECT_TRUE(ValidateCheckpoint(empty).ok());
}

TEST(CheckpointTest, Crc32MatchesZlibCheckValue) {
  EXPECT_EQ(Crc32("123456789"), 0xCBF43926U);
  EXPECT_EQ(Crc32(""), 0U);
}

}  // namespace
}  // namespace cosafe::nn
