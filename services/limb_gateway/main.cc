// cosafe-limb-gateway: the limb gateway as a process (limb_gateway_service.h)
// with its gRPC control plane (limb_gateway_grpc.h) on 127.0.0.1 by default.
// Q_safe comes from a soft-limb run (--critic-db/--critic-run or
// --critic-server/--critic-run) or from files (--experiment and
// --critic-checkpoint); eps2 is the run's Alg. 1 value unless --eps2 is
// given. Sessions go to a local SQLite file (--metrics-db) or a metrics
// store (--metrics-server). A config file (--config, INI/TOML, keys = long
// flag names) holds the lab's settings: deploy/limb/limb-gateway.conf.
#include <cstdio>
#include <memory>
#include <optional>
#include <string>

#include "CLI/CLI.hpp"
#include "absl/strings/str_cat.h"
#include "libs/core/status.h"
#include "libs/store/metrics_store.h"
#include "services/common/grpc_server.h"
#include "services/common/service_main.h"
#include "services/limb_gateway/limb_critic.h"
#include "services/limb_gateway/limb_gateway_grpc.h"
#include "services/limb_gateway/limb_gateway_service.h"
#include "services/metrics_store/grpc_metrics_client.h"
#include "services/metrics_store/metrics_reader.h"
#include "services/metrics_store/metrics_store_service.h"

namespace {

using namespace cosafe::services;  // NOLINT(build/namespaces): a thin main

struct GatewayFlags {
  std::string serial;
  int baud = 115200;
  std::string device_id = "limb0";
  std::string run_id = "limb";
  std::string listen = "127.0.0.1:50070";
  std::string critic_db, critic_server, critic_run, experiment, critic_checkpoint;
  std::optional<double> eps2, max_duty;
  std::string metrics_db, metrics_server;
  bool activate = false;
  bool allow_unfiltered = false;
  uint32_t max_command_timeout_ms = 1000;
};

// The process: metrics client, gateway and gRPC server, started and stopped together.
class GatewayProcess final : public Service {
 public:
  std::string name() const override { return "limb-gateway"; }
  absl::Status Start() override {
    if (metrics_service) COSAFE_RETURN_IF_ERROR(metrics_service->Start());
    COSAFE_RETURN_IF_ERROR(gateway->Start());
    handler = std::make_unique<LimbGatewayGrpc>(gateway.get());
    COSAFE_ASSIGN_OR_RETURN(StartedGrpcServer started,
                            StartGrpcServer(listen, {handler.get()}, {kLimbGatewayServiceName}));
    server = std::move(started.server);
    std::printf("cosafe-limb-gateway: gRPC on 127.0.0.1:%d\n", started.port);
    std::fflush(stdout);
    if (activate_when_connected) activator = std::thread([this] { ActivateWhenConnected(); });
    return absl::OkStatus();
  }
  void Stop() override {
    stopping = true;
    if (activator.joinable()) activator.join();
    if (server) server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(1));
    if (gateway) gateway->Stop();
    if (metrics_service) metrics_service->Stop();
  }
  ~GatewayProcess() override { Stop(); }

