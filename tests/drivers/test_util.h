// Helpers shared by the drivers tests.
#pragma once

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <functional>
#include <stdexcept>
#include <string>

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

}  // namespace sweepbench::drivers::testing
