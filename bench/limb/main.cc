// cosafe-limb-latency-bench: sensor-to-command latency through the limb
// gateway and its safety filter over DDS (issue: limb gateway, benchmark).
//
// One process, two DDS participants on loopback: the gateway (its own bus)
// reads cosafe-limb-emulator's frames from a pty, filters through eq. 3.5
// with the soft-limb DQN Q_safe ([128, 128], the experiment's shapes;
// untrained weights cost the same) and publishes LimbState; the client
// (the other bus) answers every LimbState with a LimbCommand whose
// issued_timestamp_ns is the state's timestamp_ns (the gateway's clock at
// the sensor read). The gateway measures serial write minus that time for
// each applied command: sensor read -> DDS -> client -> DDS -> filter ->
// serial. Reports median and p99 over the run, at the sensor rate (50 Hz),
// and exits 1 when p99 exceeds --p99-limit-ms (default 5). Run it under
// netns-run (it creates DDS participants).
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <thread>

#include "CLI/CLI.hpp"
#include "clients/limb_emulator/limb_emulator.h"
#include "libs/core/status.h"
#include "libs/experiment/q_filter_spec.h"
#include "libs/experiment/spec_yaml.h"
#include "libs/nn/checkpoint.h"
#include "libs/transport/bus.h"
#include "libs/transport/cyclonedds/cyclonedds_bus.h"
#include "libs/transport/fastdds/fastdds_bus.h"
#include "services/limb_gateway/limb_gateway_service.h"

namespace {

using namespace cosafe;  // NOLINT(build/namespaces): a tool's main

absl::StatusOr<std::unique_ptr<safety::SafetyCritic>> SoftLimbCritic(const std::string& experiment) {
  COSAFE_ASSIGN_OR_RETURN(experiment::LoadedSpec spec, experiment::LoadSpecFile(experiment));
  COSAFE_ASSIGN_OR_RETURN(experiment::QFilterRecipeOptions recipe,
                          experiment::ToQFilterRecipeOptions(spec.spec, 0));
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<rl::Algorithm> agent,
                          experiment::MakeQFilterPolicyFactory(recipe)("safety"));
  nn::ckpt_pb::Checkpoint ckpt = nn::NewCheckpoint(agent->name(), 0);
  COSAFE_RETURN_IF_ERROR(agent->SaveCheckpoint(&ckpt));
  return experiment::MakeQFilterCriticFactory(recipe)(nn::EncodeCheckpoint(ckpt));
}

