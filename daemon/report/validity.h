// Is the measurement itself good? A step's validity checks (docs/daemon.md "Validity checks")
// against the bench's ValidityLimits (bench config "validity"), and the unit at rest before the
// sweep (test config sweep.rest_s) judged against its limits.
//
// A fixture or measurement problem must never reject a good unit: a step that fails a validity
// check is "invalid" (verdict.h step_verdict), and its limits are reported but not trusted. The
// checks, each with its measured value, limit and unit:
//   tracking_error_pct   max over the valid points, away from the table's fade in and out
//                        (validity.table_ramp_s plus 3 window sigmas from the motion's first
//                        and last instant), of |A_ref / A_cmd - 1| x 100: the reference's
//                        amplitude (offline_analysis.h OfflineResult::motion) against the commanded angle
//                        amplitude at the point's frequency (test config sweep/amplitude)
//   thd_pct              max over the valid points of the reference's THD (harmonics 2-5)
//   low_snr_points_pct   analysis points inside the analysis band rejected for their SNR, in %
//                        of all the band's points
//   lost_samples         slots missing from the reference's and the response's clock grids
//   clock_residual_us    the larger of the two streams' timestamp residual around its clock
//                        model (robust sigma)
// The covered band is judged by the limits themselves (a limit with no valid points where it
// applies is not evaluated, which also makes the step invalid).
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "daemon/analysis/offline_analysis.h"
#include "daemon/config/bench_config.h"
#include "daemon/config/test_config.h"
#include "daemon/report/verdict.h"
#include "dsp/rest_noise.h"

namespace sweepbench::daemon {

struct ValidityCheck {
  std::string check;  // "tracking_error_pct", "thd_pct", ... (above)
  bool ok = false;
  bool evaluated = false;  // false: nothing to judge (no points away from the ramps); ok then
  double measured = 0.0;
  double limit = 0.0;
  std::string unit;              // "%", "samples", "us"
  std::optional<double> f_hz;    // the worst point's frequency (per-point checks)
  std::string text;              // one line for humans
};

std::vector<ValidityCheck> check_validity(const ValidityLimits& limits, const SweepPlan& sweep,
                                          const OfflineResult& result);

// One IMU axis at rest (the table still, before the sweep).
struct AxisRest {
  int axis = 0;
  dsp::RestNoise noise;  // deg/s; noise_density in deg/s/sqrt(Hz)
};

// limits.max_bias_dps ("rest.max_bias_dps.<axis>": |bias| with bias_sigma), 
// limits.max_noise_density_dps_per_rthz and limits.min_noise_density_dps_per_rthz
// ("rest.max_noise_density_dps_per_rthz.<axis>", "rest.min_..."), each axis, by the guard rule;
// a stuck axis fails the minimum whatever the guard. Empty without those limits.
std::vector<LimitVerdict> judge_rest(const AcceptanceLimits& limits,
                                     const std::vector<AxisRest>& rest);

// The rest window's samples of every axis on their counter grid: values[axis][i] at counter
// first + i (NaN where a counter is missing); rate_hz from the counters' span over the
// arrival times, or nominal_rate_hz when given.
struct RestCapture {
  std::vector<double> values[3];
  double rate_hz = 0.0;
};

// Each axis' RestNoise over [f_lo_hz, f_hi_hz] (clipped below the capture's Nyquist). Throws
// std::invalid_argument naming the problem (too few samples).
std::vector<AxisRest> analyse_rest(const RestCapture& capture, double f_lo_hz, double f_hi_hz);

}  // namespace sweepbench::daemon
