// The CAN IMU driver through its transports: benchsim's SEQPACKET socket, a SEQPACKET server
// of the test's own for frames benchsim does not send (unknown ids, bad DLC, incomplete
// samples) and for reconnects, and SocketCAN where this kernel has no CAN.
#include <gtest/gtest.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <functional>
#include <thread>

#include "drivers/imu_can_driver.h"
#include "tests/drivers/test_util.h"
#include "tests/sim/benchsim_process.h"

namespace sweepbench::drivers {
namespace {

using sim::testing::LiveBenchsim;
using sim::testing::ScratchDir;
using testing::drain;
using testing::wait_for;

std::unique_ptr<CanTransport> seqpacket(const std::string& path) {
  CanTransportOptions o;
  o.kind = CanTransportOptions::Kind::seqpacket;
  o.socket_path = path;
  return make_can_transport(o);
}

TEST(ImuCanDriver, DecodesBenchsimSeqpacketFramesWithKernelTimes) {
  ScratchDir dir;
  LiveBenchsim bench(sim::testing::short_scenario().dump(), dir);
  ImuCanDriver driver("imu", seqpacket(bench.endpoints()["imu_can_socket"]),
                      CanImuLayout::default_can());
  const auto samples = testing::record_samples(driver, 400);
  ASSERT_GE(samples.size(), 400u);
  EXPECT_EQ(driver.counter(ImuStreamDriver::kLostSamples), 0u);
  EXPECT_EQ(driver.counter(ImuCanDriver::kUnknownIds), 0u);
  EXPECT_LE(driver.counter(ImuCanDriver::kIncompleteSamples), 1u);  // the first, joined mid-sample
  EXPECT_GE(driver.counter(ImuStreamDriver::kFrames), 3 * samples.size());
  for (std::size_t i = 1; i < samples.size(); ++i) {
    EXPECT_EQ(samples[i].counter, samples[i - 1].counter + 1) << i;
    // AF_UNIX stamps at send: the kernel time is no later than our read (a few us of slack for
    // the realtime -> monotonic conversion).
    ASSERT_GE(samples[i].t_kernel_ns, 0);
    EXPECT_LE(samples[i].t_kernel_ns, samples[i].t_host_after_ns + 100'000);
  }
}

TEST(ImuCanDriver, BenchsimDropStallAndCloseAreCounted) {
  ScratchDir dir;
  nlohmann::json scenario = sim::testing::short_scenario();
  scenario["faults"] = {
      {"imu_can",
       {{"drop_every_n", 40}, {"stall_at_s", 1.5}, {"stall_s", 0.5}, {"close_at_s", 3.0}}}};
  LiveBenchsim bench(scenario.dump(), dir);
  ImuCanDriver driver("imu", seqpacket(bench.endpoints()["imu_can_socket"]),
                      CanImuLayout::default_can());
  std::atomic<int> lost{0};
  driver.set_on_stream_lost([&](IoStatus, const std::string&) { ++lost; });
  ASSERT_TRUE(driver.configure().ok);
  ASSERT_TRUE(driver.activate().ok);
  ASSERT_TRUE(wait_for([&] { return driver.counter(ImuStreamDriver::kDisconnects) > 0; },
                       std::chrono::seconds(10)));
  driver.deactivate();
  EXPECT_GT(driver.counter(ImuStreamDriver::kLostSamples), 0u);
  EXPECT_GE(driver.counter(ImuStreamDriver::kTimeouts), 1u);
  EXPECT_EQ(driver.link_status(), IoStatus::disconnected);
  EXPECT_GE(lost.load(), 2);
}

// A one-client SEQPACKET server of the test's own.
class CanServer {
 public:
  explicit CanServer(std::string path) : path_(std::move(path)) {
    listen_fd_ = socket(AF_UNIX, SOCK_SEQPACKET, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::strncpy(addr.sun_path, path_.c_str(), sizeof addr.sun_path - 1);
    EXPECT_EQ(bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
    EXPECT_EQ(listen(listen_fd_, 4), 0);
  }
  ~CanServer() {
    if (client_ >= 0) close(client_);
    close(listen_fd_);
  }
  bool accept_client() {
    pollfd p{listen_fd_, POLLIN, 0};
    if (poll(&p, 1, 5000) != 1) return false;
    client_ = accept(listen_fd_, nullptr, nullptr);
    return client_ >= 0;
  }
  void drop_client() {
    close(client_);
    client_ = -1;
  }
  void send(const can_frame& f) {
    ASSERT_EQ(::send(client_, &f, sizeof f, 0), static_cast<ssize_t>(sizeof f));
  }
  void send_sample(std::uint32_t counter, std::size_t frames = 3) {
    ImuFrameFields fields;
    fields.counter = counter;
    fields.rate_dps[0] = 2.0;
    const auto all = encode(CanImuLayout::default_can(), fields);
    for (std::size_t i = 0; i < frames; ++i) send(all[i]);
  }

 private:
  std::string path_;
  int listen_fd_ = -1;
  int client_ = -1;
};

TEST(ImuCanDriver, UnknownIdsBadDlcIncompleteSamplesAndReconnect) {
  ScratchDir dir;
  const std::string path = (dir.path() / "can.sock").string();
  CanServer server(path);
  ImuStreamOptions options;
  options.reopen_min_ms = 20;
  ImuCanDriver driver("imu", seqpacket(path), CanImuLayout::default_can(), options);
  ASSERT_TRUE(driver.configure().ok);
  ASSERT_TRUE(server.accept_client());
  ASSERT_TRUE(driver.activate().ok);
  server.send_sample(1);
  can_frame unknown{};
  unknown.can_id = 0x555;
  unknown.len = 8;
  server.send(unknown);
  server.send_sample(2, 2);  // x and y only
  can_frame short_dlc{};
  short_dlc.can_id = 0x101;
  short_dlc.len = 4;
  server.send(short_dlc);
  server.send_sample(3);
  ASSERT_TRUE(wait_for([&] { return driver.counter(ImuStreamDriver::kSamples) == 2; },
                       std::chrono::seconds(5)));
  EXPECT_EQ(driver.counter(ImuCanDriver::kUnknownIds), 1u);
  EXPECT_EQ(driver.counter(ImuCanDriver::kBadDlc), 1u);
  EXPECT_EQ(driver.counter(ImuCanDriver::kIncompleteSamples), 1u);
  server.drop_client();
  ASSERT_TRUE(server.accept_client());  // the driver reconnects
  ASSERT_TRUE(wait_for([&] { return driver.counter(ImuStreamDriver::kReconnects) == 1; },
                       std::chrono::seconds(5)));
  server.send_sample(10);
  ASSERT_TRUE(wait_for([&] { return driver.counter(ImuStreamDriver::kSamples) == 3; },
                       std::chrono::seconds(5)));
  EXPECT_EQ(driver.counter(ImuStreamDriver::kDisconnects), 1u);
  driver.deactivate();
  const auto samples = drain(driver.samples());
  ASSERT_EQ(samples.size(), 3u);
  EXPECT_EQ(samples[0].counter, 1u);
  EXPECT_EQ(samples[1].counter, 3u);
  EXPECT_DOUBLE_EQ(samples[2].rate_dps[0], 2.0);
}

TEST(ImuCanDriver, SocketCanWithoutInterfaceIsAClearError) {
  CanTransportOptions o;
  o.kind = CanTransportOptions::Kind::socketcan;
  o.interface = "can0";
  ImuCanDriver driver("imu", make_can_transport(o), CanImuLayout::default_can());
  const DeviceStatus s = driver.configure();
  ASSERT_FALSE(s.ok);
  // "imu: can: interface can0: No such device" here; on a kernel without PF_CAN the socket
  // call itself fails, also naming can0.
  EXPECT_NE(s.message.find("can: interface can0: "), std::string::npos) << s.message;
  EXPECT_EQ(driver.state(), LifecycleState::error);
}

}  // namespace
}  // namespace sweepbench::drivers
