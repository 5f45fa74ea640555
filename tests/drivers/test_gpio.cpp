// GPIO backends: libgpiod with no chip (a clear error), SimGpio against benchsim's GPIO socket,
// and the EstopGuard from a GPIO e-stop press to the table's e-stop over Modbus.
#include "drivers/gpio_lines.h"

#include <gtest/gtest.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <thread>
#include <vector>

#include "drivers/gpio_estop_guard.h"
#include "drivers/monotonic_clock.h"
#include "drivers/table_driver.h"
#include "tests/sim/benchsim_process.h"
#include "tests/support/modbus_test_client.h"

namespace sweepbench::drivers {
namespace {

using namespace std::chrono_literals;
using sim::testing::LiveBenchsim;
using sim::testing::ModbusClient;
using sim::testing::ScratchDir;
namespace tp = table_points;

std::string gpio_scenario(bool strobe) {
  nlohmann::json s = sim::testing::short_scenario();
  s["transports"] = {{"modbus_tcp", nlohmann::json::object()},
                     {"imu_serial", false},
                     {"iio", false},
                     {"gpio", nlohmann::json::object()}};
  s["gpio"] = {{"imu_strobe", strobe}};
  return s.dump();
}

// An operator's (or a test's) own connection to benchsim's GPIO socket.
class GpioSocketClient {
 public:
  explicit GpioSocketClient(const std::string& path) {
    fd_ = socket(AF_UNIX, SOCK_STREAM, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::strncpy(addr.sun_path, path.c_str(), sizeof addr.sun_path - 1);
    if (connect(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0)
      throw std::runtime_error("cannot connect to " + path);
  }
  ~GpioSocketClient() { close(fd_); }
  void send_line(const std::string& line) {
    const std::string out = line + "\n";
    if (write(fd_, out.data(), out.size()) != static_cast<ssize_t>(out.size()))
      throw std::runtime_error("gpio socket write failed");
  }
  // Reads until a line containing `part` arrives (or ~timeout); returns it or "".
  std::string wait_line(const std::string& part, std::chrono::milliseconds timeout) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < end) {
      std::size_t eol;
      while ((eol = buffer_.find('\n')) != std::string::npos) {
        std::string line = buffer_.substr(0, eol);
        buffer_.erase(0, eol + 1);
        if (line.find(part) != std::string::npos) return line;
      }
      pollfd p{fd_, POLLIN, 0};
      if (poll(&p, 1, 20) > 0) {
        char buf[4096];
        const ssize_t r = read(fd_, buf, sizeof buf);
        if (r <= 0) return "";
        buffer_.append(buf, static_cast<std::size_t>(r));
      }
    }
    return "";
  }

