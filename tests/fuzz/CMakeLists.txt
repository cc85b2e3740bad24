# libFuzzer targets (the "fuzz" preset: clang, ASan + UBSan, coverage
# instrumentation everywhere): the experiment-file parser, the checkpoint
# loader and the two DDS vendors' received-sample conversion. The limb
# serial protocol has its own (tests/libs/limb_protocol).
#
# Each fuzzer <name> is the executable cosafe_fuzz_<name> and the CTest test
# fuzz_<name> (label fuzz): 20 s of fuzzing on a working copy of
# tests/fuzz/corpus/<name>/ (made at configure time; new inputs are added
# there, in the build tree) plus read-only seed directories: examples/ for
# the spec parser, seeds written at build time by cosafe_fuzz_seed_writer
# for the others. Crash artifacts go to <build>/tests/fuzz/artifacts/<name>/.
# A checked-in reproducer tests/fuzz/corpus/<name>/crash-* is left out of the
# working copy and becomes its own test fuzz_<name>_<file> (label
# fuzz_repro), which fails until the bug it records is fixed.
# Build everything here with the target cosafe_fuzzers (make fuzz).
option(COSAFE_BUILD_FUZZERS "Build the libFuzzer targets of tests/fuzz (clang; the fuzz preset)" OFF)
if(NOT COSAFE_BUILD_FUZZERS)
  return()
endif()
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "COSAFE_BUILD_FUZZERS needs clang++ (libFuzzer): use the fuzz preset")
endif()

set(COSAFE_FUZZ_TIME 20 CACHE STRING "Seconds each fuzz_<name> test fuzzes for")

