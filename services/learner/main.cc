// cosafe-learner: the learner service. Three modes:
//   --experiment FILE   run one experiment file with the other services
//                       embedded in this process, and exit with its status;
//   --listen HOST:PORT  serve the Experiments API (cosafe.experiments.v1)
//                       until SIGINT/SIGTERM, with the services embedded;
//   --listen HOST:PORT --metrics-store A --policy-server B
//     --safety-filter C --env-sim D [--env-sim E ...] [--transport fastdds]
//                       distributed mode: the services run as their own
//                       processes (--listen mode), configured over gRPC,
//                       exchanging data over DDS (services/cluster).
// `cosafe submit FILE --server HOST:PORT` and `cosafe watch RUN --server
// HOST:PORT` talk to the Experiments API.
#include <signal.h>
#include <unistd.h>

#include <cstdio>
#include <string>
#include <vector>

#include "CLI/CLI.hpp"
#include "libs/experiment/spec_yaml.h"
#include "services/cluster/distributed_learner.h"
#include "services/common/grpc_security.h"
#include "services/common/service_main.h"
#include "services/embedded/embedded_cluster.h"
#include "services/learner/experiments_grpc.h"

namespace {

using namespace cosafe::services;  // NOLINT(build/namespaces): a thin main

constexpr char kBinary[] = "cosafe-learner";

int Fail(const absl::Status& status, int code = 1) {
  std::fprintf(stderr, "%s: %s\n", kBinary, status.ToString().c_str());
  return code;
}

// Serves the Experiments API over `learner` until a signal.
int Serve(LearnerService* learner, MetricsReader* reader, const std::string& listen,
          const sigset_t& signals, const std::string& what) {
  ExperimentsServerOptions so;
  so.listen = listen;
  auto server = ExperimentsGrpcServer::Start(learner, reader, so);
  if (!server.ok()) return Fail(server.status());
  const std::string host = listen.substr(0, listen.rfind(':'));
  std::printf("%s: listening on %s:%d (cosafe.experiments.v1; %s)\n", kBinary, host.c_str(),
              (*server)->port(), what.c_str());
  std::fflush(stdout);
  const absl::Status stopped = WaitForStop(kBinary, signals, nullptr);
  (*server)->Shutdown();
  return stopped.ok() ? 0 : Fail(stopped);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"cosafe-learner: trains experiments (embedded, or driving a distributed cluster)"};
  CommonFlags common;
  AddCommonFlags(&app, &common, /*one_run_flags=*/false);
  std::string experiment_file;
  std::string db_path = "runs/cosafe.db";
  std::vector<std::string> overrides;
  std::string variant;
  std::string listen;
  DistributedLearnerOptions distributed;
  auto* experiment = app.add_option("--experiment", experiment_file, "experiment YAML file");
  auto* serve = app.add_option("--listen", listen,
                               "serve the Experiments API on HOST:PORT (e.g. 127.0.0.1:50051)");
  experiment->excludes(serve);
  app.add_option("--db", db_path, "SQLite metrics database (embedded modes)");
  app.add_option("--set", overrides, "key=value override (repeatable)");
  app.add_option("--variant", variant, "a variant of the experiment file");
  auto* metrics = app.add_option("--metrics-store", distributed.metrics_store,
                                 "distributed: cosafe-metrics-store at HOST:PORT");
  app.add_option("--policy-server", distributed.cluster.policy_server,
                 "distributed: cosafe-policy-server --listen at HOST:PORT");
  app.add_option("--safety-filter", distributed.cluster.safety_filter,
                 "distributed: cosafe-safety-filter --listen at HOST:PORT");
  app.add_option("--env-sim", distributed.cluster.env_sims,
                 "distributed: cosafe-env-sim --listen at HOST:PORT (repeatable; a host name "
                 "with several addresses counts once per address)");
  app.add_option("--wait-ms", distributed.reachable_timeout_ms,
                 "distributed: wait this long for the services at start")
      ->capture_default_str();
  app.add_option("--instance-id", distributed.learner.instance_id,
                 "distributed: this learner's id, tagged on its runs; a restart with the same id "
                 "marks the runs it left RUNNING as FAILED (default: HOSTNAME/--listen)");
  metrics->excludes(experiment);
  // TLS and token of the Experiments API; the same certificate, key and
  // token (with --tls-ca) on the calls to the services in distributed mode.
  GrpcSecurityOptions security;
  AddGrpcSecurityFlags(&app, &security);
  GrpcClientSecurityOptions client_security;
  AddGrpcClientSecurityFlags(&app, &client_security, /*identity_flags=*/false);
  CLI11_PARSE(app, argc, argv);
  if (experiment_file.empty() && listen.empty()) {
    std::fprintf(stderr, "%s: give --experiment FILE or --listen HOST:PORT\n", kBinary);
    return 2;
  }
  const bool is_distributed = !distributed.metrics_store.empty() ||
                              !distributed.cluster.policy_server.empty() ||
                              !distributed.cluster.safety_filter.empty() ||
                              !distributed.cluster.env_sims.empty();
  if (is_distributed || !listen.empty()) {
    // Served modes stop on SIGINT/SIGTERM through sigtimedwait: block both
    // before anything can start a thread (loading the client credentials
    // initialises gRPC, whose threads would otherwise take the default
    // action and kill the process).
    sigset_t early;
    sigemptyset(&early);
    sigaddset(&early, SIGINT);
    sigaddset(&early, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &early, nullptr);
  }
  if (!listen.empty()) {
    if (absl::Status s = CheckListenAddress(listen, security); !s.ok()) return Fail(s, 2);
  }
  if (absl::Status s = SetProcessGrpcSecurity(security); !s.ok()) return Fail(s, 2);
  if (absl::Status s =
          SetProcessGrpcClientSecurity(ClientSecurityFromServer(security, client_security));
      !s.ok()) {
    return Fail(s, 2);
  }

