// cosafe-bench entry point: states the build configuration (so a figure is
// never read without knowing whether -march=native was on), then runs the
// registered benchmarks.
#include <cstdio>

#include "benchmark/benchmark.h"

int main(int argc, char** argv) {
  benchmark::AddCustomContext("cosafe_build", COSAFE_BUILD_FLAGS);
  std::printf("cosafe-bench build: %s\n", COSAFE_BUILD_FLAGS);
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
