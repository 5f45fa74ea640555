// Offline analysis of a reference and a response recording: the engine behind
// `sweepbench analyze` (DESIGN.md), also used on a run directory.
//
// Each stream gets a clock model first (dsp/clock_model.h): sample indices are inferred from the
// timestamps (gaps become missing samples), a robust line index -> time is fitted, and the
// analysis runs on the model times, never on the raw (jittery) timestamps.
#pragma once

#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "daemon/record/csv_stream.h"
#include "dsp/bode_analyzer.h"
#include "dsp/bode_metrics.h"
#include "dsp/clock_model.h"
#include "dsp/reference_quality.h"
#include "dsp/scalogram.h"

namespace sweepbench::daemon {

struct StreamSummary {
  std::string path;
  std::size_t samples = 0;
  std::size_t lost = 0;          // empty slots found between samples
  double rate_hz = 0.0;          // fitted
  double period_s = 0.0;
  double jitter_s = 0.0;         // of the timestamps around the model
  double offset_uncertainty_s = 0.0;  // 1 sigma of the clock line at t_ref_s
  double period_uncertainty_s = 0.0;  // 1 sigma of the fitted period
  double t_ref_s = 0.0;               // where the line's offset is known best (its centroid)
  double t_first_s = 0.0;
  double t_last_s = 0.0;
  std::size_t clock_steps = 0;
  // "strobe", "kernel", "host_arrival", "iio_timestamp" (run directories) or "csv" (files).
  std::string time_basis;
  // (fitted period / nominal - 1) 1e6, when the device's nominal rate is known.
  std::optional<double> drift_ppm;

