#include "sim/channel_model.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

namespace sweepbench::sim {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

double mag_db(std::complex<double> h) {
  return 20.0 * std::log10(std::abs(h));
}

TEST(ContinuousModel, PaperPresetReproducesTheTheoryColumnOfTable1) {
  const ContinuousModel m = ContinuousModel::preset("paper");
  const double f[] = {1.1, 10.5, 29.7, 51.7, 73.1, 103.4, 127.3, 136.4, 146.2, 167.9};
  const double theory_db[] = {0.0002,  -0.0093, -0.0771, -0.2414, -0.5082,
                              -1.1567, -2.0937, -2.6409, -3.4225, -6.5091};
  for (int i = 0; i < 10; ++i) EXPECT_NEAR(mag_db(m.response(f[i])), theory_db[i], 0.003) << f[i];
  // PAPER.md: -3 dB at 141.31 Hz with -41.28 deg.
  EXPECT_NEAR(mag_db(m.response(141.31)), -3.0, 0.002);
  EXPECT_NEAR(std::arg(m.response(141.31)) * 180.0 / std::numbers::pi, -41.28, 0.01);
  EXPECT_EQ(m.state_space().order(), 3);
}

TEST(ContinuousModel, PresetsHaveTheDocumentedShapes) {
  EXPECT_EQ(ContinuousModel::preset("ideal").response(123.0), std::complex<double>(1.0, 0.0));
  const auto mems = ContinuousModel::preset("mems");
  EXPECT_DOUBLE_EQ(mems.delay_s(), 1.0e-3);
  // Second order at its natural frequency: |H| = 1/(2 zeta), phase -90 deg minus the delay.
  EXPECT_NEAR(std::abs(mems.response(300.0)), 1.0 / 1.2, 1e-12);
  EXPECT_NEAR(std::arg(mems.rational_response(300.0)), -std::numbers::pi / 2, 1e-12);
  EXPECT_NEAR(std::arg(mems.response(300.0) / mems.rational_response(300.0)),
              std::remainder(-kTwoPi * 300.0 * 1e-3, kTwoPi), 1e-12);
  const auto wide = ContinuousModel::preset("wideband");
  EXPECT_NEAR(mag_db(wide.response(180.0)), 0.0016, 0.0002);
  EXPECT_NEAR(std::arg(wide.response(180.0)) * 180.0 / std::numbers::pi, -9.67, 0.01);
  const auto iso = ContinuousModel::preset("isolator");
  const auto paper = ContinuousModel::preset("paper");
  EXPECT_NEAR(mag_db(iso.response(60.0)) - mag_db(paper.response(60.0)),
              20 * std::log10(std::sqrt(2.0)), 1e-9);
  EXPECT_GT(mag_db(iso.response(60.0)), 2.5);
  EXPECT_LT(mag_db(iso.response(60.0)), 3.0);
  EXPECT_NEAR(mag_db(iso.response(5.0)) - mag_db(paper.response(5.0)), 0.0, 0.02);
  EXPECT_THROW(ContinuousModel::preset("nope"), std::invalid_argument);
}

TEST(ContinuousModel, RawPolynomialsEqualTheSameSections) {
  // (1 + s/w1) / (s^2/w2^2 + 2 z s/w2 + 1) written as polynomials in s.
  const double w1 = kTwoPi * 80.0;
  const double w2 = kTwoPi * 150.0;
  const double z = 0.3;
  const ContinuousModel sec(2.0, {ModelSection::first(80.0)}, {ModelSection::second(150.0, z)});
  const ContinuousModel raw(2.0, {}, {}, {1.0 / w1, 1.0}, {1.0 / (w2 * w2), 2.0 * z / w2, 1.0});
  for (double f : {0.5, 10.0, 77.0, 150.0, 400.0}) {
    EXPECT_LT(std::abs(sec.response(f) - raw.response(f)), 1e-12 * std::abs(sec.response(f)));
  }
}

TEST(ContinuousModel, RejectsImproperUnstableAndMalformedModels) {
  using S = ModelSection;
  EXPECT_THROW(ContinuousModel(1.0, {S::second(10.0, 0.5)}, {S::first(10.0)}),
               std::invalid_argument);
  EXPECT_THROW(ContinuousModel(1.0, {}, {S::second(10.0, 0.0)}), std::invalid_argument);
  EXPECT_THROW(ContinuousModel(1.0, {}, {S::first(-10.0)}), std::invalid_argument);
  EXPECT_THROW(ContinuousModel(1.0, {}, {}, {}, {1.0, -1.0}), std::invalid_argument);  // s - 1
  EXPECT_THROW(ContinuousModel(0.0, {}, {}), std::invalid_argument);
  EXPECT_THROW(ContinuousModel(1.0, {}, {}, {}, {}, -1e-3), std::invalid_argument);
  try {
    ContinuousModel(1.0, {}, {S::second(10.0, 0.5), S::second(20.0, -0.1)});
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("denominator[1].zeta"), std::string::npos) << e.what();
  }
  // A right-half-plane zero is allowed (non-minimum phase but stable).
  EXPECT_NO_THROW(ContinuousModel(1.0, {S::first(-50.0)}, {S::second(100.0, 0.5)}));
  // Numerator factors that only fit when denominator blocks are merged.
  EXPECT_NO_THROW(ContinuousModel(1.0, {S::second(30.0, 0.2), S::second(40.0, 0.1)},
                                  {S::first(20.0), S::second(50.0, 0.5), S::first(70.0)}));
}

