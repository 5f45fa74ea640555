#include "sim/sim_imu_can.h"

#include <fcntl.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cstring>
#include <stdexcept>

#include "drivers/monotonic_clock.h"

namespace sweepbench::sim {

SimCanBus::SimCanBus(std::string socket_path, std::string interface)
    : path_(std::move(socket_path)), interface_(std::move(interface)) {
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

SimCanBus::~SimCanBus() {
  close();
}

SimCanBus::Client::~Client() {
  ::close(fd);
}

void SimCanBus::close() {
  std::lock_guard<std::mutex> lock(mutex_);
  closed_ = true;
  if (bus_fd_ >= 0) ::close(bus_fd_);
  bus_fd_ = -1;
  clients_.store(std::make_shared<const Clients>());  // the last snapshot closes their fds
  if (listen_fd_ >= 0) {
    ::close(listen_fd_);
    listen_fd_ = -1;
    unlink(path_.c_str());
  }
}

void SimCanBus::poll_clients() {
  const std::int64_t now_ns = drivers::monotonic_ns();
  if (now_ns < next_poll_ns_.load(std::memory_order_relaxed)) return;
  std::unique_lock<std::mutex> lock(mutex_, std::try_to_lock);
  if (!lock.owns_lock() || listen_fd_ < 0) return;
  next_poll_ns_.store(now_ns + 1'000'000, std::memory_order_relaxed);
  const std::shared_ptr<const Clients> old = clients_.load();
  auto next = std::make_shared<Clients>();
  for (const auto& c : *old)
    if (!c->hung_up.load()) next->push_back(c);
  bool changed = next->size() != old->size();
  for (;;) {
    const int fd = accept4(listen_fd_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
    if (fd < 0) break;
    // An AF_UNIX packet waiting for its reader is charged to the sender's buffer, each a whole
    // skb: the default (net.core.wmem_default, 208 KiB) holds about 200 frames, 10 ms of four
    // 2 kHz IMUs. Ask for kSendBufferBytes (SO_SNDBUFFORCE where allowed, else SO_SNDBUF, capped
    // at net.core.wmem_max) so a reader descheduled for a while loses nothing.
    constexpr int kSendBufferBytes = 4 << 20;
    if (setsockopt(fd, SOL_SOCKET, SO_SNDBUFFORCE, &kSendBufferBytes, sizeof kSendBufferBytes) != 0)
      setsockopt(fd, SOL_SOCKET, SO_SNDBUF, &kSendBufferBytes, sizeof kSendBufferBytes);
    next->push_back(std::make_shared<Client>(fd));
    ++clients_accepted_;
    changed = true;
  }
  if (changed) clients_.store(std::move(next));
}

void SimCanBus::transmit(const can_frame* frames, std::size_t count, std::uint64_t& frames_sent,
                         std::uint64_t& frames_lost_full) {
  // One sendmmsg per peer for a sample's frames: a third of the system calls of one send per
  // frame.
  std::array<iovec, drivers::CanImuLayout::kMaxFrames> iov{};
  std::array<mmsghdr, drivers::CanImuLayout::kMaxFrames> msgs{};
  count = std::min(count, msgs.size());
  for (std::size_t i = 0; i < count; ++i) {
    iov[i] = {const_cast<can_frame*>(&frames[i]), sizeof(can_frame)};
    msgs[i].msg_hdr.msg_iov = &iov[i];
    msgs[i].msg_hdr.msg_iovlen = 1;
  }
  const auto n = static_cast<unsigned>(count);
  auto tally = [&](int sent) {
    const std::size_t ok = sent > 0 ? static_cast<std::size_t>(sent) : 0;
    frames_sent += ok;
    frames_lost_full += count - ok;  // what did not fit (ENOBUFS, EAGAIN) is lost
  };
  if (closed_.load()) return;
  if (bus_fd_ >= 0) {
    tally(sendmmsg(bus_fd_, msgs.data(), n, MSG_DONTWAIT));
    return;
  }
  const std::shared_ptr<const Clients> clients = clients_.load();
  for (const auto& c : *clients) {
    if (c->hung_up.load(std::memory_order_relaxed)) continue;
    const int sent = sendmmsg(c->fd, msgs.data(), n, MSG_DONTWAIT | MSG_NOSIGNAL);
    if (sent < 0 && errno != EAGAIN && errno != EWOULDBLOCK) {
      c->hung_up = true;  // dropped by the next poll_clients
      continue;
    }
    tally(sent);
  }
}

SimImuCan::SimImuCan(drivers::CanImuLayout layout, ImuStreamFaults faults, std::string socket_path,
                     std::string interface)
    : layout_(std::move(layout)),
      faults_(faults),
      bus_(std::make_shared<SimCanBus>(std::move(socket_path), std::move(interface))),
      owns_bus_(true) {
  frames_.resize(layout_.frames().size());
}

SimImuCan::SimImuCan(drivers::CanImuLayout layout, ImuStreamFaults faults,
                     std::shared_ptr<SimCanBus> bus)
    : layout_(std::move(layout)), faults_(faults), bus_(std::move(bus)), owns_bus_(false) {
  frames_.resize(layout_.frames().size());
}

SimImuCan::Stats SimImuCan::stats() const {
  Stats s = stats_;
  s.clients_accepted = bus_->clients_accepted();
  return s;
}

void SimImuCan::send(const ImuOutputSample& sample, double now_s) {
  if (silent_) return;
  if (now_s >= faults_.close_at_s) {
    if (owns_bus_) bus_->close();
    silent_ = true;
    return;
  }
  if (owns_bus_ && !bus_->is_open()) return;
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
  bus_->transmit(frames_.data(), frames_.size(), stats_.frames_sent, stats_.frames_lost_full);
  ++stats_.samples_sent;
}

}  // namespace sweepbench::sim
