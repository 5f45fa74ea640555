// TableDriver against benchsim's table through the real transports (Modbus TCP, and RTU on
// benchsim's pty), with an independent libmodbus client checking what the table really did.
#include <gtest/gtest.h>
#include <modbus/modbus.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <mutex>
#include <thread>
#include <utility>
#include <vector>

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

constexpr double kPi = 3.141592653589793;

// short_scenario() (limits: 5 deg, 300 deg/s, 1e5 deg/s^2, 100 Hz) with the table on TCP and
// RTU and nothing else we do not need.
std::string table_scenario(nlohmann::json faults = nullptr) {
  nlohmann::json s = sim::testing::short_scenario();
  s["transports"] = {{"modbus_tcp", nlohmann::json::object()},
                     {"modbus_rtu", nlohmann::json::object()},
                     {"imu_serial", false},
                     {"iio", false},
                     {"gpio", nlohmann::json::object()}};
  if (!faults.is_null()) s["faults"] = faults;
  return s.dump();
}

TableDriverConfig tcp_config(const LiveBenchsim& sim) {
  TableDriverConfig c;
  c.transport = TableDriverConfig::Transport::tcp;
  c.host = sim.endpoints().at("modbus_tcp").at("host").get<std::string>();
  c.port = sim.endpoints().at("modbus_tcp").at("port").get<int>();
  c.register_map_file = std::string(SWEEPBENCH_SOURCE_DIR) + "/config/tables/generic.json";
  return c;
}

TableDriverConfig rtu_config(const LiveBenchsim& sim) {
  TableDriverConfig c;
  c.transport = TableDriverConfig::Transport::rtu;
  c.serial_device = sim.endpoints().at("modbus_rtu_pty").get<std::string>();
  c.baud = 115200;
  c.parity = 'E';  // a pty ignores it; the driver must still pass it to libmodbus
  c.response_timeout_ms = 500;
  // Above the 500 ms response timeout (configure() requires it), with room for one lost reply.
  c.keepalive_timeout_ms = 1500;
  return c;
}

SweepCommand short_sweep(double duration_s = 2.0) {
  SweepCommand s;
  s.mode = SweepModeCode::logarithmic;
  s.amplitude_unit = AmplitudeUnitCode::dps;
  s.f_start_hz = 2;
  s.f_end_hz = 20;
  s.duration_s = duration_s;
  s.amplitude = 20;  // angle 1.59 deg at 2 Hz, accel 2513 deg/s^2 at 20 Hz
  s.preroll_s = 0.2;
  s.postroll_s = 0.2;
  return s;
}

template <typename Pred>
bool wait_for(Pred pred, std::chrono::milliseconds timeout) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(10ms);
  }
  return pred();
}

bool contains(const std::string& s, const std::string& part) {
  return s.find(part) != std::string::npos;
}

// ---- pure ------------------------------------------------------------------------------------

TEST(SweepPeaks, FormulasForDegAndDpsAmplitudes) {
  SweepCommand s = short_sweep();
  s.amplitude_unit = AmplitudeUnitCode::deg;
  s.amplitude = 0.5;
  SweepPeaks p = sweep_peaks(s);
  EXPECT_DOUBLE_EQ(p.angle_deg, 0.5);
  EXPECT_NEAR(p.rate_dps, 0.5 * 2 * kPi * 20, 1e-9);
  EXPECT_NEAR(p.accel_dps2, 0.5 * std::pow(2 * kPi * 20, 2), 1e-6);
  s.amplitude_unit = AmplitudeUnitCode::dps;
  s.amplitude = 20;
  std::swap(s.f_start_hz, s.f_end_hz);  // a downward sweep peaks at the same ends
  p = sweep_peaks(s);
  EXPECT_NEAR(p.angle_deg, 20 / (2 * kPi * 2), 1e-12);
  EXPECT_DOUBLE_EQ(p.rate_dps, 20);
  EXPECT_NEAR(p.accel_dps2, 20 * 2 * kPi * 20, 1e-9);
  EXPECT_DOUBLE_EQ(p.f_max_hz, 20);
  MotionLimits lim;
  lim.max_accel_dps2 = 2000;
  EXPECT_TRUE(contains(check_sweep(s, lim), "peak acceleration 2513.27 deg/s^2 (at 20 Hz) "
                                            "exceeds max_accel_dps2 2000"))
      << check_sweep(s, lim);
  s.duration_s = std::nan("");
  EXPECT_TRUE(contains(check_sweep(s, MotionLimits{}), "duration_s"));
}

TEST(TableErrors, ModbusErrnoMapsToClearTextAndStatus) {
  EXPECT_TRUE(contains(TableDriver::modbus_error_text(EMBXILFUN), "illegal function"));
  EXPECT_TRUE(contains(TableDriver::modbus_error_text(EMBXILADD), "illegal data address"));
  EXPECT_EQ(TableDriver::modbus_error_status(ETIMEDOUT), IoStatus::timeout);
  EXPECT_EQ(TableDriver::modbus_error_status(ECONNRESET), IoStatus::disconnected);
  EXPECT_EQ(TableDriver::modbus_error_status(EMBBADCRC), IoStatus::bad_data);
  EXPECT_EQ(TableDriver::modbus_error_status(EMBXSFAIL), IoStatus::error);
}

// ---- TCP -------------------------------------------------------------------------------------

