// The unit at rest (dsp/rest_noise.h) and the table's motion at a Bode point
// (dsp/reference_quality.h), against signals whose bias, noise density, amplitude and
// harmonics are known exactly.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include "dsp/reference_quality.h"
#include "dsp/rest_noise.h"
#include "dsp/sweep_law.h"

using namespace sweepbench::dsp;

namespace {
constexpr double kPi = std::numbers::pi;

std::vector<double> white(std::size_t n, double bias, double sd, unsigned seed) {
  std::mt19937_64 g(seed);
  std::normal_distribution<double> d(0.0, sd);
  std::vector<double> x(n);
  for (auto& v : x) v = bias + d(g);
  return x;
}
}  // namespace

TEST(RestNoise, WhiteNoiseGivesItsBiasAndDensity) {
  // White noise of sd s sampled at fs has the one-sided density s * sqrt(2 / fs).
  const double fs = 400.0, sd = 0.05, bias = 0.3;
  const double truth = sd * std::sqrt(2.0 / fs);
  int within = 0;
  for (unsigned seed = 1; seed <= 20; ++seed) {
    const auto x = white(800, bias, sd, seed);  // 2 s at rest
    const RestNoise r = rest_noise(x, fs, 1.0, 180.0);
    EXPECT_NEAR(r.bias, bias, 5.0 * r.bias_sigma);
    EXPECT_NEAR(r.bias_sigma, sd / std::sqrt(800.0), 0.2 * sd / std::sqrt(800.0));
    EXPECT_NEAR(r.noise_density, truth, 0.10 * truth) << "seed " << seed;
    if (std::abs(r.noise_density - truth) <= 2.0 * r.noise_density_sigma) ++within;
    EXPECT_FALSE(r.stuck);
    EXPECT_GT(r.bins, 50u);
    EXPECT_GE(r.segments, 4u);
  }
  // The sigma is honest: about 95 % of the estimates within 2 sigma (at least 15 of 20).
  EXPECT_GE(within, 15);
}

TEST(RestNoise, TrendAndDcDoNotLeakIntoTheBand) {
  const double fs = 400.0, sd = 0.01;
  auto x = white(800, 0.0, sd, 7);
  const double clean = rest_noise(x, fs, 1.0, 180.0).noise_density;
  for (std::size_t i = 0; i < x.size(); ++i) x[i] += 50.0 + 2.0 * static_cast<double>(i) / fs;
  EXPECT_NEAR(rest_noise(x, fs, 1.0, 180.0).noise_density, clean, 1e-6 * clean);
}

TEST(RestNoise, AStuckChannelHasNoNoiseAndSaysSo) {
  const std::vector<double> x(800, 1.25);
  const RestNoise r = rest_noise(x, 400.0, 1.0, 180.0);
  EXPECT_TRUE(r.stuck);
  EXPECT_EQ(r.noise_density, 0.0);
  EXPECT_EQ(r.bias, 1.25);
}

TEST(RestNoise, GapsAreSkippedAndBadInputNamed) {
  auto x = white(1600, 0.0, 0.02, 3);
  for (std::size_t i = 700; i < 720; ++i) x[i] = std::nan("");
  const RestNoise r = rest_noise(x, 400.0, 1.0, 180.0);
  EXPECT_EQ(r.samples, 1580u);
  EXPECT_NEAR(r.noise_density, 0.02 * std::sqrt(2.0 / 400.0), 0.15 * 0.02 * std::sqrt(2.0 / 400.0));
  EXPECT_THROW(rest_noise(std::vector<double>(10, 0.0), 400.0, 1.0, 180.0), std::invalid_argument);
  EXPECT_THROW(rest_noise(x, 0.0, 1.0, 180.0), std::invalid_argument);
  EXPECT_THROW(rest_noise(x, 400.0, 300.0, 400.0), std::invalid_argument);
}

// A log sweep's angle with harmonics, as a table with distortion moves.
TEST(MotionAtPoint, ReadsTheAmplitudeAndTheHarmonicsOfAChirp) {
  const SweepLaw law = SweepLaw::logarithmic(1.0, 180.0, 30.0);
  const double fs = 10000.0, amplitude = 0.8;
  const double h2 = 0.03, h3 = 0.01, h5 = 0.004;
  std::vector<double> x(static_cast<std::size_t>(30.0 * fs));
  for (std::size_t n = 0; n < x.size(); ++n) {
    const double phi = law.phase_rad(static_cast<double>(n) / fs);
    x[n] = amplitude * (std::sin(phi) + h2 * std::sin(2 * phi) + h3 * std::sin(3 * phi) +
                        h5 * std::sin(5 * phi));
  }
  const StreamGrid grid{0.0, 1.0 / fs};
  for (double f : {2.0, 10.0, 60.0, 150.0}) {
    const double t = law.time_at_frequency_s(f);
    const double rate = law.frequency_rate_hz_per_s(t);
    const MotionAtPoint m = motion_at_point(x, grid, t, f, rate, rate * rate / f, 6.0);
    ASSERT_TRUE(m.measured) << f;
    EXPECT_NEAR(m.amplitude, amplitude, 2e-4 * amplitude) << f;
    EXPECT_EQ(m.harmonics_measured, 4);
    EXPECT_NEAR(m.harmonic_ratio[0], h2, 2e-4) << f;
    EXPECT_NEAR(m.harmonic_ratio[1], h3, 2e-4) << f;
    EXPECT_NEAR(m.harmonic_ratio[2], 0.0, 2e-4) << f;
    EXPECT_NEAR(m.harmonic_ratio[3], h5, 2e-4) << f;
    EXPECT_NEAR(m.thd, std::sqrt(h2 * h2 + h3 * h3 + h5 * h5), 2e-4) << f;
  }
}

TEST(MotionAtPoint, HarmonicsAboveNyquistAreNotMeasuredAndACleanSineHasNone) {
  const double fs = 1000.0, f = 150.0;
  std::vector<double> x(20000);
  for (std::size_t n = 0; n < x.size(); ++n)
    x[n] = 2.0 * std::cos(2 * kPi * f * static_cast<double>(n) / fs);
  const MotionAtPoint m = motion_at_point(x, {0.0, 1.0 / fs}, 10.0, f, 0.0, 0.0, 6.0);
  ASSERT_TRUE(m.measured);
  EXPECT_NEAR(m.amplitude, 2.0, 1e-6);
  EXPECT_EQ(m.harmonics_measured, 1);  // 300 Hz only: 450 Hz and up pass 500 Hz with the window
  EXPECT_LT(m.thd, 1e-6);
  // Nothing to read: outside the record, or all missing.
  EXPECT_FALSE(motion_at_point(x, {0.0, 1.0 / fs}, 100.0, f, 0.0, 0.0, 6.0).measured);
  const std::vector<double> missing(1000, std::nan(""));
  EXPECT_FALSE(motion_at_point(missing, {0.0, 1.0 / fs}, 0.5, f, 0.0, 0.0, 6.0).measured);
}
