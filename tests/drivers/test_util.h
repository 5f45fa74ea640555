// Helpers shared by the drivers tests.
#pragma once

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <chrono>
#include <cstdint>
#include <functional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "drivers/imu_stream_driver.h"
#include "drivers/spsc_ring.h"

namespace sweepbench::drivers::testing {

inline std::string source_path(const std::string& relative) {
  return std::string(SWEEPBENCH_SOURCE_DIR) + "/" + relative;
}

// The message of the std::invalid_argument that `fn` throws, or a failure.
inline std::string invalid_argument_message(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const std::invalid_argument& e) {
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "threw another exception: " << e.what();
    return {};
  }
  ADD_FAILURE() << "did not throw";
  return {};
}

// Polls `done` every 20 ms for up to `limit`; true when it became true.
inline bool wait_for(const std::function<bool()>& done, std::chrono::milliseconds limit) {
  const auto end = std::chrono::steady_clock::now() + limit;
  while (std::chrono::steady_clock::now() < end) {
    if (done()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return done();
}

// What `ring` holds, oldest first.
template <class T>
std::vector<T> drain(SpscRing<T>& ring) {
  std::vector<T> out;
  T s;
  while (ring.try_pop(s)) out.push_back(s);
  return out;
}

// Starts `driver`, waits (10 s at most) until it delivered `n` samples, stops it and hands out
// what its ring holds; a failure when it does not start or delivers fewer.
inline std::vector<RateSample> record_samples(ImuStreamDriver& driver, std::uint64_t n) {
  EXPECT_TRUE(driver.configure().ok);
  EXPECT_TRUE(driver.activate().ok);
  EXPECT_TRUE(wait_for([&] { return driver.counter(ImuStreamDriver::kSamples) >= n; },
                       std::chrono::seconds(10)));
  driver.deactivate();
  std::vector<RateSample> samples = drain(driver.samples());
  EXPECT_GE(samples.size(), n);
  return samples;
}

}  // namespace sweepbench::drivers::testing
