# cosafe-loop-bench: the distributed loop's step latency (three processes
# over Fast DDS or Cyclone DDS) next to ddsperf ping/pong (loop_bench.h).
if(NOT (TARGET cosafe::transport_fastdds AND TARGET cosafe::transport_cyclonedds
        AND TARGET cosafe::service_spec AND TARGET cosafe-policy-server
        AND TARGET cosafe-safety-filter))
  return()
endif()
cosafe_library(loop_bench
  SOURCES loop_bench.cc
  DEPS cosafe::service_spec cosafe::transport_fastdds cosafe::transport_cyclonedds
       cosafe::transport cosafe::core absl::status absl::statusor absl::strings absl::time)
add_executable(cosafe-loop-bench main.cc)
target_link_libraries(cosafe-loop-bench PRIVATE cosafe::loop_bench CLI11::CLI11)
target_compile_definitions(cosafe-loop-bench PRIVATE
  COSAFE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  COSAFE_POLICY_SERVER_BIN="$<TARGET_FILE:cosafe-policy-server>"
  COSAFE_SAFETY_FILTER_BIN="$<TARGET_FILE:cosafe-safety-filter>")
add_dependencies(cosafe-loop-bench cosafe-policy-server cosafe-safety-filter)
cosafe_warnings(cosafe-loop-bench)
