// The one host clock every timestamp in sweepbench is on: CLOCK_MONOTONIC as int64 ns. Samples,
// events, deadlines and the simulator's world time all use it, so they compare directly (and
// with the kernel's IIO and GPIO-edge timestamps, which are CLOCK_MONOTONIC too).
#pragma once

#include <time.h>

#include <cstdint>

namespace sweepbench::drivers {

// Nanoseconds since an unspecified boot-time origin; never jumps with wall-clock changes.
inline std::int64_t monotonic_ns() noexcept {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

}  // namespace sweepbench::drivers
