// Writes the generated seed corpora of tests/fuzz (run at build time, so
// the seeds always match the current formats):
//   OUT/checkpoint/  the checkpoint of every fuzz algorithm (SaveCheckpoint)
//                    and one with tensors, a normaliser and labels, each as
//                    the bare payload and as the framed encoding;
//   OUT/dds_sample/  one valid sample of every message type: byte 0 the
//                    MessageType, then the payload Fast DDS puts on the wire
//                    (CDR little-endian encapsulation), which Cyclone DDS
//                    reads as well.
// Usage: cosafe_fuzz_seed_writer OUT
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "fastrtps/rtps/common/SerializedPayload.h"
#include "libs/core/check.h"
#include "libs/nn/checkpoint.h"
#include "libs/transport/fastdds/fastdds_convert.h"
#include "libs/transport/messages.h"
#include "tests/fuzz/fuzz_support.h"

namespace cosafe::fuzz {
namespace {

namespace fb = ::cosafe::transport::fastdds_backend;
namespace tr = ::cosafe::transport;

void Write(const std::filesystem::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  COSAFE_CHECK(out.good(), "cannot write {}", path.string());
}

void WriteCheckpoint(const std::filesystem::path& dir, const std::string& name,
                     const nn::ckpt_pb::Checkpoint& ckpt) {
  COSAFE_CHECK(nn::ValidateCheckpoint(ckpt).ok(), "seed checkpoint {} is invalid", name);
  Write(dir / (name + ".pb"), ckpt.SerializeAsString());
  Write(dir / (name + ".ckpt"), nn::EncodeCheckpoint(ckpt));
}

std::string SmallCheckpoint() {
  nn::ckpt_pb::Checkpoint ckpt = nn::NewCheckpoint("ppo", 42);
  ckpt.mutable_metadata()->set_run_id("run-1");
  ckpt.mutable_metadata()->set_seed(7);
  (*ckpt.mutable_metadata()->mutable_labels())["stage"] = "train";
  const std::vector<float> log_std = {-0.5F, 0.25F};
  nn::AddTensor("log_std", {2}, log_std, &ckpt);
  const std::vector<float> grid = {1, 2, 3, 4, 5, 6};
  nn::AddTensor("grid", {2, 3}, grid, &ckpt);
  nn::ckpt_pb::Normalizer* n = ckpt.mutable_normalizer();
  n->add_mean(0.5);
  n->add_mean(-1.0);
  n->add_var(1.0);
  n->add_var(2.0);
  n->set_count(10.0);
  n->set_epsilon(1e-8);
  n->set_clip(10.0);
  return nn::EncodeCheckpoint(ckpt);
}

template <typename T>
void WriteSample(const std::filesystem::path& dir, const T& sample) {
  COSAFE_CHECK(sample.Validate().ok(), "seed sample of type {} is invalid: {}",
               static_cast<int>(T::kType), sample.Validate().ToString());
  typename fb::WireOf<T>::PubSub type;
  typename fb::WireOf<T>::Wire wire;
  fb::ToWire(sample, wire);
  eprosima::fastrtps::rtps::SerializedPayload_t payload;
  payload.reserve(type.getSerializedSizeProvider(&wire)());
  COSAFE_CHECK(type.serialize(&wire, &payload), "serialisation failed");
  std::string bytes(1, static_cast<char>(T::kType));
  bytes.append(reinterpret_cast<const char*>(payload.data), payload.length);
  Write(dir / absl::StrCat("type", static_cast<int>(T::kType), ".bin"), bytes);
}

void WriteSamples(const std::filesystem::path& dir) {
  tr::ObservationBatch obs;
  obs.run_id = "run-1";
  obs.env_id = 3;
  obs.step = 7;
  obs.timestamp_ns = 11;
  obs.obs.resize(2, 2);
  obs.obs << 0.5, -1.0, 2.0, 0.25;
  obs.episode_start = {1, 0};
  WriteSample(dir, obs);

  tr::NominalActionBatch nominal;
  nominal.run_id = "run-1";
  nominal.env_id = 3;
  nominal.step = 7;
  nominal.policy_version = 2;
  nominal.action.resize(1, 2);
  nominal.action << 0.5, -0.5;
  WriteSample(dir, nominal);

  tr::ActionBatch action;
  action.run_id = "run-1";
  action.env_id = 3;
  action.step = 7;
  action.policy_version = 2;
  action.action.resize(1, 2);
  action.action << 0.5, -0.5;
  action.intervened = {0, 1};
  WriteSample(dir, action);

  tr::TransitionBatch transition;
  transition.run_id = "run-1";
  transition.env_id = 3;
  transition.step = 8;
  transition.policy_version = 2;
  transition.Resize(2, 2, 1);
  transition.obs << 0.5, -1.0, 2.0, 0.25;
  transition.action << 0.5, -0.5;
  transition.reward << 1.0, -1.0;
  transition.next_obs << 0.6, -0.9, 2.1, 0.3;
  transition.terminated = {0, 1};
  transition.truncated = {1, 0};
  transition.cost << 0.0, 1.0;
  transition.unsafe = {0, 1};
  transition.signed_distance << 0.5, -0.1;
  transition.intervened = {1, 0};
  WriteSample(dir, transition);

  tr::PolicyUpdate update;
  update.run_id = "run-1";
  update.policy = "task";
  update.version = 1;
  update.trained_steps = 100;
  update.format = "cosafe.checkpoint.v1";
  const std::string ckpt = SmallCheckpoint();
  update.checkpoint.assign(ckpt.begin(), ckpt.end());
  WriteSample(dir, update);

  tr::LimbState state;
  state.run_id = "run-1";
  state.device_id = "limb-0";
  state.timestamp_ns = 5;
  state.sequence_number = 9;
  state.theta_x = 0.1;
  state.theta_y = -0.2;
  state.theta_dot_x = 0.3;
  state.theta_dot_y = -0.4;
  state.coil_duty = {0.1, 0.2, 0.3, 0.4};
  WriteSample(dir, state);

  tr::LimbCommand command;
  command.run_id = "run-1";
  command.device_id = "limb-0";
  command.sequence_number = 10;
  command.issued_timestamp_ns = 6;
  command.coil_duty = {0.4, 0.3, 0.2, 0.1};
  command.timeout_ms = 100;
  WriteSample(dir, command);
}

}  // namespace
}  // namespace cosafe::fuzz

int main(int argc, char** argv) {
  namespace fz = ::cosafe::fuzz;
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s OUT\n", argv[0]);
    return 2;
  }
  const std::filesystem::path out(argv[1]);
  const std::filesystem::path checkpoints = out / "checkpoint";
  const std::filesystem::path samples = out / "dds_sample";
  std::filesystem::create_directories(checkpoints);
  std::filesystem::create_directories(samples);

  for (fz::FuzzAlgorithm& a : fz::MakeFuzzAlgorithms()) {
    cosafe::nn::ckpt_pb::Checkpoint ckpt = cosafe::nn::NewCheckpoint(a.algorithm->name(), 7);
    COSAFE_CHECK(a.algorithm->SaveCheckpoint(&ckpt).ok(), "SaveCheckpoint of {}",
                 a.algorithm->name());
    fz::WriteCheckpoint(checkpoints, a.algorithm->name(), ckpt);
  }
  auto small = cosafe::nn::DecodeCheckpoint(fz::SmallCheckpoint());
  COSAFE_CHECK(small.ok(), "small checkpoint: {}", small.status().ToString());
  fz::WriteCheckpoint(checkpoints, "tensors", *small);
  fz::WriteSamples(samples);
  return 0;
}
