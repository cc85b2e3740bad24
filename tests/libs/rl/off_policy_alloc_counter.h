// Heap-allocation counter for the off-policy allocation tests. Include in
// exactly one translation unit of a test binary (it defines the global
// allocation functions).
//
// Two layers are counted, because Eigen takes matrix storage from malloc
// directly (aligned malloc), not from operator new:
//  * global operator new / new[] (replaced here), and
//  * the C allocator: malloc, calloc, realloc, aligned_alloc, memalign,
//    posix_memalign are interposed (glibc resolves them to the executable's
//    definitions) and forwarded to glibc's __libc_* entry points.
#pragma once

#include <atomic>
#include <cerrno>
#include <cstddef>
#include <cstdint>
#include <new>

#pragma GCC diagnostic ignored "-Wmismatched-new-delete"

extern "C" {
void* __libc_malloc(size_t) noexcept;
void* __libc_calloc(size_t, size_t) noexcept;
void* __libc_realloc(void*, size_t) noexcept;
void* __libc_memalign(size_t, size_t) noexcept;
void __libc_free(void*) noexcept;
}

namespace offp_alloc {
inline std::atomic<int64_t> count{0};
inline int64_t Count() { return count.load(std::memory_order_relaxed); }
inline void Bump() { count.fetch_add(1, std::memory_order_relaxed); }
}  // namespace offp_alloc

extern "C" {
void* malloc(size_t n) noexcept {
  offp_alloc::Bump();
  return __libc_malloc(n);
}
void* calloc(size_t n, size_t m) noexcept {
  offp_alloc::Bump();
  return __libc_calloc(n, m);
}
void* realloc(void* p, size_t n) noexcept {
  offp_alloc::Bump();
  return __libc_realloc(p, n);
}
void* aligned_alloc(size_t a, size_t n) noexcept {
  offp_alloc::Bump();
  return __libc_memalign(a, n);
}
void* memalign(size_t a, size_t n) noexcept {
  offp_alloc::Bump();
  return __libc_memalign(a, n);
}
int posix_memalign(void** out, size_t a, size_t n) noexcept {
  offp_alloc::Bump();
  void* p = __libc_memalign(a, n);
  if (p == nullptr) return ENOMEM;
  *out = p;
  return 0;
}
void free(void* p) noexcept { __libc_free(p); }
}

// operator new counts once (it does not go through the interposed malloc).
void* operator new(size_t n) {
  offp_alloc::Bump();
  if (void* p = __libc_malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
void* operator new[](size_t n) {
  offp_alloc::Bump();
  if (void* p = __libc_malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { __libc_free(p); }
void operator delete[](void* p) noexcept { __libc_free(p); }
void operator delete(void* p, size_t) noexcept { __libc_free(p); }
void operator delete[](void* p, size_t) noexcept { __libc_free(p); }
