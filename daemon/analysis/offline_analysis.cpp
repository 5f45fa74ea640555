#include "daemon/analysis/offline_analysis.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

namespace sweepbench::daemon {
namespace {

// The sweep may stop 2 % short of the top of the range. At the bottom the tracker's first estimate
// comes about five cycles into the sweep (e.g. 1.08 Hz for a 1 Hz start at 0.03 octave/s), so
// 10 % is allowed there; points the data cannot support are flagged by the analyser anyway.
constexpr double kCoverageTolerance = 0.02;
constexpr double kCoverageToleranceLow = 0.10;

std::string format_hz(double f) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.4g", f);
  return buf;
}

}  // namespace

double StreamSummary::time_sigma_s(double t_s) const {
  const double periods = period_s > 0.0 ? (t_s - t_ref_s) / period_s : 0.0;
  const double from_period = std::isfinite(period_uncertainty_s) ? periods * period_uncertainty_s : 0.0;
  return std::sqrt(offset_uncertainty_s * offset_uncertainty_s + from_period * from_period);
}

GriddedStream grid_stream(const TimedStream& stream) {
  GriddedStream out;
  dsp::InferredIndex inferred;
  dsp::ClockFit fit;
  try {
    inferred = dsp::infer_sample_indices(stream.t_s);
    dsp::ClockFitOptions options;
    options.nominal_period_s = inferred.period_s;
    fit = dsp::fit_clock(inferred.index, stream.t_s, options);
  } catch (const std::invalid_argument& e) {
    throw InputError(stream.path + ": " + e.what());
  }
  const auto n_slots = static_cast<std::size_t>(inferred.index.back()) + 1;
  out.grid = {fit.time_s(0.0), fit.period_s};
  out.values.reserve(n_slots);
  advise_huge_pages(out.values.data(), n_slots * sizeof(double));
  out.values.assign(n_slots, std::numeric_limits<double>::quiet_NaN());
  for (std::size_t i = 0; i < inferred.index.size(); ++i)
    out.values[static_cast<std::size_t>(inferred.index[i])] = stream.value[i];
  StreamSummary& s = out.summary;
  s.path = stream.path;
  s.samples = stream.t_s.size();
  s.lost = inferred.n_lost;
  s.period_s = fit.period_s;
  s.rate_hz = 1.0 / fit.period_s;
  s.jitter_s = fit.jitter_s;
  s.offset_uncertainty_s = fit.offset_uncertainty_s;
  s.period_uncertainty_s = fit.period_uncertainty_s;
  s.t_ref_s = fit.time_s(fit.index_ref);
  s.time_basis = "csv";
  s.t_first_s = stream.t_s.front();
  s.t_last_s = stream.t_s.back();
  s.clock_steps = fit.steps.size();
  return out;
}

OfflineResult analyze_recordings(const TimedStream& reference, const TimedStream& response,
                                 const dsp::BodeOptions& options,
                                 const std::vector<double>& at_hz, BandCoverage coverage) {
  return analyze_gridded(grid_stream(reference), grid_stream(response), options, at_hz, coverage);
}

