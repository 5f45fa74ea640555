// benchsim's scenario-driven faults, each observed from the client side by an independent
// client: libmodbus for Modbus faults by request number, a pty reader with the codec's
// reference decoder for IMU stalls and garbage between frames, a SEQPACKET reader for CAN
// drops, stalls and the closed socket. A few seconds each. Timers jitter by milliseconds on a
// loaded machine, so what is asserted is what the client sees (counters, byte patterns,
// errors), never a deadline; a stall is checked as a lower bound on a reply's delay only.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <linux/can.h>
#include <modbus/modbus.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <termios.h>
#include <unistd.h>

#include <cctype>
#include <chrono>
#include <cstring>
#include <map>
#include <optional>
#include <thread>

#include "drivers/imu_frame_codec.h"
#include "tests/sim/benchsim_process.h"

namespace sweepbench::sim::testing {
namespace {

using namespace std::chrono_literals;

modbus_t* connect_modbus(const nlohmann::json& ep) {
  modbus_t* ctx = modbus_new_tcp(ep.at("modbus_tcp").at("host").get<std::string>().c_str(),
                                 ep.at("modbus_tcp").at("port").get<int>());
  modbus_set_slave(ctx, 1);
  modbus_set_response_timeout(ctx, 5, 0);
  modbus_set_error_recovery(ctx, MODBUS_ERROR_RECOVERY_NONE);
  if (modbus_connect(ctx) != 0) throw std::runtime_error("modbus connect failed");
  return ctx;
}

TEST(BenchsimFaults, ModbusExceptionStallAndDropByRequestNumber) {
  ScratchDir dir;
  auto j = short_scenario();
  j["faults"] = {{"modbus",
                  {{"exception_at_request", 3},
                   {"exception_code", 2},
                   {"stall_at_request", 5},
                   {"stall_s", 0.6},
                   {"drop_at_request", 7}}}};
  LiveBenchsim sim(j.dump(), dir);
  modbus_t* c = connect_modbus(sim.endpoints());
  std::uint16_t r[2];
  EXPECT_EQ(modbus_read_input_registers(c, 0, 2, r), 2) << "request 1";
  EXPECT_EQ(modbus_read_registers(c, 0, 2, r), 2) << "request 2";
  EXPECT_EQ(modbus_read_input_registers(c, 0, 2, r), -1) << "request 3: exception";
  EXPECT_EQ(errno, EMBXILADD) << modbus_strerror(errno);
  EXPECT_EQ(modbus_read_input_registers(c, 0, 2, r), 2) << "request 4: served again";

  // Request 5 is answered, but only after the stall (a lower bound: timers are only late).
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(modbus_read_input_registers(c, 0, 2, r), 2) << "request 5: stalled, then answered";
  const double waited_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_GE(waited_s, 0.55);
  EXPECT_EQ(modbus_read_input_registers(c, 0, 2, r), 2) << "request 6";

  EXPECT_EQ(modbus_read_input_registers(c, 0, 2, r), -1) << "request 7: connection dropped";
  EXPECT_EQ(modbus_read_input_registers(c, 0, 2, r), -1) << "the dropped connection stays closed";
  modbus_close(c);
  modbus_free(c);

  // Only those requests: a new connection is served normally from request 9 on.
  modbus_t* c2 = connect_modbus(sim.endpoints());
  for (int i = 0; i < 5; ++i) EXPECT_EQ(modbus_read_input_registers(c2, 0, 2, r), 2) << i;
  modbus_close(c2);
  modbus_free(c2);
  EXPECT_EQ(sim.terminate(), 0);
}

// A frame as a plain pty reader sees it: counter, arrival, and how many bytes before it were
// not part of any good frame.
struct SeenFrame {
  std::uint16_t counter;
  std::size_t junk_before;
};

std::vector<SeenFrame> read_frames(const std::string& path, std::chrono::milliseconds duration) {
  const int fd = open(path.c_str(), O_RDONLY | O_NOCTTY | O_NONBLOCK);
  if (fd < 0) throw std::runtime_error("open " + path);
  tcflush(fd, TCIFLUSH);
  std::vector<std::uint8_t> bytes;
  std::uint8_t buf[4096];
  const auto end = std::chrono::steady_clock::now() + duration;
  while (std::chrono::steady_clock::now() < end) {
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, 50) <= 0) continue;
    const ssize_t r = read(fd, buf, sizeof buf);
    if (r <= 0) break;
    bytes.insert(bytes.end(), buf, buf + r);
  }
  close(fd);
  std::vector<SeenFrame> frames;
  std::size_t junk = 0;
  for (std::size_t i = 0; i + 20 <= bytes.size();) {
    if (const auto f = drivers::reference_decode(&bytes[i])) {
      frames.push_back({static_cast<std::uint16_t>(f->counter), junk});
      junk = 0;
      i += 20;
    } else {
      ++junk;
      ++i;
    }
  }
  return frames;
}

