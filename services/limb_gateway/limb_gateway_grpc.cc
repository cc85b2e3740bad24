#include "services/limb_gateway/limb_gateway_grpc.h"

#include <cmath>
#include <thread>

#include "absl/strings/str_cat.h"
#include "services/common/grpc_server.h"

namespace cosafe::services {
namespace {

namespace v1 = ::cosafe::limb::v1;
constexpr double kDegToRad = 0.017453292519943295;

v1::LifecycleState ToProto(LimbLifecycle s) { return static_cast<v1::LifecycleState>(static_cast<int>(s)); }

void FillDuty(const CoilDuty& d, v1::CoilDuties* out) {
  out->set_up(d[0]);
  out->set_down(d[1]);
  out->set_left(d[2]);
  out->set_right(d[3]);
}

void FillState(const LimbSample& s, const std::string& device, v1::LimbState* out) {
  out->set_device_id(device);
  out->set_timestamp_ns(s.timestamp_ns);
  out->set_wall_time_ms(s.wall_time_ms);
  out->set_device_time_ms(s.device_time_ms);
  out->set_sequence_number(s.sequence_number);
  out->set_theta_x(s.theta_x_deg * kDegToRad);
  out->set_theta_y(s.theta_y_deg * kDegToRad);
  out->set_theta_dot_x(s.rate_x_deg_s * kDegToRad);
  out->set_theta_dot_y(s.rate_y_deg_s * kDegToRad);
  FillDuty(s.duty, out->mutable_coil_duty());
  out->set_fault_flags(s.fault_flags);
}

}  // namespace

grpc::Status LimbGatewayGrpc::CheckDevice(const std::string& device_id) const {
  if (device_id.empty() || device_id == gateway_->options().device_id) return grpc::Status::OK;
  return grpc::Status(grpc::StatusCode::NOT_FOUND,
                      absl::StrCat("device_id \"", device_id, "\": this gateway serves \"",
                                   gateway_->options().device_id, "\""));
}

grpc::Status LimbGatewayGrpc::GetStatus(grpc::ServerContext*, const v1::GetStatusRequest* req,
                                        v1::LimbStatus* out) {
  if (grpc::Status s = CheckDevice(req->device_id()); !s.ok()) return s;
  const LimbGatewayStatus st = gateway_->status();
  const LimbGatewayOptions& o = gateway_->options();
  out->set_connected(st.connected);
  out->set_device_id(o.device_id);
  out->set_firmware_version(st.device.firmware_version);
  out->set_serial_port(o.serial.path);
  if (st.last_sample.has_value()) FillState(*st.last_sample, o.device_id, out->mutable_last_state());
  out->set_fault_flags(st.fault_flags);
  out->set_safe_state(st.safe_state);
  out->set_safe_state_latched(st.safe_state_latched);
  out->set_commands_received(st.commands_received);
  out->set_commands_applied(st.commands_applied);
  out->set_commands_intervened(st.commands_intervened);
  out->set_stale_commands(st.stale_commands);
  out->set_critic_version(st.has_critic ? 1 : 0);
  out->set_lifecycle(ToProto(st.lifecycle));
  out->set_eps2(st.eps2);
  out->set_critic_source(o.critic_source);
  out->set_frames_received(st.frames_received);
  out->set_frames_rejected(st.frames_rejected);
  out->set_reconnects(st.reconnects);
  out->set_sensor_samples(st.sensor_samples);
  out->set_latency_median_ns(static_cast<int64_t>(st.latency.p50_us * 1e3));
  out->set_latency_p99_ns(static_cast<int64_t>(st.latency.p99_us * 1e3));
  out->set_latency_samples(static_cast<int64_t>(st.latency.samples));
  out->set_device_fault_flags(st.device_fault_flags);
  FillDuty(st.device_duty, out->mutable_device_duty());
  return grpc::Status::OK;
}

grpc::Status LimbGatewayGrpc::SendCommand(grpc::ServerContext*, const v1::SendCommandRequest* req,
                                          v1::SendCommandResponse* out) {
  if (grpc::Status s = CheckDevice(req->device_id()); !s.ok()) return s;
  LimbCommandRequest r;
  switch (req->command_case()) {
    case v1::SendCommandRequest::kDiscreteAction: r.move = req->discrete_action(); break;
    case v1::SendCommandRequest::kCoilDuty:
      r.duty = {req->coil_duty().up(), req->coil_duty().down(), req->coil_duty().left(),
                req->coil_duty().right()};
      break;
    default:
      return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                          "SendCommandRequest.command: one of discrete_action or coil_duty is required");
  }
  if (req->run_id().size() > 256) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "SendCommandRequest.run_id: at most 256 bytes");
  }
  r.timeout_ms = req->timeout_ms();
  r.issued_timestamp_ns = req->issued_timestamp_ns();
  if (!gateway_->connected()) {
    return grpc::Status(grpc::StatusCode::UNAVAILABLE, "the serial link to the limb is down");
  }
  absl::StatusOr<LimbCommandResult> res = gateway_->SendCommand(r);
  if (!res.ok()) return ToGrpcStatus(res.status());
  out->set_accepted(res->accepted);
  out->set_filtered(res->decision.filtered);
  out->set_intervened(res->decision.intervened);
  if (res->decision.applied_move >= 0) {
    out->set_applied_discrete_action(res->decision.applied_move);
  } else {
    FillDuty(res->decision.applied, out->mutable_applied_coil_duty());
  }
  out->set_sequence_number(res->sequence_number);
  out->set_message(res->message);
  return grpc::Status::OK;
}

