cosafe_test_dir(DEPS cosafe::limb_protocol)

# libFuzzer target (needs clang with compiler-rt): the decoder, parser and
# COBS on arbitrary bytes under ASan + UBSan. The checked-in seeds are
# valid frames (fuzz_corpus/); new inputs go to the build tree's corpus.
find_program(COSAFE_CLANG clang)
if(NOT COSAFE_CLANG)
  message(WARNING "clang not found: skipping the limb protocol fuzzer")
  return()
endif()
set(fuzz_bin ${CMAKE_CURRENT_BINARY_DIR}/limb_protocol_fuzz)
set(fuzz_sources ${CMAKE_CURRENT_SOURCE_DIR}/limb_protocol_fuzz.c
                 ${PROJECT_SOURCE_DIR}/libs/limb_protocol/limb_protocol.c)
add_custom_command(OUTPUT ${fuzz_bin}
  COMMAND ${COSAFE_CLANG} -g -O1 -std=c99 -Wall -Wextra
          -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined
          -I${PROJECT_SOURCE_DIR} ${fuzz_sources} -o ${fuzz_bin}
  DEPENDS ${fuzz_sources} ${PROJECT_SOURCE_DIR}/libs/limb_protocol/limb_protocol.h
  COMMENT "Building the limb protocol fuzzer (clang, libFuzzer)"
  VERBATIM)
add_custom_target(cosafe_limb_protocol_fuzz ALL DEPENDS ${fuzz_bin})
set(fuzz_corpus ${CMAKE_CURRENT_BINARY_DIR}/fuzz_corpus)
file(MAKE_DIRECTORY ${fuzz_corpus})
add_test(NAME libs_limb_protocol_frame_fuzz
  COMMAND ${fuzz_bin} -max_total_time=20 -timeout=5 -seed=1 -print_final_stats=1
          ${fuzz_corpus} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_corpus)
set_tests_properties(libs_limb_protocol_frame_fuzz PROPERTIES LABELS unit TIMEOUT 120)