// The number after the first "<name> " that is followed by digits in benchsim's stderr.
std::uint64_t stderr_counter(const std::string& err, const std::string& name) {
  const std::string key = name + " ";
  for (auto at = err.find(key); at != std::string::npos; at = err.find(key, at + 1)) {
    const std::size_t digits = at + key.size();
    if (digits < err.size() && std::isdigit(static_cast<unsigned char>(err[digits])))
      return std::stoull(err.substr(digits));
  }
  throw std::runtime_error("no '" + name + "' in benchsim's stderr: " + err);
}

TEST(BenchsimFaults, ImuSerialStallIsOneCounterGapOfTheStalledFrames) {
  ScratchDir dir;
  auto j = short_scenario();
  j["faults"] = {{"imu_serial", {{"stall_at_s", 1.0}, {"stall_s", 0.5}}}};
  LiveBenchsim sim(j.dump(), dir);
  const auto frames = read_frames(sim.endpoints().at("imu_serial_pty"), 2200ms);
  ASSERT_EQ(sim.terminate(), 0);
  ASSERT_GT(frames.size(), 300u);
  std::vector<int> gaps;
  for (std::size_t i = 1; i < frames.size(); ++i) {
    const auto step = static_cast<std::uint16_t>(frames[i].counter - frames[i - 1].counter);
    if (step != 1) gaps.push_back(step - 1);
    EXPECT_EQ(frames[i].junk_before, 0u) << "a stall sends nothing, not a cut frame";
  }
  // The reader opened well before 1 s and read past 1.5 s: one gap, exactly the frames benchsim
  // says it held back (0.5 s at 400 Hz, give or take the frames a late tick moved across the
  // window's edges).
  ASSERT_EQ(gaps.size(), 1u);
  const std::uint64_t stalled = stderr_counter(sim.stderr_text(), "stalled");
  EXPECT_EQ(static_cast<std::uint64_t>(gaps[0]), stalled);
  EXPECT_GT(gaps[0], 150);
  EXPECT_LT(gaps[0], 250);
}

TEST(BenchsimFaults, ImuSerialGarbageBetweenFramesIsSkippedAndNoFrameIsLost) {
  ScratchDir dir;
  auto j = short_scenario();
  j["faults"] = {{"imu_serial", {{"garbage_every_n", 4}, {"garbage_bytes", 11}}}};
  LiveBenchsim sim(j.dump(), dir);
  const auto frames = read_frames(sim.endpoints().at("imu_serial_pty"), 1000ms);
  ASSERT_GT(frames.size(), 200u);
  int with_garbage = 0;
  for (std::size_t i = 1; i < frames.size(); ++i) {
    ASSERT_EQ(static_cast<std::uint16_t>(frames[i].counter - frames[i - 1].counter), 1)
        << "garbage must not cost a frame, at " << i;
    // Frame n = output index + 1 = counter + 1 (well before the counter wraps).
    const bool garbage = (frames[i].counter + 1) % 4 == 0;
    EXPECT_EQ(frames[i].junk_before, garbage ? 11u : 0u) << "counter " << frames[i].counter;
    with_garbage += garbage;
  }
  EXPECT_GT(with_garbage, 50);
}

