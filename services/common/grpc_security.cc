#include "services/common/grpc_security.h"

#include <arpa/inet.h>
#include <netinet/in.h>

#include <algorithm>
#include <cstring>
#include <fstream>
#include <map>
#include <sstream>
#include <utility>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "grpcpp/security/auth_metadata_processor.h"
#include "grpcpp/support/client_interceptor.h"

namespace cosafe::services {
namespace {

constexpr char kAuthorization[] = "authorization";
constexpr char kBearer[] = "Bearer ";

absl::StatusOr<std::string> ReadFileFor(const std::string& path, absl::string_view flag) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::InvalidArgumentError(absl::StrCat(flag, ": cannot read '", path, "'"));
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

absl::StatusOr<std::string> ReadPem(const std::string& path, absl::string_view flag) {
  absl::StatusOr<std::string> text = ReadFileFor(path, flag);
  if (text.ok() && !absl::StrContains(*text, "-----BEGIN ")) {
    return absl::InvalidArgumentError(absl::StrCat(flag, ": '", path, "' is not PEM"));
  }
  return text;
}

std::string HostOf(const std::string& listen) {
  const size_t colon = listen.rfind(':');
  std::string host = colon == std::string::npos ? listen : listen.substr(0, colon);
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']') {
    host = host.substr(1, host.size() - 2);
  }
  return host;
}

absl::string_view View(const grpc::string_ref& s) { return {s.data(), s.size()}; }

// Rejects mutating calls without the token before any handler runs.
class TokenProcessor final : public grpc::AuthMetadataProcessor {
 public:
  explicit TokenProcessor(std::string token) : token_(std::move(token)) {}
  bool IsBlocking() const override { return false; }
  grpc::Status Process(const InputMetadata& metadata, grpc::AuthContext* /*context*/,
                       OutputMetadata* consumed, OutputMetadata* /*response*/) override {
    const auto path = metadata.find(":path");
    const absl::string_view method = path == metadata.end() ? "" : View(path->second);
    if (!method.empty() && ClassifyRpc(method) == RpcKind::kRead) return grpc::Status::OK;
    const auto auth = metadata.find(kAuthorization);
    if (auth == metadata.end()) {
      return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                          absl::StrCat(method, " changes state and needs an 'authorization: "
                                               "Bearer <token>' header (--token-file)"));
    }
    if (!BearerTokenMatches(token_, View(auth->second))) {
      return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                          absl::StrCat(method, ": wrong bearer token"));
    }
    consumed->insert({kAuthorization, std::string(View(auth->second))});
    return grpc::Status::OK;
  }

 private:
  const std::string token_;
};

class TokenInterceptor final : public grpc::experimental::Interceptor {
 public:
  explicit TokenInterceptor(const std::string* header) : header_(header) {}
  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    if (methods->QueryInterceptionHookPoint(
            grpc::experimental::InterceptionHookPoints::PRE_SEND_INITIAL_METADATA)) {
      methods->GetSendInitialMetadata()->insert({kAuthorization, *header_});
    }
    methods->Proceed();
  }

 private:
  const std::string* header_;
};

class TokenInterceptorFactory final
    : public grpc::experimental::ClientInterceptorFactoryInterface {
 public:
  explicit TokenInterceptorFactory(const std::string& token)
      : header_(absl::StrCat(kBearer, token)) {}
  grpc::experimental::Interceptor* CreateClientInterceptor(
      grpc::experimental::ClientRpcInfo* /*info*/) override {
    return new TokenInterceptor(&header_);
  }

 private:
  const std::string header_;
};

// A client's loaded material: credentials and token.
struct LoadedClient {
  GrpcClientSecurityOptions options;
  std::shared_ptr<grpc::ChannelCredentials> credentials;
  std::string token;
};

absl::StatusOr<LoadedClient> LoadClient(const GrpcClientSecurityOptions& options) {
  LoadedClient loaded;
  loaded.options = options;
  absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> creds = ChannelCredentialsFor(options);
  if (!creds.ok()) return creds.status();
  loaded.credentials = *std::move(creds);
  if (!options.token_file.empty()) {
    absl::StatusOr<std::string> token = ReadTokenFile(options.token_file, "--token-file");
    if (!token.ok()) return token.status();
    loaded.token = *std::move(token);
  }
  return loaded;
}

