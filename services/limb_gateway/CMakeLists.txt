# limb-gateway: the soft limb's serial link behind the Q-learning safety
# filter (limb_gateway_service.h), its gRPC control plane and the binary
# cosafe-limb-gateway.
if(NOT TARGET cosafe::limb_protocol OR NOT TARGET cosafe::service_common)
  message(STATUS "services: limb_gateway needs cosafe::limb_protocol and service_common; skipped")
  return()
endif()
cosafe_library(limb_gateway_service
  SOURCES serial_port.cc limb_gateway_service.cc
  DEPS cosafe::limb_protocol cosafe::service_common cosafe::safety cosafe::sim cosafe::transport
       cosafe::store cosafe::core Eigen3::Eigen absl::status absl::statusor absl::strings
       absl::time)

if(TARGET cosafe::service_grpc AND TARGET cosafe::metrics_store_grpc AND TARGET cosafe::metrics_reader)
  cosafe_library(limb_gateway_grpc
    SOURCES limb_gateway_grpc.cc limb_critic.cc
    DEPS cosafe::limb_gateway_service cosafe::service_grpc cosafe::grpc_proto cosafe::experiment
         cosafe::metrics_reader cosafe::store cosafe::core gRPC::grpc++)
  find_package(CLI11 REQUIRED)
  add_executable(cosafe-limb-gateway main.cc)
  target_link_libraries(cosafe-limb-gateway PRIVATE cosafe::limb_gateway_grpc
    cosafe::metrics_store_grpc cosafe::metrics_store_service cosafe::service_common CLI11::CLI11)
  cosafe_warnings(cosafe-limb-gateway)
endif()
