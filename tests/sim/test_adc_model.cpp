#include "sim/adc_model.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <vector>

namespace sweepbench::sim {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

TableMotion test_motion() {
  return TableMotion(dsp::SweepLaw::logarithmic(1.0, 180.0, 8.0, 1.0, 0.5),
                     {10.0, drivers::AmplitudeUnitCode::dps, 0.5, 0.0});
}

std::vector<ReferenceSample> run(ReferenceSensor& s, double t_end) {
  std::vector<ReferenceSample> out;
  s.advance_to(t_end, [&](const ReferenceSample& r) { out.push_back(r); });
  return out;
}

TEST(AdcSpec, ConvertsLikeIio) {
  AdcSpec a;  // 16 bit, +-10 V
  EXPECT_DOUBLE_EQ(a.lsb_v(), 20.0 / 65536.0);
  EXPECT_DOUBLE_EQ(a.scale_mv_per_lsb(), 20000.0 / 65536.0);
  EXPECT_EQ(a.raw_min(), -32768);
  EXPECT_EQ(a.raw_max(), 32767);
  EXPECT_EQ(a.volts_to_raw(0.0), 0);
  EXPECT_EQ(a.volts_to_raw(a.lsb_v() * 0.49), 0);
  EXPECT_EQ(a.volts_to_raw(a.lsb_v() * 0.51), 1);
  EXPECT_EQ(a.volts_to_raw(-a.lsb_v() * 1234.2), -1234);
  EXPECT_EQ(a.volts_to_raw(10.5), 32767);  // saturates
  EXPECT_EQ(a.volts_to_raw(-10.5), -32768);
  a.gain_deg_per_v = 0.2;
  a.offset_v = 0.05;
  EXPECT_NEAR(a.raw_to_deg(1000), (1000 * a.scale_mv_per_lsb() / 1000.0 - 0.05) * 0.2, 1e-15);
}

TEST(ReferenceSensor, RateReferenceIsTheDelayedTableRateOnItsOwnClock) {
  const TableMotion m = test_motion();
  ReferenceSpec spec;
  spec.rate_hz = 2000.0;
  spec.clock = {0.00031, -40.0};
  spec.delay_s = 0.0007;
  ReferenceSensor ref(spec, m, 1);
  const auto out = run(ref, m.end_s());
  ASSERT_GT(out.size(), 18000u);
  const double th = 0.0005 * (1.0 - 40e-6);
  EXPECT_GE(out.front().host_time_s, 0.0);
  EXPECT_LT(out.front().host_time_s, th);
  for (const auto& s : out) {
    EXPECT_NEAR(s.host_time_s, 0.00031 + static_cast<double>(s.index) * th, 1e-12);
    EXPECT_EQ(s.value, m.rate_dps(s.host_time_s - 0.0007));
    EXPECT_FALSE(s.has_raw);
  }
  const double f = 100.0;
  EXPECT_NEAR(std::arg(ref.truth_rate_response(f)), std::remainder(-kTwoPi * f * 0.0007, kTwoPi),
              1e-12);
}

TEST(ReferenceSensor, RateNoiseHasTheGivenRms) {
  const TableMotion m = test_motion();
  ReferenceSpec spec;
  spec.noise_rms = 2e-4;
  ReferenceSensor noisy(spec, m, 5);
  double s2 = 0;
  const auto out = run(noisy, m.end_s());
  for (const auto& s : out) s2 += std::pow(s.value - m.rate_dps(s.host_time_s), 2);
  EXPECT_NEAR(std::sqrt(s2 / static_cast<double>(out.size())), 2e-4, 2e-4 * 0.03);
}

TEST(ReferenceSensor, AngleThroughTheAdcIsWithinHalfAnLsb) {
  const TableMotion m = test_motion();
  ReferenceSpec spec;
  spec.quantity = ReferenceQuantity::angle;
  spec.rate_hz = 1000.0;
  spec.delay_s = 0.0013;
  AdcSpec adc;
  adc.gain_deg_per_v = 0.2;  // 10/(2 pi) deg at 1 Hz -> 7.96 V of +-10 V
  adc.offset_v = 0.01;
  spec.adc = adc;
  ReferenceSensor ref(spec, m, 1);
  const double half_lsb_deg = 0.5 * adc.lsb_v() * 0.2;
  int codes_used_high = 0;
  for (const auto& s : run(ref, m.end_s())) {
    ASSERT_TRUE(s.has_raw);
    EXPECT_LE(std::abs(s.value - m.angle_deg(s.host_time_s - 0.0013)), half_lsb_deg * (1 + 1e-9));
    EXPECT_EQ(s.value, adc.raw_to_deg(s.raw));
    codes_used_high += std::abs(s.raw) > 25000;
  }
  EXPECT_GT(codes_used_high, 0);  // the 1 Hz angle fills most of the range
}

TEST(ReferenceSensor, RejectsAnAdcOnARateReferenceAndBadValues) {
  ReferenceSpec spec;
  spec.adc = AdcSpec{};
  EXPECT_THROW(ReferenceSensor(spec, test_motion(), 1), std::invalid_argument);
  spec = ReferenceSpec{};
  spec.rate_hz = -1.0;
  EXPECT_THROW(ReferenceSensor(spec, test_motion(), 1), std::invalid_argument);
  spec = ReferenceSpec{};
  spec.quantity = ReferenceQuantity::angle;
  spec.adc = AdcSpec{};
  spec.adc->bits = 40;
  EXPECT_THROW(ReferenceSensor(spec, test_motion(), 1), std::invalid_argument);
}

}  // namespace
}  // namespace sweepbench::sim
