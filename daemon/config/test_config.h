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
// unit.firmware, unit.revision: traceability strings in the report.
inline constexpr std::size_t kMaxUnitTextBytes = 64;
// limits.magnitude_mask, limits.phase_mask: breakpoints per mask.
inline constexpr std::size_t kMaxMaskBreakpoints = 1000;
// limits.guard_sigma when absent.
inline constexpr double kDefaultGuardSigma = 2.0;
// sweep.rest_s: the unit at rest before each step's sweep (default, most).
inline constexpr double kDefaultRestS = 2.0;
inline constexpr double kMaxRestS = 600.0;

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
  // The unit at rest before each step's sweep, s (0 = none): bias and noise density per axis.
  double rest_s = kDefaultRestS;
  // A step whose unit fails at rest still sweeps (false: the sweep is skipped, the step fails).
  bool sweep_after_rest_failure = false;
  // The angle amplitude (deg) the table is commanded to at f_hz.
  double commanded_angle_deg(double f_hz) const;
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

// One breakpoint of a spec mask (limits.magnitude_mask in dB, limits.phase_mask in deg). Each
// bound is interpolated linearly in log f between the breakpoints that carry it, and applies
// only between the first and the last of them.
struct MaskBreakpoint {
  double f_hz = 0.0;
  std::optional<double> min;  // min_db / min_deg
  std::optional<double> max;  // max_db / max_deg
};

// Breakpoints in strictly increasing f_hz (parse_test_config checks it); empty = no mask.
using SpecMask = std::vector<MaskBreakpoint>;

// The mask's lower (upper = false) or upper bound at f_hz: interpolated linearly in log f
// between the two breakpoints around f_hz that carry it; none outside the span of those that
// carry it (or when none does).
std::optional<double> mask_bound_at(const SpecMask& mask, double f_hz, bool upper);

struct AcceptanceLimits {
  std::optional<double> min_bandwidth_hz;
  std::optional<double> max_bandwidth_hz;
  std::optional<double> phase_at_bandwidth_min_deg;
  std::optional<double> phase_at_bandwidth_max_deg;
  std::vector<GainLimit> gains;
  // Each cross axis' coupling bound over the valid band (offline_analysis.h CouplingResult
  // bound_max: the resolved ratio, or ratio + 3 floor where noise hides it), in % of the table
  // rate, must be at most this.
  std::optional<double> max_cross_coupling_pct;
  SpecMask magnitude_mask;  // dB, judged at every valid point inside its span
  SpecMask phase_mask;      // deg (the unwrapped phase of the report), likewise
  // max over the valid points of mag_db - low_frequency_gain_db must be at most this.
  std::optional<double> max_peaking_db;
  // The unit at rest (sweep.rest_s), each axis: |bias| (deg/s) at most max_bias_dps; noise
  // density (deg/s/sqrt(Hz), over the analysis band) at most max_noise_density_dps_per_rthz and
  // at least min_noise_density_dps_per_rthz (a dead or stuck axis has none).
  std::optional<double> max_bias_dps;
  std::optional<double> max_noise_density_dps_per_rthz;
  std::optional<double> min_noise_density_dps_per_rthz;
  bool has_rest_limits() const {
    return max_bias_dps || max_noise_density_dps_per_rthz || min_noise_density_dps_per_rthz;
  }
  // Guard band, in sigmas of each limit's measured value (daemon/report/verdict.h): pass when
  // inside by at least guard_sigma x sigma, fail when outside by at least that, else
  // indeterminate.
  double guard_sigma = kDefaultGuardSigma;
};

// units[]: one unit at one fixture position of the bench (bench config imus[].position).
struct UnitSpec {
  std::string position;
  std::string serial_number;
  std::string part_number;
  std::string firmware;  // "" when absent
  std::string revision;  // "" when absent
};
// units[]: at most this many, like the bench's fixture positions.
inline constexpr std::size_t kMaxTestUnits = 8;

struct TestConfig {
  std::string name;
  // `unit`: the one unit tested. With `units` (several units in one sweep), the first unit's:
  // the run is named after it.
  std::string serial_number;
  std::string part_number;
  std::string firmware;  // unit.firmware, "" when absent (traceability)
  std::string revision;  // unit.revision, "" when absent
  // `units`: several units in one sweep, each at its own fixture position, in the order given
  // (unique positions and serial numbers); empty for a test of one unit (`unit`).
  std::vector<UnitSpec> units;
  std::vector<AxisStep> steps;
  bool confirm_between_steps = true;
  SweepPlan sweep;
  AnalysisPlan analysis;
  AcceptanceLimits limits;
  nlohmann::json source;  // the JSON as given (stored in the run directory, hashed)

  // The units the run tests: units, or the one `unit` (position "").
  std::vector<UnitSpec> tested_units() const;
  // This test as unit `index` of tested_units() sees it: its serial number, part number,
  // firmware and revision; units empty.
  TestConfig for_unit(std::size_t index) const;
};

// context names the source in messages (a file name, or "request").
TestConfig parse_test_config(const nlohmann::json& j, const std::string& context);
TestConfig load_test_config(const std::string& file);

// What the bench offers, as far as a test must respect it.
struct BenchCapabilities {
  drivers::MotionLimits table_limits;  // effective (table registers and bench config)
  std::optional<double> imu_rate_hz;   // output sample rate, when known
  // The bench's fixture positions (bench config imus[].position); empty for a bench of one IMU.
  std::vector<std::string> positions;
};

// Every violation, each "<json.path>: <problem>" (empty = the test fits the bench). A test of
// `units` needs a bench with fixture positions and every unit's position on it; a bench with
// positions needs `units`.
std::vector<std::string> check_against_bench(const TestConfig& test,
                                             const BenchCapabilities& bench);

// FNV-1a 64-bit of the canonical dump of j, as 16 hex digits: identifies a config in reports.
std::string config_hash(const nlohmann::json& j);

const char* axis_name(int axis);

}  // namespace sweepbench::daemon
