# cosafe::service_common: the Service interface, the PolicyUpdate loader and
# the binaries' shared main (flags, bus, signals).
find_package(Threads REQUIRED)
cosafe_library(service_common
  SOURCES service.cc service_main.cc policy_loader.cc
  DEPS cosafe::transport cosafe::core CLI11::CLI11 Threads::Threads
       absl::status absl::statusor absl::strings absl::time)
# The binaries' --transport fastdds|cyclonedds (registered in RunServiceMain).
if(TARGET cosafe::transport_fastdds)
  target_link_libraries(cosafe_service_common PUBLIC cosafe::transport_fastdds)
  target_compile_definitions(cosafe_service_common PRIVATE COSAFE_HAVE_FASTDDS)
endif()
if(TARGET cosafe::transport_cyclonedds)
  target_link_libraries(cosafe_service_common PUBLIC cosafe::transport_cyclonedds)
  target_compile_definitions(cosafe_service_common PRIVATE COSAFE_HAVE_CYCLONEDDS)
endif()

# cosafe::service_spec: what the binaries build from an experiment file
# (environment factory, Q-filter recipe factories).
if(TARGET cosafe::experiment)
  cosafe_library(service_spec
    SOURCES spec_flags.cc
    DEPS cosafe::service_common cosafe::experiment cosafe::sim cosafe::core)
endif()

# cosafe::service_grpc: gRPC server/client plumbing and the binaries' --listen
# host mode (grpc_server.h).
if(TARGET cosafe::grpc_proto)
  cosafe_library(service_grpc
    SOURCES grpc_server.cc grpc_security.cc
    DEPS cosafe::service_common gRPC::grpc++ gRPC::grpc++_reflection absl::status absl::statusor
         absl::strings absl::synchronization)
endif()

# cosafe-health: grpc.health.v1 probe for container health checks and the
# local cluster launcher (deploy/); raw bytes, Debian ships no health.proto.
# --tls-ca etc. through grpc_security.h (cosafe::service_grpc).
if(TARGET cosafe::service_grpc)
  add_executable(cosafe-health health_probe_main.cc)
  target_link_libraries(cosafe-health PRIVATE cosafe::service_grpc gRPC::grpc++ CLI11::CLI11)
  cosafe_warnings(cosafe-health)
endif()
