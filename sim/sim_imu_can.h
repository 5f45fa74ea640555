// The IMU's CAN output over the test transport DESIGN.md names: a Unix SOCK_SEQPACKET server
// socket where every packet is one 16-byte `struct can_frame` (classic CAN), as a SocketCAN
// raw socket would deliver it. Like a bus, every connected client receives every frame; a
// client that does not keep up loses frames (counted), one that hangs up is forgotten.
//
// SimCanBus is that socket (or a SocketCAN interface), shared by every IMU sending on it;
// SimImuCan is one IMU on a bus: its layout (with its position's id offset), faults and counts.
//
// Faults (faults.imu_can or imus[i].faults, sample n = output index + 1): every drop_every_n-th
// sample's frames are not sent; nothing is sent during [stall_at_s, stall_at_s + stall_s); at
// close_at_s the IMU that owns its bus (the single `imu`) disconnects every client and closes
// the socket for good, while one position of several on a shared bus falls silent for good
// (the others keep the bus).
#pragma once

#include <linux/can.h>

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "drivers/can_codec.h"
#include "sim/imu_model.h"
#include "sim/scenario_devices.h"

namespace sweepbench::sim {

// Thread-safe: several IMU workers send on it at once. Senders never take a lock: they send on
// an immutable snapshot of the clients (a client that hung up is marked and dropped by the next
// poll_clients), so a worker descheduled in the middle of a send delays no other.
class SimCanBus {
 public:
  // Creates and listens on `socket_path` (an existing file there is replaced), or, with an
  // `interface`, sends on that SocketCAN interface (a raw CAN socket bound to it: every reader
  // on the bus sees the frames, with the kernel's own receive timestamps). Throws
  // std::runtime_error naming the path or interface.
  explicit SimCanBus(std::string socket_path, std::string interface = {});
  ~SimCanBus();
  SimCanBus(const SimCanBus&) = delete;
  SimCanBus& operator=(const SimCanBus&) = delete;

  const std::string& socket_path() const { return path_; }
  const std::string& interface() const { return interface_; }
  bool is_open() const { return !closed_.load(); }
  // Accepts new clients and forgets those that hung up; at most once a millisecond whoever
  // calls (every worker on the bus does, every tick), the others return at once.
  void poll_clients();
  // Sends `frames` to every client (or on the interface), adding to the caller's counts.
  void transmit(const can_frame* frames, std::size_t count, std::uint64_t& frames_sent,
                std::uint64_t& frames_lost_full);
  // Disconnects every client and closes the socket for good. Not concurrent with transmit()
  // (the single IMU that owns its bus calls it from its own worker; else the destructor).
  void close();
  std::uint64_t clients_accepted() const { return clients_accepted_.load(); }

 private:
  struct Client {
    explicit Client(int client_fd) : fd(client_fd) {}
    ~Client();
    int fd;
    std::atomic<bool> hung_up{false};
  };
  using Clients = std::vector<std::shared_ptr<Client>>;

  std::string path_;
  std::string interface_;
  std::mutex mutex_;  // poll_clients and close
  int listen_fd_ = -1;
  int bus_fd_ = -1;  // the raw CAN socket (interface_ set); fixed until close()
  std::atomic<std::shared_ptr<const Clients>> clients_{std::make_shared<const Clients>()};
  std::atomic<std::int64_t> next_poll_ns_{0};
  std::atomic<std::uint64_t> clients_accepted_{0};
  std::atomic<bool> closed_{false};
};

class SimImuCan {
 public:
  struct Stats {
    std::uint64_t samples_sent = 0;
    std::uint64_t frames_sent = 0;
    std::uint64_t frames_lost_full = 0;
    std::uint64_t samples_dropped_by_fault = 0;
    std::uint64_t clients_accepted = 0;  // of the bus (shared by its IMUs)
  };

  // The single IMU with a bus of its own (SimCanBus(socket_path, interface)); close_at_s closes
  // the bus.
  SimImuCan(drivers::CanImuLayout layout, ImuStreamFaults faults, std::string socket_path,
            std::string interface = {});
  // One position of several on a shared bus; `layout` carries the position's id offset;
  // close_at_s silences this IMU only.
  SimImuCan(drivers::CanImuLayout layout, ImuStreamFaults faults, std::shared_ptr<SimCanBus> bus);
  SimImuCan(const SimImuCan&) = delete;
  SimImuCan& operator=(const SimImuCan&) = delete;

  const std::string& socket_path() const { return bus_->socket_path(); }
  const std::string& interface() const { return bus_->interface(); }
  // Accepts new clients (call every tick).
  void poll_clients() { bus_->poll_clients(); }
  // The worker thread of this IMU only.
  void send(const ImuOutputSample& sample, double now_s);
  Stats stats() const;

 private:
  drivers::CanImuLayout layout_;
  ImuStreamFaults faults_;
  std::shared_ptr<SimCanBus> bus_;
  bool owns_bus_;
  bool silent_ = false;  // closed (close_at_s) on a shared bus
  std::vector<can_frame> frames_;
  Stats stats_;
};

}  // namespace sweepbench::sim
