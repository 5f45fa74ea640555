// Figures of merit from a Bode curve, and the same figures computed exactly from an analytic
// frequency response (the simulator's truth), with one definition for both.
//
// Definitions (also in docs/analysis.md):
//  - Phase is unwrapped point to point from the lowest valid point, which is put in (-180, 180].
//  - Low-frequency gain: mean of mag_db over the valid points within a factor lf_span (1.25) of
//    the lowest valid point's frequency. Those frequencies are kept so truth uses the same ones.
//  - -3 dB bandwidth: the lowest frequency at which the magnitude has fallen 3 dB below the
//    low-frequency gain, interpolated by a local cubic in log f through the four points around
//    the first crossing. Not reached: none.
//  - Gain and phase at a requested frequency: the same local cubic.
#pragma once

#include <complex>
#include <functional>
#include <optional>
#include <span>
#include <vector>

#include "dsp/bode_analyzer.h"

namespace sweepbench::dsp {

struct BodeSummary {
  std::vector<BodePoint> points;    // valid points, increasing f, phase unwrapped
  std::vector<BodePoint> rejected;  // points that failed a validity check (reason set)
  double low_frequency_gain_db = 0.0;
  double low_frequency_gain_sigma_db = 0.0;  // 1 sigma (noise, from the points' own sigmas)
  std::vector<double> low_frequency_hz;  // frequencies that defined it
  std::optional<double> bandwidth_hz;
  std::optional<double> phase_at_bandwidth_deg;
  // 1 sigma of the two, from the points' sigmas: the magnitude's noise at the crossing (and the
  // low-frequency gain's) over the curve's slope there; the phase's own noise plus the phase
  // slope times the bandwidth's sigma. Set with bandwidth_hz.
  std::optional<double> bandwidth_sigma_hz;
  std::optional<double> phase_at_bandwidth_sigma_deg;
  double valid_f_min_hz = 0.0;
  double valid_f_max_hz = 0.0;
};

inline constexpr double kLowFrequencySpan = 1.25;

BodeSummary summarise_bode(std::vector<BodePoint> points, double lf_span = kLowFrequencySpan);

struct GainPhase {
  double mag_db = 0.0;
  double phase_deg = 0.0;
  double mag_sigma_db = 0.0;  // 1 sigma, interpolated from the neighbouring points' own
  double phase_sigma_deg = 0.0;
};

// Local cubic interpolation of a summarised (unwrapped, sorted) curve; none outside its range.
std::optional<GainPhase> interpolate_bode(std::span<const BodePoint> points, double f_hz);

// ---- exact counterparts on an analytic response --------------------------------------------
using FrequencyResponse = std::function<std::complex<double>(double f_hz)>;

// Mean of 20 log10 |H| over the given frequencies.
double exact_low_frequency_gain_db(const FrequencyResponse& h, std::span<const double> f_hz);
// Phase of H in degrees, unwrapped continuously from f_from_hz (where it is put in (-180, 180])
// up to each of the increasing frequencies f_hz.
std::vector<double> exact_unwrapped_phase_deg(const FrequencyResponse& h, double f_from_hz,
                                              std::span<const double> f_hz);
// Lowest f in [f_lo, f_hi] where |H| dB = lf_gain_db - 3, to 1e-10 relative; none if not reached.
std::optional<double> exact_bandwidth_hz(const FrequencyResponse& h, double lf_gain_db,
                                         double f_lo_hz, double f_hi_hz);

}  // namespace sweepbench::dsp
