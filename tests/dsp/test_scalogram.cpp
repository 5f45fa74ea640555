// The report's scalogram (dsp/scalogram.h): the grid, the amplitude of a steady tone at its own
// row at every pyramid level, a log sweep's ridge at the swept frequency with the sine's
// amplitude, no ghosts away from the ridge, the pyramid reads matching direct reads of the
// stream, missing samples, and option checks.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <vector>

#include "dsp/morlet.h"
#include "dsp/scalogram.h"

using namespace sweepbench::dsp;

namespace {
constexpr double kPi = std::numbers::pi;

// A log sweep f0 -> f1 in sweep_s seconds starting at t = 0, amplitude A, with raised-cosine
// ramps of ramp_s at both ends (a table does not start or stop abruptly), zero before and after.
struct LogSweep {
  double f0_hz = 1.0, f1_hz = 180.0, sweep_s = 240.0, amplitude = 10.0, ramp_s = 1.0;
  double rate_per_s() const { return std::log(f1_hz / f0_hz) / sweep_s; }
  double frequency_hz(double t_s) const { return f0_hz * std::exp(rate_per_s() * t_s); }
  double value(double t_s) const {
    if (t_s < 0.0 || t_s > sweep_s) return 0.0;
    const double edge = std::min(t_s, sweep_s - t_s);
    const double ramp = edge < ramp_s ? 0.5 - 0.5 * std::cos(kPi * edge / ramp_s) : 1.0;
    const double k = rate_per_s();
    return amplitude * ramp * std::sin(2 * kPi * f0_hz * std::expm1(k * t_s) / k);
  }
};

// The paper's case: 400 Hz, 6 s before and 2 s after the sweep.
struct Recording {
  StreamGrid grid{-6.0, 1.0 / 400.0};
  std::vector<double> values;
};

Recording Record(const LogSweep& sweep, double fs_hz = 400.0, double pre_s = 6.0,
                 double post_s = 2.0) {
  Recording r;
  r.grid = {-pre_s, 1.0 / fs_hz};
  r.values.resize(static_cast<std::size_t>((pre_s + sweep.sweep_s + post_s) * fs_hz));
  for (std::size_t n = 0; n < r.values.size(); ++n)
    r.values[n] = sweep.value(r.grid.t0_s + static_cast<double>(n) * r.grid.dt_s);
  return r;
}

ScalogramOptions PaperBand() {
  ScalogramOptions o;
  o.f_min_hz = 1.2;
  o.f_max_hz = 171.0;
  return o;  // 60 x 200, w0 = 8
}

// Columns whose window (at row f) stays clear of both ramps and of the record's ends.
bool WindowInSteadySweep(const LogSweep& s, double t_s, double f_hz, double w0) {
  const double reach_s = kScalogramSupportSigmas * morlet_sigma_t_s(w0, f_hz);
  return t_s - reach_s > s.ramp_s && t_s + reach_s < s.sweep_s - s.ramp_s;
}

}  // namespace

TEST(Scalogram, GridCoversTheStreamSpanAndTheBandLogSpaced) {
  const std::vector<double> x(4000, 0.0);  // 10 s at 400 Hz from t = 2 s
  ScalogramOptions o;
  o.f_min_hz = 2.0;
  o.f_max_hz = 50.0;
  o.n_frequencies = 7;
  o.n_times = 20;
  const Scalogram s = compute_scalogram({2.0, 1.0 / 400.0}, x, o);
  ASSERT_EQ(s.t_s.size(), 20u);
  ASSERT_EQ(s.f_hz.size(), 7u);
  ASSERT_EQ(s.magnitude.size(), 140u);
  EXPECT_DOUBLE_EQ(s.t_s.front(), 2.25);  // the centres of 0.5 s slices of [2, 12)
  EXPECT_DOUBLE_EQ(s.t_s.back(), 11.75);
  EXPECT_DOUBLE_EQ(s.f_hz.front(), 2.0);
  EXPECT_DOUBLE_EQ(s.f_hz.back(), 50.0);
  for (std::size_t i = 1; i < s.f_hz.size(); ++i)
    EXPECT_NEAR(s.f_hz[i] / s.f_hz[i - 1], std::pow(25.0, 1.0 / 6.0), 1e-12);
  for (double m : s.magnitude) EXPECT_EQ(m, 0.0);
  EXPECT_EQ(s.w0, 8.0);
}

