#include "dsp/bode_metrics.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <tuple>

#include "dsp/envelope_smoothing.h"

namespace sweepbench::dsp {
namespace {

double wrap_deg(double deg) {
  double w = std::remainder(deg, 360.0);
  if (w <= -180.0) w += 360.0;
  return w;
}

// Four-point Lagrange interpolation in u = ln f, on points [i0, i0 + 4).
double lagrange4(std::span<const BodePoint> p, std::size_t i0, double u, bool phase) {
  double sum = 0.0;
  for (std::size_t j = i0; j < i0 + 4; ++j) {
    double term = phase ? p[j].phase_deg : p[j].mag_db;
    const double uj = std::log(p[j].f_hz);
    for (std::size_t m = i0; m < i0 + 4; ++m)
      if (m != j) term *= (u - std::log(p[m].f_hz)) / (uj - std::log(p[m].f_hz));
    sum += term;
  }
  return sum;
}

// Start of the 4-point stencil around interval [k-1, k].
std::size_t stencil_start(std::size_t k, std::size_t n) {
  if (n < 4) return 0;
  const std::size_t lo = k >= 2 ? k - 2 : 0;
  return std::min(lo, n - 4);
}

double interpolate(std::span<const BodePoint> p, std::size_t k, double f_hz, bool phase) {
  const double u = std::log(f_hz);
  if (p.size() < 4) {
    // Linear in log f between k-1 and k.
    const BodePoint& a = p[k - 1];
    const BodePoint& b = p[k];
    const double frac = (u - std::log(a.f_hz)) / (std::log(b.f_hz) - std::log(a.f_hz));
    const double ya = phase ? a.phase_deg : a.mag_db;
    const double yb = phase ? b.phase_deg : b.mag_db;
    return ya + frac * (yb - ya);
  }
  return lagrange4(p, stencil_start(k, p.size()), u, phase);
}

// A point's 1-sigma, linear in log f between points k-1 and k.
double sigma_between(std::span<const BodePoint> p, std::size_t k, double f_hz, bool phase) {
  const BodePoint& a = p[k - 1];
  const BodePoint& b = p[k];
  const double span = std::log(b.f_hz) - std::log(a.f_hz);
  const double frac = span > 0.0 ? std::clamp((std::log(f_hz) - std::log(a.f_hz)) / span, 0.0, 1.0) : 0.0;
  const double ya = phase ? a.phase_sigma_deg : a.mag_sigma_db;
  const double yb = phase ? b.phase_sigma_deg : b.mag_sigma_db;
  return ya + frac * (yb - ya);
}

// Slope of the local interpolant at f, per Hz.
double slope_per_hz(std::span<const BodePoint> p, std::size_t k, double f_hz, bool phase) {
  constexpr double kStep = 1e-4;
  return (interpolate(p, k, f_hz * (1.0 + kStep), phase) -
          interpolate(p, k, f_hz * (1.0 - kStep), phase)) /
         (2.0 * kStep * f_hz);
}

// Sigma of the mean of the low-frequency points: their noise is correlated where their windows
// overlap, so the mean counts only windows more than 2.5 window sigmas apart in time.
double mean_sigma(std::span<const BodePoint> p, std::size_t n) {
  double sum_sq = 0.0;
  std::size_t independent = 0;
  double last_t = -std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < n; ++i) {
    sum_sq += p[i].mag_sigma_db * p[i].mag_sigma_db;
    const double sigma_t = p[i].w0 / (2.0 * std::numbers::pi * p[i].f_hz);
    if (std::abs(p[i].t_s - last_t) > 2.5 * sigma_t) {
      ++independent;
      last_t = p[i].t_s;
    }
  }
  if (n == 0) return 0.0;
  return std::sqrt(sum_sq / static_cast<double>(n)) /
         std::sqrt(static_cast<double>(std::max<std::size_t>(independent, 1)));
}

// The points' sigmas from noise densities pooled over the valid points within
// kNoisePoolSigmas of the point's own window sigma_f = f / w0 (weighted by their probes): one point's own probes are four
// degrees of freedom per channel, so its own sigma would be off by 35 % rms, and a normalised
// error e / sigma would have a t distribution with 4 degrees of freedom (4 % beyond 3 sigma,
// where a Gaussian has 0.3 %). Points whose neighbours measured nothing keep their own. Kept
// cut windows (BodePoint::window_cut) add nothing (their probes saw the record's abrupt end)
// and take their uncut neighbours' pool, or the nearest there is.
constexpr double kNoisePoolSigmas = 10.0;

struct PooledDensities {
  std::vector<double> reference, response;  // by point
};

// Probe-weighted mean of the densities at most kNoiseOutlier times their median: a point
// whose probes caught a tone (the dwell at the end of a sweep) must not inflate its neighbours.
constexpr double kNoiseOutlier = 4.0;

double robust_mean(std::vector<std::pair<double, int>>& values) {
  if (values.empty()) return -1.0;
  const auto mid = values.begin() + static_cast<std::ptrdiff_t>(values.size() / 2);
  std::nth_element(values.begin(), mid, values.end());
  const double limit = kNoiseOutlier * mid->first;
  double sum = 0.0;
  int count = 0;
  for (const auto& [psd, probes] : values) {
    if (psd > limit) continue;
    sum += psd * probes;
    count += probes;
  }
  return count > 0 ? sum / count : -1.0;
}

PooledDensities pool_noise(std::vector<BodePoint>& points) {
  const std::size_t n = points.size();
  std::vector<double> ref(n), resp(n);
  std::vector<bool> pooled(n, false);
  std::vector<std::pair<double, int>> ref_values, resp_values;
  // points are sorted by f: the pool is the run [lo, hi) around each point.
  std::size_t lo = 0, hi = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double f = points[i].f_hz;
    const double span = 1.0 + kNoisePoolSigmas / std::max(points[i].w0, 1.0);
    ref_values.clear();
    resp_values.clear();
    while (lo < i && points[lo].f_hz < f / span) ++lo;
    while (lo > 0 && points[lo - 1].f_hz >= f / span) --lo;
    hi = std::max(hi, i + 1);
    while (hi < n && points[hi].f_hz <= f * span) ++hi;
    while (hi > i + 1 && points[hi - 1].f_hz > f * span) --hi;
    for (std::size_t k = lo; k < hi; ++k) {
      const BodePoint& p = points[k];
      if (p.window_cut) continue;
      if (p.noise.reference_probes > 0 && std::isfinite(p.noise.reference_psd))
        ref_values.emplace_back(p.noise.reference_psd, p.noise.reference_probes);
      if (p.noise.response_probes > 0 && std::isfinite(p.noise.response_psd))
        resp_values.emplace_back(p.noise.response_psd, p.noise.response_probes);
    }
    const double ref_pooled = robust_mean(ref_values);
    const double resp_pooled = robust_mean(resp_values);
    ref[i] = ref_pooled >= 0.0 ? ref_pooled : points[i].noise.reference_psd;
    resp[i] = resp_pooled >= 0.0 ? resp_pooled : points[i].noise.response_psd;
    pooled[i] = ref_pooled >= 0.0 && resp_pooled >= 0.0;
  }
  // Cut points with no uncut neighbour in reach take the nearest pool there is.
  for (std::size_t i = 0; i < n; ++i) {
    if (pooled[i] || !points[i].window_cut) continue;
    for (std::size_t d = 1; d < n; ++d) {
      const std::size_t k = i >= d && pooled[i - d] ? i - d : (i + d < n && pooled[i + d] ? i + d : n);
      if (k == n) continue;
      ref[i] = ref[k];
      resp[i] = resp[k];
      break;
    }
  }
  for (std::size_t i = 0; i < n; ++i) {
    auto& p = points[i];
    if (!p.noise.ratio.known()) continue;  // no propagation known (the paper method): keep its own
    std::tie(p.mag_sigma_db, p.phase_sigma_deg) = p.noise.sigmas(ref[i], resp[i]);
    // A cut window holds less of the signal (its share c) and of the noise (about c of its
    // energy): relative noise variance 1/c times the whole window's.
    if (p.window_cut && p.coverage > 0.0) {
      p.mag_sigma_db /= std::sqrt(p.coverage);
      p.phase_sigma_deg /= std::sqrt(p.coverage);
    }
  }
  return {std::move(ref), std::move(resp)};
}

}  // namespace