  if (is_distributed) {
    if (distributed.learner.instance_id.empty()) {
      // Host and listen address: learners on two hosts listening on the
      // same HOST:PORT (0.0.0.0:50051) do not take each other's runs.
      char host[256] = {};
      if (gethostname(host, sizeof(host) - 1) != 0) host[0] = '\0';
      distributed.learner.instance_id = std::string(host) + "/" + listen;
    }
    if (absl::Status s = ValidateDistributedLearnerOptions(distributed); !s.ok()) {
      return Fail(s, 2);
    }
    sigset_t signals;
    auto bus = PrepareServiceProcess(kBinary, common, &signals);
    if (!bus.ok()) return Fail(bus.status());
    auto learner = DistributedLearner::Create(bus->get(), distributed);
    if (!learner.ok()) return Fail(learner.status());
    // SIGINT/SIGTERM while waiting for the services stops at once (exit 0).
    const auto signalled = [&signals] {
      const timespec zero{0, 0};
      return sigtimedwait(&signals, nullptr, &zero) > 0;
    };
    if (absl::Status s = (*learner)->Start(signalled); !s.ok()) {
      (*learner)->Stop();
      learner->reset();
      (*bus)->Stop();
      if (absl::IsCancelled(s)) {
        std::printf("%s: stopped before the cluster was reachable\n", kBinary);
        return 0;
      }
      return Fail(s);
    }
    const int code =
        Serve(&(*learner)->learner(), &(*learner)->reader(), listen, signals,
              "distributed: transport " + common.transport + ", metrics store " +
                  distributed.metrics_store + ", " +
                  std::to_string((*learner)->cluster().EnvSimCount()) + " env-sim(s)");
    (*learner)->Stop();
    learner->reset();
    (*bus)->Stop();
    return code;
  }

  if (!listen.empty()) {
    sigset_t signals;
    sigemptyset(&signals);
    sigaddset(&signals, SIGINT);
    sigaddset(&signals, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &signals, nullptr);
    EmbeddedOptions options;
    options.db_path = db_path;
    auto cluster = EmbeddedCluster::Create(options);
    if (!cluster.ok()) return Fail(cluster.status());
    if (absl::Status s = (*cluster)->Start(); !s.ok()) return Fail(s);
    StoreMetricsReader reader(&(*cluster)->metrics().store());
    const int code = Serve(&(*cluster)->learner(), &reader, listen, signals,
                           "embedded services, database " + db_path);
    (*cluster)->Stop();
    return code;
  }

  cosafe::experiment::LoadOptions load;
  load.overrides = overrides;
  load.variant = variant;
  auto loaded = cosafe::experiment::LoadSpecFile(experiment_file, load);
  if (!loaded.ok()) {
    std::fprintf(stderr, "%s: %s\n", kBinary, std::string(loaded.status().message()).c_str());
    return 2;
  }
  EmbeddedOptions options;
  options.db_path = db_path;
  auto cluster = EmbeddedCluster::Create(options);
  if (!cluster.ok()) return Fail(cluster.status());
  if (absl::Status s = (*cluster)->Start(); !s.ok()) return Fail(s);
  auto ids = (*cluster)->learner().Submit(loaded->spec, experiment_file);
  if (!ids.ok()) {
    std::fprintf(stderr, "%s: %s\n", kBinary, std::string(ids.status().message()).c_str());
    return 2;
  }
  int code = 0;
  for (const std::string& id : *ids) {
    std::printf("%s: run %s started\n", kBinary, id.c_str());
    std::fflush(stdout);
    const absl::Status s = (*cluster)->learner().Wait(id, absl::InfiniteDuration());
    std::printf("%s: run %s %s\n", kBinary, id.c_str(), s.ok() ? "FINISHED" : s.ToString().c_str());
    if (!s.ok()) code = 1;
  }
  (*cluster)->Stop();
  return code;
}