namespace {
// The band analysed and the band the sweep spans (BandCoverage).
struct Coverage {
  double f_min_hz = 0.0;
  double f_max_hz = 0.0;
  double swept_f_min_hz = 0.0;
  double swept_f_max_hz = 0.0;
  double motion_first_s = 0.0;
  double motion_last_s = 0.0;
};

// The Bode points of resp against ref, after checking the sweep covers the options' range (or,
// with BandCoverage::overlap, cutting it to what the sweep covers) and the response spans it.
std::vector<dsp::BodePoint> gridded_points(const GriddedStream& ref, const GriddedStream& resp,
                                           const dsp::BodeOptions& options,
                                           BandCoverage coverage = BandCoverage::require,
                                           Coverage* covered = nullptr) {
  dsp::BodeAnalyzer analyzer(options, ref.grid, resp.grid);
  // Fed in time order, as the daemon does live.
  std::vector<dsp::BodePoint> points = dsp::feed_streams(analyzer, ref.values, resp.values, 8192);

  // The sweep must cover the requested range, and the response must span it.
  const dsp::SweepTracker& tracker = analyzer.tracker();
  const double f_lo = tracker.knots().empty() ? 0.0 : tracker.f_lowest_hz();
  const double f_hi = tracker.knots().empty() ? 0.0 : tracker.f_highest_hz();
  const bool low_covered = f_lo <= options.f_min_hz * (1.0 + kCoverageToleranceLow);
  const bool high_covered = f_hi >= options.f_max_hz * (1.0 - kCoverageTolerance);
  const std::string covers = ": the sweep in this file covers " +
                             (tracker.knots().empty()
                                  ? std::string("no recognisable sweep")
                                  : format_hz(f_lo) + "-" + format_hz(f_hi) + " Hz");
  Coverage band{options.f_min_hz, options.f_max_hz, f_lo, f_hi,
                tracker.knots().empty() ? 0.0 : tracker.knots().front().t_s,
                tracker.knots().empty() ? 0.0 : tracker.knots().back().t_s};
  if (tracker.knots().empty() ||
      (coverage == BandCoverage::require && !(low_covered && high_covered)))
    throw InputError(ref.summary.path + covers + ", not the requested " +
                     format_hz(options.f_min_hz) + "-" + format_hz(options.f_max_hz) + " Hz");
  if (!low_covered) band.f_min_hz = f_lo;
  if (!high_covered) band.f_max_hz = f_hi;
  if (band.f_min_hz >= band.f_max_hz)
    throw InputError(ref.summary.path + covers + ": nothing of the requested " +
                     format_hz(options.f_min_hz) + "-" + format_hz(options.f_max_hz) + " Hz");
  if (!(low_covered && high_covered)) {
    const std::string reason = "outside the sweep in this recording (it covers " +
                               format_hz(f_lo) + "-" + format_hz(f_hi) + " Hz)";
    for (auto& p : points)
      if (p.f_hz < band.f_min_hz || p.f_hz > band.f_max_hz) {
        p.valid = false;
        p.reason = reason;
      }
  }
  const double t_lo =
      tracker.time_at_frequency_s(low_covered ? options.f_min_hz * (1.0 + kCoverageToleranceLow)
                                              : band.f_min_hz);
  const double t_hi = tracker.time_at_frequency_s(
      high_covered ? options.f_max_hz * (1.0 - kCoverageTolerance) : band.f_max_hz);
  if (resp.summary.t_first_s > t_lo || resp.summary.t_last_s < t_hi) {
    char msg[256];
    std::snprintf(msg, sizeof msg,
                  ": spans %.6g-%.6g s, but the reference sweeps %s-%s Hz during %.6g-%.6g s",
                  resp.summary.t_first_s, resp.summary.t_last_s, format_hz(band.f_min_hz).c_str(),
                  format_hz(band.f_max_hz).c_str(), t_lo, t_hi);
    throw InputError(resp.summary.path + msg);
  }
  if (covered != nullptr) *covered = band;
  return points;
}

}  // namespace

