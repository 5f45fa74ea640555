#include "daemon/report/verdict.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "daemon/report/report.h"
#include "daemon/report/report_text.h"

namespace sweepbench::daemon {

using report_detail::fmt;

const char* to_string(LimitOutcome outcome) {
  switch (outcome) {
    case LimitOutcome::pass:
      return "pass";
    case LimitOutcome::fail:
      return "fail";
    case LimitOutcome::indeterminate:
      return "indeterminate";
    case LimitOutcome::not_evaluated:
      break;
  }
  return "not_evaluated";
}

LimitOutcome guard_outcome(double margin, double sigma, double guard_sigma) {
  const double guard = guard_sigma * std::abs(sigma);
  if (margin >= guard) return LimitOutcome::pass;
  if (margin <= -guard) return LimitOutcome::fail;
  return LimitOutcome::indeterminate;
}

namespace {

// Polarity: the low-frequency phase must be within this of 0 deg (180 deg is reversed).
constexpr double kPolarityBoundDeg = 90.0;
// A mask's valid points may leave gaps of at most this many analysis grid steps (in log f)
// between each other and the span's ends: a point's measured frequency is near, not on, its
// target, and a gap means points there were rejected.
constexpr double kMaskGapSteps = 1.5;

// x in (-180, 180].
double wrap_deg(double x) { return x - 360.0 * std::ceil((x - 180.0) / 360.0); }

std::string guard_text(double sigma, double guard_sigma, const char* unit) {
  return " (sigma " + fmt("%.3g", sigma) + " " + unit + ", guard " + fmt("%g", guard_sigma) +
         " sigma)";
}

LimitVerdict start(const std::string& name, double guard_sigma) {
  LimitVerdict v;
  v.limit = name;
  v.guard_sigma = guard_sigma;
  return v;
}

// v's measured value, bound, margin and sigma, judged by the guard rule.
void judge_value(LimitVerdict& v, double measured, double bound, double margin, double sigma) {
  v.measured = measured;
  v.bound = bound;
  v.margin = margin;
  v.sigma = sigma;
  v.set_outcome(guard_outcome(margin, sigma, v.guard_sigma));
}

// ---- many-point limits: each point judged by the guard rule, the worst one reported

struct PointJudgement {
  WorstPoint point;
  LimitOutcome outcome = LimitOutcome::pass;
};

int severity(LimitOutcome o) {
  return o == LimitOutcome::fail ? 2 : o == LimitOutcome::indeterminate ? 1 : 0;
}

// v from its points: fail if one fails, else indeterminate if one is, else pass; the worst point
// (worst outcome, then least margin) gives measured, bound, margin and sigma. No points: not
// evaluated (the caller says why in the text).
void fold_points(LimitVerdict& v, const std::vector<PointJudgement>& points) {
  v.points_judged = points.size();
  if (points.empty()) {
    v.set_outcome(LimitOutcome::not_evaluated);
    return;
  }
  const PointJudgement* worst = &points.front();
  for (const auto& p : points)
    if (severity(p.outcome) > severity(worst->outcome) ||
        (severity(p.outcome) == severity(worst->outcome) && p.point.margin < worst->point.margin))
      worst = &p;
  v.worst = worst->point;
  v.measured = worst->point.value;
  v.bound = worst->point.bound;
  v.margin = worst->point.margin;
  v.sigma = worst->point.sigma;
  v.set_outcome(worst->outcome);
}

// "worst at 12.3 Hz: -0.42 dB vs min -0.5 dB, margin 0.08 dB (sigma ..., guard ...)"
std::string worst_text(const LimitVerdict& v, const char* unit, const char* bound_name) {
  const WorstPoint& w = *v.worst;
  return "worst at " + fmt("%.4g", w.f_hz) + " Hz: " + fmt("%.4g", w.value) + " " + unit +
         " vs " + bound_name + " " + fmt("%.4g", w.bound) + " " + unit + ", margin " +
         fmt("%.3g", w.margin) + " " + unit + guard_text(w.sigma, v.guard_sigma, unit);
}

// ---- the limits

LimitVerdict polarity_verdict(const dsp::BodeSummary& s, double guard_sigma) {
  LimitVerdict v = start("polarity", guard_sigma);
  const std::size_t n = std::min(s.low_frequency_hz.size(), s.points.size());
  if (n == 0) {
    v.text = "polarity: no valid low-frequency points, cannot be evaluated";
    return v;
  }
  double phase_sum = 0.0, sigma_sq = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    phase_sum += s.points[i].phase_deg;
    sigma_sq += s.points[i].phase_sigma_deg * s.points[i].phase_sigma_deg;
  }
  const double phase = wrap_deg(phase_sum / static_cast<double>(n));
  const double sigma = std::sqrt(sigma_sq / static_cast<double>(n));
  judge_value(v, phase, kPolarityBoundDeg, kPolarityBoundDeg - std::abs(phase), sigma);
  const std::string where = "low-frequency phase " + fmt("%+.1f", phase) + " deg (" +
                            fmt("%.3g", s.points[0].f_hz) + "-" +
                            fmt("%.3g", s.points[n - 1].f_hz) +
                            " Hz, with the step's mounting sign)";
  if (v.outcome == LimitOutcome::fail)
    v.text = "polarity reversed: " + where +
             ", near 180 deg from the expected 0: the unit's sign or its mounting is reversed";
  else if (v.outcome == LimitOutcome::pass)
    v.text = "polarity right: " + where;
  else
    v.text = "polarity unclear: " + where + " is within the guard of +-90 deg" +
             guard_text(sigma, guard_sigma, "deg");
  return v;
}

LimitVerdict min_bandwidth_verdict(double min_hz, const dsp::BodeSummary& s, double guard_sigma) {
  LimitVerdict v = start("min_bandwidth_hz", guard_sigma);
  if (s.bandwidth_hz) {
    const double sigma = s.bandwidth_sigma_hz.value_or(0.0);
    judge_value(v, *s.bandwidth_hz, min_hz, *s.bandwidth_hz - min_hz, sigma);
    v.text = "bandwidth " + fmt("%.3f", v.measured) + " Hz vs min " + fmt("%.3f", min_hz) +
             " Hz" + guard_text(sigma, guard_sigma, "Hz");
  } else if (s.valid_f_max_hz >= min_hz) {
    // Not reached inside the measured band: the bandwidth is above its top, which is at or
    // above the limit. The margin is a lower bound, with no noise of its own.
    judge_value(v, s.valid_f_max_hz, min_hz, s.valid_f_max_hz - min_hz, 0.0);
    v.text = "-3 dB not reached up to " + fmt("%.3f", s.valid_f_max_hz) +
             " Hz: the bandwidth is above the measured band (min " + fmt("%.3f", min_hz) + " Hz)";
  } else {
    v.text = "bandwidth: -3 dB not reached up to " + fmt("%.3f", s.valid_f_max_hz) +
             " Hz, where the valid points end below the min " + fmt("%.3f", min_hz) +
             " Hz: cannot be evaluated";
  }
  return v;
}

LimitVerdict max_bandwidth_verdict(double max_hz, const dsp::BodeSummary& s, double guard_sigma) {
  LimitVerdict v = start("max_bandwidth_hz", guard_sigma);
  if (s.bandwidth_hz) {
    const double sigma = s.bandwidth_sigma_hz.value_or(0.0);
    judge_value(v, *s.bandwidth_hz, max_hz, max_hz - *s.bandwidth_hz, sigma);
    v.text = "bandwidth " + fmt("%.3f", v.measured) + " Hz vs max " + fmt("%.3f", max_hz) +
             " Hz" + guard_text(sigma, guard_sigma, "Hz");
  } else if (s.valid_f_max_hz >= max_hz) {
    // Not reached up to the limit: the bandwidth is above it.
    v.measured = s.valid_f_max_hz;
    v.bound = max_hz;
    v.margin = max_hz - s.valid_f_max_hz;
    v.set_outcome(LimitOutcome::fail);
    v.text = "-3 dB not reached up to " + fmt("%.3f", s.valid_f_max_hz) +
             " Hz: the bandwidth is above the max " + fmt("%.3f", max_hz) + " Hz";
  } else {
    v.text = "bandwidth: -3 dB not reached up to " + fmt("%.3f", s.valid_f_max_hz) +
             " Hz, where the valid points end below the max " + fmt("%.3f", max_hz) +
             " Hz: cannot be evaluated";
  }
  return v;
}

LimitVerdict phase_verdict(const AcceptanceLimits& limits, const dsp::BodeSummary& s) {
  LimitVerdict v = start("phase_at_bandwidth_deg", limits.guard_sigma);
  const std::string range =
      "[" +
      (limits.phase_at_bandwidth_min_deg ? fmt("%.2f", *limits.phase_at_bandwidth_min_deg)
                                         : "-inf") +
      ", " +
      (limits.phase_at_bandwidth_max_deg ? fmt("%.2f", *limits.phase_at_bandwidth_max_deg)
                                         : "+inf") +
      "] deg";
  if (!s.phase_at_bandwidth_deg) {
    v.text = "phase at bandwidth: -3 dB not reached in the measured band, cannot be evaluated "
             "(range " + range + ")";
    return v;
  }
  const double phase = *s.phase_at_bandwidth_deg;
  double margin = std::numeric_limits<double>::infinity(), bound = 0.0;
  if (limits.phase_at_bandwidth_min_deg && phase - *limits.phase_at_bandwidth_min_deg < margin)
    margin = phase - *limits.phase_at_bandwidth_min_deg, bound = *limits.phase_at_bandwidth_min_deg;
  if (limits.phase_at_bandwidth_max_deg && *limits.phase_at_bandwidth_max_deg - phase < margin)
    margin = *limits.phase_at_bandwidth_max_deg - phase, bound = *limits.phase_at_bandwidth_max_deg;
  const double sigma = s.phase_at_bandwidth_sigma_deg.value_or(0.0);
  judge_value(v, phase, bound, margin, sigma);
  v.text = "phase at bandwidth " + fmt("%.2f", phase) + " deg, range " + range +
           guard_text(sigma, limits.guard_sigma, "deg");
  return v;
}

// limits.gains[i] against the result's gain at its frequency and its sigma (OfflineResult::at:
// the run asks the analysis for each gain limit's frequency).
LimitVerdict gain_verdict(std::size_t i, const GainLimit& g, const OfflineResult& result,
                          double guard_sigma) {
  LimitVerdict v = start("gains[" + std::to_string(i) + "]", guard_sigma);
  const GainAt* at = nullptr;
  for (const auto& a : result.at)
    if (std::abs(a.f_hz - g.f_hz) <= 1e-9 * g.f_hz) at = &a;
  const std::string what = "gain at " + fmt("%g", g.f_hz) + " Hz";
  if (!at || !at->in_band) {
    v.text = what + ": no valid points there, cannot be evaluated";
    return v;
  }
  const double sigma = at->mag_sigma_db;
  const double bound = at->mag_db >= g.mag_db ? g.mag_db + g.tolerance_db : g.mag_db - g.tolerance_db;
  judge_value(v, at->mag_db, bound, g.tolerance_db - std::abs(at->mag_db - g.mag_db), sigma);
  v.text = what + " " + fmt("%.3f", at->mag_db) + " dB vs " + fmt("%.3f", g.mag_db) + " +- " +
           fmt("%.3f", g.tolerance_db) + " dB" + guard_text(sigma, guard_sigma, "dB");
  return v;
}

// Where the valid points in [lo, hi] leave more than kMaskGapSteps analysis steps uncovered
// ("" when they cover it).
std::string mask_gap(const std::vector<double>& f_hz, double lo, double hi,
                     const dsp::BodeOptions& options) {
  if (f_hz.empty()) return "no valid points in " + fmt("%g", lo) + "-" + fmt("%g", hi) + " Hz";
  const double step = options.n_points > 1 && options.f_max_hz > options.f_min_hz
                          ? std::log(options.f_max_hz / options.f_min_hz) / (options.n_points - 1)
                          : std::numeric_limits<double>::infinity();
  const double tolerance = kMaskGapSteps * step;
  const auto gap = [](double a, double b) {
    return "no valid points between " + fmt("%.4g", a) + " and " + fmt("%.4g", b) + " Hz";
  };
  if (std::log(f_hz.front() / lo) > tolerance) return gap(lo, f_hz.front());
  for (std::size_t i = 1; i < f_hz.size(); ++i)
    if (std::log(f_hz[i] / f_hz[i - 1]) > tolerance) return gap(f_hz[i - 1], f_hz[i]);
  if (std::log(hi / f_hz.back()) > tolerance) return gap(f_hz.back(), hi);
  return "";
}

// A spec mask judged at every valid point inside its span; not evaluated (unless a point fails)
// when the valid points do not cover the span.
LimitVerdict mask_verdict(const char* name, const SpecMask& mask, bool phase,
                          const OfflineResult& result, double guard_sigma) {
  LimitVerdict v = start(name, guard_sigma);
  const char* unit = phase ? "deg" : "dB";
  const double lo = mask.front().f_hz, hi = mask.back().f_hz;
  std::vector<double> in_span;
  std::vector<PointJudgement> points;
  for (const auto& p : result.summary.points) {
    if (p.f_hz < lo || p.f_hz > hi) continue;
    in_span.push_back(p.f_hz);
    const double value = phase ? p.phase_deg : p.mag_db;
    const double sigma = phase ? p.phase_sigma_deg : p.mag_sigma_db;
    const auto min = mask_bound_at(mask, p.f_hz, false);
    const auto max = mask_bound_at(mask, p.f_hz, true);
    if (!min && !max) continue;
    PointJudgement j;
    j.point.f_hz = p.f_hz;
    j.point.value = value;
    j.point.sigma = sigma;
    j.point.margin = std::numeric_limits<double>::infinity();
    if (min && value - *min < j.point.margin) j.point.margin = value - *min, j.point.bound = *min;
    if (max && *max - value < j.point.margin) j.point.margin = *max - value, j.point.bound = *max;
    j.outcome = guard_outcome(j.point.margin, sigma, guard_sigma);
    points.push_back(j);
  }
  fold_points(v, points);
  const std::string head = std::string(phase ? "phase" : "magnitude") + " mask " + fmt("%g", lo) +
                           "-" + fmt("%g", hi) + " Hz";
  const std::string gap = mask_gap(in_span, lo, hi, result.options);
  if (points.empty()) {
    v.text = head + ": " + (gap.empty() ? "no point has a bound" : gap) + ", cannot be evaluated";
    return v;
  }
  const WorstPoint& w = *v.worst;
  const char* bound_name = w.bound == mask_bound_at(mask, w.f_hz, true) ? "max" : "min";
  v.text = head + ", " + std::to_string(points.size()) + " points: " +
           worst_text(v, unit, bound_name);
  if (!gap.empty() && v.outcome != LimitOutcome::fail) {
    v.set_outcome(LimitOutcome::not_evaluated);
    v.text += "; " + gap + ": not evaluated there";
  }
  return v;
}

// mag_db - low_frequency_gain_db at every valid point, each with the hypot of its sigma and the
// low-frequency gain's.
LimitVerdict peaking_verdict(double max_db, const dsp::BodeSummary& s, double guard_sigma) {
  LimitVerdict v = start("max_peaking_db", guard_sigma);
  std::vector<PointJudgement> points;
  double peak_db = -std::numeric_limits<double>::infinity(), peak_f_hz = 0.0;
  for (const auto& p : s.points) {
    PointJudgement j;
    j.point.f_hz = p.f_hz;
    j.point.value = p.mag_db - s.low_frequency_gain_db;
    j.point.bound = max_db;
    j.point.margin = max_db - j.point.value;
    j.point.sigma = std::hypot(p.mag_sigma_db, s.low_frequency_gain_sigma_db);
    j.outcome = guard_outcome(j.point.margin, j.point.sigma, guard_sigma);
    if (j.point.value > peak_db) peak_db = j.point.value, peak_f_hz = p.f_hz;
    points.push_back(j);
  }
  fold_points(v, points);
  if (points.empty()) {
    v.text = "peaking: no valid points, cannot be evaluated";
    return v;
  }
  v.text = "peaking above the low-frequency gain: largest " + fmt("%+.3f", peak_db) + " dB at " +
           fmt("%.4g", peak_f_hz) + " Hz over " + fmt("%.4g", s.valid_f_min_hz) + "-" +
           fmt("%.4g", s.valid_f_max_hz) + " Hz; " + worst_text(v, "dB", "max");
  return v;
}

}  // namespace

