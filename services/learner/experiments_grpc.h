// The Experiments API (cosafe.experiments.v1) over a LearnerService:
// Submit (a spec or YAML text, with variant and overrides; validate_only),
// Watch (a server stream of progress until the run ends), Cancel, List and
// Get (from the metrics store). The server binds 127.0.0.1 by default and
// serves grpc.health.v1 and reflection. Requests are validated before
// anything runs: a bad field is INVALID_ARGUMENT naming it (the YAML
// loader's file:line:col and key path), and nothing is created.
#pragma once

#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "grpcpp/grpcpp.h"
#include "proto/cosafe/experiments/v1/experiments_service.grpc.pb.h"
#include "services/common/grpc_server.h"
#include "services/learner/learner_service.h"
#include "services/metrics_store/metrics_reader.h"

namespace cosafe::services {

struct ExperimentsServerOptions {
  std::string listen = "127.0.0.1:0";  // host:port (port 0: the OS picks; see port()); default loopback
  int watch_interval_ms = 500;         // default spacing of Watch messages, >= 10; default 500 ms
};

absl::Status ValidateExperimentsServerOptions(const ExperimentsServerOptions& options);

class ExperimentsGrpcServer final : public ::cosafe::experiments::v1::Experiments::Service {
 public:
  // `learner` and `store` (a reader of the learner's metrics store, local
  // or remote, for List and Get) must outlive the server.
  static absl::StatusOr<std::unique_ptr<ExperimentsGrpcServer>> Start(
      LearnerService* learner, MetricsReader* store, ExperimentsServerOptions options);
  ~ExperimentsGrpcServer() override;

  int port() const { return port_; }
  // Ends open Watch streams and stops the server (idempotent).
  void Shutdown();
  void Wait();

  grpc::Status Submit(grpc::ServerContext* context,
                      const ::cosafe::experiments::v1::SubmitRequest* request,
                      ::cosafe::experiments::v1::SubmitResponse* response) override;
  grpc::Status Watch(grpc::ServerContext* context,
                     const ::cosafe::experiments::v1::WatchRequest* request,
                     grpc::ServerWriter<::cosafe::experiments::v1::RunProgress>* writer) override;
  grpc::Status Cancel(grpc::ServerContext* context,
                      const ::cosafe::experiments::v1::CancelRequest* request,
                      ::cosafe::experiments::v1::CancelResponse* response) override;
  grpc::Status List(grpc::ServerContext* context,
                    const ::cosafe::experiments::v1::ListRequest* request,
                    ::cosafe::experiments::v1::ListResponse* response) override;
  grpc::Status Get(grpc::ServerContext* context,
                   const ::cosafe::experiments::v1::GetRequest* request,
                   ::cosafe::experiments::v1::RunInfo* response) override;

 private:
  ExperimentsGrpcServer(LearnerService* learner, MetricsReader* store,
                        ExperimentsServerOptions options);

  LearnerService* learner_;
  MetricsReader* store_;
  ExperimentsServerOptions options_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;
  std::atomic<bool> shutting_down_{false};
};

// The learner's progress as the wire message.
::cosafe::experiments::v1::RunProgress ToProto(const RunProgress& progress);

}  // namespace cosafe::services
