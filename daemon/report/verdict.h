// The verdicts: a step's results judged against the test's acceptance limits
// (daemon/config/test_config.h AcceptanceLimits), one LimitVerdict per limit, the step's verdict
// from its limits' and the run's from its steps'. Rendering them is report.json's and
// report.html's business (daemon/report/report.h).
//
// Guard band. Every limit is judged on a margin (> 0 inside the limit, in the limit's unit: Hz,
// deg, dB or %) and the 1-sigma uncertainty of its measured value in the same unit (the Bode
// points' mag_sigma_db / phase_sigma_deg, the summary's low_frequency_gain_sigma_db,
// bandwidth_sigma_hz, phase_at_bandwidth_sigma_deg). With g = limits.guard_sigma:
//   pass           margin >= g x sigma   (inside by at least the guard; margin 0 passes at g 0)
//   fail           margin <= -g x sigma  (outside by at least the guard)
//   indeterminate  in between: the measurement cannot tell; the unit is to be measured again
//   not_evaluated  the limit could not be judged (no valid points where it applies, bandwidth
//                  not reached where a phase at bandwidth is asked): a fixture or measurement
//                  problem, never a reason to reject the unit
// A limit judged at many points (the masks, peaking, coupling) judges each point so and is
// fail when one point fails, else indeterminate when one is, else pass; its worst point is the
// one with the worst outcome, and among those the least margin.
//
// Step verdict: a unit defect the fixture cannot cause ("polarity" or a "rest.*" limit failing)
// is "fail"; else a failed validity check (validity.h: the measurement itself is bad) is
// "invalid" whatever the limits say; else fail > invalid > retest > pass: "fail" when a limit
// fails, else "invalid" when one was not evaluated, else "retest" when one is indeterminate,
// else "pass". A run's verdict
// is its steps' by the same order, "error" when it did not finish or a step was not analysed.
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include "daemon/analysis/offline_analysis.h"
#include "daemon/config/test_config.h"

namespace sweepbench::daemon {

enum class LimitOutcome { pass, fail, indeterminate, not_evaluated };

// "pass", "fail", "indeterminate", "not_evaluated" (report.json "outcome").
const char* to_string(LimitOutcome outcome);

// The guard-band rule above for one margin and its sigma (both in the limit's unit).
LimitOutcome guard_outcome(double margin, double sigma, double guard_sigma);

// The point of a many-point limit that decides its outcome.
struct WorstPoint {
  double f_hz = 0.0;
  double value = 0.0;   // measured there, in the limit's unit
  double bound = 0.0;   // the bound it was judged against there (the nearer one of two)
  double margin = 0.0;  // > 0 inside
  double sigma = 0.0;   // 1 sigma of value
};

// One limit applied to one step's result. `pass` is outcome == pass and `evaluated` is
// outcome != not_evaluated (set together by set_outcome). measured, bound, margin and sigma are
// the worst point's for a many-point limit; meaningless when not evaluated.
struct LimitVerdict {
  // "polarity", "min_bandwidth_hz", "max_bandwidth_hz", "phase_at_bandwidth_deg", "gains[0]",
  // "magnitude_mask", "phase_mask", "max_peaking_db", "max_cross_coupling_pct.y"
  std::string limit;
  LimitOutcome outcome = LimitOutcome::not_evaluated;
  bool pass = false;
  bool evaluated = false;
  double measured = 0.0;
  double bound = 0.0;
  double margin = 0.0;
  double sigma = 0.0;
  double guard_sigma = 0.0;
  std::optional<WorstPoint> worst;  // many-point limits
  std::size_t points_judged = 0;    // many-point limits: the points inside its span
  std::string text;                 // one line for humans

  void set_outcome(LimitOutcome o) {
    outcome = o;
    pass = o == LimitOutcome::pass;
    evaluated = o != LimitOutcome::not_evaluated;
  }
};

// Every limit of `limits` against one step's result (whose response already carries the step's
// mounting sign), and the always-on "polarity" check last: the phase of the low-frequency
// points (summary.low_frequency_hz) wrapped to (-180, 180] must be within +-90 deg of 0 (the
// margin is 90 - |phase|, its sigma the rms of those points' phase sigmas); a unit whose sign
// is reversed (near 180 deg) fails with "polarity reversed".
std::vector<LimitVerdict> judge(const AcceptanceLimits& limits, const OfflineResult& result);
// limits.max_cross_coupling_pct against each cross axis ("max_cross_coupling_pct.<axis>"),
// judged per point: the point's bound (offline_analysis.h CouplingPoint::bound, %) against the
// limit with its noise floor as sigma. A point whose coupling is hidden by noise (not resolved)
// gives only a bound, so it can make the limit indeterminate, never fail. A cross axis without
// points is not evaluated. Empty without that limit.
std::vector<LimitVerdict> judge_coupling(const AcceptanceLimits& limits,
                                         const std::vector<CouplingResult>& coupling);

struct StepReport;  // daemon/report/report.h

// "polarity" and the unit at rest's "rest.*" limits: a failure is the unit's, never the fixture's.
bool is_unit_defect(const LimitVerdict& v);

// A step's verdict (report.json steps[].verdict): "fail", "invalid", "retest" or "pass" by the
// order above; "error" when the step was not analysed.
std::string step_verdict(const StepReport& step);

// The run's verdict (report.json "verdict"): "error" when the run did not finish (state not
// "done"), has no steps or a step without results; else the worst of its steps' verdicts by
// fail > invalid > retest > pass.
std::string run_verdict(const std::string& state, const std::vector<StepReport>& steps);

}  // namespace sweepbench::daemon
