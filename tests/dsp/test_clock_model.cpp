// Clock model: randomised, seeded tests asserting error bounds, in the spirit of chrony's
// regression tests. Truth is known exactly: t_true(index) = t0 + period * index.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <numbers>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "dsp/clock_model.h"

namespace sweepbench::dsp {
namespace {

constexpr double kPeriod400HzS = 2.5e-3;  // the project's typical IMU output rate

struct Stream {
  std::vector<double> index;
  std::vector<double> t_s;
};

// A stream of `n` samples at `period_s` from `t0_s`, each timestamp offset by delay(rng).
Stream make_stream(std::size_t n, double period_s, double t0_s, std::mt19937_64& rng,
                   const std::function<double(std::mt19937_64&)>& delay_s) {
  Stream s;
  s.index.resize(n);
  s.t_s.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    s.index[i] = static_cast<double>(i);
    s.t_s[i] = t0_s + period_s * static_cast<double>(i) + delay_s(rng);
  }
  return s;
}

auto gaussian(double sigma_s) {
  return
      [sigma_s](std::mt19937_64& rng) { return std::normal_distribution<double>(0, sigma_s)(rng); };
}
auto exponential(double mean_s) {
  return [mean_s](std::mt19937_64& rng) {
    return std::exponential_distribution<double>(1.0 / mean_s)(rng);
  };
}
auto uniform(double half_width_s) {
  return [half_width_s](std::mt19937_64& rng) {
    return std::uniform_real_distribution<double>(-half_width_s, half_width_s)(rng);
  };
}

// Offset error of a line: model minus truth at its own index_ref.
double offset_error_s(const ClockLine& line, double t0_s, double period_s) {
  return line.time_s(line.index_ref) - (t0_s + period_s * line.index_ref);
}

double rms(const std::vector<double>& v) {
  double s = 0.0;
  for (double x : v) s += x * x;
  return std::sqrt(s / static_cast<double>(v.size()));
}

ClockFitOptions one_sided() {
  ClockFitOptions o;
  o.delay_model = DelayModel::one_sided;
  return o;
}

// --- symmetric --------------------------------------------------------------------------------

TEST(ClockFit, ExactLineAtUnixEpochScale) {
  // Times near 1.7e9 s resolve 0.24 us; the model must not lose more than that.
  std::mt19937_64 rng(1);
  const double t0 = 1.7e9 + 0.123456;
  Stream s = make_stream(10000, kPeriod400HzS, t0, rng, [](std::mt19937_64&) { return 0.0; });
  const ClockFit fit = fit_clock(s.index, s.t_s);
  EXPECT_NEAR(fit.period_s, kPeriod400HzS, 1e-13);
  for (double i : {0.0, 1234.0, 9999.0}) EXPECT_NEAR(fit.time_s(i), t0 + kPeriod400HzS * i, 5e-7);
  EXPECT_TRUE(fit.steps.empty());
  EXPECT_EQ(fit.n_used, 10000u);
}

TEST(ClockFit, NanosecondExactTimestampsGiveAFiniteUncertainty) {
  // An IIO stream whose period is a whole number of nanoseconds (2 kHz at +50 ppm is 500025 ns)
  // has timestamps exact to the ns: the residuals are only the rounding of ns * 1e-9. A Tukey
  // weight on rounding noise made the psi' moments singular and the stated uncertainty
  // infinite, which left a strobe run without its timing sigma (a regression from CI).
  Stream s;
  for (long long i = 0; i < 32556; ++i) {
    s.index.push_back(static_cast<double>(i));
    s.t_s.push_back(static_cast<double>(-3900301LL + 500025LL * i) * 1e-9);
  }
  const ClockFit fit = fit_clock(s.index, s.t_s);
  EXPECT_NEAR(fit.period_s, 500025e-9, 1e-18);
  EXPECT_EQ(fit.n_used, s.index.size());
  EXPECT_TRUE(std::isfinite(fit.offset_uncertainty_s));
  EXPECT_TRUE(std::isfinite(fit.period_uncertainty_s));
  EXPECT_LT(fit.offset_uncertainty_s, 1e-12);
  EXPECT_LT(fit.period_uncertainty_s, 1e-15);
}

TEST(ClockFit, SymmetricOffsetAndPeriodWithinStatedUncertainty) {
  // Over many seeds the errors in units of the stated sigma must look like N(0, 1): all within
  // 4.5 sigma, RMS near 1. Gaussian and uniform jitter (the sandwich formula must cope).
  for (int kind = 0; kind < 2; ++kind) {
    std::mt19937_64 rng(100 + kind);
    std::vector<double> z_offset, z_period;
    for (int trial = 0; trial < 200; ++trial) {
      const double t0 = 5000.0 + trial;
      Stream s = kind == 0 ? make_stream(2000, kPeriod400HzS, t0, rng, gaussian(1e-3))
                           : make_stream(2000, kPeriod400HzS, t0, rng, uniform(1e-3));
      const ClockFit fit = fit_clock(s.index, s.t_s);
      z_offset.push_back(offset_error_s(fit, t0, kPeriod400HzS) / fit.offset_uncertainty_s);
      z_period.push_back((fit.period_s - kPeriod400HzS) / fit.period_uncertainty_s);
    }
    for (double z : z_offset) EXPECT_LT(std::abs(z), 4.5);
    for (double z : z_period) EXPECT_LT(std::abs(z), 4.5);
    EXPECT_NEAR(rms(z_offset), 1.0, 0.2) << "jitter kind " << kind;
    EXPECT_NEAR(rms(z_period), 1.0, 0.2) << "jitter kind " << kind;
  }
}

TEST(ClockFit, SymmetricErrorShrinksLikeInverseSqrtN) {
  std::mt19937_64 rng(2);
  auto rms_offset_error = [&](std::size_t n, int trials) {
    std::vector<double> e;
    for (int trial = 0; trial < trials; ++trial) {
      Stream s = make_stream(n, kPeriod400HzS, 100.0, rng, gaussian(1e-3));
      e.push_back(offset_error_s(fit_clock(s.index, s.t_s), 100.0, kPeriod400HzS));
    }
    return rms(e);
  };
  const double ratio = rms_offset_error(1000, 400) / rms_offset_error(16000, 200);
  EXPECT_GT(ratio, 3.2);  // sqrt(16) = 4; the bounds allow for the RMS estimates' own spread
  EXPECT_LT(ratio, 5.0);
}

TEST(ClockFit, DriftOfHundredPpmRecoveredToATenthPpm) {
  // 100k samples at 400 Hz (250 s). With +-1 ms peak (uniform) jitter the period's sigma is
  // 0.025 ppm, so 0.1 ppm is a 4-sigma bound. With 1 ms RMS Gaussian jitter it is 0.044 ppm:
  // there we check the stated uncertainty instead (0.1 ppm would only be 2.3 sigma).
  std::mt19937_64 rng(3);
  for (double drift_ppm : {100.0, -100.0, 100.0, -100.0}) {
    const double period = kPeriod400HzS * (1.0 + drift_ppm * 1e-6);
    ClockFitOptions o;
    o.nominal_period_s = kPeriod400HzS;
    Stream s = make_stream(100000, period, 42.0, rng, uniform(1e-3));
    ClockFit fit = fit_clock(s.index, s.t_s, o);
    EXPECT_NEAR(fit.drift_ppm, drift_ppm, 0.1);
    EXPECT_LT(fit.period_uncertainty_s / kPeriod400HzS * 1e6, 0.03);

    s = make_stream(100000, period, 42.0, rng, gaussian(1e-3));
    fit = fit_clock(s.index, s.t_s, o);
    const double sigma_ppm = fit.period_uncertainty_s / kPeriod400HzS * 1e6;
    EXPECT_LT(sigma_ppm, 0.05);
    EXPECT_LT(std::abs(fit.drift_ppm - drift_ppm), 4.0 * sigma_ppm);
  }
}

TEST(ClockFit, DriftIsRelativeToPrimaryWithoutNominalPeriod) {
  std::mt19937_64 rng(4);
  Stream s = make_stream(5000, 1e-3 * (1 + 50e-6), 7.0, rng, gaussian(1e-5));
  const ClockFit fit = fit_clock(s.index, s.t_s);
  EXPECT_DOUBLE_EQ(fit.drift_ppm, 0.0);
  EXPECT_NEAR(fit.period_s, 1e-3 * (1 + 50e-6), 1e-10);
}

TEST(ClockFit, RejectsFivePercentWildPoints) {
  // 5% of the timestamps land 2..50 ms off either way. The fit must flag them (and only
  // them) and stay as good as on clean data.
  std::mt19937_64 rng(5);
  for (int trial = 0; trial < 5; ++trial) {
    const std::size_t n = 20000;
    const double jitter = 100e-6;
    Stream clean = make_stream(n, kPeriod400HzS, 900.0, rng, gaussian(jitter));
    Stream wild = clean;
    std::size_t n_wild = 0;
    std::uniform_real_distribution<double> magnitude(2e-3, 50e-3);
    for (std::size_t i = 0; i < n; i += 20) {  // every 20th point: exactly 5%
      wild.t_s[i] += (i % 40 == 0 ? 1.0 : -1.0) * magnitude(rng);
      ++n_wild;
    }
    const ClockFit reference = fit_clock(clean.index, clean.t_s);
    const ClockFit fit = fit_clock(wild.index, wild.t_s);
    EXPECT_TRUE(fit.steps.empty());
    EXPECT_GE(fit.n_outliers, n_wild);
    EXPECT_LE(fit.n_outliers, n_wild + 10);  // a 5-sigma Gaussian point is a 1-in-2e6 event
    EXPECT_LT(std::abs(offset_error_s(fit, 900.0, kPeriod400HzS)), 4.0 * fit.offset_uncertainty_s);
    EXPECT_LT(std::abs(fit.period_s - kPeriod400HzS), 4.0 * fit.period_uncertainty_s);
    // Losing 5% of the points costs ~2.5% of precision, not more.
    EXPECT_LT(fit.offset_uncertainty_s, 1.1 * reference.offset_uncertainty_s);
    EXPECT_NEAR(fit.jitter_s, jitter, 0.1 * jitter);
  }
}

// --- one-sided --------------------------------------------------------------------------------

TEST(ClockFit, OneSidedExponentialDelaysGiveOffsetErrorFarBelowMeanDelay) {
  // Arrival = true time + Exp(mean 1 ms). A symmetric fit is late by the mean delay; the lower
  // envelope must be within a few microseconds of the truth (the minimum delay, 0 here).
  std::mt19937_64 rng(6);
  const double mean_delay = 1e-3;
  for (int trial = 0; trial < 10; ++trial) {
    Stream s = make_stream(20000, kPeriod400HzS, 3000.0, rng, exponential(mean_delay));
    const ClockFit fit = fit_clock(s.index, s.t_s, one_sided());
    const double error = offset_error_s(fit, 3000.0, kPeriod400HzS);
    EXPECT_LT(std::abs(error), 0.005 * mean_delay);
    EXPECT_LT(std::abs(error), 5.0 * fit.offset_uncertainty_s);
    EXPECT_LT(std::abs(fit.period_s - kPeriod400HzS), 5.0 * fit.period_uncertainty_s);
    EXPECT_NEAR(fit.residual_median_s, std::log(2.0) * mean_delay, 0.05 * mean_delay);
    EXPECT_TRUE(fit.steps.empty());
    const ClockFit symmetric = fit_clock(s.index, s.t_s);
    EXPECT_GT(offset_error_s(symmetric, 3000.0, kPeriod400HzS), 0.5 * mean_delay);
  }
}

TEST(ClockFit, OneSidedErrorShrinksFasterThanInverseSqrtN) {
  std::mt19937_64 rng(7);
  auto rms_offset_error = [&](std::size_t n, int trials) {
    std::vector<double> e;
    for (int trial = 0; trial < trials; ++trial) {
      Stream s = make_stream(n, kPeriod400HzS, 100.0, rng, exponential(1e-3));
      e.push_back(offset_error_s(fit_clock(s.index, s.t_s, one_sided()), 100.0, kPeriod400HzS));
    }
    return rms(e);
  };
  const double ratio = rms_offset_error(1000, 300) / rms_offset_error(16000, 150);
  EXPECT_GT(ratio, 10.0);  // ~16 for 1/N; 1/sqrt(N) would give 4
}

TEST(ClockFit, OneSidedUncertaintyIsAnHonestRmsError) {
  // The envelope's errors are one-signed (it never lies below the true minimum-delay line
  // by more than the trimming allows); the stated 1 sigma is an RMS error, bias included.
  std::mt19937_64 rng(8);
  for (std::size_t n : {2000u, 50000u}) {
    std::vector<double> z_offset, z_period;
    for (int trial = 0; trial < (n > 10000 ? 40 : 200); ++trial) {
      Stream s = make_stream(n, kPeriod400HzS, 77.0, rng, exponential(1e-3));
      const ClockFit fit = fit_clock(s.index, s.t_s, one_sided());
      z_offset.push_back(offset_error_s(fit, 77.0, kPeriod400HzS) / fit.offset_uncertainty_s);
      z_period.push_back((fit.period_s - kPeriod400HzS) / fit.period_uncertainty_s);
    }
    EXPECT_GT(rms(z_offset), 0.4) << n;
    EXPECT_LT(rms(z_offset), 1.5) << n;
    EXPECT_GT(rms(z_period), 0.3) << n;
    EXPECT_LT(rms(z_period), 1.5) << n;
  }
}

TEST(ClockFit, OneSidedTrimsRareEarlyPoints) {
  // 0.05% of the points are stamped 0.2..5 ms before their true time (a stamping glitch).
  // Without trimming they drag the envelope down; with a 0.1% trim they are excluded.
  std::mt19937_64 rng(9);
  const std::size_t n = 50000;
  Stream s = make_stream(n, kPeriod400HzS, 10.0, rng, exponential(1e-3));
  std::uniform_real_distribution<double> early(0.2e-3, 5e-3);
  std::size_t n_early = 0;
  for (std::size_t i = 1000; i < n; i += 2000) {
    s.t_s[i] = 10.0 + kPeriod400HzS * static_cast<double>(i) - early(rng);
    ++n_early;
  }
  ClockFitOptions o = one_sided();
  o.one_sided_trim_fraction = 1e-3;
  const ClockFit fit = fit_clock(s.index, s.t_s, o);
  EXPECT_GE(fit.n_outliers, n_early);
  EXPECT_LT(std::abs(offset_error_s(fit, 10.0, kPeriod400HzS)), 5.0 * fit.offset_uncertainty_s);
  EXPECT_LT(std::abs(offset_error_s(fit, 10.0, kPeriod400HzS)), 2e-6);

  o.one_sided_trim_fraction = 0.0;
  const ClockFit untrimmed = fit_clock(s.index, s.t_s, o);
  EXPECT_EQ(untrimmed.n_outliers, 0u);
  EXPECT_LT(offset_error_s(untrimmed, 10.0, kPeriod400HzS), -50e-6);
}

TEST(ClockFit, OneSidedTrimmingCostsLittleWithoutEarlyPoints) {
  // Trimmed points that turn out to sit on the envelope are put back.
  std::mt19937_64 rng(10);
  Stream s = make_stream(100000, kPeriod400HzS, 10.0, rng, exponential(1e-3));
  ClockFitOptions o = one_sided();
  o.one_sided_trim_fraction = 1e-3;  // 100 points
  const ClockFit fit = fit_clock(s.index, s.t_s, o);
  EXPECT_LE(fit.n_outliers, 5u);
  EXPECT_LT(std::abs(offset_error_s(fit, 10.0, kPeriod400HzS)), 0.2e-6);
}

// --- steps ------------------------------------------------------------------------------------

TEST(ClockFit, DetectsThreeMillisecondStep) {
  // A 3 ms host-clock step inside 1 ms RMS jitter (symmetric) or 1 ms mean delays (one-sided,
  // stepping back): found at the right sample, with its size, and both halves fitted.
  for (int model = 0; model < 2; ++model) {
    std::mt19937_64 rng(11 + model);
    const std::size_t n = 20000, at = 12345;
    const double step = model == 0 ? 3e-3 : -3e-3;
    Stream s = make_stream(
        n, kPeriod400HzS, 500.0, rng,
        model == 0 ? std::function<double(std::mt19937_64&)>(gaussian(1e-3)) : exponential(1e-3));
    for (std::size_t i = at; i < n; ++i) s.t_s[i] += step;
    const ClockFit fit = fit_clock(s.index, s.t_s, model == 0 ? ClockFitOptions{} : one_sided());
    ASSERT_EQ(fit.steps.size(), 1u) << "model " << model;
    const ClockStep& found = fit.steps[0];
    EXPECT_EQ(found.kind, ClockStepKind::time_jump);
    EXPECT_LE(std::abs(static_cast<double>(found.position) - static_cast<double>(at)), 3.0);
    EXPECT_NEAR(found.size_s, step, model == 0 ? 0.15e-3 : 0.02e-3);
    ASSERT_EQ(fit.segments.size(), 2u);
    EXPECT_EQ(fit.segments[0].count + fit.segments[1].count, n);
    EXPECT_EQ(fit.primary_segment, 0u);  // the longer one
    const double tolerance = model == 0 ? 0.1e-3 : 0.01e-3;
    EXPECT_NEAR(fit.time_s(1000.0), 500.0 + kPeriod400HzS * 1000.0, tolerance);
    EXPECT_NEAR(fit.time_s(19000.0), 500.0 + kPeriod400HzS * 19000.0 + step, tolerance);
  }
}

TEST(ClockFit, DetectsCounterReset) {
  // The device counter restarts at 0 halfway; host time runs on (with a 7 ms hiccup).
  std::mt19937_64 rng(13);
  Stream s = make_stream(20000, kPeriod400HzS, 60.0, rng, gaussian(50e-6));
  for (std::size_t i = 10000; i < 20000; ++i) {
    s.index[i] -= 10000.0;
    s.t_s[i] += 7e-3;
  }
  const ClockFit fit = fit_clock(s.index, s.t_s);
  ASSERT_EQ(fit.steps.size(), 1u);
  EXPECT_EQ(fit.steps[0].kind, ClockStepKind::counter_reset);
  EXPECT_EQ(fit.steps[0].position, 10000u);
  EXPECT_EQ(fit.steps[0].index_before, 9999.0);
  EXPECT_EQ(fit.steps[0].index_after, 0.0);
  EXPECT_NEAR(fit.steps[0].size_s, 7e-3, 10e-6);
  ASSERT_EQ(fit.segments.size(), 2u);
  for (const ClockSegment& seg : fit.segments) {
    EXPECT_NEAR(seg.line.period_s, kPeriod400HzS, 1e-8);
  }
  // Index 5000 exists in both segments: the latest wins.
  EXPECT_NEAR(fit.time_s(5000.0), 60.0 + kPeriod400HzS * 15000.0 + 7e-3, 20e-6);
  EXPECT_NEAR(fit.segments[0].line.time_s(5000.0), 60.0 + kPeriod400HzS * 5000.0, 20e-6);
}

TEST(ClockFit, DetectsDroppedAndResumedStream) {
  // A host-side counter keeps counting through a 0.4 s outage: a time jump at the resume.
  std::mt19937_64 rng(14);
  Stream s = make_stream(8000, kPeriod400HzS, 1.0, rng, exponential(0.3e-3));
  for (std::size_t i = 5000; i < 8000; ++i) s.t_s[i] += 0.4;
  const ClockFit fit = fit_clock(s.index, s.t_s, one_sided());
  ASSERT_EQ(fit.steps.size(), 1u);
  EXPECT_EQ(fit.steps[0].position, 5000u);
  EXPECT_NEAR(fit.steps[0].size_s, 0.4, 20e-6);
}

TEST(ClockFit, FindsSeveralSteps) {
  std::mt19937_64 rng(15);
  Stream s = make_stream(30000, 1e-3, 0.0, rng, gaussian(0.2e-3));
  const std::vector<std::size_t> at = {4000, 11000, 11500, 25000};
  const std::vector<double> size = {2e-3, -1.5e-3, 3e-3, 0.5};
  for (std::size_t k = 0; k < at.size(); ++k) {
    for (std::size_t i = at[k]; i < s.t_s.size(); ++i) s.t_s[i] += size[k];
  }
  const ClockFit fit = fit_clock(s.index, s.t_s);
  ASSERT_EQ(fit.steps.size(), at.size());
  for (std::size_t k = 0; k < at.size(); ++k) {
    EXPECT_LE(std::abs(static_cast<double>(fit.steps[k].position) - static_cast<double>(at[k])),
              2.0);
    EXPECT_NEAR(fit.steps[k].size_s, size[k], 0.1e-3);
  }
}

TEST(ClockFit, NoFalseStepsOnCleanLongStreams) {
  std::mt19937_64 rng(16);
  const std::size_t n = 500000;
  struct Case {
    const char* name;
    std::function<double(std::mt19937_64&)> delay;
    ClockFitOptions options;
  };
  std::vector<Case> cases = {
      {"gaussian", gaussian(1e-3), {}},
      {"uniform", uniform(1e-3), {}},
      {"exponential one-sided", exponential(1e-3), one_sided()},
      {"5% wild",
       [](std::mt19937_64& r) {
         return std::uniform_real_distribution<double>(0, 1)(r) < 0.05
                    ? std::uniform_real_distribution<double>(-0.05, 0.05)(r)
                    : std::normal_distribution<double>(0, 1e-4)(r);
       },
       {}},
  };
  for (const Case& c : cases) {
    Stream s = make_stream(n, kPeriod400HzS * (1 + 80e-6), 1e6, rng, c.delay);
    const ClockFit fit = fit_clock(s.index, s.t_s, c.options);
    EXPECT_TRUE(fit.steps.empty()) << c.name << ": " << fit.steps.size() << " steps, first at "
                                   << (fit.steps.empty() ? 0 : fit.steps[0].position);
  }
}

TEST(ClockFit, ShortSegmentBorrowsPeriod) {
  // A reset right before the last sample leaves a one-sample segment: offset only.
  std::mt19937_64 rng(17);
  Stream s = make_stream(1001, 1e-3, 0.0, rng, gaussian(1e-6));
  s.index.back() = 0.0;
  const ClockFit fit = fit_clock(s.index, s.t_s);
  ASSERT_EQ(fit.segments.size(), 2u);
  EXPECT_TRUE(fit.segments[1].line.period_borrowed);
  EXPECT_EQ(fit.segments[1].line.period_s, fit.segments[0].line.period_s);
  EXPECT_TRUE(std::isinf(fit.segments[1].line.period_uncertainty_s));
  EXPECT_NEAR(fit.segments[1].line.time_s(0.0), 1.0, 5e-6);
}

TEST(ClockFit, RejectsMalformedInput) {
  const std::vector<double> three = {0, 1, 2};
  const std::vector<double> two = {0, 1};
  EXPECT_THROW(fit_clock(three, two), std::invalid_argument);
  EXPECT_THROW(fit_clock(std::vector<double>{0}, std::vector<double>{0}), std::invalid_argument);
  std::vector<double> bad = {0, 1, NAN};
  try {
    fit_clock(three, bad);
    FAIL() << "NaN accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("position 2"), std::string::npos) << e.what();
  }
  ClockFitOptions o;
  o.nominal_period_s = -1.0;
  EXPECT_THROW(fit_clock(three, three, o), std::invalid_argument);
  o = {};
  o.step_window = 2;
  EXPECT_THROW(fit_clock(three, three, o), std::invalid_argument);
  // All indices equal and no nominal period: nothing to fit a period from.
  EXPECT_THROW(fit_clock(std::vector<double>{5, 5, 5}, three), std::invalid_argument);
}

// --- long streams -----------------------------------------------------------------------------

TEST(ClockFit, HalfAMillionSamplesAtEpochScaleFitWithinStatedUncertainty) {
  // 500k samples (21 min at 400 Hz) stamped near 1.7e9 s, the size of a long run's stream. The
  // fit's cost is measured by tests/bench/bench_clock_fit.cpp (BM_FitClock500k*), not here.
  std::mt19937_64 rng(18);
  const std::size_t n = 500000;
  const double t0 = 1.7e9;
  const Stream sym = make_stream(n, kPeriod400HzS, t0, rng, gaussian(1e-3));
  const ClockFit fit = fit_clock(sym.index, sym.t_s);
  EXPECT_TRUE(fit.steps.empty());
  EXPECT_EQ(fit.segments.size(), 1u);
  EXPECT_EQ(fit.n_samples, n);
  EXPECT_EQ(fit.n_used + fit.n_outliers, n);
  EXPECT_LT(fit.n_outliers, n / 1000);  // Gaussian: no point is wild
  EXPECT_LT(std::abs(offset_error_s(fit, t0, kPeriod400HzS)), 5.0 * fit.offset_uncertainty_s);
  EXPECT_LT(fit.offset_uncertainty_s, 3e-6);  // ~1 ms / sqrt(500k) = 1.4 us
  EXPECT_LT(std::abs(fit.period_s - kPeriod400HzS), 5.0 * fit.period_uncertainty_s);
  EXPECT_NEAR(fit.jitter_s, 1e-3, 0.05e-3);
  for (double i : {0.0, 250000.0, 499999.0})
    EXPECT_NEAR(fit.time_s(i), t0 + kPeriod400HzS * i, 10e-6) << "index " << i;

  const Stream one = make_stream(n, kPeriod400HzS, t0, rng, exponential(1e-3));
  const ClockFit lower = fit_clock(one.index, one.t_s, one_sided());
  EXPECT_TRUE(lower.steps.empty());
  EXPECT_EQ(lower.segments.size(), 1u);
  EXPECT_EQ(lower.n_samples, n);
  // The lower envelope: within a few microseconds of the truth (the minimum delay, 0 here).
  EXPECT_LT(std::abs(offset_error_s(lower, t0, kPeriod400HzS)), 0.005 * 1e-3);
  EXPECT_LT(std::abs(lower.period_s - kPeriod400HzS), 5.0 * lower.period_uncertainty_s);
  EXPECT_NEAR(lower.residual_median_s, std::log(2.0) * 1e-3, 0.05e-3);
  for (double i : {0.0, 250000.0, 499999.0})
    EXPECT_NEAR(lower.time_s(i), t0 + kPeriod400HzS * i, 10e-6) << "index " << i;
}

// --- index inference --------------------------------------------------------------------------

struct TimedStream {
  std::vector<double> slot;  // true slot of each received sample
  std::vector<double> t_s;
};

// Slots 0..n_slots-1 at `period_s`, losing each with probability p_drop and whole bursts
// [start, start + length), each arrival offset by delay(rng).
TimedStream make_lossy(std::size_t n_slots, double period_s, double t0_s, double p_drop,
                       const std::vector<std::pair<std::size_t, std::size_t>>& bursts,
                       std::mt19937_64& rng, const std::function<double(std::mt19937_64&)>& delay,
                       const std::function<double(double)>& phase_wander_s = {}) {
  TimedStream s;
  std::bernoulli_distribution drop(p_drop);
  for (std::size_t k = 0; k < n_slots; ++k) {
    bool lost = drop(rng);
    for (const auto& [start, length] : bursts) lost |= k >= start && k < start + length;
    if (lost) continue;
    const double ideal = t0_s + period_s * static_cast<double>(k);
    s.slot.push_back(static_cast<double>(k));
    s.t_s.push_back(ideal + (phase_wander_s ? phase_wander_s(ideal - t0_s) : 0.0) + delay(rng));
  }
  return s;
}

void expect_indices(const TimedStream& s, const InferredIndex& inferred) {
  ASSERT_EQ(inferred.index.size(), s.slot.size());
  std::size_t wrong = 0;
  for (std::size_t i = 0; i < s.slot.size(); ++i) {
    wrong += inferred.index[i] != s.slot[i] - s.slot[0] ? 1 : 0;
  }
  EXPECT_EQ(wrong, 0u);
  const double slots = s.slot.back() - s.slot.front() + 1.0;
  EXPECT_EQ(inferred.n_lost, static_cast<std::size_t>(slots) - s.slot.size());
}

TEST(ClockInferIndex, AssignsIndicesAcrossGapsWithTypicalJitter) {
  // +-100 us on 2.5 ms, 100 ppm fast, 1% single drops, bursts of 100 and 20000 slots lost.
  std::mt19937_64 rng(20);
  const TimedStream s = make_lossy(200000, kPeriod400HzS * (1 + 100e-6), 1.7e9, 0.01,
                                   {{5000, 100}, {90000, 20000}}, rng, uniform(100e-6));
  const InferredIndex inferred = infer_sample_indices(s.t_s);
  expect_indices(s, inferred);
  EXPECT_NEAR(inferred.period_s, kPeriod400HzS * (1 + 100e-6), 1e-10);
  EXPECT_LT(inferred.worst_residual_periods, 0.1);
  EXPECT_NEAR(inferred.jitter_s, 1.4826 * 50e-6, 10e-6);  // MAD of +-a uniform is a/2
}

TEST(ClockInferIndex, ToleratesFortyPercentArrivalJitter) {
  // Arrivals anywhere within +-40% of a period of their slot: single differences range over
  // 0.2..1.8 periods (2.8 with one lost sample), so per-difference rounding would fail.
  for (int kind = 0; kind < 2; ++kind) {
    std::mt19937_64 rng(21 + kind);
    const auto delay = kind == 0 ? std::function<double(std::mt19937_64&)>(uniform(0.4 * 1e-3))
                                 : gaussian(0.1e-3);  // +-40% as a 4-sigma bound
    const TimedStream s =
        make_lossy(60000, 1e-3 * (1 - 80e-6), 12.0, 0.01, {{3000, 50}, {30000, 1000}}, rng, delay);
    const InferredIndex inferred = infer_sample_indices(s.t_s);
    expect_indices(s, inferred);
  }
}

TEST(ClockInferIndex, TracksDriftAndWanderOverLongStreams) {
  // 500k samples (21 min at 400 Hz), 50 ppm drift plus +-5 ppm sinusoidal frequency wander
  // over 1250 s, i.e. a +-1 ms = 0.4-period phase excursion that no single line could follow,
  // and +-40% jitter on top.
  std::mt19937_64 rng(23);
  const double wander_period_s = 1250.0;
  const double phase_amplitude_s = 5e-6 * wander_period_s / (2 * std::numbers::pi);
  const TimedStream s =
      make_lossy(500000, kPeriod400HzS * (1 + 50e-6), 1.7e9, 0.001, {}, rng,
                 uniform(0.4 * kPeriod400HzS), [&](double t) {
                   return phase_amplitude_s * std::sin(2 * std::numbers::pi * t / wander_period_s);
                 });
  // Its cost: tests/bench/bench_clock_fit.cpp (BM_InferSampleIndices500k).
  expect_indices(s, infer_sample_indices(s.t_s));
}

TEST(ClockInferIndex, RoundTripsThroughFitClock) {
  std::mt19937_64 rng(24);
  // Mean 0.15 ms: arrivals never overtake each other (as on a serial link).
  const TimedStream s =
      make_lossy(50000, kPeriod400HzS, 99.0, 0.02, {{10000, 400}}, rng, exponential(0.15e-3));
  const InferredIndex inferred = infer_sample_indices(s.t_s);
  expect_indices(s, inferred);
  ClockFitOptions o = one_sided();
  o.nominal_period_s = kPeriod400HzS;
  const ClockFit fit = fit_clock(inferred.index, s.t_s, o);
  EXPECT_TRUE(fit.steps.empty());
  EXPECT_NEAR(fit.drift_ppm, 0.0, 0.05);
  EXPECT_NEAR(fit.time_s(0.0), 99.0 + kPeriod400HzS * s.slot.front(), 5e-6);
}

TEST(ClockInferIndex, RejectsNonUniformStreams) {
  auto expect_rejected = [](const std::vector<double>& t, const std::string& why) {
    try {
      infer_sample_indices(t);
      ADD_FAILURE() << why << ": accepted";
    } catch (const std::invalid_argument& e) {
      EXPECT_EQ(std::string(e.what()).rfind("timestamps are not a uniform stream: ", 0), 0u)
          << why << ": " << e.what();
    }
  };
  std::mt19937_64 rng(25);
  std::vector<double> t;
  double now = 0.0;
  for (int i = 0; i < 5000; ++i) t.push_back(now += exponential(2.5e-3)(rng));
  expect_rejected(t, "Poisson arrivals");
  t.clear();
  now = 0.0;
  for (int i = 0; i < 5000; ++i) t.push_back(now += i < 2500 ? 2.5e-3 : 1.0e-3);
  expect_rejected(t, "rate change 400 -> 1000 Hz");
  t.clear();
  now = 0.0;
  for (int i = 0; i < 5000; ++i) t.push_back(now += i % 2 ? 1e-3 : 9e-3);
  expect_rejected(t, "alternating 1 ms / 9 ms");
  expect_rejected({0.0, 1.0, 0.5, 2.0}, "time going backwards");
  expect_rejected({0.0, 1.0, 1.0, 2.0}, "repeated time");
  expect_rejected({0.0, 1.0}, "two timestamps");
  expect_rejected({0.0, 1.0, NAN, 3.0}, "NaN");
}

TEST(ClockInferIndex, HandlesShortStreams) {
  std::mt19937_64 rng(26);
  const TimedStream s = make_lossy(12, 0.01, 3.0, 0.0, {{5, 2}}, rng, uniform(1e-3));
  expect_indices(s, infer_sample_indices(s.t_s));
}

}  // namespace
}  // namespace sweepbench::dsp
