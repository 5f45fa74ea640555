#include "dsp/sweep_law.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <stdexcept>

using sweepbench::dsp::SweepKind;
using sweepbench::dsp::SweepLaw;

namespace {

// d(phi)/dt must be 2*pi*f(t): checked by a central difference.
void ExpectPhaseDerivativeIsFrequency(const SweepLaw& law) {
  const double h = 1e-5;
  for (double t = 0.01; t < law.total_duration_s() - 0.01; t += law.total_duration_s() / 97.0) {
    const double dphi = (law.phase_rad(t + h) - law.phase_rad(t - h)) / (2 * h);
    EXPECT_NEAR(dphi / (2 * std::numbers::pi), law.frequency_hz(t), 2e-6 * law.frequency_hz(t) + 1e-6)
        << "t=" << t;
  }
}

}  // namespace

TEST(SweepLaw, LogarithmicMatchesThePapersFormulas) {
  const auto law = SweepLaw::logarithmic(1.0, 180.0, 240.0);
  const double lambda = std::log2(180.0) / 240.0;
  for (double t : {0.0, 1.0, 37.5, 120.0, 239.0, 240.0}) {
    EXPECT_NEAR(law.frequency_hz(t), std::exp2(lambda * t), 1e-9 * std::exp2(lambda * t));
    const double phi = 2 * std::numbers::pi * (std::exp2(lambda * t) - 1.0) / (lambda * std::numbers::ln2);
    EXPECT_NEAR(law.phase_rad(t), phi, 1e-9 * std::max(1.0, phi));
  }
  EXPECT_DOUBLE_EQ(law.f_min_hz(), 1.0);
  EXPECT_DOUBLE_EQ(law.f_max_hz(), 180.0);
}

TEST(SweepLaw, PhaseDerivativeIsFrequencyForEveryKind) {
  ExpectPhaseDerivativeIsFrequency(SweepLaw::logarithmic(1.0, 180.0, 20.0, 2.0, 1.0));
  ExpectPhaseDerivativeIsFrequency(SweepLaw::linear(5.0, 180.0, 20.0, 1.0, 1.0));
  ExpectPhaseDerivativeIsFrequency(SweepLaw({{SweepKind::logarithmic, 1.0, 10.0, 5.0},
                                             {SweepKind::linear, 10.0, 100.0, 10.0},
                                             {SweepKind::logarithmic, 100.0, 180.0, 3.0}},
                                            0.5, 0.5));
}

TEST(SweepLaw, TimeAtFrequencyInvertsFrequency) {
  const SweepLaw law({{SweepKind::logarithmic, 1.0, 10.0, 5.0}, {SweepKind::linear, 10.0, 100.0, 10.0}},
                     2.0, 1.0);
  for (double f : {1.5, 9.99, 10.0, 55.0, 99.0}) {
    const double t = law.time_at_frequency_s(f);
    EXPECT_NEAR(law.frequency_hz(t), f, 1e-9 * f);
    EXPECT_GE(t, law.sweep_start_s());
  }
  EXPECT_THROW(law.time_at_frequency_s(150.0), std::out_of_range);
}

TEST(SweepLaw, DwellsHoldTheEndFrequenciesAndPhaseIsContinuous) {
  const auto law = SweepLaw::logarithmic(2.0, 50.0, 10.0, 3.0, 4.0);
  EXPECT_DOUBLE_EQ(law.frequency_hz(1.0), 2.0);
  EXPECT_DOUBLE_EQ(law.frequency_hz(15.0), 50.0);
  EXPECT_DOUBLE_EQ(law.frequency_rate_hz_per_s(1.0), 0.0);
  EXPECT_DOUBLE_EQ(law.total_duration_s(), 17.0);
  for (double t : {law.sweep_start_s(), law.sweep_end_s()}) {
    EXPECT_NEAR(law.phase_rad(t - 1e-9), law.phase_rad(t + 1e-9), 1e-6);
  }
  EXPECT_DOUBLE_EQ(law.phase_rad(0.0), 0.0);
}

TEST(SweepLaw, RejectsBadParametersNamingThem) {
  try {
    SweepLaw::logarithmic(-1.0, 10.0, 5.0);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("f_start_hz"), std::string::npos);
  }
  EXPECT_THROW(SweepLaw::logarithmic(1.0, 10.0, 0.0), std::invalid_argument);
  EXPECT_THROW(SweepLaw::logarithmic(1.0, 10.0, 5.0, -1.0), std::invalid_argument);
  EXPECT_THROW(SweepLaw({{SweepKind::linear, 1, 10, 1}, {SweepKind::linear, 11, 20, 1}}),
               std::invalid_argument);
  EXPECT_THROW(SweepLaw(std::vector<sweepbench::dsp::SweepSegment>{}), std::invalid_argument);
}