TEST(TableDriverTcp, ReadsEveryStatusFieldAndHeartbeatAdvances) {
  ScratchDir dir;
  LiveBenchsim sim(table_scenario(), dir);
  TableDriver table(tcp_config(sim));
  ASSERT_TRUE(table.configure().ok);
  EXPECT_EQ(table.state(), LifecycleState::inactive);
  TableSnapshot s;
  ASSERT_EQ(table.read_status(s), IoStatus::ok) << s.last_error;
  EXPECT_TRUE(s.connected);
  EXPECT_EQ(s.state, TableState::idle);
  EXPECT_EQ(s.fault_code, 0);
  EXPECT_EQ(s.current_freq_hz, 0.0);
  EXPECT_EQ(s.elapsed_s, 0.0);
  EXPECT_TRUE(std::isfinite(s.angle_deg));
  EXPECT_DOUBLE_EQ(s.table_limits.max_angle_deg, 5.0);
  EXPECT_DOUBLE_EQ(s.table_limits.max_rate_dps, 300.0);
  EXPECT_DOUBLE_EQ(s.table_limits.max_accel_dps2, 100000.0);
  EXPECT_DOUBLE_EQ(s.table_limits.f_max_hz, 100.0);
  const std::uint16_t hb0 = s.heartbeat;
  std::this_thread::sleep_for(350ms);
  ASSERT_EQ(table.read_status(s), IoStatus::ok);
  EXPECT_GE(static_cast<std::uint16_t>(s.heartbeat - hb0), 2);
  EXPECT_GE(table.counter(TableDriver::requests), 3u);
  EXPECT_EQ(table.counter(TableDriver::errors), 0u);
}

TEST(TableDriverTcp, ShortSweepRunsToDoneAndSnapshotFollows) {
  ScratchDir dir;
  LiveBenchsim sim(table_scenario(), dir);
  TableDriver table(tcp_config(sim));
  ASSERT_TRUE(table.configure().ok);
  ASSERT_TRUE(table.activate().ok);
  const DeviceStatus started = table.start_sweep(short_sweep(2.0));
  ASSERT_TRUE(started.ok) << started.message;
  ModbusClient c(sim.endpoints());
  EXPECT_EQ(c.input(tp::state), 1.0);
  double max_freq = 0;
  bool done = wait_for(
      [&] {
        const TableSnapshot s = table.snapshot();
        max_freq = std::max(max_freq, s.current_freq_hz);
        return s.state == TableState::done;
      },
      4000ms);
  ASSERT_TRUE(done) << "state " << table.snapshot().state_raw;
  EXPECT_GT(max_freq, 10.0);
  EXPECT_LE(max_freq, 20.0 + 1e-3);
  EXPECT_GT(table.snapshot().elapsed_s, 2.0);
  EXPECT_EQ(table.snapshot().fault_code, 0);
  EXPECT_FALSE(table.heartbeat_stalled());
  EXPECT_TRUE(table.deactivate().ok);
}

TEST(TableDriverTcp, RefusesSweepsBeyondLimitsBeforeWritingAnything) {
  ScratchDir dir;
  LiveBenchsim sim(table_scenario(), dir);
  TableDriverConfig cfg = tcp_config(sim);
  cfg.bench_limits.max_rate_dps = 15;  // stricter than the table's 300
  TableDriver table(cfg);
  ASSERT_TRUE(table.configure().ok);
  ModbusClient c(sim.endpoints());

  SweepCommand by_bench = short_sweep();  // 20 deg/s > the bench's 15
  DeviceStatus s = table.start_sweep(by_bench);
  EXPECT_FALSE(s.ok);
  EXPECT_TRUE(contains(s.message, "peak rate 20 deg/s")) << s.message;
  EXPECT_TRUE(contains(s.message, "max_rate_dps 15 (limit from bench config)")) << s.message;

  SweepCommand by_table = short_sweep();
  by_table.amplitude = 10;
  by_table.f_start_hz = 0.2;  // angle 10 / (2 pi 0.2) = 7.96 deg > 5
  s = table.start_sweep(by_table);
  EXPECT_FALSE(s.ok);
  EXPECT_TRUE(contains(s.message, "peak angle 7.95775 deg (at 0.2 Hz) exceeds max_angle_deg 5 "
                                  "(limit from table)"))
      << s.message;

  SweepCommand too_fast = short_sweep();
  too_fast.amplitude = 1;
  too_fast.f_end_hz = 150;
  s = table.start_sweep(too_fast);
  EXPECT_FALSE(s.ok);
  EXPECT_TRUE(contains(s.message, "frequency 150 Hz exceeds f_max_hz 100")) << s.message;

  SweepCommand accel = short_sweep();
  accel.amplitude_unit = AmplitudeUnitCode::deg;
  accel.amplitude = 4;
  accel.f_end_hz = 40;  // rate 1005 deg/s > 300
  s = table.start_sweep(accel);
  EXPECT_FALSE(s.ok);
  EXPECT_TRUE(contains(s.message, "max_rate_dps")) << s.message;

  // Nothing was written: the parameters still read as benchsim's initial zeros, the table
  // never left idle and has no fault.
  EXPECT_EQ(c.input(tp::state), 0);
  EXPECT_EQ(c.input(tp::fault_code), 0);
  std::uint16_t holding[22];
  ASSERT_EQ(modbus_read_registers(c.ctx(), 0, 22, holding), 22);
  for (int i = 0; i < 22; ++i) EXPECT_EQ(holding[i], 0) << "holding register " << i;
  EXPECT_EQ(table.counter(TableDriver::errors), 0u);
}

