#include "daemon/config/test_config.h"

#include <algorithm>
#include <cfloat>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <numbers>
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

std::optional<double> mask_bound_at(const SpecMask& mask, double f_hz, bool upper) {
  const auto bound = [upper](const MaskBreakpoint& b) { return upper ? b.max : b.min; };
  const MaskBreakpoint* below = nullptr;  // the last carrying breakpoint at or below f_hz
  for (const auto& b : mask) {
    if (!bound(b)) continue;
    if (b.f_hz == f_hz) return bound(b);
    if (b.f_hz < f_hz) {
      below = &b;
    } else {
      if (!below) return std::nullopt;
      const double u = std::log(f_hz / below->f_hz) / std::log(b.f_hz / below->f_hz);
      return *bound(*below) + u * (*bound(b) - *bound(*below));
    }
  }
  return std::nullopt;
}

const char* axis_name(int axis) {
  static const char* const names[] = {"x", "y", "z"};
  return axis >= 0 && axis < 3 ? names[axis] : "?";
}

double SweepPlan::commanded_angle_deg(double f_hz) const {
  return amplitude_unit == drivers::AmplitudeUnitCode::deg
             ? amplitude
             : amplitude / (2.0 * std::numbers::pi * f_hz);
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

namespace {

// The sections are read in one order (name, unit, steps, confirm_between_steps, sweep,
// amplitude, analysis, limits): the first problem in that order is the one reported, and a
// later section is checked against the earlier ones (the analysis band inside the sweep, the
// limits inside the analysis band).

// unit.firmware / unit.revision: optional traceability strings, one line each in the reports.
std::string unit_text(const Reader& r, const Json& unit, const std::string& at, const char* key) {
  const Json* v = Reader::optional(unit, key);
  if (!v) return "";
  const std::string path = key_path(at, key);
  const std::string& text = r.string(*v, path);
  if (text.size() > kMaxUnitTextBytes)
    r.fail(path, "longer than " + std::to_string(kMaxUnitTextBytes) + " characters (got " +
                     std::to_string(text.size()) + ")");
  for (char c : text)
    if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f)
      r.fail(path, "control characters are not allowed (one line in the reports)");
  return text;
}

// The serial number goes into run ids and file names: 1-64 of [A-Za-z0-9._-].
std::string serial_number(const Reader& r, const Json& unit, const std::string& at) {
  const std::string path = key_path(at, "serial_number");
  const std::string s = r.string(r.required(unit, at, "serial_number"), path);
  if (s.empty()) r.fail(path, "must not be empty");
  if (s.size() > kMaxSerialNumberBytes)
    r.fail(path, "longer than " + std::to_string(kMaxSerialNumberBytes) + " characters (got " +
                     std::to_string(s.size()) + ")");
  for (char c : s)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.'))
      r.fail(path, "only letters, digits, '-', '_' and '.' (got '" + s + "')");
  if (s == "." || s == "..") r.fail(path, "'" + s + "' is not a serial number");
  return s;
}

UnitSpec parse_unit_spec(const Reader& r, const Json& unit, const std::string& at,
                         bool positioned) {
  if (positioned)
    r.expect_object(unit, at, {"position", "serial_number", "part_number", "firmware", "revision"});
  else
    r.expect_object(unit, at, {"serial_number", "part_number", "firmware", "revision"});
  UnitSpec u;
  if (positioned) {
    const std::string path = key_path(at, "position");
    u.position = r.string(r.required(unit, at, "position"), path);
    if (u.position.empty() || u.position.size() > 16)
      r.fail(path, "must be 1-16 characters (got " + std::to_string(u.position.size()) + ")");
    for (char c : u.position)
      if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_'))
        r.fail(path, "only letters, digits, '-' and '_' (got '" + u.position + "')");
  }
  u.serial_number = serial_number(r, unit, at);
  u.part_number = r.string(r.required(unit, at, "part_number"), key_path(at, "part_number"));
  u.firmware = unit_text(r, unit, at, "firmware");
  u.revision = unit_text(r, unit, at, "revision");
  return u;
}

// `unit` (one unit) or `units` (several, each at a fixture position), not both.
void parse_unit(const Reader& r, const Json& j, TestConfig& t) {
  const Json* one = Reader::optional(j, "unit");
  const Json* several = Reader::optional(j, "units");
  if (one && several) r.fail("units", "give either unit (one unit) or units (several), not both");
  if (!one && !several) r.fail("unit", "missing (or units: one entry per unit on the fixture)");
  if (several) {
    r.expect_array(*several, "units");
    if (several->empty() || several->size() > kMaxTestUnits)
      r.fail("units", "must hold 1-" + std::to_string(kMaxTestUnits) + " units (got " +
                          std::to_string(several->size()) + ")");
    for (std::size_t i = 0; i < several->size(); ++i) {
      const std::string at = "units[" + std::to_string(i) + "]";
      UnitSpec u = parse_unit_spec(r, (*several)[i], at, true);
      for (const UnitSpec& before : t.units) {
        if (before.position == u.position)
          r.fail(key_path(at, "position"), "'" + u.position + "' is given twice");
        if (before.serial_number == u.serial_number)
          r.fail(key_path(at, "serial_number"), "'" + u.serial_number + "' is given twice");
      }
      t.units.push_back(std::move(u));
    }
  }
  const UnitSpec first = several ? t.units.front() : parse_unit_spec(r, *one, "unit", false);
  t.serial_number = first.serial_number;
  t.part_number = first.part_number;
  t.firmware = first.firmware;
  t.revision = first.revision;
}

AxisStep parse_step(const Reader& r, const Json& step, const std::string& p) {
  r.expect_object(step, p, {"axis", "sign"});
  AxisStep s;
  const std::string& axis = r.string(r.required(step, p, "axis"), key_path(p, "axis"));
  if (axis == "x")
    s.axis = 0;
  else if (axis == "y")
    s.axis = 1;
  else if (axis == "z")
    s.axis = 2;
  else
    r.fail(key_path(p, "axis"), "must be \"x\", \"y\" or \"z\" (got \"" + axis + "\")");
  if (const Json* sign = Reader::optional(step, "sign")) {
    // Judged on the exact JSON integer: get<int>() would take 4294967295 for -1.
    const std::int64_t value = r.integer(*sign, key_path(p, "sign"), -1, 1);
    if (value == 0) r.fail(key_path(p, "sign"), "must be 1 or -1 (got 0)");
    s.sign = static_cast<int>(value);
  }
  return s;
}

std::vector<AxisStep> parse_steps(const Reader& r, const Json& j) {
  const Json& steps = r.expect_array(r.required(j, "", "steps"), "steps");
  if (steps.empty()) r.fail("steps", "at least one step is needed");
  std::vector<AxisStep> out;
  for (std::size_t i = 0; i < steps.size(); ++i)
    out.push_back(parse_step(r, steps[i], index_path("steps", i)));
  return out;
}

// "sweep": the law, the band and the durations, each as the table's 32-bit floats will hold it.
void parse_sweep(const Reader& r, const Json& j, SweepPlan& s) {
  const Json& sweep = r.required(j, "", "sweep");
  r.expect_object(sweep, "sweep",
                  {"law", "f_start_hz", "f_end_hz", "duration_s", "preroll_s", "postroll_s",
                   "rest_s", "sweep_after_rest_failure"});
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
  if (const Json* v = Reader::optional(sweep, "rest_s")) {
    s.rest_s = non_negative(r, *v, "sweep.rest_s");
    at_most(r, s.rest_s, kMaxRestS, "s", "sweep.rest_s");
  }
  if (const Json* v = Reader::optional(sweep, "sweep_after_rest_failure"))
    s.sweep_after_rest_failure = r.boolean(*v, "sweep.sweep_after_rest_failure");
  // Up-sweeps only: the analysis and the bandwidth definition read the curve from the low end.
  if (!(s.f_end_hz > s.f_start_hz))
    r.fail("sweep.f_end_hz", "must be above sweep.f_start_hz (" + fmt(s.f_start_hz) + " Hz)");
  // ... also as the table will see them, or its sweep would have no width.
  if (!(static_cast<float>(s.f_end_hz) > static_cast<float>(s.f_start_hz)))
    r.fail("sweep.f_end_hz", "must be above sweep.f_start_hz (" + fmt(s.f_start_hz) +
                                 " Hz) also as the table's 32-bit floats");
}

void parse_amplitude(const Reader& r, const Json& j, SweepPlan& s) {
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
}

// "analysis" (optional): the band defaults to the sweep's and must lie inside it.
AnalysisPlan parse_analysis(const Reader& r, const Json& j, const SweepPlan& s) {
  AnalysisPlan a;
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
  return a;
}

void parse_phase_limit(const Reader& r, const Json& v, AcceptanceLimits& l) {
  const std::string p = "limits.phase_at_bandwidth_deg";
  r.expect_object(v, p, {"min", "max"});
  if (const Json* m = Reader::optional(v, "min"))
    l.phase_at_bandwidth_min_deg = r.number(*m, p + ".min");
  if (const Json* m = Reader::optional(v, "max"))
    l.phase_at_bandwidth_max_deg = r.number(*m, p + ".max");
  if (!l.phase_at_bandwidth_min_deg && !l.phase_at_bandwidth_max_deg)
    r.fail(p, "give min, max or both");
  if (l.phase_at_bandwidth_min_deg && l.phase_at_bandwidth_max_deg &&
      *l.phase_at_bandwidth_min_deg > *l.phase_at_bandwidth_max_deg)
    r.fail(p + ".min", "is above .max");
}

// A gain limit must be judged at a frequency the analysis covers.
GainLimit parse_gain_limit(const Reader& r, const Json& gain, const std::string& p,
                           const AnalysisPlan& a) {
  r.expect_object(gain, p, {"f_hz", "mag_db", "tolerance_db"});
  GainLimit g;
  g.f_hz = positive(r, r.required(gain, p, "f_hz"), key_path(p, "f_hz"));
  g.mag_db = r.number(r.required(gain, p, "mag_db"), key_path(p, "mag_db"));
  g.tolerance_db = positive(r, r.required(gain, p, "tolerance_db"), key_path(p, "tolerance_db"));
  if (g.f_hz < a.f_min_hz || g.f_hz > a.f_max_hz)
    r.fail(key_path(p, "f_hz"), fmt(g.f_hz) + " Hz is outside the analysis range " +
                                    fmt(a.f_min_hz) + "-" + fmt(a.f_max_hz) + " Hz");
  return g;
}

// The mask's keys for one unit: {"min_db", "max_db"} or {"min_deg", "max_deg"}.
struct MaskKeys {
  const char* min;
  const char* max;
};

// A bound carried by only one breakpoint spans no band and would be judged nowhere.
void check_bound_spans(const Reader& r, const SpecMask& mask, const std::string& p,
                       const MaskKeys& keys) {
  for (const bool upper : {false, true}) {
    std::size_t count = 0, last = 0;
    for (std::size_t i = 0; i < mask.size(); ++i)
      if (upper ? mask[i].max.has_value() : mask[i].min.has_value()) ++count, last = i;
    if (count == 1)
      r.fail(key_path(index_path(p, last), upper ? keys.max : keys.min),
             "the only breakpoint with this bound: a bound needs two breakpoints to span a band");
  }
  // Both bounds are linear in log f between breakpoints: min <= max at every breakpoint where
  // both apply holds everywhere.
  for (std::size_t i = 0; i < mask.size(); ++i) {
    const auto lo = mask_bound_at(mask, mask[i].f_hz, false);
    const auto hi = mask_bound_at(mask, mask[i].f_hz, true);
    if (lo && hi && *lo > *hi)
      r.fail(index_path(p, i), std::string(keys.min) + " " + fmt(*lo) + " is above " + keys.max +
                                   " " + fmt(*hi) + " at " + fmt(mask[i].f_hz) +
                                   " Hz (as interpolated between the breakpoints)");
  }
}

// limits.magnitude_mask / limits.phase_mask: breakpoints in strictly increasing f inside the
// analysis band, each with at least one bound.
SpecMask parse_mask(const Reader& r, const Json& v, const std::string& p, const MaskKeys& keys,
                    const AnalysisPlan& a) {
  const Json& arr = r.expect_array(v, p);
  if (arr.size() < 2)
    r.fail(p, "at least two breakpoints are needed (got " + std::to_string(arr.size()) + ")");
  if (arr.size() > kMaxMaskBreakpoints)
    r.fail(p, "at most " + std::to_string(kMaxMaskBreakpoints) + " breakpoints (got " +
                  std::to_string(arr.size()) + ")");
  SpecMask mask;
  for (std::size_t i = 0; i < arr.size(); ++i) {
    const std::string pi = index_path(p, i);
    r.expect_object(arr[i], pi, {"f_hz", keys.min, keys.max});
    MaskBreakpoint b;
    b.f_hz = positive(r, r.required(arr[i], pi, "f_hz"), key_path(pi, "f_hz"));
    if (const Json* m = Reader::optional(arr[i], keys.min))
      b.min = r.number(*m, key_path(pi, keys.min));
    if (const Json* m = Reader::optional(arr[i], keys.max))
      b.max = r.number(*m, key_path(pi, keys.max));
    if (!b.min && !b.max)
      r.fail(pi, std::string("give ") + keys.min + ", " + keys.max + " or both");
    if (b.min && b.max && *b.min > *b.max)
      r.fail(key_path(pi, keys.min), fmt(*b.min) + " is above " + keys.max + " " + fmt(*b.max));
    if (!mask.empty() && !(b.f_hz > mask.back().f_hz))
      r.fail(key_path(pi, "f_hz"), fmt(b.f_hz) + " Hz is not above the previous breakpoint's " +
                                       fmt(mask.back().f_hz) + " Hz (strictly increasing)");
    if (b.f_hz < a.f_min_hz || b.f_hz > a.f_max_hz)
      r.fail(key_path(pi, "f_hz"), fmt(b.f_hz) + " Hz is outside the analysis range " +
                                       fmt(a.f_min_hz) + "-" + fmt(a.f_max_hz) + " Hz");
    mask.push_back(b);
  }
  check_bound_spans(r, mask, p, keys);
  return mask;
}

// limits.min_bandwidth_hz and limits.max_bandwidth_hz.
void parse_bandwidth_limits(const Reader& r, const Json& lim, const AnalysisPlan& a,
                            AcceptanceLimits& l) {
  if (const Json* v = Reader::optional(lim, "min_bandwidth_hz")) {
    l.min_bandwidth_hz = positive(r, *v, "limits.min_bandwidth_hz");
    if (*l.min_bandwidth_hz > a.f_max_hz)
      r.fail("limits.min_bandwidth_hz", fmt(*l.min_bandwidth_hz) +
                                            " Hz is above analysis.f_max_hz " + fmt(a.f_max_hz) +
                                            " Hz: it could never be shown");
  }
  if (const Json* v = Reader::optional(lim, "max_bandwidth_hz")) {
    l.max_bandwidth_hz = positive(r, *v, "limits.max_bandwidth_hz");
    // The bandwidth is found inside the band or not at all: below the band it cannot pass.
    if (*l.max_bandwidth_hz <= a.f_min_hz)
      r.fail("limits.max_bandwidth_hz", fmt(*l.max_bandwidth_hz) +
                                            " Hz is not above analysis.f_min_hz " +
                                            fmt(a.f_min_hz) + " Hz: it could never pass");
    if (l.min_bandwidth_hz && *l.max_bandwidth_hz < *l.min_bandwidth_hz)
      r.fail("limits.max_bandwidth_hz", fmt(*l.max_bandwidth_hz) +
                                            " Hz is below limits.min_bandwidth_hz " +
                                            fmt(*l.min_bandwidth_hz) + " Hz");
  }
}

// "limits": at least one, each one that can be shown inside the analysis band.
AcceptanceLimits parse_limits(const Reader& r, const Json& j, const AnalysisPlan& a) {
  const Json& lim = r.required(j, "", "limits");
  r.expect_object(
      lim, "limits",
      {"min_bandwidth_hz", "max_bandwidth_hz", "phase_at_bandwidth_deg", "gains",
       "max_cross_coupling_pct", "magnitude_mask", "phase_mask", "max_peaking_db", "guard_sigma",
       "max_bias_dps", "max_noise_density_dps_per_rthz", "min_noise_density_dps_per_rthz"});
  AcceptanceLimits l;
  parse_bandwidth_limits(r, lim, a, l);
  if (const Json* v = Reader::optional(lim, "phase_at_bandwidth_deg")) parse_phase_limit(r, *v, l);
  if (const Json* v = Reader::optional(lim, "gains")) {
    const Json& gains = r.expect_array(*v, "limits.gains");
    for (std::size_t i = 0; i < gains.size(); ++i)
      l.gains.push_back(parse_gain_limit(r, gains[i], index_path("limits.gains", i), a));
  }
  if (const Json* v = Reader::optional(lim, "max_cross_coupling_pct"))
    l.max_cross_coupling_pct = positive(r, *v, "limits.max_cross_coupling_pct");
  if (const Json* v = Reader::optional(lim, "magnitude_mask"))
    l.magnitude_mask = parse_mask(r, *v, "limits.magnitude_mask", {"min_db", "max_db"}, a);
  if (const Json* v = Reader::optional(lim, "phase_mask"))
    l.phase_mask = parse_mask(r, *v, "limits.phase_mask", {"min_deg", "max_deg"}, a);
  if (const Json* v = Reader::optional(lim, "max_peaking_db"))
    l.max_peaking_db = r.number(*v, "limits.max_peaking_db");
  if (const Json* v = Reader::optional(lim, "guard_sigma"))
    l.guard_sigma = non_negative(r, *v, "limits.guard_sigma");
  if (const Json* v = Reader::optional(lim, "max_bias_dps"))
    l.max_bias_dps = non_negative(r, *v, "limits.max_bias_dps");
  if (const Json* v = Reader::optional(lim, "max_noise_density_dps_per_rthz"))
    l.max_noise_density_dps_per_rthz = positive(r, *v, "limits.max_noise_density_dps_per_rthz");
  if (const Json* v = Reader::optional(lim, "min_noise_density_dps_per_rthz"))
    l.min_noise_density_dps_per_rthz = positive(r, *v, "limits.min_noise_density_dps_per_rthz");
  if (l.min_noise_density_dps_per_rthz && l.max_noise_density_dps_per_rthz &&
      *l.min_noise_density_dps_per_rthz > *l.max_noise_density_dps_per_rthz)
    r.fail("limits.min_noise_density_dps_per_rthz",
           "must not be above limits.max_noise_density_dps_per_rthz (" +
               fmt(*l.max_noise_density_dps_per_rthz) + ")");
  if (!l.min_bandwidth_hz && !l.max_bandwidth_hz && !l.phase_at_bandwidth_min_deg &&
      !l.phase_at_bandwidth_max_deg && l.gains.empty() && !l.max_cross_coupling_pct &&
      l.magnitude_mask.empty() && l.phase_mask.empty() && !l.max_peaking_db && !l.has_rest_limits())
    r.fail("limits", "no acceptance limit given: a test without limits cannot pass or fail");
  return l;
}

}  // namespace

