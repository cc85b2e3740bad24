# cosafe-bench: the Google Benchmark suite. Every *_bench.cc here joins it.
file(GLOB COSAFE_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cc)
add_executable(cosafe-bench ${COSAFE_BENCH_SOURCES} bench_main.cc)
target_link_libraries(cosafe-bench PRIVATE cosafe::sim cosafe::safety cosafe::metrics cosafe::core
  benchmark::benchmark)
target_compile_definitions(cosafe-bench PRIVATE
  COSAFE_BUILD_FLAGS="$<IF:$<BOOL:${COSAFE_NATIVE}>,-march=native,portable> ${CMAKE_BUILD_TYPE}")
cosafe_warnings(cosafe-bench)
if(TARGET cosafe::nn)
  target_link_libraries(cosafe-bench PRIVATE cosafe::nn)
endif()
if(TARGET cosafe::rl)
  target_link_libraries(cosafe-bench PRIVATE cosafe::rl)
endif()
if(TARGET cosafe::store)
  target_link_libraries(cosafe-bench PRIVATE cosafe::store)
endif()
if(TARGET cosafe::transport)
  target_link_libraries(cosafe-bench PRIVATE cosafe::transport)
endif()
# BM_InprocRoundTrip (service_bench.cc) runs the policy-server and
# safety-filter services; without them the file compiles to nothing.
if(TARGET cosafe::policy_server_service AND TARGET cosafe::safety_filter_service
   AND TARGET cosafe::experiment)
  target_link_libraries(cosafe-bench PRIVATE cosafe::policy_server_service
    cosafe::safety_filter_service cosafe::experiment)
  target_compile_definitions(cosafe-bench PRIVATE COSAFE_BENCH_SERVICES=1)
endif()
add_subdirectory(loop)
add_subdirectory(limb)
