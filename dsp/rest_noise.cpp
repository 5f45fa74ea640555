#include "dsp/rest_noise.h"

#include <algorithm>
#include <cmath>
#include <complex>
#include <numbers>
#include <stdexcept>
#include <vector>

namespace sweepbench::dsp {

namespace {
// The variance adjacent Hann segments at 50 % overlap share (Welch 1967, Table 1: 0.167).
constexpr double kHannOverlapCorrelation = 0.167;
}  // namespace

RestNoise rest_noise(std::span<const double> values, double rate_hz, double f_lo_hz,
                     double f_hi_hz) {
  if (!(rate_hz > 0.0) || !std::isfinite(rate_hz))
    throw std::invalid_argument("rest noise: the sample rate must be > 0");
  RestNoise out;
  double sum = 0.0, lo = 0.0, hi = 0.0;
  for (double v : values) {
    if (!std::isfinite(v)) continue;
    if (out.samples == 0) lo = hi = v;
    lo = std::min(lo, v);
    hi = std::max(hi, v);
    sum += v;
    ++out.samples;
  }
  if (out.samples < 2 * kRestMinSegment)
    throw std::invalid_argument("rest noise: " + std::to_string(out.samples) +
                                " samples at rest, at least " +
                                std::to_string(2 * kRestMinSegment) + " needed");
  const double n = static_cast<double>(out.samples);
  out.bias = sum / n;
  double ss = 0.0;
  for (double v : values)
    if (std::isfinite(v)) ss += (v - out.bias) * (v - out.bias);
  out.sd = std::sqrt(ss / (n - 1.0));
  out.bias_sigma = out.sd / std::sqrt(n);
  out.stuck = lo == hi;

  // Welch: segments of m samples, hop m / 2, inside runs of finite samples.
  const std::size_t m = std::max(kRestMinSegment, std::min(kRestSegment, out.samples / 4));
  const double df = rate_hz / static_cast<double>(m);
  const std::size_t k_lo = std::max<std::size_t>(1, static_cast<std::size_t>(std::ceil(f_lo_hz / df)));
  const std::size_t k_hi = std::min(m / 2, static_cast<std::size_t>(std::floor(f_hi_hz / df)));
  if (!(f_hi_hz >= f_lo_hz) || k_hi < k_lo)
    throw std::invalid_argument("rest noise: no spectral bin in the band " +
                                std::to_string(f_lo_hz) + "-" + std::to_string(f_hi_hz) +
                                " Hz (bins of " + std::to_string(df) + " Hz up to " +
                                std::to_string(rate_hz / 2.0) + " Hz)");
  out.bins = k_hi - k_lo + 1;
  out.band_f_lo_hz = static_cast<double>(k_lo) * df;
  out.band_f_hi_hz = static_cast<double>(k_hi) * df;

  std::vector<double> window(m), seg(m);
  double w2 = 0.0;
  for (std::size_t i = 0; i < m; ++i) {
    window[i] = 0.5 - 0.5 * std::cos(2.0 * std::numbers::pi * static_cast<double>(i) /
                                     static_cast<double>(m));
    w2 += window[i] * window[i];
  }
  // The twiddles of the band's bins.
  std::vector<std::complex<double>> twiddle(out.bins);
  for (std::size_t b = 0; b < out.bins; ++b)
    twiddle[b] = std::polar(1.0, -2.0 * std::numbers::pi * static_cast<double>(k_lo + b) /
                                     static_cast<double>(m));
  std::vector<double> band_means;
  for (std::size_t start = 0; start + m <= values.size(); start += m / 2) {
    bool finite = true;
    for (std::size_t i = 0; i < m && finite; ++i) finite = std::isfinite(values[start + i]);
    if (!finite) continue;
    // Linear trend of the segment removed (least squares on i - centre).
    double sy = 0.0, sxy = 0.0, sxx = 0.0;
    const double c = 0.5 * static_cast<double>(m - 1);
    for (std::size_t i = 0; i < m; ++i) {
      const double x = static_cast<double>(i) - c;
      sy += values[start + i];
      sxy += x * values[start + i];
      sxx += x * x;
    }
    const double mean = sy / static_cast<double>(m), slope = sxy / sxx;
    for (std::size_t i = 0; i < m; ++i)
      seg[i] = (values[start + i] - mean - slope * (static_cast<double>(i) - c)) * window[i];
    double power = 0.0;
    for (std::size_t b = 0; b < out.bins; ++b) {
      // X_k = sum seg[i] e^{-j 2 pi k i / m}, by the running phasor of bin k.
      std::complex<double> acc = 0.0, phasor = 1.0;
      for (std::size_t i = 0; i < m; ++i) {
        acc += seg[i] * phasor;
        phasor *= twiddle[b];
      }
      power += std::norm(acc);
    }
    // One-sided PSD: 2 |X|^2 / (fs sum w^2), averaged over the band's bins.
    band_means.push_back(2.0 * power / (rate_hz * w2 * static_cast<double>(out.bins)));
  }
  if (band_means.empty())
    throw std::invalid_argument("rest noise: no run of " + std::to_string(m) +
                                " samples without a gap");
  out.segments = band_means.size();
  double psd = 0.0;
  for (double p : band_means) psd += p;
  psd /= static_cast<double>(out.segments);
  double var = 0.0;
  for (double p : band_means) var += (p - psd) * (p - psd);
  const double segs = static_cast<double>(out.segments);
  const double psd_sigma =
      out.segments > 1 ? std::sqrt(var / (segs - 1.0) / segs * (1.0 + 2.0 * kHannOverlapCorrelation))
                       : psd;
  out.noise_density = std::sqrt(psd);
  out.noise_density_sigma = psd > 0.0 ? 0.5 * out.noise_density * psd_sigma / psd : 0.0;
  return out;
}

}  // namespace sweepbench::dsp
