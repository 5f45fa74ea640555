// The per-test configuration: what unit is tested, how it is mounted (axis steps), the sweep the
// table runs, how the response is analysed and what it must meet. JSON, read strictly like the
// bench config (drivers/config_json.h): unknown keys, wrong types and bad values throw
// std::invalid_argument "test config: <context>: <json.path>: <problem>". Every field is
// documented in docs/daemon.md. Integers are judged on their exact JSON value (4294967295 is
// no sign); the sweep's numbers must fit the 32-bit floats the table is sent (finite, at most
// FLT_MAX, not flushed to 0 or a denormal) and the bounds below.
//
// Two stages, because the second needs the bench:
//   parse_test_config()       shape, types, ranges, internal consistency (f0 < f1, analysis
//                             range inside the sweep, limits inside the analysis range).
//   check_against_bench()     the sweep against the table's motion limits (drivers'
//                             sweep_peaks/check_sweep) and the analysis range against the IMU's
//                             Nyquist frequency; each problem names the JSON path it comes from.
// The daemon runs both before anything moves.
#pragma once

#include <cstddef>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "drivers/table_driver.h"
#include "dsp/bode_analyzer.h"

namespace sweepbench::daemon {

// unit.serial_number goes into run ids and directory names.
inline constexpr std::size_t kMaxSerialNumberBytes = 64;
// sweep.duration_s: one day. A longer sweep is a typo, and the run would hold the bench.
inline constexpr double kMaxSweepDurationS = 86400.0;
// sweep.preroll_s and sweep.postroll_s: dwells at one frequency, minutes at most.
inline constexpr double kMaxRollS = 600.0;
// analysis.points: log-spaced analysis frequencies.
inline constexpr std::int64_t kMaxAnalysisPoints = 100000;

struct AxisStep {
  int axis = 0;  // 0 x, 1 y, 2 z: the IMU axis aligned with the table for this step
  int sign = 1;  // +1 or -1: mounting sign (the response is multiplied by it)
};

struct SweepPlan {
  drivers::SweepModeCode law = drivers::SweepModeCode::logarithmic;
  double f_start_hz = 0.0;
  double f_end_hz = 0.0;
  double duration_s = 0.0;
  double preroll_s = 0.0;
  double postroll_s = 0.0;
  double amplitude = 0.0;
  drivers::AmplitudeUnitCode amplitude_unit = drivers::AmplitudeUnitCode::dps;
  // Total table time: pre-roll + sweep + post-roll.
  double total_s() const { return preroll_s + duration_s + postroll_s; }
  drivers::SweepCommand command() const;
};

struct AnalysisPlan {
  double f_min_hz = 0.0;
  double f_max_hz = 0.0;
  int points = 200;
  dsp::BodeMethod method = dsp::BodeMethod::same_instant;
};

struct GainLimit {
  double f_hz = 0.0;
  double mag_db = 0.0;        // expected gain
  double tolerance_db = 0.0;  // pass when |measured - mag_db| <= tolerance_db
};

struct AcceptanceLimits {
  std::optional<double> min_bandwidth_hz;
  std::optional<double> phase_at_bandwidth_min_deg;
  std::optional<double> phase_at_bandwidth_max_deg;
  std::vector<GainLimit> gains;
  // Each cross axis' coupling bound over the valid band (offline_analysis.h CouplingResult
  // bound_max: the resolved ratio, or ratio + 3 floor where noise hides it), in % of the table
  // rate, must be at most this.
  std::optional<double> max_cross_coupling_pct;
};

struct TestConfig {
  std::string name;
  std::string serial_number;
  std::string part_number;
  std::vector<AxisStep> steps;
  bool confirm_between_steps = true;
  SweepPlan sweep;
  AnalysisPlan analysis;
  AcceptanceLimits limits;
  nlohmann::json source;  // the JSON as given (stored in the run directory, hashed)
};

// context names the source in messages (a file name, or "request").
TestConfig parse_test_config(const nlohmann::json& j, const std::string& context);
TestConfig load_test_config(const std::string& file);

// What the bench offers, as far as a test must respect it.
struct BenchCapabilities {
  drivers::MotionLimits table_limits;  // effective (table registers and bench config)
  std::optional<double> imu_rate_hz;   // output sample rate, when known
};

// Every violation, each "<json.path>: <problem>" (empty = the test fits the bench).
std::vector<std::string> check_against_bench(const TestConfig& test,
                                             const BenchCapabilities& bench);

// FNV-1a 64-bit of the canonical dump of j, as 16 hex digits: identifies a config in reports.
std::string config_hash(const nlohmann::json& j);

const char* axis_name(int axis);

}  // namespace sweepbench::daemon
