// The simulated vibration table: a Modbus TCP server (libmodbus) serving a register map of the
// generic protocol (drivers/register_map.h, DESIGN.md), moving BenchWorld's table; optionally
// the same registers as Modbus RTU on a pseudo-terminal (transports.modbus_rtu): libmodbus's
// RTU backend needs a tty path, so clients open rtu_pty_path() (the pts slave) and the server
// speaks RTU on the pty master.
//
// Behaviour (one worker thread; select() over the listening socket, every client and the RTU
// pty master, waking at least every 5 ms to refresh the input registers):
//  - command (holding): acted on at each write of a nonzero value, then read back as 0.
//    start: parameters are checked (bad_parameters, then amplitude/rate/accel/frequency limits
//    at the worst point of the sweep, TableMotion::nominal_peaks); beyond them the table goes
//    to fault with that fault_code and does not move. A start while running, faulted or
//    e-stopped is ignored. stop: fades out over the scenario's ramp_s, state stays running
//    until at rest, then idle. reset_fault: fault/e-stopped -> idle, fault_code 0. e-stop
//    (command 4 or the GPIO e-stop line): stops within 50 ms, state e-stopped, fault_code 6.
//    Any other value: fault bad_parameters (an e-stopped table stays e-stopped). The whole
//    contract, state by state: docs/table-interface.md.
//  - input registers: state, fault_code, heartbeat (+1 per 100 ms of world time, wraps),
//    current_freq_hz, elapsed_s (since the start command's motion origin; held after the end),
//    angle_deg (world angle + the scenario's feedback noise), the table's limits.
//  - Magic holding registers for fault injection (like libmodbus's unit-test server); they
//    act on the NEXT request the server receives, from any client:
//      100 inject: 1 reply with exception (code in 101, default 4), 2 stall the reply by
//          register 102 ms (default 1000), 3 close the connection without replying,
//          4 servo fault now (fault_code 7, the table drops out within 50 ms),
//          5 freeze the heartbeat now for register 103 ms (default 2000; the other inputs go
//            on), as when the table's controller hangs while its Modbus interface answers;
//          6 the IMU sends nothing for register 104 ms (default 2000; it keeps sampling and
//            strobing), as when its cable is pulled (BenchWorld::stall_imu_output); with
//            imus[], register 108 picks the position: 0 every IMU (default), k the k-th of
//            imus[] alone;
//          7 re-mount the IMU now: register 105 = the axis aligned with the table (0 x, 1 y,
//            2 z), register 106 = its sign (1 = +1, 0 = -1); the new sensitive axis gets
//            axis_sign * scale_factor, the others cross_coupling (ImuSimulator::remount, which
//            also says how benchsim's truth applies); an axis above 2 or a sign other than 0/1
//            is ignored (nothing changes);
//      on RTU, "close the connection" sends no reply (a serial line cannot be closed);
//    the scenario's faults.modbus does the same by request number, faults.table by time.
//    107 (not an inject code, a level): nonzero = the table ignores the keep-alive (a
//      non-conforming table: it accepts keepalive and comm_timeout_ms but never trips).
//    108: inject 6's position (above).
//  - faults.table.nonconforming (docs/benchsim.md "A table that breaks the rules"): each
//    named deviation breaks one rule of docs/table-interface.md, for `sweepbench table-check`.
//  - Host keep-alive (only when the map has the points `keepalive` and `comm_timeout_ms`;
//    generic map: holding 3 and 4): comm_timeout_ms is read at each start command: 0 = off,
//    50..60000 accepted, anything else -> fault bad_parameters, no motion. The start command
//    arms the watchdog; from then on every write that CHANGES `keepalive` re-arms it (the same
//    value written again does not: a stuck master re-sending one frame is no sign of life).
//    While running and not already stopping, comm_timeout_ms of world time (CLOCK_MONOTONIC,
//    so real elapsed time, like the heartbeat) without such a write -> the motion fades out
//    over the scenario's ramp_s (as a stop command's: the table itself is healthy, so no 50 ms
//    fault fade), state fault, fault_code comm_loss (8) at once. A stop already fading
//    completes as commanded. At rest the watchdog does nothing. It is checked after the
//    requests that are ready have been served, so a late worker never trips it on a keep-alive
//    that had arrived in time.
#pragma once

#include <modbus/modbus.h>

#include <atomic>
#include <cstdint>
#include <string>
#include <thread>