TEST(Scalogram, SteadyToneReadsItsAmplitudeAtItsOwnRowAtEveryLevel) {
  // Rows from 1.2 Hz (read six halvings down, at 6.25 Hz) to 120 Hz (level 0). Each level's
  // passband gain is divided out: without that the lowest row reads 5e-4 low.
  const double fs = 400.0, amplitude = 3.5;
  const ScalogramOptions o = PaperBand();
  const std::vector<double> rows =
      compute_scalogram({0.0, 1.0 / fs}, std::vector<double>(8), o).f_hz;
  for (std::size_t row : {0u, 7u, 19u, 33u, 45u, 52u}) {
    const double f = rows[row];
    std::vector<double> x(static_cast<std::size_t>(60.0 * fs));
    for (std::size_t n = 0; n < x.size(); ++n)
      x[n] = amplitude * std::cos(2 * kPi * f * static_cast<double>(n) / fs + 0.3);
    const Scalogram s = compute_scalogram({0.0, 1.0 / fs}, x, o);
    const double reach_s = kScalogramSupportSigmas * morlet_sigma_t_s(o.w0, f);
    int checked = 0;
    for (std::size_t j = 0; j < s.t_s.size(); ++j) {
      if (s.t_s[j] - reach_s < 0.0 || s.t_s[j] + reach_s > 60.0) continue;  // window cut
      EXPECT_NEAR(s.at(row, j), amplitude, 2e-4 * amplitude) << f << " Hz at " << s.t_s[j];
      ++checked;
    }
    EXPECT_GT(checked, 100) << f;
  }
}

TEST(Scalogram, LogSweepRidgeLiesAtTheSweptFrequencyWithTheSineAmplitude) {
  const LogSweep sweep;  // the paper's sweep: 1 -> 180 Hz in 240 s, 10 deg/s
  const Recording rec = Record(sweep);
  const ScalogramOptions o = PaperBand();
  const Scalogram s = compute_scalogram(rec.grid, rec.values, o);
  const double row_step = std::log(o.f_max_hz / o.f_min_hz) / double(o.n_frequencies - 1);
  int checked = 0;
  for (std::size_t j = 0; j < s.t_s.size(); ++j) {
    const double t = s.t_s[j];
    const double f_swept = sweep.frequency_hz(t);
    // Inside the band by a row, below 140 Hz (nearer 200 Hz the sampled tone's image at
    // 400 Hz - f reaches the wavelet: dsp/morlet.h), window in the steady sweep.
    if (f_swept < o.f_min_hz * std::exp(row_step) || f_swept > 140.0) continue;
    if (!WindowInSteadySweep(sweep, t, f_swept, o.w0)) continue;
    std::size_t ridge = 0;
    for (std::size_t i = 1; i < s.f_hz.size(); ++i)
      if (s.at(i, j) > s.at(ridge, j)) ridge = i;
    EXPECT_LE(std::abs(std::log(s.f_hz[ridge] / f_swept)), row_step)
        << "at " << t << " s the sweep is at " << f_swept << " Hz, the ridge at " << s.f_hz[ridge];
    // The nearest row reads within a half row step of the peak (w0 = 8: >= 0.947 A); the peak
    // itself, from a parabola through ln|W| of the three rows, is the amplitude.
    EXPECT_GE(s.at(ridge, j), 0.94 * sweep.amplitude) << t;
    EXPECT_LE(s.at(ridge, j), 1.01 * sweep.amplitude) << t;
    ASSERT_GT(ridge, 0u);
    ASSERT_LT(ridge + 1, s.f_hz.size());
    const double lo = std::log(s.at(ridge - 1, j)), mid = std::log(s.at(ridge, j)),
                 hi = std::log(s.at(ridge + 1, j));
    const double peak = mid + 0.125 * (hi - lo) * (hi - lo) / (2 * mid - lo - hi);
    EXPECT_NEAR(std::exp(peak), sweep.amplitude, 0.02 * sweep.amplitude) << t;
    ++checked;
  }
  EXPECT_GT(checked, 150);
}

TEST(Scalogram, NoGhostsOfTheSweepAwayFromTheRidge) {
  // A coarse level is read only where its clean band holds the cell's band, so the sweep at
  // 100-180 Hz leaves nothing above -60 dB in the rows at 1-3 Hz, read at 6-25 Hz (pair averages,
  // the analyser's pyramid, fold the sweep in at about f / R: see dsp/scalogram.h).
  const LogSweep sweep;
  const Recording rec = Record(sweep);
  const ScalogramOptions o = PaperBand();
  const Scalogram s = compute_scalogram(rec.grid, rec.values, o);
  const double floor = sweep.amplitude * std::pow(10.0, -60.0 / 20.0);
  for (std::size_t j = 0; j < s.t_s.size(); ++j) {
    const double t = s.t_s[j];
    for (std::size_t i = 0; i < s.f_hz.size(); ++i) {
      const double f = s.f_hz[i];
      if (!WindowInSteadySweep(sweep, t, f, o.w0)) continue;
      // 6 sigma_f from the swept frequency (the wavelet's own skirt there is exp(-18)).
      if (std::abs(f - sweep.frequency_hz(t)) < 6.0 * f / o.w0) continue;
      EXPECT_LT(s.at(i, j), floor)
          << f << " Hz at " << t << " s, sweep at " << sweep.frequency_hz(t) << " Hz";
    }
  }
}

