// Assertions for invariants that, if broken, mean a bug in cosafe itself
// (never for bad user input: that gets an absl::Status).
//
// COSAFE_CHECK(cond, fmt, args...) is always on; COSAFE_DCHECK is compiled
// out under NDEBUG. A failed check logs the condition, file and line through
// the logging facade and aborts.
#pragma once

#include <string>

#include "fmt/format.h"

namespace cosafe::core {

[[noreturn]] void CheckFailed(const char* condition, const char* file, int line,
                              const std::string& message);

}  // namespace cosafe::core

#define COSAFE_CHECK(cond, ...)                                                              \
  do {                                                                                       \
    if (!(cond)) [[unlikely]] {                                                              \
      ::cosafe::core::CheckFailed(#cond, __FILE__, __LINE__, ::fmt::format("" __VA_ARGS__)); \
    }                                                                                        \
  } while (false)

#ifdef NDEBUG
#define COSAFE_DCHECK(cond, ...) \
  do {                           \
    (void)sizeof(!(cond));       \
  } while (false)
#else
#define COSAFE_DCHECK(cond, ...) COSAFE_CHECK(cond, __VA_ARGS__)
#endif