OfflineResult analyze_gridded(const GriddedStream& ref, const GriddedStream& resp,
                              const dsp::BodeOptions& options, const std::vector<double>& at_hz,
                              BandCoverage coverage) {
  Coverage band;
  std::vector<dsp::BodePoint> points = gridded_points(ref, resp, options, coverage, &band);
  OfflineResult result;
  result.options = options;
  result.covered_f_min_hz = band.f_min_hz;
  result.covered_f_max_hz = band.f_max_hz;
  result.swept_f_min_hz = band.swept_f_min_hz;
  result.swept_f_max_hz = band.swept_f_max_hz;
  result.motion_first_s = band.motion_first_s;
  result.motion_last_s = band.motion_last_s;
  result.summary = dsp::summarise_bode(std::move(points));
  result.motion = dsp::motion_at_points(ref.values, ref.grid, result.summary.points, kMotionW0);
  result.reference = ref.summary;
  result.response = resp.summary;
  // The clock models' time sigma is a phase error too (common to neighbouring points, so it is
  // not in their noise): 360 f times the two streams' combined time sigma when the point was read.
  auto timing_phase_sigma_deg = [&](double f_hz, double t_s) {
    return 360.0 * f_hz * std::hypot(ref.summary.time_sigma_s(t_s), resp.summary.time_sigma_s(t_s));
  };
  // A clock fit without an uncertainty (fewer than 3 points used, a singular fit: infinite)
  // says nothing about the phase: the points keep their noise sigma.
  for (auto& p : result.summary.points)
    if (const double timing = timing_phase_sigma_deg(p.f_hz, p.t_s); std::isfinite(timing))
      p.phase_sigma_deg = std::hypot(p.phase_sigma_deg, timing);
  for (double f : at_hz) {
    GainAt g{f, false, 0.0, 0.0, 0.0, 0.0};
    if (const auto gp = dsp::interpolate_bode(result.summary.points, f)) {
      g.in_band = true;
      g.mag_db = gp->mag_db;
      g.phase_deg = gp->phase_deg;
      g.mag_sigma_db = gp->mag_sigma_db;
      g.phase_sigma_deg = gp->phase_sigma_deg;
    }
    result.at.push_back(g);
  }
  if (const auto& bw = result.summary.bandwidth_hz) {
    // When the sweep passed the bandwidth: the instant of the nearest point.
    const auto& pts = result.summary.points;
    const auto it = std::min_element(pts.begin(), pts.end(), [&](const auto& a, const auto& b) {
      return std::abs(a.f_hz - *bw) < std::abs(b.f_hz - *bw);
    });
    if (it != pts.end()) {
      result.timing_phase_sigma_at_bandwidth_deg = timing_phase_sigma_deg(*bw, it->t_s);
      auto& sigma = result.summary.phase_at_bandwidth_sigma_deg;
      if (sigma && std::isfinite(*result.timing_phase_sigma_at_bandwidth_deg))
        sigma = std::hypot(*sigma, *result.timing_phase_sigma_at_bandwidth_deg);
    }
  }
  dsp::ScalogramOptions picture;
  picture.f_min_hz = options.f_min_hz;
  picture.f_max_hz = options.f_max_hz;
  result.scalogram = dsp::compute_scalogram(resp.grid, resp.values, picture);
  return result;
}