TEST(TableDriverTcp, TableRefusalIsReportedWithItsFaultCode) {
  ScratchDir dir;
  LiveBenchsim sim(table_scenario({{"table", {{"refuse_start", true}}}}), dir);
  TableDriver table(tcp_config(sim));
  ASSERT_TRUE(table.configure().ok);
  const DeviceStatus s = table.start_sweep(short_sweep());
  EXPECT_FALSE(s.ok);
  EXPECT_TRUE(contains(s.message, "refused the sweep: state fault, fault_code 7 (servo_fault)"))
      << s.message;
  TableSnapshot snap;
  ASSERT_EQ(table.read_status(snap), IoStatus::ok);
  EXPECT_EQ(snap.state, TableState::fault);
  // A faulted table must be reset before the next start.
  const DeviceStatus again = table.start_sweep(short_sweep());
  EXPECT_TRUE(contains(again.message, "the table is fault")) << again.message;
  ASSERT_TRUE(table.reset_fault().ok);
  ASSERT_EQ(table.read_status(snap), IoStatus::ok);
  EXPECT_EQ(snap.state, TableState::idle);
}

TEST(TableDriverTcp, MagicExceptionStallAndDropGiveClearErrorsAndRecover) {
  ScratchDir dir;
  LiveBenchsim sim(table_scenario(), dir);
  TableDriver table(tcp_config(sim));  // not activated: the next request is ours
  ASSERT_TRUE(table.configure().ok);
  ModbusClient c(sim.endpoints());
  TableSnapshot s;

  ASSERT_EQ(modbus_write_register(c.ctx(), 100, 1), 1);  // exception (code 4)
  EXPECT_EQ(table.read_status(s), IoStatus::error);
  EXPECT_TRUE(contains(s.last_error, "reading input registers 0..27"));
  EXPECT_TRUE(contains(s.last_error, "modbus exception 4 (slave device failure)")) << s.last_error;
  EXPECT_EQ(table.read_status(s), IoStatus::ok);

  ASSERT_EQ(modbus_write_register(c.ctx(), 101, 2), 1);  // illegal data address
  ASSERT_EQ(modbus_write_register(c.ctx(), 100, 1), 1);
  EXPECT_EQ(table.reset_fault().message.find("writing holding 'command' (address 0)") !=
                std::string::npos,
            true);
  ASSERT_EQ(modbus_write_register(c.ctx(), 101, 4), 1);

  ASSERT_EQ(modbus_write_register(c.ctx(), 102, 800), 1);  // stall 800 ms > 300 ms timeout
  ASSERT_EQ(modbus_write_register(c.ctx(), 100, 2), 1);
  EXPECT_EQ(table.read_status(s), IoStatus::timeout);
  EXPECT_TRUE(contains(s.last_error, "no reply within the response timeout")) << s.last_error;
  EXPECT_EQ(table.counter(TableDriver::timeouts), 1u);
  EXPECT_EQ(table.read_status(s), IoStatus::ok) << s.last_error;  // on a fresh connection

  const auto reconnects = table.counter(TableDriver::reconnects);
  ASSERT_EQ(modbus_write_register(c.ctx(), 100, 3), 1);  // drop the connection
  EXPECT_EQ(table.read_status(s), IoStatus::disconnected);
  EXPECT_TRUE(contains(s.last_error, "connection closed by the table")) << s.last_error;
  EXPECT_EQ(table.read_status(s), IoStatus::ok) << s.last_error;
  EXPECT_EQ(table.counter(TableDriver::reconnects), reconnects + 1);
  EXPECT_GE(table.counter(TableDriver::errors), 4u);
}

TEST(TableDriverTcp, PollThreadReconnectsAfterADroppedConnection) {
  ScratchDir dir;
  LiveBenchsim sim(table_scenario(), dir);
  TableDriver table(tcp_config(sim));
  ASSERT_TRUE(table.configure().ok);
  ASSERT_TRUE(table.activate().ok);
  ModbusClient c(sim.endpoints());
  ASSERT_EQ(modbus_write_register(c.ctx(), 100, 3), 1);  // the poll thread's next request
  EXPECT_TRUE(wait_for([&] { return table.counter(TableDriver::reconnects) >= 1; }, 2000ms));
  EXPECT_TRUE(wait_for([&] { return table.snapshot().io == IoStatus::ok; }, 1000ms));
  EXPECT_TRUE(table.snapshot().connected);
  EXPECT_FALSE(table.heartbeat_stalled());
  const auto counters = table.counters();
  EXPECT_EQ(counters[3].first, "reconnects");
  EXPECT_GE(counters[1].second, 1u) << "errors";
}

TEST(TableDriverTcp, ConnectRetriesWithBackoffThenNamesTheEndpoint) {
  TableDriverConfig cfg;
  cfg.host = "127.0.0.1";
  cfg.port = 1;  // nothing listens there
  cfg.connect_attempts = 3;
  cfg.backoff_initial_ms = 40;
  TableDriver table(cfg);
  const auto t0 = std::chrono::steady_clock::now();
  const DeviceStatus s = table.configure();
  const auto took = std::chrono::steady_clock::now() - t0;
  EXPECT_FALSE(s.ok);
  EXPECT_EQ(table.state(), LifecycleState::error);
  EXPECT_TRUE(contains(s.message, "table 'generic' @ tcp 127.0.0.1:1: connect failed (attempt 3 "
                                  "of 3)"))
      << s.message;
  EXPECT_GE(took, 120ms);  // 40 + 80 ms of backoff: the retries really waited
}

