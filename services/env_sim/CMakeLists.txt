cosafe_library(env_sim_service
  SOURCES env_sim_service.cc
  DEPS cosafe::service_common cosafe::sim cosafe::transport cosafe::core)

# cosafe::env_sim_grpc: the gRPC control plane of the --listen host mode
# (cosafe.envsim.v1.EnvSim) and EnvSimConfig -> EnvSimOptions.
if(TARGET cosafe::service_grpc AND TARGET cosafe::service_spec)
  cosafe_library(env_sim_grpc
    SOURCES env_sim_config.cc env_sim_grpc.cc
    DEPS cosafe::env_sim_service cosafe::service_grpc cosafe::service_spec cosafe::grpc_proto
         cosafe::experiment cosafe::sim cosafe::transport cosafe::core gRPC::grpc++
         absl::status absl::statusor absl::strings absl::time)
endif()

if(TARGET cosafe::env_sim_grpc)
  add_executable(cosafe-env-sim main.cc)
  target_link_libraries(cosafe-env-sim PRIVATE cosafe::env_sim_grpc cosafe::env_sim_service
                                               cosafe::service_spec)
  cosafe_warnings(cosafe-env-sim)
endif()