  // 1 sigma of the clock model's time at t_s (offset and period uncertainty).
  double time_sigma_s(double t_s) const;
};

struct GainAt {
  double f_hz = 0.0;
  bool in_band = false;
  double mag_db = 0.0;
  double phase_deg = 0.0;
  double mag_sigma_db = 0.0;  // 1 sigma (dsp::GainPhase)
  double phase_sigma_deg = 0.0;
};

// The table's motion as the reference saw it at the valid Bode points (dsp/reference_quality.h
// motion_at_points, with a window of w0 = kMotionW0).
inline constexpr double kMotionW0 = 6.0;

struct OfflineResult {
  dsp::BodeOptions options;
  dsp::BodeSummary summary;
  StreamSummary reference;
  StreamSummary response;
  std::vector<GainAt> at;
  // The picture of the sweep for the reports: |W| of the response (deg/s) over its whole span x
  // [f_min, f_max] (dsp/scalogram.h defaults: 200 x 60, w0 = 8). Empty when not computed.
  dsp::Scalogram scalogram;
  // 1 sigma of the phase at the bandwidth that the two clock models leave: 360 f_bw times
  // their combined time sigma when the sweep passed f_bw. Statistical only: an arrival time
  // basis also carries the run-to-run change of the least latency (docs/timing.md).
  std::optional<double> timing_phase_sigma_at_bandwidth_deg;
  // The part of [options.f_min_hz, options.f_max_hz] the sweep in the data covers (the whole
  // of it unless BandCoverage::overlap cut it), and the band the tracker saw the sweep span.
  double covered_f_min_hz = 0.0;
  double covered_f_max_hz = 0.0;
  double swept_f_min_hz = 0.0;
  double swept_f_max_hz = 0.0;
  // One per summary point (same index): the reference's amplitude and harmonics there.
  std::vector<dsp::MotionAtPoint> motion;
  // The instants of the sweep tracker's first and last knot: where the reference's motion
  // begins and ends (a few periods inside), on the streams' common clock.
  double motion_first_s = 0.0;
  double motion_last_s = 0.0;
  bool band_cut() const {
    return covered_f_min_hz > options.f_min_hz || covered_f_max_hz < options.f_max_hz;
  }
};

// A stream on its model grid: values[i] at grid.t0_s + i * grid.dt_s, NaN where lost.
struct GriddedStream {
  dsp::StreamGrid grid;
  std::vector<double> values;
  StreamSummary summary;
};

// Fits the clock model and lays the samples on the model grid. Throws InputError naming the
// stream's path when its timestamps are not a uniform stream.
GriddedStream grid_stream(const TimedStream& stream);

// What to do with a sweep in the data that covers only part of [f_min, f_max]:
//   require  throw InputError naming the file and the band the sweep covers (the daemon: its
//            test config's band is what a verdict needs);
//   overlap  analyse the overlap; the points outside it are rejected with the reason "outside
//            the sweep in this recording (it covers A-B Hz)" and OfflineResult::covered_*_hz say
//            what was analysed (`sweepbench analyze` without --require-band).
// No recognisable sweep, or no overlap at all, throws InputError either way.
enum class BandCoverage { require, overlap };

// Runs the analysis and the response's scalogram. Throws InputError (naming the file) when the
// reference's sweep does not cover [f_min, f_max] (see BandCoverage) or the response does not
// span the instants that range was swept.
OfflineResult analyze_recordings(const TimedStream& reference, const TimedStream& response,
                                 const dsp::BodeOptions& options,
                                 const std::vector<double>& at_hz = {},
                                 BandCoverage coverage = BandCoverage::require);

// The analysis proper, on streams already on their model grids (analyze_recordings grids CSV
// streams with grid_stream; a run directory grids by device counters, daemon/analysis/run_analysis.h).
// summary.path names each stream in errors; summary.t_first_s/t_last_s are the span of its
// samples on the common clock.
OfflineResult analyze_gridded(const GriddedStream& reference, const GriddedStream& response,
                              const dsp::BodeOptions& options,
                              const std::vector<double>& at_hz = {},
                              BandCoverage coverage = BandCoverage::require);

// ---- cross-axis coupling: a channel not aligned with the table, against the same reference.
// ratio = |response of the cross axis| / |table rate| at each Bode point (the same analysis as
// the sensitive axis, with no SNR cut). A point's snr_db combines the reference's relative noise
// and the response's (dsp/bode_analyzer.cpp fill_quality); the reference's part is taken from
// the sensitive axis' point at the same frequency (whose own response noise is far smaller), so
// the noise floor, in the ratio's unit, is ratio * sqrt(rel^2 - rel_ref^2) with rel =
// 10^(-snr_db / 20): the cross channel's noise relative to the table rate (the reference's part
// is a relative error of the ratio, not a floor; at the low end of a sweep it is mostly leakage
// of the swept signal into the probes). Its local value is the median over the point and its 4
// neighbours on each side (one probe is a poor estimate). A point resolves the coupling when ratio
// >= 4 x the local floor (12 dB: pure noise reaches that with a probability of about 1e-7 per
// point); else the coupling there is only bounded: bound = ratio + 3 x floor. Resolved points have
// bound = ratio.
struct CouplingPoint {
  double f_hz = 0.0;
  double ratio = 0.0;
  double noise_floor = 0.0;  // local (median) floor
  double snr_db = 0.0;
  bool resolved = false;
  double bound = 0.0;
};

struct CouplingAt {
  double f_hz = 0.0;
  bool in_band = false;  // inside the points' range
  CouplingPoint value;   // interpolated linearly in log f
};

struct CouplingResult {
  std::string axis;  // "x", "y" or "z"
  double band_f_min_hz = 0.0;
  double band_f_max_hz = 0.0;
  std::vector<CouplingPoint> points;  // in the band, increasing f
  std::vector<CouplingAt> at;
  std::optional<CouplingPoint> max;  // the largest resolved ratio in the band
  double bound_max = 0.0;            // the largest bound in the band: coupling <= this
  double noise_floor_median = 0.0;   // over the band
  std::size_t resolved_points = 0;
};

inline constexpr double kCouplingResolvedFactor = 4.0;
inline constexpr double kCouplingBoundSigmas = 3.0;

// The coupling of `cross` (a cross axis' rate on its model grid) over the sensitive axis' valid
// band, `sensitive` being that axis' analysis of the same step. A cross axis that is exactly zero
// gives ratio 0 (the analyser calls such a point "no reference signal"; inside the sensitive
// axis' valid band the reference is there). Throws InputError as analyze_gridded.
CouplingResult analyze_coupling(const GriddedStream& reference, const GriddedStream& cross,
                                const dsp::BodeOptions& options, const std::string& axis,
                                const dsp::BodeSummary& sensitive,
                                const std::vector<double>& at_hz = {});
// {"axis", "relative_to": "table rate", "band_hz", "points", "resolved_points",
//  "noise_floor_pct" (median), "max": {"f_hz", "ratio_pct", "ratio_db"} or null, "bound_pct",
//  "bound_db", "at": [{"f_hz", "ratio_pct", "ratio_db", "noise_floor_pct", "resolved",
//  "bound_pct"}], "curve": {"f_hz", "ratio_pct", "noise_floor_pct", "resolved"}, "statement"}
// ratio_db is 20 log10 ratio (null for an exact 0).
nlohmann::json coupling_to_json(const CouplingResult& result);

// The fields of `sweepbench analyze`'s JSON (DESIGN.md), plus "scalogram" (null when empty):
//   {"quantity": "response rate", "unit": "dB re 1 deg/s", "w0", "t_s": [columns],
//    "f_hz": [rows], "mag_db": [[row of f_hz[0] over t_s], ...], "floor_db"}
// mag_db is 20 log10 |W| rounded to 0.1 dB, or floor_db (120 dB below the largest cell) where
// that is lower; t_s are the columns' instants on the streams' common clock, to the ms; f_hz
// to 5 digits.
nlohmann::json result_to_json(const OfflineResult& result);
// The scalogram part alone (null for an empty scalogram).
nlohmann::json scalogram_json(const dsp::Scalogram& scalogram);
// bode.csv: f_hz,mag_db,phase_deg,snr_db,mag_sigma_db,phase_sigma_deg,t_s,w0
std::string bode_csv(const dsp::BodeSummary& summary);

}  // namespace sweepbench::daemon
