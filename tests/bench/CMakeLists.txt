# cosafe-loop-bench (bench/loop): its parsers (unit) and the bench end to
# end for both vendors (system, inside netns-run). bench/ is configured
# after tests/, so the bench's targets are only named here (resolved at
# generate time); the condition mirrors bench/loop/CMakeLists.txt.
if(NOT (COSAFE_BUILD_BENCH AND TARGET cosafe::transport_fastdds
        AND TARGET cosafe::transport_cyclonedds AND TARGET cosafe::service_spec
        AND TARGET cosafe-policy-server AND TARGET cosafe-safety-filter))
  return()
endif()
cosafe_test(bench_loop_bench_test
  SOURCES loop_bench_test.cc
  DEPS cosafe::loop_bench cosafe::core
  LABELS unit)
target_compile_definitions(bench_loop_bench_test PRIVATE
  COSAFE_LOOP_BENCH="$<TARGET_FILE:cosafe-loop-bench>")
add_dependencies(bench_loop_bench_test cosafe-loop-bench)
cosafe_test(bench_loop_bench_system_test
  SOURCES loop_bench_system_test.cc
  DEPS cosafe::core
  LABELS system NETNS TIMEOUT 300)
target_compile_definitions(bench_loop_bench_system_test PRIVATE
  COSAFE_LOOP_BENCH="$<TARGET_FILE:cosafe-loop-bench>")
add_dependencies(bench_loop_bench_system_test cosafe-loop-bench)

# cosafe-limb-latency-bench (bench/limb): sensor-to-command latency through
# the limb gateway over DDS, both vendors (system, inside netns-run).
if(TARGET cosafe::limb_gateway_service AND TARGET cosafe::limb_emulator AND TARGET cosafe::experiment)
  cosafe_test(bench_limb_latency_bench_system_test
    SOURCES limb_latency_bench_system_test.cc
    DEPS cosafe::core
    LABELS system NETNS TIMEOUT 120)
  target_compile_definitions(bench_limb_latency_bench_system_test PRIVATE
    COSAFE_LIMB_LATENCY_BENCH="$<TARGET_FILE:cosafe-limb-latency-bench>")
  add_dependencies(bench_limb_latency_bench_system_test cosafe-limb-latency-bench)
endif()
