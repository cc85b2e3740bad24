# Warning flags for project code only (third-party headers are SYSTEM).
function(cosafe_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wshadow=local
    -Wnon-virtual-dtor -Wold-style-cast -Wcast-align -Wunused -Woverloaded-virtual
    -Wnull-dereference -Wdouble-promotion -Wformat=2 -Wimplicit-fallthrough)
  if(COSAFE_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()

# cosafe_library(NAME SOURCES ... DEPS ...): a static library cosafe_<NAME>
# with alias cosafe::<NAME>, include root at the repository top.
function(cosafe_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  add_library(cosafe_${name} STATIC ${ARG_SOURCES})
  add_library(cosafe::${name} ALIAS cosafe_${name})
  target_include_directories(cosafe_${name} PUBLIC ${PROJECT_SOURCE_DIR})
  target_link_libraries(cosafe_${name} PUBLIC ${ARG_DEPS})
  cosafe_warnings(cosafe_${name})
endfunction()