 private:
  int fd_ = -1;
  std::string buffer_;
};

TEST(LibgpiodGpio, MissingChipIsAClearErrorNamingTheChip) {
  if (std::filesystem::exists("/dev/gpiochip0")) GTEST_SKIP() << "this machine has a gpiochip0";
  GpioConfig cfg;
  cfg.chip_path = "/dev/gpiochip0";
  cfg.estop_offset = 3;
  LibgpiodGpio gpio(cfg);
  const DeviceStatus s = gpio.configure();
  EXPECT_FALSE(s.ok);
  EXPECT_EQ(s.message, "gpio: cannot open /dev/gpiochip0: No such file or directory");
  EXPECT_EQ(gpio.state(), LifecycleState::error);
  EXPECT_FALSE(gpio.activate().ok);
  EXPECT_FALSE(gpio.set_table_enable(true).ok);
}

TEST(SimGpioLines, ConfigureFailsNamingTheSocket) {
  GpioConfig cfg;
  cfg.sim_socket_path = "/tmp/no-such-benchsim-gpio.sock";
  SimGpio gpio(cfg);
  const DeviceStatus s = gpio.configure();
  EXPECT_FALSE(s.ok);
  EXPECT_EQ(s.message,
            "gpio: sim socket /tmp/no-such-benchsim-gpio.sock: cannot connect: No such file or "
            "directory");
}

TEST(SimGpioLines, EstopEdgeReachesTheCallbackWithAMonotonicTimestamp) {
  ScratchDir dir;
  LiveBenchsim sim(gpio_scenario(false), dir);
  GpioConfig cfg;
  cfg.sim_socket_path = sim.endpoints().at("gpio_socket");
  SimGpio gpio(cfg);
  std::mutex m;
  std::vector<GpioEdge> edges;
  std::vector<std::int64_t> seen_ns;
  gpio.set_estop_callback([&](const GpioEdge& e) {
    std::lock_guard lock(m);
    edges.push_back(e);
    seen_ns.push_back(monotonic_ns());
  });
  ASSERT_TRUE(gpio.configure().ok);
  ASSERT_TRUE(gpio.activate().ok);
  GpioSocketClient operator_panel(cfg.sim_socket_path);
  const std::int64_t before = monotonic_ns();
  operator_panel.send_line(R"({"cmd":"press","line":"estop"})");
  const auto end = std::chrono::steady_clock::now() + 2s;
  while (std::chrono::steady_clock::now() < end) {
    {
      std::lock_guard lock(m);
      if (!edges.empty()) break;
    }
    std::this_thread::sleep_for(5ms);
  }
  std::lock_guard lock(m);
  ASSERT_EQ(edges.size(), 1u);
  EXPECT_EQ(edges[0].line, GpioLine::estop);
  EXPECT_EQ(edges[0].edge, GpioEdgeType::falling);
  EXPECT_TRUE(edges[0].asserting);
  EXPECT_EQ(edges[0].seq, 1u);
  EXPECT_GE(edges[0].t_ns, before);
  EXPECT_LE(edges[0].t_ns, seen_ns[0]);
  std::printf("gpio e-stop: press -> edge timestamp %.3f ms, edge -> callback %.3f ms\n",
              static_cast<double>(edges[0].t_ns - before) * 1e-6,
              static_cast<double>(seen_ns[0] - edges[0].t_ns) * 1e-6);
  EXPECT_EQ(gpio.counter(GpioLines::estop_edges), 1u);
  EXPECT_EQ(gpio.counter(GpioLines::bad_events), 0u);
}

TEST(SimGpioLines, StrobeEdgesGoIntoTheRingInOrder) {
  ScratchDir dir;
  LiveBenchsim sim(gpio_scenario(true), dir);
  GpioConfig cfg;
  cfg.sim_socket_path = sim.endpoints().at("gpio_socket");
  SimGpio gpio(cfg);
  ASSERT_TRUE(gpio.configure().ok);
  ASSERT_TRUE(gpio.activate().ok);
  std::this_thread::sleep_for(500ms);  // 400 Hz output: ~200 strobes
  std::vector<GpioEdge> got(4096);
  const std::size_t n = gpio.strobe_edges_ring().pop_bulk(got.data(), got.size());
  ASSERT_GT(n, 50u);
  for (std::size_t i = 0; i < n; ++i) {
    EXPECT_EQ(got[i].line, GpioLine::imu_strobe);
    EXPECT_TRUE(got[i].asserting);
    if (i > 0) {
      EXPECT_EQ(got[i].seq, got[i - 1].seq + 1) << i;
      EXPECT_GT(got[i].t_ns, got[i - 1].t_ns) << i;
    }
  }
  const double mean_period_ms =
      static_cast<double>(got[n - 1].t_ns - got[0].t_ns) * 1e-6 / static_cast<double>(n - 1);
  EXPECT_NEAR(mean_period_ms, 2.5, 0.25);  // 400 Hz
  EXPECT_EQ(gpio.counter(GpioLines::strobe_dropped), 0u);
}

TEST(SimGpioLines, TableEnableIsSetReadBackAndDroppedOnDeactivate) {
  ScratchDir dir;
  LiveBenchsim sim(gpio_scenario(false), dir);
  GpioConfig cfg;
  cfg.sim_socket_path = sim.endpoints().at("gpio_socket");
  SimGpio gpio(cfg);
  ASSERT_TRUE(gpio.configure().ok);
  EXPECT_FALSE(gpio.set_table_enable(true).ok) << "needs the reader thread";
  ASSERT_TRUE(gpio.activate().ok);
  const DeviceStatus on = gpio.set_table_enable(true);
  ASSERT_TRUE(on.ok) << on.message;
  GpioSocketClient other(cfg.sim_socket_path);
  other.send_line(R"({"cmd":"get","line":"table_enable"})");
  EXPECT_NE(other.wait_line("\"value\":1", 1000ms), "");
  ASSERT_TRUE(gpio.deactivate().ok);
  other.send_line(R"({"cmd":"get","line":"table_enable"})");
  EXPECT_NE(other.wait_line("\"value\":0", 1000ms), "");
}

TEST(EstopGuard, GpioPressEstopsTheTableThroughTheDriver) {
  ScratchDir dir;
  LiveBenchsim sim(gpio_scenario(false), dir);
  TableDriverConfig tcfg;
  tcfg.host = sim.endpoints().at("modbus_tcp").at("host").get<std::string>();
  tcfg.port = sim.endpoints().at("modbus_tcp").at("port").get<int>();
  TableDriver table(tcfg);
  ASSERT_TRUE(table.configure().ok);
  ASSERT_TRUE(table.activate().ok);
  GpioConfig gcfg;
  gcfg.sim_socket_path = sim.endpoints().at("gpio_socket");
  SimGpio gpio(gcfg);
  EstopGuard guard(gpio, table);
  ASSERT_TRUE(gpio.configure().ok);
  ASSERT_TRUE(gpio.activate().ok);

  SweepCommand sweep;
  sweep.amplitude_unit = AmplitudeUnitCode::dps;
  sweep.f_start_hz = 2;
  sweep.f_end_hz = 20;
  sweep.duration_s = 4;
  sweep.amplitude = 20;
  ASSERT_TRUE(table.start_sweep(sweep).ok);
  ModbusClient c(sim.endpoints());
  std::this_thread::sleep_for(200ms);

  GpioSocketClient operator_panel(gcfg.sim_socket_path);
  operator_panel.send_line(R"({"cmd":"press","line":"estop"})");
  const auto end = std::chrono::steady_clock::now() + 2s;
  while (guard.trips() == 0 && std::chrono::steady_clock::now() < end)
    std::this_thread::sleep_for(2ms);
  ASSERT_EQ(guard.trips(), 1u);
  EXPECT_EQ(guard.failures(), 0u) << guard.last_error();
  // The driver itself sent the e-stop (benchsim's own e-stop line would stop the table too,
  // so the table's state alone would not prove the wiring).
  EXPECT_EQ(table.counter(TableDriver::estops_sent), 1u);
  EXPECT_EQ(c.wait_state(4, 1000ms), 4);
  EXPECT_EQ(c.input(tp::fault_code), static_cast<double>(TableFault::estop));
  std::printf("e-stop latency: GPIO edge -> guard callback %.3f ms, edge -> table acknowledged "
              "e-stop %.3f ms\n",
              static_cast<double>(guard.last_delivery_ns()) * 1e-6,
              static_cast<double>(guard.last_ack_ns()) * 1e-6);
  EXPECT_GT(guard.last_ack_ns(), 0);
  EXPECT_LT(guard.last_ack_ns(), 1'000'000'000) << "generous bound: one second";
}

}  // namespace
}  // namespace sweepbench::drivers
