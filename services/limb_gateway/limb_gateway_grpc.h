// The limb gateway's gRPC control plane (cosafe.limb.v1.LimbGateway,
// proto/cosafe/limb/v1/limb_service.proto) over one LimbGatewayService:
// status, configure, activate/deactivate, emergency stop, safe state, one
// command, the state stream and the nominal sequences. Only these handlers
// convert absl::Status to grpc::Status. A device_id other than the
// gateway's is NOT_FOUND.
#pragma once

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "grpcpp/grpcpp.h"
#include "proto/cosafe/limb/v1/limb_service.grpc.pb.h"
#include "services/limb_gateway/limb_gateway_service.h"

namespace cosafe::services {

inline constexpr char kLimbGatewayServiceName[] = "cosafe.limb.v1.LimbGateway";

class LimbGatewayGrpc final : public cosafe::limb::v1::LimbGateway::Service {
 public:
  // `gateway` (borrowed) must outlive the handler.
  explicit LimbGatewayGrpc(LimbGatewayService* gateway) : gateway_(gateway) {}

  grpc::Status GetStatus(grpc::ServerContext*, const cosafe::limb::v1::GetStatusRequest*,
                         cosafe::limb::v1::LimbStatus*) override;
  grpc::Status SendCommand(grpc::ServerContext*, const cosafe::limb::v1::SendCommandRequest*,
                           cosafe::limb::v1::SendCommandResponse*) override;
  grpc::Status SetSafeState(grpc::ServerContext*, const cosafe::limb::v1::SetSafeStateRequest*,
                            cosafe::limb::v1::SetSafeStateResponse*) override;
  grpc::Status StreamState(grpc::ServerContext*, const cosafe::limb::v1::StreamStateRequest*,
                           grpc::ServerWriter<cosafe::limb::v1::LimbState>*) override;
  grpc::Status Configure(grpc::ServerContext*, const cosafe::limb::v1::ConfigureRequest*,
                         cosafe::limb::v1::ConfigureResponse*) override;
  grpc::Status Activate(grpc::ServerContext*, const cosafe::limb::v1::ActivateRequest*,
                        cosafe::limb::v1::LifecycleResponse*) override;
  grpc::Status Deactivate(grpc::ServerContext*, const cosafe::limb::v1::DeactivateRequest*,
                          cosafe::limb::v1::LifecycleResponse*) override;
  grpc::Status EmergencyStop(grpc::ServerContext*, const cosafe::limb::v1::EmergencyStopRequest*,
                             cosafe::limb::v1::LifecycleResponse*) override;
  grpc::Status RunSequence(grpc::ServerContext*, const cosafe::limb::v1::RunSequenceRequest*,
                           cosafe::limb::v1::RunSequenceResponse*) override;

 private:
  // NOT_FOUND unless empty or the gateway's device.
  grpc::Status CheckDevice(const std::string& device_id) const;
  LimbGatewayService* gateway_;
};

}  // namespace cosafe::services
