#include "daemon/report/verdict.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "daemon/report/report.h"
#include "daemon/report/report_text.h"

namespace sweepbench::daemon {

namespace {

using report_detail::fmt;

LimitVerdict bandwidth_verdict(double min_bandwidth_hz, const dsp::BodeSummary& s) {
  LimitVerdict v;
  v.limit = "min_bandwidth_hz";
  if (s.bandwidth_hz) {
    v.evaluated = true;
    v.measured = *s.bandwidth_hz;
    v.margin = *s.bandwidth_hz - min_bandwidth_hz;
    v.pass = v.margin >= 0;
    v.text = "bandwidth " + fmt("%.3f", v.measured) + " Hz vs min " +
             fmt("%.3f", min_bandwidth_hz) + " Hz";
  } else {
    // Not reached inside the analysed band: it is above the band's top, which is above the
    // limit (test_config checks that), so the limit is met with at least that margin.
    v.evaluated = true;
    v.measured = s.valid_f_max_hz;
    v.margin = s.valid_f_max_hz - min_bandwidth_hz;
    v.pass = v.margin >= 0;
    v.text = "-3 dB not reached up to " + fmt("%.3f", s.valid_f_max_hz) + " Hz (min " +
             fmt("%.3f", min_bandwidth_hz) + " Hz)";
  }
  return v;
}

LimitVerdict phase_verdict(const AcceptanceLimits& limits, const dsp::BodeSummary& s) {
  LimitVerdict v;
  v.limit = "phase_at_bandwidth_deg";
  if (s.phase_at_bandwidth_deg) {
    v.evaluated = true;
    v.measured = *s.phase_at_bandwidth_deg;
    double margin = std::numeric_limits<double>::infinity();
    if (limits.phase_at_bandwidth_min_deg)
      margin = std::min(margin, v.measured - *limits.phase_at_bandwidth_min_deg);
    if (limits.phase_at_bandwidth_max_deg)
      margin = std::min(margin, *limits.phase_at_bandwidth_max_deg - v.measured);
    v.margin = margin;
    v.pass = margin >= 0;
    v.text = "phase at bandwidth " + fmt("%.2f", v.measured) + " deg, range [" +
             (limits.phase_at_bandwidth_min_deg ? fmt("%.2f", *limits.phase_at_bandwidth_min_deg)
                                                : "-inf") +
             ", " +
             (limits.phase_at_bandwidth_max_deg ? fmt("%.2f", *limits.phase_at_bandwidth_max_deg)
                                                : "+inf") +
             "] deg";
  } else {
    v.text = "phase at bandwidth: -3 dB not reached in the analysed band, cannot be evaluated";
  }
  return v;
}

// limits.gains[i] against the result's gain at its frequency (OfflineResult::at: the run asks
// the analysis for each gain limit's frequency).
LimitVerdict gain_verdict(std::size_t i, const GainLimit& g, const OfflineResult& result) {
  LimitVerdict v;
  v.limit = "gains[" + std::to_string(i) + "]";
  const GainAt* at = nullptr;
  for (const auto& a : result.at)
    if (std::abs(a.f_hz - g.f_hz) <= 1e-9 * g.f_hz) at = &a;
  if (at && at->in_band) {
    v.evaluated = true;
    v.measured = at->mag_db;
    v.margin = g.tolerance_db - std::abs(at->mag_db - g.mag_db);
    v.pass = v.margin >= 0;
    v.text = "gain at " + fmt("%g", g.f_hz) + " Hz " + fmt("%.3f", at->mag_db) + " dB vs " +
             fmt("%.3f", g.mag_db) + " +- " + fmt("%.3f", g.tolerance_db) + " dB";
  } else {
    v.text = "gain at " + fmt("%g", g.f_hz) + " Hz: no valid points there, cannot be evaluated";
  }
  return v;
}

}  // namespace

std::vector<LimitVerdict> judge(const AcceptanceLimits& limits, const OfflineResult& result) {
  std::vector<LimitVerdict> out;
  if (limits.min_bandwidth_hz)
    out.push_back(bandwidth_verdict(*limits.min_bandwidth_hz, result.summary));
  if (limits.phase_at_bandwidth_min_deg || limits.phase_at_bandwidth_max_deg)
    out.push_back(phase_verdict(limits, result.summary));
  for (std::size_t i = 0; i < limits.gains.size(); ++i)
    out.push_back(gain_verdict(i, limits.gains[i], result));
  return out;
}

std::vector<LimitVerdict> judge_coupling(const AcceptanceLimits& limits,
                                         const std::vector<CouplingResult>& coupling) {
  std::vector<LimitVerdict> out;
  if (!limits.max_cross_coupling_pct) return out;
  const double limit = *limits.max_cross_coupling_pct;
  for (const auto& c : coupling) {
    LimitVerdict v;
    v.limit = "max_cross_coupling_pct." + c.axis;
    if (c.points.empty()) {
      v.text = "cross-axis coupling of " + c.axis + ": no valid points, cannot be evaluated";
    } else {
      v.evaluated = true;
      v.measured = 100.0 * c.bound_max;
      v.margin = limit - v.measured;
      v.pass = v.margin >= 0;
      v.text =
          "cross-axis coupling of " + c.axis + " " +
          (c.resolved_points == c.points.size() ? "max " : "at most ") + fmt("%.3g", v.measured) +
          " % vs max " + fmt("%g", limit) + " %" +
          (c.resolved_points < c.points.size() ? " (noise floor included where it hides it)" : "");
    }
    out.push_back(v);
  }
  return out;
}

std::string run_verdict(const std::string& state, const std::vector<StepReport>& steps) {
  // A run that did not finish, or a step without results, has no verdict to give.
  if (state != "done" || steps.empty()) return "error";
  bool all_pass = true;
  for (const auto& st : steps) {
    if (!st.analysed) return "error";
    for (const auto& lv : st.verdicts) all_pass = all_pass && lv.pass;
  }
  return all_pass ? "pass" : "fail";
}

}  // namespace sweepbench::daemon