std::shared_ptr<grpc::Channel> ChannelFrom(const std::string& address, const LoadedClient& client,
                                           grpc::ChannelArguments args) {
  if (!client.options.server_name_override.empty()) {
    args.SetSslTargetNameOverride(client.options.server_name_override);
  }
  if (client.token.empty()) {
    return grpc::CreateCustomChannel(address, client.credentials, args);
  }
  std::vector<std::unique_ptr<grpc::experimental::ClientInterceptorFactoryInterface>> factories;
  factories.push_back(std::make_unique<TokenInterceptorFactory>(client.token));
  return grpc::experimental::CreateCustomChannelWithInterceptors(address, client.credentials, args,
                                                                 std::move(factories));
}

struct ProcessState {
  absl::Mutex mu;
  GrpcSecurityOptions server ABSL_GUARDED_BY(mu);
  std::shared_ptr<const LoadedClient> client ABSL_GUARDED_BY(mu);
};

ProcessState& Process() {
  static ProcessState* state = new ProcessState;
  return *state;
}

}  // namespace

RpcKind ClassifyRpc(absl::string_view method) {
  if (absl::StartsWith(method, "/")) method.remove_prefix(1);
  const size_t slash = method.rfind('/');
  const absl::string_view service =
      slash == absl::string_view::npos ? absl::string_view() : method.substr(0, slash);
  const absl::string_view name = slash == absl::string_view::npos ? method : method.substr(slash + 1);
  for (const char* s : kReadOnlyServices) {
    if (service == s) return RpcKind::kRead;
  }
  for (const RpcRule& rule : kRpcRules) {
    if (absl::StartsWith(name, rule.prefix)) return rule.kind;
  }
  return RpcKind::kMutating;
}

bool IsLoopbackHost(absl::string_view host) {
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']') {
    host = host.substr(1, host.size() - 2);
  }
  if (absl::AsciiStrToLower(host) == "localhost") return true;
  const std::string h(host);
  in_addr v4{};
  if (inet_pton(AF_INET, h.c_str(), &v4) == 1) return (ntohl(v4.s_addr) >> 24) == 127;
  in6_addr v6{};
  if (inet_pton(AF_INET6, h.c_str(), &v6) == 1) {
    return std::memcmp(&v6, &in6addr_loopback, sizeof(v6)) == 0;
  }
  return false;
}

absl::StatusOr<std::string> ReadTokenFile(const std::string& path, absl::string_view flag) {
  absl::StatusOr<std::string> text = ReadFileFor(path, flag);
  if (!text.ok()) return text.status();
  std::string token(absl::StripAsciiWhitespace(*text));
  if (token.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(flag, ": '", path, "' holds no token"));
  }
  return token;
}

bool BearerTokenMatches(absl::string_view token, absl::string_view authorization) {
  if (token.empty() || !absl::StartsWith(authorization, kBearer)) return false;
  const absl::string_view given = authorization.substr(std::strlen(kBearer));
  // Every byte of the longer string is visited whatever matches.
  const size_t n = std::max(given.size(), token.size());
  unsigned char diff = given.size() == token.size() ? 0 : 1;
  for (size_t i = 0; i < n; ++i) {
    const unsigned char a = i < given.size() ? static_cast<unsigned char>(given[i]) : 0;
    const unsigned char b = i < token.size() ? static_cast<unsigned char>(token[i]) : 0;
    diff |= static_cast<unsigned char>(a ^ b);
  }
  return diff == 0;
}

absl::Status ValidateGrpcSecurityOptions(const GrpcSecurityOptions& o) {
  if (o.tls_cert.empty() != o.tls_key.empty()) {
    return absl::InvalidArgumentError(o.tls_cert.empty() ? "--tls-key needs --tls-cert"
                                                         : "--tls-cert needs --tls-key");
  }
  if (!o.tls_client_ca.empty() && o.tls_cert.empty()) {
    return absl::InvalidArgumentError(
        "--tls-client-ca (mutual TLS) needs --tls-cert and --tls-key");
  }
  if (!o.tls_cert.empty()) {
    if (absl::StatusOr<std::string> s = ReadPem(o.tls_cert, "--tls-cert"); !s.ok()) return s.status();
    if (absl::StatusOr<std::string> s = ReadPem(o.tls_key, "--tls-key"); !s.ok()) return s.status();
  }
  if (!o.tls_client_ca.empty()) {
    if (absl::StatusOr<std::string> s = ReadPem(o.tls_client_ca, "--tls-client-ca"); !s.ok()) {
      return s.status();
    }
  }
  if (!o.token_file.empty()) {
    if (absl::StatusOr<std::string> s = ReadTokenFile(o.token_file, "--token-file"); !s.ok()) {
      return s.status();
    }
  }
  return absl::OkStatus();
}

