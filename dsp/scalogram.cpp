#include "dsp/scalogram.h"

#include <array>
#include <cmath>
#include <numbers>
#include <stdexcept>

#include "dsp/morlet.h"

namespace sweepbench::dsp {
namespace {

constexpr double kBandEdgeSigmas = 4.0;  // a cell's band reaches f + this * sigma_f

// Half-band low-pass, 31 taps: h_0 = 1/2, h_k = sin(pi k / 2) / (pi k) * Kaiser(beta) for odd
// |k| <= 15, h_k = 0 for even k != 0. Kaiser's estimate for beta = 6.76 at this length: ripple
// 3e-4 (-70 dB) in both bands, transition 0.178-0.322 of the input rate. After decimation by 2
// to rate R, content from above 0.644 R (attenuated 70 dB) folds onto [0, 0.356 R]: that is the
// level's clean band.
constexpr int kHalfbandReach = 15;
constexpr double kHalfbandBeta = 6.76;
constexpr double kCleanBandFraction = 0.35;

struct Halfband {
  std::array<double, (kHalfbandReach + 1) / 2> odd{};  // h_1, h_3, ..., h_15 (= h_-1, ...)

  Halfband() {
    double sum = 0.0;
    for (std::size_t m = 0; m < odd.size(); ++m) {
      const double k = static_cast<double>(2 * m + 1);
      const double x = k / kHalfbandReach;
      const double window = std::cyl_bessel_i(0.0, kHalfbandBeta * std::sqrt(1.0 - x * x)) /
                            std::cyl_bessel_i(0.0, kHalfbandBeta);
      odd[m] = std::sin(std::numbers::pi * k / 2.0) / (std::numbers::pi * k) * window;
      sum += 2.0 * odd[m];
    }
    for (double& h : odd) h *= 0.5 / sum;  // unit gain at 0 Hz; h_0 = 1/2 keeps it half-band
  }

  // Gain at f for an input of period dt_s (real: the filter is symmetric).
  double gain(double f_hz, double dt_s) const {
    double g = 0.5;
    for (std::size_t m = 0; m < odd.size(); ++m)
      g += 2.0 * odd[m] *
           std::cos(2.0 * std::numbers::pi * f_hz * static_cast<double>(2 * m + 1) * dt_s);
    return g;
  }

