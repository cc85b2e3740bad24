// The --listen host of cosafe-policy-server: serves cosafe.policy.v1.
// PolicyServer (proto/cosafe/policy/v1/policy_service.proto, whose header
// comment is the contract) and hosts one PolicyServerService per run on the
// process's bus, so one idle process serves every run the learner
// configures (issue 5).
//
//   Configure       PolicyServerOptionsFromConfig (policy_server_config.h),
//                   each policy built once as a check, then the run's
//                   service is created and started (replacing and stopping
//                   an earlier one of the same run_id). It subscribes to the
//                   run's observations and PolicyUpdates; PolicyUpdate is
//                   transient-local, so weights published before Configure
//                   are loaded at once.
//   LoadCheckpoint  PolicyServerService::LoadCheckpoint (a swap like a
//                   PolicyUpdate's): DATA_LOSS corrupt frame,
//                   INVALID_ARGUMENT wrong shapes, FAILED_PRECONDITION a
//                   version not newer than the current one.
//   GetStats        the service's counters; policy_versions per policy.
//   Infer           sizes and finiteness checked (INVALID_ARGUMENT naming
//                   the field and index); not counted as an answered batch.
// Unknown run_id or policy: NOT_FOUND. Codes pass through ToGrpcStatus at
// each handler's return only. The run map's mutex is held only to look up
// or swap an entry; services are stopped outside it.
#pragma once

#include <map>
#include <memory>
#include <string>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "grpcpp/grpcpp.h"
#include "libs/transport/bus.h"
#include "proto/cosafe/policy/v1/policy_service.grpc.pb.h"
#include "services/common/grpc_server.h"
#include "services/policy_server/policy_server_service.h"

namespace cosafe::services {

class PolicyServerGrpcHost final : public ::cosafe::policy::v1::PolicyServer::Service,
                                   public GrpcHost {
 public:
  // Serves on `listen` (host:port, port 0 = the OS picks); hosted services
  // are created on `bus`, which is borrowed and must outlive the host.
  static absl::StatusOr<std::unique_ptr<PolicyServerGrpcHost>> Start(transport::Bus* bus,
                                                                     const std::string& listen);
  ~PolicyServerGrpcHost() override;

  int port() const override { return port_; }
  std::string Describe() const override;
  void Shutdown() override;

  grpc::Status Configure(grpc::ServerContext* context,
                         const ::cosafe::policy::v1::ConfigureRequest* request,
                         ::cosafe::policy::v1::ConfigureResponse* response) override;
  grpc::Status LoadCheckpoint(grpc::ServerContext* context,
                              const ::cosafe::policy::v1::LoadCheckpointRequest* request,
                              ::cosafe::policy::v1::LoadCheckpointResponse* response) override;
  grpc::Status GetStats(grpc::ServerContext* context,
                        const ::cosafe::policy::v1::GetStatsRequest* request,
                        ::cosafe::policy::v1::PolicyServerStats* response) override;
  grpc::Status Infer(grpc::ServerContext* context,
                     const ::cosafe::policy::v1::InferRequest* request,
                     ::cosafe::policy::v1::InferResponse* response) override;
  // Stops serving the run and forgets it; an unknown run is OK.
  grpc::Status Release(grpc::ServerContext* context,
                       const ::cosafe::policy::v1::ReleaseRequest* request,
                       ::cosafe::policy::v1::ReleaseResponse* response) override;

 private:
  // One configured run; shared so that a handler keeps using it while a
  // Configure replaces it.
  struct Run {
    std::shared_ptr<PolicyServerService> service;
    int obs_dim = 0;  // observation values per instance
    int act_dim = 0;  // action values per instance
  };

  explicit PolicyServerGrpcHost(transport::Bus* bus) : bus_(bus) {}
  absl::Status DoConfigure(const ::cosafe::policy::v1::ConfigureRequest& request,
                           ::cosafe::policy::v1::ConfigureResponse* response);
  absl::Status DoLoadCheckpoint(const ::cosafe::policy::v1::LoadCheckpointRequest& request,
                                ::cosafe::policy::v1::LoadCheckpointResponse* response);
  absl::Status DoGetStats(const ::cosafe::policy::v1::GetStatsRequest& request,
                          ::cosafe::policy::v1::PolicyServerStats* response);
  absl::Status DoInfer(const ::cosafe::policy::v1::InferRequest& request,
                       ::cosafe::policy::v1::InferResponse* response);
  // The run, NotFound naming `field` when it is not configured.
  absl::StatusOr<std::shared_ptr<Run>> FindRun(const std::string& run_id, absl::string_view field);

  transport::Bus* const bus_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;
  std::string listen_;
  absl::Mutex configure_mu_;  // serialises Configure and Shutdown (held while stopping services)
  absl::Mutex mu_;            // the run map only
  std::map<std::string, std::shared_ptr<Run>> runs_ ABSL_GUARDED_BY(mu_);
  bool shut_down_ ABSL_GUARDED_BY(mu_) = false;
};

}  // namespace cosafe::services