TEST(Scalogram, PyramidReadsMatchDirectReadsOfTheStream) {
  // Every cell equals morlet_coefficient on the stream itself (level 0) with the same window,
  // for a signal with content across the band and far above it (2 kHz, down to 7.8 Hz: eight
  // halvings). The bound is the filters' stopband (3e-4) times the largest tone.
  const double fs = 2000.0;
  std::vector<double> x(static_cast<std::size_t>(30.0 * fs));
  for (std::size_t n = 0; n < x.size(); ++n) {
    const double t = static_cast<double>(n) / fs;
    x[n] = 2.0 * std::cos(2 * kPi * 1.7 * t) + 1.0 * std::cos(2 * kPi * 23.0 * t + 1.0) +
           0.5 * std::cos(2 * kPi * 180.0 * t) + 3.0 * std::cos(2 * kPi * 790.0 * t + 0.2);
  }
  ScalogramOptions o;
  o.f_min_hz = 1.0;
  o.f_max_hz = 300.0;
  o.n_frequencies = 40;
  o.n_times = 30;
  const StreamGrid grid{5.0, 1.0 / fs};
  const Scalogram s = compute_scalogram(grid, x, o);
  const UniformView direct{grid.t0_s, grid.dt_s, x};
  for (std::size_t i = 0; i < s.f_hz.size(); ++i)
    for (std::size_t j = 0; j < s.t_s.size(); ++j) {
      const double expected =
          std::abs(morlet_coefficient(direct, s.f_hz[i], s.t_s[j],
                                      morlet_sigma_t_s(o.w0, s.f_hz[i]), kScalogramSupportSigmas)
                       .w);
      EXPECT_NEAR(s.at(i, j), expected, 1e-3) << s.f_hz[i] << " Hz at " << s.t_s[j] << " s";
    }
}

TEST(Scalogram, MissingSamplesCountAsZero) {
  const double fs = 400.0, f = 20.0;
  std::vector<double> x(static_cast<std::size_t>(20.0 * fs));
  for (std::size_t n = 0; n < x.size(); ++n)
    x[n] = std::cos(2 * kPi * f * static_cast<double>(n) / fs);
  // 2 s lost in the middle (t = 9-11 s).
  for (std::size_t n = 9 * 400; n < 11 * 400; ++n) x[n] = std::numeric_limits<double>::quiet_NaN();
  ScalogramOptions o;
  o.f_min_hz = 2.0;
  o.f_max_hz = 20.0;
  o.n_frequencies = 12;
  o.n_times = 40;  // 0.5 s slices: columns at 0.25, 0.75, ...
  const Scalogram s = compute_scalogram({0.0, 1.0 / fs}, x, o);
  for (double m : s.magnitude) ASSERT_TRUE(std::isfinite(m));
  const std::size_t top = s.f_hz.size() - 1;  // 20 Hz: sigma_t = 64 ms
  EXPECT_NEAR(s.at(top, 10), 1.0, 1e-3);      // t = 5.25 s
  EXPECT_NEAR(s.at(top, 29), 1.0, 1e-3);      // t = 14.75 s
  EXPECT_LT(s.at(top, 19), 1e-6);             // t = 9.75 s: its window lies in the gap
  EXPECT_LT(s.at(top, 20), 1e-6);             // t = 10.25 s
}

TEST(Scalogram, RejectsInconsistentOptions) {
  const std::vector<double> x(100, 1.0);
  const StreamGrid g{0.0, 0.01};
  auto with = [](auto change) {
    ScalogramOptions o;
    change(o);
    return o;
  };
  EXPECT_THROW(compute_scalogram(g, x, with([](auto& o) { o.f_min_hz = 0.0; })),
               std::invalid_argument);
  EXPECT_THROW(compute_scalogram(g, x, with([](auto& o) { o.f_max_hz = o.f_min_hz; })),
               std::invalid_argument);
  EXPECT_THROW(compute_scalogram(g, x, with([](auto& o) { o.n_frequencies = 1; })),
               std::invalid_argument);
  EXPECT_THROW(compute_scalogram(g, x, with([](auto& o) { o.n_times = 0; })),
               std::invalid_argument);
  EXPECT_THROW(compute_scalogram(g, x, with([](auto& o) { o.w0 = 2.0; })), std::invalid_argument);
  EXPECT_THROW(compute_scalogram(g, {}, ScalogramOptions{}), std::invalid_argument);
  EXPECT_THROW(compute_scalogram({0.0, 0.0}, x, ScalogramOptions{}), std::invalid_argument);
  EXPECT_NO_THROW(compute_scalogram(g, x, ScalogramOptions{}));
}
