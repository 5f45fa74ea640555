#include "sim/scenario.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <vector>

#include "drivers/config_json.h"

namespace sweepbench::sim {
namespace {

using json = nlohmann::json;
using drivers::config_json::any_object_field;
using drivers::config_json::Choice;
using drivers::config_json::choice_field;
using drivers::config_json::FieldRead;
using drivers::config_json::index_path;
using drivers::config_json::integer_field;
using drivers::config_json::key_path;
using drivers::config_json::number_field;
using drivers::config_json::NumberRange;
using drivers::config_json::object_field;
using drivers::config_json::Reader;
using drivers::config_json::required;
using drivers::config_json::string_field;
using drivers::config_json::uint64_field;
constexpr int kIntMax = std::numeric_limits<int>::max();

std::string fmt(double v) {
  std::ostringstream out;
  out.precision(10);
  out << v;
  return out.str();
}

// ---- imu.model ---------------------------------------------------------------------------

ModelSection read_section(const Reader& r, const json& v, const std::string& path,
                          bool denominator) {
  double f_hz = 0.0;
  std::optional<double> zeta;
  r.read_object(
      v, path,
      {required(number_field("f_hz", f_hz,
                             denominator ? NumberRange::positive() : NumberRange::non_zero())),
       {"zeta", [&](const Reader& rz, const json& z, const std::string& p) {
          zeta = rz.number(z, p, denominator ? NumberRange::positive() : NumberRange::any());
        }}});
  return zeta ? ModelSection::second(f_hz, *zeta) : ModelSection::first(f_hz);
}

FieldRead sections_reader(std::vector<ModelSection>& out, bool denominator) {
  return [&out, denominator](const Reader& r, const json& v, const std::string& path) {
    if (!v.is_array())
      r.fail(path, "expected an array of sections {\"f_hz\"[, \"zeta\"]}, got " +
                       std::string(v.type_name()));
    for (std::size_t i = 0; i < v.size(); ++i)
      out.push_back(read_section(r, v[i], index_path(path, i), denominator));
  };
}

FieldRead poly_reader(std::vector<double>& out) {
  return [&out](const Reader& r, const json& v, const std::string& path) {
    if (!v.is_array() || v.empty())
      r.fail(path, "expected a non-empty array of numbers, got " +
                       (v.is_array() ? std::string("[]") : std::string(v.type_name())));
    for (std::size_t i = 0; i < v.size(); ++i) out.push_back(r.number(v[i], index_path(path, i)));
    if (out.front() == 0.0) r.fail(index_path(path, 0), "leading coefficient must be non-zero");
  };
}

ContinuousModel preset_at(const Reader& r, const std::string& name, const std::string& path) {
  try {
    return ContinuousModel::preset(name);
  } catch (const std::invalid_argument& e) {
    r.fail(path, e.what());
  }
}

ContinuousModel read_model(const Reader& r, const json& v, const std::string& path) {
  if (v.is_string()) return preset_at(r, v.get<std::string>(), path);
  if (!v.is_object())
    r.fail(path, "expected a preset name or an object, got " + std::string(v.type_name()));
  if (v.contains("preset")) {
    std::string name;
    r.read_object(v, path, {required(string_field("preset", name))});
    return preset_at(r, name, key_path(path, "preset"));
  }
  double gain = 1.0;
  double delay_s = 0.0;
  std::string name = "custom";
  std::vector<ModelSection> num;
  std::vector<ModelSection> den;
  std::vector<double> num_poly;
  std::vector<double> den_poly;
  r.read_object(v, path,
                {string_field("name", name, true),
                 number_field("gain", gain, NumberRange::non_zero()),
                 {"numerator", sections_reader(num, false)},
                 {"denominator", sections_reader(den, true)},
                 {"numerator_poly", poly_reader(num_poly)},
                 {"denominator_poly", poly_reader(den_poly)},
                 number_field("delay_s", delay_s, NumberRange::non_negative())});
  try {
    return ContinuousModel(gain, num, den, num_poly, den_poly, delay_s, name);
  } catch (const std::invalid_argument& e) {
    r.fail(path, e.what());
  }
}

// ---- shared pieces -----------------------------------------------------------------------

FieldRead clock_reader(DeviceClock& c) {
  return [&c](const Reader& r, const json& v, const std::string& path) {
    r.read_object(v, path,
                  {number_field("offset_s", c.offset_s),
                   number_field("drift_ppm", c.drift_ppm, {-1.0e4, 1.0e4})});
  };
}

FieldRead imu_noise_reader(NoiseSpec& n) {
  return [&n](const Reader& r, const json& v, const std::string& path) {
    r.read_object(v, path,
                  {number_field("bias_dps", n.bias),
                   number_field("white_dps", n.white_rms, NumberRange::non_negative()),
                   number_field("random_walk_dps_per_sqrt_s", n.random_walk_per_sqrt_s,
                                NumberRange::non_negative()),
                   number_field("drift_dps_per_s", n.drift_per_s)});
  };
}

// ---- sections ----------------------------------------------------------------------------

enum class SweepShape { log, linear, segmented };

constexpr Choice<dsp::SweepKind> kSegmentKinds[] = {{"log", dsp::SweepKind::logarithmic},
                                                    {"linear", dsp::SweepKind::linear}};
constexpr Choice<SweepShape> kSweepShapes[] = {
    {"log", SweepShape::log}, {"linear", SweepShape::linear}, {"segmented", SweepShape::segmented}};
constexpr Choice<drivers::AmplitudeUnitCode> kAmplitudeUnits[] = {
    {"deg", drivers::AmplitudeUnitCode::deg}, {"deg/s", drivers::AmplitudeUnitCode::dps}};
constexpr Choice<ReferenceQuantity> kQuantities[] = {{"rate", ReferenceQuantity::rate},
                                                     {"angle", ReferenceQuantity::angle}};
constexpr Choice<int> kAxes[] = {{"x", 0}, {"y", 1}, {"z", 2}};

dsp::SweepSegment read_segment(const Reader& r, const json& v, const std::string& path) {
  dsp::SweepSegment s;
  r.read_object(v, path,
                {choice_field("kind", s.kind, "segment kind", kSegmentKinds),
                 required(number_field("f_start_hz", s.f_start_hz, NumberRange::positive())),
                 required(number_field("f_end_hz", s.f_end_hz, NumberRange::positive())),
                 required(number_field("duration_s", s.duration_s, NumberRange::positive()))});
  return s;
}

dsp::SweepLaw read_sweep(const Reader& r, const json& v, const std::string& path) {
  SweepShape shape = SweepShape::log;
  dsp::SweepSegment single;
  double preroll_s = 2.0;
  double postroll_s = 1.0;
  std::vector<dsp::SweepSegment> segments;
  r.read_object(v, path,
                {choice_field("kind", shape, "sweep kind", kSweepShapes),
                 number_field("f_start_hz", single.f_start_hz, NumberRange::positive()),
                 number_field("f_end_hz", single.f_end_hz, NumberRange::positive()),
                 number_field("duration_s", single.duration_s, NumberRange::positive()),
                 number_field("preroll_s", preroll_s, NumberRange::non_negative()),
                 number_field("postroll_s", postroll_s, NumberRange::non_negative()),
                 {"segments", [&](const Reader& rs, const json& s, const std::string& p) {
                    if (!s.is_array() || s.empty())
                      rs.fail(p, "expected a non-empty array of segments, got " +
                                     (s.is_array() ? std::string("[]") : std::string(s.type_name())));
                    for (std::size_t i = 0; i < s.size(); ++i)
                      segments.push_back(read_segment(rs, s[i], index_path(p, i)));
                  }}});
  const char* single_keys[] = {"f_start_hz", "f_end_hz", "duration_s"};
  if (shape == SweepShape::segmented) {
    for (const char* k : single_keys)
      if (v.contains(k))
        r.fail(key_path(path, k), "not used with kind \"segmented\" (each segment has its own)");
    if (segments.empty())
      r.fail(key_path(path, "segments"), "missing (required with kind \"segmented\")");
    for (std::size_t i = 1; i < segments.size(); ++i) {
      const double prev = segments[i - 1].f_end_hz;
      if (std::abs(segments[i].f_start_hz - prev) > 1e-9 * prev)
        r.fail(key_path(index_path(key_path(path, "segments"), i), "f_start_hz"),
               "must equal the previous segment's f_end_hz (" + fmt(prev) + " Hz)");
    }
  } else {
    if (v.contains("segments")) r.fail(key_path(path, "segments"), "only with kind \"segmented\"");
    for (const char* k : single_keys)
      if (!v.contains(k)) r.fail(key_path(path, k), "missing");
    single.kind =
        shape == SweepShape::linear ? dsp::SweepKind::linear : dsp::SweepKind::logarithmic;
    segments = {single};
  }
  try {
    return dsp::SweepLaw(segments, preroll_s, postroll_s);
  } catch (const std::invalid_argument& e) {
    r.fail(path, e.what());
  }
}

void read_table(const Reader& r, const json& v, const std::string& path, TableSpec& t) {
  r.read_object(
      v, path,
      {number_field("amplitude", t.motion.amplitude, NumberRange::positive()),
       choice_field("amplitude_unit", t.motion.amplitude_unit, "amplitude unit", kAmplitudeUnits),
       number_field("ramp_s", t.motion.ramp_s, NumberRange::positive()),
       number_field("servo_bandwidth_hz", t.motion.servo_bandwidth_hz, NumberRange::non_negative()),
       number_field("amplitude_error_pct", t.motion.amplitude_error_pct, {-99.0, 1000.0}),
       object_field("harmonics",
                    [&t](const Reader& rh, const json& h, const std::string& p) {
                      std::vector<drivers::config_json::Field> fields;
                      for (std::size_t k = 2; k < t.motion.harmonics.size(); ++k)
                        fields.push_back(number_field("h" + std::to_string(k),
                                                      t.motion.harmonics[k], {0.0, 0.5}));
                      rh.read_object(h, p, fields);
                    }),
       number_field("feedback_noise_deg", t.feedback_noise_deg, NumberRange::non_negative()),
       object_field("limits", [&t](const Reader& rl, const json& l, const std::string& p) {
         rl.read_object(
             l, p,
             {number_field("max_angle_deg", t.limits.max_angle_deg, NumberRange::positive()),
              number_field("max_rate_dps", t.limits.max_rate_dps, NumberRange::positive()),
              number_field("max_accel_dps2", t.limits.max_accel_dps2, NumberRange::positive()),
              number_field("f_max_hz", t.limits.f_max_hz, NumberRange::positive())});
       })});
}

void read_reference(const Reader& r, const json& v, const std::string& path, ReferenceSpec& ref) {
  auto noise_for = [&ref](ReferenceQuantity q) -> FieldRead {
    return [&ref, q](const Reader& rn, const json& n, const std::string& p) {
      if (ref.quantity != q)
        rn.fail(p, std::string("only with quantity \"") + to_string(q) + "\" (use noise_" +
                       (q == ReferenceQuantity::angle ? "dps" : "deg") + ")");
      ref.noise_rms = rn.number(n, p, NumberRange::non_negative());
    };
  };
  r.read_object(
      v, path,
      {choice_field("quantity", ref.quantity, "quantity", kQuantities),
       number_field("rate_hz", ref.rate_hz, NumberRange::positive()),
       {"noise_dps", noise_for(ReferenceQuantity::rate)},
       {"noise_deg", noise_for(ReferenceQuantity::angle)},
       object_field("clock", clock_reader(ref.clock)),
       number_field("delay_s", ref.delay_s, NumberRange::non_negative()),
       object_field("adc", [&ref](const Reader& ra, const json& a, const std::string& p) {
         if (ref.quantity != ReferenceQuantity::angle) ra.fail(p, "only with quantity \"angle\"");
         AdcSpec adc;
         ra.read_object(
             a, p,
             {integer_field("bits", adc.bits, 2, 31),
              number_field("range_v", adc.range_v, NumberRange::positive()),
              required(number_field("gain_deg_per_v", adc.gain_deg_per_v, NumberRange::non_zero())),
              number_field("offset_v", adc.offset_v),
              number_field("noise_v", adc.noise_v, NumberRange::non_negative())});
         ref.adc = adc;
       })});
}

// The keys of an "imu" object, which every "imus" entry has too: the chain into `imu`, the
// transport timing into latency_s and jitter_s. cross_noise_given tells whether
// cross_axis.noise was there (otherwise the cross axes get `noise`).
std::vector<drivers::config_json::Field> imu_fields(ImuSpec& imu, double& latency_s,
                                                    double& jitter_s, bool& cross_noise_given) {
  return {
      {"model", [&imu](const Reader& rm, const json& m,
                       const std::string& p) { imu.model = read_model(rm, m, p); }},
      number_field("internal_rate_hz", imu.internal_rate_hz, NumberRange::positive()),
      integer_field("average", imu.average, 1, kIntMax),
      integer_field("decimation", imu.decimation, 1, kIntMax),
      object_field("noise", imu_noise_reader(imu.noise)),
      object_field("clock", clock_reader(imu.clock)),
      number_field("latency_s", latency_s, NumberRange::non_negative()),
      number_field("jitter_s", jitter_s, NumberRange::non_negative()),
      number_field("quantisation_dps", imu.quantisation_dps, NumberRange::non_negative()),
      choice_field("axis", imu.sensitive_axis, "axis", kAxes),
      {"axis_sign",
       [&imu](const Reader& rs, const json& s, const std::string& p) {
         // Judged on the exact JSON integer, as the daemon's test configs judge "sign".
         const std::int64_t sign = rs.integer(s, p, -1, 1);
         if (sign == 0) rs.fail(p, "must be 1 or -1 (got 0)");
         imu.axis_sign = static_cast<double>(sign);
       }},
      number_field("scale_factor", imu.scale_factor, NumberRange::non_zero()),
      object_field(
          "cross_axis",
          [&imu, &cross_noise_given](const Reader& rc, const json& c, const std::string& p) {
            rc.read_object(
                c, p,
                {number_field("coupling", imu.cross_coupling, {-1.0, 1.0}),
                 object_field("noise", [&](const Reader& rn, const json& n, const std::string& q) {
                   cross_noise_given = true;
                   imu_noise_reader(imu.cross_axis_noise)(rn, n, q);
                 })});
          }),
      integer_field("quadrature_nodes", imu.quadrature_nodes, 0, 12),
      object_field("stuck_axes", [&imu](const Reader& rs, const json& s, const std::string& p) {
        std::array<double, 3> value{};
        rs.read_object(s, p,
                       {number_field("x", value[0]), number_field("y", value[1]),
                        number_field("z", value[2])});
        for (const auto& [name, axis] : kAxes)
          if (s.contains(std::string(name)))
            imu.stuck_dps[static_cast<std::size_t>(axis)] = value[static_cast<std::size_t>(axis)];
      })};
}

void read_imu(const Reader& r, const json& v, const std::string& path, Scenario& sc) {
  bool cross_noise_given = false;
  r.read_object(v, path, imu_fields(sc.imu, sc.imu_latency_s, sc.imu_jitter_s, cross_noise_given));
  if (!cross_noise_given) sc.imu.cross_axis_noise = sc.imu.noise;
}

// ---- imus: several units on one table -----------------------------------------------------

constexpr Choice<ImuTransportKind> kImuTransports[] = {{"serial", ImuTransportKind::serial},
                                                       {"can", ImuTransportKind::can}};

bool is_position_name(const std::string& s) {
  if (s.empty() || s.size() > 16) return false;
  return std::all_of(s.begin(), s.end(), [](char c) {
    return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' ||
           c == '-';
  });
}

bool is_printable_ascii(const std::string& s) {
  return std::all_of(s.begin(), s.end(), [](char c) { return c >= 0x20 && c <= 0x7E; });
}

// The keys only an "imus" entry has, read before the imu keys (in table order, so transport is
// known when can_id_offset, can_bus and faults are read).
std::vector<drivers::config_json::Field> position_fields(ImuPosition& u) {
  return {required({"position",
                    [&u](const Reader& r, const json& v, const std::string& p) {
                      u.position = r.string(v, p);
                      if (!is_position_name(u.position))
                        r.fail(p, "must be 1-16 characters of [A-Za-z0-9_-] (got \"" +
                                      drivers::config_json::escape_bytes(u.position) + "\")");
                    }}),
          {"serial_number",
           [&u](const Reader& r, const json& v, const std::string& p) {
             u.serial_number = r.string(v, p);
             if (u.serial_number.empty() || u.serial_number.size() > 64 ||
                 !is_printable_ascii(u.serial_number))
               r.fail(p, "must be 1-64 printable ASCII characters");
           }},
          required(choice_field("transport", u.transport, "transport", kImuTransports)),
          {"can_id_offset",
           [&u](const Reader& r, const json& v, const std::string& p) {
             if (u.transport != ImuTransportKind::can) r.fail(p, "only with transport \"can\"");
             u.can_id_offset = static_cast<std::uint32_t>(r.uint64(v, p, 0x1FFFFFFF));
           }},
          {"can_bus",
           [&u](const Reader& r, const json& v, const std::string& p) {
             if (u.transport != ImuTransportKind::can) r.fail(p, "only with transport \"can\"");
             u.can_bus = r.string(v, p);
             // The name is also a socket file's and a SocketCAN interface's name.
             if (!is_position_name(u.can_bus))
               r.fail(p, "must be 1-16 characters of [A-Za-z0-9_-] (got \"" +
                             drivers::config_json::escape_bytes(u.can_bus) + "\")");
           }},
          {"faults", [&u](const Reader& r, const json& v, const std::string& p) {
             u.faults = r.expect_any_object(v, p);
           }}};
}

ImuPosition read_position(const Reader& r, const json& v, const std::string& path,
                          std::size_t index, std::uint64_t seed) {
  ImuPosition u;
  bool cross_noise_given = false;
  std::vector<drivers::config_json::Field> fields = position_fields(u);
  for (auto& f : imu_fields(u.imu, u.latency_s, u.jitter_s, cross_noise_given))
    fields.push_back(std::move(f));
  r.read_object(v, path, fields);
  if (!cross_noise_given) u.imu.cross_axis_noise = u.imu.noise;
  if (u.serial_number.empty()) u.serial_number = "SIM-" + u.position;
  u.seed = derive_seed(seed, kImuPositionSeedStream + index);
  return u;
}

void read_imus(const Reader& r, const json& v, const std::string& path, Scenario& sc) {
  if (!v.is_array() || v.empty() || v.size() > kMaxImuPositions)
    r.fail(path,
           "expected an array of 1 to " + std::to_string(kMaxImuPositions) +
               " IMU positions, got " +
               (v.is_array() ? std::to_string(v.size()) + " entries" : std::string(v.type_name())));
  for (std::size_t i = 0; i < v.size(); ++i) {
    sc.imus.push_back(read_position(r, v[i], index_path(path, i), i, sc.seed));
    for (std::size_t k = 0; k < i; ++k)
      if (sc.imus[k].position == sc.imus[i].position)
        r.fail(key_path(index_path(path, i), "position"),
               "\"" + sc.imus[i].position + "\" is already " + index_path(path, k) +
                   "'s position (positions must be unique)");
  }
  const ImuPosition& first = sc.imus.front();
  sc.imu = first.imu;
  sc.imu_latency_s = first.latency_s;
  sc.imu_jitter_s = first.jitter_s;
}

// ---- cross-field checks ------------------------------------------------------------------

void check_consistency(const Reader& r, const Scenario& sc) {
  const double total_s = sc.sweep.total_duration_s();
  if (sc.table.motion.ramp_s > 0.5 * total_s)
    r.fail("table.ramp_s", "must be <= half the motion's duration (" + fmt(0.5 * total_s) + " s)");
  const TableMotion motion = sc.table_motion();
  const drivers::SweepPeaks peaks = motion.nominal_peaks();
  const TableLimits& lim = sc.table.limits;
  auto limit = [&r](double need, double have, const char* key, const char* unit) {
    if (need > have)
      r.fail(std::string("table.limits.") + key, "the sweep needs " + fmt(need) + " " + unit +
                                                     ", above this limit (" + fmt(have) + ")");
  };
  limit(peaks.angle_deg, lim.max_angle_deg, "max_angle_deg", "deg");
  limit(peaks.rate_dps, lim.max_rate_dps, "max_rate_dps", "deg/s");
  limit(peaks.accel_dps2, lim.max_accel_dps2, "max_accel_dps2", "deg/s^2");
  limit(peaks.f_max_hz, lim.f_max_hz, "f_max_hz", "Hz");
}

// The sweep against one IMU's output rate, its jitter against its output period; `path` is the
// IMU's ("imu" or "imus[i]").
void check_imu_consistency(const Reader& r, const Scenario& sc, const ImuSpec& imu, double jitter_s,
                           const std::string& path) {
  const double f_max = sc.sweep.f_max_hz();
  const double imu_nyquist_hz = 0.5 * imu.internal_rate_hz / imu.decimation;
  if (!(f_max < imu_nyquist_hz))
    r.fail("sweep", "highest frequency " + fmt(f_max) +
                        " Hz must be below the IMU output's Nyquist " + "frequency " +
                        fmt(imu_nyquist_hz) + " Hz (" + path + ".internal_rate_hz / " + path +
                        ".decimation / 2)");
  const double half_period_s = 0.5 * imu.decimation / imu.internal_rate_hz;
  if (!(jitter_s < half_period_s))
    r.fail(key_path(path, "jitter_s"), "must be < half the output period (" + fmt(half_period_s) +
                                           " s) so that response stamps stay increasing");
}

void check_reference_nyquist(const Reader& r, const Scenario& sc) {
  const double ref_nyquist_hz = 0.5 * sc.reference.rate_hz;
  if (!(sc.sweep.f_max_hz() < ref_nyquist_hz))
    r.fail("sweep", "highest frequency " + fmt(sc.sweep.f_max_hz()) +
                        " Hz must be below the reference's Nyquist " + "frequency " +
                        fmt(ref_nyquist_hz) + " Hz (reference.rate_hz / 2)");
}

Scenario parse(const json& j) {
  const Reader r(kScenarioContext);
  Scenario sc;
  sc.source = j;
  if (j.is_object() && j.contains("imu") && j.contains("imus"))
    r.fail("imus", "not with imu: give either imu (one IMU) or imus (several on one table)");
  r.read_object(
      j, "",
      {required(string_field("name", sc.name, true)),
       string_field("description", sc.description),
       uint64_field("seed", sc.seed),
       required({"sweep", [&sc](const Reader& rs, const json& v,
                                const std::string& p) { sc.sweep = read_sweep(rs, v, p); }}),
       object_field("table", [&sc](const Reader& rt, const json& v,
                                   const std::string& p) { read_table(rt, v, p, sc.table); }),
       object_field("reference",
                    [&sc](const Reader& rr, const json& v, const std::string& p) {
                      read_reference(rr, v, p, sc.reference);
                    }),
       object_field("imu", [&sc](const Reader& ri, const json& v,
                                 const std::string& p) { read_imu(ri, v, p, sc); }),
       {"imus",
        [&sc](const Reader& ri, const json& v, const std::string& p) { read_imus(ri, v, p, sc); }},
       any_object_field("transports", sc.transports),
       any_object_field("faults", sc.faults),
       any_object_field("gpio", sc.gpio)});
  if (!j.contains("imu") && !j.contains("imus")) sc.imu.cross_axis_noise = sc.imu.noise;
  check_consistency(r, sc);
  if (sc.imus.empty()) check_imu_consistency(r, sc, sc.imu, sc.imu_jitter_s, "imu");
  for (std::size_t i = 0; i < sc.imus.size(); ++i)
    check_imu_consistency(r, sc, sc.imus[i].imu, sc.imus[i].jitter_s, index_path("imus", i));
  check_reference_nyquist(r, sc);
  return sc;
}

}  // namespace

Scenario parse_scenario(const json& j) {
  try {
    return parse(j);
  } catch (const ScenarioError&) {
    throw;
  } catch (const std::invalid_argument& e) {  // the reader's errors: "scenario: <path>: ..."
    throw ScenarioError(e.what());
  }
}

Scenario load_scenario(const std::filesystem::path& path) {
  json j;
  try {
    j = drivers::config_json::load_file(kScenarioContext, path.string());
  } catch (const std::invalid_argument& e) {
    throw ScenarioError(e.what());
  }
  try {
    return parse_scenario(j);
  } catch (const ScenarioError& e) {
    throw ScenarioError(path.string() + ": " + e.what());
  }
}

}  // namespace sweepbench::sim
