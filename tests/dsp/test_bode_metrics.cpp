#include "dsp/bode_metrics.h"

#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <numbers>

using namespace sweepbench::dsp;

namespace {
// A second-order low-pass with a 2 ms delay: an analytic curve to interpolate.
std::complex<double> LowPass(double f_hz) {
  const std::complex<double> s(0.0, 2 * std::numbers::pi * f_hz);
  const double wn = 2 * std::numbers::pi * 120.0, zeta = 0.5;
  return wn * wn / (s * s + 2 * zeta * wn * s + wn * wn) * std::exp(-s * 0.002);
}

std::vector<BodePoint> PointsOf(double f_lo, double f_hi, int n) {
  std::vector<BodePoint> pts;
  for (int i = 0; i < n; ++i) {
    BodePoint p;
    p.f_hz = f_lo * std::pow(f_hi / f_lo, double(i) / (n - 1));
    p.mag_db = 20 * std::log10(std::abs(LowPass(p.f_hz)));
    p.phase_deg = std::arg(LowPass(p.f_hz)) * 180 / std::numbers::pi;  // wrapped
    p.valid = true;
    pts.push_back(p);
  }
  return pts;
}
}  // namespace

TEST(BodeMetrics, BandwidthInterpolationOnAnAnalyticCurve) {
  const auto s = summarise_bode(PointsOf(1.0, 400.0, 400));
  const double lf = exact_low_frequency_gain_db(LowPass, s.low_frequency_hz);
  const auto bw = exact_bandwidth_hz(LowPass, lf, 1.0, 400.0);
  ASSERT_TRUE(bw && s.bandwidth_hz);
  EXPECT_NEAR(*s.bandwidth_hz / *bw - 1.0, 0.0, 1e-5);
  const auto phase = exact_unwrapped_phase_deg(LowPass, s.points.front().f_hz, std::vector<double>{*bw});
  EXPECT_NEAR(*s.phase_at_bandwidth_deg, phase[0], 1e-3);
  // Coarser grids still interpolate well with the local cubic.
  const auto coarse = summarise_bode(PointsOf(1.0, 400.0, 60));
  EXPECT_NEAR(*coarse.bandwidth_hz / *bw - 1.0, 0.0, 5e-4);
}

TEST(BodeMetrics, PhaseIsUnwrappedFromTheLowEnd) {
  const auto s = summarise_bode(PointsOf(1.0, 400.0, 400));
  // 2 ms delay + second order: beyond -180 deg at the top, continuously.
  EXPECT_LT(s.points.back().phase_deg, -180.0 - 90.0);
  for (std::size_t i = 1; i < s.points.size(); ++i)
    EXPECT_LT(std::abs(s.points[i].phase_deg - s.points[i - 1].phase_deg), 20.0);
  // The lowest point keeps its principal value (about 0 at the low end).
  EXPECT_NEAR(s.points.front().phase_deg, std::arg(LowPass(1.0)) * 180 / std::numbers::pi, 1e-9);
}

TEST(BodeMetrics, InterpolationAtRequestedFrequencies) {
  const auto s = summarise_bode(PointsOf(1.0, 400.0, 200));
  for (double f : {10.0, 77.7, 141.0}) {
    const auto gp = interpolate_bode(s.points, f);
    ASSERT_TRUE(gp);
    EXPECT_NEAR(gp->mag_db, 20 * std::log10(std::abs(LowPass(f))), 1e-4);
  }
  EXPECT_FALSE(interpolate_bode(s.points, 500.0));
}

TEST(BodeMetrics, NoBandwidthWhenNotReachedAndRejectedPointsKeptApart) {
  auto pts = PointsOf(1.0, 50.0, 100);
  pts[10].valid = false;
  pts[10].reason = "test";
  const auto s = summarise_bode(pts);
  EXPECT_FALSE(s.bandwidth_hz);
  EXPECT_EQ(s.rejected.size(), 1u);
  EXPECT_EQ(s.points.size(), 99u);
  EXPECT_FALSE(exact_bandwidth_hz(LowPass, 0.0, 1.0, 50.0));
}
