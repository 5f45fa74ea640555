// The analyser against channels whose response to ANY input is known exactly: a gain with a pure
// delay, and a two-tap delay line y(t) = (x(t) + x(t - tau)) / 2 with H = (1 + exp(-j w tau)) / 2,
// which slopes steeply towards its zero at 1/(2 tau). Both are evaluated on the analytic sweep, so
// the only errors left are the method's.
#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <functional>
#include <numbers>
#include <random>
#include <vector>

#include "dsp/bode_analyzer.h"
#include "dsp/bode_metrics.h"
#include "dsp/sweep_law.h"

using namespace sweepbench::dsp;

namespace {
constexpr double kPi = std::numbers::pi;

struct Case {
  SweepLaw law = SweepLaw::logarithmic(1.0, 180.0, 60.0);
  double fs_ref_hz = 2000.0;
  double fs_resp_hz = 400.0;
  double amplitude_dps = 10.0;
  double tau_s = 0.0025;  // two-tap delay line: zero at 200 Hz
  bool angle_reference = false;
};

std::vector<double> Reference(const Case& c) {
  std::vector<double> x(static_cast<std::size_t>(c.law.total_duration_s() * c.fs_ref_hz));
  for (std::size_t n = 0; n < x.size(); ++n) {
    const double t = static_cast<double>(n) / c.fs_ref_hz;
    if (c.angle_reference) {
      // angle = -A/(2 pi f) cos(phi): its exact derivative is ~A sin(phi); the analyser must
      // recover the rate from dW/db, so compare against the rate computed the same way below.
      x[n] = -c.amplitude_dps / (2 * kPi * c.law.frequency_hz(t)) * std::cos(c.law.phase_rad(t));
    } else {
      x[n] = c.amplitude_dps * std::sin(c.law.phase_rad(t));
    }
  }
  return x;
}

double RateAt(const Case& c, double t) {
  if (t < 0.0) return 0.0;
  if (!c.angle_reference) return c.amplitude_dps * std::sin(c.law.phase_rad(t));
  // d/dt of -A/(2 pi f) cos(phi) = A sin(phi) + A f'/(2 pi f^2) cos(phi)
  const double f = c.law.frequency_hz(t);
  return c.amplitude_dps * (std::sin(c.law.phase_rad(t)) +
                            c.law.frequency_rate_hz_per_s(t) / (2 * kPi * f * f) * std::cos(c.law.phase_rad(t)));
}

std::vector<double> Response(const Case& c) {
  std::vector<double> y(static_cast<std::size_t>(c.law.total_duration_s() * c.fs_resp_hz));
  for (std::size_t n = 0; n < y.size(); ++n) {
    const double t = static_cast<double>(n) / c.fs_resp_hz;
    y[n] = 0.5 * (RateAt(c, t) + RateAt(c, t - c.tau_s));
  }
  return y;
}

std::complex<double> Truth(const Case& c, double f_hz) {
  return 0.5 * (1.0 + std::polar(1.0, -2 * kPi * f_hz * c.tau_s));
}

struct Errors {
  double mag_db = 0.0;
  double phase_deg = 0.0;
  std::size_t n = 0;
};

Errors Compare(const Case& c, const BodeSummary& s, double f_lo, double f_hi) {
  Errors e;
  std::vector<double> f;
  for (const auto& p : s.points) f.push_back(p.f_hz);
  const auto phase = exact_unwrapped_phase_deg([&](double x) { return Truth(c, x); }, f.front(), f);
  for (std::size_t i = 0; i < s.points.size(); ++i) {
    const auto& p = s.points[i];
    if (p.f_hz < f_lo || p.f_hz > f_hi) continue;
    e.mag_db = std::max(e.mag_db, std::abs(p.mag_db - 20 * std::log10(std::abs(Truth(c, p.f_hz)))));
    e.phase_deg = std::max(e.phase_deg, std::abs(p.phase_deg - phase[i]));
    ++e.n;
  }
  return e;
}

BodeSummary Analyse(const Case& c, BodeOptions o, std::size_t block = 4096) {
  o.reference = c.angle_reference ? ReferenceQuantity::angle : ReferenceQuantity::rate;
  const auto ref = Reference(c);
  const auto resp = Response(c);
  return summarise_bode(analyze_streams(o, {0.0, 1.0 / c.fs_ref_hz}, ref, {0.0, 1.0 / c.fs_resp_hz},
                                        resp, block));
}
}  // namespace

TEST(BodeAnalyzer, SameInstantReadsASteepChannelExactly) {
  Case c;
  BodeOptions o;
  const auto s = Analyse(c, o);
  const Errors e = Compare(c, s, 1.2, 171.0);
  EXPECT_GT(e.n, 350u);
  EXPECT_LT(e.mag_db, 2e-3);
  EXPECT_LT(e.phase_deg, 0.01);
  // Exact bandwidth of the delay line: |cos(pi f tau)| = 10^(-3/20) relative to the LF gain.
  const double lf = exact_low_frequency_gain_db([&](double f) { return Truth(c, f); }, s.low_frequency_hz);
  const auto bw = exact_bandwidth_hz([&](double f) { return Truth(c, f); }, lf, 1.0, 199.0);
  ASSERT_TRUE(bw && s.bandwidth_hz);
  EXPECT_NEAR(*s.bandwidth_hz / *bw - 1.0, 0.0, 1e-4);
  EXPECT_NEAR(*s.phase_at_bandwidth_deg, -180.0 * *bw * c.tau_s, 0.01);
}