namespace {

// The coupling's points: the cross axis' Bode points with no SNR cut (the floor is judged
// here), inside the sensitive axis' valid band, increasing f. An exactly silent cross axis is
// kept (ratio 0; the analyser calls it "no reference signal").
std::vector<dsp::BodePoint> coupling_points(const GriddedStream& ref, const GriddedStream& cross,
                                            const dsp::BodeOptions& options, double band_f_min_hz,
                                            double band_f_max_hz) {
  dsp::BodeOptions o = options;
  o.min_snr_db = -std::numeric_limits<double>::infinity();  // the floor is judged here
  std::vector<dsp::BodePoint> raw = gridded_points(ref, cross, o);
  std::erase_if(raw, [&](const dsp::BodePoint& p) {
    const bool silent = p.ratio == std::complex<double>(0.0, 0.0) &&
                        p.reason == "no reference signal at this frequency";
    return !(p.valid || silent) || p.f_hz < band_f_min_hz * (1 - 1e-12) ||
           p.f_hz > band_f_max_hz * (1 + 1e-12);
  });
  std::sort(raw.begin(), raw.end(), [](const auto& a, const auto& b) { return a.f_hz < b.f_hz; });
  return raw;
}

// Each point's own noise floor, ratio * sqrt(rel^2 - rel_ref^2) (offline_analysis.h), the
// reference's relative noise rel_ref from the sensitive axis' point nearest in frequency.
std::vector<double> point_noise_floors(const std::vector<dsp::BodePoint>& raw,
                                       const dsp::BodeSummary& sensitive) {
  auto rel_ref_at = [&](double f) {
    const auto& pts = sensitive.points;
    if (pts.empty()) return 0.0;
    const auto it = std::min_element(pts.begin(), pts.end(), [&](const auto& a, const auto& b) {
      return std::abs(a.f_hz - f) < std::abs(b.f_hz - f);
    });
    return std::pow(10.0, -it->snr_db / 20.0);
  };
  std::vector<double> floor_raw;
  for (const auto& p : raw) {
    const double ratio = std::abs(p.ratio);
    const double rel = std::pow(10.0, -p.snr_db / 20.0);
    const double rel_ref = rel_ref_at(p.f_hz);
    floor_raw.push_back(ratio * std::sqrt(std::max(0.0, rel * rel - rel_ref * rel_ref)));
  }
  return floor_raw;
}

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

// resolved and bound from ratio and noise_floor (offline_analysis.h CouplingPoint).
CouplingPoint judged(CouplingPoint c) {
  c.resolved = c.ratio >= kCouplingResolvedFactor * c.noise_floor;
  c.bound = c.resolved ? c.ratio : c.ratio + kCouplingBoundSigmas * c.noise_floor;
  return c;
}

// The coupling at f, interpolated linearly in log f between the points around it; not in band
// outside the points' range.
CouplingAt coupling_at(double f, const std::vector<CouplingPoint>& points) {
  CouplingAt at{f, false, {}};
  for (std::size_t i = 1; i < points.size(); ++i) {
    const CouplingPoint& lo = points[i - 1];
    const CouplingPoint& hi = points[i];
    if (f < lo.f_hz || f > hi.f_hz) continue;
    const double w = hi.f_hz > lo.f_hz ? std::log(f / lo.f_hz) / std::log(hi.f_hz / lo.f_hz) : 0.0;
    CouplingPoint c;
    c.f_hz = f;
    c.ratio = lo.ratio + w * (hi.ratio - lo.ratio);
    c.noise_floor = lo.noise_floor + w * (hi.noise_floor - lo.noise_floor);
    c.snr_db = lo.snr_db + w * (hi.snr_db - lo.snr_db);
    at.in_band = true;
    at.value = judged(c);
    break;
  }
  return at;
}

}  // namespace

CouplingResult analyze_coupling(const GriddedStream& ref, const GriddedStream& cross,
                                const dsp::BodeOptions& options, const std::string& axis,
                                const dsp::BodeSummary& sensitive,
                                const std::vector<double>& at_hz) {
  const double band_f_min_hz = sensitive.valid_f_min_hz;
  const double band_f_max_hz = sensitive.valid_f_max_hz;
  const std::vector<dsp::BodePoint> raw =
      coupling_points(ref, cross, options, band_f_min_hz, band_f_max_hz);
  CouplingResult r;
  r.axis = axis;
  r.band_f_min_hz = band_f_min_hz;
  r.band_f_max_hz = band_f_max_hz;
  const std::vector<double> floor_raw = point_noise_floors(raw, sensitive);
  // The local floor: the median over the point and its kHalf neighbours on each side.
  constexpr std::size_t kHalf = 4;
  for (std::size_t i = 0; i < raw.size(); ++i) {
    const std::size_t a = i >= kHalf ? i - kHalf : 0, b = std::min(raw.size(), i + kHalf + 1);
    CouplingPoint c;
    c.f_hz = raw[i].f_hz;
    c.ratio = std::abs(raw[i].ratio);
    c.snr_db = raw[i].snr_db;
    c.noise_floor = median(std::vector<double>(floor_raw.begin() + static_cast<std::ptrdiff_t>(a),
                                               floor_raw.begin() + static_cast<std::ptrdiff_t>(b)));
    c = judged(c);
    if (c.resolved) {
      ++r.resolved_points;
      if (!r.max || c.ratio > r.max->ratio) r.max = c;
    }
    r.bound_max = std::max(r.bound_max, c.bound);
    r.points.push_back(c);
  }
  std::vector<double> floors;
  for (const auto& c : r.points) floors.push_back(c.noise_floor);
  r.noise_floor_median = median(floors);
  for (double f : at_hz) r.at.push_back(coupling_at(f, r.points));
  return r;
}