BodeSummary summarise_bode(std::vector<BodePoint> points, double lf_span) {
  BodeSummary s;
  std::sort(points.begin(), points.end(),
            [](const BodePoint& a, const BodePoint& b) { return a.f_hz < b.f_hz; });
  for (auto& p : points) (p.valid ? s.points : s.rejected).push_back(std::move(p));
  if (s.points.empty()) return s;
  const PooledDensities densities = pool_noise(s.points);
  smooth_envelope_correction(s.points, densities.reference, densities.response);
  // Unwrap from the low end.
  s.points.front().phase_deg = wrap_deg(s.points.front().phase_deg);
  for (std::size_t i = 1; i < s.points.size(); ++i) {
    const double prev = s.points[i - 1].phase_deg;
    s.points[i].phase_deg = prev + wrap_deg(s.points[i].phase_deg - prev);
  }
  s.valid_f_min_hz = s.points.front().f_hz;
  s.valid_f_max_hz = s.points.back().f_hz;
  double sum = 0.0;
  for (const auto& p : s.points) {
    if (p.f_hz > s.valid_f_min_hz * lf_span) break;
    sum += p.mag_db;
    s.low_frequency_hz.push_back(p.f_hz);
  }
  s.low_frequency_gain_db = sum / static_cast<double>(s.low_frequency_hz.size());
  s.low_frequency_gain_sigma_db = mean_sigma(s.points, s.low_frequency_hz.size());
  const double level = s.low_frequency_gain_db - 3.0;
  for (std::size_t k = 1; k < s.points.size(); ++k) {
    if (s.points[k].mag_db >= level) continue;
    // First crossing between k-1 and k: bisection on the local interpolant.
    double lo = s.points[k - 1].f_hz;
    double hi = s.points[k].f_hz;
    for (int i = 0; i < 80; ++i) {
      const double mid = std::sqrt(lo * hi);
      (interpolate(s.points, k, mid, false) >= level ? lo : hi) = mid;
    }
    const double f = std::sqrt(lo * hi);
    s.bandwidth_hz = f;
    s.phase_at_bandwidth_deg = interpolate(s.points, k, f, true);
    const double mag_sigma = std::hypot(sigma_between(s.points, k, f, false),
                                        s.low_frequency_gain_sigma_db);
    const double mag_slope = std::abs(slope_per_hz(s.points, k, f, false));
    const double bw_sigma = mag_slope > 0.0 ? mag_sigma / mag_slope : f;
    s.bandwidth_sigma_hz = bw_sigma;
    s.phase_at_bandwidth_sigma_deg = std::hypot(sigma_between(s.points, k, f, true),
                                                slope_per_hz(s.points, k, f, true) * bw_sigma);
    break;
  }
  return s;
}

