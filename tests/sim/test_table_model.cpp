#include "sim/table_model.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

namespace sweepbench::sim {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;
using dsp::SweepKind;
using dsp::SweepLaw;

// Fourth-order central difference of the angle.
double numeric_rate(const TableMotion& m, double t, double h) {
  return (m.angle_deg(t - 2 * h) - 8 * m.angle_deg(t - h) + 8 * m.angle_deg(t + h) -
          m.angle_deg(t + 2 * h)) /
         (12 * h);
}

bool near_breakpoint(const TableMotion& m, double t, double margin) {
  for (double b : m.breakpoints_s())
    if (std::abs(t - b) < margin) return true;
  return false;
}

// Worst |rate - d angle/dt| over random instants, relative to the peak rate.
double worst_derivative_error(const TableMotion& m, double peak_rate_dps) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> pick(0.0, m.end_s());
  double worst = 0.0;
  for (int i = 0; i < 4000; ++i) {
    const double t = pick(rng);
    const double h = 1e-5;
    if (near_breakpoint(m, t, 3 * h)) continue;
    worst = std::max(worst, std::abs(m.rate_dps(t) - numeric_rate(m, t, h)) / peak_rate_dps);
  }
  // Also just inside the ramps and around the dwell/sweep transition, where the envelope and
  // phase-law derivative terms are largest.
  for (double t : {0.01, 0.3, 0.99, 1.01, 2.0001, 2.01, 3.5, m.end_s() - 0.5, m.end_s() - 0.01}) {
    worst = std::max(worst, std::abs(m.rate_dps(t) - numeric_rate(m, t, 1e-5)) / peak_rate_dps);
  }
  return worst;
}

TEST(TableMotion, RateIsTheExactDerivativeOfAngleInDegPerSecondUnit) {
  // Segmented sweep (log then linear) with pre/post-roll, ramp and servo lag: every term of the
  // derivative (envelope, amplitude 1/f, servo gain and phase, f') is exercised.
  const SweepLaw law(
      {{SweepKind::logarithmic, 1.0, 40.0, 20.0}, {SweepKind::linear, 40.0, 180.0, 10.0}}, 2.0,
      1.0);
  const TableMotion m(law, {10.0, drivers::AmplitudeUnitCode::dps, 1.0, 150.0});
  EXPECT_LT(worst_derivative_error(m, 10.0), 1e-8);
}

TEST(TableMotion, RateIsTheExactDerivativeOfAngleInDegUnit) {
  const SweepLaw law = SweepLaw::logarithmic(1.0, 180.0, 30.0, 2.0, 1.0);
  const TableMotion m(law, {0.05, drivers::AmplitudeUnitCode::deg, 1.0, 300.0});
  EXPECT_LT(worst_derivative_error(m, 0.05 * kTwoPi * 180.0), 1e-8);
}

TEST(TableMotion, ToneHasTheCommandedAmplitudeTimesTheServoResponse) {
  // A constant-frequency "sweep" after the ramp: rate = A g sin(phi + theta) exactly.
  const double f = 37.0;
  const double fb = 100.0;
  const TableMotion m(SweepLaw::logarithmic(f, f, 5.0),
                      {10.0, drivers::AmplitudeUnitCode::dps, 0.5, fb});
  const std::complex<double> g = m.servo_response(f);
  EXPECT_NEAR(std::abs(g), 1.0 / std::sqrt(1.0 + (f / fb) * (f / fb)), 1e-15);
  for (double t = 1.0; t < 4.0; t += 0.0123) {
    const double psi = kTwoPi * f * t + std::arg(g);
    EXPECT_NEAR(m.rate_dps(t), 10.0 * std::abs(g) * std::sin(psi), 1e-11);
    EXPECT_NEAR(m.angle_deg(t), -10.0 * std::abs(g) / (kTwoPi * f) * std::cos(psi), 1e-13);
  }
  const TableMotion d(SweepLaw::logarithmic(f, f, 5.0),
                      {2.0, drivers::AmplitudeUnitCode::deg, 0.5, 0.0});
  for (double t = 1.0; t < 4.0; t += 0.0123) {
    EXPECT_NEAR(d.angle_deg(t), 2.0 * std::sin(kTwoPi * f * t), 1e-12);
    EXPECT_NEAR(d.rate_dps(t), 2.0 * kTwoPi * f * std::cos(kTwoPi * f * t), 1e-9);
  }
}

TEST(TableMotion, AtRestOutsideTheMotionAndContinuousAtItsEnds) {
  const TableMotion m(SweepLaw::logarithmic(1.0, 180.0, 10.0, 1.0, 1.0),
                      {10.0, drivers::AmplitudeUnitCode::dps, 0.5, 0.0});
  EXPECT_EQ(m.end_s(), 12.0);
  for (double t : {-1.0, -1e-9, 0.0, 12.0, 12.5, 100.0}) {
    EXPECT_EQ(m.angle_deg(t), 0.0);
    EXPECT_EQ(m.rate_dps(t), 0.0);
  }
  EXPECT_NEAR(m.angle_deg(1e-6), 0.0, 1e-9);
  EXPECT_NEAR(m.rate_dps(1e-6), 0.0, 1e-4);
  EXPECT_NEAR(m.angle_deg(12.0 - 1e-6), 0.0, 1e-9);
  EXPECT_DOUBLE_EQ(m.envelope(6.0), 1.0);
  EXPECT_DOUBLE_EQ(m.envelope(0.25), 0.5);
}

TEST(TableMotion, NominalPeaksAndValidation) {
  const SweepLaw law = SweepLaw::logarithmic(1.0, 180.0, 10.0, 1.0, 1.0);
  const drivers::SweepPeaks p =
      TableMotion(law, {10.0, drivers::AmplitudeUnitCode::dps, 0.5, 0.0}).nominal_peaks();
  EXPECT_NEAR(p.angle_deg, 10.0 / kTwoPi, 1e-12);
  EXPECT_NEAR(p.accel_dps2, 10.0 * kTwoPi * 180.0, 1e-9);
  EXPECT_EQ(p.rate_dps, 10.0);
  EXPECT_EQ(p.f_max_hz, 180.0);
  EXPECT_THROW(TableMotion(law, {0.0, drivers::AmplitudeUnitCode::dps, 0.5, 0.0}),
               std::invalid_argument);
  EXPECT_THROW(TableMotion(law, {1.0, drivers::AmplitudeUnitCode::dps, 0.0, 0.0}),
               std::invalid_argument);
  EXPECT_THROW(TableMotion(law, {1.0, drivers::AmplitudeUnitCode::dps, 7.0, 0.0}),
               std::invalid_argument);
  EXPECT_THROW(TableMotion(law, {1.0, drivers::AmplitudeUnitCode::dps, 0.5, -1.0}),
               std::invalid_argument);
}

}  // namespace
}  // namespace sweepbench::sim
