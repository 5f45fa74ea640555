// The sim GPIO backend: a Unix stream socket standing in for a GPIO chip, so drivers' sim
// backend (and tests) see e-stop and IMU-strobe edges with kernel-like timestamps.
//
// Protocol: newline-delimited JSON, one object per line, both ways (a hello, `edge` events for
// estop and imu_strobe, commands press/set/get), times in ns of CLOCK_MONOTONIC: documented in
// docs/benchsim.md "GPIO socket protocol".
#pragma once

#include <atomic>
#include <cstdint>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "sim/bench_world.h"
#include "sim/scenario_devices.h"

namespace sweepbench::sim {

class SimGpio {
 public:
  // Listens on `socket_path` (replacing a stale file). Throws std::runtime_error naming it.
  SimGpio(BenchWorld& world, GpioSpec spec, std::string socket_path);
  ~SimGpio();
  SimGpio(const SimGpio&) = delete;
  SimGpio& operator=(const SimGpio&) = delete;

  const std::string& socket_path() const { return path_; }
  void start();
  void stop();
  // Any thread: an edge on an input line (queued for every client).
  void publish_edge(const char* line, const char* edge, std::int64_t t_ns, std::uint64_t seq);
  // Presses the e-stop: the world's line and an edge event.
  void press_estop(std::int64_t t_ns);
  bool strobe_enabled() const { return spec_.imu_strobe; }
  int table_enable() const { return table_enable_.load(); }

 private:
  struct Client {
    int fd;
    std::string in;
    std::string out;
  };
  void run();
  std::string handle_request(const std::string& line);

  BenchWorld& world_;
  GpioSpec spec_;
  std::string path_;
  int listen_fd_ = -1;
  std::thread thread_;
  std::atomic<bool> stopping_{false};
  std::atomic<int> table_enable_{0};
  std::atomic<std::uint64_t> estop_seq_{0};
  std::mutex mutex_;
  std::string queued_;  // events for every client, guarded by mutex_
};

}  // namespace sweepbench::sim
