#include "dsp/reference_quality.h"

#include <algorithm>
#include <cmath>
#include <complex>
#include <numbers>
#include <utility>

namespace sweepbench::dsp {

namespace {
constexpr double kWindowSigmas = 6.0;
constexpr double kSamplesPerFundamental = 40.0;
constexpr double kNyquistWidths = 4.0;

// The sweep's local rate and its change at point i: a least-squares parabola f = c + a tau +
// b tau^2 through the points read within 2 window sigmas of it (tau = t - t_i; the points'
// frequencies are exact, their instants the analyser's), rate a and acceleration 2 b. With fewer
// than 5 such points (or a singular fit): the point's own rate and no acceleration.
std::pair<double, double> local_sweep_law(std::span<const BodePoint> points, std::size_t i,
                                          double w0) {
  const BodePoint& p = points[i];
  const double half_s = 2.0 * w0 / (2.0 * std::numbers::pi * p.f_hz);
  // Normal equations of the parabola: sums of tau^k (k = 0..4) and of f tau^k (k = 0..2).
  double st[5] = {0, 0, 0, 0, 0}, sf[3] = {0, 0, 0};
  std::size_t n = 0;
  auto add = [&](const BodePoint& q) {
    const double tau = q.t_s - p.t_s;
    double tk = 1.0;
    for (int k = 0; k < 5; ++k, tk *= tau) {
      st[k] += tk;
      if (k < 3) sf[k] += tk * q.f_hz;
    }
    ++n;
  };
  for (std::size_t j = i; j-- > 0 && p.t_s - points[j].t_s <= half_s;) add(points[j]);
  for (std::size_t j = i; j < points.size() && points[j].t_s - p.t_s <= half_s; ++j) add(points[j]);
  const std::pair<double, double> fallback{p.sweep_rate_hz_per_s, 0.0};
  if (n < 5) return fallback;
  // Cramer's rule on [[s0 s1 s2] [s1 s2 s3] [s2 s3 s4]] x = [f0 f1 f2].
  const auto det3 = [](double a, double b, double c, double d, double e, double f, double g,
                       double h, double k) {
    return a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g);
  };
  const double det = det3(st[0], st[1], st[2], st[1], st[2], st[3], st[2], st[3], st[4]);
  const double scale = st[0] * st[2] * st[4];
  if (!(std::abs(det) > 1e-12 * std::abs(scale))) return fallback;
  const double a = det3(st[0], sf[0], st[2], st[1], sf[1], st[3], st[2], sf[2], st[4]) / det;
  const double b = det3(st[0], st[1], sf[0], st[1], st[2], sf[1], st[2], st[3], sf[2]) / det;
  if (!std::isfinite(a) || !std::isfinite(b)) return fallback;
  return {a, 2.0 * b};
}

}  // namespace

MotionAtPoint motion_at_point(std::span<const double> values, const StreamGrid& grid, double t0_s,
                              double f0_hz, double sweep_rate_hz_per_s,
                              double sweep_accel_hz_per_s2, double w0) {
  MotionAtPoint out;
  if (values.empty() || !(grid.dt_s > 0.0) || !(f0_hz > 0.0) || !(w0 > 0.0)) return out;
  const double sigma_t = w0 / (2.0 * std::numbers::pi * f0_hz);
  const double half = kWindowSigmas * sigma_t;
  const auto stride = static_cast<std::ptrdiff_t>(
      std::max(1.0, std::floor(1.0 / (grid.dt_s * kSamplesPerFundamental * f0_hz))));
  const double i_centre = (t0_s - grid.t0_s) / grid.dt_s;
  const auto n = static_cast<std::ptrdiff_t>(values.size());
  // Samples i = i0 + j * stride, centred on t0 (the grid index nearest to it).
  const auto i_mid = static_cast<std::ptrdiff_t>(std::llround(i_centre));
  const auto reach = static_cast<std::ptrdiff_t>(half / (grid.dt_s * static_cast<double>(stride)));
  const double nyquist_hz = 0.5 / grid.dt_s;
  int harmonics = 0;
  for (int k = 2; k <= kHighestHarmonic; ++k)
    if (k * f0_hz * (1.0 + kNyquistWidths / w0) < nyquist_hz) harmonics = k - 1;
  std::array<std::complex<double>, kHighestHarmonic> acc{};
  double weight = 0.0;
  const double two_pi = 2.0 * std::numbers::pi;
  for (std::ptrdiff_t j = -reach; j <= reach; ++j) {
    const std::ptrdiff_t i = i_mid + j * stride;
    if (i < 0 || i >= n) continue;
    const double x = values[static_cast<std::size_t>(i)];
    if (!std::isfinite(x)) continue;
    const double tau = (static_cast<double>(i) - i_centre) * grid.dt_s;
    const double g = std::exp(-0.5 * (tau / sigma_t) * (tau / sigma_t));
    const double phase =
        two_pi * tau *
        (f0_hz + tau * (0.5 * sweep_rate_hz_per_s + tau * sweep_accel_hz_per_s2 / 6.0));
    const std::complex<double> z = std::polar(1.0, -phase);
    std::complex<double> zk = z;
    for (int k = 0; k <= harmonics; ++k) {
      acc[static_cast<std::size_t>(k)] += g * x * zk;
      zk *= z;
    }
    weight += g;
  }
  if (!(weight > 0.0)) return out;
  const double c1 = std::abs(acc[0]) / weight;
  if (!(c1 > 0.0)) return out;
  out.measured = true;
  out.amplitude = 2.0 * c1;
  out.harmonics_measured = harmonics;
  double sum_sq = 0.0;
  for (int k = 1; k <= harmonics; ++k) {
    const double r = std::abs(acc[static_cast<std::size_t>(k)]) / weight / c1;
    out.harmonic_ratio[static_cast<std::size_t>(k - 1)] = r;
    sum_sq += r * r;
  }
  out.thd = std::sqrt(sum_sq);
  return out;
}

std::vector<MotionAtPoint> motion_at_points(std::span<const double> values, const StreamGrid& grid,
                                            std::span<const BodePoint> points, double w0) {
  std::vector<MotionAtPoint> out;
  out.reserve(points.size());
  for (std::size_t i = 0; i < points.size(); ++i) {
    const auto [rate, accel] = local_sweep_law(points, i, w0);
    out.push_back(motion_at_point(values, grid, points[i].t_s, points[i].f_hz, rate, accel, w0));
  }
  return out;
}

}  // namespace sweepbench::dsp
