#include "daemon/test_config.h"

#include <cfloat>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "drivers/config_json.h"

namespace sweepbench::daemon {

namespace {

using drivers::config_json::index_path;
using drivers::config_json::Json;
using drivers::config_json::key_path;
using drivers::config_json::Reader;

double positive(const Reader& r, const Json& v, const std::string& path) {
  const double x = r.number(v, path);
  if (!(x > 0)) r.fail(path, "must be > 0 (got " + v.dump() + ")");
  return x;
}

double non_negative(const Reader& r, const Json& v, const std::string& path) {
  const double x = r.number(v, path);
  if (x < 0) r.fail(path, "must be >= 0 (got " + v.dump() + ")");
  return x;
}

std::string fmt(double x) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", x);
  return buf;
}

// The sweep parameters go to the table as IEEE single floats (config/tables/*.json, type f32):
// a value must survive that conversion with its meaning, i.e. not become infinite, and not be
// flushed to 0 or to a denormal that has lost its digits.
double table_float(const Reader& r, double x, const std::string& path) {
  if (std::fabs(x) > static_cast<double>(FLT_MAX))
    r.fail(path, fmt(x) + " does not fit the table's 32-bit float (at most " +
                     fmt(static_cast<double>(FLT_MAX)) + ")");
  if (x != 0.0 && std::fabs(x) < static_cast<double>(FLT_MIN))
    r.fail(path, fmt(x) + " is too small for the table's 32-bit float (at least " +
                     fmt(static_cast<double>(FLT_MIN)) + ")");
  return x;
}

double at_most(const Reader& r, double x, double max, const char* unit, const std::string& path) {
  if (x > max)
    r.fail(path, fmt(x) + " " + unit + " is above the limit of " + fmt(max) + " " + unit);
  return x;
}

}  // namespace

const char* axis_name(int axis) {
  static const char* const names[] = {"x", "y", "z"};
  return axis >= 0 && axis < 3 ? names[axis] : "?";
}

drivers::SweepCommand SweepPlan::command() const {
  drivers::SweepCommand c;
  c.mode = law;
  c.amplitude_unit = amplitude_unit;
  c.f_start_hz = f_start_hz;
  c.f_end_hz = f_end_hz;
  c.duration_s = duration_s;
  c.amplitude = amplitude;
  c.preroll_s = preroll_s;
  c.postroll_s = postroll_s;
  return c;
}