grpc::Status LimbGatewayGrpc::SetSafeState(grpc::ServerContext*, const v1::SetSafeStateRequest* req,
                                           v1::SetSafeStateResponse* out) {
  if (grpc::Status s = CheckDevice(req->device_id()); !s.ok()) return s;
  if (absl::Status s = gateway_->SetSafeState(req->latch(), req->release(), req->reason()); !s.ok()) {
    return ToGrpcStatus(s);
  }
  out->set_safe_state_latched(gateway_->status().safe_state_latched);
  return grpc::Status::OK;
}

grpc::Status LimbGatewayGrpc::StreamState(grpc::ServerContext* ctx, const v1::StreamStateRequest* req,
                                          grpc::ServerWriter<v1::LimbState>* writer) {
  if (grpc::Status s = CheckDevice(req->device_id()); !s.ok()) return s;
  const uint32_t decimation = req->has_decimation() ? req->decimation() : 1;
  if (decimation < 1 || decimation > 1000) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                        absl::StrCat("StreamStateRequest.decimation must be in 1..1000, got ", decimation));
  }
  uint64_t last = 0;
  while (!ctx->IsCancelled() && gateway_->lifecycle() != LimbLifecycle::kFinalized) {
    const std::optional<LimbSample> s = gateway_->last_sample();
    if (s.has_value() && s->sequence_number > last && s->sequence_number % decimation == 0) {
      last = s->sequence_number;
      v1::LimbState msg;
      FillState(*s, gateway_->options().device_id, &msg);
      msg.set_run_id(gateway_->options().run_id);
      if (!writer->Write(msg)) break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  return grpc::Status::OK;
}

grpc::Status LimbGatewayGrpc::Configure(grpc::ServerContext*, const v1::ConfigureRequest* req,
                                        v1::ConfigureResponse* out) {
  if (grpc::Status s = CheckDevice(req->device_id()); !s.ok()) return s;
  const std::optional<double> eps2 = req->has_eps2() ? std::optional<double>(req->eps2()) : std::nullopt;
  const std::optional<double> duty =
      req->has_max_duty() ? std::optional<double>(req->max_duty()) : std::nullopt;
  if (absl::Status s = gateway_->Configure(eps2, duty); !s.ok()) return ToGrpcStatus(s);
  const LimbGatewayStatus st = gateway_->status();
  out->set_lifecycle(ToProto(st.lifecycle));
  out->set_eps2(st.eps2);
  return grpc::Status::OK;
}

grpc::Status LimbGatewayGrpc::Activate(grpc::ServerContext*, const v1::ActivateRequest* req,
                                       v1::LifecycleResponse* out) {
  if (grpc::Status s = CheckDevice(req->device_id()); !s.ok()) return s;
  if (absl::Status s = gateway_->Activate(); !s.ok()) return ToGrpcStatus(s);
  out->set_lifecycle(ToProto(gateway_->lifecycle()));
  return grpc::Status::OK;
}

grpc::Status LimbGatewayGrpc::Deactivate(grpc::ServerContext*, const v1::DeactivateRequest* req,
                                         v1::LifecycleResponse* out) {
  if (grpc::Status s = CheckDevice(req->device_id()); !s.ok()) return s;
  if (absl::Status s = gateway_->Deactivate(req->reason()); !s.ok()) return ToGrpcStatus(s);
  out->set_lifecycle(ToProto(gateway_->lifecycle()));
  return grpc::Status::OK;
}

grpc::Status LimbGatewayGrpc::EmergencyStop(grpc::ServerContext*, const v1::EmergencyStopRequest* req,
                                            v1::LifecycleResponse* out) {
  if (grpc::Status s = CheckDevice(req->device_id()); !s.ok()) return s;
  gateway_->EmergencyStop(req->reason());
  out->set_lifecycle(ToProto(gateway_->lifecycle()));
  return grpc::Status::OK;
}

grpc::Status LimbGatewayGrpc::RunSequence(grpc::ServerContext*, const v1::RunSequenceRequest* req,
                                          v1::RunSequenceResponse* out) {
  if (grpc::Status s = CheckDevice(req->device_id()); !s.ok()) return s;
  LimbSequenceOptions o;
  o.sequence = req->sequence().empty() ? "diamond" : req->sequence();
  if (req->has_eps2()) o.eps2 = req->eps2();
  o.filtered = req->has_filtered() ? req->filtered() : true;
  o.run_name = req->run_name();
  absl::StatusOr<LimbSequenceResult> r = gateway_->RunSequence(o);
  if (!r.ok()) return ToGrpcStatus(r.status());
  out->set_run_id(r->run_id);
  out->set_decisions(r->decisions);
  out->set_interventions(r->interventions);
  out->set_max_theta_norm_deg(r->max_theta_norm_deg);
  out->set_first_unsafe_time_s(r->first_unsafe_time_s);
  out->set_duration_s(r->duration_s);
  out->set_completed(r->completed);
  out->set_message(r->message);
  out->set_eps2(r->eps2);
  out->set_filtered(r->filtered);
  return grpc::Status::OK;
}

}  // namespace cosafe::services
