// The shared skeleton of the service binaries (cosafe-env-sim,
// cosafe-policy-server, cosafe-safety-filter): common flags, the Bus, and a
// signal-driven run loop, so each main.cc only maps its own flags to its
// options struct.
//
//   CLI::App app{"cosafe-env-sim: ..."};
//   services::CommonFlags common;
//   services::AddCommonFlags(&app, &common);
//   ... the service's own flags ...
//   CLI11_PARSE(app, argc, argv);
//   return services::RunServiceMain("cosafe-env-sim", common, [&](transport::Bus* bus) {...});
//
// Signals: RunServiceMain blocks SIGINT and SIGTERM in the calling thread
// before it creates the bus or any service thread (threads inherit the
// mask), then waits for them with sigtimedwait on that thread. No work runs
// in a signal handler (there is none). On a signal, or when the service
// reports that it finished on its own, the service is stopped, then the bus.
#pragma once

#include <signal.h>

#include <functional>
#include <memory>
#include <optional>
#include <string>

#include "CLI/CLI.hpp"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "libs/transport/bus.h"
#include "services/common/service.h"

namespace cosafe::services {

// Flags every service binary takes.
struct CommonFlags {
  std::string transport = "inproc";  // --transport: inproc, fastdds or cyclonedds; default inproc
  std::string dds_profile;           // --dds-profile: DDS profile file; "" = the built-in loopback-only one
  int domain = 0;                    // --domain: DDS domain / inproc domain id, >= 0; default 0
  std::string run_id;                // --run-id: the run the service serves (required without --listen)
  std::string listen;                // --listen HOST:PORT: host mode (gRPC control plane, runs configured remotely); "" = one run
  std::string log_level = "info";    // --log-level: trace..off; default info
  std::string dds_security;          // --dds-security DIR: DDS Security credentials (deploy/security/make-dds-security.sh); "" = off
  std::string dds_security_role;     // --dds-security-role ROLE: default the binary's role (cosafe-safety-filter -> safety-filter)
};

// Adds --transport, --dds-profile, --dds-security, --dds-security-role,
// --domain, --run-id, --listen and --log-level to `app` (--run-id and
// --listen exclude each other; --dds-security-role needs --dds-security).
// With one_run_flags = false only the transport and log flags are added
// (the learner, which has its own --listen and no --run-id).
void AddCommonFlags(CLI::App* app, CommonFlags* flags, bool one_run_flags = true);

// What a binary's builder hands back.
struct ServiceLaunch {
  std::unique_ptr<Service> service;  // required
  std::string description;           // printed at start: what the service serves
  // Optional: polled about every 200 ms; a value means the service ended on
  // its own (OK: done; else the error) and the binary exits.
  std::function<std::optional<absl::Status>()> finished;
};
using ServiceBuilder = std::function<absl::StatusOr<ServiceLaunch>(transport::Bus* bus)>;

// Blocks SIGINT/SIGTERM, applies the log level, registers the DDS backends
// that were built and creates the bus (transport::CreateBus with
// flags.domain and `binary` as participant name; with --dds-security the
// participant runs DDS Security as flags.dds_security_role, default
// transport::DefaultSecurityRole(binary), and refuses to start without
// every credential; --dds-security with --transport inproc is refused).
// `signals` receives the blocked set.
absl::StatusOr<std::unique_ptr<transport::Bus>> PrepareServiceProcess(absl::string_view binary,
                                                                     const CommonFlags& flags,
                                                                     sigset_t* signals);

// Waits on `signals` (blocked) until SIGINT/SIGTERM, or until `finished`
// (optional, polled about every 200 ms) returns a value, which is returned;
// OK after a signal.
absl::Status WaitForStop(absl::string_view binary, const sigset_t& signals,
                         const std::function<std::optional<absl::Status>()>& finished);

// Blocks SIGINT/SIGTERM, applies the log level, creates the bus
// (transport::CreateBus with flags.domain and `binary` as participant name),
// builds and starts the service, prints "<binary>: serving ..." on stdout,
// waits for a signal or the service's end, and stops. Returns the process
// exit code: 0 after a signal or a clean finish, 1 on any error (printed on
// stderr).
int RunServiceMain(absl::string_view binary, const CommonFlags& flags,
                   const ServiceBuilder& build);

}  // namespace cosafe::services
