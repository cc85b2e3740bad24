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