TEST(TableDriverTcp, HeartbeatStallAbortsAndStopsTheSweep) {
  ScratchDir dir;
  LiveBenchsim sim(table_scenario(), dir);
  TableDriverConfig cfg = tcp_config(sim);
  cfg.heartbeat_stall_ms = 400;
  TableDriver table(cfg);
  std::atomic<int> aborts{0};
  std::string reason;
  std::mutex m;
  table.set_abort_callback([&](const std::string& r) {
    std::lock_guard lock(m);
    reason = r;
    ++aborts;
  });
  ASSERT_TRUE(table.configure().ok);
  ASSERT_TRUE(table.activate().ok);
  ASSERT_TRUE(table.start_sweep(short_sweep(4.0)).ok);
  std::this_thread::sleep_for(300ms);
  EXPECT_FALSE(table.heartbeat_stalled()) << "a healthy heartbeat must not trip the watch";
  ModbusClient c(sim.endpoints());
  ASSERT_EQ(modbus_write_register(c.ctx(), 103, 1500), 1);
  ASSERT_EQ(modbus_write_register(c.ctx(), 100, 5), 1);  // freeze the heartbeat now
  ASSERT_TRUE(wait_for([&] { return aborts.load() == 1; }, 2000ms));
  {
    std::lock_guard lock(m);
    EXPECT_TRUE(contains(reason, "heartbeat (input 'heartbeat') stalled")) << reason;
  }
  EXPECT_TRUE(table.heartbeat_stalled());
  EXPECT_EQ(table.snapshot().io, IoStatus::timeout);
  EXPECT_EQ(table.counter(TableDriver::heartbeat_stalls), 1u);
  EXPECT_GE(table.counter(TableDriver::stops_sent), 1u);
  // The stop was really sent: the table ramps to idle, not to done (the sweep had seconds left).
  EXPECT_EQ(c.wait_state(0, 1500ms), 0);
  // Once the heartbeat moves again the snapshot recovers; the latch stays for the owner.
  EXPECT_TRUE(wait_for([&] { return !table.snapshot().heartbeat_stalled; }, 2000ms));
  EXPECT_TRUE(table.heartbeat_stalled());
  EXPECT_EQ(aborts.load(), 1);
}

TEST(TableDriverTcp, DestructorAndDeactivateStopTheTable) {
  ScratchDir dir;
  LiveBenchsim sim(table_scenario(), dir);
  ModbusClient c(sim.endpoints());
  {
    TableDriver table(tcp_config(sim));
    ASSERT_TRUE(table.configure().ok);
    ASSERT_TRUE(table.activate().ok);
    ASSERT_TRUE(table.start_sweep(short_sweep(4.0)).ok);
    std::this_thread::sleep_for(200ms);
  }  // destroyed while running
  EXPECT_EQ(c.wait_state(0, 1500ms), 0) << "destructor did not stop the table";

  TableDriver table(tcp_config(sim));
  ASSERT_TRUE(table.configure().ok);
  ASSERT_TRUE(table.activate().ok);
  ASSERT_TRUE(table.start_sweep(short_sweep(4.0)).ok);
  std::this_thread::sleep_for(200ms);
  ASSERT_TRUE(table.deactivate().ok);
  EXPECT_EQ(table.state(), LifecycleState::inactive);
  EXPECT_EQ(c.wait_state(0, 1500ms), 0) << "deactivate did not stop the table";
  EXPECT_TRUE(table.stop().ok) << "stop is idempotent";
  EXPECT_EQ(table.counter(TableDriver::stops_sent), 2u);
}

TEST(TableDriverTcp, EstopAndResetFault) {
  ScratchDir dir;
  LiveBenchsim sim(table_scenario(), dir);
  TableDriver table(tcp_config(sim));
  ASSERT_TRUE(table.configure().ok);
  ASSERT_TRUE(table.start_sweep(short_sweep(3.0)).ok);
  ASSERT_TRUE(table.estop().ok);
  TableSnapshot s;
  ASSERT_EQ(table.read_status(s), IoStatus::ok);
  EXPECT_EQ(s.state, TableState::estopped);
  EXPECT_EQ(s.fault_code, static_cast<std::uint16_t>(TableFault::estop));
  ASSERT_TRUE(table.reset_fault().ok);
  ASSERT_EQ(table.read_status(s), IoStatus::ok);
  EXPECT_EQ(s.state, TableState::idle);
}

// ---- host keep-alive --------------------------------------------------------------------------

constexpr std::uint16_t kKeepaliveAddress = 3;  // generic map, docs/benchsim.md
constexpr std::uint16_t kCommTimeoutAddress = 4;

