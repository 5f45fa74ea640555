// The bench's GPIO lines (DESIGN.md "GPIO"): e-stop input, IMU sample-strobe input, table-enable
// output. Two backends behind one interface:
//   LibgpiodGpio  libgpiod v1.6 C++ bindings on a gpiochip character device;
//   SimGpio       benchsim's GPIO socket (protocol in sim/sim_gpio.h).
//
// Lifecycle (drivers/device.h): configure() opens the chip / connects the socket and requests
// the lines; activate() starts the "gpio-events" thread; deactivate() joins it and drives
// table-enable low (the safe state).
//
// Edges: every edge carries the kernel timestamp (ns of CLOCK_MONOTONIC, libgpiod v1's default
// event clock; the sim uses the same clock). E-stop edges are handed to the e-stop callback
// directly on the "gpio-events" thread (no queue in between, so a stop can follow within
// milliseconds); strobe edges go into an SpscRing the capture side pops (one consumer).
// `asserting` marks the edge that means "pressed" (e-stop) or "sample taken" (strobe): for the
// active-low e-stop that is the falling edge.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <gpiod.hpp>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "drivers/device.h"
#include "drivers/spsc_ring.h"

namespace sweepbench::drivers {

enum class GpioLine : std::uint8_t { estop, imu_strobe };
enum class GpioEdgeType : std::uint8_t { rising, falling };
const char* to_string(GpioLine line);

struct GpioEdge {
  GpioLine line = GpioLine::estop;
  GpioEdgeType edge = GpioEdgeType::rising;
  bool asserting = false;  // e-stop pressed / strobe active edge
  std::int64_t t_ns = 0;   // kernel timestamp, CLOCK_MONOTONIC
  std::uint64_t seq = 0;   // the source's sequence number (sim) or our count per line (chip)
};

struct GpioConfig {
  // libgpiod: chip device and line offsets; -1 = that line is not wired.
  std::string chip_path = "/dev/gpiochip0";
  int estop_offset = -1;
  int imu_strobe_offset = -1;
  int table_enable_offset = -1;
  bool estop_active_low = true;  // pressing pulls the line low (fail-safe wiring)
  // SimGpio: benchsim's "gpio_socket".
  std::string sim_socket_path;
  std::size_t strobe_ring_capacity = 8192;
  int reply_timeout_ms = 1000;  // SimGpio: wait for the reply to a set
};

class GpioLines : public Device {
 public:
  enum Counter : std::size_t {
    estop_edges,
    strobe_edges,
    strobe_dropped,  // strobe ring full
    bad_events,      // unparseable or unknown events
    counter_count
  };
  using EdgeCallback = std::function<void(const GpioEdge&)>;

  explicit GpioLines(GpioConfig config);
  ~GpioLines() override = default;

  LifecycleState state() const override { return lifecycle_.load(); }
  std::vector<std::pair<std::string, std::uint64_t>> counters() const override {
    return counters_.snapshot();
  }
  std::uint64_t counter(Counter c) const { return counters_.get(c); }

  // Set before activate(); runs on the "gpio-events" thread for every e-stop edge.
  void set_estop_callback(EdgeCallback callback) { estop_callback_ = std::move(callback); }
  // Strobe edges, oldest first. Exactly one consumer thread may pop.
  SpscRing<GpioEdge>& strobe_edges_ring() { return strobe_ring_; }
  // Drives the table-enable output. Needs configure() (libgpiod) or activate() (sim).
  virtual DeviceStatus set_table_enable(bool on) = 0;
  // Starts the backend's event thread (run()) after configure(). Backends' deactivate() set
  // stopping_ and join thread_; their destructors deactivate.
  DeviceStatus activate() override;

 protected:
  // The backend's event loop, on the "gpio-events" thread, until stopping_.
  virtual void run() = 0;
  // From the backend's event thread.
  void deliver(const GpioEdge& edge);

  std::thread thread_;
  std::atomic<bool> stopping_{false};

  GpioConfig config_;
  std::atomic<LifecycleState> lifecycle_{LifecycleState::unconfigured};
  Counters counters_;
  EdgeCallback estop_callback_;
  SpscRing<GpioEdge> strobe_ring_;
};

// benchsim's GPIO socket.
class SimGpio final : public GpioLines {
 public:
  explicit SimGpio(GpioConfig config);
  ~SimGpio() override;
  std::string_view name() const override { return "gpio-sim"; }
  DeviceStatus configure() override;  // connects, reads the hello, checks the lines exist
  DeviceStatus deactivate() override;
  DeviceStatus set_table_enable(bool on) override;  // waits for the server's value reply

 private:
  void run() override;
  void handle_line(const std::string& line);
  DeviceStatus send_line(const std::string& line);

  int fd_ = -1;
  int wake_fd_ = -1;  // eventfd: deactivate() wakes the thread out of poll()
  std::string pending_;  // bytes after the hello, before the thread runs
  std::mutex write_mutex_;
  std::mutex reply_mutex_;
  std::condition_variable reply_cv_;
  std::uint64_t replies_ = 0;  // guarded by reply_mutex_
  std::optional<int> table_enable_value_;
  std::string last_error_reply_;
};

// A gpiochip through libgpiod v1.6.
class LibgpiodGpio final : public GpioLines {
 public:
  explicit LibgpiodGpio(GpioConfig config);
  ~LibgpiodGpio() override;
  std::string_view name() const override { return "gpio"; }
  // "gpio: cannot open /dev/gpiochip0: No such file or directory" without a chip; a line that
  // cannot be requested names its offset and the chip.
  DeviceStatus configure() override;
  DeviceStatus deactivate() override;
  DeviceStatus set_table_enable(bool on) override;

 private:
  void run() override;

  gpiod::chip chip_;
  gpiod::line estop_line_;
  gpiod::line strobe_line_;
  gpiod::line enable_line_;
};

}  // namespace sweepbench::drivers
