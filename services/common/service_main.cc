#include "services/common/service_main.h"

#if defined(COSAFE_HAVE_FASTDDS)
#include "libs/transport/fastdds/fastdds_bus.h"
#endif
#if defined(COSAFE_HAVE_CYCLONEDDS)
#include "libs/transport/cyclonedds/cyclonedds_bus.h"
#endif

#include <signal.h>

#include <cerrno>
#include <cstdio>
#include <ctime>
#include <utility>

#include "libs/core/logging.h"
#include "libs/core/status.h"
#include "libs/transport/dds_security.h"

namespace cosafe::services {
namespace {

int Fail(absl::string_view binary, const absl::Status& status) {
  std::fprintf(stderr, "%.*s: %s\n", static_cast<int>(binary.size()), binary.data(),
               status.ToString().c_str());
  return 1;
}

}  // namespace

void AddCommonFlags(CLI::App* app, CommonFlags* flags, bool one_run_flags) {
  app->add_option("--transport", flags->transport,
                  "transport backend (registered: inproc; fastdds, cyclonedds when built)")
      ->capture_default_str();
  app->add_option("--dds-profile", flags->dds_profile,
                  "DDS profile file (deploy/dds/*.xml); default: the built-in loopback-only "
                  "profile. A profile that does not load or apply refuses to start.");
  auto* security = app->add_option(
      "--dds-security", flags->dds_security,
      "DDS Security: directory made by deploy/security/make-dds-security.sh (authentication, "
      "access control, encryption); default: off. Missing credentials refuse to start.");
  app->add_option("--dds-security-role", flags->dds_security_role,
                  "role whose certificate and permissions to use (default: the binary's name "
                  "without 'cosafe-', e.g. safety-filter)")
      ->needs(security);
  app->add_option("--domain", flags->domain, "DDS domain id (inproc: domain of the process)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  if (one_run_flags) {
    auto* run_id = app->add_option("--run-id", flags->run_id,
                                   "the run this service serves (one-run mode)");
    auto* listen = app->add_option("--listen", flags->listen,
                                   "host mode: serve the gRPC control plane on HOST:PORT (e.g. "
                                   "127.0.0.1:50061); runs are configured remotely");
    run_id->excludes(listen);
  }
  app->add_option("--log-level", flags->log_level,
                  "trace, debug, info, warn, error, critical or off")
      ->capture_default_str();
}

absl::StatusOr<std::unique_ptr<transport::Bus>> PrepareServiceProcess(absl::string_view binary,
                                                                     const CommonFlags& flags,
                                                                     sigset_t* signals) {
  sigemptyset(signals);
  sigaddset(signals, SIGINT);
  sigaddset(signals, SIGTERM);
  if (pthread_sigmask(SIG_BLOCK, signals, nullptr) != 0) {
    return absl::InternalError("pthread_sigmask failed");
  }
  COSAFE_RETURN_IF_ERROR(core::SetLogLevel(flags.log_level));
#if defined(COSAFE_HAVE_FASTDDS)
  COSAFE_RETURN_IF_ERROR(transport::RegisterFastDdsBackend());
#endif
#if defined(COSAFE_HAVE_CYCLONEDDS)
  COSAFE_RETURN_IF_ERROR(transport::RegisterCycloneDdsBackend());
#endif
  transport::BusOptions bus_options;
  bus_options.profile_path = flags.dds_profile;
  bus_options.domain_id = flags.domain;
  bus_options.participant_name = std::string(binary);
  if (!flags.dds_security.empty()) {
    if (flags.transport == "inproc") {
      return absl::InvalidArgumentError(
          "--dds-security applies to a DDS transport (--transport fastdds or cyclonedds), not "
          "inproc");
    }
    bus_options.security_dir = flags.dds_security;
    bus_options.security_role = flags.dds_security_role.empty()
                                    ? transport::DefaultSecurityRole(binary)
                                    : flags.dds_security_role;
  }
  return transport::CreateBus(flags.transport, bus_options);
}

absl::Status WaitForStop(absl::string_view binary, const sigset_t& signals,
                         const std::function<std::optional<absl::Status>()>& finished) {
  const timespec poll{0, 200'000'000};
  for (;;) {
    const int sig = sigtimedwait(&signals, nullptr, &poll);
    if (sig == SIGINT || sig == SIGTERM) {
      std::printf("%.*s: signal %d, stopping\n", static_cast<int>(binary.size()), binary.data(),
                  sig);
      std::fflush(stdout);
      return absl::OkStatus();
    }
    if (sig < 0 && errno != EAGAIN && errno != EINTR) {
      return absl::InternalError("sigtimedwait failed");
    }
    if (finished) {
      if (std::optional<absl::Status> done = finished(); done.has_value()) {
        std::printf("%.*s: finished: %s\n", static_cast<int>(binary.size()), binary.data(),
                    done->ToString().c_str());
        std::fflush(stdout);
        return *std::move(done);
      }
    }
  }
}

int RunServiceMain(absl::string_view binary, const CommonFlags& flags,
                   const ServiceBuilder& build) {
  if (flags.run_id.empty()) {
    return Fail(binary, absl::InvalidArgumentError("--run-id is required (or --listen HOST:PORT)"));
  }
  sigset_t signals;
  absl::StatusOr<std::unique_ptr<transport::Bus>> bus =
      PrepareServiceProcess(binary, flags, &signals);
  if (!bus.ok()) return Fail(binary, bus.status());

  absl::StatusOr<ServiceLaunch> launch = build(bus->get());
  if (!launch.ok()) return Fail(binary, launch.status());
  if (launch->service == nullptr) {
    return Fail(binary, absl::InternalError("the builder returned no service"));
  }
  if (absl::Status s = launch->service->Start(); !s.ok()) return Fail(binary, s);

  std::printf("%.*s: serving run '%s' on transport %s, domain %d: %s\n",
              static_cast<int>(binary.size()), binary.data(), flags.run_id.c_str(),
              flags.transport.c_str(), flags.domain, launch->description.c_str());
  std::printf("%.*s: SIGINT or SIGTERM stops\n", static_cast<int>(binary.size()),
              binary.data());
  std::fflush(stdout);

  const absl::Status result = WaitForStop(binary, signals, launch->finished);
  launch->service->Stop();
  (*bus)->Stop();
  launch->service.reset();
  if (!result.ok()) return Fail(binary, result);
  return 0;
}

}  // namespace cosafe::services
