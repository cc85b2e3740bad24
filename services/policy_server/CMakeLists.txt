cosafe_library(policy_server_service
  SOURCES policy_server_service.cc
  DEPS cosafe::service_common cosafe::rl cosafe::nn cosafe::sim cosafe::transport cosafe::core)

# cosafe::policy_server_grpc: the --listen host (cosafe.policy.v1.PolicyServer).
if(TARGET cosafe::service_grpc AND TARGET cosafe::experiment)
  cosafe_library(policy_server_grpc
    SOURCES policy_server_config.cc policy_server_grpc.cc
    DEPS cosafe::policy_server_service cosafe::service_grpc cosafe::grpc_proto cosafe::experiment
         cosafe::sim cosafe::transport cosafe::core gRPC::grpc++ absl::status absl::statusor
         absl::strings absl::synchronization)
endif()

if(TARGET cosafe::service_spec)
  add_executable(cosafe-policy-server main.cc)
  target_link_libraries(cosafe-policy-server PRIVATE cosafe::policy_server_service
    cosafe::service_spec)
  if(TARGET cosafe::policy_server_grpc)
    target_link_libraries(cosafe-policy-server PRIVATE cosafe::policy_server_grpc)
    target_compile_definitions(cosafe-policy-server PRIVATE COSAFE_HAVE_POLICY_SERVER_GRPC)
  endif()
  cosafe_warnings(cosafe-policy-server)
endif()
