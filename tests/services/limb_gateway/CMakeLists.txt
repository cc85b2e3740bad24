# The limb gateway: its pure control logic and serial port (unit), and the
# service against the firmware emulator on a pty (integration, real time).
if(NOT TARGET cosafe::limb_gateway_service)
  return()
endif()
set(limb_deps cosafe::limb_gateway_service cosafe::safety cosafe::sim cosafe::core)
if(TARGET cosafe::limb_emulator AND TARGET cosafe::metrics_store_service)
  list(APPEND limb_deps cosafe::limb_emulator cosafe::metrics_store_service cosafe::store)
endif()
if(TARGET cosafe::limb_gateway_grpc)
  list(APPEND limb_deps cosafe::limb_gateway_grpc cosafe::service_grpc cosafe::grpc_proto gRPC::grpc++)
endif()
cosafe_test_dir(DEPS ${limb_deps})