#include "drivers/register_map.h"
#include "sim/bench_world.h"
#include "sim/noise.h"
#include "sim/scenario.h"
#include "sim/scenario_devices.h"

namespace sweepbench::sim {

inline constexpr int kMagicInjectRegister = 100;
inline constexpr int kMagicExceptionCodeRegister = 101;
inline constexpr int kMagicStallMsRegister = 102;
inline constexpr int kMagicHeartbeatFreezeMsRegister = 103;
inline constexpr int kMagicImuStallMsRegister = 104;   // inject 6: the IMU sends nothing for N ms
inline constexpr int kMagicRemountAxisRegister = 105;  // inject 7: 0 x, 1 y, 2 z
inline constexpr int kMagicRemountSignRegister = 106;  // inject 7: 1 = +1, 0 = -1
inline constexpr int kMagicIgnoreKeepaliveRegister = 107;   // nonzero: no comm-loss watchdog
inline constexpr int kMagicImuStallPositionRegister = 108;  // inject 6: 0 every IMU, k imus[k-1]
// The comm_timeout_ms values the simulated table accepts (0 = off is accepted too).
inline constexpr int kMinCommTimeout_ms = 50;
inline constexpr int kMaxCommTimeout_ms = 60000;

class SimTableServer {
 public:
  // Binds and listens (throws std::runtime_error naming host:port on failure); serving starts
  // with start().
  SimTableServer(BenchWorld& world, const Scenario& scenario, const DeviceScenario& devices);
  ~SimTableServer();
  SimTableServer(const SimTableServer&) = delete;
  SimTableServer& operator=(const SimTableServer&) = delete;

  // TCP port (0 when transports.modbus_tcp is off).
  int port() const { return port_; }
  // The pts path RTU clients open; "" when transports.modbus_rtu is off.
  const std::string& rtu_pty_path() const { return rtu_pty_path_; }
  const std::string& host() const { return host_; }
  void start();
  void stop();
  const SteadyTicker::Lateness& lateness() const { return lateness_; }
  std::uint64_t requests() const { return requests_.load(); }

 private:
  enum class Pending : std::uint16_t { none = 0, exception = 1, stall = 2, drop = 3 };
  void open_rtu_pty();
  void run();
  void refresh_inputs(double t_s);
  void act_on_command(std::uint16_t command, double t_s);
  void start_sweep(double t_s);
  void enter_fault(drivers::TableFault fault, double t_s);
  // After each served request: a changed keepalive re-arms the watchdog.
  void note_keepalive(double t_s);
  // Trips the comm-loss watchdog when its time has run out (see the header comment).
  void check_comm_watchdog(double t_s);
  double holding(std::string_view point) const;
  void set_input(std::string_view point, double value);

  BenchWorld& world_;
  const Scenario& scenario_;
  DeviceScenario devices_;
  drivers::RegisterMap map_;
  std::string host_;
  int port_ = 0;
  modbus_t* ctx_ = nullptr;
  modbus_mapping_t* mapping_ = nullptr;
  int listen_fd_ = -1;
  modbus_t* rtu_ctx_ = nullptr;
  int rtu_master_fd_ = -1;
  int rtu_slave_fd_ = -1;  // held open so the master never reads EIO between clients
  std::string rtu_pty_path_;
  std::thread thread_;
  std::atomic<bool> stopping_{false};
  std::atomic<std::uint64_t> requests_{0};
  SteadyTicker::Lateness lateness_;

  // Table state (worker thread only).
  drivers::TableState state_ = drivers::TableState::idle;
  drivers::TableFault fault_ = drivers::TableFault::none;
  std::optional<TableMotion> motion_;
  double motion_t0_s_ = 0.0;
  double at_rest_s_ = 0.0;  // while stopping: when the motion has faded out
  bool stopping_motion_ = false;
  double last_elapsed_s_ = 0.0;
  std::uint64_t estops_seen_ = 0;
  double heartbeat_frozen_until_s_ = -1.0;
  double last_freq_hz_ = 0.0;  // faults.table.nonconforming freq_held_at_rest
  // Host keep-alive; keepalive_ is nullptr when the map has no such points.
  const drivers::RegisterPoint* keepalive_ = nullptr;
  const drivers::RegisterPoint* comm_timeout_ = nullptr;
  double last_keepalive_value_ = 0.0;
  double last_keepalive_s_ = 0.0;  // world time of the last change (or of the start command)
  double comm_timeout_s_ = 0.0;    // latched at start; 0 = off
  RandomSource feedback_noise_;
};

}  // namespace sweepbench::sim
