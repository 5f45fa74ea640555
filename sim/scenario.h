// A simulated bench scenario: the physical world of one test (sweep, table, reference channel,
// IMU), read from JSON with strict validation. The schema, every field, its default and unit:
// docs/scenario.md.
//
// Sections the signal layer does not interpret ("transports", "faults", "gpio") are accepted as
// JSON objects and kept as they are for benchsim to read (scenario_devices.h); they are null
// when absent. Everything else is validated here, with the strict reader the drivers' and the
// daemon's configs use (drivers/config_json.h): unknown keys, wrong types and out-of-range
// values throw ScenarioError naming the JSON path, e.g.
//   "scenario: imu.average: must be an integer in [1, 2147483647] (got 0)"
//   "scenario: imu.noise.whit_dps: unknown key (expected one of: white_dps, ...)"
//   "scenario: sweep.f_start_hz: missing".
#pragma once

#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "dsp/sweep_law.h"
#include "sim/adc_model.h"
#include "sim/imu_model.h"
#include "sim/table_model.h"

namespace sweepbench::sim {

// A scenario that cannot be served: its message names the JSON path ("scenario: <path>: ...").
class ScenarioError : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

// The context of every scenario error message, for drivers::config_json::Reader.
inline constexpr const char* kScenarioContext = "scenario";

// What the table controller reports as its limits; a scenario whose own sweep exceeds them is
// rejected (benchsim also faults a commanded start beyond them).
struct TableLimits {
  double max_angle_deg = 30.0;
  double max_rate_dps = 1000.0;
  double max_accel_dps2 = 200000.0;
  double f_max_hz = 500.0;
};

struct TableSpec {
  TableMotionSpec motion;
  // rms noise on the controller's own angle readback (the Modbus angle_deg register), deg. Not
  // part of the recorded reference channel (see ReferenceSpec::noise_rms for that).
  double feedback_noise_deg = 0.0;
  TableLimits limits;
};

enum class ImuTransportKind { serial, can };

// One unit of a fixture holding several IMUs on one table (the scenario's "imus", 1..8 entries;
// docs/scenario.md "imus"): its own chain, noise streams and clock, on its own transport.
struct ImuPosition {
  std::string position;       // 1-16 of [A-Za-z0-9_-], unique in the scenario
  std::string serial_number;  // default "SIM-<position>"
  ImuTransportKind transport = ImuTransportKind::serial;
  std::uint32_t can_id_offset = 0;  // CAN only: added to every id of the CAN layout
  // CAN only: the bus this position sends on, 1-16 of [A-Za-z0-9_-]; positions with the same
  // name share it; "" = the default bus (scenario_devices.h CanBusSpec).
  std::string can_bus;
  ImuSpec imu;
  double latency_s = 0.0;  // as Scenario::imu_latency_s, for this unit
  double jitter_s = 0.0;   // as Scenario::imu_jitter_s, for this unit
  // This unit's seed, derive_seed(scenario seed, kImuPositionSeedStream + index): its noise
  // (stream 1), jitter (3) and serial garbage (400) streams derive from it as the single IMU's
  // derive from the scenario seed.
  std::uint64_t seed = 0;
  // imus[i].faults as given (null when absent): the keys of faults.imu_serial or faults.imu_can
  // by transport, read by parse_device_scenario (scenario_devices.h).
  nlohmann::json faults;
};

inline constexpr std::uint64_t kImuPositionSeedStream = 1000;
inline constexpr std::size_t kMaxImuPositions = 8;

struct Scenario {
  std::string name;
  std::string description;
  std::uint64_t seed = 1;
  dsp::SweepLaw sweep = dsp::SweepLaw::logarithmic(1.0, 180.0, 240.0, 2.0, 1.0);
  TableSpec table;
  ReferenceSpec reference;
  ImuSpec imu;
  // The IMU transport as the recorder sees it: each response stamp is the output's sample time
  // + latency_s + a uniform draw in [-jitter_s, +jitter_s] (arrival-time jitter).
  double imu_latency_s = 0.0;
  double imu_jitter_s = 0.0;
  // The units of a multi-IMU fixture, in scenario order; empty for a scenario with "imu" (or
  // neither). With "imus", `imu`, imu_latency_s and imu_jitter_s are the first position's, for
  // what knows a single IMU (the table's re-mount read-back registers).
  std::vector<ImuPosition> imus;
  // Opaque sections for benchsim (null when absent).
  nlohmann::json transports;
  nlohmann::json faults;
  nlohmann::json gpio;
  // The JSON the scenario was read from.
  nlohmann::json source;

  TableMotion table_motion() const { return TableMotion(sweep, table.motion); }
};

// Throws ScenarioError (a std::invalid_argument) naming the offending JSON path.
Scenario parse_scenario(const nlohmann::json& json);
// Reads and parses a file; errors name the file, e.g.
// "sim/scenarios/x.json: scenario: imu.average: must be an integer in [1, 2147483647] (got 0)",
// "scenario: x.json: cannot open (No such file or directory)",
// "scenario: x.json: invalid JSON: ... at line 3, column 7".
Scenario load_scenario(const std::filesystem::path& path);

}  // namespace sweepbench::sim