namespace {
nlohmann::json pct(double ratio) {
  return std::round(ratio * 100.0 * 1e6) / 1e6;
}
nlohmann::json ratio_db(double ratio) {
  return ratio > 0.0 ? nlohmann::json(std::round(2e4 * std::log10(ratio)) / 1e3)
                     : nlohmann::json(nullptr);
}
double six_digits(double x) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", x);
  return std::strtod(buf, nullptr);
}
std::string text_pct(double ratio) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.3g %%", ratio * 100.0);
  return buf;
}
}  // namespace

nlohmann::json coupling_to_json(const CouplingResult& r) {
  nlohmann::json at = nlohmann::json::array();
  for (const auto& a : r.at) {
    if (!a.in_band) {
      at.push_back({{"f_hz", a.f_hz},
                    {"ratio_pct", nullptr},
                    {"ratio_db", nullptr},
                    {"noise_floor_pct", nullptr},
                    {"resolved", false},
                    {"bound_pct", nullptr}});
      continue;
    }
    const CouplingPoint& c = a.value;
    at.push_back({{"f_hz", a.f_hz},
                  {"ratio_pct", pct(c.ratio)},
                  {"ratio_db", ratio_db(c.ratio)},
                  {"noise_floor_pct", pct(c.noise_floor)},
                  {"resolved", c.resolved},
                  {"bound_pct", pct(c.bound)}});
  }
  nlohmann::json f = nlohmann::json::array(), ratio = nlohmann::json::array(),
                 floor = nlohmann::json::array(), resolved = nlohmann::json::array();
  for (const auto& c : r.points) {
    f.push_back(six_digits(c.f_hz));
    ratio.push_back(pct(c.ratio));
    floor.push_back(pct(c.noise_floor));
    resolved.push_back(c.resolved);
  }
  char band[96];
  std::snprintf(band, sizeof band, "%.4g-%.4g Hz", r.band_f_min_hz, r.band_f_max_hz);
  // " (-42.1 dB)", or nothing for an exact zero (no signal at all on the cross axis).
  auto db_text = [](double value) {
    if (!(value > 0.0)) return std::string();
    char buf[32];
    std::snprintf(buf, sizeof buf, " (%.1f dB)", 20.0 * std::log10(value));
    return std::string(buf);
  };
  std::string statement;
  if (r.points.empty()) {
    statement = std::string("no valid points over ") + band;
  } else if (r.max && r.resolved_points == r.points.size()) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "max %s%s at %.4g Hz over %s", text_pct(r.max->ratio).c_str(),
                  db_text(r.max->ratio).c_str(), r.max->f_hz, band);
    statement = buf;
  } else if (r.max) {
    char buf[256];
    std::snprintf(buf, sizeof buf,
                  "max %s%s at %.4g Hz over %s; below the noise floor at %zu of %zu "
                  "points (coupling < %s there)",
                  text_pct(r.max->ratio).c_str(), db_text(r.max->ratio).c_str(), r.max->f_hz,
                  band, r.points.size() - r.resolved_points, r.points.size(),
                  text_pct(r.bound_max).c_str());
    statement = buf;
  } else {
    statement = std::string("below the noise floor (") + text_pct(r.noise_floor_median) +
                " median) over " + band + ": coupling < " + text_pct(r.bound_max);
  }
  nlohmann::json max = nullptr;
  if (r.max)
    max = {{"f_hz", r.max->f_hz},
           {"ratio_pct", pct(r.max->ratio)},
           {"ratio_db", ratio_db(r.max->ratio)}};
  return {{"axis", r.axis},
          {"relative_to", "table rate"},
          {"band_hz", {r.band_f_min_hz, r.band_f_max_hz}},
          {"points", r.points.size()},
          {"resolved_points", r.resolved_points},
          {"noise_floor_pct", pct(r.noise_floor_median)},
          {"max", max},
          {"bound_pct", pct(r.bound_max)},
          {"bound_db", ratio_db(r.bound_max)},
          {"at", at},
          {"curve",
           {{"f_hz", f}, {"ratio_pct", ratio}, {"noise_floor_pct", floor}, {"resolved", resolved}}},
          {"statement", statement}};
}

