// cosafe-health: asks a cosafe service for its grpc.health.v1 status, for
// container health checks (docker-compose.yml) and the local cluster
// launcher (deploy/local/cosafe-local-cluster).
//
//   cosafe-health HOST:PORT [--service NAME] [--timeout-ms N] [--wait-ms N]
//                 [--tls-ca FILE [--tls-server-name NAME] [--tls-cert F --tls-key F]]
//
// With --tls-ca the probe speaks TLS (a server started with --tls-cert),
// verifying the server's certificate against the CA; --tls-cert/--tls-key
// present a client certificate to a server that requires one
// (--tls-client-ca). Health is a read call: no token is needed.
//
// One grpc.health.v1.Health/Check call per attempt, each with a deadline of
// --timeout-ms; attempts repeat (about every 100 ms) until the answer is
// SERVING or --wait-ms has elapsed. Exit code: 0 SERVING; 1 NOT_SERVING,
// UNKNOWN or a service name the server does not know; 2 unreachable (no
// answer within the deadline, connection refused, bad address); 64 bad
// arguments. One line on stdout (0) or stderr (otherwise) says which.
//
// Debian 12 ships no health.proto, so the request and response are encoded
// by hand (raw bytes through a generic stub, as in
// tests/proto/grpc_builtin_services_test.cc):
//   HealthCheckRequest  { string service = 1; }
//   HealthCheckResponse { ServingStatus status = 1; }  UNKNOWN 0, SERVING 1,
//                                                      NOT_SERVING 2, SERVICE_UNKNOWN 3
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <future>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "CLI/CLI.hpp"
#include "grpcpp/generic/generic_stub.h"
#include "grpcpp/grpcpp.h"
#include "services/common/grpc_security.h"

namespace {

constexpr char kBinary[] = "cosafe-health";
constexpr char kCheckMethod[] = "/grpc.health.v1.Health/Check";
constexpr int kExitServing = 0;
constexpr int kExitNotServing = 1;
constexpr int kExitUnreachable = 2;
constexpr int kExitUsage = 64;
constexpr std::chrono::milliseconds kRetryInterval{100};

struct ProbeOptions {
  std::string address;     // HOST:PORT of the service (required)
  std::string service;     // health service name; "" = the server as a whole (default)
  int64_t timeout_ms = 1000;  // deadline of one Check call, ms, >= 1; default 1000
  int64_t wait_ms = 0;        // keep retrying for this long, ms, >= 0; default 0 (one attempt)
  cosafe::services::GrpcClientSecurityOptions security;  // TLS of the call; default plaintext
};

// The outcome of one attempt.
struct Attempt {
  int exit_code = kExitUnreachable;
  std::string detail;  // "SERVING", "NOT_SERVING", "UNAVAILABLE: ..." etc.
};

void AppendVarint(uint64_t value, std::string* out) {
  while (value >= 0x80) {
    out->push_back(static_cast<char>((value & 0x7f) | 0x80));
    value >>= 7;
  }
  out->push_back(static_cast<char>(value));
}

std::string EncodeRequest(const std::string& service) {
  std::string out;
  if (service.empty()) return out;
  out.push_back('\x0a');  // field 1, length-delimited
  AppendVarint(service.size(), &out);
  out += service;
  return out;
}

// HealthCheckResponse.status; nullopt when the bytes are not a response.
// Absent field = UNKNOWN (0), proto3's default; unknown fields are skipped.
std::optional<uint64_t> DecodeStatus(const std::string& bytes) {
  uint64_t status = 0;
  size_t i = 0;
  auto varint = [&](uint64_t* value) {
    *value = 0;
    for (int shift = 0; shift < 64 && i < bytes.size(); shift += 7) {
      const auto byte = static_cast<uint8_t>(bytes[i++]);
      *value |= static_cast<uint64_t>(byte & 0x7f) << shift;
      if ((byte & 0x80) == 0) return true;
    }
    return false;
  };
  while (i < bytes.size()) {
    uint64_t key = 0;
    if (!varint(&key)) return std::nullopt;
    const uint64_t wire_type = key & 7;
    uint64_t value = 0;
    if (wire_type == 0) {
      if (!varint(&value)) return std::nullopt;
      if ((key >> 3) == 1) status = value;
    } else if (wire_type == 2) {
      if (!varint(&value) || value > bytes.size() - i) return std::nullopt;
      i += value;
    } else if (wire_type == 1 || wire_type == 5) {
      const size_t width = wire_type == 1 ? 8 : 4;
      if (width > bytes.size() - i) return std::nullopt;
      i += width;
    } else {
      return std::nullopt;
    }
  }
  return status;
}

std::string Flatten(const grpc::ByteBuffer& buffer) {
  std::vector<grpc::Slice> slices;
  std::string out;
  if (!buffer.Dump(&slices).ok()) return out;
  for (const grpc::Slice& s : slices) out.append(reinterpret_cast<const char*>(s.begin()), s.size());
  return out;
}

// A fresh channel per attempt, with its own subchannel pool and short
// reconnect backoff, so a server that comes up during --wait-ms is seen on
// the next attempt (a shared subchannel would sit in its backoff for up to
// seconds). Proxies are off: a probe of 127.0.0.1 must not leave the host.
// Null with `error` set when the TLS files cannot be loaded.
std::shared_ptr<grpc::Channel> ProbeChannel(const ProbeOptions& options, std::string* error) {
  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_ENABLE_HTTP_PROXY, 0);
  args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 500);
  auto channel = cosafe::services::MakeSecureChannel(options.address, options.security, args);
  if (!channel.ok()) {
    *error = std::string(channel.status().message());
    return nullptr;
  }
  return *std::move(channel);
}

