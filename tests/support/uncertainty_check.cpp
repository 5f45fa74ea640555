#include "tests/support/uncertainty_check.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>

#include "dsp/bode_metrics.h"
#include "sim/recording.h"
#include "sim/scenario.h"
#include "tests/support/accuracy_check.h"

namespace sweepbench::accuracy {
namespace {

nlohmann::json load_json(const std::string& file) {
  std::ifstream in(file.starts_with("/") ? file
                                         : std::string(SWEEPBENCH_SOURCE_DIR) + "/sim/scenarios/" + file);
  return nlohmann::json::parse(in);
}

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

double fraction_above(const std::vector<double>& v, double limit) {
  if (v.empty()) return 0.0;
  const auto n = std::count_if(v.begin(), v.end(), [&](double x) { return x > limit; });
  return static_cast<double>(n) / static_cast<double>(v.size());
}

}  // namespace

const std::vector<NoisyScenario>& noisy_scenarios() {
  using nlohmann::json;
  static const std::vector<NoisyScenario> all = {
      // IMU output noise 0.05 deg/s rms (0.112 per internal sample, averaged over 5) at
      // 10 deg/s: a rate reference, the paper's channel, 60 s.
      {"imu output noise 0.05 deg/s",
       "accuracy-jitter.json",
       json{{"imu", {{"jitter_s", 0.0}, {"noise", {{"white_dps", 0.112}}}}}},
       1.0, 180.0, 1.2, 171.0},
      // White noise on a rate reference, 0.02 deg/s rms at 2 kHz (at 0.05 the sweep tracker locks on
      // noise during the ramp-in on some seeds: docs/analysis.md "Known limits").
      {"rate reference noise 0.02 deg/s",
       "accuracy-jitter.json",
       json{{"imu", {{"jitter_s", 0.0}}}, {"reference", {{"noise_dps", 0.02}}}},
       1.0, 180.0, 1.2, 171.0},
      // An angle reference through a 16-bit ADC at small angles: 1 deg/s, so 8.8e-4 deg (14 LSB)
      // at 180 Hz, with 1e-4 V of input noise (a third of an LSB: too little dither).
      {"angle reference, 16-bit ADC, 1 deg/s",
       "accuracy-angle-adc16.json",
       json{{"table", {{"amplitude", 1.0}}}},
       1.0, 180.0, 1.2, 171.0},
      // A MEMS channel to 0.76 of its Nyquist frequency with 0.02 deg/s output noise.
      {"MEMS channel, noise 0.02 deg/s, to 380 Hz",
       "accuracy-mems-1khz.json",
       json{{"imu", {{"noise", {{"white_dps", 0.04}}}}}},
       1.0, 400.0, 1.2, 380.0},
      // Response timestamps with +-100 us arrival jitter and 0.01 deg/s of IMU noise: the clock
      // fit's offset is a phase error common to every point of one recording.
      {"timestamp jitter 100 us, noise 0.01 deg/s",
       "accuracy-jitter.json",
       json{{"imu", {{"noise", {{"white_dps", 0.0224}}}}}},
       1.0, 180.0, 1.2, 171.0},
  };
  return all;
}

SigmaStats monte_carlo(const NoisyScenario& scenario, const dsp::BodeOptions& options_in,
                       int seeds, std::uint64_t first_seed) {
  nlohmann::json base = load_json(scenario.base_file);
  base.merge_patch(scenario.patch);
  std::vector<double> ratio_mag, ratio_phase;
  SigmaStats s;
  for (int i = 0; i < seeds; ++i) {
    base["seed"] = first_seed + static_cast<std::uint64_t>(i);
    const sim::Scenario sc = sim::parse_scenario(base);
    const sim::Recording rec = sim::simulate_recording(sc);
    dsp::BodeOptions o = options_in;
    o.f_min_hz = scenario.f_min_hz;
    o.f_max_hz = scenario.f_max_hz;
    o.reference = sc.reference.quantity == sim::ReferenceQuantity::angle
                      ? dsp::ReferenceQuantity::angle
                      : dsp::ReferenceQuantity::rate;
    const auto result =
        daemon::analyze_recordings(to_stream(rec.reference, "reference"),
                                   to_stream(rec.response, "response"), o, {},
                                   daemon::BandCoverage::overlap);
    if (std::getenv("SWEEPBENCH_MC_REASONS") && i == 0) {
      std::map<std::string, int> reasons;
      for (const auto& p : result.summary.rejected) ++reasons[p.reason];
      for (const auto& [text, count] : reasons) std::printf("    rejected %d: %s\n", count, text.c_str());
    }
    const auto r = compare_with_truth(result.summary, rec.truth, scenario.f_lo_hz, scenario.f_hi_hz);
    std::size_t j = 0;
    for (const auto& p : result.summary.points) {
      if (p.f_hz < scenario.f_lo_hz || p.f_hz > scenario.f_hi_hz) continue;
      const PointError& e = r.points[j++];
      const double em = std::abs(e.mag_db - e.true_mag_db);
      const double ep = std::abs(e.phase_deg - e.true_phase_deg);
      ratio_mag.push_back(p.mag_sigma_db > 0.0 ? em / p.mag_sigma_db : INFINITY);
      s.errors.push_back({p.f_hz, em, ep});
      s.worst_mag.push_back({p.f_hz, e.mag_db - e.true_mag_db, p.mag_sigma_db});
      if (em > std::abs(s.largest_mag.error)) s.largest_mag = s.worst_mag.back();
      std::sort(s.worst_mag.begin(), s.worst_mag.end(), [](const auto& a, const auto& b) {
        return std::abs(a.error) / a.sigma > std::abs(b.error) / b.sigma;
      });
      if (s.worst_mag.size() > 5) s.worst_mag.pop_back();
      ratio_phase.push_back(p.phase_sigma_deg > 0.0 ? ep / p.phase_sigma_deg : INFINITY);
    }
    const double f_top = std::min(result.summary.valid_f_max_hz, scenario.f_hi_hz);
    s.valid_f_max_hz = i == 0 ? f_top : std::min(s.valid_f_max_hz, f_top);
    s.max_mag_error_db = std::max(s.max_mag_error_db, r.max_mag_error_db);
    s.max_phase_error_deg = std::max(s.max_phase_error_deg, r.max_phase_error_deg);
    const auto& sum = result.summary;
    if (r.bandwidth_hz && r.true_bandwidth_hz && sum.bandwidth_sigma_hz)
      s.bandwidth_ratios.push_back((*r.bandwidth_hz - *r.true_bandwidth_hz) / *sum.bandwidth_sigma_hz);
    if (r.phase_at_bandwidth_deg && r.true_phase_at_bandwidth_deg && sum.phase_at_bandwidth_sigma_deg)
      s.phase_at_bandwidth_ratios.push_back(r.phase_at_bandwidth_error_deg() /
                                            *sum.phase_at_bandwidth_sigma_deg);
  }
  s.points = ratio_mag.size();
  s.beyond_3_sigma_mag = fraction_above(ratio_mag, 3.0);
  s.beyond_3_sigma_phase = fraction_above(ratio_phase, 3.0);
  s.median_ratio_mag = median(ratio_mag);
  s.median_ratio_phase = median(ratio_phase);
  if (!ratio_mag.empty()) s.worst_ratio_mag = *std::max_element(ratio_mag.begin(), ratio_mag.end());
  if (!ratio_phase.empty())
    s.worst_ratio_phase = *std::max_element(ratio_phase.begin(), ratio_phase.end());
  return s;
}

std::pair<double, double> SigmaStats::maxima_up_to(double f_hi_hz) const {
  std::pair<double, double> m{0.0, 0.0};
  for (const auto& e : errors) {
    if (e.f_hz > f_hi_hz) continue;
    m.first = std::max(m.first, e.mag_db);
    m.second = std::max(m.second, e.phase_deg);
  }
  return m;
}

dsp::BodeOptions fixed_window_comparator() {
  dsp::BodeOptions o;
  o.w0 = 12.0;
  o.envelope_correction = false;
  return o;
}

std::string format_sigma_stats(const std::string& label, const SigmaStats& s) {
  auto rms = [](const std::vector<double>& v) {
    double sum = 0.0;
    for (double x : v) sum += x * x;
    return v.empty() ? 0.0 : std::sqrt(sum / static_cast<double>(v.size()));
  };
  char b[512];
  std::snprintf(b, sizeof b,
                "%-44s n=%zu  mag: >3s %.2f%% median %.2f worst %.1f max %.4f dB | phase: >3s "
                "%.2f%% median %.2f worst %.1f max %.3f deg | bw/sigma rms %.2f (n=%zu), "
                "phase@bw/sigma rms %.2f\n",
                label.c_str(), s.points, 100.0 * s.beyond_3_sigma_mag, s.median_ratio_mag,
                s.worst_ratio_mag, s.max_mag_error_db, 100.0 * s.beyond_3_sigma_phase,
                s.median_ratio_phase, s.worst_ratio_phase, s.max_phase_error_deg,
                rms(s.bandwidth_ratios), s.bandwidth_ratios.size(), rms(s.phase_at_bandwidth_ratios));
  std::string out = b;
  std::snprintf(b, sizeof b, "    largest: %.2f Hz error %.5f dB sigma %.5f dB\n", s.largest_mag.f_hz,
                s.largest_mag.error, s.largest_mag.sigma);
  out += b;
  for (const auto& w : s.worst_mag) {
    std::snprintf(b, sizeof b, "    worst: %.2f Hz error %.5f dB sigma %.5f dB\n", w.f_hz, w.error,
                  w.sigma);
    out += b;
  }
  return out;
}

}  // namespace sweepbench::accuracy