  // y[n] = sum_k h_k x[2n + k], zero outside x: y[n] sits at x's instant 2n.
  std::vector<double> decimate(const std::vector<double>& x) const {
    const auto n_in = static_cast<std::ptrdiff_t>(x.size());
    std::vector<double> y(static_cast<std::size_t>((n_in + 1) / 2));
    for (std::ptrdiff_t n = 0; n < static_cast<std::ptrdiff_t>(y.size()); ++n) {
      const std::ptrdiff_t c = 2 * n;
      double acc = 0.5 * x[static_cast<std::size_t>(c)];
      if (c >= kHalfbandReach && c + kHalfbandReach < n_in) {
        for (std::size_t m = 0; m < odd.size(); ++m) {
          const auto k = static_cast<std::ptrdiff_t>(2 * m + 1);
          acc += odd[m] * (x[static_cast<std::size_t>(c - k)] + x[static_cast<std::size_t>(c + k)]);
        }
      } else {
        for (std::size_t m = 0; m < odd.size(); ++m) {
          const auto k = static_cast<std::ptrdiff_t>(2 * m + 1);
          if (c - k >= 0) acc += odd[m] * x[static_cast<std::size_t>(c - k)];
          if (c + k < n_in) acc += odd[m] * x[static_cast<std::size_t>(c + k)];
        }
      }
      y[static_cast<std::size_t>(n)] = acc;
    }
    return y;
  }
};

double band_edge_hz(double f_hz, double w0) {
  return f_hz * (1.0 + kBandEdgeSigmas / w0);
}

void validate(const ScalogramOptions& o, const StreamGrid& grid, std::size_t n_values) {
  if (!(o.f_min_hz > 0.0)) throw std::invalid_argument("scalogram: f_min_hz must be > 0");
  if (!(o.f_max_hz > o.f_min_hz))
    throw std::invalid_argument("scalogram: f_max_hz must be above f_min_hz");
  if (o.n_frequencies < 2) throw std::invalid_argument("scalogram: at least 2 frequencies");
  if (o.n_times < 1) throw std::invalid_argument("scalogram: at least 1 time column");
  if (!(o.w0 >= 3.0)) throw std::invalid_argument("scalogram: w0 must be >= 3");
  if (!(grid.dt_s > 0.0)) throw std::invalid_argument("scalogram: dt_s must be > 0");
  if (n_values == 0) throw std::invalid_argument("scalogram: empty stream");
}

}  // namespace

Scalogram compute_scalogram(StreamGrid grid, std::span<const double> values,
                            const ScalogramOptions& options) {
  validate(options, grid, values.size());
  Scalogram out;
  out.w0 = options.w0;
  const std::size_t n_rows = options.n_frequencies;
  const std::size_t n_cols = options.n_times;
  out.f_hz.resize(n_rows);
  const double ratio = options.f_max_hz / options.f_min_hz;
  for (std::size_t i = 0; i < n_rows; ++i)
    out.f_hz[i] = options.f_min_hz * std::pow(ratio, static_cast<double>(i) / double(n_rows - 1));
  out.f_hz.back() = options.f_max_hz;
  const double t_begin_s = grid.t0_s;
  const double t_end_s = grid.t0_s + grid.dt_s * static_cast<double>(values.size());
  const double slice_s = (t_end_s - t_begin_s) / static_cast<double>(n_cols);
  out.t_s.resize(n_cols);
  for (std::size_t j = 0; j < n_cols; ++j)
    out.t_s[j] = t_begin_s + (static_cast<double>(j) + 0.5) * slice_s;

  // The pyramid: level 0 is the stream (missing samples as 0), each further level the one below
  // filtered and decimated by 2, down to the rate whose clean band just holds the lowest row.
  static const Halfband halfband;
  std::vector<std::vector<double>> levels(1);
  levels[0].reserve(values.size());
  for (double v : values) levels[0].push_back(std::isnan(v) ? 0.0 : v);
  const double lowest_band_hz = band_edge_hz(options.f_min_hz, options.w0);
  for (double rate = 1.0 / grid.dt_s;
       kCleanBandFraction * rate / 2.0 >= lowest_band_hz && levels.back().size() >= 2; rate /= 2.0)
    levels.push_back(halfband.decimate(levels.back()));

  out.magnitude.assign(n_rows * n_cols, 0.0);
  for (std::size_t i = 0; i < n_rows; ++i) {
    const double f = out.f_hz[i];
    const double sigma_t_s = morlet_sigma_t_s(options.w0, f);
    // The coarsest level whose clean band holds f's band, and its filters' gain at f.
    std::size_t level = 0;
    double gain = 1.0;
    for (double rate = 1.0 / grid.dt_s; level + 1 < levels.size(); rate /= 2.0) {
      if (kCleanBandFraction * rate / 2.0 < band_edge_hz(f, options.w0)) break;
      gain *= halfband.gain(f, 1.0 / rate);
      ++level;
    }
    const double dt_level_s = grid.dt_s * std::ldexp(1.0, static_cast<int>(level));
    const UniformView inside{grid.t0_s, dt_level_s, levels[level]};
    const UniformView edge{grid.t0_s, grid.dt_s, levels[0]};
    const double reach_s = (kScalogramSupportSigmas + 0.5) * sigma_t_s;
    for (std::size_t j = 0; j < n_cols; ++j) {
      const double b = out.t_s[j];
      const bool near_end = b - reach_s < t_begin_s || b + reach_s > t_end_s;
      const MorletCoefficient c =
          morlet_coefficient(near_end ? edge : inside, f, b, sigma_t_s, kScalogramSupportSigmas, 0);
      out.magnitude[i * n_cols + j] = std::abs(c.w) / (near_end ? 1.0 : gain);
    }
  }
  return out;
}

}  // namespace sweepbench::dsp
