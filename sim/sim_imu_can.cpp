#include "sim/sim_imu_can.h"

#include <fcntl.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace sweepbench::sim {

SimImuCan::SimImuCan(drivers::CanImuLayout layout, ImuStreamFaults faults,
                     std::string socket_path, std::string interface)
    : layout_(std::move(layout)),
      faults_(faults),
      path_(std::move(socket_path)),
      interface_(std::move(interface)) {
  frames_.resize(layout_.frames().size());
  if (!interface_.empty()) {
    const unsigned index = if_nametoindex(interface_.c_str());
    bus_fd_ = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
    sockaddr_can addr{};
    addr.can_family = AF_CAN;
    addr.can_ifindex = static_cast<int>(index);
    if (index == 0 || bus_fd_ < 0 ||
        bind(bus_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0)
      throw std::runtime_error("imu can: cannot send on interface " + interface_ + ": " +
                               std::strerror(errno));
    // It only sends: no filters (optlen 0) means it receives nothing.
    setsockopt(bus_fd_, SOL_CAN_RAW, CAN_RAW_FILTER, nullptr, 0);
    return;
  }
  sockaddr_un addr{};
  if (path_.size() >= sizeof addr.sun_path)
    throw std::runtime_error("imu can: socket path too long: " + path_);
  addr.sun_family = AF_UNIX;
  std::strncpy(addr.sun_path, path_.c_str(), sizeof addr.sun_path - 1);
  unlink(path_.c_str());
  listen_fd_ = socket(AF_UNIX, SOCK_SEQPACKET | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (listen_fd_ < 0 || bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 ||
      listen(listen_fd_, 8) != 0)
    throw std::runtime_error("imu can: cannot listen on " + path_ + ": " + std::strerror(errno));
}

SimImuCan::~SimImuCan() {
  close_all();
}

void SimImuCan::close_all() {
  if (bus_fd_ >= 0) close(bus_fd_);
  bus_fd_ = -1;
  for (int fd : clients_) close(fd);
  clients_.clear();
  if (listen_fd_ >= 0) {
    close(listen_fd_);
    listen_fd_ = -1;
    unlink(path_.c_str());
  }
}

void SimImuCan::poll_clients() {
  if (listen_fd_ < 0) return;
  for (;;) {
    const int fd = accept4(listen_fd_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
    if (fd < 0) break;
    clients_.push_back(fd);
    ++stats_.clients_accepted;
  }
}

void SimImuCan::send(const ImuOutputSample& sample, double now_s) {
  if (listen_fd_ < 0 && bus_fd_ < 0) return;
  if (now_s >= faults_.close_at_s) {
    close_all();
    return;
  }
  const std::uint64_t n = static_cast<std::uint64_t>(sample.index) + 1;
  if ((now_s >= faults_.stall_at_s && now_s < faults_.stall_at_s + faults_.stall_s) ||
      (faults_.drop_every_n != 0 && n % faults_.drop_every_n == 0)) {
    ++stats_.samples_dropped_by_fault;
    return;
  }
  drivers::ImuFrameFields fields;
  fields.counter = sample.counter;
  for (int a = 0; a < 3; ++a) fields.rate_dps[a] = sample.rate_dps[a];
  drivers::encode_into(layout_, fields, frames_.data());
  if (bus_fd_ >= 0) {
    send_on_bus();
    ++stats_.samples_sent;
    return;
  }
  for (auto it = clients_.begin(); it != clients_.end();) {
    bool hung_up = false;
    for (const can_frame& f : frames_) {
      if (::send(*it, &f, sizeof f, MSG_DONTWAIT | MSG_NOSIGNAL) == sizeof f) {
        ++stats_.frames_sent;
      } else if (errno == EAGAIN || errno == EWOULDBLOCK) {
        ++stats_.frames_lost_full;
      } else {
        hung_up = true;
        break;
      }
    }
    if (hung_up) {
      close(*it);
      it = clients_.erase(it);
    } else {
      ++it;
    }
  }
  ++stats_.samples_sent;
}

void SimImuCan::send_on_bus() {
  for (const can_frame& f : frames_) {
    if (write(bus_fd_, &f, sizeof f) == static_cast<ssize_t>(sizeof f))
      ++stats_.frames_sent;
    else
      ++stats_.frames_lost_full;  // the interface's queue is full (ENOBUFS) or it is down
  }
}

}  // namespace sweepbench::sim