Attempt CheckOnce(const ProbeOptions& options) {
  std::string error;
  std::shared_ptr<grpc::Channel> channel = ProbeChannel(options, &error);
  if (channel == nullptr) return {kExitUsage, error};
  grpc::GenericStub stub(channel);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() +
                       std::chrono::milliseconds(options.timeout_ms));
  grpc::Slice request_slice(EncodeRequest(options.service));
  const grpc::ByteBuffer request(&request_slice, 1);
  grpc::ByteBuffer reply;
  std::promise<grpc::Status> done;
  stub.UnaryCall(&context, kCheckMethod, grpc::StubOptions(), &request, &reply,
                 [&done](grpc::Status status) { done.set_value(std::move(status)); });
  const grpc::Status status = done.get_future().get();
  if (status.error_code() == grpc::StatusCode::NOT_FOUND) {
    return {kExitNotServing, "SERVICE_UNKNOWN (the server has no health status for this name)"};
  }
  if (status.error_code() == grpc::StatusCode::UNIMPLEMENTED) {
    return {kExitNotServing, "UNIMPLEMENTED (the server has no grpc.health.v1 service)"};
  }
  if (!status.ok()) {
    return {kExitUnreachable,
            std::string(status.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED
                            ? "DEADLINE_EXCEEDED"
                            : "UNAVAILABLE") +
                ": " + status.error_message()};
  }
  const std::optional<uint64_t> serving = DecodeStatus(Flatten(reply));
  if (!serving.has_value()) return {kExitNotServing, "malformed HealthCheckResponse"};
  switch (*serving) {
    case 1:
      return {kExitServing, "SERVING"};
    case 2:
      return {kExitNotServing, "NOT_SERVING"};
    case 3:
      return {kExitNotServing, "SERVICE_UNKNOWN"};
    default:
      return {kExitNotServing, "UNKNOWN (status " + std::to_string(*serving) + ")"};
  }
}

// Empty when valid, else the message naming the flag.
std::string ValidateProbeOptions(const ProbeOptions& options) {
  const size_t colon = options.address.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == options.address.size()) {
    return "HOST:PORT must have a host and a port, got '" + options.address + "'";
  }
  const std::string port = options.address.substr(colon + 1);
  if (port.find_first_not_of("0123456789") != std::string::npos || port.size() > 5 ||
      std::stoi(port) < 1 || std::stoi(port) > 65535) {
    return "HOST:PORT port must be 1..65535, got '" + port + "'";
  }
  if (options.timeout_ms < 1) {
    return "--timeout-ms must be >= 1, got " + std::to_string(options.timeout_ms);
  }
  if (options.wait_ms < 0) return "--wait-ms must be >= 0, got " + std::to_string(options.wait_ms);
  if (absl::Status s = cosafe::services::ValidateGrpcClientSecurityOptions(options.security);
      !s.ok()) {
    return std::string(s.message());
  }
  return "";
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"cosafe-health: grpc.health.v1 check of a cosafe service (exit 0 SERVING, "
               "1 not serving or unknown service, 2 unreachable)"};
  ProbeOptions options;
  app.add_option("address", options.address, "HOST:PORT of the service")->required();
  app.add_option("--service", options.service,
                 "health service name, e.g. cosafe.metrics.v1.MetricsStore (default: the server)");
  app.add_option("--timeout-ms", options.timeout_ms, "deadline of one Check call, ms (default 1000)");
  app.add_option("--wait-ms", options.wait_ms,
                 "retry until SERVING for up to this long, ms (default 0: one attempt)");
  cosafe::services::AddGrpcClientSecurityFlags(&app, &options.security, /*identity_flags=*/true);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? 0 : kExitUsage;
  }
  if (const std::string error = ValidateProbeOptions(options); !error.empty()) {
    std::fprintf(stderr, "%s: %s\n", kBinary, error.c_str());
    return kExitUsage;
  }

  const std::string what =
      options.address + (options.service.empty() ? "" : " (" + options.service + ")");
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::milliseconds(options.wait_ms);
  int attempts = 0;
  Attempt attempt;
  while (true) {
    ++attempts;
    attempt = CheckOnce(options);
    if (attempt.exit_code == kExitServing || attempt.exit_code == kExitUsage) break;
    const auto now = std::chrono::steady_clock::now();
    if (now + kRetryInterval > give_up) break;
    std::this_thread::sleep_for(kRetryInterval);
  }
  std::FILE* out = attempt.exit_code == kExitServing ? stdout : stderr;
  std::fprintf(out, "%s: %s %s%s\n", kBinary, what.c_str(), attempt.detail.c_str(),
               attempt.exit_code == kExitServing || attempts == 1
                   ? ""
                   : (" after " + std::to_string(attempts) + " attempts").c_str());
  return attempt.exit_code;
}
