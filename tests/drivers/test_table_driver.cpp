// TableDriver against benchsim's table through the real transports (Modbus TCP, and RTU on
// benchsim's pty), with an independent libmodbus client checking what the table really did.
#include "drivers/table_driver.h"

#include <gtest/gtest.h>
#include <modbus/modbus.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <thread>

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
  EXPECT_FLOAT_EQ(s.table_limits.max_angle_deg, 5);
  EXPECT_FLOAT_EQ(s.table_limits.max_rate_dps, 300);
  EXPECT_FLOAT_EQ(s.table_limits.max_accel_dps2, 100000);
  EXPECT_FLOAT_EQ(s.table_limits.f_max_hz, 100);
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
  EXPECT_FLOAT_EQ(c.input(tp::state), 1);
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
  EXPECT_FLOAT_EQ(decode(map.at(tp::max_rate_dps), inputs + 22), 300);
  EXPECT_FLOAT_EQ(decode(map.at(tp::f_max_hz), inputs + 26), 100);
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
  EXPECT_FLOAT_EQ(s.table_limits.max_angle_deg, 5);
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
