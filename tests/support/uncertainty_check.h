// Monte Carlo check of the analysis' own uncertainty: many seeds of the same noisy simulated
// recording, each point's error against the exact truth divided by the point's own 1-sigma
// (mag_sigma_db, phase_sigma_deg). For an honest sigma the normalised errors are a unit
// Gaussian: 0.27 % beyond 3 and a median |e| / sigma of 0.674.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "dsp/bode_analyzer.h"

namespace sweepbench::accuracy {

// A noisy scenario: a base file from sim/scenarios/ and a JSON merge patch on it.
struct NoisyScenario {
  std::string label;
  std::string base_file;  // under sim/scenarios/
  nlohmann::json patch;   // RFC 7386 merge patch (seed excluded: set per run)
  double f_min_hz = 1.0;  // analysis band
  double f_max_hz = 180.0;
  double f_lo_hz = 1.2;   // band judged
  double f_hi_hz = 171.0;
};

// The noisy scenarios of the accuracy suite (docs/analysis.md "Honest uncertainty").
const std::vector<NoisyScenario>& noisy_scenarios();

struct SigmaStats {
  std::size_t points = 0;           // normalised errors counted (magnitude and phase each)
  double beyond_3_sigma_mag = 0.0;  // fraction of points with |error| > 3 sigma
  double beyond_3_sigma_phase = 0.0;
  double median_ratio_mag = 0.0;    // median |error| / sigma
  double median_ratio_phase = 0.0;
  double worst_ratio_mag = 0.0;
  double worst_ratio_phase = 0.0;
  double max_mag_error_db = 0.0;    // over every seed
  double max_phase_error_deg = 0.0;
  struct Worst {
    double f_hz, error, sigma;
  };
  std::vector<Worst> worst_mag;
  Worst largest_mag{0.0, 0.0, 0.0};  // the largest |error|  // the largest |error| / sigma, up to 5, magnitude (dB)
  // Every judged point's |error| (all seeds), and the lowest of the seeds' highest valid
  // frequencies: what a comparison of maxima on the band both methods cover needs.
  struct PointAbsError {
    double f_hz, mag_db, phase_deg;
  };
  std::vector<PointAbsError> errors;
  double valid_f_max_hz = 0.0;
  // The largest errors at or below f_hi_hz: {magnitude dB, phase deg}.
  std::pair<double, double> maxima_up_to(double f_hi_hz) const;
  // The bandwidth and the phase there, normalised by their own sigma, one per seed with both.
  std::vector<double> bandwidth_ratios;
  std::vector<double> phase_at_bandwidth_ratios;
};

// Runs `seeds` recordings (seed = first_seed + i) of the scenario with the given options'
// method and windows (the band is the scenario's) and gathers the statistics.
SigmaStats monte_carlo(const NoisyScenario& scenario, const dsp::BodeOptions& options, int seeds,
                       std::uint64_t first_seed = 1000);

// The comparator of the noise-optimal windows: the same-instant ratio with a fixed w0 = 12
// window and no envelope correction's window choice (everything else as the analyser's).
dsp::BodeOptions fixed_window_comparator();

std::string format_sigma_stats(const std::string& label, const SigmaStats& s);

}  // namespace sweepbench::accuracy
