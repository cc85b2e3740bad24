// Known bugs the fuzz targets step over (each recorded as a reproducer
// tests/fuzz/corpus/<target>/crash-*): by default a target avoids or counts
// the input that triggers one, so that a run explores everything else;
// with COSAFE_FUZZ_STRICT=1 in the environment it lets the bug happen (the
// fuzz_<target>_crash-* tests set it, and fail until the bug is fixed).
#pragma once

#include <cstdlib>
#include <cstring>

namespace cosafe::fuzz {

inline bool Strict() {
  const char* v = std::getenv("COSAFE_FUZZ_STRICT");
  return v != nullptr && std::strcmp(v, "1") == 0;
}

}  // namespace cosafe::fuzz
