// benchsim live with several IMUs on one table (scenario "imus"): the endpoints' "imus" list,
// every position's stream read by independent clients (each pty with the codec's decoder, each
// CAN bus's socket split by id offset into one assembler per position on it), each position's
// truth file against its stream's clock, the shared table, per-position faults, the magic
// registers that act on every position, and CAN positions on buses of their own (imus[i].
// can_bus: a socket each, carrying only its positions' frames). Real time, a few seconds each; no
// wall-clock deadline is asserted, only what the clients observe.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <linux/can.h>
#include <modbus/modbus.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <termios.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <thread>
#include <tuple>

#include "drivers/can_codec.h"
#include "drivers/imu_frame_codec.h"
#include "drivers/monotonic_clock.h"
#include "drivers/register_map.h"
#include "tests/sim/benchsim_process.h"
#include "tests/support/modbus_test_client.h"

namespace sweepbench::sim::testing {
namespace {

using namespace std::chrono_literals;
using json = nlohmann::json;
namespace fs = std::filesystem;
namespace tp = drivers::table_points;

// P1, P2 serial; P3, P4 CAN (offset 0x10); noise-free paper units with the same clock, so that
// the same output index carries the same value on every position.
json four_positions() {
  json j = short_scenario();
  j.erase("imu");
  j["transports"].erase("imu_can");
  j["imus"] = json::parse(R"([
    {"position": "P1", "serial_number": "S1", "transport": "serial"},
    {"position": "P2", "serial_number": "S2", "transport": "serial"},
    {"position": "P3", "serial_number": "S3", "transport": "can"},
    {"position": "P4", "serial_number": "S4", "transport": "can", "can_id_offset": 16}
  ])");
  return j;
}

// One position's decoded stream: (unwrapped counter, rates) per sample, and the decoder's or
// assembler's view of what was lost.
struct Stream {
  std::vector<std::uint32_t> counters;
  std::vector<std::array<double, 3>> rates;
  std::uint16_t last_wire_counter = 0;
  std::int64_t last_arrival_ns = 0;
  std::uint64_t lost = 0;
  std::uint64_t unknown_ids = 0;  // CAN: frames of no position of this bus
  // CAN: frames of this position's ids that came twice for a sample or after it was whole
  // (another sender of the same ids on this socket).
  std::uint64_t stray = 0;
  std::uint32_t max_gap() const {
    std::uint32_t g = 0;
    for (std::size_t i = 1; i < counters.size(); ++i)
      g = std::max(g, counters[i] - counters[i - 1]);
    return g;
  }
};

void add(Stream& s, const drivers::DecodedImuSample& d) {
  s.counters.push_back(d.counter_unwrapped);
  s.rates.push_back({d.wire.rate_dps[0], d.wire.rate_dps[1], d.wire.rate_dps[2]});
  s.last_wire_counter = static_cast<std::uint16_t>(d.wire.counter);
  s.last_arrival_ns = drivers::monotonic_ns();
}

int open_pty(const std::string& path) {
  const int fd = open(path.c_str(), O_RDONLY | O_NOCTTY | O_NONBLOCK);
  if (fd < 0) throw std::runtime_error("open " + path);
  tcflush(fd, TCIFLUSH);  // what queued before we opened is stale
  return fd;
}

int connect_seqpacket(const std::string& path) {
  const int fd = socket(AF_UNIX, SOCK_SEQPACKET, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::strncpy(addr.sun_path, path.c_str(), sizeof addr.sun_path - 1);
  if (connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0)
    throw std::runtime_error("connect " + path);
  return fd;
}

// One client of one CAN socket and the assemblers of the positions the endpoints put on it.
struct CanClient {
  int fd = -1;
  std::vector<std::pair<std::string, drivers::CanSampleAssembler>> assemblers;
};

// Reads every position's stream at once for `duration` (calling `midway` once after `at`):
// each serial pty through the codec's decoder; one client per distinct CAN socket, whose
// frames are routed by id to the assembler of the position on that socket whose offset layout
// knows the id (a frame no position of that socket knows counts in its first position's
// unknown_ids).
std::map<std::string, Stream> capture(const json& imus, std::chrono::milliseconds duration,
                                      std::chrono::milliseconds at = 0ms,
                                      const std::function<void()>& midway = {}) {
  std::map<std::string, Stream> out;
  std::vector<pollfd> fds;
  std::vector<std::string> pty_position;
  std::vector<drivers::ImuFrameDecoder> decoders;
  std::vector<CanClient> cans;
  std::map<std::string, std::size_t> can_of_socket;
  for (const auto& e : imus) {
    const std::string p = e.at("position");
    out[p];
    if (e.contains("imu_serial_pty")) {
      fds.push_back({open_pty(e.at("imu_serial_pty")), POLLIN, 0});
      pty_position.push_back(p);
      decoders.emplace_back(drivers::ImuFrameLayout::default_serial());
    } else {
      const std::string socket = e.at("imu_can_socket");
      if (!can_of_socket.contains(socket)) {
        can_of_socket[socket] = cans.size();
        cans.push_back({connect_seqpacket(socket), {}});
      }
      cans[can_of_socket[socket]].assemblers.emplace_back(
          p, drivers::CanSampleAssembler(drivers::CanImuLayout::default_can().with_id_offset(
                 e.at("can_id_offset").get<std::uint32_t>())));
    }
  }
  for (const CanClient& c : cans) fds.push_back({c.fd, POLLIN, 0});
  const auto start = std::chrono::steady_clock::now();
  bool called = !midway;
  std::uint8_t buf[4096];
  while (std::chrono::steady_clock::now() < start + duration) {
    if (!called && std::chrono::steady_clock::now() >= start + at) {
      midway();
      called = true;
    }
    if (poll(fds.data(), fds.size(), 50) <= 0) continue;
    for (std::size_t i = 0; i < pty_position.size(); ++i) {
      if ((fds[i].revents & POLLIN) == 0) continue;
      const ssize_t r = read(fds[i].fd, buf, sizeof buf);
      if (r <= 0) continue;
      Stream& s = out[pty_position[i]];
      decoders[i].push(buf, static_cast<std::size_t>(r),
                       [&](const drivers::DecodedImuSample& d) { add(s, d); });
    }
    for (std::size_t j = 0; j < cans.size(); ++j) {
      if ((fds[pty_position.size() + j].revents & POLLIN) == 0) continue;
      CanClient& c = cans[j];
      can_frame f{};
      while (recv(c.fd, &f, sizeof f, MSG_DONTWAIT) == static_cast<ssize_t>(sizeof f)) {
        bool known = false;
        for (auto& [p, a] : c.assemblers) {
          if (a.layout().frame_index(f.can_id) < 0) continue;
          known = true;
          if (a.push(f)) add(out[p], a.sample());
        }
        if (!known) ++out[c.assemblers.front().first].unknown_ids;
      }
    }
  }
  for (std::size_t i = 0; i < pty_position.size(); ++i) {
    close(fds[i].fd);
    out[pty_position[i]].lost = decoders[i].stats().lost_samples + decoders[i].stats().bad_crc;
  }
  for (CanClient& c : cans) {
    for (auto& [p, a] : c.assemblers) {
      out[p].lost = a.stats().lost_samples + a.stats().incomplete_samples;
      out[p].stray = a.stats().duplicate_frames + a.stats().late_frames;
    }
    close(c.fd);
  }
  return out;
}

TEST(BenchsimImus, EndpointsListEveryPositionAndItsTruthInScenarioOrder) {
  ScratchDir dir;
  json j = four_positions();
  j["imus"][1]["clock"] = {{"offset_s", 0.0003}, {"drift_ppm", 40}};
  j["imus"][2]["model"] = "ideal";
  LiveBenchsim sim(j.dump(), dir);
  const json& ep = sim.endpoints();
  EXPECT_FALSE(ep.contains("truth")) << "per position only";
  EXPECT_FALSE(ep.contains("imu_serial_pty"));
  ASSERT_TRUE(ep.contains("imu_can_socket")) << ep.dump();
  EXPECT_TRUE(ep.contains("modbus_tcp"));
  EXPECT_TRUE(ep.contains("iio_dir"));
  ASSERT_EQ(sim.imus().size(), 4u);
  const char* names[] = {"P1", "P2", "P3", "P4"};
  std::vector<json> truths;
  for (std::size_t i = 0; i < 4; ++i) {
    const json& e = sim.imus()[i];
    EXPECT_EQ(e.at("position"), names[i]);
    EXPECT_EQ(e.at("serial_number"), "S" + std::to_string(i + 1));
    EXPECT_EQ(e.contains("imu_serial_pty"), i < 2);
    EXPECT_EQ(e.contains("imu_can_socket"), i >= 2);
    EXPECT_EQ(e.contains("can_id_offset"), i >= 2);
    if (i >= 2) {
      EXPECT_EQ(e.at("imu_can_socket"), ep.at("imu_can_socket")) << "one bus";
    }
    truths.push_back(json::parse(std::ifstream(e.at("truth").get<std::string>())));
    EXPECT_EQ(truths.back().at("points").size(), 400u);
  }
  EXPECT_NE(sim.imus()[0].at("imu_serial_pty"), sim.imus()[1].at("imu_serial_pty"));
  EXPECT_EQ(sim.imu("P4").at("can_id_offset"), 16);
  // Each truth is its position's chain and clock.
  EXPECT_NEAR(truths[0]["live"]["imu_output_period_ns"].get<double>(), 2.5e6, 1e-6);
  EXPECT_NEAR(truths[1]["live"]["imu_output_period_ns"].get<double>(), 2.5e6 * (1 + 40e-6), 1e-6);
  EXPECT_EQ(truths[1]["live"]["imu_counter0_monotonic_ns"].get<std::int64_t>() -
                truths[0]["live"]["imu_counter0_monotonic_ns"].get<std::int64_t>(),
            300'000);
  EXPECT_EQ(truths[0]["points"], truths[3]["points"]) << "same model and clock";
  EXPECT_NE(truths[0]["points"], truths[2]["points"]) << "P3 is ideal";
  EXPECT_EQ(sim.terminate(), 0);
  const std::string err = sim.stderr_text();
  for (const char* p : names)
    EXPECT_NE(err.find(std::string("\"device\":\"imu\",\"position\":\"") + p + "\""),
              std::string::npos)
        << err;
  EXPECT_NE(err.find("benchsim: imu_serial position P2 frames_sent"), std::string::npos) << err;
  EXPECT_NE(err.find("benchsim: imu_can position P4 samples_sent"), std::string::npos) << err;
  EXPECT_NE(err.find("benchsim: imu_can bus (default) socket " +
                     ep.at("imu_can_socket").get<std::string>() +
                     " positions P3,P4 nominal_frames_per_s 2400\n"),
            std::string::npos)
      << "2 positions x 3 frames x 400 Hz: " << err;
}

TEST(BenchsimImus, EveryPositionStreamsWholeSamplesOnItsOwnTransportAndClock) {
  ScratchDir dir;
  LiveBenchsim sim(four_positions().dump(), dir);
  const auto streams = capture(sim.imus(), 1200ms);
  for (const auto& e : sim.imus()) {
    const std::string p = e.at("position");
    const Stream& s = streams.at(p);
    SCOPED_TRACE(p);
    EXPECT_GT(s.counters.size(), 250u) << "400 Hz for about a second";
    EXPECT_EQ(s.lost, 0u);
    EXPECT_EQ(s.unknown_ids, 0u);
    EXPECT_EQ(s.max_gap(), 1u);
    // The truth's clock puts the newest sample at or before its arrival, and not long before.
    const json truth = json::parse(std::ifstream(e.at("truth").get<std::string>()));
    const double period_ns = truth["live"]["imu_output_period_ns"];
    const auto c0 = truth["live"]["imu_counter0_monotonic_ns"].get<std::int64_t>();
    const std::int64_t newest_ns = c0 + static_cast<std::int64_t>(s.last_wire_counter * period_ns);
    EXPECT_LE(newest_ns, s.last_arrival_ns);
    EXPECT_GT(newest_ns, s.last_arrival_ns - 2'000'000'000) << "the counter is on this clock";
  }
}

TEST(BenchsimImus, EveryPositionSeesTheSameTable) {
  ScratchDir dir;
  LiveBenchsim sim(four_positions().dump(), dir);
  ModbusClient c(sim.endpoints());
  c.sweep_parameters(2, 20, 3.0, 20, 1);
  c.write(tp::command, 1);
  ASSERT_EQ(c.wait_state(1, 2000ms), 1);
  std::this_thread::sleep_for(300ms);
  const auto streams = capture(sim.imus(), 1000ms);
  // Same model, same clock, no noise: equal values at equal counters, whichever transport.
  const Stream& p1 = streams.at("P1");
  double sum_sq = 0;
  int compared = 0;
  for (const char* other : {"P2", "P3", "P4"}) {
    const Stream& q = streams.at(other);
    std::map<std::uint32_t, double> by_counter;
    for (std::size_t i = 0; i < q.counters.size(); ++i) by_counter[q.counters[i]] = q.rates[i][0];
    for (std::size_t i = 0; i < p1.counters.size(); ++i) {
      const auto it = by_counter.find(p1.counters[i]);
      if (it == by_counter.end()) continue;
      ASSERT_NEAR(it->second, p1.rates[i][0], 1.5e-6) << other << " counter " << p1.counters[i];
      sum_sq += p1.rates[i][0] * p1.rates[i][0];
      ++compared;
    }
  }
  ASSERT_GT(compared, 600);
  EXPECT_GT(std::sqrt(sum_sq / compared), 5.0) << "the table moves";
}

TEST(BenchsimImus, APositionsFaultsAffectOnlyThatPosition) {
  ScratchDir dir;
  json j = four_positions();
  j["imus"][1]["faults"] = {{"stall_at_s", 1.2}, {"stall_s", 0.5}};
  j["imus"][3]["faults"] = {{"drop_every_n", 10}};
  LiveBenchsim sim(j.dump(), dir);
  const auto streams = capture(sim.imus(), 2600ms);
  EXPECT_EQ(streams.at("P1").max_gap(), 1u) << "P1 flows through P2's stall";
  EXPECT_EQ(streams.at("P1").lost, 0u);
  EXPECT_GE(streams.at("P2").max_gap(), 150u) << "0.5 s of 400 Hz not sent";
  EXPECT_GT(streams.at("P2").counters.size(), 300u) << "before and after the stall";
  EXPECT_EQ(streams.at("P3").max_gap(), 1u) << "P3 shares P4's bus, not its fault";
  EXPECT_EQ(streams.at("P3").lost, 0u);
  const Stream& p4 = streams.at("P4");
  EXPECT_GT(p4.lost, 40u) << "every 10th sample";
  EXPECT_EQ(p4.max_gap(), 2u);
  EXPECT_EQ(sim.terminate(), 0);
  const std::string err = sim.stderr_text();
  EXPECT_NE(err.find("imu_serial position P1 frames_sent"), std::string::npos);
  EXPECT_EQ(err.find("imu_serial position P2 frames_sent 0 "), std::string::npos);
  EXPECT_NE(err.find("imu_can position P3 samples_sent"), std::string::npos);
  const auto p1_line = err.substr(err.find("imu_serial position P1"));
  EXPECT_NE(p1_line.find("stalled 0\n"), std::string::npos) << err;
  const auto p3_line = err.substr(err.find("imu_can position P3"));
  EXPECT_NE(p3_line.find("dropped_by_fault 0\n"), std::string::npos) << err;
  const auto p4_line = err.substr(err.find("imu_can position P4"));
  EXPECT_EQ(p4_line.find("dropped_by_fault 0\n"), std::string::npos) << err;
}

TEST(BenchsimImus, TheImuStallRegisterSilencesEveryPosition) {
  ScratchDir dir;
  LiveBenchsim sim(four_positions().dump(), dir);
  ModbusClient c(sim.endpoints());
  const auto streams = capture(sim.imus(), 1800ms, 500ms, [&] {
    ASSERT_EQ(modbus_write_register(c.ctx(), 104, 400), 1);  // 400 ms
    ASSERT_EQ(modbus_write_register(c.ctx(), 100, 6), 1);
  });
  for (const char* p : {"P1", "P2", "P3", "P4"}) {
    EXPECT_GE(streams.at(p).max_gap(), 120u) << p;
    EXPECT_GT(streams.at(p).counters.size(), 200u) << p << " flows before and after";
  }
}

TEST(BenchsimImus, RemountMovesTheTableRateToTheNewAxisOnEveryPosition) {
  ScratchDir dir;
  LiveBenchsim sim(four_positions().dump(), dir);
  ModbusClient c(sim.endpoints());
  c.sweep_parameters(2, 20, 6.0, 20, 1);
  c.write(tp::command, 1);
  ASSERT_EQ(c.wait_state(1, 2000ms), 1);
  const std::uint16_t y_minus[2] = {1, 0};
  ASSERT_EQ(modbus_write_registers(c.ctx(), 105, 2, y_minus), 2);
  ASSERT_EQ(modbus_write_register(c.ctx(), 100, 7), 1);
  std::this_thread::sleep_for(300ms);
  const auto streams = capture(sim.imus(), 800ms);
  for (const char* p : {"P1", "P2", "P3", "P4"}) {
    const Stream& s = streams.at(p);
    ASSERT_GT(s.rates.size(), 200u) << p;
    double y_sq = 0;
    for (const auto& r : s.rates) {
      ASSERT_EQ(r[0], 0.0) << p << ": no cross coupling, no noise";
      y_sq += r[1] * r[1];
    }
    EXPECT_GT(std::sqrt(y_sq / static_cast<double>(s.rates.size())), 5.0)
        << p << ": the table rate is on y";
  }
  ASSERT_EQ(c.input(tp::state), 1) << "the sweep was still running";
}

// four_positions() with P3 on bus "can1", P4 on bus "can2" and a fifth position P5 on the
// default bus with P3's ids (both offset 0): three buses of one position each.
json three_buses() {
  json j = four_positions();
  j["imus"][2]["can_bus"] = "can1";
  j["imus"][3]["can_bus"] = "can2";
  j["imus"].push_back({{"position", "P5"}, {"serial_number", "S5"}, {"transport", "can"}});
  return j;
}

TEST(BenchsimImus, EachCanBusIsASocketOfItsOwnCarryingOnlyItsPositionsFrames) {
  ScratchDir dir;
  LiveBenchsim sim(three_buses().dump(), dir);
  const fs::path p3 = sim.imu("P3").at("imu_can_socket").get<std::string>();
  const fs::path p4 = sim.imu("P4").at("imu_can_socket").get<std::string>();
  const fs::path p5 = sim.imu("P5").at("imu_can_socket").get<std::string>();
  EXPECT_EQ(p3.filename(), "imu_can-can1.sock");
  EXPECT_EQ(p4.filename(), "imu_can-can2.sock");
  EXPECT_EQ(p5.filename(), "imu_can.sock");
  EXPECT_EQ(p3.parent_path(), p5.parent_path()) << "all in the run directory";
  EXPECT_EQ(p4.parent_path(), p5.parent_path());
  EXPECT_EQ(sim.endpoints().at("imu_can_socket"), p5.string()) << "the default bus's";
  EXPECT_EQ(sim.imu("P5").at("can_id_offset"), 0);
  EXPECT_EQ(sim.imu("P3").at("can_id_offset"), 0);

  // P4's ids (offset 0x10) on P3's or P5's socket, or the others' on P4's, would be unknown
  // there; P3's frames on P5's socket, or P5's on P3's, would come twice for each counter.
  const auto streams = capture(sim.imus(), 1200ms);
  for (const char* p : {"P3", "P4", "P5"}) {
    const Stream& s = streams.at(p);
    SCOPED_TRACE(p);
    EXPECT_GT(s.counters.size(), 250u) << "400 Hz for about a second";
    EXPECT_EQ(s.unknown_ids, 0u) << "no frame of another bus's position";
    EXPECT_EQ(s.stray, 0u) << "no second sender of these ids on this socket";
    EXPECT_EQ(s.lost, 0u);
    EXPECT_EQ(s.max_gap(), 1u);
  }
  EXPECT_EQ(sim.terminate(), 0);
  const std::string err = sim.stderr_text();
  const std::vector<std::tuple<std::string, fs::path, std::string>> buses = {
      {"can1", p3, "P3"}, {"can2", p4, "P4"}, {"(default)", p5, "P5"}};
  for (const auto& [bus, socket, position] : buses)
    EXPECT_NE(err.find("benchsim: imu_can bus " + bus + " socket " + socket.string() +
                       " positions " + position + " nominal_frames_per_s 1200\n"),
              std::string::npos)
        << err;
}

TEST(BenchsimImus, WithoutADefaultBusTheTopLevelCanSocketIsTheFirstCanPositions) {
  ScratchDir dir;
  json j = four_positions();
  j["imus"][2]["can_bus"] = "second";
  j["imus"][3]["can_bus"] = "first";
  LiveBenchsim sim(j.dump(), dir);
  const fs::path p3 = sim.imu("P3").at("imu_can_socket").get<std::string>();
  const fs::path p4 = sim.imu("P4").at("imu_can_socket").get<std::string>();
  EXPECT_EQ(p3.filename(), "imu_can-second.sock");
  EXPECT_EQ(p4.filename(), "imu_can-first.sock");
  EXPECT_EQ(sim.endpoints().at("imu_can_socket"), p3.string());
  EXPECT_FALSE(fs::exists(p3.parent_path() / "imu_can.sock")) << "no position on the default bus";
}

}  // namespace
}  // namespace sweepbench::sim::testing
