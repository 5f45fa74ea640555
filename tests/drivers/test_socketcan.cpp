// The CAN driver on a real SocketCAN interface (AF_CAN, SOCK_RAW, CAN_RAW): frames, the
// kernel's id filter, kernel receive timestamps, error frames, and the interface going down
// mid-stream. This machine's kernel has no CAN: scripts/vm-test.sh boots Debian's kernel in
// qemu, creates vcan0 and runs these with SWEEPBENCH_VCAN=vcan0. Without that variable, or
// without the interface, they are skipped (and say so).
#include <gtest/gtest.h>
#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "drivers/can_codec.h"
#include "drivers/can_transport.h"
#include "drivers/imu_can_driver.h"

namespace sweepbench::drivers {
namespace {

// The interface to test on, or "" (skip) when SWEEPBENCH_VCAN is not set. Set but absent is a
// failure: the VM run must not pass by skipping.
std::string vcan_or_skip_reason(std::string& reason, bool& missing) {
  const char* name = std::getenv("SWEEPBENCH_VCAN");
  missing = false;
  if (name == nullptr) {
    reason = "SWEEPBENCH_VCAN is not set (scripts/vm-test.sh runs these on a real vcan0)";
    return "";
  }
  if (if_nametoindex(name) == 0) {
    reason = std::string("SWEEPBENCH_VCAN=") + name + " but there is no such interface";
    missing = true;
    return "";
  }
  return name;
}

#define REQUIRE_VCAN(var)                                                 \
  std::string skip_reason;                                                \
  bool vcan_missing = false;                                              \
  const std::string var = vcan_or_skip_reason(skip_reason, vcan_missing); \
  if (vcan_missing) GTEST_FAIL() << skip_reason;                          \
  if (var.empty()) GTEST_SKIP() << skip_reason

std::int64_t monotonic_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

// A raw CAN socket of the test's own on the interface: the other node on the bus.
class Sender {
 public:
  explicit Sender(const std::string& ifname) {
    fd_ = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    EXPECT_GE(fd_, 0) << std::strerror(errno);
    sockaddr_can addr{};
    addr.can_family = AF_CAN;
    addr.can_ifindex = static_cast<int>(if_nametoindex(ifname.c_str()));
    EXPECT_EQ(bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0)
        << std::strerror(errno);
  }
  ~Sender() { close(fd_); }
  bool send(const can_frame& f) {
    return write(fd_, &f, sizeof f) == static_cast<ssize_t>(sizeof f);
  }