std::uint16_t holding_register(ModbusClient& c, std::uint16_t address) {
  std::uint16_t v = 0;
  if (modbus_read_registers(c.ctx(), address, 1, &v) != 1)
    throw std::runtime_error("read holding " + std::to_string(address) + ": " +
                             modbus_strerror(errno));
  return v;
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// generic.json without the keep-alive points: a third-party table's map.
std::string map_without_keepalive(const ScratchDir& dir) {
  nlohmann::json map;
  std::ifstream(std::string(SWEEPBENCH_SOURCE_DIR) + "/config/tables/generic.json") >> map;
  auto& points = map["points"];
  for (auto it = points.begin(); it != points.end();) {
    const std::string name = (*it)["name"];
    it = name == tp::keepalive || name == tp::comm_timeout_ms ? points.erase(it) : it + 1;
  }
  map["name"] = "no-keepalive";
  return dir.write("no-keepalive.json", map.dump()).string();
}

TEST(TableDriverKeepalive, ActiveDriverFeedsTheKeepaliveAndWritesTheTimeoutBeforeStart) {
  ScratchDir dir;
  LiveBenchsim sim(table_scenario(), dir);
  TableDriver table(tcp_config(sim));
  ASSERT_TRUE(table.configure().ok);
  EXPECT_TRUE(table.keepalive_supported());
  EXPECT_EQ(table.keepalive_period_ms(), 50) << "500 / 4 = 125, at most the 50 ms poll";
  ModbusClient c(sim.endpoints());
  EXPECT_EQ(holding_register(c, kKeepaliveAddress), 0) << "nothing before activate()";
  ASSERT_TRUE(table.activate().ok);
  std::this_thread::sleep_for(100ms);
  const std::uint16_t k0 = holding_register(c, kKeepaliveAddress);
  std::this_thread::sleep_for(300ms);
  const std::uint16_t k1 = holding_register(c, kKeepaliveAddress);
  // 300 ms at 50 ms: about 6 writes; a loaded machine only makes it fewer, never zero.
  EXPECT_GE(static_cast<std::uint16_t>(k1 - k0), 2) << k0 << " -> " << k1;
  EXPECT_GE(table.counter(TableDriver::keepalives_sent), 3u);
  EXPECT_EQ(holding_register(c, kCommTimeoutAddress), 0) << "written by start_sweep only";

  ASSERT_TRUE(table.start_sweep(short_sweep(1.5)).ok);
  EXPECT_EQ(holding_register(c, kCommTimeoutAddress), 500);
  // Fed all along, the table runs its sweep to the end.
  ASSERT_TRUE(wait_for([&] { return table.snapshot().state == TableState::done; }, 4000ms))
      << "state " << table.snapshot().state_raw << " fault " << table.snapshot().fault_code;
  EXPECT_EQ(table.snapshot().fault_code, 0);

  ASSERT_TRUE(table.deactivate().ok);
  const std::uint16_t k2 = holding_register(c, kKeepaliveAddress);
  std::this_thread::sleep_for(200ms);
  EXPECT_EQ(holding_register(c, kKeepaliveAddress), k2) << "no keep-alive after deactivate()";
}

TEST(TableDriverKeepalive, SweepOnADriverWithoutItsThreadStopsItselfWithCommLoss) {
  // No activate(): nothing feeds the keep-alive, as when the owner's thread is gone.
  ScratchDir dir;
  LiveBenchsim sim(table_scenario(), dir);
  TableDriverConfig cfg = tcp_config(sim);
  cfg.keepalive_timeout_ms = 400;
  TableDriver table(cfg);
  ASSERT_TRUE(table.configure().ok);
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_TRUE(table.start_sweep(short_sweep(6.0)).ok);
  ModbusClient c(sim.endpoints());
  EXPECT_EQ(c.wait_state(3, 3000ms), 3) << "fault";
  const double tripped_s = seconds_since(t0);
  std::printf(
      "keep-alive silent from the start command: table in fault after %.3f s "
      "(comm_timeout_ms 400)\n",
      tripped_s);
  EXPECT_EQ(c.input(tp::fault_code), static_cast<double>(TableFault::comm_loss));
  EXPECT_GE(tripped_s, 0.4) << "the table must give the host its whole timeout";
  EXPECT_LT(tripped_s, 0.4 + 1.5);
  TableSnapshot s;
  ASSERT_EQ(table.read_status(s), IoStatus::ok);
  EXPECT_EQ(s.state, TableState::fault);
  const DeviceStatus again = table.start_sweep(short_sweep());
  EXPECT_TRUE(contains(again.message, "fault_code 8")) << again.message;
  ASSERT_TRUE(table.reset_fault().ok);
}

TEST(TableDriverKeepalive, ZeroTimeoutWritesZeroAndTheTableRunsUnwatched) {
  ScratchDir dir;
  LiveBenchsim sim(table_scenario(), dir);
  ModbusClient c(sim.endpoints());
  c.write(tp::comm_timeout_ms, 300);  // left by a previous host
  TableDriverConfig cfg = tcp_config(sim);
  cfg.keepalive_timeout_ms = 0;
  TableDriver table(cfg);
  ASSERT_TRUE(table.configure().ok);
  EXPECT_TRUE(table.keepalive_supported());
  EXPECT_EQ(table.keepalive_period_ms(), 0);
  ASSERT_TRUE(table.start_sweep(short_sweep(1.0)).ok);  // not active: no keep-alive at all
  EXPECT_EQ(holding_register(c, kCommTimeoutAddress), 0);
  EXPECT_EQ(c.wait_state(2, 3000ms), 2) << "done, not comm_loss";
  EXPECT_EQ(c.input(tp::fault_code), 0);
}

TEST(TableDriverKeepalive, MapWithoutKeepaliveRunsAsBefore) {
  ScratchDir dir;
  const std::string map_file = map_without_keepalive(dir);
  nlohmann::json scenario = nlohmann::json::parse(table_scenario());
  scenario["transports"]["modbus_tcp"]["register_map"] = map_file;
  LiveBenchsim sim(scenario.dump(), dir);
  TableDriverConfig cfg = tcp_config(sim);
  cfg.register_map_file = map_file;
  TableDriver table(cfg);
  const DeviceStatus configured = table.configure();
  ASSERT_TRUE(configured.ok) << configured.message;
  EXPECT_FALSE(table.keepalive_supported());
  EXPECT_EQ(table.keepalive_period_ms(), 0);
  ASSERT_TRUE(table.activate().ok);
  const DeviceStatus started = table.start_sweep(short_sweep(1.5));
  ASSERT_TRUE(started.ok) << started.message;
  ASSERT_TRUE(wait_for([&] { return table.snapshot().state == TableState::done; }, 4000ms))
      << "state " << table.snapshot().state_raw;
  EXPECT_EQ(table.counter(TableDriver::keepalives_sent), 0u);
  ModbusClient c(sim.endpoints());
  EXPECT_EQ(holding_register(c, kKeepaliveAddress), 0)
      << "nothing written where the map has no point";
  EXPECT_EQ(holding_register(c, kCommTimeoutAddress), 0);
  EXPECT_TRUE(table.deactivate().ok);
}

TEST(TableDriverKeepalive, ConfigureRefusesHalfAMapAndATimeoutBelowTheResponseTimeout) {
  ScratchDir dir;
  nlohmann::json map;
  std::ifstream(std::string(SWEEPBENCH_SOURCE_DIR) + "/config/tables/generic.json") >> map;
  auto& points = map["points"];
  for (auto it = points.begin(); it != points.end();)
    it = (*it)["name"] == tp::comm_timeout_ms ? points.erase(it) : it + 1;
  TableDriverConfig half;
  half.port = 1;  // the map is checked before anything connects
  half.register_map_file = dir.write("half.json", map.dump()).string();
  TableDriver a(half);
  DeviceStatus s = a.configure();
  EXPECT_FALSE(s.ok);
  EXPECT_TRUE(contains(s.message,
                       "register map 'generic': has 'keepalive' but not "
                       "'comm_timeout_ms'"))
      << s.message;

  TableDriverConfig fast;
  fast.port = 1;
  fast.keepalive_timeout_ms = 300;  // = the default response timeout
  TableDriver b(fast);
  s = b.configure();
  EXPECT_FALSE(s.ok);
  EXPECT_TRUE(contains(s.message, "keepalive_timeout_ms 300 must exceed response_timeout_ms 300"))
      << s.message;
  fast.keepalive_timeout_ms = 70000;
  TableDriver c(fast);
  EXPECT_TRUE(contains(c.configure().message,
                       "keepalive_timeout_ms 70000: must be 0 (off) or "
                       "1..65535"));
}

// The safety issue end to end: a process drives the table through TableDriver and dies by
// SIGKILL mid-sweep (no destructor, no stop); the table must come to rest by itself.
TEST(TableDriverKeepalive, KillNineOfTheDrivingProcessBringsTheTableToRest) {
  ScratchDir dir;
  LiveBenchsim sim(table_scenario(), dir);
  const TableDriverConfig cfg = tcp_config(sim);  // the default keepalive_timeout_ms, 500
  ASSERT_EQ(cfg.keepalive_timeout_ms, 500);
  int ready[2];
  ASSERT_EQ(pipe(ready), 0);
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    close(ready[0]);
    TableDriver table(cfg);
    char status = 'E';
    if (table.configure().ok && table.activate().ok && table.start_sweep(short_sweep(10.0)).ok)
      status = 'S';
    (void)!write(ready[1], &status, 1);
    if (status != 'S') _exit(1);
    for (;;) pause();  // driving the table until killed
  }
  close(ready[1]);
  char status = 0;
  const bool got = read(ready[0], &status, 1) == 1;
  close(ready[0]);
  if (!got || status != 'S') {
    kill(child, SIGKILL);
    waitpid(child, nullptr, 0);
    FAIL() << "the child could not start the sweep";
  }
  ModbusClient c(sim.endpoints());
  std::this_thread::sleep_for(500ms);  // well into the sweep, the keep-alive running
  ASSERT_EQ(c.input(tp::state), 1) << "running before the kill";
  const auto killed = std::chrono::steady_clock::now();
  ASSERT_EQ(kill(child, SIGKILL), 0);
  // Table at rest: state no longer running and the angle exactly 0 (this scenario has no
  // feedback noise, and benchsim's angle is exactly 0 once the fade is over) on 3 reads in a
  // row, 10 ms apart; the first of them is the time at rest.
  double not_running_s = -1;
  double at_rest_s = -1;
  int zero_reads = 0;
  double first_zero_s = -1;
  while (seconds_since(killed) < 5.0) {
    const double t = seconds_since(killed);
    const double state = c.input(tp::state);
    const double angle = c.input(tp::angle_deg);
    if (state != 1 && not_running_s < 0) not_running_s = t;
    if (state != 1 && angle == 0.0) {
      if (zero_reads++ == 0) first_zero_s = t;
      if (zero_reads == 3) {
        at_rest_s = first_zero_s;
        break;
      }
    } else {
      zero_reads = 0;
    }
    std::this_thread::sleep_for(10ms);
  }
  int wstatus = 0;
  waitpid(child, &wstatus, 0);
  EXPECT_TRUE(WIFSIGNALED(wstatus) && WTERMSIG(wstatus) == SIGKILL);
  std::printf(
      "kill -9 of the driving process -> table state no longer running after %.3f s, "
      "at rest (angle 0) after %.3f s (keepalive_timeout_ms 500, keep-alive every "
      "50 ms, scenario ramp_s 0.2)\n",
      not_running_s, at_rest_s);
  ASSERT_GT(not_running_s, 0) << "the table ran on after its host died";
  ASSERT_GT(at_rest_s, 0) << "the table did not come to rest";
  EXPECT_EQ(c.input(tp::state), 3);
  EXPECT_EQ(c.input(tp::fault_code), static_cast<double>(TableFault::comm_loss));
  // Loose: the timeout plus 1.5 s for timers on a shared VM. Not a deadline the table promises.
  EXPECT_LT(at_rest_s, 0.5 + 1.5);
}