std::optional<GainPhase> interpolate_bode(std::span<const BodePoint> points, double f_hz) {
  if (points.size() < 2 || f_hz < points.front().f_hz || f_hz > points.back().f_hz)
    return std::nullopt;
  std::size_t k = 1;
  while (k + 1 < points.size() && points[k].f_hz < f_hz) ++k;
  return GainPhase{interpolate(points, k, f_hz, false), interpolate(points, k, f_hz, true),
                   sigma_between(points, k, f_hz, false), sigma_between(points, k, f_hz, true)};
}

double exact_low_frequency_gain_db(const FrequencyResponse& h, std::span<const double> f_hz) {
  double sum = 0.0;
  for (double f : f_hz) sum += 20.0 * std::log10(std::abs(h(f)));
  return f_hz.empty() ? 0.0 : sum / static_cast<double>(f_hz.size());
}

std::vector<double> exact_unwrapped_phase_deg(const FrequencyResponse& h, double f_from_hz,
                                              std::span<const double> f_hz) {
  std::vector<double> out;
  out.reserve(f_hz.size());
  double f_prev = f_from_hz;
  double phase = wrap_deg(std::arg(h(f_from_hz)) * 180.0 / std::numbers::pi);
  for (double f : f_hz) {
    // Step in small log increments so no step exceeds 180 degrees of phase change.
    const int steps = std::max(1, static_cast<int>(std::ceil(std::abs(std::log(f / f_prev)) * 400)));
    for (int i = 1; i <= steps; ++i) {
      const double fi = f_prev * std::pow(f / f_prev, static_cast<double>(i) / steps);
      const double wrapped = std::arg(h(fi)) * 180.0 / std::numbers::pi;
      phase += wrap_deg(wrapped - phase);
    }
    f_prev = f;
    out.push_back(phase);
  }
  return out;
}

std::optional<double> exact_bandwidth_hz(const FrequencyResponse& h, double lf_gain_db,
                                         double f_lo_hz, double f_hi_hz) {
  const double level = lf_gain_db - 3.0;
  auto above = [&](double f) { return 20.0 * std::log10(std::abs(h(f))) >= level; };
  constexpr int kGrid = 20000;
  double prev = f_lo_hz;
  for (int i = 1; i <= kGrid; ++i) {
    const double f = f_lo_hz * std::pow(f_hi_hz / f_lo_hz, static_cast<double>(i) / kGrid);
    if (!above(f)) {
      double lo = prev;
      double hi = f;
      for (int j = 0; j < 200 && (hi - lo) > 1e-12 * hi; ++j) {
        const double mid = 0.5 * (lo + hi);
        (above(mid) ? lo : hi) = mid;
      }
      return 0.5 * (lo + hi);
    }
    prev = f;
  }
  return std::nullopt;
}

}  // namespace sweepbench::dsp
