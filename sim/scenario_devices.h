// benchsim's own scenario sections: which live devices to expose ("transports"), what to break
// ("faults") and the sim GPIO lines ("gpio"). The signal layer keeps these sections opaque
// (scenario.h); they are read here with the same strict reader (drivers/config_json.h): unknown
// keys, wrong types and out-of-range values throw ScenarioError naming the JSON path, e.g.
//   "scenario: faults.imu_serial.drop_every_n: must be an integer >= 0 (got -1)".
// The schema with every default is in docs/benchsim.md.
#pragma once

#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "sim/scenario.h"

namespace sweepbench::sim {

inline constexpr double kNever = std::numeric_limits<double>::infinity();

struct ModbusTcpTransport {
  bool enabled = true;
  std::string host = "127.0.0.1";
  int port = 0;  // 0 = pick a free port (reported in the endpoints file)
  std::string register_map;  // file; empty = the shipped generic map
};

// The same table (and register map: modbus_tcp.register_map) also served as Modbus RTU on a
// pseudo-terminal, for clients that need a tty path (libmodbus RTU). Off by default.
struct ModbusRtuTransport {
  bool enabled = false;
};

struct ImuSerialTransport {
  bool enabled = true;
  std::string layout;  // config/imus/*.json; empty = the DESIGN.md default frame
};

struct ImuCanTransport {
  bool enabled = false;
  std::string layout;  // config/imus/*-can.json; empty = the DESIGN.md default layout
  // A SocketCAN interface (e.g. "vcan0") to send the frames on, as a real IMU on the bus;
  // empty = the SOCK_SEQPACKET test socket.
  std::string interface;
};

struct IioTransport {
  bool enabled = false;  // default: on when the reference is an angle through an ADC
  int buffer_length = 4096;  // initial buffer/length, scans (the client may change it)
  // How the device presents itself, to exercise each of the kernel's variants (docs/benchsim.md
  // "ADC variants"):
  // the sampling frequency's file: "sampling_frequency" (shared by the device),
  // "in_voltage_sampling_frequency" (by type) or "in_voltage0_sampling_frequency" (by channel);
  std::string sampling_frequency_attr = "sampling_frequency";
  // the scale's file: "in_voltage0_scale" (by channel) or "in_voltage_scale" (by type);
  std::string scale_attr = "in_voltage0_scale";
  bool timestamp = true;   // false: no in_timestamp channel (the reader times scans by reads)
  std::string voltage_type;  // in_voltage0_type; "" = le:s16/16>>0 (bits <= 16) or le:s<bits>/32>>0
  int extra_channels = 0;  // in_voltage1..N (le:s16/16>>0), enabled at power-on
};

struct GpioTransport {
  bool enabled = true;
};

struct DeviceTransports {
  // Where sockets, ptys' links, the IIO tree and the truth go; empty = a fresh
  // /tmp/benchsim-XXXXXX directory.
  std::string run_dir;
  ModbusTcpTransport modbus_tcp;
  ModbusRtuTransport modbus_rtu;
  ImuSerialTransport imu_serial;
  ImuCanTransport imu_can;
  IioTransport iio;
  GpioTransport gpio;
};

// Request numbers count every Modbus request the server receives since it started, from 1;
// 0 = never. Times are seconds of world time (0 = benchsim's start) unless named otherwise.
struct ModbusFaults {
  std::uint64_t exception_at_request = 0;
  int exception_code = 4;  // SLAVE_OR_SERVER_FAILURE
  std::uint64_t stall_at_request = 0;
  double stall_s = 1.0;  // the reply to that request comes this late
  std::uint64_t drop_at_request = 0;  // the connection is closed instead of replying
};

// A table that breaks one rule of docs/table-interface.md, for `sweepbench table-check`.
struct TableDeviations {
  bool command_not_cleared = false;  // `command` reads back the last command, not 0
  bool stop_ends_done = false;       // a stop while running ends in done, not idle
  bool start_restarts = false;       // a start while running restarts the sweep
  bool reset_keeps_estop = false;    // reset_fault does not clear an e-stop
  bool freq_held_at_rest = false;    // current_freq_hz holds its last value at rest, not 0
  bool heartbeat_frozen = false;     // the heartbeat never advances
  bool ignore_keepalive = false;     // accepts keepalive/comm_timeout_ms but never trips
};

struct TableFaults {
  bool refuse_start = false;             // every start -> fault servo_fault, no motion
  double fault_after_start_s = kNever;   // servo fault this long after a start (mid-sweep)
  TableDeviations nonconforming;         // faults.table.nonconforming: [names]
};

// Frame numbers count frames of the IMU output from 1 (output index + 1).
struct ImuStreamFaults {
  std::uint64_t drop_every_n = 0;     // every n-th frame/sample is not sent
  std::uint64_t corrupt_every_n = 0;  // serial: one payload byte flipped (bad CRC)
  std::uint64_t garbage_every_n = 0;  // serial: garbage_bytes random bytes before the frame
  int garbage_bytes = 7;
  double stall_at_s = kNever;  // nothing is sent in [stall_at_s, stall_at_s + stall_s)
  double stall_s = 0.5;
  double close_at_s = kNever;  // the stream is closed for good
};

struct AdcFaults {
  // Scans sampled in [overrun_at_s, overrun_at_s + overrun_s) are lost, as when the kernel
  // buffer overflows; the reader sees a gap in the timestamps.
  double overrun_at_s = kNever;
  double overrun_s = 0.1;
};

struct DeviceFaults {
  ModbusFaults modbus;
  TableFaults table;
  ImuStreamFaults imu_serial;
  ImuStreamFaults imu_can;
  AdcFaults adc;
};

struct GpioSpec {
  double estop_at_s = kNever;  // an e-stop edge at this world time
  bool imu_strobe = false;     // publish an edge per IMU output sample
};

// One CAN bus of a scenario with imus: the CAN positions whose imus[i].can_bus names it (all
// those without one on the default bus). Each is its own SimCanBus (sim_imu_can.h), because a
// classic CAN bus carries only so many frames a second: at 1 Mbit/s about 7-8 thousand 8-byte
// frames, room for one IMU at 2 kHz x 3 frames (6000/s) but not for two.
struct CanBusSpec {
  std::string name;  // imus[i].can_bus; "" = the default bus
  // The SocketCAN interface it is (transports.imu_can.interface set): that interface for the
  // default bus, the interface called `name` for a named one; "" = a SEQPACKET socket.
  std::string interface;
  // The socket's file name in the run directory (no interface): "imu_can.sock" for the
  // default bus, "imu_can-<name>.sock" for a named one.
  std::string socket_file;
  std::vector<std::size_t> positions;  // indices into scenario.imus, in scenario order
};

struct DeviceScenario {
  DeviceTransports transports;
  DeviceFaults faults;
  GpioSpec gpio;
  // With scenario.imus: each position's imus[i].faults (index as scenario.imus), the keys of
  // faults.imu_serial or faults.imu_can by its transport; faults.imu_serial / faults.imu_can
  // themselves are then an error. transports.imu_serial / imu_can are enabled exactly when a
  // position uses them (their objects give the shared layout and the default bus's CAN
  // interface).
  std::vector<ImuStreamFaults> position_faults;
  // With scenario.imus: the CAN buses in order of their first position in imus (empty when no
  // position is on CAN).
  std::vector<CanBusSpec> can_buses;
};

// Reads scenario.transports, .faults and .gpio (null = all defaults) and, with scenario.imus,
// each position's faults, CAN bus and CAN ids: every CAN position's layout ids + can_id_offset
// must stay valid ids of their format, and no two CAN positions on one bus may share an id
// (positions on different buses may). With transports.imu_can.interface, a can_bus must be an
// interface name (at most 15 characters), and one equal to that interface is the default bus.
// Relative layout and map paths are resolved against `base_dir` (the scenario file's folder)
// and then the source tree. Throws ScenarioError naming the path.
DeviceScenario parse_device_scenario(const Scenario& scenario, const std::string& base_dir);

}  // namespace sweepbench::sim