TestConfig parse_test_config(const Json& j, const std::string& context) {
  const Reader r("test config: " + context);
  r.expect_object(j, "",
                  {"name", "unit", "units", "steps", "confirm_between_steps", "sweep", "amplitude",
                   "analysis", "limits"});
  TestConfig t;
  t.source = j;
  t.name = r.string(r.required(j, "", "name"), "name");
  parse_unit(r, j, t);
  t.steps = parse_steps(r, j);
  if (const Json* c = Reader::optional(j, "confirm_between_steps"))
    t.confirm_between_steps = r.boolean(*c, "confirm_between_steps");
  parse_sweep(r, j, t.sweep);
  parse_amplitude(r, j, t.sweep);
  t.analysis = parse_analysis(r, j, t.sweep);
  t.limits = parse_limits(r, j, t.analysis);
  if (t.limits.has_rest_limits() && t.sweep.rest_s == 0.0)
    r.fail("sweep.rest_s",
           "is 0, but the limits judge the unit at rest (max_bias_dps, "
           "max/min_noise_density_dps_per_rthz)");
  return t;
}

TestConfig load_test_config(const std::string& file) {
  return parse_test_config(drivers::config_json::load_file("test config", file), file);
}

namespace {

void check_units(const TestConfig& test, const std::vector<std::string>& positions,
                 std::vector<std::string>& problems) {
  if (test.units.empty()) {
    if (!positions.empty())
      problems.push_back(
          "unit: the bench has fixture positions (imus[]): name each unit and its "
          "position in units[]");
    return;
  }
  if (positions.empty()) {
    problems.push_back(
        "units: the bench has one IMU and no fixture positions: test its unit "
        "with unit, not units");
    return;
  }
  std::string known;
  for (const auto& p : positions) known += (known.empty() ? "" : ", ") + p;
  for (std::size_t i = 0; i < test.units.size(); ++i)
    if (std::find(positions.begin(), positions.end(), test.units[i].position) == positions.end())
      problems.push_back("units[" + std::to_string(i) + "].position: '" + test.units[i].position +
                         "' is not one of the bench's fixture positions (" + known + ")");
}

}  // namespace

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
  check_units(test, bench.positions, problems);
  return problems;
}

std::vector<UnitSpec> TestConfig::tested_units() const {
  if (!units.empty()) return units;
  return {UnitSpec{"", serial_number, part_number, firmware, revision}};
}

TestConfig TestConfig::for_unit(std::size_t index) const {
  const UnitSpec u = tested_units().at(index);
  TestConfig t = *this;
  t.units.clear();
  t.serial_number = u.serial_number;
  t.part_number = u.part_number;
  t.firmware = u.firmware;
  t.revision = u.revision;
  return t;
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