// ---- IO events -------------------------------------------------------------------------------

struct EventLog {
  std::mutex mutex;
  std::vector<TableIoEvent> events;
  void add(const TableIoEvent& e) {
    std::lock_guard lock(mutex);
    events.push_back(e);
  }
  std::vector<TableIoEvent> take() {
    std::lock_guard lock(mutex);
    return std::exchange(events, {});
  }
};

TEST(TableDriverIoEvents, ExceptionStallAndDropAreReportedWithTheirCounts) {
  ScratchDir dir;
  LiveBenchsim sim(table_scenario(), dir);
  TableDriver table(tcp_config(sim));  // not activated: the next request is ours
  EventLog log;
  bool called_back = false;
  table.set_io_event_callback([&](const TableIoEvent& e) {
    log.add(e);
    if (!called_back) {
      // A request from inside the callback: it would deadlock if the callback ran under the
      // driver's IO mutex.
      called_back = true;
      TableSnapshot inner;
      EXPECT_EQ(table.read_status(inner), IoStatus::ok) << inner.last_error;
    }
  });
  ASSERT_TRUE(table.configure().ok);
  EXPECT_TRUE(log.take().empty()) << "a first connect is no event";
  ModbusClient c(sim.endpoints());
  TableSnapshot s;

  ASSERT_EQ(modbus_write_register(c.ctx(), 100, 1), 1);  // exception (code 4)
  EXPECT_EQ(table.read_status(s), IoStatus::error);
  std::vector<TableIoEvent> ev = log.take();
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].kind, TableIoEvent::Kind::exception);
  EXPECT_STREQ(to_string(ev[0].kind), "exception");
  EXPECT_EQ(ev[0].what, "reading input registers 0..27 (state..f_max_hz)");
  EXPECT_EQ(ev[0].detail, "modbus exception 4 (slave device failure)");
  EXPECT_EQ(ev[0].count, 1u);
  EXPECT_TRUE(called_back);

  ASSERT_EQ(modbus_write_register(c.ctx(), 100, 1), 1);  // the second exception
  EXPECT_EQ(table.read_status(s), IoStatus::error);
  ev = log.take();
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].kind, TableIoEvent::Kind::exception);
  EXPECT_EQ(ev[0].count, 2u);

  ASSERT_EQ(modbus_write_register(c.ctx(), 102, 800), 1);  // stall 800 ms > 300 ms timeout
  ASSERT_EQ(modbus_write_register(c.ctx(), 100, 2), 1);
  EXPECT_EQ(table.read_status(s), IoStatus::timeout);
  ev = log.take();
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].kind, TableIoEvent::Kind::timeout);
  EXPECT_EQ(ev[0].detail, "no reply within the response timeout");
  EXPECT_EQ(ev[0].count, 1u);
  EXPECT_EQ(table.read_status(s), IoStatus::ok) << s.last_error;  // on a fresh connection
  ev = log.take();
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].kind, TableIoEvent::Kind::reconnect);
  EXPECT_EQ(ev[0].what, "reconnecting for reading input registers 0..27 (state..f_max_hz)");
  EXPECT_TRUE(contains(ev[0].detail, "table 'generic' @ tcp 127.0.0.1:")) << ev[0].detail;
  EXPECT_EQ(ev[0].count, 1u);

  ASSERT_EQ(modbus_write_register(c.ctx(), 100, 3), 1);  // drop the connection
  EXPECT_EQ(table.read_status(s), IoStatus::disconnected);
  EXPECT_EQ(table.read_status(s), IoStatus::ok) << s.last_error;
  ev = log.take();
  ASSERT_EQ(ev.size(), 2u);
  EXPECT_EQ(ev[0].kind, TableIoEvent::Kind::disconnect);
  EXPECT_STREQ(to_string(ev[0].kind), "disconnect");
  EXPECT_EQ(ev[0].detail, "connection closed by the table");
  EXPECT_EQ(ev[0].count, 1u);
  EXPECT_EQ(ev[1].kind, TableIoEvent::Kind::reconnect);
  EXPECT_EQ(ev[1].count, 2u);
  EXPECT_EQ(table.counter(TableDriver::reconnects), 2u);
  EXPECT_EQ(table.counter(TableDriver::timeouts), 1u);
}

