// The sim GPIO backend: a Unix stream socket standing in for a GPIO chip, so drivers' sim
// backend (and tests) see e-stop and IMU-strobe edges with kernel-like timestamps.
//
// Protocol: newline-delimited JSON, one object per line, both ways. Times are ns of
// CLOCK_MONOTONIC (what libgpiod v1 reports for line events by default).
//   server -> client, on connect:
//     {"class":"hello","clock":"monotonic","lines":[{"name":"estop","direction":"input"},
//       {"name":"imu_strobe","direction":"input"},{"name":"table_enable","direction":"output"}]}
//   server -> client, every edge on an input line (to every client):
//     {"class":"edge","line":"estop","edge":"falling","t_ns":N,"seq":K}
//       (the e-stop is active low: pressing it is a falling edge; seq counts presses from 1)
//     {"class":"edge","line":"imu_strobe","edge":"rising","t_ns":N,"seq":K}
//       (one per IMU output sample when gpio.imu_strobe is on; t_ns is the sample instant,
//        seq is the output index, so seq mod 65536 is the frame counter)
//   client -> server:
//     {"cmd":"press","line":"estop"}                 an e-stop edge now (operator, tests)
//     {"cmd":"set","line":"table_enable","value":0|1} -> {"class":"value","line":..,"value":v}
//     {"cmd":"get","line":"table_enable"}             -> the same reply
//   anything else -> {"class":"error","message":"..."} and the connection stays open.
// A client that does not read its events (more than 1 MiB pending) is disconnected.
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
