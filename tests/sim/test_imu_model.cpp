#include "sim/imu_model.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <vector>

#include "sim/table_model.h"

namespace sweepbench::sim {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

AnalyticSignal tone(double f_hz, double amplitude = 10.0, double p0 = 0.4) {
  return {[=](double t) { return t < 0.0 ? 0.0 : amplitude * std::cos(kTwoPi * f_hz * t + p0); },
          {0.0},
          0.0};
}

std::vector<ImuOutputSample> run(ImuSimulator& imu, double t_end_s) {
  std::vector<ImuOutputSample> out;
  imu.advance_to(t_end_s, [&](const ImuOutputSample& s) { out.push_back(s); });
  return out;
}

// Worst |output - Re{truth * input phasor at the stamp}| / |truth * A| after settle_s.
double chain_error(const ImuSpec& spec, double f_hz, double settle_s, double end_s) {
  const double a = 10.0;
  const double p0 = 0.4;
  ImuSimulator imu(spec, tone(f_hz, a, p0), 1);
  const std::complex<double> h = imu.truth_response(f_hz);
  double worst = 0.0;
  for (const auto& s : run(imu, end_s)) {
    if (s.host_time_s < settle_s) continue;
    const double expect = std::real(a * h * std::polar(1.0, kTwoPi * f_hz * s.host_time_s + p0));
    worst = std::max(worst, std::abs(s.rate_dps[0] - expect) / (a * std::abs(h)));
  }
  return worst;
}

TEST(ImuSimulator, WholeChainToneMatchesTruthResponse) {
  ImuSpec paper;  // defaults: "paper" model, 2000 Hz internal, average 5, decimation 5
  ImuSpec mems;
  mems.model = ContinuousModel::preset("mems");
  mems.internal_rate_hz = 4000.0;
  mems.average = 4;
  mems.decimation = 4;
  ImuSpec drifting = paper;  // truth is per unit host time: drift changes the average's spacing
  drifting.clock = {0.123e-3, 80.0};
  drifting.average = 7;
  drifting.decimation = 3;
  ImuSpec inverted = paper;
  inverted.axis_sign = -1.0;
  inverted.scale_factor = 1.002;
  for (const ImuSpec* spec : {&paper, &mems, &drifting, &inverted}) {
    for (double frac : {0.001, 0.02, 0.07, 0.15, 0.3, 0.45}) {
      const double f = frac * spec->internal_rate_hz;
      EXPECT_LT(chain_error(*spec, f, 1.0, 1.5), 1e-7) << spec->model.name() << " f=" << f;
    }
  }
}

TEST(ImuSimulator, TruthIsModelTimesAverageWithTheWindowDelay) {
  ImuSpec spec;
  spec.average = 5;
  const ImuSimulator imu(spec, tone(1.0), 1);
  const double f = 150.0;
  const double ts = 1.0 / 2000.0;
  std::complex<double> avg = 0.0;
  for (int i = 0; i < 5; ++i) avg += std::polar(0.2, -kTwoPi * f * i * ts);
  EXPECT_LT(std::abs(imu.truth_response(f) - spec.model.response(f) * avg), 1e-15);
  // The window's delay is (N-1)/2 samples: 1 ms at 2 kHz, N = 5.
  EXPECT_DOUBLE_EQ(imu.chain().linear_phase_delay_s(), 2.0 * ts);
  const std::complex<double> r = imu.chain().residual_response(f) *
                                 std::polar(1.0, -kTwoPi * f * imu.chain().linear_phase_delay_s());
  EXPECT_LT(std::abs(r - imu.truth_response(f)), 1e-14);
  // Relative to stamping at the window centre, the newest-sample stamp adds 1 ms of delay:
  // 54 deg at 150 Hz.
  EXPECT_NEAR(std::arg(imu.truth_response(f) / (spec.model.response(f) * std::abs(avg))) * 180.0 /
                  std::numbers::pi,
              -54.0, 1e-9);
}

TEST(ImuSimulator, IdealModelOutputIsTheMeanOfTheNNewestSamples) {
  ImuSpec spec;
  spec.model = ContinuousModel::preset("ideal");
  spec.average = 3;
  spec.decimation = 2;
  const double f = 97.0;
  ImuSimulator imu(spec, tone(f, 1.0, 0.0), 1);
  const double ts = 1.0 / 2000.0;
  for (const auto& s : run(imu, 0.2)) {
    double mean = 0.0;
    for (int i = 0; i < 3; ++i) {
      const double t = s.host_time_s - i * ts;
      mean += t < 0.0 ? 0.0 : std::cos(kTwoPi * f * t) / 3.0;
    }
    EXPECT_NEAR(s.rate_dps[0], mean, 1e-14) << s.host_time_s;
  }
}

TEST(ImuSimulator, StampsFollowTheImuClockAndCountersWrap) {
  ImuSpec spec;
  spec.model = ContinuousModel::preset("ideal");
  spec.internal_rate_hz = 100000.0;
  spec.average = 2;
  spec.decimation = 1;
  spec.clock = {-0.0031, 25.0};
  ImuSimulator imu(spec, tone(10.0), 1);
  const auto out = run(imu, 0.7);
  ASSERT_GT(out.size(), 65536u);
  const double th = 1e-5 * (1.0 + 25e-6);
  EXPECT_GE(out.front().host_time_s, 0.0);
  EXPECT_LT(out.front().host_time_s, th);
  int wraps = 0;
  for (std::size_t i = 0; i < out.size(); ++i) {
    const auto& s = out[i];
    EXPECT_NEAR(s.host_time_s, -0.0031 + static_cast<double>(s.index) * th, 1e-13);
    EXPECT_NEAR(s.device_time_s, static_cast<double>(s.index) * 1e-5, 1e-13);
    EXPECT_EQ(s.counter, static_cast<std::uint16_t>(s.index & 0xFFFF));
    if (i > 0) {
      EXPECT_EQ(s.index, out[i - 1].index + 1);
      EXPECT_EQ(static_cast<std::uint16_t>(out[i - 1].counter + 1), s.counter);
      wraps += s.counter == 0;
    }
  }
  EXPECT_GE(wraps, 1);
  EXPECT_LE(out.back().host_time_s, 0.7);
}

TEST(ImuSimulator, DecimationPicksEveryMthInternalSample) {
  ImuSpec spec;  // M = 5, 2 kHz: 400 Hz output, stamps on k = 0 mod 5
  spec.clock.offset_s = 0.0002;
  ImuSimulator imu(spec, tone(3.0), 1);
  const auto out = run(imu, 1.0);
  ASSERT_GT(out.size(), 390u);
  for (std::size_t i = 1; i < out.size(); ++i)
    EXPECT_NEAR(out[i].host_time_s - out[i - 1].host_time_s, 0.0025, 1e-12);
  EXPECT_NEAR(std::remainder(out[0].host_time_s - 0.0002, 0.0025), 0.0, 1e-12);
  EXPECT_DOUBLE_EQ(imu.output_rate_nominal_hz(), 400.0);
}

TEST(ImuSimulator, StreamingInPiecesEqualsOneCall) {
  ImuSpec spec;
  spec.noise = {1e-4, 1e-5, 1e-6};
  spec.cross_axis_noise = {2e-4, 0.0, 0.0};
  spec.cross_coupling = 0.01;
  spec.quantisation_dps = 1e-6;
  ImuSimulator whole(spec, tone(17.0), 99);
  ImuSimulator pieces(spec, tone(17.0), 99);
  const auto a = run(whole, 2.0);
  std::vector<ImuOutputSample> b;
  for (double t = 0.0; t <= 2.0; t += 0.0137)
    pieces.advance_to(t, [&](const ImuOutputSample& s) { b.push_back(s); });
  pieces.advance_to(2.0, [&](const ImuOutputSample& s) { b.push_back(s); });
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].host_time_s, b[i].host_time_s);
    for (int ax = 0; ax < 3; ++ax) EXPECT_EQ(a[i].rate_dps[ax], b[i].rate_dps[ax]);
  }
}