  void ActivateWhenConnected() {
    while (!stopping) {
      if (gateway->connected() && gateway->Activate().ok()) {
        std::printf("cosafe-limb-gateway: ACTIVE\n");
        std::fflush(stdout);
        return;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }

  std::unique_ptr<MetricsStoreService> metrics_service;
  std::unique_ptr<GrpcMetricsClient> metrics_grpc;
  std::unique_ptr<LimbGatewayService> gateway;
  std::unique_ptr<LimbGatewayGrpc> handler;
  std::unique_ptr<grpc::Server> server;
  std::string listen;
  bool activate_when_connected = false;
  std::atomic<bool> stopping{false};
  std::thread activator;
};

absl::StatusOr<LoadedLimbCritic> LoadCritic(const GatewayFlags& f) {
  const int sources = (!f.critic_db.empty()) + (!f.critic_server.empty()) + (!f.experiment.empty());
  if (sources == 0) {
    return absl::InvalidArgumentError(
        "no Q_safe: pass --critic-db DB --critic-run RUN, --critic-server HOST:PORT --critic-run RUN, "
        "or --experiment FILE.yaml --critic-checkpoint FILE");
  }
  if (sources > 1) return absl::InvalidArgumentError("--critic-db, --critic-server and --experiment exclude each other");
  if (!f.experiment.empty()) {
    if (f.critic_checkpoint.empty()) return absl::InvalidArgumentError("--experiment needs --critic-checkpoint");
    return LoadLimbCriticFromFiles(f.experiment, f.critic_checkpoint);
  }
  if (f.critic_run.empty()) return absl::InvalidArgumentError("--critic-run RUN is required with --critic-db / --critic-server");
  if (!f.critic_db.empty()) {
    cosafe::store::StoreOptions options;
    options.read_only = true;
    absl::StatusOr<std::unique_ptr<cosafe::store::MetricsStore>> db =
        cosafe::store::MetricsStore::Open(f.critic_db, options);
    if (!db.ok()) return cosafe::core::Annotate(db.status(), "--critic-db");
    StoreMetricsReader reader(std::move(*db));
    return LoadLimbCriticFromRun(reader, f.critic_run);
  }
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<GrpcMetricsReader> reader,
                          GrpcMetricsReader::Create(f.critic_server, 10000));
  return LoadLimbCriticFromRun(*reader, f.critic_run);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"cosafe-limb-gateway: the SMA soft limb behind the Q-learning safety filter (thesis 3.7)"};
  app.set_config("--config", "", "INI/TOML file with any of these options (deploy/limb/limb-gateway.conf)");
  CommonFlags common;
  AddCommonFlags(&app, &common, /*one_run_flags=*/false);
  GatewayFlags f;
  app.add_option("--serial", f.serial, "serial device of the limb, e.g. /dev/cosafe-limb0")->required();
  app.add_option("--baud", f.baud, "bit/s")->capture_default_str();
  app.add_option("--device-id", f.device_id, "the limb's name (DDS key, status)")->capture_default_str();
  app.add_option("--run-id", f.run_id, "DDS run key of LimbState/LimbCommand")->capture_default_str();
  app.add_option("--listen", f.listen, "gRPC HOST:PORT (port 0 = any)")->capture_default_str();
  app.add_option("--critic-db", f.critic_db, "metrics database holding the soft-limb run");
  app.add_option("--critic-server", f.critic_server, "metrics store HOST:PORT holding the soft-limb run");
  app.add_option("--critic-run", f.critic_run, "run id of the soft-limb experiment (Q_safe, eps2)");
  app.add_option("--experiment", f.experiment, "experiment YAML the critic was trained with");
  app.add_option("--critic-checkpoint", f.critic_checkpoint, "the safety agent's checkpoint file");
  app.add_option("--eps2", f.eps2, "eq. 3.5 threshold (default: the run's Alg. 1 eps2, else 0)");
  app.add_option("--max-duty", f.max_duty, "gateway duty cap in (0, 1] (default 0.9)");
  app.add_option("--max-command-timeout-ms", f.max_command_timeout_ms, "longest hold of one command")
      ->capture_default_str();
  app.add_option("--metrics-db", f.metrics_db, "SQLite file for the recorded sessions");
  app.add_option("--metrics-server", f.metrics_server, "metrics store HOST:PORT for the recorded sessions");
  app.add_flag("--activate", f.activate, "go ACTIVE as soon as the limb answers");
  app.add_flag("--allow-unfiltered-sequences", f.allow_unfiltered,
               "allow RunSequence(filtered = false): emulators only, never on a lab limb");
  GrpcSecurityOptions security;
  AddGrpcSecurityFlags(&app, &security);
  CLI11_PARSE(app, argc, argv);
  if (absl::Status s = CheckListenAddress(f.listen, security); !s.ok()) {
    std::fprintf(stderr, "cosafe-limb-gateway: %s\n", s.ToString().c_str());
    return 2;
  }
  if (absl::Status s = SetProcessGrpcSecurity(security); !s.ok()) {
    std::fprintf(stderr, "cosafe-limb-gateway: %s\n", s.ToString().c_str());
    return 2;
  }
  common.run_id = f.run_id;  // the DDS key; the gateway serves one limb, not a learner's run

  return RunServiceMain("cosafe-limb-gateway", common, [&](cosafe::transport::Bus* bus)
                                                           -> absl::StatusOr<ServiceLaunch> {
    if (!f.metrics_db.empty() && !f.metrics_server.empty()) {
      return absl::InvalidArgumentError("--metrics-db and --metrics-server exclude each other");
    }
    COSAFE_ASSIGN_OR_RETURN(LoadedLimbCritic critic, LoadCritic(f));
    auto process = std::make_unique<GatewayProcess>();
    process->listen = f.listen;
    process->activate_when_connected = f.activate;
    LimbGatewayOptions o;
    o.device_id = f.device_id;
    o.run_id = f.run_id;
    o.serial.path = f.serial;
    o.serial.baud = f.baud;
    o.critic_source = critic.source;
    o.filter.discrete_duty = critic.limb.discrete_duty;
    o.filter.include_off_action = critic.limb.include_off_action;
    o.filter.eps2 = f.eps2.value_or(critic.eps2.value_or(0.0));
    if (f.max_duty.has_value()) o.filter.max_duty = *f.max_duty;
    o.unsafe_angle_deg = critic.limb.unsafe_angle_deg;
    o.decision_period_s = critic.limb.decision_period_s;
    o.max_command_timeout_ms = f.max_command_timeout_ms;
    o.allow_unfiltered_sequences = f.allow_unfiltered;
    if (!f.metrics_db.empty()) {
      MetricsStoreOptions mo;
      mo.db_path = f.metrics_db;
      COSAFE_ASSIGN_OR_RETURN(process->metrics_service, MetricsStoreService::Create(mo));
      o.metrics = process->metrics_service.get();
    } else if (!f.metrics_server.empty()) {
      GrpcMetricsClientOptions mo;
      mo.target = f.metrics_server;
      COSAFE_ASSIGN_OR_RETURN(process->metrics_grpc, GrpcMetricsClient::Create(mo));
      o.metrics = process->metrics_grpc.get();
    }
    COSAFE_ASSIGN_OR_RETURN(process->gateway,
                            LimbGatewayService::Create(o, bus, std::move(critic.critic)));
    ServiceLaunch launch;
    launch.description = absl::StrCat(f.serial, " as ", f.device_id, ", eps2 ", o.filter.eps2,
                                      ", Q_safe from ", o.critic_source);
    launch.service = std::move(process);
    return launch;
  });
}
