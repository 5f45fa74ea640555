// The sweep tracker tells the analyser when each frequency was swept. A record starts before the
// table moves, so its first samples are the angle feedback at rest: ADC codes toggling by an LSB.
// Those "cycles" must not pass for the sweep (a CI run of the physics check once scheduled every
// point below 15 Hz at the first noise knot, and rejected them all as cut by the record start).
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include "dsp/sweep_law.h"
#include "dsp/sweep_tracker.h"

using namespace sweepbench::dsp;

namespace {
constexpr double kPi = std::numbers::pi;
constexpr double kFs_hz = 2000.0;
constexpr double kLsb_deg = 6.103515625e-5;  // a 16-bit code over +-2 deg

struct Record {
  double t0_s = 0.0;
  std::vector<double> angle_deg;
};

// quiet_s of feedback at rest (codes toggling by one LSB at random), then the table's motion:
// the law's pre-roll at f_start (ramped in over ramp_s) and the sweep, at a constant rate
// amplitude (so the angle falls as 1/f), quantised to the LSB.
Record quiet_then_sweep(const SweepLaw& law, double quiet_s, double ramp_s, double rate_dps,
                        unsigned seed) {
  std::mt19937 rng(seed);
  std::bernoulli_distribution toggle(0.08);
  Record r;
  r.t0_s = -quiet_s;
  const auto n = static_cast<std::size_t>((quiet_s + law.total_duration_s()) * kFs_hz);
  r.angle_deg.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const double t = r.t0_s + static_cast<double>(i) / kFs_hz;
    double x = toggle(rng) ? -kLsb_deg : 0.0;
    if (t >= 0.0) {
      const double ramp = std::min(1.0, t / ramp_s);
      x += -ramp * rate_dps / (2.0 * kPi * law.frequency_hz(t)) * std::cos(law.phase_rad(t));
    }
    r.angle_deg[i] = kLsb_deg * std::round(x / kLsb_deg);
  }
  return r;
}

SweepTracker track(const Record& r, double f_min_hz) {
  SweepTracker tracker(f_min_hz, r.t0_s, 1.0 / kFs_hz);
  // In blocks, as a live stream arrives.
  for (std::size_t i = 0; i < r.angle_deg.size(); i += 97)
    tracker.push(
        std::span(r.angle_deg).subspan(i, std::min<std::size_t>(97, r.angle_deg.size() - i)));
  return tracker;
}

TEST(SweepTracker, NoiseBeforeTheMotionIsNotTakenForTheSweep) {
  const SweepLaw law = SweepLaw::logarithmic(2.0, 150.0, 12.0, 2.0, 0.5);
  for (const double quiet_s : {0.05, 0.5, 3.0}) {
    for (unsigned seed = 1; seed <= 5; ++seed) {
      const SweepTracker tracker = track(quiet_then_sweep(law, quiet_s, 0.5, 10.0, seed), 2.0);
      ASSERT_FALSE(tracker.knots().empty());
      EXPECT_GE(tracker.knots().front().t_s, 0.0) << "a knot from the quiet start survived (quiet "
                                                  << quiet_s << " s, seed " << seed << ")";
      for (const double f : {2.5, 4.0, 8.0, 15.0, 40.0, 100.0}) {
        double t = 0.0;
        ASSERT_TRUE(tracker.passage_time_s(f, 0.02, &t)) << f << " Hz";
        // The tracker is coarse (the analyser refines the instant): a few percent in frequency.
        EXPECT_NEAR(law.frequency_hz(t) / f, 1.0, 0.05)
            << f << " Hz passed at " << t << " s (quiet " << quiet_s << " s, seed " << seed << ")";
      }
    }
  }
}

TEST(SweepTracker, KeepsTheSweepWhoseAngleFallsAsOneOverF) {
  // The paper's 1-180 Hz at a constant rate amplitude: the angle falls 180x over the sweep, and
  // the top of the sweep must still be tracked.
  const SweepLaw law = SweepLaw::logarithmic(1.0, 180.0, 60.0, 3.0, 0.5);
  const SweepTracker tracker = track(quiet_then_sweep(law, 0.2, 1.0, 10.0, 7), 1.0);
  EXPECT_GT(tracker.f_highest_hz(), 0.97 * 180.0);
  double t = 0.0;
  ASSERT_TRUE(tracker.passage_time_s(170.0, 0.02, &t));
  EXPECT_NEAR(law.frequency_hz(t) / 170.0, 1.0, 0.05);
}

