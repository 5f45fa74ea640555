// The envelope correction smoothed across neighbours (dsp/envelope_smoothing.h): where its noise
// dominates, the fit follows the smooth correction far closer than the points' own; where the
// noise is negligible, a correction that varies is left as each point measured it.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <complex>
#include <random>
#include <vector>

#include "dsp/envelope_smoothing.h"

using namespace sweepbench;

namespace {

constexpr double kDb = 20.0 / 2.302585092994046;
constexpr double kDeg = 180.0 / 3.141592653589793;

// n log-spaced points over 1-180 Hz of a log sweep in 60 s, chirp-matched windows, raw ratio 1,
// with the true correction q(f) and the correction's measured value q(f) + noise of `sigma` per
// component (the raw ratio's own noise is set equal; no covariance).
struct Case {
  std::vector<dsp::BodePoint> points;
  std::vector<std::complex<double>> truth;
};

Case make_case(double sigma, std::complex<double> (*q)(double), unsigned seed) {
  Case c;
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, sigma);
  constexpr int kPoints = 400;
  for (int i = 0; i < kPoints; ++i) {
    const double f = std::pow(180.0, i / double(kPoints - 1));
    dsp::BodePoint p;
    p.f_hz = f;
    p.t_s = 60.0 * std::log(f) / std::log(180.0);
    p.w0 = std::clamp(std::sqrt(2.0 * 3.141592653589793 * f * 60.0 / std::log(180.0)), 12.0, 400.0);
    p.valid = true;
    p.raw_ratio = 1.0;
    const std::complex<double> measured = q(f) + std::complex<double>(noise(rng), noise(rng));
    p.ratio = p.raw_ratio * (1.0 + measured);
    const double v = sigma * sigma;
    p.noise.correction = {v * kDb * kDb, v * kDeg * kDeg, 0.0, 0.0};
    p.noise.raw_ratio = {v * kDb * kDb, v * kDeg * kDeg, 0.0, 0.0};
    p.noise.ratio = {2.0 * v * kDb * kDb, 2.0 * v * kDeg * kDeg, 0.0, 0.0};
    c.truth.push_back(q(f));
    c.points.push_back(p);
  }
  return c;
}

std::complex<double> smooth_q(double f) {
  return {1e-4 * std::log(f), -2e-4 * f / 180.0};
}
// A correction that changes within a few window sigmas: a resonance's.
std::complex<double> sharp_q(double f) {
  const double x = (f - 60.0) / 3.0;
  return {2e-3 * std::exp(-x * x), 1e-3 * x * std::exp(-x * x)};
}

double rms_error(const Case& c) {
  double sum = 0.0;
  for (std::size_t i = 0; i < c.points.size(); ++i) {
    const auto& p = c.points[i];
    sum += std::norm(p.ratio / p.raw_ratio - 1.0 - c.truth[i]);
  }
  return std::sqrt(sum / static_cast<double>(c.points.size()));
}

void smooth(Case& c) {
  const std::vector<double> ones(c.points.size(), 1.0);
  dsp::smooth_envelope_correction(c.points, ones, ones);
}

TEST(EnvelopeSmoothing, NoisyCorrectionFollowsTheSmoothTruthAndItsSigmaShrinks) {
  constexpr double kSigma = 1e-3;  // ten times the correction itself
  Case c = make_case(kSigma, smooth_q, 7);
  const double before = rms_error(c);
  smooth(c);
  const double after = rms_error(c);
  EXPECT_NEAR(before, kSigma * std::sqrt(2.0), 0.2 * kSigma);
  EXPECT_LT(after, 0.3 * before);
  // Each point's sigma is the raw ratio's plus what is left of the correction's: never above
  // the unsmoothed sqrt(2) sigma, and well under it where the band holds many independent
  // windows (at the bottom, a few seconds long and one-sided at the band's end, it holds few).
  // (The rule stops widening by chance now and then: 5 % of points may keep more.)
  int above = 0, counted = 0;
  for (const auto& p : c.points) {
    EXPECT_GE(p.mag_sigma_db, kDb * kSigma * 0.999);
    EXPECT_LE(p.mag_sigma_db, kDb * kSigma * std::sqrt(2.0) * 1.001);
    if (p.f_hz < 3.0) continue;
    ++counted;
    if (p.mag_sigma_db > kDb * kSigma * 1.25) ++above;
  }
  EXPECT_LE(above, counted / 20);
}

TEST(EnvelopeSmoothing, NegligibleNoiseLeavesAVaryingCorrectionAlone) {
  Case c = make_case(1e-9, sharp_q, 8);
  const Case before = c;
  smooth(c);
  double largest_change = 0.0;
  for (std::size_t i = 0; i < c.points.size(); ++i)
    largest_change = std::max(largest_change, std::abs(c.points[i].ratio - before.points[i].ratio));
  // Not a smoothing of the resonance's correction: changes at the noise's own size at most.
  EXPECT_LT(largest_change, 2e-8);
  EXPECT_LT(rms_error(c), 3e-9);
}

TEST(EnvelopeSmoothing, NoisySharpCorrectionIsNotFlattened) {
  // Noise a tenth of the correction's peak: smoothing may help, but must keep the peak.
  Case c = make_case(2e-4, sharp_q, 9);
  smooth(c);
  double peak = 0.0;
  for (const auto& p : c.points) peak = std::max(peak, std::real(p.ratio / p.raw_ratio - 1.0));
  EXPECT_GT(peak, 0.8 * 2e-3);
}

TEST(EnvelopeSmoothing, PointsWithoutACorrectionsNoiseAreUntouched) {
  Case c = make_case(1e-3, smooth_q, 10);
  for (auto& p : c.points) p.noise.correction = {};
  const Case before = c;
  smooth(c);
  for (std::size_t i = 0; i < c.points.size(); ++i) {
    EXPECT_EQ(c.points[i].ratio, before.points[i].ratio);
    EXPECT_EQ(c.points[i].mag_sigma_db, before.points[i].mag_sigma_db);
  }
}

}  // namespace