TEST(BodeAnalyzer, AngleReferenceBecomesRateWithoutFiniteDifferences) {
  Case c;
  c.angle_reference = true;
  const auto s = Analyse(c, BodeOptions{});
  const Errors e = Compare(c, s, 1.2, 171.0);
  EXPECT_GT(e.n, 350u);
  EXPECT_LT(e.mag_db, 2e-3);
  EXPECT_LT(e.phase_deg, 0.01);
}

TEST(BodeAnalyzer, LinearSweepIsReadToo) {
  Case c;
  c.law = SweepLaw::linear(5.0, 180.0, 60.0);
  const auto s = Analyse(c, BodeOptions{.f_min_hz = 5.0});
  const Errors e = Compare(c, s, 10.0, 171.0);
  EXPECT_GT(e.n, 250u);
  EXPECT_LT(e.mag_db, 5e-3);
  EXPECT_LT(e.phase_deg, 0.03);
}

TEST(BodeAnalyzer, BlockSizeDoesNotChangeTheResult) {
  Case c;
  c.law = SweepLaw::logarithmic(1.0, 180.0, 20.0);
  const auto a = Analyse(c, BodeOptions{}, 100000000);  // everything at once
  const auto b = Analyse(c, BodeOptions{}, 257);        // small odd blocks
  ASSERT_EQ(a.points.size(), b.points.size());
  for (std::size_t i = 0; i < a.points.size(); ++i) {
    EXPECT_NEAR(a.points[i].mag_db, b.points[i].mag_db, 1e-9);
    EXPECT_NEAR(a.points[i].phase_deg, b.points[i].phase_deg, 1e-7);
  }
}

// `quiet_s` of feedback at rest, its code toggling by one LSB (`lsb`, with probability
// `toggle_p` per sample), and a still IMU; then the case's sweep. {reference, response}.
std::pair<std::vector<double>, std::vector<double>> QuietThenSweep(const Case& c, double quiet_s,
                                                                   double lsb, double toggle_p,
                                                                   unsigned seed) {
  std::mt19937 rng(seed);
  std::bernoulli_distribution toggle(toggle_p);
  std::vector<double> ref(static_cast<std::size_t>(quiet_s * c.fs_ref_hz));
  for (double& x : ref) x = toggle(rng) ? lsb : 0.0;
  ref[0] = 0.0;  // at rest on code 0 (a toggle here would only offset the DC blocker)
  std::vector<double> resp(static_cast<std::size_t>(quiet_s * c.fs_resp_hz), 0.0);
  const auto moving_ref = Reference(c);
  const auto moving_resp = Response(c);
  ref.insert(ref.end(), moving_ref.begin(), moving_ref.end());
  resp.insert(resp.end(), moving_resp.begin(), moving_resp.end());
  return {ref, resp};
}

TEST(BodeAnalyzer, QuietStartBeforeTheMotionLosesNoPoints) {
  // A record starts before the table moves: half a second of feedback at rest, its code toggling
  // by one LSB, and a still IMU. Streamed in small blocks, the analyser schedules points at the
  // noise's "cycles" before the motion shows them for noise; it must take them again.
  Case c;
  c.law = SweepLaw::logarithmic(1.0, 180.0, 60.0, 8.0, 0.5);
  const double quiet_s = 0.5;
  const auto [ref, resp] = QuietThenSweep(c, quiet_s, -1e-4 * c.amplitude_dps, 0.08, 11);
  for (const std::size_t block : {std::size_t{100000000}, std::size_t{257}}) {
    const auto s = summarise_bode(analyze_streams(BodeOptions{}, {-quiet_s, 1.0 / c.fs_ref_hz}, ref,
                                                  {-quiet_s, 1.0 / c.fs_resp_hz}, resp, block));
    ASSERT_FALSE(s.points.empty()) << "block " << block;
    EXPECT_LT(s.points.front().f_hz, 1.05) << "block " << block << ": low points lost";
    const Errors e = Compare(c, s, 1.05, 171.0);
    EXPECT_GT(e.n, 380u) << "block " << block;
    EXPECT_LT(e.mag_db, 2e-3) << "block " << block;
    EXPECT_LT(e.phase_deg, 0.01) << "block " << block;
  }
}