absl::Status CheckListenAddress(const std::string& listen, const GrpcSecurityOptions& o) {
  if (listen.empty() || listen.rfind(':') == std::string::npos) {
    return absl::InvalidArgumentError(
        absl::StrCat("--listen must be HOST:PORT, got '", listen, "'"));
  }
  if (absl::Status s = ValidateGrpcSecurityOptions(o); !s.ok()) return s;
  const std::string host = HostOf(listen);
  if (IsLoopbackHost(host) || !o.tls_cert.empty()) return absl::OkStatus();
  if (!o.insecure) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--listen ", listen, " is not a loopback address: serving it without TLS needs "
        "--tls-cert/--tls-key, or --insecure to allow plaintext explicitly"));
  }
  if (!o.token_file.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--token-file without TLS is only checked on a loopback --listen, got ", listen,
        " with --insecure: add --tls-cert/--tls-key"));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> ServerCredentialsFor(
    const std::string& listen, const GrpcSecurityOptions& o) {
  if (absl::Status s = CheckListenAddress(listen, o); !s.ok()) return s;
  std::shared_ptr<grpc::AuthMetadataProcessor> processor;
  if (!o.token_file.empty()) {
    absl::StatusOr<std::string> token = ReadTokenFile(o.token_file, "--token-file");
    if (!token.ok()) return token.status();
    processor = std::make_shared<TokenProcessor>(*std::move(token));
  }
  std::shared_ptr<grpc::ServerCredentials> creds;
  if (!o.tls_cert.empty()) {
    grpc::SslServerCredentialsOptions ssl(
        o.tls_client_ca.empty() ? GRPC_SSL_DONT_REQUEST_CLIENT_CERTIFICATE
                                : GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY);
    absl::StatusOr<std::string> cert = ReadPem(o.tls_cert, "--tls-cert");
    if (!cert.ok()) return cert.status();
    absl::StatusOr<std::string> key = ReadPem(o.tls_key, "--tls-key");
    if (!key.ok()) return key.status();
    ssl.pem_key_cert_pairs.push_back({*std::move(key), *std::move(cert)});
    if (!o.tls_client_ca.empty()) {
      absl::StatusOr<std::string> ca = ReadPem(o.tls_client_ca, "--tls-client-ca");
      if (!ca.ok()) return ca.status();
      ssl.pem_root_certs = *std::move(ca);
    }
    creds = grpc::SslServerCredentials(ssl);
  } else if (processor != nullptr) {
    // Plaintext on loopback (CheckListenAddress): local TCP credentials carry
    // the token check and accept plaintext clients from this host only.
    creds = grpc::experimental::LocalServerCredentials(LOCAL_TCP);
  } else {
    return grpc::InsecureServerCredentials();
  }
  if (creds == nullptr) return absl::InternalError("gRPC refused the server credentials");
  if (processor != nullptr) creds->SetAuthMetadataProcessor(processor);
  return creds;
}

