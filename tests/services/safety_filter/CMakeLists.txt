if(NOT TARGET cosafe::safety_filter_service)
  return()
endif()
set(grpc_deps)
if(TARGET cosafe::safety_filter_grpc)
  set(grpc_deps cosafe::safety_filter_grpc cosafe::experiment cosafe::rl cosafe::nn
      cosafe::grpc_proto gRPC::grpc++)
endif()
cosafe_test_dir(DEPS cosafe::safety_filter_service cosafe::safety cosafe::sim cosafe::transport
  cosafe::core ${grpc_deps})

# The gRPC host test (needs cosafe::safety_filter_grpc) also runs the binary
# in --listen mode and reads examples/quickstart.yaml.
set(grpc_test services_safety_filter_safety_filter_grpc_test)
if(TARGET ${grpc_test})
  target_compile_definitions(${grpc_test} PRIVATE COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  if(TARGET cosafe-safety-filter)
    add_dependencies(${grpc_test} cosafe-safety-filter)
    target_compile_definitions(${grpc_test} PRIVATE
      COSAFE_SAFETY_FILTER_BIN="$<TARGET_FILE:cosafe-safety-filter>")
  endif()
endif()