TEST(BodeAnalyzer, LongRestBeforeTheMotionGivesNoPointsReadOnNoise) {
  // The daemon records the unit at rest (2 s by default) before the sweep. Over a rest that
  // long, the points above the noise's "cycles" have all the data they need before the motion
  // starts: they are computed on the noise, and must be computed again at the sweep's passage
  // once the tracker drops the noise's knots (a strobe e2e run lost every point to this).
  Case c;
  c.law = SweepLaw::logarithmic(2.0, 150.0, 12.0, 1.5, 0.5);
  const double quiet_s = 3.0;
  const auto [ref, resp] = QuietThenSweep(c, quiet_s, 1e-4 * c.amplitude_dps, 0.3, 5);
  BodeOptions o;
  o.f_min_hz = 4.0;
  o.f_max_hz = 140.0;
  o.n_points = 300;
  for (const std::size_t block : {std::size_t{8192}, std::size_t{257}}) {
    BodeAnalyzer analyzer(o, {-quiet_s, 1.0 / c.fs_ref_hz}, {-quiet_s, 1.0 / c.fs_resp_hz});
    const auto points = feed_streams(analyzer, ref, resp, block);
    ASSERT_EQ(points.size(), 300u) << "block " << block;
    EXPECT_GT(analyzer.tracker().drops(), 0u) << "the noise made no knots: the case tests nothing";
    const auto s = summarise_bode(points);
    for (const auto& p : points) EXPECT_GT(p.t_s, 0.0) << p.f_hz << " Hz read before the motion";
    const Errors e = Compare(c, s, 4.0, 140.0);
    EXPECT_GT(e.n, 290u) << "block " << block;
    EXPECT_LT(e.mag_db, 2e-3) << "block " << block;
    EXPECT_LT(e.phase_deg, 0.01) << "block " << block;
  }
}

namespace {
// Feeds a case second by second; returns the peak number of buffered samples, and checks that
// points appear while the sweep runs and that all of them come out.
std::size_t StreamSecondBySecond(const Case& c) {
  BodeAnalyzer analyzer(BodeOptions{}, {0.0, 1.0 / c.fs_ref_hz}, {0.0, 1.0 / c.fs_resp_hz});
  const auto ref = Reference(c);
  const auto resp = Response(c);
  std::vector<BodePoint> all;
  const auto seconds = static_cast<std::size_t>(c.law.total_duration_s());
  const auto ref_block = static_cast<std::size_t>(c.fs_ref_hz);
  const auto resp_block = static_cast<std::size_t>(c.fs_resp_hz);
  for (std::size_t i = 0; i < seconds; ++i) {
    analyzer.push_reference(std::span<const double>(ref).subspan(i * ref_block, ref_block));
    analyzer.push_response(std::span<const double>(resp).subspan(i * resp_block, resp_block));
    analyzer.take_new_points().append_to(all);
    if (i == seconds / 2) {
      EXPECT_GT(all.size(), 100u) << "points must appear while the sweep runs";
    }
  }
  analyzer.finish();
  analyzer.take_new_points().append_to(all);
  EXPECT_EQ(all.size(), 400u);
  return analyzer.peak_buffered_samples();
}
}  // namespace

TEST(BodeAnalyzer, StreamingMemoryDoesNotGrowWithTheRecord) {
  Case sweep;
  sweep.law = SweepLaw::logarithmic(1.0, 180.0, 240.0);
  Case sweep_and_dwell;  // the same sweep, then four minutes dwelling at the top
  sweep_and_dwell.law = SweepLaw::logarithmic(1.0, 180.0, 240.0, 0.0, 240.0);
  const std::size_t peak = StreamSecondBySecond(sweep);
  const std::size_t peak_dwell = StreamSecondBySecond(sweep_and_dwell);
  // The longest window (at the slow start) sets the buffer, not the length of the record.
  EXPECT_LT(static_cast<double>(peak), 0.3 * 240.0 * (2000.0 + 400.0));
  EXPECT_LT(static_cast<double>(peak_dwell), 1.1 * static_cast<double>(peak));
}

TEST(BodeAnalyzer, PaperMethodIsBiasedHighWhereTheResponseFalls) {
  // The paper's own-maximum reading slides the response's maximum towards higher gain.
  Case c;
  BodeOptions o;
  o.method = BodeMethod::paper;
  const auto s = Analyse(c, o);
  bool checked = false;
  for (const auto& p : s.points) {
    if (p.f_hz > 140.0 && p.f_hz < 160.0) {
      EXPECT_GT(p.mag_db - 20 * std::log10(std::abs(Truth(c, p.f_hz))), 0.1) << p.f_hz;
      checked = true;
    }
  }
  EXPECT_TRUE(checked);
}

TEST(BodeAnalyzer, RejectsBadOptions) {
  EXPECT_THROW(BodeAnalyzer(BodeOptions{.f_min_hz = 0.0}, {0, 1e-3}, {0, 1e-3}), std::invalid_argument);
  EXPECT_THROW(BodeAnalyzer(BodeOptions{.f_min_hz = 10, .f_max_hz = 5}, {0, 1e-3}, {0, 1e-3}),
               std::invalid_argument);
  EXPECT_THROW(BodeAnalyzer(BodeOptions{.n_points = 1}, {0, 1e-3}, {0, 1e-3}), std::invalid_argument);
}