TEST(ImuSimulator, CrossAxesSeeTheCouplingAndTheirOwnNoise) {
  ImuSpec spec;
  spec.cross_coupling = 0.003;
  spec.axis_sign = -1.0;
  ImuSimulator clean(spec, tone(40.0), 1);
  for (const auto& s : run(clean, 0.5)) {
    EXPECT_NEAR(s.rate_dps[1], s.rate_dps[0] * (0.003 / -1.0), 1e-15);
    EXPECT_NEAR(s.rate_dps[2], s.rate_dps[0] * (0.003 / -1.0), 1e-15);
  }
  spec.cross_coupling = 0.0;
  spec.sensitive_axis = 2;
  spec.cross_axis_noise = {1e-3, 0.0, 0.0};
  ImuSimulator noisy(spec, tone(40.0), 1);
  double s2x = 0, s2y = 0, cross = 0;
  const auto out = run(noisy, 5.0);
  for (const auto& s : out) {
    s2x += s.rate_dps[0] * s.rate_dps[0];
    s2y += s.rate_dps[1] * s.rate_dps[1];
    cross += s.rate_dps[0] * s.rate_dps[1];
  }
  const double n = static_cast<double>(out.size());
  // Average of 5 independent samples, decimation 5 (non-overlapping): rms / sqrt(5).
  EXPECT_NEAR(std::sqrt(s2x / n), 1e-3 / std::sqrt(5.0), 1e-3 / std::sqrt(5.0) * 0.05);
  EXPECT_NEAR(std::sqrt(s2y / n), 1e-3 / std::sqrt(5.0), 1e-3 / std::sqrt(5.0) * 0.05);
  EXPECT_LT(std::abs(cross / n) / (s2x / n), 0.1);  // independent realisations
}