namespace {
nlohmann::json stream_json(const StreamSummary& s) {
  return {{"path", s.path},
          {"samples", s.samples},
          {"lost_samples", s.lost},
          {"rate_hz", s.rate_hz},
          {"period_s", s.period_s},
          {"timestamp_jitter_s", s.jitter_s},
          {"clock_offset_uncertainty_s", s.offset_uncertainty_s},
          {"clock_period_uncertainty_s",
           std::isfinite(s.period_uncertainty_s) ? nlohmann::json(s.period_uncertainty_s)
                                                 : nlohmann::json(nullptr)},
          {"time_basis", s.time_basis},
          {"drift_ppm", s.drift_ppm ? nlohmann::json(*s.drift_ppm) : nlohmann::json(nullptr)},
          {"t_first_s", s.t_first_s},
          {"t_last_s", s.t_last_s},
          {"clock_steps", s.clock_steps}};
}

nlohmann::json optional_json(const std::optional<double>& v) {
  return v ? nlohmann::json(*v) : nlohmann::json(nullptr);
}

// x to the nearest 1 / per_unit (dividing, so that -23.4 prints as -23.4).
double rounded(double x, double per_unit) {
  return std::round(x * per_unit) / per_unit;
}

double significant(double x, int digits) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.*g", digits, x);
  return std::strtod(buf, nullptr);
}

constexpr double kScalogramFloorBelowPeakDb = 120.0;
}  // namespace

nlohmann::json scalogram_json(const dsp::Scalogram& s) {
  if (s.t_s.empty() || s.f_hz.empty()) return nullptr;
  double peak = 0.0;
  for (double m : s.magnitude) peak = std::max(peak, m);
  // An all-zero picture (no data at all) sits at the floor below 1 deg/s.
  const double floor_db =
      std::round((peak > 0.0 ? 20.0 * std::log10(peak) : 0.0) - kScalogramFloorBelowPeakDb);
  nlohmann::json t = nlohmann::json::array(), f = nlohmann::json::array(),
                 mag = nlohmann::json::array();
  for (double x : s.t_s) t.push_back(rounded(x, 1000.0));
  for (double x : s.f_hz) f.push_back(significant(x, 5));
  for (std::size_t i = 0; i < s.f_hz.size(); ++i) {
    nlohmann::json row = nlohmann::json::array();
    for (std::size_t j = 0; j < s.t_s.size(); ++j) {
      const double m = s.at(i, j);
      row.push_back(m > 0.0 ? std::max(rounded(20.0 * std::log10(m), 10.0), floor_db) : floor_db);
    }
    mag.push_back(std::move(row));
  }
  return {{"quantity", "response rate"},
          {"unit", "dB re 1 deg/s"},
          {"w0", s.w0},
          {"t_s", t},
          {"f_hz", f},
          {"mag_db", mag},
          {"floor_db", floor_db}};
}

