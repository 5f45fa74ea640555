// Modbus register maps of vibration tables as data (config/tables/*.json), and the value
// codec between engineering values and 16-bit registers, shared by the daemon's table driver
// and benchsim's simulated table.
//
// Map JSON (see config/tables/generic.json):
//   {
//     "name": "generic",
//     "unit_id": 1,                       // optional, 1..247, default 1
//     "word_order": "high_first",         // optional map-wide default for 32-bit points
//     "points": [
//       {"name": "command", "table": "holding", "address": 0, "type": "u16"},
//       {"name": "f_start_hz", "table": "holding", "address": 10, "type": "f32",
//        "word_order": "high_first", "scale": 1.0, "unit": "Hz"}, ...]
//   }
// table: holding | input. address: 0-based PDU address. type: u16 | i16 | u32 | f32 (32-bit
// types take two consecutive registers). word_order: high_first | low_first, required for
// 32-bit points (per point or map-wide), rejected for 16-bit ones. scale: engineering value
// = raw * scale (default 1; for f32 raw is the float). unit: free text for humans.
// Loading is strict: unknown keys, missing fields, unknown types, duplicate names and
// overlapping registers within a table are errors naming the point.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <nlohmann/json_fwd.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace sweepbench::drivers {

// ---- The generic table protocol (DESIGN.md) --------------------------------------------------
// The contract a table implements, register by register and state by state, with the fault
// codes, the heartbeat and the keep-alive: docs/table-interface.md.

// Holding register `command`. The table acts on each write of a nonzero value.
enum class TableCommand : std::uint16_t {
  none = 0,
  start = 1,        // begin the sweep described by the holding parameters (after checks)
  stop = 2,         // ramp down and go to idle (from running) or stay idle
  reset_fault = 3,  // leave fault / e-stopped for idle; clears fault_code
  estop = 4,        // stop immediately; state e-stopped, fault_code estop
};

// Input register `state`.
enum class TableState : std::uint16_t {
  idle = 0,
  running = 1,  // pre-roll, sweep or post-roll in progress
  done = 2,     // the last sweep completed; a new start is accepted
  fault = 3,    // see fault_code; the table does not move until reset_fault
  estopped = 4,
};

// Input register `fault_code` (0 = none). A start whose parameters are beyond the table's
// limits is refused with one of 1..5 and the table does not move. Limits are checked at the
// worst point of the whole sweep (pre/post-roll dwell included): with an angle amplitude A_deg
// the peak rate is 2*pi*f*A_deg and the peak acceleration (2*pi*f)^2*A_deg; with a rate
// amplitude A_dps the angle is A_dps/(2*pi*f) and the acceleration 2*pi*f*A_dps.
enum class TableFault : std::uint16_t {
  none = 0,
  amplitude_limit = 1,  // angle amplitude beyond max_angle_deg
  rate_limit = 2,       // peak rate beyond max_rate_dps
  accel_limit = 3,      // peak angular acceleration beyond max_accel_dps2
  frequency_limit = 4,  // f_start_hz or f_end_hz beyond f_max_hz
  bad_parameters = 5,   // non-finite or non-positive f, duration or amplitude, negative pre/post
                        // roll, unknown sweep_mode or amplitude_unit, unknown command,
                        // comm_timeout_ms outside the table's range (benchsim: 0 or 50..60000)
  estop = 6,            // stopped by the e-stop command or the e-stop input (state estopped)
  servo_fault = 7,      // drive fault or tracking error beyond tolerance during motion
  comm_loss = 8,        // the host's keep-alive stopped while running (comm_timeout_ms below)
};

// Holding register `sweep_mode`.
enum class SweepModeCode : std::uint16_t { logarithmic = 0, linear = 1 };
// Holding register `amplitude_unit`.
enum class AmplitudeUnitCode : std::uint16_t { deg = 0, dps = 1 };

// Names for logs and reports ("running", "rate_limit", ...); "unknown" for other values.
const char* to_string(TableState state) noexcept;
const char* to_string(TableFault fault) noexcept;
const char* to_string(TableCommand command) noexcept;
// Register value -> enum, nullopt for values the protocol does not define.
std::optional<TableState> table_state_from_register(std::uint16_t value) noexcept;
std::optional<TableFault> table_fault_from_register(std::uint16_t value) noexcept;

