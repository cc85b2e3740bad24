// The safety filter's gRPC control plane (cosafe.safetyfilter.v1.SafetyFilter,
// proto/cosafe/safetyfilter/v1/safetyfilter_service.proto): the --listen
// mode of cosafe-safety-filter, in which one process filters any number of
// runs that the learner configures remotely.
//
//   Configure   builds the run's SafetyFilterService on the host's bus
//               (SafetyFilterRunPlanFromConfig) and starts it; a second
//               Configure of the same run stops the old filter and starts
//               the new one (counters restart at 0).
//   SetEps2     eq. 3.5's threshold from the next batch on; returns the old.
//   SearchEps2  Alg. 1 (thesis §3.5.2, safety::SearchEps2) on a private
//               instance of the current Q_safe, built from the snapshot of
//               its PolicyUpdate, on the RPC's thread: the filter's worker
//               keeps filtering meanwhile. The rollout is the recipe's
//               (experiment::FinishQFilterRecipe): pi_safe from a state at
//               t = 0 in a fresh copy of the spec's double integrator, T_max
//               = its max_steps; a start outside the safe box (or in
//               X_unsafe) is a failed rollout of length 0, an unsafe step at
//               t = T counts as T - 1. Starts are uniform in the open safe
//               box. apply = true makes the result the filter's eps2.
//   GetStats    the run's counters.
//   Filter      one action through SafetyFilterService::FilterOne.
// Codes: INVALID_ARGUMENT naming the field, NOT_FOUND for an unknown run,
// FAILED_PRECONDITION for Q_FILTER calls before a critic arrived (and
// SetEps2 / SearchEps2 on a run that is not Q_FILTER), UNIMPLEMENTED for
// configurations not wired (safety_filter_config.h).
// Threads: gRPC's; mu_ guards the run map only and is never held while a
// service stops or a search runs (configure_mu_ serialises Configure calls,
// which stop a replaced filter; no callback takes it).
#pragma once

#include <map>
#include <memory>
#include <optional>
#include <string>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "grpcpp/grpcpp.h"
#include "libs/experiment/q_filter_recipe.h"
#include "libs/transport/bus.h"
#include "proto/cosafe/safetyfilter/v1/safetyfilter_service.grpc.pb.h"
#include "services/common/grpc_server.h"
#include "services/safety_filter/safety_filter_service.h"

namespace cosafe::services {

// The gRPC full name of the service (health status key).
inline constexpr char kSafetyFilterServiceName[] = "cosafe.safetyfilter.v1.SafetyFilter";

class SafetyFilterGrpcHost final : public cosafe::safetyfilter::v1::SafetyFilter::Service,
                                   public GrpcHost {
 public:
  // Serves on `listen` (host:port; port 0 = the OS picks); the runs' filters
  // live on `bus`, which must outlive the host.
  static absl::StatusOr<std::unique_ptr<SafetyFilterGrpcHost>> Start(transport::Bus* bus,
                                                                     const std::string& listen);
  ~SafetyFilterGrpcHost() override;

  int port() const override { return port_; }
  std::string Describe() const override;
  void Shutdown() override;

  grpc::Status Configure(grpc::ServerContext* context,
                         const cosafe::safetyfilter::v1::ConfigureRequest* request,
                         cosafe::safetyfilter::v1::ConfigureResponse* response) override;
  grpc::Status SetEps2(grpc::ServerContext* context,
                       const cosafe::safetyfilter::v1::SetEps2Request* request,
                       cosafe::safetyfilter::v1::SetEps2Response* response) override;
  grpc::Status SearchEps2(grpc::ServerContext* context,
                          const cosafe::safetyfilter::v1::SearchEps2Request* request,
                          cosafe::safetyfilter::v1::SearchEps2Response* response) override;
  grpc::Status GetStats(grpc::ServerContext* context,
                        const cosafe::safetyfilter::v1::GetStatsRequest* request,
                        cosafe::safetyfilter::v1::SafetyFilterStats* response) override;
  grpc::Status Filter(grpc::ServerContext* context,
                      const cosafe::safetyfilter::v1::FilterRequest* request,
                      cosafe::safetyfilter::v1::FilterResponse* response) override;
  // Stops filtering the run and forgets it; an unknown run is OK.
  grpc::Status Release(grpc::ServerContext* context,
                       const ::cosafe::safetyfilter::v1::ReleaseRequest* request,
                       ::cosafe::safetyfilter::v1::ReleaseResponse* response) override;

 private:
  // One configured run.
  struct Run {
    std::unique_ptr<SafetyFilterService> service;
    cosafe::experiment::v1::SafetyMode mode = cosafe::experiment::v1::SAFETY_MODE_NONE;
    std::optional<experiment::QFilterRecipeOptions> recipe;  // Q_FILTER
  };

  explicit SafetyFilterGrpcHost(transport::Bus* bus) : bus_(bus) {}
  absl::Status DoConfigure(const cosafe::safetyfilter::v1::ConfigureRequest& request,
                           cosafe::safetyfilter::v1::ConfigureResponse* response);
  absl::Status DoSetEps2(const cosafe::safetyfilter::v1::SetEps2Request& request,
                         cosafe::safetyfilter::v1::SetEps2Response* response);
  absl::Status DoSearchEps2(grpc::ServerContext* context,
                            const cosafe::safetyfilter::v1::SearchEps2Request& request,
                            cosafe::safetyfilter::v1::SearchEps2Response* response);
  absl::Status DoGetStats(const cosafe::safetyfilter::v1::GetStatsRequest& request,
                          cosafe::safetyfilter::v1::SafetyFilterStats* response);
  absl::Status DoFilter(const cosafe::safetyfilter::v1::FilterRequest& request,
                        cosafe::safetyfilter::v1::FilterResponse* response);
  // The run, or InvalidArgument (empty id) / NotFound.
  absl::StatusOr<std::shared_ptr<Run>> Find(absl::string_view field, const std::string& run_id);
  // A Q_FILTER run (FailedPrecondition otherwise).
  absl::StatusOr<std::shared_ptr<Run>> FindQFilter(absl::string_view field,
                                                   const std::string& run_id);

  transport::Bus* bus_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;
  std::string listen_;
  absl::Mutex configure_mu_;  // serialises Configure (held while a replaced filter stops)
  absl::Mutex mu_;
  std::map<std::string, std::shared_ptr<Run>> runs_ ABSL_GUARDED_BY(mu_);
  bool shut_down_ ABSL_GUARDED_BY(mu_) = false;
};

}  // namespace cosafe::services
