#include "tests/support/accuracy_check.h"

#include <cmath>
#include <cstdio>

namespace sweepbench::accuracy {
namespace {

dsp::FrequencyResponse response_of(const sim::Truth& truth) {
  return [&truth](double f) { return truth.response(f); };
}

std::string fmt(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

}  // namespace

sim::Truth truth_of(const sim::Scenario& sc) {
  const sim::ImuSimulator imu(sc.imu, sc.table_motion().rate_signal(), 0, 0.0);
  return sim::Truth(imu.chain(), sc.imu_latency_s, sc.reference.delay_s, sc.reference.quantity,
                    sc.sweep.f_min_hz(), sc.sweep.f_max_hz());
}

double AccuracyResult::bandwidth_error_percent() const {
  if (!bandwidth_hz || !true_bandwidth_hz) return std::nan("");
  return 100.0 * (*bandwidth_hz / *true_bandwidth_hz - 1.0);
}

double AccuracyResult::phase_at_bandwidth_error_deg() const {
  if (!phase_at_bandwidth_deg || !true_phase_at_bandwidth_deg) return std::nan("");
  return *phase_at_bandwidth_deg - *true_phase_at_bandwidth_deg;
}

AccuracyResult compare_with_truth(const dsp::BodeSummary& s, const sim::Truth& truth,
                                  double f_lo_hz, double f_hi_hz) {
  AccuracyResult r;
  if (s.points.empty()) return r;
  const auto h = response_of(truth);
  std::vector<double> f;
  for (const auto& p : s.points) f.push_back(p.f_hz);
  // Truth phase unwrapped from the same lowest point as the estimate, continuously in f.
  const std::vector<double> phase = dsp::exact_unwrapped_phase_deg(h, f.front(), f);
  double sum_m = 0.0, sum_p = 0.0;
  for (std::size_t i = 0; i < s.points.size(); ++i) {
    const auto& p = s.points[i];
    if (p.f_hz < f_lo_hz || p.f_hz > f_hi_hz) continue;
    PointError e{p.f_hz, 20.0 * std::log10(std::abs(h(p.f_hz))), p.mag_db, phase[i], p.phase_deg};
    const double em = e.mag_db - e.true_mag_db;
    const double ep = e.phase_deg - e.true_phase_deg;
    r.max_mag_error_db = std::max(r.max_mag_error_db, std::abs(em));
    r.max_phase_error_deg = std::max(r.max_phase_error_deg, std::abs(ep));
    sum_m += em * em;
    sum_p += ep * ep;
    r.points.push_back(e);
  }
  if (!r.points.empty()) {
    r.rms_mag_error_db = std::sqrt(sum_m / double(r.points.size()));
    r.rms_phase_error_deg = std::sqrt(sum_p / double(r.points.size()));
  }
  r.true_low_frequency_gain_db = dsp::exact_low_frequency_gain_db(h, s.low_frequency_hz);
  r.bandwidth_hz = s.bandwidth_hz;
  r.phase_at_bandwidth_deg = s.phase_at_bandwidth_deg;
  r.true_bandwidth_hz =
      dsp::exact_bandwidth_hz(h, r.true_low_frequency_gain_db, f.front(), truth.f_max_hz());
  if (r.true_bandwidth_hz)
    r.true_phase_at_bandwidth_deg =
        dsp::exact_unwrapped_phase_deg(h, f.front(), std::vector<double>{*r.true_bandwidth_hz})[0];
  return r;
}

daemon::TimedStream to_stream(const std::vector<sim::TimedValue>& samples, const std::string& name) {
  daemon::TimedStream s;
  s.path = name;
  s.t_s.reserve(samples.size());
  s.value.reserve(samples.size());
  for (const auto& v : samples) {
    s.t_s.push_back(v.t_s);
    s.value.push_back(v.value);
  }
  return s;
}

daemon::OfflineResult analyze_recording(const sim::Recording& rec, const dsp::BodeOptions& options) {
  return daemon::analyze_recordings(to_stream(rec.reference, "reference"),
                                    to_stream(rec.response, "response"), options);
}

dsp::BodeSummary summary_from_json(const nlohmann::json& j) {
  dsp::BodeSummary s;
  for (const auto& p : j.at("points")) {
    dsp::BodePoint b;
    b.f_hz = p.at("f_hz");
    b.mag_db = p.at("mag_db");
    b.phase_deg = p.at("phase_deg");
    b.valid = true;
    s.points.push_back(b);
  }
  if (!j.at("bandwidth_hz").is_null()) s.bandwidth_hz = j.at("bandwidth_hz").get<double>();
  if (!j.at("phase_at_bandwidth_deg").is_null())
    s.phase_at_bandwidth_deg = j.at("phase_at_bandwidth_deg").get<double>();
  s.low_frequency_gain_db = j.at("low_frequency_gain_db");
  s.low_frequency_hz = j.at("low_frequency_hz").get<std::vector<double>>();
  return s;
}

const std::vector<PaperRow>& paper_table1() {
  static const std::vector<PaperRow> rows = {
      {1.1, 0.0002, 0.0002, 0.0565},     {10.5, -0.0093, -0.0093, 0.0009},
      {29.7, -0.0771, -0.0771, -0.0265}, {51.7, -0.2414, -0.2412, -0.0970},
      {73.1, -0.5082, -0.5071, -0.2344}, {103.4, -1.1567, -1.1482, -0.7313},
      {127.3, -2.0937, -2.0528, -1.9502}, {136.4, -2.6409, -2.5634, -2.9330},
      {146.2, -3.4225, -3.2642, -4.6241}, {167.9, -6.5091, -5.6579, -13.0769}};
  return rows;
}

std::string format_table1(const dsp::BodeSummary& ours, const dsp::BodeSummary* paper_method,
                          const sim::Truth& truth) {
  std::string out;
  out += "  f (Hz) | truth dB   | ours dB    | ours err dB | ours err deg | paper-method err dB | "
         "paper's theory | paper's est | paper's err dB\n";
  out += "  -------+------------+------------+-------------+--------------+---------------------+"
         "----------------+-------------+---------------\n";
  for (const auto& row : paper_table1()) {
    const double truth_db = 20.0 * std::log10(std::abs(truth.response(row.f_hz)));
    std::string line = "  " + fmt("%6.1f", row.f_hz) + " | " + fmt("%10.5f", truth_db) + " | ";
    const auto gp = dsp::interpolate_bode(ours.points, row.f_hz);
    if (gp) {
      const auto ph = dsp::exact_unwrapped_phase_deg([&](double f) { return truth.response(f); },
                                                     ours.points.front().f_hz,
                                                     std::vector<double>{row.f_hz})[0];
      line += fmt("%10.5f", gp->mag_db) + " | " + fmt("%+11.2e", gp->mag_db - truth_db) + " | " +
              fmt("%+12.2e", gp->phase_deg - ph) + " | ";
    } else {
      line += "  (outside the valid band)              | ";
    }
    const auto pm = paper_method ? dsp::interpolate_bode(paper_method->points, row.f_hz)
                                 : std::optional<dsp::GainPhase>{};
    line += pm ? fmt("%+19.4f", pm->mag_db - truth_db) : std::string(19, ' ');
    line += " | " + fmt("%14.4f", row.theory_db) + " | " + fmt("%11.4f", row.estimate_db) + " | " +
            fmt("%+14.4f", row.estimate_db - row.theory_db) + "\n";
    out += line;
  }
  return out;
}

std::string format_summary(const char* label, const AccuracyResult& r) {
  std::string out = std::string(label) + ": " + std::to_string(r.points.size()) +
                    " points, max |error| " + fmt("%.2e", r.max_mag_error_db) + " dB, " +
                    fmt("%.2e", r.max_phase_error_deg) + " deg (rms " +
                    fmt("%.1e", r.rms_mag_error_db) + " dB, " + fmt("%.1e", r.rms_phase_error_deg) +
                    " deg)\n";
  if (r.bandwidth_hz && r.true_bandwidth_hz) {
    out += "  -3 dB bandwidth " + fmt("%.4f", *r.bandwidth_hz) + " Hz vs true " +
           fmt("%.4f", *r.true_bandwidth_hz) + " Hz (" + fmt("%+.4f", r.bandwidth_error_percent()) +
           " %); phase there " + fmt("%.4f", *r.phase_at_bandwidth_deg) + " deg vs true " +
           fmt("%.4f", *r.true_phase_at_bandwidth_deg) + " deg (" +
           fmt("%+.4f", r.phase_at_bandwidth_error_deg()) + " deg)\n";
  } else {
    out += "  -3 dB bandwidth: not reached\n";
  }
  return out;
}

}  // namespace sweepbench::accuracy
