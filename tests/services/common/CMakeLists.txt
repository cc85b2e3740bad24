# grpc_security_test: only the gRPC plumbing (security/CMakeLists.txt).
add_subdirectory(security)

foreach(dep service_common env_sim_service policy_server_service safety_filter_service experiment)
  if(NOT TARGET cosafe::${dep})
    return()
  endif()
endforeach()
cosafe_test_dir(DEPS cosafe::service_common cosafe::env_sim_service cosafe::policy_server_service
  cosafe::safety_filter_service cosafe::experiment cosafe::rl cosafe::nn cosafe::sim
  cosafe::transport cosafe::core)

# The binaries test runs the three service executables.
set(binaries_test services_common_service_binaries_test)
if(TARGET ${binaries_test} AND TARGET cosafe-env-sim AND TARGET cosafe-policy-server
   AND TARGET cosafe-safety-filter)
  add_dependencies(${binaries_test} cosafe-env-sim cosafe-policy-server cosafe-safety-filter)
  target_compile_definitions(${binaries_test} PRIVATE
    COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    COSAFE_ENV_SIM_BIN="$<TARGET_FILE:cosafe-env-sim>"
    COSAFE_POLICY_SERVER_BIN="$<TARGET_FILE:cosafe-policy-server>"
    COSAFE_SAFETY_FILTER_BIN="$<TARGET_FILE:cosafe-safety-filter>")
elseif(TARGET ${binaries_test})
  target_compile_definitions(${binaries_test} PRIVATE COSAFE_NO_SERVICE_BINARIES=1)
endif()
