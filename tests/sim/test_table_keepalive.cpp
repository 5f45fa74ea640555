// benchsim's communication-loss watchdog (the host keep-alive of the generic map: holding 3
// `keepalive`, holding 4 `comm_timeout_ms`), driven by a raw libmodbus client that writes
// exactly what a test needs. Real time; timers are only ever late, so what is asserted is the
// state the client sees and lower bounds on when it changed, plus loose upper bounds
// (timeout + 1.5 s) that only a table that never trips would miss.
#include <gtest/gtest.h>
#include <modbus/modbus.h>

#include <chrono>
#include <thread>

#include "drivers/register_map.h"
#include "sim/sim_table_server.h"
#include "tests/sim/benchsim_process.h"
#include "tests/support/modbus_test_client.h"

namespace sweepbench::sim::testing {
namespace {

using namespace std::chrono_literals;
namespace tp = drivers::table_points;
using drivers::TableFault;

constexpr int kIdle = 0, kRunning = 1, kDone = 2, kFault = 3;

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// A log sweep 2-20 Hz at 20 deg/s (within short_scenario's limits) of `duration_s`, with the
// watchdog's timeout, then start.
void start(ModbusClient& c, double duration_s, double comm_timeout_ms) {
  c.write(tp::comm_timeout_ms, comm_timeout_ms);
  c.sweep_parameters(2, 20, duration_s, 20, 1);
  c.write(tp::command, 1);
}

// Polls until the table is at rest: not running and the angle exactly 0 (short_scenario has
// no feedback noise; benchsim's angle is exactly 0 once a fade is over) on 3 reads in a row.
bool wait_at_rest(ModbusClient& c, std::chrono::milliseconds timeout) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  int zero_reads = 0;
  while (std::chrono::steady_clock::now() < end) {
    const bool rest = c.input(tp::state) != kRunning && c.input(tp::angle_deg) == 0.0;
    zero_reads = rest ? zero_reads + 1 : 0;
    if (zero_reads == 3) return true;
    std::this_thread::sleep_for(10ms);
  }
  return false;
}

TEST(BenchsimKeepalive, SilentHostStopsTheTableWithCommLoss) {
  ScratchDir dir;
  LiveBenchsim sim(short_scenario().dump(), dir);
  ModbusClient c(sim.endpoints());
  const auto t0 = std::chrono::steady_clock::now();
  start(c, 6.0, 300);  // and never a keep-alive
  EXPECT_EQ(c.input(tp::state), kRunning);
  EXPECT_EQ(c.wait_state(kFault, 300ms + 1500ms), kFault);
  const double tripped_s = seconds_since(t0);
  EXPECT_EQ(c.input(tp::fault_code), static_cast<double>(TableFault::comm_loss));
  EXPECT_GE(tripped_s, 0.3) << "the start command arms the watchdog with the whole timeout";
  EXPECT_TRUE(wait_at_rest(c, 1500ms)) << "the motion must fade out (ramp_s 0.2)";
  std::printf(
      "no keep-alive after start: fault comm_loss seen after %.3f s, at rest after "
      "%.3f s (comm_timeout_ms 300, ramp_s 0.2)\n",
      tripped_s, seconds_since(t0));
  EXPECT_EQ(c.input(tp::current_freq_hz), 0.0);
  // At rest the watchdog does nothing more; reset_fault clears comm_loss like any fault.
  c.write(tp::command, 3);
  EXPECT_EQ(c.wait_state(kIdle, 500ms), kIdle);
  EXPECT_EQ(c.input(tp::fault_code), 0);
  std::this_thread::sleep_for(500ms);
  EXPECT_EQ(c.input(tp::state), kIdle);
  EXPECT_EQ(sim.terminate(), 0);
}

TEST(BenchsimKeepalive, ChangingKeepaliveKeepsTheSweepRunningToDone) {
  ScratchDir dir;
  LiveBenchsim sim(short_scenario().dump(), dir);
  ModbusClient c(sim.endpoints());
  start(c, 1.5, 300);
  const auto t0 = std::chrono::steady_clock::now();
  int state = kRunning;
  for (int k = 1; state == kRunning && seconds_since(t0) < 6.0; ++k) {
    c.write(tp::keepalive, k);
    std::this_thread::sleep_for(40ms);
    state = static_cast<int>(c.input(tp::state));
  }
  EXPECT_EQ(state, kDone) << "fault_code " << c.input(tp::fault_code);
  EXPECT_EQ(c.input(tp::fault_code), 0);
  // At rest (done) the silent keep-alive trips nothing.
  std::this_thread::sleep_for(600ms);
  EXPECT_EQ(c.input(tp::state), kDone);
  EXPECT_EQ(sim.terminate(), 0);
}

TEST(BenchsimKeepalive, TheSameValueWrittenAgainIsNoSignOfLife) {
  // A stuck master re-sending its last frame must not keep the table running.
  ScratchDir dir;
  LiveBenchsim sim(short_scenario().dump(), dir);
  ModbusClient c(sim.endpoints());
  c.write(tp::keepalive, 7);
  start(c, 6.0, 300);
  const auto t0 = std::chrono::steady_clock::now();
  int state = kRunning;
  while (state == kRunning && seconds_since(t0) < 0.3 + 1.5) {
    c.write(tp::keepalive, 7);
    std::this_thread::sleep_for(40ms);
    state = static_cast<int>(c.input(tp::state));
  }
  EXPECT_EQ(state, kFault);
  EXPECT_EQ(c.input(tp::fault_code), static_cast<double>(TableFault::comm_loss));
  EXPECT_TRUE(wait_at_rest(c, 1500ms));
  EXPECT_EQ(sim.terminate(), 0);
}

TEST(BenchsimKeepalive, ZeroTimeoutKeepsTheOldBehaviour) {
  ScratchDir dir;
  LiveBenchsim sim(short_scenario().dump(), dir);
  ModbusClient c(sim.endpoints());
  start(c, 1.0, 0);
  EXPECT_EQ(c.input(tp::state), kRunning);
  EXPECT_EQ(c.wait_state(kDone, 4000ms), kDone) << "fault_code " << c.input(tp::fault_code);
  EXPECT_EQ(sim.terminate(), 0);
}

TEST(BenchsimKeepalive, TimeoutOutsideTheTablesRangeIsABadParameter) {
  ScratchDir dir;
  LiveBenchsim sim(short_scenario().dump(), dir);
  ModbusClient c(sim.endpoints());
  for (const double ms :
       {static_cast<double>(kMinCommTimeout_ms - 1), static_cast<double>(kMaxCommTimeout_ms + 1)}) {
    start(c, 1.0, ms);
    EXPECT_EQ(c.input(tp::state), kFault) << ms << " ms";
    EXPECT_EQ(c.input(tp::fault_code), static_cast<double>(TableFault::bad_parameters)) << ms;
    EXPECT_EQ(c.input(tp::angle_deg), 0.0) << "a refused start does not move";
    c.write(tp::command, 3);
    EXPECT_EQ(c.wait_state(kIdle, 500ms), kIdle);
  }
  // The edges of the range are accepted.
  start(c, 0.5, kMaxCommTimeout_ms);
  EXPECT_EQ(c.input(tp::state), kRunning);
  c.write(tp::command, 2);
  EXPECT_EQ(c.wait_state(kIdle, 1500ms), kIdle);
  EXPECT_EQ(sim.terminate(), 0);
}

TEST(BenchsimKeepalive, MagicKnobMakesANonConformingTableThatRunsOn) {
  ScratchDir dir;
  LiveBenchsim sim(short_scenario().dump(), dir);
  ModbusClient c(sim.endpoints());
  ASSERT_EQ(modbus_write_register(c.ctx(), kMagicIgnoreKeepaliveRegister, 1), 1);
  start(c, 1.0, 300);
  EXPECT_EQ(c.wait_state(kDone, 4000ms), kDone) << "fault_code " << c.input(tp::fault_code);
  EXPECT_EQ(sim.terminate(), 0);
}

}  // namespace
}  // namespace sweepbench::sim::testing