TEST(SweepTracker, ARecordThatStartsMidSweepStartsWhereItsMotionDoes) {
  // No quiet start and no pre-roll: the record begins mid-sweep at 10 Hz. A target below that
  // was never swept in the record: its passage is the record's start (where the analyser finds
  // the window cut and the frequency elsewhere); one just above it is on the start law.
  const SweepLaw law = SweepLaw::logarithmic(10.0, 100.0, 10.0);
  const SweepTracker tracker = track(quiet_then_sweep(law, 0.0, 1e-9, 10.0, 3), 2.0);
  double t = -1.0;
  ASSERT_TRUE(tracker.passage_time_s(5.0, 0.02, &t));
  EXPECT_DOUBLE_EQ(t, 0.0);
  ASSERT_TRUE(tracker.passage_time_s(10.5, 0.02, &t));
  EXPECT_LT(t, tracker.knots().front().t_s);
  EXPECT_NEAR(law.frequency_hz(t) / 10.5, 1.0, 0.03);
  EXPECT_NEAR(tracker.f_lowest_hz() / 10.0, 1.0, 0.05);
}

TEST(SweepTracker, WithoutPrerollTheStartIsExtrapolatedFromTheFirstKnots) {
  // A linear 1->180 Hz sweep in 15 s passes 1-8 Hz before its first knot (seven upward
  // crossings in), a log one in 15 s 1-3 Hz: the start law must give those passages, and the
  // sweep rate there, to the tracker's few percent, and the swept band must start at 1 Hz.
  for (const SweepLaw& law :
       {SweepLaw::linear(1.0, 180.0, 15.0), SweepLaw::logarithmic(1.0, 180.0, 15.0),
        SweepLaw::linear(1.0, 180.0, 60.0), SweepLaw::logarithmic(1.0, 180.0, 60.0)}) {
    const SweepTracker tracker = track(quiet_then_sweep(law, 0.0, 0.05, 10.0, 9), 1.0);
    ASSERT_GE(tracker.knots().size(), SweepTracker::kStartKnots) << law.describe();
    ASSERT_TRUE(tracker.start_law()) << law.describe();
    const double f_first_knot_hz = tracker.knots().front().f_hz;
    EXPECT_GT(f_first_knot_hz, 1.25) << law.describe() << ": the case tests nothing";
    EXPECT_NEAR(tracker.f_lowest_hz(), 1.0, 0.1) << law.describe();
    for (double f = 1.2; f < f_first_knot_hz; f *= 1.1) {
      double t = -1.0;
      ASSERT_TRUE(tracker.passage_time_s(f, 0.02, &t)) << law.describe() << ", " << f << " Hz";
      EXPECT_NEAR(law.frequency_hz(t) / f, 1.0, 0.05) << law.describe() << ", " << f << " Hz";
      EXPECT_NEAR(tracker.frequency_rate_hz_per_s(t, 0.5) / law.frequency_rate_hz_per_s(t), 1.0,
                  0.1)
          << law.describe() << ", " << f << " Hz at " << t << " s";
      EXPECT_NEAR(tracker.time_at_frequency_s(f), t, 1e-12);
    }
  }
}

TEST(SweepTracker, APrerollDwellIsNotExtrapolated) {
  // The first knots of a record with a pre-roll dwell at f_start are flat: there is nothing
  // before them to extrapolate, and a target below f_start passes at the first knot, in the
  // dwell, as it always did.
  const SweepLaw law = SweepLaw::logarithmic(2.0, 150.0, 30.0, 4.0, 0.5);
  const SweepTracker tracker = track(quiet_then_sweep(law, 0.0, 1.0, 10.0, 4), 2.0);
  EXPECT_FALSE(tracker.start_law());
  double t = -1.0;
  ASSERT_TRUE(tracker.passage_time_s(1.5, 0.02, &t));
  EXPECT_DOUBLE_EQ(t, tracker.knots().front().t_s);
  EXPECT_NEAR(tracker.f_lowest_hz(), 2.0, 0.04);
}

}  // namespace