int connect_can(const std::string& path) {
  const int fd = socket(AF_UNIX, SOCK_SEQPACKET, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::strncpy(addr.sun_path, path.c_str(), sizeof addr.sun_path - 1);
  if (connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0)
    throw std::runtime_error("connect " + path);
  return fd;
}

TEST(BenchsimFaults, CanDropsEveryNthSampleStallsThenClosesTheSocket) {
  ScratchDir dir;
  auto j = short_scenario();
  j["faults"] = {
      {"imu_can",
       {{"drop_every_n", 10}, {"stall_at_s", 1.0}, {"stall_s", 0.4}, {"close_at_s", 2.2}}}};
  LiveBenchsim sim(j.dump(), dir);
  const int fd = connect_can(sim.endpoints().at("imu_can_socket"));
  // Counters seen per CAN id (x, y, z of the default layout).
  std::map<canid_t, std::vector<std::uint16_t>> seen;
  bool eof = false;
  int bad = 0;
  const auto give_up = std::chrono::steady_clock::now() + 8s;  // not asserted: a safety net
  while (!eof && std::chrono::steady_clock::now() < give_up) {
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, 100) <= 0) continue;
    can_frame f{};
    const ssize_t r = recv(fd, &f, sizeof f, 0);
    if (r == 0) {
      eof = true;
      break;
    }
    ASSERT_EQ(r, static_cast<ssize_t>(sizeof f)) << "one whole can_frame per packet";
    if (f.can_dlc != 8) ++bad;
    seen[f.can_id & CAN_SFF_MASK].push_back(
        static_cast<std::uint16_t>(f.data[0] | (f.data[1] << 8)));
  }
  close(fd);
  EXPECT_TRUE(eof) << "close_at_s ends the stream for the client";
  EXPECT_EQ(bad, 0);
  ASSERT_EQ(seen.size(), 3u);
  for (const auto& [id, counters] : seen) {
    ASSERT_GT(counters.size(), 300u) << std::hex << id;
    int single_drops = 0, long_gaps = 0;
    for (std::size_t i = 1; i < counters.size(); ++i) {
      const auto step = static_cast<std::uint16_t>(counters[i] - counters[i - 1]);
      ASSERT_GE(step, 1) << "counters only increase";
      if (step == 2) {
        // Sample n = counter + 1; every 10th is dropped.
        EXPECT_EQ((counters[i - 1] + 2) % 10, 0) << "dropped counter " << counters[i - 1] + 1;
        ++single_drops;
      } else if (step > 2) {
        ++long_gaps;
        // 0.4 s at 400 Hz, the drop pattern included; a late tick moves a few across the edges.
        EXPECT_GT(step, 120);
        EXPECT_LT(step, 220);
      }
      EXPECT_NE((counters[i] + 1) % 10, 0) << "counter " << counters[i] << " should be dropped";
    }
    EXPECT_EQ(long_gaps, 1) << "the stall, id " << std::hex << id;
    EXPECT_GT(single_drops, 30) << std::hex << id;
  }
  EXPECT_EQ(seen[0x101], seen[0x103]) << "a sample's three frames are dropped together";
  EXPECT_EQ(sim.terminate(), 0);
}

TEST(BenchsimFaults, CanCorruptFramesAreNotAScenarioFault) {
  // CAN frames carry no CRC past the controller (a corrupt frame never reaches a SocketCAN
  // reader), so the scenario has no corrupt_every_n for CAN; asking for it is a scenario error
  // naming the field, not a silent no-op.
  ScratchDir dir;
  auto j = short_scenario();
  j["faults"] = {{"imu_can", {{"corrupt_every_n", 5}}}};
  const auto file = dir.write("bad.json", j.dump());
  const RunResult r = run_benchsim(
      {"--scenario", file.string(), "--endpoints", (dir.path() / "ep.json").string()}, dir);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("faults.imu_can.corrupt_every_n"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace sweepbench::sim::testing
