// `sweepbench plan`: the shortest sweep that meets a test's accuracy need (docs/plan.md).
//
// Each candidate duration is predicted by doing what a real run of that duration would do: the
// test's sweep (law, band, pre/post-roll, amplitude; the candidate's duration) is simulated in
// process with the unit model's chain and noise and the bench's reference (sim::
// simulate_recording), the bench's known latencies are subtracted, and the recording is
// analysed, judged and checked exactly as the daemon's analysing state does (analyze_gridded
// with the test's analysis plan, judge(), check_validity()). Each limit's predicted sigma is the
// sigma the analyser reports for it on that recording: its own propagation of the noise it
// measured there, not a separate formula.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "daemon/analysis/offline_analysis.h"
#include "daemon/config/bench_config.h"
#include "daemon/config/test_config.h"
#include "daemon/plan/unit_model.h"
#include "daemon/report/validity.h"
#include "daemon/report/verdict.h"
#include "sim/recording.h"

namespace sweepbench::daemon::plan {

struct PlanInputs {
  TestConfig test;
  ValidityLimits validity;     // the bench's
  double imu_latency_s = 0.0;  // the bench's known latencies, subtracted as the daemon does
  double adc_latency_s = 0.0;
  UnitModel model;
};

// The inputs of a test, a bench and a unit model.
PlanInputs make_inputs(const TestConfig& test, const BenchConfig& bench, const UnitModel& model);

// One synthetic recording analysed as the daemon would.
struct SyntheticRun {
  OfflineResult result;
  std::vector<LimitVerdict> verdicts;  // judge(test.limits, result)
  std::vector<ValidityCheck> validity;
  std::optional<sim::Truth> truth;
};

// Throws PlanError when the scenario is rejected; InputError when the analysis cannot run (the
// band not covered, no sweep found): the candidate is then "not analysed".
SyntheticRun run_synthetic(const PlanInputs& in, double duration_s, std::uint64_t seed);

// The analyser's reading of a limit minus the unit model's exact value, in the limit's unit,
// for gains[i] (dB), min/max_bandwidth_hz (Hz) and phase_at_bandwidth_deg (deg); none for the
// others.
std::optional<double> error_vs_truth(const PlanInputs& in, const SyntheticRun& run,
                                     const LimitVerdict& v);

// Over a candidate's synthetic recordings: measured, f_hz and error from the first, sigma the
// rms of the analyser's sigmas, margin the least, outcome the worst (not_evaluated > fail >
// indeterminate > pass).
struct LimitPrediction {
  std::string limit;           // LimitVerdict::limit ("gains[0]", "min_bandwidth_hz", ...)
  std::string unit;            // "dB", "Hz", "deg"
  std::optional<double> f_hz;  // where it is judged (its worst point for a mask)
  double measured = 0.0;       // on the first synthetic recording
  double sigma = 0.0;          // the analyser's 1 sigma of it: the prediction
  // The sample standard deviation of `measured` over the recordings (3 or more), a rough
  // empirical check of sigma (with 5 recordings, +-35 %).
  std::optional<double> spread;
  std::vector<double> readings;  // measured on each recording
  double margin = 0.0;           // inside the limit by at least this much
  std::string outcome;           // the guard-band outcome
  double tolerance = 0.0;        // what sigma is compared with (tolerance_basis)
  std::string tolerance_basis;   // "tolerance_db" or "nominal margin"
  double fraction = 0.0;         // sigma / tolerance (infinite for tolerance <= 0)
  std::optional<double> error;   // measured minus the unit model's exact value
  bool ok = false;               // evaluated, pass, fraction <= the requested one
};

struct Candidate {
  double duration_s = 0.0;
  int recordings = 1;    // synthetic recordings (noise seeds seed, seed + 1, ...) behind it
  double table_s = 0.0;  // every step: rest + pre-roll + sweep + post-roll
  bool analysed = false;
  std::string problem;  // why not analysed
  std::vector<LimitPrediction> limits;
  std::vector<ValidityCheck> validity;  // each check's worst over the recordings
  bool meets = false;
  std::vector<std::string> why_not;  // one line per reason when !meets
};

// --validity-headroom: a synthetic recording is not the bench (its table starts and tracks as
// the model does), so each validity check must pass with this fraction of its limit to spare.
inline constexpr double kDefaultValidityHeadroom = 0.25;

struct PlanOptions {
  double max_sigma_fraction = 0.1;
  double validity_headroom = kDefaultValidityHeadroom;  // in [0, 1)
  double min_duration_s = 1.0;                          // the shortest sweep tried
  double refine_relative = 0.05;  // bisection until (meets - fails) / meets <= this
  // Synthetic recordings per candidate (seeds seed .. seed + n - 1): a candidate meets only
  // when every one does (the validity checks' readings at the sweep's ends vary with the noise).
  int recordings = 5;
  std::optional<std::uint64_t> seed;  // default: the unit model's
};

struct PlanResult {
  PlanOptions options;
  std::uint64_t seed = 1;
  std::vector<Candidate> candidates;    // in the order tried (the test's own first)
  std::optional<std::size_t> proposal;  // the shortest candidate that meets
  std::vector<std::string> assumptions;
};

// Throws PlanError for bad options or a scenario the simulator rejects; a test whose own
// duration cannot be analysed throws InputError (nothing to compare with).
PlanResult plan_sweep(const PlanInputs& in, const PlanOptions& options);

// Fills the candidate's tolerances, fractions, ok flags, meets and why_not: gains[i] against
// its tolerance_db, every other limit against its margin on the test's own duration
// (`nominal_margins`, by limit name).
// A validity check passes only when measured <= (1 - validity_headroom) x its limit.
void assess(Candidate& c, const TestConfig& test, const std::vector<LimitPrediction>& nominal,
            double max_sigma_fraction, double validity_headroom = kDefaultValidityHeadroom);

// `recordings` synthetic recordings of the duration, seeds seed, seed + 1, ...; a recording
// that cannot be analysed makes the candidate "not analysed" (problem set).
Candidate predict_candidate(const PlanInputs& in, double duration_s, std::uint64_t seed,
                            int recordings = 1);

}  // namespace sweepbench::daemon::plan
