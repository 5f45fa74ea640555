// What every driver is (CONVENTIONS.md: ros2_control lifecycle, PX4 counters, one thread table:
// drivers/threads.h).
//
// Lifecycle (documented states, one owner thread drives the transitions):
//   unconfigured --configure()--> inactive --activate()--> active --deactivate()--> inactive
//   any --(failure)--> error --reset()--> unconfigured
// configure(): open the transport, self-check (e.g. read the table's state, check the IIO scan
// layout), no streaming. activate(): start the driver's thread(s) and streams. deactivate(): stop
// streaming, join threads, leave the device safe (the table driver stops the table). The
// destructor deactivates. Transitions return a DeviceStatus; the message names what failed.
//
// Hot path: read/poll-style calls return a small status enum, never throw.
// Counters: every driver keeps named counters (frames, bad_frames, lost_samples, overruns,
// reconnects, ...) readable from any thread as a snapshot.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "drivers/threads.h"

namespace sweepbench::drivers {

enum class LifecycleState { unconfigured, inactive, active, error };
const char* to_string(LifecycleState state);

// Result of a hot-path call or a transition.
enum class IoStatus { ok, would_block, timeout, bad_data, disconnected, error };
const char* to_string(IoStatus status);

struct DeviceStatus {
  bool ok = true;
  std::string message;  // empty when ok; otherwise names the device and what failed
  static DeviceStatus success() { return {}; }
  static DeviceStatus failure(std::string m) { return {false, std::move(m)}; }
};

// For owners that treat a failed transition as an exception (not the hot path): throws
// std::runtime_error with the status' message.
void throw_if_failed(const DeviceStatus& status);

// A fixed set of named counters, incremented by the driver's thread, read from anywhere.
class Counters {
 public:
  explicit Counters(std::vector<std::string> names);
  // index: position of the name given at construction (drivers keep an enum of them).
  void add(std::size_t index, std::uint64_t n = 1) {
    values_[index].fetch_add(n, std::memory_order_relaxed);
  }
  std::uint64_t get(std::size_t index) const {
    return values_[index].load(std::memory_order_relaxed);
  }
  std::vector<std::pair<std::string, std::uint64_t>> snapshot() const;

 private:
  std::vector<std::string> names_;
  std::unique_ptr<std::atomic<std::uint64_t>[]> values_;
};

class Device {
 public:
  virtual ~Device() = default;
  virtual std::string_view name() const = 0;
  virtual DeviceStatus configure() = 0;
  virtual DeviceStatus activate() = 0;
  virtual DeviceStatus deactivate() = 0;
  virtual LifecycleState state() const = 0;
  virtual std::vector<std::pair<std::string, std::uint64_t>> counters() const = 0;
};

// ---- threads ------------------------------------------------------------------------------
// The thread table (ThreadId, ThreadSpec, apply_thread_spec) is drivers/threads.h, a pure header
// that benchsim shares; included here because every driver starts a thread.

// mlockall(MCL_CURRENT | MCL_FUTURE); "" or a warning.
std::string lock_memory();

}  // namespace sweepbench::drivers
