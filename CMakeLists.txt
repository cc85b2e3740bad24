cmake_minimum_required(VERSION 3.25)
project(cosafe VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(COSAFE_NATIVE "Compile with -march=native (off for portable images)" ON)
option(COSAFE_WERROR "Treat warnings in project code as errors" ON)
option(COSAFE_SANITIZE "Build with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(COSAFE_BUILD_BENCH "Build the Google Benchmark suite (cosafe-bench)" ON)

include(cmake/CosafeWarnings.cmake)
include(cmake/CosafeTesting.cmake)

find_package(absl REQUIRED)
find_package(spdlog REQUIRED)
find_package(fmt REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(CLI11 QUIET)

if(COSAFE_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
if(COSAFE_NATIVE)
  add_compile_options(-march=native)
endif()

add_subdirectory(libs)
add_subdirectory(apps)

include(CTest)
if(BUILD_TESTING)
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()

if(COSAFE_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()