nlohmann::json result_to_json(const OfflineResult& r) {
  nlohmann::json points = nlohmann::json::array();
  for (const auto& p : r.summary.points) {
    points.push_back({{"f_hz", p.f_hz},
                      {"mag_db", p.mag_db},
                      {"phase_deg", p.phase_deg},
                      {"snr_db", p.snr_db},
                      {"mag_sigma_db", p.mag_sigma_db},
                      {"phase_sigma_deg", p.phase_sigma_deg},
                      {"t_s", p.t_s},
                      {"w0", p.w0}});
  }
  nlohmann::json rejected = nlohmann::json::array();
  for (const auto& p : r.summary.rejected)
    rejected.push_back({{"f_hz", p.f_hz}, {"t_s", p.t_s}, {"reason", p.reason}});
  nlohmann::json at = nlohmann::json::array();
  for (const auto& g : r.at) {
    at.push_back({{"f_hz", g.f_hz},
                  {"mag_db", g.in_band ? nlohmann::json(g.mag_db) : nlohmann::json(nullptr)},
                  {"phase_deg", g.in_band ? nlohmann::json(g.phase_deg) : nlohmann::json(nullptr)},
                  {"mag_sigma_db", g.in_band ? nlohmann::json(g.mag_sigma_db) : nlohmann::json(nullptr)},
                  {"phase_sigma_deg",
                   g.in_band ? nlohmann::json(g.phase_sigma_deg) : nlohmann::json(nullptr)}});
  }
  return {{"points", points},
          {"bandwidth_hz", optional_json(r.summary.bandwidth_hz)},
          {"phase_at_bandwidth_deg", optional_json(r.summary.phase_at_bandwidth_deg)},
          {"bandwidth_sigma_hz", optional_json(r.summary.bandwidth_sigma_hz)},
          {"phase_at_bandwidth_sigma_deg", optional_json(r.summary.phase_at_bandwidth_sigma_deg)},
          {"timing_phase_sigma_at_bandwidth_deg",
           optional_json(r.timing_phase_sigma_at_bandwidth_deg)},
          {"low_frequency_gain_db", r.summary.low_frequency_gain_db},
          {"low_frequency_gain_sigma_db", r.summary.low_frequency_gain_sigma_db},
          {"low_frequency_hz", r.summary.low_frequency_hz},
          {"valid_band_hz", {r.summary.valid_f_min_hz, r.summary.valid_f_max_hz}},
          {"requested_band_hz", {r.options.f_min_hz, r.options.f_max_hz}},
          {"covered_band_hz", {r.covered_f_min_hz, r.covered_f_max_hz}},
          {"swept_band_hz", {r.swept_f_min_hz, r.swept_f_max_hz}},
          {"rejected_points", rejected},
          {"at", at},
          {"method", r.options.method == dsp::BodeMethod::paper ? "paper" : "default"},
          {"reference_quantity",
           r.options.reference == dsp::ReferenceQuantity::angle ? "angle" : "rate"},
          {"f_min_hz", r.options.f_min_hz},
          {"f_max_hz", r.options.f_max_hz},
          {"streams", {{"reference", stream_json(r.reference)}, {"response", stream_json(r.response)}}},
          {"scalogram", scalogram_json(r.scalogram)},
          {"software_version", SWEEPBENCH_VERSION}};
}

std::string bode_csv(const dsp::BodeSummary& summary) {
  std::string out = "f_hz,mag_db,phase_deg,snr_db,mag_sigma_db,phase_sigma_deg,t_s,w0\n";
  char line[256];
  for (const auto& p : summary.points) {
    std::snprintf(line, sizeof line, "%.9g,%.9g,%.9g,%.4g,%.3g,%.3g,%.9g,%.4g\n", p.f_hz, p.mag_db,
                  p.phase_deg, p.snr_db, p.mag_sigma_db, p.phase_sigma_deg, p.t_s, p.w0);
    out += line;
  }
  return out;
}

}  // namespace sweepbench::daemon
