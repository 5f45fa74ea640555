#include "tests/drivers/allocation_counter.h"

#include <cstdlib>
#include <new>

namespace {
thread_local bool g_armed = false;
thread_local std::size_t g_allocations = 0;
}  // namespace

namespace sweepbench::drivers::testing {

void arm_allocation_counter(bool armed) noexcept {
  if (armed) g_allocations = 0;
  g_armed = armed;
}

std::size_t allocations_counted() noexcept {
  return g_allocations;
}

}  // namespace sweepbench::drivers::testing

// Replacing the global operators is the only portable way to see every allocation; they live
// in their own file so no caller is compiled seeing both new and the free() behind delete.
#if !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)
#if !defined(__has_feature)
#define SWEEPBENCH_REPLACE_NEW 1
#elif !__has_feature(address_sanitizer) && !__has_feature(thread_sanitizer)
#define SWEEPBENCH_REPLACE_NEW 1
#endif
#endif

#ifdef SWEEPBENCH_REPLACE_NEW
void* operator new(std::size_t size) {
  if (g_armed) ++g_allocations;
  if (void* p = std::malloc(size == 0 ? 1 : size)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size) {
  return ::operator new(size);
}
void operator delete(void* p) noexcept {
  std::free(p);
}
void operator delete(void* p, std::size_t) noexcept {
  std::free(p);
}
void operator delete[](void* p) noexcept {
  std::free(p);
}
void operator delete[](void* p, std::size_t) noexcept {
  std::free(p);
}
#endif