# Clang compatibility stopgap: headers of libs/experiment declare
# `namespace v1 = ::cosafe::experiment::v1;` inside cosafe::experiment,
# where v1 already names that namespace; GCC accepts the redundant alias,
# clang rejects it ("redefinition of 'v1'"). Until the line is removed from
# the headers, the fuzz build compiles against copies without it (in the
# build tree, searched before the source tree). A header without the line
# gets no copy, so the stopgap disappears by itself once they are fixed.
set(compat_dir ${CMAKE_CURRENT_BINARY_DIR}/clang_compat)
file(GLOB experiment_headers CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/libs/experiment/*.h)
set(compat_headers)
foreach(header ${experiment_headers})
  get_filename_component(file ${header} NAME)
  set(copy ${compat_dir}/libs/experiment/${file})
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${header})
  file(READ ${header} text)
  string(REPLACE "namespace v1 = ::cosafe::experiment::v1;\n" "" patched "${text}")
  if(patched STREQUAL text)
    file(REMOVE ${copy})
  else()
    file(WRITE ${copy} "${patched}")
    list(APPEND compat_headers ${file})
  endif()
endforeach()
if(compat_headers)
  message(STATUS "fuzz: clang-compatible copies of libs/experiment/{${compat_headers}}")
  target_include_directories(cosafe_experiment BEFORE PUBLIC ${compat_dir})
endif()

# (No include directories of its own: the source tree comes from
# cosafe::experiment, after the clang_compat copies.)
add_library(cosafe_fuzz_support STATIC fuzz_support.cc)
target_link_libraries(cosafe_fuzz_support PUBLIC cosafe::experiment cosafe::rl cosafe::nn cosafe::core)
cosafe_warnings(cosafe_fuzz_support)
# Linked as an object into every executable that links libs/rl (see the
# file's comment).
add_library(cosafe_fuzz_clang_compat OBJECT clang_compat_polyak.cc)
target_link_libraries(cosafe_fuzz_clang_compat PRIVATE cosafe::nn)
set(compat_objects $<TARGET_OBJECTS:cosafe_fuzz_clang_compat>)

add_custom_target(cosafe_fuzzers)

# cosafe_fuzzer(NAME [RL] SOURCES ... DEPS ... SEEDS dir...); RL: links
# libs/rl (gets the clang compatibility object).
function(cosafe_fuzzer name)
  cmake_parse_arguments(ARG "RL" "" "SOURCES;DEPS;SEEDS" ${ARGN})
  set(bin cosafe_fuzz_${name})
  if(ARG_RL)
    list(APPEND ARG_SOURCES ${compat_objects})
  endif()
  add_executable(${bin} ${ARG_SOURCES})
  target_link_libraries(${bin} PRIVATE ${ARG_DEPS})
  target_link_options(${bin} PRIVATE -fsanitize=fuzzer)
  cosafe_warnings(${bin})
  add_dependencies(cosafe_fuzzers ${bin})

  set(checked_in ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
  set(work ${CMAKE_CURRENT_BINARY_DIR}/corpus/${name})
  set(artifacts ${CMAKE_CURRENT_BINARY_DIR}/artifacts/${name}/)
  file(MAKE_DIRECTORY ${work} ${artifacts})
  file(GLOB seeds LIST_DIRECTORIES false CONFIGURE_DEPENDS ${checked_in}/*)
  set(crashes)
  foreach(seed ${seeds})
    get_filename_component(file ${seed} NAME)
    if(file MATCHES "^crash-")
      list(APPEND crashes ${seed})
    else()
      file(COPY ${seed} DESTINATION ${work})
    endif()
  endforeach()

  set(env "UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1")
  add_test(NAME fuzz_${name}
    COMMAND ${bin} -max_total_time=${COSAFE_FUZZ_TIME} -timeout=10 -print_final_stats=1
            -artifact_prefix=${artifacts} ${work} ${ARG_SEEDS}
    WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
  set_tests_properties(fuzz_${name} PROPERTIES LABELS fuzz TIMEOUT 180 ENVIRONMENT "${env}")
  foreach(crash ${crashes})
    get_filename_component(file ${crash} NAME)
    add_test(NAME fuzz_${name}_${file} COMMAND ${bin} ${crash}
             WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
    set_tests_properties(fuzz_${name}_${file} PROPERTIES LABELS fuzz_repro TIMEOUT 60
                         ENVIRONMENT "${env};COSAFE_FUZZ_STRICT=1")
  endforeach()
endfunction()

# Seeds that depend on the current formats, written at build time.
set(generated_seeds ${CMAKE_CURRENT_BINARY_DIR}/seeds)
set(have_fastdds FALSE)
if(TARGET cosafe::transport_fastdds)
  set(have_fastdds TRUE)
endif()
if(have_fastdds)
  add_executable(cosafe_fuzz_seed_writer fuzz_seed_writer.cc ${compat_objects})
  target_link_libraries(cosafe_fuzz_seed_writer PRIVATE cosafe_fuzz_support cosafe::transport_fastdds)
  cosafe_warnings(cosafe_fuzz_seed_writer)
  add_custom_command(OUTPUT ${generated_seeds}/stamp
    COMMAND ${CMAKE_COMMAND} -E rm -rf ${generated_seeds}/checkpoint ${generated_seeds}/dds_sample
    COMMAND cosafe_fuzz_seed_writer ${generated_seeds}
    COMMAND ${CMAKE_COMMAND} -E touch ${generated_seeds}/stamp
    DEPENDS cosafe_fuzz_seed_writer
    COMMENT "Writing the generated fuzz seeds"
    VERBATIM)
  add_custom_target(cosafe_fuzz_seeds DEPENDS ${generated_seeds}/stamp)
  add_dependencies(cosafe_fuzzers cosafe_fuzz_seeds)
  set(checkpoint_seeds ${generated_seeds}/checkpoint)
  set(sample_seeds ${generated_seeds}/dds_sample)
endif()

cosafe_fuzzer(spec_yaml RL SOURCES spec_yaml_fuzz.cc DEPS cosafe::experiment
              SEEDS ${PROJECT_SOURCE_DIR}/examples)
cosafe_fuzzer(checkpoint RL SOURCES checkpoint_fuzz.cc DEPS cosafe_fuzz_support
              SEEDS ${checkpoint_seeds})
if(have_fastdds)
  cosafe_fuzzer(fastdds_sample SOURCES fastdds_sample_fuzz.cc
                DEPS cosafe::transport_fastdds SEEDS ${sample_seeds})
endif()
if(TARGET cosafe::transport_cyclonedds)
  cosafe_fuzzer(cyclonedds_sample SOURCES cyclonedds_sample_fuzz.cc
                DEPS cosafe::transport_cyclonedds SEEDS ${sample_seeds})
endif()