// Point names of the generic protocol, so callers do not spell them twice.
namespace table_points {
inline constexpr std::string_view command = "command";
inline constexpr std::string_view sweep_mode = "sweep_mode";
inline constexpr std::string_view amplitude_unit = "amplitude_unit";
inline constexpr std::string_view f_start_hz = "f_start_hz";
inline constexpr std::string_view f_end_hz = "f_end_hz";
inline constexpr std::string_view duration_s = "duration_s";
inline constexpr std::string_view amplitude = "amplitude";
inline constexpr std::string_view preroll_s = "preroll_s";
inline constexpr std::string_view postroll_s = "postroll_s";
// Host keep-alive (optional: a map without them has no communication-loss watchdog).
//   comm_timeout_ms u16: 0 = watchdog off; read by the table at each start command.
//   keepalive u16: the host writes a new value (a counter) at least every comm_timeout_ms;
//     while running, comm_timeout_ms without a CHANGED value (a stuck master re-sending the
//     same frame does not count) -> ramped stop, state fault, fault_code comm_loss.
inline constexpr std::string_view keepalive = "keepalive";
inline constexpr std::string_view comm_timeout_ms = "comm_timeout_ms";
inline constexpr std::string_view state = "state";
inline constexpr std::string_view fault_code = "fault_code";
inline constexpr std::string_view heartbeat = "heartbeat";
inline constexpr std::string_view current_freq_hz = "current_freq_hz";
inline constexpr std::string_view elapsed_s = "elapsed_s";
inline constexpr std::string_view angle_deg = "angle_deg";
inline constexpr std::string_view max_angle_deg = "max_angle_deg";
inline constexpr std::string_view max_rate_dps = "max_rate_dps";
inline constexpr std::string_view max_accel_dps2 = "max_accel_dps2";
inline constexpr std::string_view f_max_hz = "f_max_hz";
}  // namespace table_points

// ---- Register maps ----------------------------------------------------------------------------

enum class RegisterTable : std::uint8_t { holding, input };
enum class RegisterType : std::uint8_t { u16, i16, u32, f32 };
enum class WordOrder : std::uint8_t { high_first, low_first };

struct RegisterPoint {
  std::string name;
  RegisterTable table = RegisterTable::holding;
  std::uint16_t address = 0;  // 0-based PDU address of the first register
  RegisterType type = RegisterType::u16;
  WordOrder word_order = WordOrder::high_first;  // 32-bit types only
  double scale = 1.0;
  std::string unit;

  std::size_t words() const noexcept {
    return type == RegisterType::u16 || type == RegisterType::i16 ? 1 : 2;
  }
};

class RegisterMap {
 public:
  // Throws std::invalid_argument naming the point and JSON path, e.g.
  // "register map: point 'f_end_hz': points[4].address: holding registers 11..12 overlap
  //  point 'f_start_hz' (10..11)".
  static RegisterMap from_json(const nlohmann::json& map);
  // As from_json, messages prefixed with the file.
  static RegisterMap load(const std::string& file_path);
  // The shipped generic map (DESIGN.md), identical to config/tables/generic.json.
  static RegisterMap generic();

  const std::string& name() const { return name_; }
  int unit_id() const { return unit_id_; }
  const std::vector<RegisterPoint>& points() const { return points_; }
  const RegisterPoint* find(std::string_view point_name) const noexcept;
  // Throws std::out_of_range "register map 'generic': no point 'foo'".
  const RegisterPoint& at(std::string_view point_name) const;

 private:
  RegisterMap() = default;

  std::string name_;
  int unit_id_ = 1;
  std::vector<RegisterPoint> points_;
  std::map<std::string, std::size_t, std::less<>> by_name_;
};

// Checks that `map` has every point of the generic protocol (table_points) in the table
// DESIGN.md puts it in; addresses, types and scales are free. Throws std::invalid_argument
// "register map 'x': missing point 'heartbeat' (input)" or "... point 'state' must be in the
// input table".
void require_vibration_table_points(const RegisterMap& map);

// True when `map` has the optional host keep-alive points `keepalive` and `comm_timeout_ms`
// (table_points), false when it has neither (a table without a communication-loss watchdog).
// Throws std::invalid_argument "register map 'x': has 'keepalive' but not 'comm_timeout_ms'
// ..." for one without the other, or "... must be holding registers".
bool has_keepalive_points(const RegisterMap& map);

// Engineering value -> point.words() registers in wire order. Integer types round
// value / scale to the nearest integer. Throws std::out_of_range naming the point when the
// value is not finite (integer types) or does not fit the type.
std::vector<std::uint16_t> encode(const RegisterPoint& point, double value);
void encode_into(const RegisterPoint& point, double value, std::uint16_t* registers);
// point.words() registers in wire order -> engineering value (raw * scale).
double decode(const RegisterPoint& point, const std::uint16_t* registers) noexcept;

}  // namespace sweepbench::drivers
