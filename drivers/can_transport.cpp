#include "drivers/can_transport.h"

#include <linux/can/raw.h>
#include <net/if.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace sweepbench::drivers {

namespace {

std::int64_t clock_ns(clockid_t clock) {
  timespec ts{};
  clock_gettime(clock, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

// Frames received in batches of up to kBatch per recvmmsg (one syscall for what queued since
// the last wake-up instead of one per frame), each with its SCM_TIMESTAMPNS and, where the socket
// asked for it, the SO_RXQ_OVFL count of frames the kernel dropped on this socket. Shared by
// both transports. A packet that is not one can_frame is bad_data in its turn; an error or the
// peer's hang-up is reported once the frames before it are handed out.
class BatchReceiver {
 public:
  static constexpr unsigned kBatch = 32;

  IoStatus receive(int fd, ReceivedFrame& out, std::uint32_t& kernel_dropped) {
    if (next_ == count_) {
      if (pending_ != IoStatus::ok) {
        const IoStatus s = pending_;
        pending_ = IoStatus::ok;
        return s;
      }
      // A batch shorter than kBatch emptied the queue: what came since waits for the next
      // poll, and the recvmmsg that would only say EAGAIN is saved.
      if (drained_) {
        drained_ = false;
        return IoStatus::would_block;
      }
      if (const IoStatus s = refill(fd); s != IoStatus::ok) return s;
    }
    const unsigned k = next_++;
    const msghdr& msg = msgs_[k].msg_hdr;
    out.t_read_before_ns = read_before_ns_;
    out.t_read_after_ns = read_after_ns_;
    out.t_kernel_ns = -1;
    if (msgs_[k].msg_len != sizeof(can_frame) || (msg.msg_flags & MSG_TRUNC))
      return IoStatus::bad_data;
    out.frame = frames_[k];
    for (const cmsghdr* c = CMSG_FIRSTHDR(&msg); c != nullptr;
         c = CMSG_NXTHDR(const_cast<msghdr*>(&msg), const_cast<cmsghdr*>(c))) {
      if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_TIMESTAMPNS) {
        timespec ts{};
        std::memcpy(&ts, CMSG_DATA(c), sizeof ts);
        const std::int64_t realtime_ns =
            static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
        // Offset realtime - monotonic, read once per batch; a clock step between the stamp and
        // the read would shift stamps, which the clock model's outlier rejection is there for.
        out.t_kernel_ns = realtime_ns - realtime_offset_ns_;
      } else if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_RXQ_OVFL) {
        std::memcpy(&kernel_dropped, CMSG_DATA(c), sizeof kernel_dropped);
      }
    }
    return IoStatus::ok;
  }

  void reset() { next_ = count_ = 0, pending_ = IoStatus::ok, drained_ = false; }

 private:
  IoStatus refill(int fd) {
    next_ = count_ = 0;
    for (unsigned k = 0; k < kBatch; ++k) {
      iov_[k] = {&frames_[k], sizeof(can_frame)};
      msghdr& m = msgs_[k].msg_hdr;
      m = msghdr{};
      m.msg_iov = &iov_[k];
      m.msg_iovlen = 1;
      m.msg_control = control_[k];
      m.msg_controllen = sizeof control_[k];
    }
    read_before_ns_ = clock_ns(CLOCK_MONOTONIC);
    const int n = recvmmsg(fd, msgs_, kBatch, MSG_DONTWAIT, nullptr);
    read_after_ns_ = clock_ns(CLOCK_MONOTONIC);
    update_realtime_offset();
    if (n < 0) {
      if (errno == EAGAIN || errno == EINTR) return IoStatus::would_block;
      if (errno == ECONNRESET || errno == ENOTCONN || errno == ENETDOWN || errno == ENODEV)
        return IoStatus::disconnected;
      return IoStatus::error;
    }
    // A zero-length packet is the stream socket's end of file (the peer hung up): hand out
    // what came before it, then report it.
    unsigned frames = 0;
    while (frames < static_cast<unsigned>(n) && msgs_[frames].msg_len != 0) ++frames;
    if (frames < static_cast<unsigned>(n) || n == 0) pending_ = IoStatus::disconnected;
    count_ = frames;
    drained_ = count_ > 0 && n < static_cast<int>(kBatch);
    if (count_ == 0) {
      const IoStatus s = pending_;
      pending_ = IoStatus::ok;
      return s == IoStatus::ok ? IoStatus::would_block : s;
    }
    return IoStatus::ok;
  }

  // realtime - monotonic, read between two monotonic reads: the narrowest of three such
  // sandwiches, taken when it is narrower than kMaxSandwichNs or than the one the offset in use
  // came from (else that offset stays). A reader preempted between its two clock reads (under load,
  // under emulation) would otherwise shift a whole batch's stamps by the preemption, always
  // earlier: the one-sided clock model reads its lower envelope, so such a stamp biases the
  // stream's time.
  static constexpr std::int64_t kMaxSandwichNs = 50'000;
  void update_realtime_offset() {
    std::int64_t best_width = -1, best_offset = 0;
    for (int k = 0; k < 3; ++k) {
      const std::int64_t m0 = clock_ns(CLOCK_MONOTONIC);
      const std::int64_t r = clock_ns(CLOCK_REALTIME);
      const std::int64_t m1 = clock_ns(CLOCK_MONOTONIC);
      if (best_width < 0 || m1 - m0 < best_width) {
        best_width = m1 - m0;
        best_offset = r - (m0 + (m1 - m0) / 2);
      }
    }
    if (offset_width_ns_ < 0 || best_width <= kMaxSandwichNs || best_width < offset_width_ns_) {
      realtime_offset_ns_ = best_offset;
      offset_width_ns_ = best_width;
    }
  }

  can_frame frames_[kBatch]{};
  iovec iov_[kBatch]{};
  mmsghdr msgs_[kBatch]{};
  alignas(cmsghdr) char control_[kBatch][CMSG_SPACE(sizeof(timespec)) +
                                         CMSG_SPACE(sizeof(std::uint32_t))]{};
  unsigned next_ = 0;
  unsigned count_ = 0;
  IoStatus pending_ = IoStatus::ok;
  bool drained_ = false;  // the last refill got fewer than kBatch packets
  std::int64_t read_before_ns_ = 0;
  std::int64_t read_after_ns_ = 0;
  std::int64_t realtime_offset_ns_ = 0;
  std::int64_t offset_width_ns_ = -1;  // the sandwich realtime_offset_ns_ came from; -1: none
};

class SocketCanTransport final : public CanTransport {
 public:
  SocketCanTransport(std::string interface, std::vector<canid_t> accept_ids)
      : interface_(std::move(interface)), accept_ids_(std::move(accept_ids)) {}
  ~SocketCanTransport() override { close(); }
  const std::string& describe() const override { return interface_; }
  int fd() const override { return fd_; }

