add_subdirectory(libs)
# tests/proto, tests/services, tests/clients, tests/system mirror the tree;
# tests/deploy checks deploy/ (compose file, local cluster launcher);
# tests/fuzz holds the libFuzzer targets (only with COSAFE_BUILD_FUZZERS,
# the fuzz preset).
foreach(dir proto services clients system deploy fuzz)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
# cosafe-loop-bench (bench/loop): tests/bench.
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/bench/CMakeLists.txt)
  add_subdirectory(bench)
endif()
