// Counts global operator new calls made by the current thread while an AllocationProbe lives
// (the replacement operators are in allocation_counter.cpp). Off under sanitizers, which bring
// their own allocator.
#pragma once

#include <cstddef>

namespace sweepbench::drivers::testing {

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
inline constexpr bool kCountingAllocations = false;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer)
inline constexpr bool kCountingAllocations = false;
#else
inline constexpr bool kCountingAllocations = true;
#endif
#else
inline constexpr bool kCountingAllocations = true;
#endif

void arm_allocation_counter(bool armed) noexcept;
std::size_t allocations_counted() noexcept;

class AllocationProbe {
 public:
  AllocationProbe() { arm_allocation_counter(true); }
  ~AllocationProbe() { arm_allocation_counter(false); }
  AllocationProbe(const AllocationProbe&) = delete;
  AllocationProbe& operator=(const AllocationProbe&) = delete;
  std::size_t count() const { return allocations_counted(); }
};

}  // namespace sweepbench::drivers::testing