 private:
  int fd_ = -1;
};

can_frame frame(canid_t id, std::uint8_t len, std::uint8_t first_byte) {
  can_frame f{};
  f.can_id = id;
  f.len = len;
  f.data[0] = first_byte;
  return f;
}

// Receives until `n` frames came or 2 s passed.
std::vector<std::pair<can_frame, std::int64_t>> receive(CanTransport& t, std::size_t n) {
  std::vector<std::pair<can_frame, std::int64_t>> out;
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(2);
  while (out.size() < n && std::chrono::steady_clock::now() < end) {
    ReceivedFrame got;
    const IoStatus io = t.receive(got);
    if (io == IoStatus::ok)
      out.push_back({got.frame, got.t_kernel_ns});
    else if (io == IoStatus::would_block)
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    else
      break;
  }
  return out;
}

// A SocketCAN transport on the interface passing `ids`, opened (fd() < 0 when it failed).
std::unique_ptr<CanTransport> open_transport(const std::string& ifname, std::vector<canid_t> ids) {
  CanTransportOptions o;
  o.interface = ifname;
  o.accept_ids = std::move(ids);
  auto t = make_can_transport(o);
  const DeviceStatus s = t->open();
  EXPECT_TRUE(s.ok) << s.message;
  return t;
}

bool set_link_up(const std::string& ifname, bool up) {
  const int fd = socket(AF_INET, SOCK_DGRAM, 0);
  ifreq ifr{};
  std::strncpy(ifr.ifr_name, ifname.c_str(), IFNAMSIZ - 1);
  bool ok = ioctl(fd, SIOCGIFFLAGS, &ifr) == 0;
  if (up)
    ifr.ifr_flags = static_cast<short>(ifr.ifr_flags | IFF_UP);
  else
    ifr.ifr_flags = static_cast<short>(ifr.ifr_flags & ~IFF_UP);
  ok = ok && ioctl(fd, SIOCSIFFLAGS, &ifr) == 0;
  close(fd);
  return ok;
}

TEST(SocketCan, FramesPassTheKernelFilterWithKernelTimestamps) {
  REQUIRE_VCAN(ifname);
  auto t = open_transport(ifname, {0x101, 0x102 | CAN_EFF_FLAG});
  ASSERT_TRUE(t->fd() >= 0);
  Sender bus(ifname);
  const std::int64_t before = monotonic_ns();
  ASSERT_TRUE(bus.send(frame(0x101, 8, 1)));                 // ours
  ASSERT_TRUE(bus.send(frame(0x555, 8, 2)));                 // another node's: filtered
  ASSERT_TRUE(bus.send(frame(0x102, 8, 3)));                 // standard 0x102: not ours
  ASSERT_TRUE(bus.send(frame(0x102 | CAN_EFF_FLAG, 8, 4)));  // extended 0x102: ours
  ASSERT_TRUE(bus.send(frame(0x101 | CAN_RTR_FLAG, 0, 5)));  // a remote request: filtered
  ASSERT_TRUE(bus.send(frame(0x101, 8, 6)));
  const std::int64_t after = monotonic_ns();
  const auto got = receive(*t, 3);
  ASSERT_EQ(got.size(), 3u);
  EXPECT_EQ(got[0].first.can_id, 0x101u);
  EXPECT_EQ(got[0].first.data[0], 1);
  EXPECT_EQ(got[1].first.can_id, 0x102u | CAN_EFF_FLAG);
  EXPECT_EQ(got[1].first.data[0], 4);
  EXPECT_EQ(got[2].first.data[0], 6);
  for (const auto& [f, t_ns] : got) {
    // The kernel stamped each frame as the bus delivered it: between our first and last write
    // (CLOCK_REALTIME converted to CLOCK_MONOTONIC; 1 ms for the conversion's offset read).
    EXPECT_GE(t_ns, before - 1'000'000);
    EXPECT_LE(t_ns, after + 1'000'000);
  }
  EXPECT_TRUE(receive(*t, 1).empty()) << "a filtered frame came through";
}

// A reader that falls behind loses frames in the kernel, not silently: the transport's
// receive buffer holds far more than the kernel's default (about 200 frames), and what it
// could not hold is counted (SO_RXQ_OVFL), so received + dropped = sent exactly.
TEST(SocketCan, AReaderFallenBehindHasItsKernelDropsCounted) {
  REQUIRE_VCAN(ifname);
  auto t = open_transport(ifname, {0x101});
  ASSERT_TRUE(t->fd() >= 0);
  Sender bus(ifname);
  std::size_t sent = 0;
  for (int i = 0; i < 40000; ++i) sent += bus.send(frame(0x101, 8, static_cast<std::uint8_t>(i)));
  ASSERT_GT(sent, 30000u);
  std::size_t received = receive(*t, sent).size();
  // The count rides on each received frame as of its queueing: one more frame, sent once the
  // queue is drained, carries every drop of the flood.
  ASSERT_TRUE(bus.send(frame(0x101, 8, 0)));
  ++sent;
  received += receive(*t, 1).size();
  std::printf("flood of %zu frames: %zu received, %u dropped by the kernel\n", sent, received,
              t->kernel_dropped());
  EXPECT_GT(received, 1000u) << "the receive buffer was not enlarged";
  EXPECT_GT(t->kernel_dropped(), 0u);
  EXPECT_EQ(received + t->kernel_dropped(), sent);
}

TEST(SocketCan, ErrorFramesComeThroughMarkedAndAreNotSamples) {
  REQUIRE_VCAN(ifname);
  auto t = open_transport(ifname, {0x101});
  ASSERT_TRUE(t->fd() >= 0);
  Sender bus(ifname);
  // A controller's bus-off report (on vcan any node may send one; real controllers do).
  ASSERT_TRUE(bus.send(frame(CAN_ERR_FLAG | CAN_ERR_BUSOFF, CAN_ERR_DLC, 0)));
  const auto got = receive(*t, 1);
  ASSERT_EQ(got.size(), 1u);
  EXPECT_NE(got[0].first.can_id & CAN_ERR_FLAG, 0u);
  EXPECT_NE(got[0].first.can_id & CAN_ERR_BUSOFF, 0u);
  // The assembler counts it as a non-data frame, never a sample.
  CanSampleAssembler assembler(CanImuLayout::default_can());
  EXPECT_FALSE(assembler.push(got[0].first));
  EXPECT_EQ(assembler.stats().non_data_frames, 1u);
}

TEST(SocketCan, InterfaceDownMidStreamIsAClearDisconnectNotAHang) {
  REQUIRE_VCAN(ifname);
  CanTransportOptions o;
  o.interface = ifname;
  const CanImuLayout layout = CanImuLayout::default_can();
  for (const auto& f : layout.frames()) o.accept_ids.push_back(f.can_id);
  ImuStreamOptions options;
  options.reopen_min_ms = 20;
  ImuCanDriver driver("imu", make_can_transport(o), layout, options);
  std::atomic<int> lost{0};
  std::string lost_message;
  driver.set_on_stream_lost([&](IoStatus, const std::string& m) {
    lost_message = m;
    ++lost;
  });
  ASSERT_TRUE(driver.configure().ok);
  ASSERT_TRUE(driver.activate().ok);
  Sender bus(ifname);
  for (std::uint32_t k = 1; k <= 20; ++k) {
    ImuFrameFields fields;
    fields.counter = k;
    fields.rate_dps[0] = 1.5;
    for (const can_frame& f : encode(layout, fields)) ASSERT_TRUE(bus.send(f));
  }
  auto wait_for = [](const std::function<bool()>& done) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    while (!done() && std::chrono::steady_clock::now() < end)
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    return done();
  };
  ASSERT_TRUE(wait_for([&] { return driver.counter(ImuStreamDriver::kSamples) >= 19; }));
  ASSERT_TRUE(set_link_up(ifname, false));
  const bool noticed = wait_for([&] { return lost.load() > 0; });
  ASSERT_TRUE(set_link_up(ifname, true));  // for the tests after this one, whatever happened
  EXPECT_TRUE(noticed) << "the driver did not notice the interface going down";
  EXPECT_NE(lost_message.find(ifname), std::string::npos) << lost_message;
  EXPECT_EQ(driver.link_status(), IoStatus::disconnected);
  driver.deactivate();  // returns: no hang on a dead interface
  EXPECT_GE(driver.counter(ImuStreamDriver::kDisconnects), 1u);
}

}  // namespace
}  // namespace sweepbench::drivers
