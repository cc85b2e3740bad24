if(NOT TARGET cosafe::remote_cluster OR NOT TARGET cosafe::env_sim_grpc
   OR NOT TARGET cosafe::policy_server_grpc OR NOT TARGET cosafe::safety_filter_grpc)
  return()
endif()
add_compile_definitions(COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
cosafe_test_dir(DEPS cosafe::remote_cluster cosafe::run_config_proto cosafe::env_sim_grpc
  cosafe::policy_server_grpc cosafe::safety_filter_grpc cosafe::experiment cosafe::transport
  cosafe::core gRPC::grpc++)
