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

  // Creates and listens on `socket_path` (an existing file there is replaced). Throws
  // std::runtime_error naming the path.
  SimImuCan(drivers::CanImuLayout layout, ImuStreamFaults faults, std::string socket_path);
  ~SimImuCan();
  SimImuCan(const SimImuCan&) = delete;
  SimImuCan& operator=(const SimImuCan&) = delete;

  const std::string& socket_path() const { return path_; }
  // Accepts new clients (call every tick).
  void poll_clients();
  void send(const ImuOutputSample& sample, double now_s);
  const Stats& stats() const { return stats_; }

 private:
  void close_all();

  drivers::CanImuLayout layout_;
  ImuStreamFaults faults_;
  std::string path_;
  int listen_fd_ = -1;
  std::vector<int> clients_;
  std::vector<can_frame> frames_;
  Stats stats_;
};

}  // namespace sweepbench::sim
