#include "daemon/analysis/calibration.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <vector>

#include "daemon/analysis/offline_analysis.h"
#include "daemon/record/disk.h"
#include "daemon/analysis/run_analysis.h"
#include "dsp/bode_metrics.h"

namespace sweepbench::daemon {

namespace {
constexpr double kMaxPhaseRmsDeg = 1.0;
constexpr std::size_t kMinPoints = 20;

nlohmann::json read_json(const std::string& file) {
  std::ifstream in(file);
  if (!in) throw InputError(file + ": cannot open");
  try {
    return nlohmann::json::parse(in);
  } catch (const nlohmann::json::exception& e) {
    throw InputError(file + ": invalid JSON: " + e.what());
  }
}
}  // namespace

KnownResponse ideal_response() {
  return {"ideal", [](double) { return std::complex<double>(1.0, 0.0); }};
}

KnownResponse load_known_response(const std::string& file) {
  const nlohmann::json j = read_json(file);
  const char* key = j.contains("imu_points") ? "imu_points" : "points";
  if (!j.contains(key) || !j[key].is_array() || j[key].size() < 2)
    throw InputError(file + ": needs \"points\" (or \"imu_points\"): an array of at least 2");
  struct P {
    double log_f, mag_db, phase_deg;
  };
  std::vector<P> pts;
  for (std::size_t i = 0; i < j[key].size(); ++i) {
    const auto& p = j[key][i];
    const std::string where = file + ": " + key + "[" + std::to_string(i) + "]";
    if (!p.is_object() || !p.contains("f_hz") || !p.contains("mag_db") ||
        !p.contains("phase_deg") || !p["f_hz"].is_number() || !p["mag_db"].is_number() ||
        !p["phase_deg"].is_number())
      throw InputError(where + ": needs numbers f_hz, mag_db, phase_deg");
    const double f = p["f_hz"];
    if (!(f > 0.0) || (!pts.empty() && std::log(f) <= pts.back().log_f))
      throw InputError(where + ": f_hz must be > 0 and increasing");
    pts.push_back({std::log(f), p["mag_db"], p["phase_deg"]});
  }
  return {file, [pts](double f_hz) {
            const double x = std::log(f_hz);
            auto it = std::lower_bound(pts.begin(), pts.end(), x,
                                       [](const P& p, double v) { return p.log_f < v; });
            if (it == pts.begin()) it = pts.begin() + 1;
            if (it == pts.end()) it = pts.end() - 1;
            const P& a = *(it - 1);
            const P& b = *it;
            const double w = (x - a.log_f) / (b.log_f - a.log_f);
            const double mag = std::pow(10.0, (a.mag_db + w * (b.mag_db - a.mag_db)) / 20.0);
            const double ph =
                (a.phase_deg + w * (b.phase_deg - a.phase_deg)) * std::numbers::pi / 180.0;
            return std::polar(mag, ph);
          }};
}

CalibrationResult calibrate_run(const std::string& run_dir, const KnownResponse& known,
                                const dsp::BodeOptions& options) {
  const RunStreams streams = load_run_streams(run_dir);
  const OfflineResult result = analyze_gridded(streams.reference, streams.response, options, {});
  const auto& pts = result.summary.points;
  if (pts.size() < kMinPoints)
    throw InputError(run_dir + ": only " + std::to_string(pts.size()) +
                     " valid Bode points; calibration needs " + std::to_string(kMinPoints));
  std::vector<double> f;
  for (const auto& p : pts) f.push_back(p.f_hz);
  const std::vector<double> known_phase = dsp::exact_unwrapped_phase_deg(known.h, f.front(), f);
  // Weighted least squares through the origin: e_i = -360 f_i tau.
  double swff = 0.0, swfe = 0.0, mag_sum = 0.0;
  std::vector<double> e(pts.size()), w(pts.size());
  for (std::size_t i = 0; i < pts.size(); ++i) {
    e[i] = pts[i].phase_deg - known_phase[i];
    const double sigma = std::max(pts[i].phase_sigma_deg, 1e-3);
    w[i] = 1.0 / (sigma * sigma);
    swff += w[i] * f[i] * f[i];
    swfe += w[i] * f[i] * e[i];
    mag_sum += pts[i].mag_db - 20.0 * std::log10(std::abs(known.h(f[i])));
  }
  CalibrationResult r;
  r.residual_delay_s = -swfe / swff / 360.0;
  double rss = 0.0, sw = 0.0;
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const double res = e[i] + 360.0 * f[i] * r.residual_delay_s;
    rss += res * res;
    sw += w[i] * res * res;
  }
  const double n = static_cast<double>(pts.size());
  r.phase_rms_deg = std::sqrt(rss / n);
  // sigma of tau: the weighted residual scatter scaled to the fit (Birge ratio >= 1).
  const double birge = std::max(1.0, sw / (n - 1.0));
  r.uncertainty_s = std::sqrt(birge / swff) / 360.0;
  r.mag_mean_db = mag_sum / n;
  r.points = pts.size();
  r.f_lo_hz = f.front();
  r.f_hi_hz = f.back();
  r.time_basis = streams.time_source_response;
  if (r.phase_rms_deg > kMaxPhaseRmsDeg)
    throw InputError(run_dir + ": the phase error is not a delay (rms " +
                     std::to_string(r.phase_rms_deg) + " deg after the fit, limit " +
                     std::to_string(kMaxPhaseRmsDeg) + "): is the reference IMU the known one (" +
                     known.name + ")?");
  const nlohmann::json config =
      read_json((std::filesystem::path(run_dir) / "config.json").string());
  const auto& imu = config.at("streams").at("imu");
  if (r.time_basis == "strobe") {
    r.setting = "gpio.strobe_offset_s";
    r.setting_before_s = imu.value("strobe_offset_s", 0.0);
  } else {
    r.setting = "imu.latency_s";
    r.setting_before_s = imu.value("latency_s", 0.0);
  }
  r.setting_after_s = r.setting_before_s + r.residual_delay_s;
  return r;
}

nlohmann::json to_json(const CalibrationResult& r) {
  return {{"residual_delay_s", r.residual_delay_s},
          {"uncertainty_s", r.uncertainty_s},
          {"phase_rms_deg", r.phase_rms_deg},
          {"mag_mean_db", r.mag_mean_db},
          {"points", r.points},
          {"band_hz", {r.f_lo_hz, r.f_hi_hz}},
          {"time_basis", r.time_basis},
          {"setting", r.setting},
          {"setting_before_s", r.setting_before_s},
          {"setting_after_s", r.setting_after_s}};
}

void apply_calibration(const std::string& bench_file, const CalibrationResult& r) {
  nlohmann::json bench = read_json(bench_file);
  if (r.setting == "gpio.strobe_offset_s") {
    if (!bench.contains("gpio") || !bench["gpio"].is_object())
      throw InputError(bench_file + ": the run was strobe-timed but the bench has no \"gpio\"");
    bench["gpio"]["strobe_offset_s"] = r.setting_after_s;
  } else {
    if (!bench.contains("imu") || !bench["imu"].is_object())
      throw InputError(bench_file + ": no \"imu\" section");
    if (r.setting_after_s < 0.0)
      throw InputError(bench_file + ": calibrated imu.latency_s would be negative (" +
                       std::to_string(r.setting_after_s) + " s): the time base runs early?");
    bench["imu"]["latency_s"] = r.setting_after_s;
  }
  write_file_atomically(bench_file, bench.dump(2) + "\n");
}

}  // namespace sweepbench::daemon
