// Transport security of the cosafe gRPC servers and clients (reliability /
// security issue): TLS with server certificates, optional mutual TLS, a
// bearer token on every mutating call, and the listening rule.
//
// Listening rule: a server whose --listen host is not loopback (127.0.0.1,
// localhost, ::1, [::1]) must have TLS (--tls-cert/--tls-key), unless the
// operator passed --insecure explicitly (a trusted private network, e.g. the
// compose network of deploy/). Loopback without TLS stays allowed: that is
// the default of every binary and of the tests.
//
// Token: with --token-file, the server requires metadata
// "authorization: Bearer <token>" (the file's content, surrounding
// whitespace trimmed) on every call that ClassifyRpc calls mutating, and
// answers UNAUTHENTICATED when it is missing or differs (constant-time
// comparison). Read calls need no token. The check is a
// grpc::AuthMetadataProcessor, so a rejected call never reaches a handler.
// It needs secure server credentials: with TLS it sits on the TLS
// credentials; without TLS (loopback only) on grpc's local TCP credentials,
// which plaintext clients still reach.
//
// Flags (AddGrpcSecurityFlags, every binary serving gRPC):
//   --tls-cert FILE --tls-key FILE  PEM certificate chain and key: serve TLS
//   --tls-client-ca FILE            PEM CA: require client certificates it signed (mTLS)
//   --token-file FILE               bearer token required on mutating calls
//   --insecure                      allow plaintext on a non-loopback --listen
// Client flags (AddGrpcClientSecurityFlags: the CLI's --server commands, the
// learner's calls to the services):
//   --tls-ca FILE                   PEM CA verifying servers: call over TLS
//   --tls-server-name NAME          name expected in the server certificate
//   (the CLI also: --tls-cert/--tls-key client certificate, --token-file)
//
// Process-wide options: SetProcessGrpcSecurity / SetProcessGrpcClientSecurity
// (called by a binary's main after parsing its flags) make every server that
// StartGrpcServer starts with its default argument, and every channel of
// MakeServiceChannel, use them; the defaults (nothing set) are today's
// loopback plaintext. deploy/security/make-grpc-certs.sh makes a CA, a
// server and a client certificate and a token.
#pragma once

#include <memory>
#include <string>

#include "CLI/CLI.hpp"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "grpcpp/grpcpp.h"