std::vector<LimitVerdict> judge(const AcceptanceLimits& limits, const OfflineResult& result) {
  const dsp::BodeSummary& s = result.summary;
  const double g = limits.guard_sigma;
  std::vector<LimitVerdict> out;
  if (limits.min_bandwidth_hz) out.push_back(min_bandwidth_verdict(*limits.min_bandwidth_hz, s, g));
  if (limits.phase_at_bandwidth_min_deg || limits.phase_at_bandwidth_max_deg)
    out.push_back(phase_verdict(limits, s));
  for (std::size_t i = 0; i < limits.gains.size(); ++i)
    out.push_back(gain_verdict(i, limits.gains[i], result, g));
  if (limits.max_bandwidth_hz) out.push_back(max_bandwidth_verdict(*limits.max_bandwidth_hz, s, g));
  if (!limits.magnitude_mask.empty())
    out.push_back(mask_verdict("magnitude_mask", limits.magnitude_mask, false, result, g));
  if (!limits.phase_mask.empty())
    out.push_back(mask_verdict("phase_mask", limits.phase_mask, true, result, g));
  if (limits.max_peaking_db) out.push_back(peaking_verdict(*limits.max_peaking_db, s, g));
  out.push_back(polarity_verdict(s, g));
  return out;
}

std::vector<LimitVerdict> judge_coupling(const AcceptanceLimits& limits,
                                         const std::vector<CouplingResult>& coupling) {
  std::vector<LimitVerdict> out;
  if (!limits.max_cross_coupling_pct) return out;
  const double limit = *limits.max_cross_coupling_pct;
  for (const auto& c : coupling) {
    LimitVerdict v = start("max_cross_coupling_pct." + c.axis, limits.guard_sigma);
    std::vector<PointJudgement> points;
    for (const auto& p : c.points) {
      PointJudgement j;
      j.point.f_hz = p.f_hz;
      j.point.value = 100.0 * p.bound;
      j.point.bound = limit;
      j.point.margin = limit - j.point.value;
      j.point.sigma = 100.0 * p.noise_floor;
      j.outcome = guard_outcome(j.point.margin, j.point.sigma, limits.guard_sigma);
      // Hidden by noise: the bound is no measurement of the coupling, so it cannot fail it.
      if (!p.resolved && j.outcome == LimitOutcome::fail) j.outcome = LimitOutcome::indeterminate;
      points.push_back(j);
    }
    fold_points(v, points);
    if (points.empty()) {
      v.text = "cross-axis coupling of " + c.axis + ": no valid points, cannot be evaluated";
    } else {
      v.text = "cross-axis coupling of " + c.axis + " " +
               (c.resolved_points == c.points.size() ? "max " : "at most ") +
               fmt("%.3g", 100.0 * c.bound_max) + " % vs max " + fmt("%g", limit) + " %" +
               (c.resolved_points < c.points.size() ? " (noise floor included where it hides it)"
                                                    : "") +
               "; " + worst_text(v, "%", "max");
    }
    out.push_back(v);
  }
  return out;
}

