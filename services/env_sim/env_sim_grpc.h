// The env-sim's gRPC control plane (cosafe.envsim.v1.EnvSim,
// proto/cosafe/envsim/v1/envsim_service.proto) for the --listen host mode of
// cosafe-env-sim: one process hosts any number of sims, each an
// EnvSimService keyed by (run_id, env_id) on the host's bus. Data never
// travels over gRPC; the service object speaks the bus topics.
//
// Lifecycle per (run_id, env_id), as the proto's header says:
//   Configure: validates (EnvSimOptionsFromConfig), builds one instance to
//     report the spaces, creates the EnvSimService (not stepping:
//     CONFIGURED). Configure of a sim that is not RUNNING replaces it (the old
//     one is stopped); of a RUNNING one: FAILED_PRECONDITION.
//   Start: resets every instance and starts the worker, which publishes
//     ObservationBatch step 0 (RUNNING). A sim that was started already
//     (running or ended): FAILED_PRECONDITION (Configure it again).
//   Stop: stops stepping (STOPPED; FINISHED stays FINISHED), idempotent,
//     returns the final counters.
//   The worker ends by itself: FINISHED when max_steps were done, FAILED
//     (EnvSimStats.message) on an error.
// Unknown (run_id, env_id): NOT_FOUND; an empty run_id: INVALID_ARGUMENT
// naming the request field.
//
// Threads: Configure/Start/Stop run one at a time (ops_mu_; no service
// thread ever takes it, so stopping a worker under it cannot deadlock); the
// map has its own mutex held only for look-ups and swaps; GetStats reads the
// service's atomics.
#pragma once

#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "grpcpp/grpcpp.h"
#include "libs/transport/bus.h"
#include "proto/cosafe/envsim/v1/envsim_service.grpc.pb.h"
#include "services/common/grpc_server.h"
#include "services/env_sim/env_sim_service.h"

namespace cosafe::services {

// The lifecycle state of a hosted sim from what is known about it: whether
// Start succeeded, whether Stop was called, Start's error (if it failed) and
// the worker's outcome (nullopt while it runs). `message` (optional)
// receives the error text for FAILED, else "".
cosafe::envsim::v1::EnvSimState EnvSimStateOf(bool started, bool stop_requested,
                                              const absl::Status& start_error,
                                              const std::optional<absl::Status>& outcome,
                                              std::string* message);

class EnvSimGrpcHost final : public cosafe::envsim::v1::EnvSim::Service, public GrpcHost {
 public:
  // Serves on `listen` (HOST:PORT, PORT 0 = the OS picks); health SERVING
  // for "cosafe.envsim.v1.EnvSim". `bus` must outlive the host.
  static absl::StatusOr<std::unique_ptr<EnvSimGrpcHost>> Start(transport::Bus* bus,
                                                              const std::string& listen);
  ~EnvSimGrpcHost() override;
  EnvSimGrpcHost(const EnvSimGrpcHost&) = delete;
  EnvSimGrpcHost& operator=(const EnvSimGrpcHost&) = delete;

  // GrpcHost.
  int port() const override { return port_; }
  std::string Describe() const override;
  void Shutdown() override;

  // cosafe.envsim.v1.EnvSim.
  grpc::Status Configure(grpc::ServerContext* context,
                         const cosafe::envsim::v1::ConfigureRequest* request,
                         cosafe::envsim::v1::ConfigureResponse* response) override;
  grpc::Status Start(grpc::ServerContext* context, const cosafe::envsim::v1::StartRequest* request,
                     cosafe::envsim::v1::StartResponse* response) override;
  grpc::Status Stop(grpc::ServerContext* context, const cosafe::envsim::v1::StopRequest* request,
                    cosafe::envsim::v1::StopResponse* response) override;
  grpc::Status GetStats(grpc::ServerContext* context,
                        const cosafe::envsim::v1::GetStatsRequest* request,
                        cosafe::envsim::v1::EnvSimStats* response) override;
  // Stops the sim if it runs and removes it; an unknown sim is OK.
  grpc::Status Release(grpc::ServerContext* context,
                       const cosafe::envsim::v1::ReleaseRequest* request,
                       cosafe::envsim::v1::ReleaseResponse* response) override;

 private:
  using Key = std::pair<std::string, uint32_t>;  // (run_id, env_id)
  // One hosted sim.
  struct Sim {
    std::unique_ptr<EnvSimService> service;
    int num_envs = 1;
    std::atomic<bool> started{false};         // Start succeeded
    std::atomic<bool> stop_requested{false};  // Stop was called
    absl::Status start_error;                 // Start's error; written (under ops_mu_) before start_failed
    std::atomic<bool> start_failed{false};    // start_error is set
  };

  explicit EnvSimGrpcHost(transport::Bus* bus);
  absl::Status DoConfigure(const cosafe::envsim::v1::ConfigureRequest& request,
                           cosafe::envsim::v1::ConfigureResponse* response);
  absl::Status DoStart(const std::string& run_id, uint32_t env_id);
  absl::Status DoStop(const std::string& run_id, uint32_t env_id,
                      cosafe::envsim::v1::EnvSimStats* stats);
  absl::StatusOr<std::shared_ptr<Sim>> Find(absl::string_view request, const std::string& run_id,
                                            uint32_t env_id) const;
  static void FillStats(const Key& key, const Sim& sim, cosafe::envsim::v1::EnvSimStats* out);

  transport::Bus* const bus_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;
  std::mutex ops_mu_;           // serialises Configure/Start/Stop/Shutdown
  bool shut_down_ = false;      // guarded by ops_mu_
  mutable std::mutex mu_;       // guards sims_
  std::map<Key, std::shared_ptr<Sim>> sims_;
};

}  // namespace cosafe::services