  DeviceStatus open() override {
    close();
    const std::string what = "can: interface " + interface_ + ": ";
    if (interface_.empty() || interface_.size() >= IFNAMSIZ)
      return DeviceStatus::failure(what + "not a valid interface name");
    const int fd = socket(PF_CAN, SOCK_RAW | SOCK_CLOEXEC, CAN_RAW);
    if (fd < 0)
      return DeviceStatus::failure(what + "cannot open a CAN_RAW socket: " + std::strerror(errno));
    ifreq ifr{};
    std::strncpy(ifr.ifr_name, interface_.c_str(), IFNAMSIZ - 1);
    if (ioctl(fd, SIOCGIFINDEX, &ifr) != 0) {
      const int err = errno;
      ::close(fd);
      return DeviceStatus::failure(what + std::strerror(err));
    }
    const int on = 1;
    setsockopt(fd, SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on);
    setsockopt(fd, SOL_SOCKET, SO_RXQ_OVFL, &on, sizeof on);
    enlarge_receive_buffer(fd);
    if (const std::string problem = set_filters(fd); !problem.empty()) {
      ::close(fd);
      return DeviceStatus::failure(what + problem);
    }
    sockaddr_can addr{};
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
      const int err = errno;
      ::close(fd);
      return DeviceStatus::failure(what + "bind: " + std::strerror(err));
    }
    fd_ = fd;
    return DeviceStatus::success();
  }

  void close() override {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
    batch_.reset();
  }

  IoStatus receive(ReceivedFrame& out) override {
    return batch_.receive(fd_, out, kernel_dropped_);
  }
  std::uint32_t kernel_dropped() const override { return kernel_dropped_; }