namespace cosafe::services {

// What a server requires of its callers.
struct GrpcSecurityOptions {
  // --tls-cert: PEM certificate chain the server presents; "" = no TLS
  // (plaintext, allowed on a loopback listen address or with insecure).
  std::string tls_cert;
  // --tls-key: PEM private key of tls_cert; required with it, only with it.
  std::string tls_key;
  // --tls-client-ca: PEM CA bundle; non-empty = mutual TLS required: a
  // client must present a certificate this CA signed. Needs tls_cert.
  std::string tls_client_ca;
  // --token-file: file holding the bearer token (surrounding whitespace
  // trimmed, non-empty) required on mutating calls; "" = no token check.
  std::string token_file;
  // --insecure: allow listening without TLS on a non-loopback address.
  bool insecure = false;
};

// What a client presents and verifies.
struct GrpcClientSecurityOptions {
  // --tls-ca: PEM CA bundle verifying the server's certificate; non-empty =
  // TLS; "" = plaintext.
  std::string tls_ca;
  // Client certificate chain and key (PEM) for mutual TLS; both or neither,
  // only with tls_ca.
  std::string tls_cert;
  std::string tls_key;
  // --token-file: bearer token sent as "authorization: Bearer <token>" on
  // every call; "" = none.
  std::string token_file;
  // --tls-server-name: the name the server certificate must carry; "" = the
  // target's host. Only with TLS.
  std::string server_name_override;
};

// Whether a call changes state (needs the token) or only reads.
enum class RpcKind { kRead, kMutating };

// The classification, one table: the first rule whose `prefix` starts the
// method name (the part after the last '/') decides; a method no rule names
// is mutating (deny by default). Whole services that only read (health,
// reflection) are matched by their full service name first.
struct RpcRule {
  const char* prefix;
  RpcKind kind;
};
inline constexpr const char* kReadOnlyServices[] = {
    "grpc.health.v1.Health",
    "grpc.reflection.v1alpha.ServerReflection",
    "grpc.reflection.v1.ServerReflection",
};
inline constexpr RpcRule kRpcRules[] = {
    {"GetOrCreate", RpcKind::kMutating},  // MetricsStore.GetOrCreateExperiment creates
    {"Get", RpcKind::kRead},
    {"List", RpcKind::kRead},
    {"Watch", RpcKind::kRead},
    {"Stream", RpcKind::kRead},
    {"Query", RpcKind::kRead},
    {"Latest", RpcKind::kRead},      // MetricsStore.LatestMetric
    {"MetricKeys", RpcKind::kRead},  // MetricsStore.MetricKeys
    {"Infer", RpcKind::kRead},       // PolicyServer.Infer: not counted, no state
};

// `method` is gRPC's full path "/package.Service/Method" (or
// "package.Service/Method").
RpcKind ClassifyRpc(absl::string_view method);

// True for 127.0.0.1 (any 127.x.y.z), localhost, ::1 and [::1].
bool IsLoopbackHost(absl::string_view host);

// Checks the options alone: tls_key with tls_cert, tls_client_ca only with
// TLS, every named file readable (and the token non-empty).
// InvalidArgument naming the flag.
absl::Status ValidateGrpcSecurityOptions(const GrpcSecurityOptions& options);
// The listening rule for `listen` (HOST:PORT): InvalidArgument naming
// --listen and --insecure for a non-loopback host without TLS unless
// options.insecure. Also validates the options.
absl::Status CheckListenAddress(const std::string& listen, const GrpcSecurityOptions& options);

// Server credentials for `listen` (CheckListenAddress first): TLS (with
// client certificates required when tls_client_ca is set) or plaintext,
// with the token check when token_file is set.
absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> ServerCredentialsFor(
    const std::string& listen, const GrpcSecurityOptions& options);

// Client side. InvalidArgument naming the flag for unreadable files or a
// certificate without key.
absl::Status ValidateGrpcClientSecurityOptions(const GrpcClientSecurityOptions& options);
absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> ChannelCredentialsFor(
    const GrpcClientSecurityOptions& options);
// A channel to `address` with `args` (the server name override is added to
// them) that attaches the bearer token, if any, to every call.
absl::StatusOr<std::shared_ptr<grpc::Channel>> MakeSecureChannel(
    const std::string& address, const GrpcClientSecurityOptions& options,
    grpc::ChannelArguments args);
// The same with the process-wide client options, whose credentials and
// token SetProcessGrpcClientSecurity loaded (so it cannot fail).
std::shared_ptr<grpc::Channel> MakeProcessChannel(const std::string& address,
                                                  grpc::ChannelArguments args);

// Constant-time check that `authorization` is "Bearer <token>".
bool BearerTokenMatches(absl::string_view token, absl::string_view authorization);
// The token in `path`: its content with surrounding whitespace trimmed;
// InvalidArgument naming `flag` when unreadable or empty.
absl::StatusOr<std::string> ReadTokenFile(const std::string& path, absl::string_view flag);

// The process-wide options (see the top); set them before any server or
// channel is created. Each validates first and keeps the previous options
// on an error.
absl::Status SetProcessGrpcSecurity(const GrpcSecurityOptions& options);
GrpcSecurityOptions ProcessGrpcSecurity();
absl::Status SetProcessGrpcClientSecurity(const GrpcClientSecurityOptions& options);
GrpcClientSecurityOptions ProcessGrpcClientSecurity();

// --tls-cert --tls-key --tls-client-ca --token-file --insecure.
void AddGrpcSecurityFlags(CLI::App* app, GrpcSecurityOptions* options);
// --tls-ca and --tls-server-name; with identity_flags also --tls-cert,
// --tls-key and --token-file (a pure client such as the CLI; a binary that
// also serves passes false and shares its server's flags, see
// ClientSecurityFromServer).
void AddGrpcClientSecurityFlags(CLI::App* app, GrpcClientSecurityOptions* options,
                                bool identity_flags);
// The client side of a process that serves and calls (the learner): its
// server certificate and key as client certificate (when tls_ca is set) and
// its token, plus `client`'s CA and server name.
GrpcClientSecurityOptions ClientSecurityFromServer(const GrpcSecurityOptions& server,
                                                   const GrpcClientSecurityOptions& client);

}  // namespace cosafe::services