absl::Status Run(const std::string& transport, const std::string& experiment, double seconds,
                 double p99_limit_ms) {
  COSAFE_RETURN_IF_ERROR(transport::RegisterFastDdsBackend());
  COSAFE_RETURN_IF_ERROR(transport::RegisterCycloneDdsBackend());
  char tmpl[] = "/tmp/cosafe-limb-bench-XXXXXX";
  if (::mkdtemp(tmpl) == nullptr) return absl::InternalError("mkdtemp failed");
  const std::string dir = tmpl;
  limb::LimbEmulatorOptions eo;
  eo.link_path = dir + "/limb0";
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<limb::LimbEmulator> emulator, limb::LimbEmulator::Create(eo));
  COSAFE_RETURN_IF_ERROR(emulator->Start());

  transport::BusOptions gw_bus_options;
  gw_bus_options.participant_name = "cosafe-limb-gateway";
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<transport::Bus> gw_bus, transport::CreateBus(transport, gw_bus_options));
  transport::BusOptions client_bus_options;
  client_bus_options.participant_name = "cosafe-limb-bench-client";
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<transport::Bus> client_bus,
                          transport::CreateBus(transport, client_bus_options));

  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<safety::SafetyCritic> critic, SoftLimbCritic(experiment));
  services::LimbGatewayOptions go;
  go.serial.path = eo.link_path;
  go.critic_source = "untrained soft-limb DQN (" + experiment + ")";
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<services::LimbGatewayService> gateway,
                          services::LimbGatewayService::Create(go, gw_bus.get(), std::move(critic)));

  COSAFE_ASSIGN_OR_RETURN(auto command_pub, client_bus->CreatePublisher<transport::LimbCommand>(
                                                transport::kLimbCommandTopic, "command"));
  std::atomic<int64_t> answered{0};
  std::atomic<bool> answering{false};
  transport::Publisher<transport::LimbCommand>* pub = command_pub.get();
  COSAFE_ASSIGN_OR_RETURN(
      auto state_sub,
      client_bus->CreateCallbackSubscriber<transport::LimbState>(
          transport::kLimbStateTopic, "state",
          [&, pub](const transport::LimbState& s) {
            if (!answering.load()) return;
            transport::LimbCommand c;
            c.run_id = s.run_id;
            c.device_id = s.device_id;
            c.sequence_number = s.sequence_number;
            c.issued_timestamp_ns = s.timestamp_ns;
            c.discrete_action = static_cast<int32_t>(s.sequence_number % 4);
            c.timeout_ms = 100;
            if (pub->Publish(std::move(c)).ok()) answered.fetch_add(1);
          }));
  COSAFE_RETURN_IF_ERROR(gateway->Start());
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (!gateway->status().connected) {
    if (std::chrono::steady_clock::now() > deadline) return absl::DeadlineExceededError("gateway did not connect");
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  COSAFE_RETURN_IF_ERROR(gateway->Activate());
  // Discovery: wait until the client's command reaches the gateway.
  answering.store(true);
  while (gateway->status().commands_applied == 0) {
    if (std::chrono::steady_clock::now() > deadline + std::chrono::seconds(10)) {
      return absl::DeadlineExceededError("no LimbCommand reached the gateway (DDS discovery)");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  const services::LimbGatewayStatus before = gateway->status();
  std::printf("cosafe-limb-latency-bench: %s, gateway ACTIVE, measuring %.0f s at the sensor rate\n",
              transport.c_str(), seconds);
  std::fflush(stdout);
  std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
  const services::LimbGatewayStatus after = gateway->status();
  answering.store(false);
  gateway->Stop();
  emulator->Stop();
  std::filesystem::remove_all(dir);
  const int64_t applied = after.commands_applied - before.commands_applied;
  const double rate = static_cast<double>(applied) / seconds;
  std::printf("transport %s: %lld commands applied (%.1f /s), %lld intervened, %lld states published\n",
              transport.c_str(), static_cast<long long>(applied), rate,
              static_cast<long long>(after.commands_intervened - before.commands_intervened),
              static_cast<long long>(after.states_published - before.states_published));
  std::printf("sensor-to-command latency (last %llu): median %.3f ms, p99 %.3f ms (target p99 < %.1f ms)\n",
              static_cast<unsigned long long>(after.latency.samples), after.latency.p50_us / 1e3,
              after.latency.p99_us / 1e3, p99_limit_ms);
  std::printf("{\"transport\": \"%s\", \"commands\": %lld, \"rate_hz\": %.2f, \"median_ms\": %.4f, "
              "\"p99_ms\": %.4f, \"samples\": %llu}\n",
              transport.c_str(), static_cast<long long>(applied), rate, after.latency.p50_us / 1e3,
              after.latency.p99_us / 1e3, static_cast<unsigned long long>(after.latency.samples));
  if (after.latency.samples == 0) return absl::InternalError("no latency sample");
  if (after.latency.p99_us / 1e3 > p99_limit_ms) {
    return absl::FailedPreconditionError("p99 above the target");
  }
  return absl::OkStatus();
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"cosafe-limb-latency-bench: sensor-to-command latency through the limb gateway over DDS"};
  std::string transport = "fastdds";
  std::string experiment = std::string(COSAFE_SOURCE_DIR) + "/examples/soft_limb_safety_filter.yaml";
  double seconds = 20.0;
  double p99_limit_ms = 5.0;
  app.add_option("--transport", transport, "fastdds or cyclonedds")->capture_default_str();
  app.add_option("--experiment", experiment, "soft-limb experiment (the critic's shapes)")->capture_default_str();
  app.add_option("--seconds", seconds, "measurement time, s")->capture_default_str()->check(CLI::Range(0.5, 3600.0));
  app.add_option("--p99-limit-ms", p99_limit_ms, "exit 1 when p99 is above this, ms")->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  const absl::Status s = Run(transport, experiment, seconds, p99_limit_ms);
  if (!s.ok()) {
    std::fprintf(stderr, "cosafe-limb-latency-bench: %s\n", s.ToString().c_str());
    return 1;
  }
  return 0;
}