TestConfig parse_test_config(const Json& j, const std::string& context) {
  const Reader r("test config: " + context);
  r.expect_object(j, "",
                  {"name", "unit", "steps", "confirm_between_steps", "sweep", "amplitude",
                   "analysis", "limits"});
  TestConfig t;
  t.source = j;
  t.name = r.string(r.required(j, "", "name"), "name");

  const Json& unit = r.required(j, "", "unit");
  r.expect_object(unit, "unit", {"serial_number", "part_number"});
  t.serial_number = r.string(r.required(unit, "unit", "serial_number"), "unit.serial_number");
  t.part_number = r.string(r.required(unit, "unit", "part_number"), "unit.part_number");
  if (t.serial_number.empty()) r.fail("unit.serial_number", "must not be empty");
  if (t.serial_number.size() > kMaxSerialNumberBytes)
    r.fail("unit.serial_number", "longer than " + std::to_string(kMaxSerialNumberBytes) +
                                     " characters (got " + std::to_string(t.serial_number.size()) +
                                     ")");
  // The serial number goes into run ids and file names.
  for (char c : t.serial_number)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.'))
      r.fail("unit.serial_number",
             "only letters, digits, '-', '_' and '.' (got '" + t.serial_number + "')");

  const Json& steps = r.expect_array(r.required(j, "", "steps"), "steps");
  if (steps.empty()) r.fail("steps", "at least one step is needed");
  for (std::size_t i = 0; i < steps.size(); ++i) {
    const std::string p = index_path("steps", i);
    r.expect_object(steps[i], p, {"axis", "sign"});
    AxisStep s;
    const std::string& axis = r.string(r.required(steps[i], p, "axis"), key_path(p, "axis"));
    if (axis == "x")
      s.axis = 0;
    else if (axis == "y")
      s.axis = 1;
    else if (axis == "z")
      s.axis = 2;
    else
      r.fail(key_path(p, "axis"), "must be \"x\", \"y\" or \"z\" (got \"" + axis + "\")");
    if (const Json* sign = Reader::optional(steps[i], "sign")) {
      // Judged on the exact JSON integer: get<int>() would take 4294967295 for -1.
      const std::int64_t value = r.integer(*sign, key_path(p, "sign"), -1, 1);
      if (value == 0) r.fail(key_path(p, "sign"), "must be 1 or -1 (got 0)");
      s.sign = static_cast<int>(value);
    }
    t.steps.push_back(s);
  }
  if (const Json* c = Reader::optional(j, "confirm_between_steps"))
    t.confirm_between_steps = r.boolean(*c, "confirm_between_steps");

  const Json& sweep = r.required(j, "", "sweep");
  r.expect_object(sweep, "sweep",
                  {"law", "f_start_hz", "f_end_hz", "duration_s", "preroll_s", "postroll_s"});
  SweepPlan& s = t.sweep;
  const std::string& law = r.string(r.required(sweep, "sweep", "law"), "sweep.law");
  if (law == "log")
    s.law = drivers::SweepModeCode::logarithmic;
  else if (law == "linear")
    s.law = drivers::SweepModeCode::linear;
  else
    r.fail("sweep.law", "must be \"log\" or \"linear\" (got \"" + law + "\")");
  s.f_start_hz =
      table_float(r, positive(r, r.required(sweep, "sweep", "f_start_hz"), "sweep.f_start_hz"),
                  "sweep.f_start_hz");
  s.f_end_hz = table_float(r, positive(r, r.required(sweep, "sweep", "f_end_hz"), "sweep.f_end_hz"),
                           "sweep.f_end_hz");
  s.duration_s =
      table_float(r, positive(r, r.required(sweep, "sweep", "duration_s"), "sweep.duration_s"),
                  "sweep.duration_s");
  at_most(r, s.duration_s, kMaxSweepDurationS, "s", "sweep.duration_s");
  if (const Json* v = Reader::optional(sweep, "preroll_s"))
    s.preroll_s = table_float(r, non_negative(r, *v, "sweep.preroll_s"), "sweep.preroll_s");
  else
    s.preroll_s = 1.0;
  at_most(r, s.preroll_s, kMaxRollS, "s", "sweep.preroll_s");
  if (const Json* v = Reader::optional(sweep, "postroll_s"))
    s.postroll_s = table_float(r, non_negative(r, *v, "sweep.postroll_s"), "sweep.postroll_s");
  else
    s.postroll_s = 0.5;
  at_most(r, s.postroll_s, kMaxRollS, "s", "sweep.postroll_s");
  // Up-sweeps only: the analysis and the bandwidth definition read the curve from the low end.
  if (!(s.f_end_hz > s.f_start_hz))
    r.fail("sweep.f_end_hz", "must be above sweep.f_start_hz (" + fmt(s.f_start_hz) + " Hz)");
  // ... also as the table will see them, or its sweep would have no width.
  if (!(static_cast<float>(s.f_end_hz) > static_cast<float>(s.f_start_hz)))
    r.fail("sweep.f_end_hz", "must be above sweep.f_start_hz (" + fmt(s.f_start_hz) +
                                 " Hz) also as the table's 32-bit floats");

  const Json& amp = r.required(j, "", "amplitude");
  r.expect_object(amp, "amplitude", {"value", "unit"});
  s.amplitude = table_float(
      r, positive(r, r.required(amp, "amplitude", "value"), "amplitude.value"), "amplitude.value");
  const std::string& unit_name = r.string(r.required(amp, "amplitude", "unit"), "amplitude.unit");
  if (unit_name == "deg")
    s.amplitude_unit = drivers::AmplitudeUnitCode::deg;
  else if (unit_name == "deg/s")
    s.amplitude_unit = drivers::AmplitudeUnitCode::dps;
  else
    r.fail("amplitude.unit", "must be \"deg\" or \"deg/s\" (got \"" + unit_name + "\")");

  AnalysisPlan& a = t.analysis;
  a.f_min_hz = s.f_start_hz;
  a.f_max_hz = s.f_end_hz;
  if (const Json* an = Reader::optional(j, "analysis")) {
    r.expect_object(*an, "analysis", {"f_min_hz", "f_max_hz", "points", "method"});
    if (const Json* v = Reader::optional(*an, "f_min_hz"))
      a.f_min_hz = positive(r, *v, "analysis.f_min_hz");
    if (const Json* v = Reader::optional(*an, "f_max_hz"))
      a.f_max_hz = positive(r, *v, "analysis.f_max_hz");
    if (const Json* v = Reader::optional(*an, "points"))
      a.points = static_cast<int>(r.integer(*v, "analysis.points", 2, kMaxAnalysisPoints));
    if (const Json* v = Reader::optional(*an, "method")) {
      const std::string& m = r.string(*v, "analysis.method");
      if (m == "same_instant")
        a.method = dsp::BodeMethod::same_instant;
      else if (m == "paper")
        a.method = dsp::BodeMethod::paper;
      else
        r.fail("analysis.method", "must be \"same_instant\" or \"paper\" (got \"" + m + "\")");
    }
  }
  if (a.points < 2) r.fail("analysis.points", "must be >= 2");
  if (!(a.f_max_hz > a.f_min_hz))
    r.fail("analysis.f_max_hz", "must be above analysis.f_min_hz (" + fmt(a.f_min_hz) + " Hz)");
  // A point needs the sweep to pass its frequency with a window's worth of data around it.
  if (a.f_min_hz < s.f_start_hz)
    r.fail("analysis.f_min_hz",
           fmt(a.f_min_hz) + " Hz is below the sweep's start " + fmt(s.f_start_hz) + " Hz");
  if (a.f_max_hz > s.f_end_hz)
    r.fail("analysis.f_max_hz",
           fmt(a.f_max_hz) + " Hz is above the sweep's end " + fmt(s.f_end_hz) + " Hz");

  const Json& lim = r.required(j, "", "limits");
  r.expect_object(
      lim, "limits",
      {"min_bandwidth_hz", "phase_at_bandwidth_deg", "gains", "max_cross_coupling_pct"});
  AcceptanceLimits& l = t.limits;
  if (const Json* v = Reader::optional(lim, "min_bandwidth_hz")) {
    l.min_bandwidth_hz = positive(r, *v, "limits.min_bandwidth_hz");
    if (*l.min_bandwidth_hz > a.f_max_hz)
      r.fail("limits.min_bandwidth_hz", fmt(*l.min_bandwidth_hz) +
                                            " Hz is above analysis.f_max_hz " + fmt(a.f_max_hz) +
                                            " Hz: it could never be shown");
  }
  if (const Json* v = Reader::optional(lim, "phase_at_bandwidth_deg")) {
    const std::string p = "limits.phase_at_bandwidth_deg";
    r.expect_object(*v, p, {"min", "max"});
    if (const Json* m = Reader::optional(*v, "min"))
      l.phase_at_bandwidth_min_deg = r.number(*m, p + ".min");
    if (const Json* m = Reader::optional(*v, "max"))
      l.phase_at_bandwidth_max_deg = r.number(*m, p + ".max");
    if (!l.phase_at_bandwidth_min_deg && !l.phase_at_bandwidth_max_deg)
      r.fail(p, "give min, max or both");
    if (l.phase_at_bandwidth_min_deg && l.phase_at_bandwidth_max_deg &&
        *l.phase_at_bandwidth_min_deg > *l.phase_at_bandwidth_max_deg)
      r.fail(p + ".min", "is above .max");
  }
  if (const Json* v = Reader::optional(lim, "gains")) {
    const Json& gains = r.expect_array(*v, "limits.gains");
    for (std::size_t i = 0; i < gains.size(); ++i) {
      const std::string p = index_path("limits.gains", i);
      r.expect_object(gains[i], p, {"f_hz", "mag_db", "tolerance_db"});
      GainLimit g;
      g.f_hz = positive(r, r.required(gains[i], p, "f_hz"), key_path(p, "f_hz"));
      g.mag_db = r.number(r.required(gains[i], p, "mag_db"), key_path(p, "mag_db"));
      g.tolerance_db =
          positive(r, r.required(gains[i], p, "tolerance_db"), key_path(p, "tolerance_db"));
      if (g.f_hz < a.f_min_hz || g.f_hz > a.f_max_hz)
        r.fail(key_path(p, "f_hz"), fmt(g.f_hz) + " Hz is outside the analysis range " +
                                        fmt(a.f_min_hz) + "-" + fmt(a.f_max_hz) + " Hz");
      l.gains.push_back(g);
    }
  }
  if (const Json* v = Reader::optional(lim, "max_cross_coupling_pct"))
    l.max_cross_coupling_pct = positive(r, *v, "limits.max_cross_coupling_pct");
  if (!l.min_bandwidth_hz && !l.phase_at_bandwidth_min_deg && !l.phase_at_bandwidth_max_deg &&
      l.gains.empty() && !l.max_cross_coupling_pct)
    r.fail("limits", "no acceptance limit given: a test without limits cannot pass or fail");
  return t;
}

