// Accuracy against exact truth: a Bode summary compared with the simulator's analytic whole-chain
// response, point by point and for the -3 dB bandwidth and the phase there (one definition for
// both sides: dsp/bode_metrics.h). Used by the accuracy suite and by the main job's report.
#pragma once

#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "daemon/analysis/offline_analysis.h"
#include "dsp/bode_metrics.h"
#include "sim/recording.h"

namespace sweepbench::accuracy {

struct PointError {
  double f_hz = 0.0;
  double true_mag_db = 0.0;
  double mag_db = 0.0;
  double true_phase_deg = 0.0;
  double phase_deg = 0.0;
};

struct AccuracyResult {
  std::vector<PointError> points;  // within [f_lo, f_hi]
  double max_mag_error_db = 0.0;
  double max_phase_error_deg = 0.0;
  double rms_mag_error_db = 0.0;
  double rms_phase_error_deg = 0.0;
  double true_low_frequency_gain_db = 0.0;
  std::optional<double> bandwidth_hz;
  std::optional<double> true_bandwidth_hz;
  std::optional<double> phase_at_bandwidth_deg;
  std::optional<double> true_phase_at_bandwidth_deg;
  double bandwidth_error_percent() const;
  double phase_at_bandwidth_error_deg() const;
};

// The exact truth a recording of this scenario implies (without simulating it).
sim::Truth truth_of(const sim::Scenario& scenario);

AccuracyResult compare_with_truth(const dsp::BodeSummary& summary, const sim::Truth& truth,
                                  double f_lo_hz, double f_hi_hz);

// The recording's streams as the CSV reader would give them.
daemon::TimedStream to_stream(const std::vector<sim::TimedValue>& samples, const std::string& name);
// Runs the offline analysis (clock fits, streaming analyser, metrics) on a recording.
daemon::OfflineResult analyze_recording(const sim::Recording& recording,
                                        const dsp::BodeOptions& options);
// Reads the summary back from `sweepbench analyze --json` output.
dsp::BodeSummary summary_from_json(const nlohmann::json& j);

// PAPER.md Table 1: f, theory dB, the paper's estimate dB, its relative error %.
struct PaperRow {
  double f_hz, theory_db, estimate_db, relative_error_percent;
};
const std::vector<PaperRow>& paper_table1();

// The main job's table: truth (whole chain), ours, the paper method's, and the paper's own.
std::string format_table1(const dsp::BodeSummary& ours, const dsp::BodeSummary* paper_method,
                          const sim::Truth& truth);
std::string format_summary(const char* label, const AccuracyResult& r);

}  // namespace sweepbench::accuracy