TEST(GaussLegendre, IntegratesPolynomialsOfDegree2nMinus1Exactly) {
  for (int n = 1; n <= 12; ++n) {
    std::vector<double> x;
    std::vector<double> w;
    gauss_legendre(n, x, w);
    for (int p = 0; p <= 2 * n - 1; ++p) {
      double sum = 0.0;
      for (int i = 0; i < n; ++i) sum += w[i] * std::pow(x[i], p);
      const double exact = p % 2 ? 0.0 : 2.0 / (p + 1);
      EXPECT_NEAR(sum, exact, 1e-14) << "n=" << n << " p=" << p;
    }
  }
}

// Simulates a tone switched on at t = 0 until the transient has died, then checks every sample
// against the steady state Re{H(f) exp(j(2 pi f t + p0))}, relative to |H|.
double steady_state_error(const ContinuousModel& m, double fs_hz, double f_hz, double settle_s) {
  const double p0 = 0.3;
  AnalyticSignal tone{
      [=](double t) { return t < 0.0 ? 0.0 : std::cos(kTwoPi * f_hz * t + p0); }, {0.0}, 0.0};
  SampledSystem sys(m, 1.0 / fs_hz, tone);
  const std::complex<double> h = m.response(f_hz);
  double worst = 0.0;
  const auto n_settle = static_cast<long>(settle_s * fs_hz);
  const auto n_total = n_settle + static_cast<long>(0.25 * fs_hz);
  for (long k = -5; k < n_total; ++k) {
    const double t = static_cast<double>(k) / fs_hz;
    const double y = sys.step(t);
    if (k < n_settle) continue;
    const double expect = std::real(h * std::polar(1.0, kTwoPi * f_hz * t + p0));
    worst = std::max(worst, std::abs(y - expect) / std::abs(h));
  }
  return worst;
}

TEST(SampledSystem, SteadyStateToneMatchesResponseToBetterThan1e7) {
  struct Case {
    const char* preset;
    double fs_hz;
  };
  for (const Case c : {Case{"paper", 2000.0}, Case{"mems", 4000.0}, Case{"wideband", 2000.0},
                       Case{"isolator", 2000.0}, Case{"ideal", 2000.0}}) {
    const ContinuousModel m = ContinuousModel::preset(c.preset);
    for (double frac : {0.0007, 0.01, 0.05, 0.1, 0.2, 0.3, 0.4, 0.45}) {
      const double f = frac * c.fs_hz;
      const double err = steady_state_error(m, c.fs_hz, f, 2.0);
      if (getenv("SIM_VERBOSE")) printf("%s f=%g err=%.3g\n", c.preset, f, err);
      EXPECT_LT(err, 1e-7) << c.preset << " f=" << f;
    }
  }
}

TEST(SampledSystem, TooFewQuadratureNodesIsMeasurablyWrong) {
  // The check above can fail: forcing a 1-node (midpoint) rule breaks it.
  const ContinuousModel m = ContinuousModel::preset("paper");
  const double f = 800.0;
  AnalyticSignal tone{
      [=](double t) { return t < 0.0 ? 0.0 : std::cos(kTwoPi * f * t); }, {0.0}, 0.0};
  SampledSystem sys(m, 1.0 / 2000.0, tone, 1);
  const std::complex<double> h = m.response(f);
  double worst = 0.0;
  for (long k = 0; k < 2000; ++k) {
    const double t = static_cast<double>(k) / 2000.0;
    const double y = sys.step(t);
    if (k > 1000)
      worst = std::max(worst, std::abs(y - std::real(h * std::polar(1.0, kTwoPi * f * t))));
  }
  EXPECT_GT(worst / std::abs(h), 1e-3);
}

TEST(SampledSystem, StepBetweenSamplesIsExactWhenDeclaredAsBreakpoint) {
  // First-order low-pass, unit step at t0 between samples: y = 1 - exp(-w (t - t0)).
  const double fc = 50.0;
  const double w = kTwoPi * fc;
  const double fs = 1000.0;
  const double t0 = 0.01234;
  const ContinuousModel m(1.0, {}, {ModelSection::first(fc)});
  auto run = [&](std::vector<double> breakpoints) {
    SampledSystem sys(m, 1.0 / fs, {[=](double t) { return t < t0 ? 0.0 : 1.0; }, breakpoints, t0});
    double worst = 0.0;
    for (long k = 0; k < 200; ++k) {
      const double t = static_cast<double>(k) / fs;
      const double y = sys.step(t);
      const double expect = t < t0 ? 0.0 : 1.0 - std::exp(-w * (t - t0));
      worst = std::max(worst, std::abs(y - expect));
    }
    return worst;
  };
  EXPECT_LT(run({t0}), 1e-13);
  EXPECT_GT(run({}), 1e-4);  // without the split the kink costs accuracy
}

TEST(SampledSystem, PureDelayIsExact) {
  // An ideal gain with a delay that is not a multiple of the period.
  const ContinuousModel m(2.5, {}, {}, {}, {}, 0.37e-3);
  const double f = 123.0;
  SampledSystem sys(m, 1.0 / 1000.0,
                    {[=](double t) { return std::sin(kTwoPi * f * t); }, {}, -1e9});
  for (long k = 0; k < 100; ++k) {
    const double t = static_cast<double>(k) / 1000.0;
    EXPECT_NEAR(sys.step(t), 2.5 * std::sin(kTwoPi * f * (t - 0.37e-3)), 1e-12);
  }
}

}  // namespace
}  // namespace sweepbench::sim
