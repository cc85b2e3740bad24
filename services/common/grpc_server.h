// The gRPC plumbing every control-plane server and client of the services
// shares: starting a server (health and reflection, a checked bind, message
// limits), the absl <-> grpc status conversions, deadlines on client calls,
// and the --listen host mode of the service binaries (cosafe-env-sim,
// cosafe-policy-server, cosafe-safety-filter), in which a binary starts idle
// and the learner configures its runs over gRPC (DESIGN.md, issue 5).
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "grpcpp/grpcpp.h"
#include "libs/transport/bus.h"
#include "services/common/grpc_security.h"
#include "services/common/service_main.h"

namespace cosafe::services {

// Largest gRPC message the services send or accept: checkpoints of a few
// MiB travel in LoadCheckpoint, above gRPC's 4 MiB default. 256 MiB.
inline constexpr int kMaxGrpcMessageBytes = 256 << 20;

// A started server and the port it bound.
struct StartedGrpcServer {
  std::unique_ptr<grpc::Server> server;
  int port = 0;
};

// Builds and starts a server on `listen` (host:port; port 0 = the OS picks)
// with `services` registered, grpc.health.v1 (each service's full name set
// SERVING, as is "") and server reflection, secured by `security`
// (grpc_security.h; default: the process-wide options, which are loopback
// plaintext unless the binary's main set --tls-cert etc.). InvalidArgument
// from the listening rule (a non-loopback host needs TLS or --insecure),
// Unavailable naming the address when it cannot bind. `services` must
// outlive the server.
absl::StatusOr<StartedGrpcServer> StartGrpcServer(
    const std::string& listen, const std::vector<grpc::Service*>& services,
    const std::vector<std::string>& service_names, int max_message_bytes = kMaxGrpcMessageBytes,
    const GrpcSecurityOptions& security = ProcessGrpcSecurity());

// absl::Status -> grpc::Status (the codes coincide); only RPC handlers use it.
grpc::Status ToGrpcStatus(const absl::Status& status);
// grpc::Status -> absl::Status, prefixed with what was called ("EnvSim.Configure
// at 127.0.0.1:50061: ...").
absl::Status FromGrpcStatus(const grpc::Status& status, absl::string_view what);

// A client context whose deadline is `deadline_ms` from now (every client
// call has one: a service that is down answers UNAVAILABLE, never hangs).
std::unique_ptr<grpc::ClientContext> ContextWithDeadline(int64_t deadline_ms);

// A channel to `address` with the services' message limits, no HTTP
// proxy, and reconnection attempts at most 1 s apart (a restarted service is
// found again quickly); plaintext, or TLS and the bearer token when the
// binary set them (SetProcessGrpcClientSecurity).
std::shared_ptr<grpc::Channel> MakeServiceChannel(const std::string& address);

// What a service binary hosts in --listen mode: the gRPC server and the
// per-run service objects it creates on Configure.
class GrpcHost {
 public:
  virtual ~GrpcHost() = default;
  virtual int port() const = 0;
  // One line printed at start: what is served.
  virtual std::string Describe() const = 0;
  // Stops the gRPC server, then every hosted run's service (idempotent).
  virtual void Shutdown() = 0;
};

using GrpcHostBuilder =
    std::function<absl::StatusOr<std::unique_ptr<GrpcHost>>(transport::Bus* bus,
                                                            const std::string& listen)>;

// The --listen mode of RunServiceMain: same signals, log level and bus, but
// no --run-id; makes `security` (AddGrpcSecurityFlags) the process-wide
// server options and checks the listening rule before anything starts,
// builds the host, prints "<binary>: listening on HOST:PORT (...)" on
// stdout, and serves until SIGINT/SIGTERM. Exit code 0 after a signal, 1 on
// an error (printed on stderr).
int RunGrpcHostMain(absl::string_view binary, const CommonFlags& flags, const std::string& listen,
                    const GrpcHostBuilder& build,
                    const GrpcSecurityOptions& security = ProcessGrpcSecurity());

}  // namespace cosafe::services
