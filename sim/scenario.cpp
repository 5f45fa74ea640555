#include "sim/scenario.h"

#include <cmath>
#include <fstream>
#include <limits>
#include <optional>
#include <sstream>

namespace sweepbench::sim {
namespace {

using json = nlohmann::json;
constexpr int kIntMax = std::numeric_limits<int>::max();

std::string fmt(double v) {
  std::ostringstream out;
  out.precision(10);
  out << v;
  return out.str();
}

// ---- imu.model ---------------------------------------------------------------------------

ModelSection read_section(const json& v, const std::string& path, bool denominator) {
  double f_hz = 0.0;
  std::optional<double> zeta;
  read_object(v, path,
              {required(number_field(
                   "f_hz", f_hz, denominator ? NumberRange::positive() : NumberRange::non_zero())),
               {"zeta", [&](const json& z, const std::string& p) {
                  zeta =
                      read_number(z, p, denominator ? NumberRange::positive() : NumberRange::any());
                }}});
  return zeta ? ModelSection::second(f_hz, *zeta) : ModelSection::first(f_hz);
}

FieldReader sections_reader(std::vector<ModelSection>& out, bool denominator) {
  return [&out, denominator](const json& v, const std::string& path) {
    if (!v.is_array()) fail_at(path, "must be an array of sections {\"f_hz\"[, \"zeta\"]}");
    for (std::size_t i = 0; i < v.size(); ++i)
      out.push_back(read_section(v[i], index_path(path, i), denominator));
  };
}

FieldReader poly_reader(std::vector<double>& out) {
  return [&out](const json& v, const std::string& path) {
    if (!v.is_array() || v.empty()) fail_at(path, "must be a non-empty array of numbers");
    for (std::size_t i = 0; i < v.size(); ++i)
      out.push_back(read_number(v[i], index_path(path, i)));
    if (out.front() == 0.0) fail_at(index_path(path, 0), "leading coefficient must be non-zero");
  };
}

ContinuousModel preset_at(const std::string& name, const std::string& path) {
  try {
    return ContinuousModel::preset(name);
  } catch (const std::invalid_argument& e) {
    fail_at(path, e.what());
  }
}

ContinuousModel read_model(const json& v, const std::string& path) {
  if (v.is_string()) return preset_at(v.get<std::string>(), path);
  if (!v.is_object()) fail_at(path, "must be a preset name or an object");
  if (v.contains("preset")) {
    std::string name;
    read_object(v, path, {required(string_field("preset", name))});
    return preset_at(name, child_path(path, "preset"));
  }
  double gain = 1.0;
  double delay_s = 0.0;
  std::string name = "custom";
  std::vector<ModelSection> num;
  std::vector<ModelSection> den;
  std::vector<double> num_poly;
  std::vector<double> den_poly;
  read_object(v, path,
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
    fail_at(path, e.what());
  }
}

// ---- shared pieces -----------------------------------------------------------------------

FieldReader clock_reader(DeviceClock& c) {
  return [&c](const json& v, const std::string& path) {
    read_object(v, path,
                {number_field("offset_s", c.offset_s),
                 number_field("drift_ppm", c.drift_ppm, {-1.0e4, 1.0e4})});
  };
}

FieldReader imu_noise_reader(NoiseSpec& n) {
  return [&n](const json& v, const std::string& path) {
    read_object(v, path,
                {number_field("white_dps", n.white_rms, NumberRange::non_negative()),
                 number_field("random_walk_dps_per_sqrt_s", n.random_walk_per_sqrt_s,
                              NumberRange::non_negative()),
                 number_field("drift_dps_per_s", n.drift_per_s)});
  };
}

// ---- sections ----------------------------------------------------------------------------

enum class SweepShape { log, linear, segmented };

dsp::SweepSegment read_segment(const json& v, const std::string& path) {
  dsp::SweepSegment s;
  read_object(v, path,
              {choice_field<dsp::SweepKind>(
                   "kind", s.kind,
                   {{"log", dsp::SweepKind::logarithmic}, {"linear", dsp::SweepKind::linear}}),
               required(number_field("f_start_hz", s.f_start_hz, NumberRange::positive())),
               required(number_field("f_end_hz", s.f_end_hz, NumberRange::positive())),
               required(number_field("duration_s", s.duration_s, NumberRange::positive()))});
  return s;
}

dsp::SweepLaw read_sweep(const json& v, const std::string& path) {
  SweepShape shape = SweepShape::log;
  dsp::SweepSegment single;
  double preroll_s = 2.0;
  double postroll_s = 1.0;
  std::vector<dsp::SweepSegment> segments;
  read_object(v, path,
              {choice_field<SweepShape>("kind", shape,
                                        {{"log", SweepShape::log},
                                         {"linear", SweepShape::linear},
                                         {"segmented", SweepShape::segmented}}),
               number_field("f_start_hz", single.f_start_hz, NumberRange::positive()),
               number_field("f_end_hz", single.f_end_hz, NumberRange::positive()),
               number_field("duration_s", single.duration_s, NumberRange::positive()),
               number_field("preroll_s", preroll_s, NumberRange::non_negative()),
               number_field("postroll_s", postroll_s, NumberRange::non_negative()),
               {"segments", [&](const json& s, const std::string& p) {
                  if (!s.is_array() || s.empty())
                    fail_at(p, "must be a non-empty array of segments");
                  for (std::size_t i = 0; i < s.size(); ++i)
                    segments.push_back(read_segment(s[i], index_path(p, i)));
                }}});
  const char* single_keys[] = {"f_start_hz", "f_end_hz", "duration_s"};
  if (shape == SweepShape::segmented) {
    for (const char* k : single_keys)
      if (v.contains(k))
        fail_at(child_path(path, k), "not used with kind \"segmented\" (each segment has its own)");
    if (segments.empty()) fail_at(child_path(path, "segments"), "required with kind \"segmented\"");
    for (std::size_t i = 1; i < segments.size(); ++i) {
      const double prev = segments[i - 1].f_end_hz;
      if (std::abs(segments[i].f_start_hz - prev) > 1e-9 * prev)
        fail_at(child_path(index_path(child_path(path, "segments"), i), "f_start_hz"),
                "must equal the previous segment's f_end_hz (" + fmt(prev) + " Hz)");
    }
  } else {
    if (v.contains("segments"))
      fail_at(child_path(path, "segments"), "only with kind \"segmented\"");
    for (const char* k : single_keys)
      if (!v.contains(k)) fail_at(child_path(path, k), "required");
    single.kind =
        shape == SweepShape::linear ? dsp::SweepKind::linear : dsp::SweepKind::logarithmic;
    segments = {single};
  }
  try {
    return dsp::SweepLaw(segments, preroll_s, postroll_s);
  } catch (const std::invalid_argument& e) {
    fail_at(path, e.what());
  }
}

void read_table(const json& v, const std::string& path, TableSpec& t) {
  read_object(
      v, path,
      {number_field("amplitude", t.motion.amplitude, NumberRange::positive()),
       choice_field<drivers::AmplitudeUnitCode>(
           "amplitude_unit", t.motion.amplitude_unit,
           {{"deg", drivers::AmplitudeUnitCode::deg}, {"deg/s", drivers::AmplitudeUnitCode::dps}}),
       number_field("ramp_s", t.motion.ramp_s, NumberRange::positive()),
       number_field("servo_bandwidth_hz", t.motion.servo_bandwidth_hz, NumberRange::non_negative()),
       number_field("feedback_noise_deg", t.feedback_noise_deg, NumberRange::non_negative()),
       object_field("limits", [&t](const json& l, const std::string& p) {
         read_object(
             l, p,
             {number_field("max_angle_deg", t.limits.max_angle_deg, NumberRange::positive()),
              number_field("max_rate_dps", t.limits.max_rate_dps, NumberRange::positive()),
              number_field("max_accel_dps2", t.limits.max_accel_dps2, NumberRange::positive()),
              number_field("f_max_hz", t.limits.f_max_hz, NumberRange::positive())});
       })});
}

void read_reference(const json& v, const std::string& path, ReferenceSpec& r) {
  auto noise_for = [&r](ReferenceQuantity q) -> FieldReader {
    return [&r, q](const json& n, const std::string& p) {
      if (r.quantity != q)
        fail_at(p, std::string("only with quantity \"") + to_string(q) + "\" (use noise_" +
                       (q == ReferenceQuantity::angle ? "dps" : "deg") + ")");
      r.noise_rms = read_number(n, p, NumberRange::non_negative());
    };
  };
  read_object(
      v, path,
      {choice_field<ReferenceQuantity>(
           "quantity", r.quantity,
           {{"rate", ReferenceQuantity::rate}, {"angle", ReferenceQuantity::angle}}),
       number_field("rate_hz", r.rate_hz, NumberRange::positive()),
       {"noise_dps", noise_for(ReferenceQuantity::rate)},
       {"noise_deg", noise_for(ReferenceQuantity::angle)},
       object_field("clock", clock_reader(r.clock)),
       number_field("delay_s", r.delay_s, NumberRange::non_negative()),
       object_field("adc", [&r](const json& a, const std::string& p) {
         if (r.quantity != ReferenceQuantity::angle) fail_at(p, "only with quantity \"angle\"");
         AdcSpec adc;
         read_object(
             a, p,
             {integer_field("bits", adc.bits, 2, 31),
              number_field("range_v", adc.range_v, NumberRange::positive()),
              required(number_field("gain_deg_per_v", adc.gain_deg_per_v, NumberRange::non_zero())),
              number_field("offset_v", adc.offset_v),
              number_field("noise_v", adc.noise_v, NumberRange::non_negative())});
         r.adc = adc;
       })});
}

void read_imu(const json& v, const std::string& path, Scenario& sc) {
  ImuSpec& imu = sc.imu;
  bool cross_noise_given = false;
  read_object(
      v, path,
      {{"model", [&imu](const json& m, const std::string& p) { imu.model = read_model(m, p); }},
       number_field("internal_rate_hz", imu.internal_rate_hz, NumberRange::positive()),
       integer_field("average", imu.average, 1, kIntMax),
       integer_field("decimation", imu.decimation, 1, kIntMax),
       object_field("noise", imu_noise_reader(imu.noise)),
       object_field("clock", clock_reader(imu.clock)),
       number_field("latency_s", sc.imu_latency_s, NumberRange::non_negative()),
       number_field("jitter_s", sc.imu_jitter_s, NumberRange::non_negative()),
       number_field("quantisation_dps", imu.quantisation_dps, NumberRange::non_negative()),
       choice_field<int>("axis", imu.sensitive_axis, {{"x", 0}, {"y", 1}, {"z", 2}}),
       {"axis_sign",
        [&imu](const json& s, const std::string& p) {
          if (!s.is_number_integer() || (s.get<std::int64_t>() != 1 && s.get<std::int64_t>() != -1))
            fail_at(p, "must be 1 or -1");
          imu.axis_sign = static_cast<double>(s.get<std::int64_t>());
        }},
       number_field("scale_factor", imu.scale_factor, NumberRange::non_zero()),
       object_field("cross_axis",
                    [&](const json& c, const std::string& p) {
                      read_object(c, p,
                                  {number_field("coupling", imu.cross_coupling, {-1.0, 1.0}),
                                   object_field("noise", [&](const json& n, const std::string& q) {
                                     cross_noise_given = true;
                                     imu_noise_reader(imu.cross_axis_noise)(n, q);
                                   })});
                    }),
       integer_field("quadrature_nodes", imu.quadrature_nodes, 0, 12)});
  if (!cross_noise_given) imu.cross_axis_noise = imu.noise;
}

// ---- cross-field checks ------------------------------------------------------------------

void check_consistency(const Scenario& sc) {
  const double total_s = sc.sweep.total_duration_s();
  if (sc.table.motion.ramp_s > 0.5 * total_s)
    fail_at("table.ramp_s", "must be <= half the motion's duration (" + fmt(0.5 * total_s) + " s)");
  const TableMotion motion = sc.table_motion();
  const drivers::SweepPeaks peaks = motion.nominal_peaks();
  const TableLimits& lim = sc.table.limits;
  auto limit = [](double need, double have, const char* key, const char* unit) {
    if (need > have)
      fail_at(std::string("table.limits.") + key, "the sweep needs " + fmt(need) + " " + unit +
                                                      ", above this limit (" + fmt(have) + ")");
  };
  limit(peaks.angle_deg, lim.max_angle_deg, "max_angle_deg", "deg");
  limit(peaks.rate_dps, lim.max_rate_dps, "max_rate_dps", "deg/s");
  limit(peaks.accel_dps2, lim.max_accel_dps2, "max_accel_dps2", "deg/s^2");
  limit(peaks.f_max_hz, lim.f_max_hz, "f_max_hz", "Hz");

  const double f_max = sc.sweep.f_max_hz();
  const double imu_nyquist_hz = 0.5 * sc.imu.internal_rate_hz / sc.imu.decimation;
  if (!(f_max < imu_nyquist_hz))
    fail_at("sweep", "highest frequency " + fmt(f_max) +
                         " Hz must be below the IMU output's Nyquist " + "frequency " +
                         fmt(imu_nyquist_hz) + " Hz (imu.internal_rate_hz / imu.decimation / 2)");
  const double ref_nyquist_hz = 0.5 * sc.reference.rate_hz;
  if (!(f_max < ref_nyquist_hz))
    fail_at("sweep", "highest frequency " + fmt(f_max) +
                         " Hz must be below the reference's Nyquist " + "frequency " +
                         fmt(ref_nyquist_hz) + " Hz (reference.rate_hz / 2)");
  const double half_period_s = 0.5 * sc.imu.decimation / sc.imu.internal_rate_hz;
  if (!(sc.imu_jitter_s < half_period_s))
    fail_at("imu.jitter_s", "must be < half the output period (" + fmt(half_period_s) +
                                " s) so that response stamps stay increasing");
}

}  // namespace

Scenario parse_scenario(const json& j) {
  Scenario sc;
  sc.source = j;
  read_object(
      j, "",
      {required(string_field("name", sc.name, true)), string_field("description", sc.description),
       uint64_field("seed", sc.seed),
       required(
           {"sweep", [&sc](const json& v, const std::string& p) { sc.sweep = read_sweep(v, p); }}),
       object_field("table",
                    [&sc](const json& v, const std::string& p) { read_table(v, p, sc.table); }),
       object_field(
           "reference",
           [&sc](const json& v, const std::string& p) { read_reference(v, p, sc.reference); }),
       object_field("imu", [&sc](const json& v, const std::string& p) { read_imu(v, p, sc); }),
       opaque_object_field("transports", sc.transports), opaque_object_field("faults", sc.faults),
       opaque_object_field("gpio", sc.gpio)});
  if (!j.contains("imu")) sc.imu.cross_axis_noise = sc.imu.noise;
  check_consistency(sc);
  return sc;
}

Scenario load_scenario(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw ScenarioError(path.string() + ": cannot open scenario file");
  json j;
  try {
    j = json::parse(in);
  } catch (const json::parse_error& e) {
    throw ScenarioError(path.string() + ": invalid JSON: " + e.what());
  }
  try {
    return parse_scenario(j);
  } catch (const ScenarioError& e) {
    throw ScenarioError(path.string() + ": " + e.what());
  }
}

}  // namespace sweepbench::sim