bool is_unit_defect(const LimitVerdict& v) {
  return v.limit == "polarity" || v.limit.rfind("rest.", 0) == 0;
}

std::string step_verdict(const StepReport& step) {
  if (!step.analysed) return "error";
  bool defect = false, failed = false, invalid = false, retest = false;
  for (const auto& lv : step.verdicts) {
    defect = defect || (lv.outcome == LimitOutcome::fail && is_unit_defect(lv));
    failed = failed || lv.outcome == LimitOutcome::fail;
    invalid = invalid || lv.outcome == LimitOutcome::not_evaluated;
    retest = retest || lv.outcome == LimitOutcome::indeterminate;
  }
  if (defect) return "fail";
  // A measurement that failed its own checks says nothing about the unit's limits.
  if (std::any_of(step.validity.begin(), step.validity.end(),
                  [](const ValidityCheck& c) { return !c.ok; }))
    return "invalid";
  return failed ? "fail" : invalid ? "invalid" : retest ? "retest" : "pass";
}

std::string run_verdict(const std::string& state, const std::vector<StepReport>& steps) {
  // A run that did not finish, or a step without results, has no verdict to give.
  if (state != "done" || steps.empty()) return "error";
  static const char* const kOrder[] = {"fail", "invalid", "retest", "pass"};
  std::size_t worst = 3;
  for (const auto& st : steps) {
    const std::string v = step_verdict(st);
    if (v == "error") return "error";
    for (std::size_t k = 0; k < worst; ++k)
      if (v == kOrder[k]) worst = k;
  }
  return kOrder[worst];
}

}  // namespace sweepbench::daemon
