#include "dsp/reference_quality.h"

#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>
#include <numbers>
#include <utility>

namespace sweepbench::dsp {

namespace {
constexpr double kWindowSigmas = 6.0;
constexpr double kSamplesPerFundamental = 40.0;
constexpr double kNyquistWidths = 4.0;
// Samples between exact anchors of motion_at_point's recurrences: their rounding drift grows
// with the cube of this (the phasor's third difference), ~1e-13 relative at 32.
constexpr std::ptrdiff_t kAnchorSteps = 32;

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

// motion_at_point's sums: samples i = i_mid + j stride, |j| <= reach, tau = (i - i_centre) dt.
struct Demodulation {
  const double* values;
  std::ptrdiff_t n;
  std::ptrdiff_t i_mid;
  double i_centre;
  std::ptrdiff_t stride;
  std::ptrdiff_t reach;
  double dt_s;
  double sigma_t_s;
  double f0_hz;
  double rate_hz_per_s;
  double accel_hz_per_s2;
};

// acc[k] = sum x g exp(-j (k + 1) P(tau)) for k = 0..H, weight = sum g (samples present). The
// window and the chirp's phasor come by recurrences from exact anchors every kAnchorSteps samples
// (no exp or sincos per sample): g steps by r, r by the constant q; the phase
// P(tau) = 2 pi tau (f0 + tau (fdot / 2 + tau fddot / 6)) is a cubic, so its phasor steps by its
// first difference's, that one by the second's, and that one by the constant third's.
template <int H>
void demodulate(const Demodulation& d, std::array<std::complex<double>, kHighestHarmonic>& acc,
                double& weight) {
  const double h = d.dt_s * static_cast<double>(d.stride);
  const double pa = 2.0 * std::numbers::pi * d.f0_hz, pb = std::numbers::pi * d.rate_hz_per_s,
               pc = std::numbers::pi * d.accel_hz_per_s2 / 3.0;
  const double inv_var = 1.0 / (d.sigma_t_s * d.sigma_t_s);
  const double q = std::exp(-h * h * inv_var);
  const std::complex<double> d3 = std::polar(1.0, -6.0 * pc * h * h * h);
  const double d3_re = d3.real(), d3_im = d3.imag();
  double acc_re[H + 1] = {}, acc_im[H + 1] = {};
  double sum_g = 0.0, g = 0.0, g_step = 0.0;
  double z_re = 0.0, z_im = 0.0, d1_re = 0.0, d1_im = 0.0, d2_re = 0.0, d2_im = 0.0;
  for (std::ptrdiff_t j = -d.reach; j <= d.reach; ++j) {
    const std::ptrdiff_t i = d.i_mid + j * d.stride;
    if ((j + d.reach) % kAnchorSteps == 0) {
      const double tau = (static_cast<double>(i) - d.i_centre) * d.dt_s;
      g = std::exp(-0.5 * (tau / d.sigma_t_s) * (tau / d.sigma_t_s));
      g_step = std::exp(-(2.0 * tau * h + h * h) * 0.5 * inv_var);
      const std::complex<double> z = std::polar(1.0, -tau * (pa + tau * (pb + tau * pc)));
      const std::complex<double> d1 =
          std::polar(1.0, -(pa * h + pb * (2.0 * tau * h + h * h) +
                            pc * (3.0 * tau * tau * h + 3.0 * tau * h * h + h * h * h)));
      const std::complex<double> d2 =
          std::polar(1.0, -(2.0 * pb * h * h + pc * (6.0 * tau * h * h + 6.0 * h * h * h)));
      z_re = z.real();
      z_im = z.imag();
      d1_re = d1.real();
      d1_im = d1.imag();
      d2_re = d2.real();
      d2_im = d2.imag();
    }
    const double x = i >= 0 && i < d.n ? d.values[i] : std::numeric_limits<double>::quiet_NaN();
    if (std::isfinite(x)) {
      const double gx = g * x;
      double zk_re = z_re, zk_im = z_im;
#pragma GCC unroll 5
      for (int k = 0; k <= H; ++k) {
        acc_re[k] += gx * zk_re;
        acc_im[k] += gx * zk_im;
        const double next_re = zk_re * z_re - zk_im * z_im;
        zk_im = zk_re * z_im + zk_im * z_re;
        zk_re = next_re;
      }
      sum_g += g;
    }
    g *= g_step;
    g_step *= q;
    double t = z_re * d1_re - z_im * d1_im;
    z_im = z_re * d1_im + z_im * d1_re;
    z_re = t;
    t = d1_re * d2_re - d1_im * d2_im;
    d1_im = d1_re * d2_im + d1_im * d2_re;
    d1_re = t;
    t = d2_re * d3_re - d2_im * d3_im;
    d2_im = d2_re * d3_im + d2_im * d3_re;
    d2_re = t;
  }
  for (int k = 0; k <= H; ++k) acc[static_cast<std::size_t>(k)] = {acc_re[k], acc_im[k]};
  weight = sum_g;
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
  const Demodulation d{values.data(),
                       n,
                       i_mid,
                       i_centre,
                       stride,
                       reach,
                       grid.dt_s,
                       sigma_t,
                       f0_hz,
                       sweep_rate_hz_per_s,
                       sweep_accel_hz_per_s2};
  std::array<std::complex<double>, kHighestHarmonic> acc{};
  double weight = 0.0;
  switch (harmonics) {
    case 0:
      demodulate<0>(d, acc, weight);
      break;
    case 1:
      demodulate<1>(d, acc, weight);
      break;
    case 2:
      demodulate<2>(d, acc, weight);
      break;
    case 3:
      demodulate<3>(d, acc, weight);
      break;
    default:
      demodulate<4>(d, acc, weight);
      break;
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
