if(NOT TARGET cosafe::policy_server_service)
  return()
endif()
if(NOT TARGET cosafe::policy_server_grpc)
  # Without the gRPC host only the service test builds.
  cosafe_test(services_policy_server_policy_server_service_test
    SOURCES policy_server_service_test.cc
    DEPS cosafe::policy_server_service cosafe::rl cosafe::nn cosafe::sim cosafe::transport
         cosafe::core
    LABELS unit)
  return()
endif()
cosafe_test_dir(DEPS cosafe::policy_server_grpc cosafe::policy_server_service cosafe::service_grpc
  cosafe::grpc_proto cosafe::experiment cosafe::rl cosafe::nn cosafe::sim cosafe::transport
  cosafe::core gRPC::grpc++)

set(config_test services_policy_server_policy_server_config_test)
set(grpc_test services_policy_server_policy_server_grpc_test)
if(TARGET ${config_test})
  target_compile_definitions(${config_test} PRIVATE COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
if(TARGET ${grpc_test})
  target_compile_definitions(${grpc_test} PRIVATE COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
if(TARGET ${grpc_test} AND TARGET cosafe-policy-server)
  add_dependencies(${grpc_test} cosafe-policy-server)
  target_compile_definitions(${grpc_test} PRIVATE
    COSAFE_POLICY_SERVER_BIN="$<TARGET_FILE:cosafe-policy-server>")
endif()
