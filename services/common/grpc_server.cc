#include "services/common/grpc_server.h"

#include <cstdio>
#include <utility>

#include "absl/strings/str_cat.h"
#include "grpcpp/ext/proto_server_reflection_plugin.h"
#include "grpcpp/health_check_service_interface.h"

namespace cosafe::services {

absl::StatusOr<StartedGrpcServer> StartGrpcServer(const std::string& listen,
                                                  const std::vector<grpc::Service*>& services,
                                                  const std::vector<std::string>& service_names,
                                                  int max_message_bytes,
                                                  const GrpcSecurityOptions& security) {
  if (listen.empty() || listen.rfind(':') == std::string::npos) {
    return absl::InvalidArgumentError(
        absl::StrCat("listen address must be HOST:PORT, got '", listen, "'"));
  }
  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> credentials =
      ServerCredentialsFor(listen, security);
  if (!credentials.ok()) return credentials.status();
  if (max_message_bytes < 1) {
    return absl::InvalidArgumentError("max_message_bytes must be >= 1");
  }
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  StartedGrpcServer started;
  builder.AddListeningPort(listen, *credentials, &started.port);
  builder.SetMaxReceiveMessageSize(max_message_bytes);
  builder.SetMaxSendMessageSize(max_message_bytes);
  for (grpc::Service* s : services) builder.RegisterService(s);
  started.server = builder.BuildAndStart();
  if (started.server == nullptr || started.port == 0) {
    return absl::UnavailableError(absl::StrCat("cannot listen on ", listen));
  }
  for (const std::string& name : service_names) {
    started.server->GetHealthCheckService()->SetServingStatus(name, true);
  }
  return started;
}

grpc::Status ToGrpcStatus(const absl::Status& status) {
  if (status.ok()) return grpc::Status::OK;
  return grpc::Status(static_cast<grpc::StatusCode>(status.code()), std::string(status.message()));
}

absl::Status FromGrpcStatus(const grpc::Status& status, absl::string_view what) {
  if (status.ok()) return absl::OkStatus();
  return absl::Status(static_cast<absl::StatusCode>(status.error_code()),
                      absl::StrCat(what, ": ", status.error_message()));
}

std::unique_ptr<grpc::ClientContext> ContextWithDeadline(int64_t deadline_ms) {
  auto context = std::make_unique<grpc::ClientContext>();
  context->set_deadline(std::chrono::system_clock::now() + std::chrono::milliseconds(deadline_ms));
  return context;
}

std::shared_ptr<grpc::Channel> MakeServiceChannel(const std::string& address) {
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(kMaxGrpcMessageBytes);
  args.SetMaxSendMessageSize(kMaxGrpcMessageBytes);
  args.SetInt(GRPC_ARG_ENABLE_HTTP_PROXY, 0);
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 1000);
  return MakeProcessChannel(address, std::move(args));
}

int RunGrpcHostMain(absl::string_view binary, const CommonFlags& flags, const std::string& listen,
                    const GrpcHostBuilder& build, const GrpcSecurityOptions& security) {
  const auto fail = [binary](const absl::Status& status) {
    std::fprintf(stderr, "%.*s: %s\n", static_cast<int>(binary.size()), binary.data(),
                 status.ToString().c_str());
    return 1;
  };
  if (absl::Status s = CheckListenAddress(listen, security); !s.ok()) return fail(s);
  if (absl::Status s = SetProcessGrpcSecurity(security); !s.ok()) return fail(s);
  sigset_t signals;
  absl::StatusOr<std::unique_ptr<transport::Bus>> bus =
      PrepareServiceProcess(binary, flags, &signals);
  if (!bus.ok()) return fail(bus.status());
  absl::StatusOr<std::unique_ptr<GrpcHost>> host = build(bus->get(), listen);
  if (!host.ok()) {
    (*bus)->Stop();
    return fail(host.status());
  }
  const std::string host_part = listen.substr(0, listen.rfind(':'));
  std::printf("%.*s: listening on %s:%d (transport %s, domain %d): %s\n",
              static_cast<int>(binary.size()), binary.data(), host_part.c_str(), (*host)->port(),
              flags.transport.c_str(), flags.domain, (*host)->Describe().c_str());
  std::fflush(stdout);
  const absl::Status result = WaitForStop(binary, signals, nullptr);
  (*host)->Shutdown();
  host->reset();
  (*bus)->Stop();
  if (!result.ok()) return fail(result);
  return 0;
}

}  // namespace cosafe::services
