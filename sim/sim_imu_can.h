// The IMU's CAN output over the test transport DESIGN.md names: a Unix SOCK_SEQPACKET server
// socket where every packet is one 16-byte `struct can_frame` (classic CAN), as a SocketCAN
// raw socket would deliver it. Like a bus, every connected client receives every frame; a
// client that does not keep up loses frames (counted), one that hangs up is forgotten.
//
// Faults (faults.imu_can, sample n = output index + 1): every drop_every_n-th sample's frames
// are not sent; nothing is sent during [stall_at_s, stall_at_s + stall_s); at close_at_s every
// client is disconnected and the socket is closed for good.
#pragma once

#include <linux/can.h>

#include <cstdint>
#include <string>
#include <vector>

#include "drivers/can_codec.h"
#include "sim/imu_model.h"
#include "sim/scenario_devices.h"

namespace sweepbench::sim {

class SimImuCan {
 public:
  struct Stats {
    std::uint64_t samples_sent = 0;
    std::uint64_t frames_sent = 0;
    std::uint64_t frames_lost_full = 0;
    std::uint64_t samples_dropped_by_fault = 0;
    std::uint64_t clients_accepted = 0;
  };

  // Creates and listens on `socket_path` (an existing file there is replaced), or, with an
  // `interface`, sends on that SocketCAN interface (a raw CAN socket bound to it: every reader
  // on the bus sees the frames, with the kernel's own receive timestamps). Throws
  // std::runtime_error naming the path or interface.
  SimImuCan(drivers::CanImuLayout layout, ImuStreamFaults faults, std::string socket_path,
            std::string interface = {});
  ~SimImuCan();
  SimImuCan(const SimImuCan&) = delete;
  SimImuCan& operator=(const SimImuCan&) = delete;

  const std::string& socket_path() const { return path_; }
  const std::string& interface() const { return interface_; }
  // Accepts new clients (call every tick).
  void poll_clients();
  void send(const ImuOutputSample& sample, double now_s);
  const Stats& stats() const { return stats_; }

 private:
  void close_all();
  void send_on_bus();

  drivers::CanImuLayout layout_;
  ImuStreamFaults faults_;
  std::string path_;
  std::string interface_;
  int listen_fd_ = -1;
  int bus_fd_ = -1;  // the raw CAN socket (interface_ set)
  std::vector<int> clients_;
  std::vector<can_frame> frames_;
  Stats stats_;
};

}  // namespace sweepbench::sim