TEST(TableDriverIoEvents, PollThreadReportsADroppedConnectionAndTheReconnect) {
  ScratchDir dir;
  LiveBenchsim sim(table_scenario(), dir);
  TableDriver table(tcp_config(sim));
  EventLog log;
  table.set_io_event_callback([&](const TableIoEvent& e) { log.add(e); });
  ASSERT_TRUE(table.configure().ok);
  ASSERT_TRUE(table.activate().ok);
  ModbusClient c(sim.endpoints());
  ASSERT_EQ(modbus_write_register(c.ctx(), 100, 3), 1);  // the poll thread's next request
  EXPECT_TRUE(wait_for([&] { return table.counter(TableDriver::reconnects) >= 1; }, 2000ms));
  ASSERT_TRUE(table.deactivate().ok);
  const std::vector<TableIoEvent> ev = log.take();
  ASSERT_GE(ev.size(), 2u);
  EXPECT_EQ(ev[0].kind, TableIoEvent::Kind::disconnect);
  // The poll or the keep-alive, whichever came first after the inject.
  EXPECT_TRUE(contains(ev[0].what, "reading input registers") ||
              contains(ev[0].what, "writing holding 'keepalive' (address 3)"))
      << ev[0].what;
  EXPECT_EQ(ev[1].kind, TableIoEvent::Kind::reconnect);
  EXPECT_EQ(ev[1].count, 1u);
}