absl::Status ValidateGrpcClientSecurityOptions(const GrpcClientSecurityOptions& o) {
  if (o.tls_cert.empty() != o.tls_key.empty()) {
    return absl::InvalidArgumentError(o.tls_cert.empty() ? "--tls-key needs --tls-cert"
                                                         : "--tls-cert needs --tls-key");
  }
  if (o.tls_ca.empty() && (!o.tls_cert.empty() || !o.server_name_override.empty())) {
    return absl::InvalidArgumentError(
        "--tls-cert/--tls-key and --tls-server-name need --tls-ca (the CA of the server)");
  }
  if (!o.tls_ca.empty()) {
    if (absl::StatusOr<std::string> s = ReadPem(o.tls_ca, "--tls-ca"); !s.ok()) return s.status();
  }
  if (!o.tls_cert.empty()) {
    if (absl::StatusOr<std::string> s = ReadPem(o.tls_cert, "--tls-cert"); !s.ok()) return s.status();
    if (absl::StatusOr<std::string> s = ReadPem(o.tls_key, "--tls-key"); !s.ok()) return s.status();
  }
  if (!o.token_file.empty()) {
    if (absl::StatusOr<std::string> s = ReadTokenFile(o.token_file, "--token-file"); !s.ok()) {
      return s.status();
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> ChannelCredentialsFor(
    const GrpcClientSecurityOptions& o) {
  if (absl::Status s = ValidateGrpcClientSecurityOptions(o); !s.ok()) return s;
  if (o.tls_ca.empty()) return grpc::InsecureChannelCredentials();
  grpc::SslCredentialsOptions ssl;
  absl::StatusOr<std::string> ca = ReadPem(o.tls_ca, "--tls-ca");
  if (!ca.ok()) return ca.status();
  ssl.pem_root_certs = *std::move(ca);
  if (!o.tls_cert.empty()) {
    absl::StatusOr<std::string> cert = ReadPem(o.tls_cert, "--tls-cert");
    if (!cert.ok()) return cert.status();
    absl::StatusOr<std::string> key = ReadPem(o.tls_key, "--tls-key");
    if (!key.ok()) return key.status();
    ssl.pem_cert_chain = *std::move(cert);
    ssl.pem_private_key = *std::move(key);
  }
  std::shared_ptr<grpc::ChannelCredentials> creds = grpc::SslCredentials(ssl);
  if (creds == nullptr) return absl::InternalError("gRPC refused the TLS channel credentials");
  return creds;
}

absl::StatusOr<std::shared_ptr<grpc::Channel>> MakeSecureChannel(
    const std::string& address, const GrpcClientSecurityOptions& options,
    grpc::ChannelArguments args) {
  absl::StatusOr<LoadedClient> client = LoadClient(options);
  if (!client.ok()) return client.status();
  return ChannelFrom(address, *client, std::move(args));
}

std::shared_ptr<grpc::Channel> MakeProcessChannel(const std::string& address,
                                                  grpc::ChannelArguments args) {
  std::shared_ptr<const LoadedClient> client;
  {
    ProcessState& p = Process();
    absl::MutexLock lock(&p.mu);
    client = p.client;
  }
  if (client == nullptr) {
    return grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args);
  }
  return ChannelFrom(address, *client, std::move(args));
}

absl::Status SetProcessGrpcSecurity(const GrpcSecurityOptions& options) {
  if (absl::Status s = ValidateGrpcSecurityOptions(options); !s.ok()) return s;
  ProcessState& p = Process();
  absl::MutexLock lock(&p.mu);
  p.server = options;
  return absl::OkStatus();
}

GrpcSecurityOptions ProcessGrpcSecurity() {
  ProcessState& p = Process();
  absl::MutexLock lock(&p.mu);
  return p.server;
}

absl::Status SetProcessGrpcClientSecurity(const GrpcClientSecurityOptions& options) {
  absl::StatusOr<LoadedClient> client = LoadClient(options);
  if (!client.ok()) return client.status();
  ProcessState& p = Process();
  absl::MutexLock lock(&p.mu);
  p.client = std::make_shared<const LoadedClient>(*std::move(client));
  return absl::OkStatus();
}

GrpcClientSecurityOptions ProcessGrpcClientSecurity() {
  ProcessState& p = Process();
  absl::MutexLock lock(&p.mu);
  return p.client == nullptr ? GrpcClientSecurityOptions{} : p.client->options;
}

void AddGrpcSecurityFlags(CLI::App* app, GrpcSecurityOptions* o) {
  app->add_option("--tls-cert", o->tls_cert,
                  "PEM certificate chain: serve gRPC over TLS (with --tls-key; "
                  "deploy/security/make-grpc-certs.sh)");
  app->add_option("--tls-key", o->tls_key, "PEM private key of --tls-cert");
  app->add_option("--tls-client-ca", o->tls_client_ca,
                  "PEM CA: require client certificates it signed (mutual TLS)");
  app->add_option("--token-file", o->token_file,
                  "file with the bearer token every mutating gRPC call must carry "
                  "(authorization: Bearer <token>)");
  app->add_flag("--insecure", o->insecure,
                "allow serving plaintext gRPC on a non-loopback --listen address");
}

void AddGrpcClientSecurityFlags(CLI::App* app, GrpcClientSecurityOptions* o,
                                bool identity_flags) {
  app->add_option("--tls-ca", o->tls_ca,
                  "PEM CA verifying the gRPC servers this process calls: call over TLS");
  app->add_option("--tls-server-name", o->server_name_override,
                  "name the servers' certificates must carry (default: the address's host)");
  if (identity_flags) {
    app->add_option("--tls-cert", o->tls_cert, "PEM client certificate (mutual TLS)");
    app->add_option("--tls-key", o->tls_key, "PEM private key of --tls-cert");
    app->add_option("--token-file", o->token_file,
                    "file with the bearer token sent on every call");
  }
}

GrpcClientSecurityOptions ClientSecurityFromServer(const GrpcSecurityOptions& server,
                                                   const GrpcClientSecurityOptions& client) {
  GrpcClientSecurityOptions out = client;
  if (!client.tls_ca.empty()) {
    out.tls_cert = server.tls_cert;
    out.tls_key = server.tls_key;
  }
  out.token_file = server.token_file;
  return out;
}

}  // namespace cosafe::services
