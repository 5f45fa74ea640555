// Wires the GPIO e-stop input straight to the table: on each asserting e-stop edge the GPIO
// backend's "gpio-events" thread itself calls the table's estop() (no queue, no other thread
// in between), so the stop leaves within one Modbus request of the edge.
//
// Construct before gpio.activate() (it installs the e-stop callback); both referents must
// outlive it. Latencies are measured, not promised: CLOCK_MONOTONIC from the edge's kernel
// timestamp to the callback, and to the table's acknowledgement of the e-stop write.
#pragma once

#include <atomic>
#include <cstdint>
#include <mutex>
#include <string>

#include "drivers/gpio_lines.h"
#include "drivers/table_device.h"

namespace sweepbench::drivers {

class EstopGuard {
 public:
  EstopGuard(GpioLines& gpio, TableDevice& table);
  EstopGuard(const EstopGuard&) = delete;
  EstopGuard& operator=(const EstopGuard&) = delete;

  std::uint64_t trips() const { return trips_.load(); }       // asserting edges handled
  std::uint64_t failures() const { return failures_.load(); } // estop() that failed
  // Of the last trip, ns: edge -> callback entered, edge -> table acknowledged the e-stop.
  std::int64_t last_delivery_ns() const { return delivery_ns_.load(); }
  std::int64_t last_ack_ns() const { return ack_ns_.load(); }
  std::string last_error() const;

 private:
  void on_edge(const GpioEdge& edge);

  TableDevice& table_;
  std::atomic<std::uint64_t> trips_{0};
  std::atomic<std::uint64_t> failures_{0};
  std::atomic<std::int64_t> delivery_ns_{0};
  std::atomic<std::int64_t> ack_ns_{0};
  mutable std::mutex error_mutex_;
  std::string last_error_;
};

}  // namespace sweepbench::drivers
