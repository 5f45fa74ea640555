// benchsim's live devices seen by independent clients: libmodbus's own client, a pty reader
// with the codec's reference decoder, a SEQPACKET CAN reader, a plain IIO directory/FIFO
// reader and a GPIO socket client. Real time, a few seconds each; no wall-clock deadlines are
// asserted, only what the clients observe.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <linux/can.h>
#include <modbus/modbus.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <termios.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <thread>

#include "drivers/can_codec.h"
#include "drivers/iio_scan.h"
#include "drivers/imu_frame_codec.h"
#include "drivers/monotonic_clock.h"
#include "drivers/register_map.h"
#include "tests/sim/benchsim_process.h"
#include "tests/support/modbus_test_client.h"

namespace sweepbench::sim::testing {
namespace {

using namespace std::chrono_literals;
namespace tp = drivers::table_points;

TEST(BenchsimTable, EveryRegisterReadsAndHeartbeatAdvances) {
  ScratchDir dir;
  LiveBenchsim sim(short_scenario().dump(), dir);
  ModbusClient c(sim.endpoints());
  std::uint16_t inputs[28];
  ASSERT_EQ(modbus_read_input_registers(c.ctx(), 0, 28, inputs), 28);
  std::uint16_t holding[22];
  ASSERT_EQ(modbus_read_registers(c.ctx(), 0, 22, holding), 22);
  EXPECT_EQ(c.input(tp::state), 0);
  EXPECT_EQ(c.input(tp::fault_code), 0);
  // f32 registers read as doubles: the limits are exact in f32.
  EXPECT_DOUBLE_EQ(c.input(tp::max_angle_deg), 5.0);
  EXPECT_DOUBLE_EQ(c.input(tp::max_rate_dps), 300.0);
  EXPECT_DOUBLE_EQ(c.input(tp::max_accel_dps2), 100000.0);
  EXPECT_DOUBLE_EQ(c.input(tp::f_max_hz), 100.0);
  EXPECT_EQ(c.input(tp::current_freq_hz), 0.0);
  EXPECT_EQ(c.input(tp::angle_deg), 0.0);
  const double hb0 = c.input(tp::heartbeat);
  std::this_thread::sleep_for(350ms);
  const double hb1 = c.input(tp::heartbeat);
  EXPECT_GE(hb1 - hb0, 2) << "heartbeat +1 per 100 ms";
  // Parameters written read back (f32 high word first).
  c.sweep_parameters(3, 30, 2, 20, 1);
  std::uint16_t f0[2];
  ASSERT_EQ(modbus_read_registers(c.ctx(), 10, 2, f0), 2);
  EXPECT_FLOAT_EQ(modbus_get_float_abcd(f0), 3.0f);
  EXPECT_EQ(sim.terminate(), 0);
}

TEST(BenchsimTable, ShortSweepRunsMovesAndCompletes) {
  ScratchDir dir;
  LiveBenchsim sim(short_scenario().dump(), dir);
  ModbusClient c(sim.endpoints());
  c.sweep_parameters(2, 20, 2.0, 20, 1);
  c.write(tp::command, 1);
  ASSERT_EQ(c.wait_state(1, 2000ms), 1);
  double max_angle = 0, last_f = 0, last_elapsed = 0;
  bool f_rose = false;
  while (c.input(tp::state) == 1) {
    max_angle = std::max(max_angle, std::abs(c.input(tp::angle_deg)));
    const double f = c.input(tp::current_freq_hz);
    if (f > last_f + 1) f_rose = true;
    last_f = std::max(last_f, f);
    last_elapsed = c.input(tp::elapsed_s);
    std::this_thread::sleep_for(10ms);
  }
  EXPECT_EQ(c.input(tp::state), 2) << "done";
  EXPECT_TRUE(f_rose);
  EXPECT_GT(last_f, 15.0);
  EXPECT_GT(max_angle, 0.05);  // 20 deg/s at >= 2 Hz: up to ~1.6 deg
  EXPECT_NEAR(c.input(tp::elapsed_s), 2.4, 1e-5);  // pre + sweep + post
  EXPECT_GT(last_elapsed, 1.0);
  EXPECT_EQ(c.input(tp::fault_code), 0);
}

TEST(BenchsimTable, LimitsAreRefusedWithAFaultCodeAndNoMotion) {
  ScratchDir dir;
  LiveBenchsim sim(short_scenario().dump(), dir);
  ModbusClient c(sim.endpoints());
  struct Case {
    double f0, f1, amplitude;
    int unit;
    drivers::TableFault fault;
  };
  const Case cases[] = {
      {1, 20, 40, 1, drivers::TableFault::amplitude_limit},  // 40/(2 pi 1) = 6.4 deg > 5
      {2, 60, 1, 0, drivers::TableFault::rate_limit},        // 2 pi 60 * 1 deg = 377 deg/s
      {20, 90, 200, 1, drivers::TableFault::accel_limit},    // 2 pi 90 * 200 = 113000 deg/s^2
      {2, 200, 20, 1, drivers::TableFault::frequency_limit},
      {2, 20, -1, 1, drivers::TableFault::bad_parameters},
  };
  for (const Case& k : cases) {
    c.sweep_parameters(k.f0, k.f1, 2.0, k.amplitude, k.unit);
    c.write(tp::command, 1);
    EXPECT_EQ(c.input(tp::state), 3);
    EXPECT_EQ(c.input(tp::fault_code), static_cast<int>(k.fault));
    std::this_thread::sleep_for(60ms);
    EXPECT_EQ(c.input(tp::angle_deg), 0.0) << "a refused table does not move";
    c.write(tp::command, 3);
    EXPECT_EQ(c.input(tp::state), 0);
    EXPECT_EQ(c.input(tp::fault_code), 0);
  }
}

TEST(BenchsimTable, EstopCommandAndGpioEstopStopTheTable) {
  ScratchDir dir;
  LiveBenchsim sim(short_scenario().dump(), dir);
  ModbusClient c(sim.endpoints());
  c.sweep_parameters(2, 20, 3.0, 20, 1);
  c.write(tp::command, 1);
  ASSERT_EQ(c.wait_state(1, 2000ms), 1);
  std::this_thread::sleep_for(400ms);
  c.write(tp::command, 4);
  EXPECT_EQ(c.input(tp::state), 4);
  EXPECT_EQ(c.input(tp::fault_code), 6);
  std::this_thread::sleep_for(150ms);  // 20 ms lead + 50 ms fade
  EXPECT_EQ(c.input(tp::angle_deg), 0.0);
  c.write(tp::command, 3);
  ASSERT_EQ(c.input(tp::state), 0);

  // The e-stop input line over the sim GPIO socket.
  c.write(tp::command, 1);
  ASSERT_EQ(c.wait_state(1, 2000ms), 1);
  const int g = socket(AF_UNIX, SOCK_STREAM, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  const std::string path = sim.endpoints().at("gpio_socket");
  std::strncpy(addr.sun_path, path.c_str(), sizeof addr.sun_path - 1);
  ASSERT_EQ(connect(g, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
  const std::string press = "{\"cmd\":\"press\",\"line\":\"estop\"}\n";
  ASSERT_EQ(write(g, press.data(), press.size()), static_cast<ssize_t>(press.size()));
  EXPECT_EQ(c.wait_state(4, 2000ms), 4);
  EXPECT_EQ(c.input(tp::fault_code), 6);
  // The client saw the hello and the falling edge.
  std::string got;
  char buf[4096];
  for (int i = 0; i < 50 && got.find("\"line\":\"estop\"") == std::string::npos; ++i) {
    pollfd p{g, POLLIN, 0};
    if (poll(&p, 1, 100) > 0) {
      const ssize_t r = read(g, buf, sizeof buf);
      if (r <= 0) break;
      got.append(buf, static_cast<std::size_t>(r));
    }
  }
  EXPECT_NE(got.find("\"class\":\"hello\""), std::string::npos);
  EXPECT_NE(got.find("\"edge\":\"falling\""), std::string::npos) << got;
  close(g);
}

TEST(BenchsimTable, MagicRegistersInjectExceptionStallAndDrop) {
  ScratchDir dir;
  LiveBenchsim sim(short_scenario().dump(), dir);
  {
    ModbusClient c(sim.endpoints());
    ASSERT_EQ(modbus_write_register(c.ctx(), 100, 1), 1);
    std::uint16_t r[1];
    EXPECT_EQ(modbus_read_input_registers(c.ctx(), 0, 1, r), -1);
    EXPECT_EQ(errno, EMBXSFAIL);
    EXPECT_EQ(modbus_read_input_registers(c.ctx(), 0, 1, r), 1) << "only the next request";

    ASSERT_EQ(modbus_write_register(c.ctx(), 102, 600), 1);  // stall 600 ms
    ASSERT_EQ(modbus_write_register(c.ctx(), 100, 2), 1);
    modbus_set_response_timeout(c.ctx(), 0, 200'000);
    EXPECT_EQ(modbus_read_input_registers(c.ctx(), 0, 1, r), -1);
    EXPECT_EQ(errno, ETIMEDOUT);
  }
  {
    ModbusClient c(sim.endpoints());
    ASSERT_EQ(modbus_write_register(c.ctx(), 100, 3), 1);
    std::uint16_t r[1];
    modbus_set_error_recovery(c.ctx(), MODBUS_ERROR_RECOVERY_NONE);
    EXPECT_EQ(modbus_read_input_registers(c.ctx(), 0, 1, r), -1) << "connection dropped";
  }
  ModbusClient c(sim.endpoints());
  EXPECT_EQ(c.input(tp::state), 0) << "the server keeps serving";
}

TEST(BenchsimTable, ScenarioFaultsMidSweepServoFault) {
  ScratchDir dir;
  auto j = short_scenario();
  j["faults"] = {{"table", {{"fault_after_start_s", 0.6}}}};
  LiveBenchsim sim(j.dump(), dir);
  ModbusClient c(sim.endpoints());
  c.sweep_parameters(2, 20, 2.0, 20, 1);
  c.write(tp::command, 1);
  ASSERT_EQ(c.wait_state(1, 2000ms), 1);
  EXPECT_EQ(c.wait_state(3, 3000ms), 3);
  EXPECT_EQ(c.input(tp::fault_code), static_cast<int>(drivers::TableFault::servo_fault));
}

// Reads the pty for about `duration`, returning the bytes.
std::vector<std::uint8_t> read_pty(const std::string& path, std::chrono::milliseconds duration) {
  const int fd = open(path.c_str(), O_RDONLY | O_NOCTTY | O_NONBLOCK);
  if (fd < 0) throw std::runtime_error("open " + path);
  tcflush(fd, TCIFLUSH);  // what queued before we opened is stale
  std::vector<std::uint8_t> bytes;
  const auto end = std::chrono::steady_clock::now() + duration;
  std::uint8_t buf[4096];
  while (std::chrono::steady_clock::now() < end) {
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, 50) <= 0) continue;
    const ssize_t r = read(fd, buf, sizeof buf);
    if (r <= 0) break;
    bytes.insert(bytes.end(), buf, buf + r);
  }
  close(fd);
  return bytes;
}

TEST(BenchsimImuSerial, FramesPassTheReferenceDecoderWithConsecutiveCounters) {
  ScratchDir dir;
  LiveBenchsim sim(short_scenario().dump(), dir);
  const auto bytes = read_pty(sim.endpoints().at("imu_serial_pty"), 1000ms);
  // Find the first sync, then every 20 bytes must be a good frame (no faults configured).
  std::size_t i = 0;
  while (i + 20 <= bytes.size() && !drivers::reference_decode(&bytes[i])) ++i;
  int frames = 0, gaps = 0;
  std::optional<std::uint16_t> prev;
  for (; i + 20 <= bytes.size(); i += 20) {
    const auto f = drivers::reference_decode(&bytes[i]);
    ASSERT_TRUE(f.has_value()) << "bad frame at byte " << i;
    if (prev && static_cast<std::uint16_t>(*prev + 1) != f->counter) ++gaps;
    prev = static_cast<std::uint16_t>(f->counter);
    ++frames;
    EXPECT_EQ(f->status, 0);
  }
  EXPECT_GT(frames, 200) << "400 Hz output for about a second";
  EXPECT_EQ(gaps, 0);
}

TEST(BenchsimImuSerial, InjectedFaultsAreSeenByTheDecoder) {
  ScratchDir dir;
  auto j = short_scenario();
  j["faults"] = {{"imu_serial",
                  {{"drop_every_n", 10}, {"corrupt_every_n", 7}, {"garbage_every_n", 5},
                   {"close_at_s", 2.0}}}};
  LiveBenchsim sim(j.dump(), dir);
  const auto bytes = read_pty(sim.endpoints().at("imu_serial_pty"), 2500ms);
  drivers::ImuFrameDecoder decoder(drivers::ImuFrameLayout::default_serial());
  std::size_t samples = 0;
  decoder.push(bytes.data(), bytes.size(), [&](const drivers::DecodedImuSample&) { ++samples; });
  const auto& s = decoder.stats();
  EXPECT_GT(samples, 100u);
  EXPECT_GT(s.lost_samples, 10u) << "every 10th dropped, every 7th corrupt";
  EXPECT_GT(s.bad_crc, 5u);
  EXPECT_GT(s.garbage_bytes, 50u);
  // After close_at_s the stream ends: reading ended before the 2.5 s were over or got EOF.
  EXPECT_LT(samples, 900u);
}

// Decoded rates (deg/s) of the frames read from the pty for about `duration`.
std::vector<std::array<double, 3>> read_rates(const std::string& pty,
                                              std::chrono::milliseconds duration) {
  const auto bytes = read_pty(pty, duration);
  std::vector<std::array<double, 3>> rates;
  std::size_t i = 0;
  while (i + 20 <= bytes.size() && !drivers::reference_decode(&bytes[i])) ++i;
  for (; i + 20 <= bytes.size(); i += 20) {
    const auto f = drivers::reference_decode(&bytes[i]);
    if (!f) break;
    rates.push_back({f->rate_dps[0], f->rate_dps[1], f->rate_dps[2]});
  }
  return rates;
}

// Magic register inject 7: the operator re-mounts the IMU. The table rate moves to the new axis
// with the new sign; the two others carry cross_coupling of it.
TEST(BenchsimImu, RemountMovesTheTableRateToTheNewAxisWithItsSign) {
  ScratchDir dir;
  auto j = short_scenario();
  j["imu"]["cross_axis"] = {{"coupling", 0.02}};
  LiveBenchsim sim(j.dump(), dir);
  ModbusClient c(sim.endpoints());
  std::uint16_t mount[2];
  ASSERT_EQ(modbus_read_registers(c.ctx(), 105, 2, mount), 2);
  EXPECT_EQ(mount[0], 0) << "the scenario's mounting reads back: x";
  EXPECT_EQ(mount[1], 1) << "sign +1";
  c.sweep_parameters(2, 20, 8.0, 20, 1);
  c.write(tp::command, 1);
  ASSERT_EQ(c.wait_state(1, 2000ms), 1);
  const std::string pty = sim.endpoints().at("imu_serial_pty");

  // Checks that `axis` carries the table rate times `sign` and the others 2 % of it: noise-free
  // scenario, so the ratios are exact up to the wire's 1e-6 deg/s LSB.
  auto check = [](const std::vector<std::array<double, 3>>& rates, int axis, double sign) {
    ASSERT_GT(rates.size(), 200u);
    double sum_sq = 0;
    int compared = 0;
    for (std::size_t k = 20; k < rates.size(); ++k) {  // the first ones may predate the change
      const auto& r = rates[k];
      sum_sq += r[axis] * r[axis];
      for (int other = 0; other < 3; ++other) {
        if (other == axis) continue;
        ASSERT_NEAR(r[other], 0.02 * sign * r[axis], 2e-6)
            << "frame " << k << " axis " << other << " vs " << axis;
      }
      ++compared;
    }
    EXPECT_GT(std::sqrt(sum_sq / compared), 5.0) << "the table moves about axis " << axis;
  };
  {
    SCOPED_TRACE("scenario mounting x+");
    check(read_rates(pty, 700ms), 0, 1.0);
  }
  // y, sign -1: registers 105 = 1, 106 = 0, then 100 = 7.
  const std::uint16_t remount_y_minus[2] = {1, 0};
  ASSERT_EQ(modbus_write_registers(c.ctx(), 105, 2, remount_y_minus), 2);
  ASSERT_EQ(modbus_write_register(c.ctx(), 100, 7), 1);
  std::this_thread::sleep_for(100ms);
  {
    SCOPED_TRACE("re-mounted y-");
    check(read_rates(pty, 700ms), 1, -1.0);
  }
  const std::uint16_t remount_z_plus[2] = {2, 1};
  ASSERT_EQ(modbus_write_registers(c.ctx(), 105, 2, remount_z_plus), 2);
  ASSERT_EQ(modbus_write_register(c.ctx(), 100, 7), 1);
  std::this_thread::sleep_for(100ms);
  {
    SCOPED_TRACE("re-mounted z+");
    check(read_rates(pty, 700ms), 2, 1.0);
  }
  // Out of range: ignored, the mounting stays z+.
  const std::uint16_t bad[2] = {3, 1};
  ASSERT_EQ(modbus_write_registers(c.ctx(), 105, 2, bad), 2);
  ASSERT_EQ(modbus_write_register(c.ctx(), 100, 7), 1);
  std::this_thread::sleep_for(100ms);
  {
    SCOPED_TRACE("bad axis ignored");
    check(read_rates(pty, 500ms), 2, 1.0);
  }
  ASSERT_EQ(c.input(tp::state), 1) << "the sweep was still running throughout";
}

TEST(BenchsimImuCan, SeqpacketCarriesWholeCanFramesThatAssembleIntoSamples) {
  ScratchDir dir;
  LiveBenchsim sim(short_scenario().dump(), dir);
  const int fd = socket(AF_UNIX, SOCK_SEQPACKET, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  const std::string path = sim.endpoints().at("imu_can_socket");
  std::strncpy(addr.sun_path, path.c_str(), sizeof addr.sun_path - 1);
  ASSERT_EQ(connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
  drivers::CanSampleAssembler assembler(drivers::CanImuLayout::default_can());
  int packets = 0;
  for (int i = 0; i < 900; ++i) {
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, 500) <= 0) break;
    can_frame f{};
    ASSERT_EQ(recv(fd, &f, sizeof f, 0), static_cast<ssize_t>(sizeof(can_frame)));
    ++packets;
    EXPECT_EQ(f.can_dlc, 8);
    assembler.push(f);
  }
  close(fd);
  EXPECT_EQ(packets, 900);
  EXPECT_GE(assembler.stats().samples_ok, 290u);
  EXPECT_EQ(assembler.stats().unknown_id, 0u);
  EXPECT_EQ(assembler.stats().lost_samples, 0u);
}

std::string read_attr(const std::string& dir, const std::string& rel) {
  std::ifstream in(dir + "/" + rel);
  std::string s;
  std::getline(in, s);
  return s;
}

struct IioCapture {
  std::vector<std::int64_t> raw, t_ns;
};

IioCapture capture_iio(const nlohmann::json& ep, std::chrono::milliseconds duration) {
  const std::string dir = ep.at("iio_dir");
  std::vector<drivers::IioChannel> ch;
  ch.push_back({"voltage0",
                static_cast<std::uint32_t>(std::stoul(read_attr(dir, "scan_elements/in_voltage0_index"))),
                drivers::parse_iio_scan_type(read_attr(dir, "scan_elements/in_voltage0_type"))});
  ch.push_back({"timestamp",
                static_cast<std::uint32_t>(std::stoul(read_attr(dir, "scan_elements/in_timestamp_index"))),
                drivers::parse_iio_scan_type(read_attr(dir, "scan_elements/in_timestamp_type"))});
  drivers::IioScanLayout layout(ch);
  std::ofstream(dir + "/buffer/enable") << "1\n";
  const int fd = open(ep.at("iio_device").get<std::string>().c_str(), O_RDONLY | O_NONBLOCK);
  if (fd < 0) throw std::runtime_error("open iio device");
  std::vector<std::uint8_t> bytes;
  std::uint8_t buf[8192];
  const auto end = std::chrono::steady_clock::now() + duration;
  while (std::chrono::steady_clock::now() < end) {
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, 50) <= 0) continue;
    const ssize_t r = read(fd, buf, sizeof buf);
    if (r > 0) bytes.insert(bytes.end(), buf, buf + r);
  }
  close(fd);
  IioCapture c;
  for (std::size_t i = 0; i + layout.scan_bytes() <= bytes.size(); i += layout.scan_bytes()) {
    std::int64_t v[2];
    layout.decode(&bytes[i], v);
    c.raw.push_back(v[0]);
    c.t_ns.push_back(v[1]);
  }
  return c;
}

TEST(BenchsimIio, DirectoryDescribesTheAdcAndTheFifoStreamsTimestampedScans) {
  ScratchDir dir;
  LiveBenchsim sim(short_scenario().dump(), dir);
  const std::string iio = sim.endpoints().at("iio_dir");
  EXPECT_EQ(read_attr(iio, "sampling_frequency"), "2000");
  EXPECT_EQ(read_attr(iio, "current_timestamp_clock"), "monotonic");
  EXPECT_EQ(read_attr(iio, "scan_elements/in_voltage0_type"), "le:s16/16>>0");
  EXPECT_NEAR(std::stod(read_attr(iio, "in_voltage0_scale")), 20000.0 / 65536.0, 1e-6);
  const IioCapture c = capture_iio(sim.endpoints(), 800ms);
  ASSERT_GT(c.t_ns.size(), 500u);
  for (std::size_t i = 1; i < c.t_ns.size(); ++i)
    ASSERT_EQ(c.t_ns[i] - c.t_ns[i - 1], 500'000) << "2 kHz, no gaps, at scan " << i;
  const std::int64_t now_ns = drivers::monotonic_ns();
  EXPECT_LT(c.t_ns.back(), now_ns);
  EXPECT_GT(c.t_ns.back(), now_ns - 5'000'000'000LL) << "CLOCK_MONOTONIC timestamps";
}

TEST(BenchsimIio, OverrunLosesScansAsAGapInTimestamps) {
  ScratchDir dir;
  auto j = short_scenario();
  j["faults"] = {{"adc", {{"overrun_at_s", 0.6}, {"overrun_s", 0.1}}}};
  LiveBenchsim sim(j.dump(), dir);
  const IioCapture c = capture_iio(sim.endpoints(), 1200ms);
  std::int64_t max_gap = 0;
  for (std::size_t i = 1; i < c.t_ns.size(); ++i) max_gap = std::max(max_gap, c.t_ns[i] - c.t_ns[i - 1]);
  EXPECT_NEAR(static_cast<double>(max_gap), 0.1e9, 1e6);
}

TEST(BenchsimLive, SigtermExitsCleanlyAndWritesTruth) {
  ScratchDir dir;
  LiveBenchsim sim(short_scenario().dump(), dir);
  const std::string truth = sim.endpoints().at("truth");
  const auto t = nlohmann::json::parse(std::ifstream(truth));
  EXPECT_FALSE(t.at("points").empty());
  EXPECT_TRUE(t.at("live").contains("epoch_monotonic_ns"));
  EXPECT_EQ(sim.terminate(), 0);
  EXPECT_NE(sim.stderr_text().find("lateness"), std::string::npos);
}

}  // namespace
}  // namespace sweepbench::sim::testing
