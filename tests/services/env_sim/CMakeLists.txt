if(NOT TARGET cosafe::env_sim_service)
  return()
endif()
set(env_sim_test_deps cosafe::env_sim_service cosafe::sim cosafe::transport cosafe::core)
if(TARGET cosafe::env_sim_grpc)
  list(APPEND env_sim_test_deps cosafe::env_sim_grpc cosafe::grpc_proto cosafe::experiment)
endif()
cosafe_test_dir(DEPS ${env_sim_test_deps})

# The gRPC host test also runs cosafe-env-sim in --listen mode.
set(grpc_test services_env_sim_env_sim_grpc_test)
if(TARGET ${grpc_test} AND TARGET cosafe-env-sim)
  add_dependencies(${grpc_test} cosafe-env-sim)
  target_compile_definitions(${grpc_test} PRIVATE
    COSAFE_ENV_SIM_BIN="$<TARGET_FILE:cosafe-env-sim>")
endif()
