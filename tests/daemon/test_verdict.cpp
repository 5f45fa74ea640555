// The verdicts on synthetic Bode curves: spec masks interpolated linearly in log f with omitted
// bounds, the worst point, the guard band's boundaries (pass / indeterminate / fail), limits that
// cannot be evaluated, the polarity check, and the order fail > invalid > retest > pass of step
// and run verdicts.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>

#include "daemon/report/report.h"
#include "daemon/report/report_text.h"
#include "daemon/report/svg_plots.h"

namespace {

using namespace sweepbench::daemon;
using ::testing::HasSubstr;

constexpr double kFMinHz = 3.0, kFMaxHz = 35.0;
constexpr int kPoints = 50;

double grid_hz(int k) {
  return kFMinHz * std::pow(kFMaxHz / kFMinHz, static_cast<double>(k) / (kPoints - 1));
}

// A valid curve on the analysis grid of 3-35 Hz (50 points): mag_db(f), phase_deg(f) with
// constant sigmas; the low-frequency gain over the points within 1.25 x 3 Hz.
OfflineResult curve(const std::function<double(double)>& mag_db,
                    const std::function<double(double)>& phase_deg, double mag_sigma_db = 0.01,
                    double phase_sigma_deg = 0.1) {
  OfflineResult r;
  r.options.f_min_hz = kFMinHz;
  r.options.f_max_hz = kFMaxHz;
  r.options.n_points = kPoints;
  auto& s = r.summary;
  double lf_sum = 0.0;
  for (int k = 0; k < kPoints; ++k) {
    sweepbench::dsp::BodePoint p;
    p.f_hz = grid_hz(k);
    p.mag_db = mag_db(p.f_hz);
    p.phase_deg = phase_deg(p.f_hz);
    p.mag_sigma_db = mag_sigma_db;
    p.phase_sigma_deg = phase_sigma_deg;
    p.valid = true;
    s.points.push_back(p);
    if (p.f_hz <= kFMinHz * 1.25) {
      s.low_frequency_hz.push_back(p.f_hz);
      lf_sum += p.mag_db;
    }
  }
  s.low_frequency_gain_db = lf_sum / static_cast<double>(s.low_frequency_hz.size());
  s.low_frequency_gain_sigma_db = mag_sigma_db;
  s.valid_f_min_hz = kFMinHz;
  s.valid_f_max_hz = kFMaxHz;
  return r;
}

double flat(double) { return 0.0; }

const LimitVerdict& find(const std::vector<LimitVerdict>& v, const std::string& name) {
  for (const auto& lv : v)
    if (lv.limit == name) return lv;
  static const LimitVerdict none;
  ADD_FAILURE() << "no verdict " << name;
  return none;
}

SpecMask mask(std::initializer_list<MaskBreakpoint> b) { return SpecMask(b); }

TEST(Verdict, MaskBoundsInterpolateLinearlyInLogFrequency) {
  // 1 Hz -> 100 Hz, 0 -> -20 dB: the geometric middle (10 Hz) is -10 dB, not the arithmetic.
  const SpecMask m = mask({{1.0, 0.0, 5.0}, {10.0, std::nullopt, 3.0}, {100.0, -20.0, 1.0}});
  EXPECT_NEAR(*mask_bound_at(m, 10.0, false), -10.0, 1e-12);
  EXPECT_NEAR(*mask_bound_at(m, std::sqrt(1000.0), false), -15.0, 1e-12);
  // The upper bound has a breakpoint at 10 Hz that the lower bound skips.
  EXPECT_NEAR(*mask_bound_at(m, 10.0, true), 3.0, 1e-12);
  EXPECT_NEAR(*mask_bound_at(m, std::sqrt(10.0), true), 4.0, 1e-12);
  EXPECT_NEAR(*mask_bound_at(m, std::sqrt(1000.0), true), 2.0, 1e-12);
  EXPECT_DOUBLE_EQ(*mask_bound_at(m, 1.0, false), 0.0);
  EXPECT_DOUBLE_EQ(*mask_bound_at(m, 100.0, true), 1.0);
  // Outside the span of the breakpoints that carry a bound there is none.
  EXPECT_FALSE(mask_bound_at(m, 0.5, false));
  EXPECT_FALSE(mask_bound_at(m, 101.0, true));
  const SpecMask partial = mask({{1.0, 0.0, 1.0}, {10.0, std::nullopt, 1.0}, {100.0, 0.0, std::nullopt}});
  EXPECT_FALSE(mask_bound_at(partial, 20.0, true));  // max only spans 1-10 Hz
  EXPECT_TRUE(mask_bound_at(partial, 20.0, false));
}

TEST(Verdict, GuardBandBoundariesArePassIndeterminateFail) {
  // guard 2, sigma 0.1: pass from +0.2, fail from -0.2, indeterminate between.
  EXPECT_EQ(guard_outcome(0.2, 0.1, 2.0), LimitOutcome::pass);
  EXPECT_EQ(guard_outcome(0.1999, 0.1, 2.0), LimitOutcome::indeterminate);
  EXPECT_EQ(guard_outcome(0.0, 0.1, 2.0), LimitOutcome::indeterminate);
  EXPECT_EQ(guard_outcome(-0.1999, 0.1, 2.0), LimitOutcome::indeterminate);
  EXPECT_EQ(guard_outcome(-0.2, 0.1, 2.0), LimitOutcome::fail);
  // No guard: the limit itself decides, its edge passing.
  EXPECT_EQ(guard_outcome(0.0, 0.1, 0.0), LimitOutcome::pass);
  EXPECT_EQ(guard_outcome(-1e-12, 0.1, 0.0), LimitOutcome::fail);
  EXPECT_EQ(guard_outcome(0.0, 0.0, 2.0), LimitOutcome::pass);
}

TEST(Verdict, GainLimitWithinItsGuardIsIndeterminate) {
  AcceptanceLimits l;
  l.gains = {{10.0, 0.0, 0.5}};
  l.guard_sigma = 2.0;
  // Measured at 10 Hz: 0.45 dB (margin 0.05) with sigma 0.01: inside by 5 sigma, passes;
  // with sigma 0.05 (guard 0.1) indeterminate; 0.58 dB (margin -0.08) with sigma 0.05 too;
  // 0.62 dB (margin -0.12) fails.
  const auto gain_at = [&](double mag_db, double sigma_db) {
    OfflineResult r = curve([&](double) { return mag_db; }, flat, sigma_db);
    r.at = {{10.0, true, mag_db, 0.0, sigma_db, 0.0}};
    return find(judge(l, r), "gains[0]");
  };
  EXPECT_EQ(gain_at(0.45, 0.01).outcome, LimitOutcome::pass);
  const LimitVerdict within = gain_at(0.45, 0.05);
  EXPECT_EQ(within.outcome, LimitOutcome::indeterminate);
  EXPECT_FALSE(within.pass);
  EXPECT_TRUE(within.evaluated);
  EXPECT_NEAR(within.sigma, 0.05, 1e-12);
  EXPECT_NEAR(within.margin, 0.05, 1e-12);
  EXPECT_DOUBLE_EQ(within.bound, 0.5);
  EXPECT_DOUBLE_EQ(within.guard_sigma, 2.0);
  EXPECT_EQ(gain_at(0.58, 0.05).outcome, LimitOutcome::indeterminate);
  EXPECT_EQ(gain_at(0.62, 0.05).outcome, LimitOutcome::fail);
  EXPECT_EQ(gain_at(-0.62, 0.05).outcome, LimitOutcome::fail);
  EXPECT_DOUBLE_EQ(gain_at(-0.62, 0.05).bound, -0.5);
}

TEST(Verdict, MaskJudgesEveryPointAndReportsTheWorst) {
  // A resonance-like bump: +0.4 dB at 12 Hz, falling off either side (log f).
  const auto bump = [](double f) {
    const double x = std::log(f / 12.0);
    return 0.4 * std::exp(-x * x / 0.02);
  };
  AcceptanceLimits l;
  l.guard_sigma = 2.0;
  l.magnitude_mask = mask({{3.0, -1.0, 1.0}, {35.0, -1.0, 1.0}});
  auto v = find(judge(l, curve(bump, flat)), "magnitude_mask");
  EXPECT_EQ(v.outcome, LimitOutcome::pass);
  EXPECT_EQ(v.points_judged, static_cast<std::size_t>(kPoints));
  ASSERT_TRUE(v.worst);
  EXPECT_NEAR(v.worst->f_hz, 12.0, 0.6);  // the grid point nearest the bump's top
  EXPECT_NEAR(v.worst->margin, 0.6, 0.01);
  EXPECT_DOUBLE_EQ(v.worst->bound, 1.0);

  // The max bound dips to 0.2 dB at 12 Hz, linearly in log f from 1 dB at 3 and 35 Hz: the
  // bump is outside there by about 0.18 dB, 18 sigma.
  l.magnitude_mask = mask({{3.0, -1.0, 1.0}, {12.0, std::nullopt, 0.2}, {35.0, -1.0, 1.0}});
  v = find(judge(l, curve(bump, flat)), "magnitude_mask");
  EXPECT_EQ(v.outcome, LimitOutcome::fail);
  ASSERT_TRUE(v.worst);
  EXPECT_NEAR(v.worst->f_hz, 12.0, 0.6);
  const double f = v.worst->f_hz;
  const double max_at_worst = f >= 12.0 ? 0.2 + 0.8 * std::log(f / 12.0) / std::log(35.0 / 12.0)
                                        : 0.2 + 0.8 * std::log(12.0 / f) / std::log(12.0 / 3.0);
  EXPECT_NEAR(v.worst->bound, max_at_worst, 1e-9);
  EXPECT_NEAR(v.worst->value, bump(f), 1e-12);
  EXPECT_LT(v.worst->margin, -0.1);
  EXPECT_DOUBLE_EQ(v.margin, v.worst->margin);
  EXPECT_DOUBLE_EQ(v.measured, v.worst->value);
  EXPECT_THAT(v.text, HasSubstr("worst at " + report_detail::fmt("%.4g", f) + " Hz"));
  EXPECT_THAT(v.text, HasSubstr("vs max"));

  // The same bump with a sigma of 0.2 dB: outside by less than 2 sigma: indeterminate.
  v = find(judge(l, curve(bump, flat, 0.2)), "magnitude_mask");
  EXPECT_EQ(v.outcome, LimitOutcome::indeterminate);
}

TEST(Verdict, MaskWorstPointIsTheWorstOutcomeNotTheLeastMargin) {
  // Point A (low f) outside by 0.05 dB with sigma 0.001: fails. Point B outside by 0.3 dB but
  // with sigma 1 dB: indeterminate. The limit fails and names A.
  OfflineResult r = curve(flat, flat);
  for (auto& p : r.summary.points) {
    if (std::abs(p.f_hz - grid_hz(10)) < 1e-9) p.mag_db = 1.05, p.mag_sigma_db = 0.001;
    if (std::abs(p.f_hz - grid_hz(40)) < 1e-9) p.mag_db = 1.3, p.mag_sigma_db = 1.0;
  }
  AcceptanceLimits l;
  l.magnitude_mask = mask({{3.0, -1.0, 1.0}, {35.0, -1.0, 1.0}});
  const auto v = find(judge(l, r), "magnitude_mask");
  EXPECT_EQ(v.outcome, LimitOutcome::fail);
  ASSERT_TRUE(v.worst);
  EXPECT_NEAR(v.worst->f_hz, grid_hz(10), 1e-9);
  EXPECT_NEAR(v.worst->margin, -0.05, 1e-9);
}

TEST(Verdict, PhaseMaskUsesPhaseAndItsSigma) {
  // A 1 ms delay: -1.08 deg at 3 Hz, -12.6 deg at 35 Hz (concave in log f: above its chord).
  const auto delay = [](double f) { return -360.0 * f * 1e-3; };
  AcceptanceLimits l;
  l.phase_mask = mask({{3.0, -2.0, 0.0}, {35.0, -14.0, 0.0}});
  auto v = find(judge(l, curve(flat, delay, 0.01, 0.05)), "phase_mask");
  EXPECT_EQ(v.outcome, LimitOutcome::pass) << v.text;
  ASSERT_TRUE(v.worst);
  EXPECT_DOUBLE_EQ(v.worst->sigma, 0.05);
  EXPECT_THAT(v.text, HasSubstr("deg"));
  // At most -2 deg: the lowest point (-1.08 deg) is the furthest outside.
  l.phase_mask = mask({{3.0, -14.0, -2.0}, {35.0, -14.0, -2.0}});
  v = find(judge(l, curve(flat, delay, 0.01, 0.05)), "phase_mask");
  EXPECT_EQ(v.outcome, LimitOutcome::fail);
  EXPECT_NEAR(v.worst->f_hz, 3.0, 1e-9);
  EXPECT_NEAR(v.worst->value, -1.08, 1e-9);
  EXPECT_NEAR(v.worst->margin, -0.92, 1e-9);
}

TEST(Verdict, MaskWithUncoveredSpanIsNotEvaluatedUnlessAPointFails) {
  AcceptanceLimits l;
  l.magnitude_mask = mask({{3.0, -1.0, 1.0}, {35.0, -1.0, 1.0}});
  OfflineResult r = curve(flat, flat);
  // Points 20-29 rejected (not in the summary's valid points): a gap of 10 grid steps.
  r.summary.points.erase(r.summary.points.begin() + 20, r.summary.points.begin() + 30);
  auto v = find(judge(l, r), "magnitude_mask");
  EXPECT_EQ(v.outcome, LimitOutcome::not_evaluated);
  EXPECT_FALSE(v.evaluated);
  EXPECT_THAT(v.text, HasSubstr("no valid points between"));
  // The valid points stop at 20 Hz: the top of the span is not covered either.
  r = curve(flat, flat);
  while (r.summary.points.back().f_hz > 20.0) r.summary.points.pop_back();
  v = find(judge(l, r), "magnitude_mask");
  EXPECT_EQ(v.outcome, LimitOutcome::not_evaluated);
  EXPECT_THAT(v.text, HasSubstr("35 Hz"));
  // ... but a point outside the mask is a failure whatever else was missed.
  r.summary.points[3].mag_db = 2.0;
  v = find(judge(l, r), "magnitude_mask");
  EXPECT_EQ(v.outcome, LimitOutcome::fail);
  // No valid point at all.
  r.summary.points.clear();
  v = find(judge(l, r), "magnitude_mask");
  EXPECT_EQ(v.outcome, LimitOutcome::not_evaluated);
}

TEST(Verdict, PeakingIsAboveTheLowFrequencyGainWithHypotSigma) {
  const auto bump = [](double f) {
    const double x = std::log(f / 20.0);
    return -0.5 + 1.5 * std::exp(-x * x / 0.01);  // LF gain -0.5 dB, +1.5 dB above at 20 Hz
  };
  AcceptanceLimits l;
  l.guard_sigma = 2.0;
  l.max_peaking_db = 2.0;
  auto v = find(judge(l, curve(bump, flat, 0.03)), "max_peaking_db");
  EXPECT_EQ(v.outcome, LimitOutcome::pass);
  ASSERT_TRUE(v.worst);
  EXPECT_NEAR(v.worst->sigma, std::hypot(0.03, 0.03), 1e-12);
  EXPECT_NEAR(v.measured, 1.5, 0.02);
  EXPECT_NEAR(v.worst->f_hz, 20.0, 1.0);
  // 1.45 dB: 1.5 is 0.05 dB above it, within the guard of 2 x 0.042 dB.
  l.max_peaking_db = 1.45;
  EXPECT_EQ(find(judge(l, curve(bump, flat, 0.03)), "max_peaking_db").outcome,
            LimitOutcome::indeterminate);
  l.max_peaking_db = 1.0;
  v = find(judge(l, curve(bump, flat, 0.03)), "max_peaking_db");
  EXPECT_EQ(v.outcome, LimitOutcome::fail);
  EXPECT_THAT(v.text, HasSubstr("largest +1.4"));
}

TEST(Verdict, BandwidthLimitsWithAndWithoutACrossing) {
  AcceptanceLimits l;
  l.guard_sigma = 2.0;
  l.min_bandwidth_hz = 20.0;
  l.max_bandwidth_hz = 30.0;
  OfflineResult r = curve(flat, flat);
  r.summary.bandwidth_hz = 25.0;
  r.summary.bandwidth_sigma_hz = 0.5;
  auto v = judge(l, r);
  EXPECT_EQ(find(v, "min_bandwidth_hz").outcome, LimitOutcome::pass);
  EXPECT_EQ(find(v, "max_bandwidth_hz").outcome, LimitOutcome::pass);
  EXPECT_DOUBLE_EQ(find(v, "max_bandwidth_hz").margin, 5.0);
  EXPECT_DOUBLE_EQ(find(v, "min_bandwidth_hz").sigma, 0.5);
  r.summary.bandwidth_hz = 20.5;  // 1 sigma above the min
  EXPECT_EQ(find(judge(l, r), "min_bandwidth_hz").outcome, LimitOutcome::indeterminate);
  r.summary.bandwidth_hz = 31.0;  // 2 sigma above the max
  EXPECT_EQ(find(judge(l, r), "max_bandwidth_hz").outcome, LimitOutcome::fail);

  // Never 3 dB down up to 35 Hz: above the band, so above the min (pass) and the max (fail).
  r.summary.bandwidth_hz.reset();
  r.summary.bandwidth_sigma_hz.reset();
  v = judge(l, r);
  EXPECT_EQ(find(v, "min_bandwidth_hz").outcome, LimitOutcome::pass);
  EXPECT_DOUBLE_EQ(find(v, "min_bandwidth_hz").margin, 15.0);
  EXPECT_EQ(find(v, "max_bandwidth_hz").outcome, LimitOutcome::fail);
  // Valid points ending at 18 Hz, below both: neither can be shown.
  r.summary.valid_f_max_hz = 18.0;
  v = judge(l, r);
  EXPECT_EQ(find(v, "min_bandwidth_hz").outcome, LimitOutcome::not_evaluated);
  EXPECT_EQ(find(v, "max_bandwidth_hz").outcome, LimitOutcome::not_evaluated);
  EXPECT_THAT(find(v, "min_bandwidth_hz").text, HasSubstr("cannot be evaluated"));
}

TEST(Verdict, PhaseAtBandwidthNotReachedIsNotEvaluated) {
  AcceptanceLimits l;
  l.phase_at_bandwidth_min_deg = -100;
  OfflineResult r = curve(flat, flat);
  const auto v = find(judge(l, r), "phase_at_bandwidth_deg");
  EXPECT_EQ(v.outcome, LimitOutcome::not_evaluated);
  EXPECT_THAT(v.text, HasSubstr("cannot be evaluated"));
  r.summary.bandwidth_hz = 30.0;
  r.summary.phase_at_bandwidth_deg = -99.0;
  r.summary.phase_at_bandwidth_sigma_deg = 0.4;
  EXPECT_EQ(find(judge(l, r), "phase_at_bandwidth_deg").outcome, LimitOutcome::pass);
  r.summary.phase_at_bandwidth_deg = -99.5;
  EXPECT_EQ(find(judge(l, r), "phase_at_bandwidth_deg").outcome, LimitOutcome::indeterminate);
}

TEST(Verdict, PolarityIsJudgedOnTheLowFrequencyPhase) {
  AcceptanceLimits l;
  l.min_bandwidth_hz = 10;
  const auto delay = [](double f) { return -360.0 * f * 1e-3; };
  auto v = judge(l, curve(flat, delay));
  EXPECT_EQ(v.back().limit, "polarity");  // always there, last
  EXPECT_EQ(v.back().outcome, LimitOutcome::pass);
  EXPECT_THAT(v.back().text, HasSubstr("polarity right"));
  // Reversed: 180 deg plus the delay, unwrapped from the lowest point in (-180, 180] (the
  // lowest at +178.9 deg, the next ones past 180).
  v = judge(l, curve(flat, [&](double f) { return 180.0 + delay(f); }));
  EXPECT_EQ(v.back().outcome, LimitOutcome::fail);
  EXPECT_THAT(v.back().text, HasSubstr("polarity reversed"));
  EXPECT_LT(v.back().margin, -80.0);
  v = judge(l, curve(flat, [&](double f) { return -180.0 - delay(f); }));
  EXPECT_EQ(v.back().outcome, LimitOutcome::fail);
  // 89.9 deg with a phase sigma of 1 deg: cannot tell.
  v = judge(l, curve(flat, [](double) { return 89.9; }, 0.01, 1.0));
  EXPECT_EQ(v.back().outcome, LimitOutcome::indeterminate);
  EXPECT_THAT(v.back().text, HasSubstr("polarity unclear"));
  // No valid points: not evaluated.
  OfflineResult empty;
  v = judge(l, empty);
  EXPECT_EQ(v.back().outcome, LimitOutcome::not_evaluated);
}

TEST(Verdict, CouplingHiddenByNoiseCannotFail) {
  AcceptanceLimits l;
  l.max_cross_coupling_pct = 2.0;
  CouplingResult c;
  c.axis = "y";
  // Resolved 1 % with a floor of 0.1 %: inside by 10 floors.
  c.points = {{5.0, 0.01, 0.001, 30.0, true, 0.01}};
  c.resolved_points = 1;
  c.bound_max = 0.01;
  auto v = judge_coupling(l, {c});
  ASSERT_EQ(v.size(), 1u);
  EXPECT_EQ(v[0].outcome, LimitOutcome::pass);
  // An unresolved bound of 2.9 % (2.3 % + 3 floors of 0.2 %), outside by more than the guard:
  // only a bound, so indeterminate, not fail.
  c.points.push_back({10.0, 0.023, 0.002, 5.0, false, 0.029});
  c.bound_max = 0.029;
  v = judge_coupling(l, {c});
  EXPECT_EQ(v[0].outcome, LimitOutcome::indeterminate);
  // A resolved 3 % with a floor of 0.1 %: fails, and is the worst point.
  c.points.push_back({20.0, 0.03, 0.001, 30.0, true, 0.03});
  c.resolved_points = 2;
  c.bound_max = 0.03;
  v = judge_coupling(l, {c});
  EXPECT_EQ(v[0].outcome, LimitOutcome::fail);
  EXPECT_DOUBLE_EQ(v[0].worst->f_hz, 20.0);
  c.points.clear();
  EXPECT_EQ(judge_coupling(l, {c})[0].outcome, LimitOutcome::not_evaluated);
}

// A step whose verdicts have these outcomes.
StepReport step_with(std::initializer_list<LimitOutcome> outcomes) {
  StepReport st;
  st.analysed = true;
  for (const auto o : outcomes) {
    LimitVerdict v;
    v.limit = to_string(o);
    v.set_outcome(o);
    st.verdicts.push_back(v);
  }
  return st;
}

TEST(Verdict, StepAndRunVerdictsOrderFailInvalidRetestPass) {
  using O = LimitOutcome;
  EXPECT_EQ(step_verdict(step_with({O::pass, O::pass})), "pass");
  EXPECT_EQ(step_verdict(step_with({O::pass, O::indeterminate})), "retest");
  EXPECT_EQ(step_verdict(step_with({O::indeterminate, O::not_evaluated})), "invalid");
  EXPECT_EQ(step_verdict(step_with({O::not_evaluated, O::fail, O::indeterminate})), "fail");
  StepReport not_analysed;
  EXPECT_EQ(step_verdict(not_analysed), "error");

  const StepReport pass = step_with({O::pass}), retest = step_with({O::indeterminate}),
                   invalid = step_with({O::not_evaluated}), fail = step_with({O::fail});
  EXPECT_EQ(run_verdict("done", {pass, pass}), "pass");
  EXPECT_EQ(run_verdict("done", {pass, retest}), "retest");
  EXPECT_EQ(run_verdict("done", {retest, invalid, pass}), "invalid");
  EXPECT_EQ(run_verdict("done", {invalid, retest, fail}), "fail");
  EXPECT_EQ(run_verdict("done", {fail, invalid}), "fail");
  EXPECT_EQ(run_verdict("aborted", {pass}), "error");
  EXPECT_EQ(run_verdict("done", {}), "error");
  EXPECT_EQ(run_verdict("done", {pass, not_analysed}), "error");
}

TEST(Verdict, AFailedValidityCheckIsInvalidUnlessTheUnitItselfFails) {
  using O = LimitOutcome;
  ValidityCheck bad;
  bad.check = "thd_pct";
  bad.ok = false;
  StepReport st = step_with({O::pass, O::fail});  // a limit failed on a bad measurement
  st.validity.push_back(bad);
  EXPECT_EQ(step_verdict(st), "invalid");
  // Polarity and the unit at rest are the unit's own: fail whatever the fixture did.
  for (const char* defect : {"polarity", "rest.max_bias_dps.y"}) {
    StepReport d = st;
    d.verdicts[1].limit = defect;
    EXPECT_TRUE(is_unit_defect(d.verdicts[1]));
    EXPECT_EQ(step_verdict(d), "fail") << defect;
  }
  st.validity[0].ok = true;
  EXPECT_EQ(step_verdict(st), "fail");
  st.verdicts[1].set_outcome(O::pass);
  EXPECT_EQ(step_verdict(st), "pass");
}

TEST(Verdict, RestLimitsJudgeEveryAxisAndAStuckAxisFailsTheMinimum) {
  AcceptanceLimits l;
  l.max_bias_dps = 0.5;
  l.max_noise_density_dps_per_rthz = 0.01;
  l.min_noise_density_dps_per_rthz = 1e-4;
  std::vector<AxisRest> rest(3);
  for (int a = 0; a < 3; ++a) {
    rest[a].axis = a;
    rest[a].noise.samples = 800;
    rest[a].noise.bias = 0.1;
    rest[a].noise.bias_sigma = 0.001;
    rest[a].noise.noise_density = 0.002;
    rest[a].noise.noise_density_sigma = 0.0001;
  }
  rest[1].noise.bias = -0.6;  // y: too much bias
  rest[2].noise.noise_density = 0.0;  // z: stuck
  rest[2].noise.stuck = true;
  // A stuck axis fails whatever the guard (here one no measurement could clear).
  l.guard_sigma = 1e9;
  rest[2].noise.noise_density_sigma = 1.0;
  const auto v = judge_rest(l, rest);
  ASSERT_EQ(v.size(), 9u);
  auto outcome = [&](const std::string& name) {
    for (const auto& x : v)
      if (x.limit == name) return x.outcome;
    ADD_FAILURE() << name;
    return LimitOutcome::not_evaluated;
  };
  EXPECT_EQ(outcome("rest.max_bias_dps.x"), LimitOutcome::indeterminate);  // huge guard
  EXPECT_EQ(outcome("rest.min_noise_density_dps_per_rthz.z"), LimitOutcome::fail);
  l.guard_sigma = 2.0;
  rest[2].noise.noise_density_sigma = 0.0;
  const auto w = judge_rest(l, rest);
  for (const auto& x : w) {
    const bool bad = x.limit == "rest.max_bias_dps.y" ||
                     x.limit == "rest.min_noise_density_dps_per_rthz.z";
    EXPECT_EQ(x.outcome, bad ? LimitOutcome::fail : LimitOutcome::pass) << x.limit << ": " << x.text;
    if (x.limit == "rest.min_noise_density_dps_per_rthz.z") {
      EXPECT_NE(x.text.find("stuck"), std::string::npos) << x.text;
    }
  }
}

TEST(Verdict, ReportJsonCarriesOutcomesNumbersAndWorstPoint) {
  const TestConfig t = parse_test_config(nlohmann::json::parse(R"({
    "name": "t", "unit": {"serial_number": "S", "part_number": "P"},
    "steps": [{"axis": "x"}],
    "sweep": {"law": "log", "f_start_hz": 3, "f_end_hz": 35, "duration_s": 4},
    "amplitude": {"value": 20, "unit": "deg/s"},
    "limits": {"magnitude_mask": [{"f_hz": 3, "min_db": -1, "max_db": 1},
                                  {"f_hz": 35, "min_db": -1, "max_db": 0.001}],
               "phase_at_bandwidth_deg": {"min": -90}, "guard_sigma": 3}})"),
                                         "t");
  StepReport st;
  st.analysed = true;
  st.result = curve([](double f) { return f > 30 ? 0.1 : 0.0; }, flat);
  st.verdicts = judge(t.limits, st.result);
  RunFacts f;
  f.run_id = "r";
  f.state = "done";
  const auto j = report_json(f, t, {st});
  const auto& step = j["steps"][0];
  EXPECT_EQ(step["verdict"], "fail");
  EXPECT_EQ(j["verdict"], "fail");
  ASSERT_EQ(step["verdicts"].size(), 3u);
  const auto& p = step["verdicts"][0];
  EXPECT_EQ(p["limit"], "phase_at_bandwidth_deg");
  EXPECT_EQ(p["outcome"], "not_evaluated");
  EXPECT_TRUE(p["margin"].is_null());
  EXPECT_FALSE(p.contains("worst"));
  const auto& m = step["verdicts"][1];
  EXPECT_EQ(m["limit"], "magnitude_mask");
  EXPECT_EQ(m["outcome"], "fail");
  EXPECT_EQ(m["pass"], false);
  EXPECT_EQ(m["guard_sigma"], 3.0);
  EXPECT_TRUE(m["measured"].is_number());
  EXPECT_TRUE(m["bound"].is_number());
  EXPECT_TRUE(m["sigma"].is_number());
  EXPECT_LT(m["margin"].get<double>(), 0.0);
  EXPECT_NEAR(m["worst"]["f_hz"].get<double>(), 35.0, 1e-9);
  EXPECT_EQ(m["worst"]["points_judged"], kPoints);
  EXPECT_EQ(step["verdicts"][2]["limit"], "polarity");
  EXPECT_EQ(step["verdicts"][2]["outcome"], "pass");