TestConfig load_test_config(const std::string& file) {
  return parse_test_config(drivers::config_json::load_file("test config", file), file);
}

std::vector<std::string> check_against_bench(const TestConfig& test,
                                             const BenchCapabilities& bench) {
  std::vector<std::string> problems;
  const drivers::SweepCommand cmd = test.sweep.command();
  const std::string motion = drivers::check_sweep(cmd, bench.table_limits);
  if (!motion.empty()) {
    // Name the field that drives the offending peak (header of drivers/table_driver.h).
    const bool deg = test.sweep.amplitude_unit == drivers::AmplitudeUnitCode::deg;
    std::string path = "amplitude.value";
    if (motion.find("f_max") != std::string::npos || motion.find("frequency") != std::string::npos)
      path = "sweep.f_end_hz";
    else if (motion.find("angle") != std::string::npos && !deg)
      path = "amplitude.value (with sweep.f_start_hz)";
    else if ((motion.find("accel") != std::string::npos) ||
             (motion.find("rate") != std::string::npos && deg))
      path = "amplitude.value (with sweep.f_end_hz)";
    problems.push_back(path + ": " + motion);
  }
  if (bench.imu_rate_hz) {
    const double nyquist_hz = *bench.imu_rate_hz / 2.0;
    if (test.sweep.f_end_hz >= nyquist_hz)
      problems.push_back("sweep.f_end_hz: " + fmt(test.sweep.f_end_hz) +
                         " Hz is not below the IMU's Nyquist frequency " + fmt(nyquist_hz) +
                         " Hz (output rate " + fmt(*bench.imu_rate_hz) + " Hz)");
  }
  return problems;
}

std::string config_hash(const nlohmann::json& j) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : j.dump()) {
    h ^= c;
    h *= 1099511628211ull;
  }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016" PRIx64, h);
  return buf;
}

}  // namespace sweepbench::daemon
