// Bench calibration (docs/timing.md): a run recorded with a reference IMU of known response
// measures the delay the bench leaves in the phase, and the bench config is corrected by it.
//
// The measured response of the reference IMU is H_known(f) exp(-j 2 pi f tau): tau is what the
// bench's time base does not account for (transport latency left in an arrival time basis, an
// IMU's strobe convention, an ADC filter delay). It is fitted, weighted by each Bode point's
// phase sigma, through the origin over the valid band: e(f) = -360 f tau. The correction goes to
// the setting that owns it: imu.latency_s for an arrival or kernel time basis, gpio.
// strobe_offset_s for a strobe time basis.
#pragma once

#include <complex>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>

#include "dsp/bode_analyzer.h"

namespace sweepbench::daemon {

struct KnownResponse {
  std::string name;
  std::function<std::complex<double>(double)> h;  // of f_hz
};
// H = 1: an ideal rate sensor stamped at its sample instant (benchsim's "ideal" model with
// average 1).
KnownResponse ideal_response();
// A table {"points": [{"f_hz","mag_db","phase_deg"}...]} (or benchsim's truth.json, whose
// "imu_points" are used), interpolated linearly in log f. Throws InputError naming the file.
KnownResponse load_known_response(const std::string& file);

struct CalibrationResult {
  double residual_delay_s = 0.0;  // tau
  double uncertainty_s = 0.0;     // 1 sigma of tau, from the fit's residuals
  double phase_rms_deg = 0.0;     // of the residuals after the fit
  double mag_mean_db = 0.0;       // mean magnitude error (a gain problem, not timing)
  std::size_t points = 0;
  double f_lo_hz = 0.0;
  double f_hi_hz = 0.0;
  std::string time_basis;         // of the response stream
  std::string setting;            // "imu.latency_s" or "gpio.strobe_offset_s"
  double setting_before_s = 0.0;  // as recorded in the run
  double setting_after_s = 0.0;   // before + tau
};

// Analyses run_dir (as `sweepbench analyze --run`) and fits tau against `known`. Throws
// InputError for a bad run, too few valid points, or a fit that does not fit (phase residual
// rms over 1 deg: the reference IMU is not the known one, or the time base steps).
CalibrationResult calibrate_run(const std::string& run_dir, const KnownResponse& known,
                                const dsp::BodeOptions& options);
nlohmann::json to_json(const CalibrationResult& r);

// Rewrites the bench config file with the calibrated setting (everything else unchanged).
void apply_calibration(const std::string& bench_file, const CalibrationResult& r);

}  // namespace sweepbench::daemon