  // The magnitude panel draws both bounds dashed and circles the worst point in the fail colour;
  // the phase panel has no mask to draw.
  const auto drawing = report_detail::mask_drawing(j, "mag_db");
  ASSERT_EQ(drawing.lines.size(), 2u);
  EXPECT_EQ(drawing.lines[1].label, "magnitude mask max");
  ASSERT_EQ(drawing.lines[1].points.size(), 2u);
  EXPECT_DOUBLE_EQ(drawing.lines[1].points[1].second, 0.001);
  ASSERT_EQ(drawing.worst.size(), 1u);
  EXPECT_NEAR(drawing.worst[0].f_hz, 35.0, 1e-9);
  EXPECT_EQ(drawing.worst[0].outcome, "fail");
  const std::string svg = report_detail::svg_panel(j, "mag_db", "magnitude, dB", {}, drawing);
  std::size_t dashed = 0;
  for (auto at = svg.find("stroke-dasharray=\"6,3\""); at != std::string::npos;
       at = svg.find("stroke-dasharray=\"6,3\"", at + 1))
    ++dashed;
  EXPECT_EQ(dashed, 2u);
  EXPECT_THAT(svg, HasSubstr("<circle"));
  EXPECT_THAT(svg, HasSubstr("stroke=\"#d62728\" stroke-width=\"2\"><title>worst point (fail)"));
  EXPECT_TRUE(report_detail::mask_drawing(j, "phase_deg").lines.empty());
  EXPECT_EQ(report_detail::svg_panel(j, "phase_deg", "phase, deg", {}).find("<circle"),
            std::string::npos);
}

}  // namespace