 private:
  // The default receive buffer (net.core.rmem_default, 208 KiB) holds about 200 CAN frames
  // (each costs a whole skb): 0.1 s of a 1 kHz IMU sending two frames a sample. The reader
  // can be descheduled longer than that on a loaded host, so ask for kReceiveBufferBytes:
  // SO_RCVBUFFORCE where the process may exceed net.core.rmem_max (CAP_NET_ADMIN), else
  // SO_RCVBUF, which the kernel caps at rmem_max. Frames dropped anyway are counted
  // (SO_RXQ_OVFL, kernel_dropped()).
  static void enlarge_receive_buffer(int fd) {
    constexpr int kReceiveBufferBytes = 4 << 20;
    if (setsockopt(fd, SOL_SOCKET, SO_RCVBUFFORCE, &kReceiveBufferBytes,
                   sizeof kReceiveBufferBytes) != 0)
      setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &kReceiveBufferBytes, sizeof kReceiveBufferBytes);
  }

  // CAN_RAW_FILTER from accept_ids (exact id, its frame format, data frames only) and
  // CAN_RAW_ERR_FILTER for every error class; "" or what failed.
  std::string set_filters(int fd) const {
    if (!accept_ids_.empty()) {
      std::vector<can_filter> filters;
      for (const canid_t id : accept_ids_) {
        const bool extended = (id & CAN_EFF_FLAG) != 0;
        filters.push_back({id & (extended ? (CAN_EFF_MASK | CAN_EFF_FLAG) : CAN_SFF_MASK),
                           (extended ? CAN_EFF_MASK : CAN_SFF_MASK) | CAN_EFF_FLAG | CAN_RTR_FLAG});
      }
      if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FILTER, filters.data(),
                     static_cast<socklen_t>(filters.size() * sizeof(can_filter))) != 0)
        return std::string("CAN_RAW_FILTER: ") + std::strerror(errno);
    }
    const can_err_mask_t errors = CAN_ERR_MASK;
    if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &errors, sizeof errors) != 0)
      return std::string("CAN_RAW_ERR_FILTER: ") + std::strerror(errno);
    return "";
  }

  std::string interface_;
  std::vector<canid_t> accept_ids_;
  int fd_ = -1;
  std::uint32_t kernel_dropped_ = 0;  // SO_RXQ_OVFL: cumulative over the socket's life
  BatchReceiver batch_;
};

class SeqpacketCanTransport final : public CanTransport {
 public:
  explicit SeqpacketCanTransport(std::string path) : path_(std::move(path)) {}
  ~SeqpacketCanTransport() override { close(); }
  const std::string& describe() const override { return path_; }
  int fd() const override { return fd_; }

  DeviceStatus open() override {
    close();
    const std::string what = "can: seqpacket socket " + path_ + ": ";
    sockaddr_un addr{};
    if (path_.empty() || path_.size() >= sizeof addr.sun_path)
      return DeviceStatus::failure(what + "path empty or too long");
    const int fd = socket(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC, 0);
    if (fd < 0) return DeviceStatus::failure(what + std::strerror(errno));
    addr.sun_family = AF_UNIX;
    std::memcpy(addr.sun_path, path_.c_str(), path_.size());
    if (connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
      const int err = errno;
      ::close(fd);
      return DeviceStatus::failure(what + std::strerror(err));
    }
    const int on = 1;
    setsockopt(fd, SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on);
    fd_ = fd;
    return DeviceStatus::success();
  }

  void close() override {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
    batch_.reset();
  }

  IoStatus receive(ReceivedFrame& out) override {
    std::uint32_t no_count = 0;  // AF_UNIX has no SO_RXQ_OVFL
    return batch_.receive(fd_, out, no_count);
  }
  std::uint32_t kernel_dropped() const override { return 0; }

 private:
  std::string path_;
  int fd_ = -1;
  BatchReceiver batch_;
};

}  // namespace

std::unique_ptr<CanTransport> make_can_transport(const CanTransportOptions& options) {
  if (options.kind == CanTransportOptions::Kind::socketcan)
    return std::make_unique<SocketCanTransport>(options.interface, options.accept_ids);
  return std::make_unique<SeqpacketCanTransport>(options.socket_path);
}

}  // namespace sweepbench::drivers
