// Process-wide heap-allocation counter for tests that prove steady-state code
// allocates nothing.
//
// Include in exactly one translation unit of a test binary; it defines the
// global allocation functions (a second inclusion in the same binary is a
// multiple-definition link error).
//
//   #include "tests/support/alloc_counter.h"
//
//   TEST(FooTest, SteadyStateAllocatesNothing) {
//     if (!cosafe::testing::AllocationCountingAvailable()) {
//       GTEST_SKIP() << cosafe::testing::kAllocationCountingUnavailable;
//     }
//     Warm();  // sizes every buffer
//     EXPECT_EQ(cosafe::testing::CountAllocations([&] { Step(); }), 0);
//   }
//
// Two layers are counted, because Eigen takes matrix storage from malloc
// directly (its aligned allocator), not from operator new:
//  * the C allocator: malloc, calloc, realloc, aligned_alloc, memalign and
//    posix_memalign are interposed (glibc resolves them to the executable's
//    definitions, also for calls from shared libraries) and forwarded to
//    glibc's __libc_* entry points; free forwards to __libc_free;
//  * every replaceable global operator new / new[] (plain, nothrow, aligned
//    std::align_val_t, aligned nothrow) with the matching operator delete /
//    delete[] forms (plain, sized, aligned, sized aligned, nothrow). They take
//    memory from __libc_* directly, so one operator new is counted once.
//
// The count is process-wide (all threads), relaxed-atomic, and never reset:
// measure a difference (AllocationScope, CountAllocations). Frees are not
// counted.
//
// Under AddressSanitizer (which owns malloc and operator new) nothing is
// interposed, AllocationCountingAvailable() is false and AllocationCount()
// stays 0: allocation tests must GTEST_SKIP() then, or they would pass
// vacuously.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <utility>

#if defined(__SANITIZE_ADDRESS__)
#define COSAFE_ALLOC_COUNTER_ENABLED 0
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define COSAFE_ALLOC_COUNTER_ENABLED 0
#endif
#endif
#ifndef COSAFE_ALLOC_COUNTER_ENABLED
#define COSAFE_ALLOC_COUNTER_ENABLED 1
#endif

namespace cosafe::testing {

namespace alloc_counter_internal {
// Constant-initialised, so allocations made before main() are safe to count.
inline std::atomic<int64_t> g_allocations{0};
inline void Bump() noexcept { g_allocations.fetch_add(1, std::memory_order_relaxed); }
}  // namespace alloc_counter_internal

// Skip message for tests when counting is unavailable.
inline constexpr const char* kAllocationCountingUnavailable =
    "allocation counting is off under AddressSanitizer (it owns malloc)";

// True when the allocation functions are replaced (false under ASan).
constexpr bool AllocationCountingAvailable() { return COSAFE_ALLOC_COUNTER_ENABLED != 0; }

// Heap allocations made by the whole process so far (every malloc-family
// call and every operator new). Always 0 when counting is unavailable.
inline int64_t AllocationCount() {
  return alloc_counter_internal::g_allocations.load(std::memory_order_relaxed);
}

// RAII measurement: count() is the number of allocations since construction.
class AllocationScope {
 public:
  AllocationScope() : start_(AllocationCount()) {}
  AllocationScope(const AllocationScope&) = delete;
  AllocationScope& operator=(const AllocationScope&) = delete;
  int64_t count() const { return AllocationCount() - start_; }

 private:
  int64_t start_;
};

// The number of allocations made while running fn().
template <typename Fn>
int64_t CountAllocations(Fn&& fn) {
  const AllocationScope scope;
  std::forward<Fn>(fn)();
  return scope.count();
}

}  // namespace cosafe::testing

#if COSAFE_ALLOC_COUNTER_ENABLED

#include <cerrno>
#include <new>

extern "C" {
void* __libc_malloc(size_t) noexcept;
void* __libc_calloc(size_t, size_t) noexcept;
void* __libc_realloc(void*, size_t) noexcept;
void* __libc_memalign(size_t, size_t) noexcept;
void __libc_free(void*) noexcept;

void* malloc(size_t n) noexcept {
  cosafe::testing::alloc_counter_internal::Bump();
  return __libc_malloc(n);
}
void* calloc(size_t n, size_t m) noexcept {
  cosafe::testing::alloc_counter_internal::Bump();
  return __libc_calloc(n, m);
}
void* realloc(void* p, size_t n) noexcept {
  cosafe::testing::alloc_counter_internal::Bump();
  return __libc_realloc(p, n);
}
void* aligned_alloc(size_t a, size_t n) noexcept {
  cosafe::testing::alloc_counter_internal::Bump();
  return __libc_memalign(a, n);
}
void* memalign(size_t a, size_t n) noexcept {
  cosafe::testing::alloc_counter_internal::Bump();
  return __libc_memalign(a, n);
}
int posix_memalign(void** out, size_t a, size_t n) noexcept {
  cosafe::testing::alloc_counter_internal::Bump();
  if (a < sizeof(void*) || (a & (a - 1)) != 0) return EINVAL;
  void* p = __libc_memalign(a, n);
  if (p == nullptr) return ENOMEM;
  *out = p;
  return 0;
}
void free(void* p) noexcept { __libc_free(p); }
}  // extern "C"

namespace cosafe::testing::alloc_counter_internal {
inline void* New(std::size_t n) noexcept {
  Bump();
  return __libc_malloc(n == 0 ? 1 : n);
}
inline void* AlignedNew(std::size_t n, std::align_val_t a) noexcept {
  Bump();
  return __libc_memalign(static_cast<std::size_t>(a), n == 0 ? 1 : n);
}
}  // namespace cosafe::testing::alloc_counter_internal

void* operator new(std::size_t n) {
  if (void* p = cosafe::testing::alloc_counter_internal::New(n)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) {
  if (void* p = cosafe::testing::alloc_counter_internal::New(n)) return p;
  throw std::bad_alloc();
}
void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  return cosafe::testing::alloc_counter_internal::New(n);
}
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept {
  return cosafe::testing::alloc_counter_internal::New(n);
}
void* operator new(std::size_t n, std::align_val_t a) {
  if (void* p = cosafe::testing::alloc_counter_internal::AlignedNew(n, a)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n, std::align_val_t a) {
  if (void* p = cosafe::testing::alloc_counter_internal::AlignedNew(n, a)) return p;
  throw std::bad_alloc();
}
void* operator new(std::size_t n, std::align_val_t a, const std::nothrow_t&) noexcept {
  return cosafe::testing::alloc_counter_internal::AlignedNew(n, a);
}
void* operator new[](std::size_t n, std::align_val_t a, const std::nothrow_t&) noexcept {
  return cosafe::testing::alloc_counter_internal::AlignedNew(n, a);
}

void operator delete(void* p) noexcept { __libc_free(p); }
void operator delete[](void* p) noexcept { __libc_free(p); }
void operator delete(void* p, std::size_t) noexcept { __libc_free(p); }
void operator delete[](void* p, std::size_t) noexcept { __libc_free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { __libc_free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { __libc_free(p); }
void operator delete(void* p, std::align_val_t) noexcept { __libc_free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { __libc_free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { __libc_free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { __libc_free(p); }
void operator delete(void* p, std::align_val_t, const std::nothrow_t&) noexcept { __libc_free(p); }
void operator delete[](void* p, std::align_val_t, const std::nothrow_t&) noexcept { __libc_free(p); }

#endif  // COSAFE_ALLOC_COUNTER_ENABLED
