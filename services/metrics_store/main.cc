// cosafe-metrics-store: opens (creating and migrating) the metrics database,
// keeps its writer running and serves cosafe.metrics.v1.MetricsStore over
// gRPC (with health and reflection) on --listen until SIGINT/SIGTERM.
// --once only prepares the database and reports its schema version.
// A read-only database (--read-only, or a write-protected file) is served
// for reads; every write is refused with FAILED_PRECONDITION naming the
// cause, and a warning says so at start.
#include <csignal>
#include <cstdio>

#include "CLI/CLI.hpp"
#include "services/common/grpc_security.h"
#include "services/metrics_store/metrics_store_grpc.h"
#include "services/metrics_store/metrics_store_service.h"

int main(int argc, char** argv) {
  CLI::App app{"cosafe-metrics-store: the SQLite metrics store service"};
  cosafe::services::MetricsStoreOptions options;
  options.db_path = "runs/cosafe.db";
  app.add_option("--db", options.db_path, "SQLite database file (created when absent)");
  cosafe::services::MetricsStoreGrpcOptions grpc_options;
  grpc_options.listen = "127.0.0.1:50051";
  app.add_option("--listen", grpc_options.listen,
                 "HOST:PORT to serve gRPC on (port 0 = any; the bound port is printed)");
  app.add_flag("--read-only", options.store.read_only,
               "open the database without write access (reads only; writes are refused)");
  bool once = false;
  app.add_flag("--once", once, "open and migrate the database, print its schema version, exit");
  cosafe::services::GrpcSecurityOptions security;
  cosafe::services::AddGrpcSecurityFlags(&app, &security);
  CLI11_PARSE(app, argc, argv);
  if (absl::Status s = cosafe::services::CheckListenAddress(grpc_options.listen, security);
      !s.ok()) {
    std::fprintf(stderr, "cosafe-metrics-store: %s\n", s.ToString().c_str());
    return 2;
  }
  if (absl::Status s = cosafe::services::SetProcessGrpcSecurity(security); !s.ok()) {
    std::fprintf(stderr, "cosafe-metrics-store: %s\n", s.ToString().c_str());
    return 2;
  }

  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  auto service = cosafe::services::MetricsStoreService::Create(options);
  if (!service.ok()) {
    std::fprintf(stderr, "cosafe-metrics-store: %s\n", service.status().ToString().c_str());
    return 1;
  }
  auto version = (*service)->store().SchemaVersion();
  std::printf("cosafe-metrics-store: %s (schema version %lld)\n", options.db_path.c_str(),
              version.ok() ? static_cast<long long>(*version) : -1LL);
  if ((*service)->store().read_only()) {
    std::fprintf(stderr,
                 "cosafe-metrics-store: WARNING: %s is read-only (--read-only or a "
                 "write-protected file): reads are served, every write is refused\n",
                 options.db_path.c_str());
  }
  std::fflush(stdout);
  if (once) return 0;
  if (absl::Status s = (*service)->Start(); !s.ok()) {
    std::fprintf(stderr, "cosafe-metrics-store: %s\n", s.ToString().c_str());
    return 1;
  }
  auto server = cosafe::services::MetricsStoreGrpcServer::Create(service->get(), grpc_options);
  absl::Status started = server.ok() ? (*server)->Start() : server.status();
  if (!started.ok()) {
    std::fprintf(stderr, "cosafe-metrics-store: %s\n", started.ToString().c_str());
    return 1;
  }
  std::printf("cosafe-metrics-store: serving cosafe.metrics.v1.MetricsStore on %s\n",
              (*server)->address().c_str());
  std::fflush(stdout);
  int signal = 0;
  sigwait(&signals, &signal);
  (*server)->Stop();
  (*service)->Stop();
  return 0;
}