TEST(ImuSimulator, QuantisesTheOutputToItsLsb) {
  ImuSpec spec;
  spec.quantisation_dps = 1e-3;
  spec.noise = {1e-4, 0.0, 0.0};
  ImuSimulator imu(spec, tone(5.0), 1);
  for (const auto& s : run(imu, 0.3)) {
    const double q = s.rate_dps[0] / 1e-3;
    EXPECT_NEAR(q, std::nearbyint(q), 1e-6);
  }
}

TEST(ImuSimulator, RejectsBadSpecs) {
  ImuSpec spec;
  spec.average = 0;
  EXPECT_THROW(ImuSimulator(spec, tone(1.0), 1), std::invalid_argument);
  spec = ImuSpec{};
  spec.axis_sign = 0.5;
  EXPECT_THROW(ImuSimulator(spec, tone(1.0), 1), std::invalid_argument);
  spec = ImuSpec{};
  spec.internal_rate_hz = 0.0;
  EXPECT_THROW(ImuSimulator(spec, tone(1.0), 1), std::invalid_argument);
}

TEST(ImuSimulator, DrivenByTheTableTheSweepIsExactToo) {
  // A constant-frequency table motion (with servo lag and ramps): after the ramp the IMU output
  // is the truth times the table's actual rate phasor.
  const double f = 123.0;
  const TableMotion m(dsp::SweepLaw::logarithmic(f, f, 3.0),
                      {10.0, drivers::AmplitudeUnitCode::dps, 0.5, 200.0});
  ImuSpec spec;
  ImuSimulator imu(spec, m.rate_signal(), 1);
  const std::complex<double> h = imu.truth_response(f) * m.servo_response(f);
  for (const auto& s : run(imu, 2.4)) {
    if (s.host_time_s < 1.0) continue;
    // rate = A g sin(2 pi f t + theta) = Re{A G e^{j(2 pi f t - pi/2)}}
    const double expect =
        std::real(10.0 * h * std::polar(1.0, kTwoPi * f * s.host_time_s - std::numbers::pi / 2));
    EXPECT_NEAR(s.rate_dps[0], expect, 1e-7 * 10.0);
  }
}

}  // namespace
}  // namespace sweepbench::sim
