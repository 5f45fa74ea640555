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

TEST(SweepTracker, ARecordThatStartsMidSweepStartsAtItsFirstKnot) {
  // No quiet start and no pre-roll: the first knots are the sweep itself, above low targets.
  const SweepLaw law = SweepLaw::logarithmic(10.0, 100.0, 10.0);
  const SweepTracker tracker = track(quiet_then_sweep(law, 0.0, 1e-9, 10.0, 3), 2.0);
  double t = -1.0;
  ASSERT_TRUE(tracker.passage_time_s(5.0, 0.02, &t));
  EXPECT_DOUBLE_EQ(t, tracker.knots().front().t_s);
  EXPECT_LT(t, 0.5);
}

}  // namespace