// ---- RTU -------------------------------------------------------------------------------------

TEST(TableRtu, LibmodbusRtuClientReadsTheTable) {
  ScratchDir dir;
  LiveBenchsim sim(table_scenario(), dir);
  const std::string pty = sim.endpoints().at("modbus_rtu_pty");
  modbus_t* ctx = modbus_new_rtu(pty.c_str(), 115200, 'N', 8, 1);
  ASSERT_NE(ctx, nullptr);
  modbus_set_slave(ctx, 1);
  modbus_set_response_timeout(ctx, 1, 0);
  ASSERT_EQ(modbus_connect(ctx), 0) << modbus_strerror(errno);
  std::uint16_t inputs[28];
  ASSERT_EQ(modbus_read_input_registers(ctx, 0, 28, inputs), 28) << modbus_strerror(errno);
  const RegisterMap map = RegisterMap::generic();
  EXPECT_EQ(inputs[0], 0);  // idle
  EXPECT_DOUBLE_EQ(decode(map.at(tp::max_rate_dps), inputs + 22), 300.0);
  EXPECT_DOUBLE_EQ(decode(map.at(tp::f_max_hz), inputs + 26), 100.0);
  // Magic exception over RTU.
  ASSERT_EQ(modbus_write_register(ctx, 100, 1), 1);
  EXPECT_EQ(modbus_read_input_registers(ctx, 0, 1, inputs), -1);
  EXPECT_EQ(errno, EMBXSFAIL);
  modbus_close(ctx);
  modbus_free(ctx);
}

TEST(TableRtu, DriverRunsAShortSweepOverRtu) {
  ScratchDir dir;
  LiveBenchsim sim(table_scenario(), dir);
  TableDriver table(rtu_config(sim));
  const DeviceStatus configured = table.configure();
  ASSERT_TRUE(configured.ok) << configured.message;
  TableSnapshot s;
  ASSERT_EQ(table.read_status(s), IoStatus::ok) << s.last_error;
  EXPECT_EQ(s.state, TableState::idle);
  EXPECT_DOUBLE_EQ(s.table_limits.max_angle_deg, 5.0);
  ASSERT_TRUE(table.activate().ok);
  const DeviceStatus started = table.start_sweep(short_sweep(2.0));
  ASSERT_TRUE(started.ok) << started.message;
  EXPECT_TRUE(wait_for([&] { return table.snapshot().state == TableState::done; }, 4000ms))
      << "state " << table.snapshot().state_raw << " " << table.snapshot().last_error;
  EXPECT_FALSE(table.heartbeat_stalled());
  // On this 2-core VM under a parallel build a poll can miss the 500 ms timeout once; that is
  // recovered from, but nothing else (bad CRC, wrong reply) may happen on the line.
  EXPECT_EQ(table.counter(TableDriver::errors), table.counter(TableDriver::timeouts))
      << table.snapshot().last_error;
  EXPECT_LE(table.counter(TableDriver::timeouts), 1u) << table.snapshot().last_error;
  // Refusal over RTU too, nothing written.
  SweepCommand too_fast = short_sweep();
  too_fast.f_end_hz = 120;
  const DeviceStatus refused = table.start_sweep(too_fast);
  EXPECT_TRUE(contains(refused.message, "f_max_hz 100 (limit from table)")) << refused.message;
  ASSERT_TRUE(table.deactivate().ok);
}

TEST(TableRtu, RtuExceptionNamesTheRegister) {
  ScratchDir dir;
  LiveBenchsim sim(table_scenario(), dir);
  TableDriver table(rtu_config(sim));
  ASSERT_TRUE(table.configure().ok);
  ModbusClient c(sim.endpoints());  // inject over TCP; it acts on the next request (ours)
  ASSERT_EQ(modbus_write_register(c.ctx(), 100, 1), 1);
  TableSnapshot s;
  EXPECT_EQ(table.read_status(s), IoStatus::error);
  EXPECT_TRUE(contains(s.last_error, "@ rtu " + rtu_config(sim).serial_device)) << s.last_error;
  EXPECT_TRUE(contains(s.last_error, "modbus exception 4")) << s.last_error;
  EXPECT_EQ(table.read_status(s), IoStatus::ok) << s.last_error;
}

}  // namespace
}  // namespace sweepbench::drivers
