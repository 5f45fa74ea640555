// The run's reports (DESIGN.md "Run directory"): report.json (every result, the verdict per
// limit with its margin, counters, software version, config hash, each step's scalogram),
// bode.csv and report.html, a self-contained page (inline SVG Bode magnitude and phase with the
// limits drawn, the verdict, the run's facts, and per step the scalogram of the response as a PNG
// in a data: URI with its axes and colour bar; no script, no external resource). report.html is
// rendered from report.json alone, so a report can be redrawn from its JSON.
//
// This header is the report room's entry point. Its pieces: verdict.h (the limits judged, the
// run's verdict), report_json.cpp (report.json and its text), report_html.cpp (the page),
// svg_plots.h (its Bode panels and scalogram picture), png_encoder.h (the picture's PNG),
// report_files.cpp (the files in the run directory).
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "daemon/analysis/offline_analysis.h"
#include "daemon/config/test_config.h"
#include "daemon/report/traceability.h"
#include "daemon/report/validity.h"
#include "daemon/report/verdict.h"

namespace sweepbench::daemon {

struct StepReport {
  AxisStep step;
  std::string dir;  // the step's recording
  std::string stream = "imu";  // the unit's IMU stream in it ("imu-<position>" of several units)
  bool analysed = false;
  OfflineResult result;  // when analysed
  std::vector<LimitVerdict> verdicts;  // the limits', then the unit at rest's ("rest.*")
  // The measurement's own checks (validity.h); empty when the step did not sweep.
  std::vector<ValidityCheck> validity;
  // The unit at rest before the sweep (empty when sweep.rest_s is 0 or it could not be read).
  std::vector<AxisRest> rest;
  std::string rest_problem;  // why the rest could not be read ("" when it was, or none asked)
  // False when the sweep was skipped: the unit failed at rest (sweep.sweep_after_rest_failure
  // false). Then analysed is true and only the rest verdicts exist.
  bool swept = true;
  // The two axes not aligned with the table, against the same reference (report.json "coupling").
  std::vector<CouplingResult> coupling;
  std::string time_source_reference;
  std::string time_source_response;
  std::vector<std::string> notes;
  nlohmann::json counters = nlohmann::json::object();
  std::uint64_t imu_samples = 0;
  std::uint64_t adc_samples = 0;
};

struct RunFacts {
  std::string run_id;
  std::string state;   // done, aborted, fault
  std::string reason;  // why aborted / fault ("" when done)
  std::string started_utc;
  double wall_s = 0.0;
  std::string bench_name;
  std::string config_hash;
  // report.json "traceability" (traceability.h); null when not given (a report built outside
  // the daemon's runs).
  std::optional<Traceability> traceability;
};

// verdict: "pass" (done and every limit of every step passed), "fail", or "error" (not done),
// verdict.h run_verdict.
nlohmann::json report_json(const RunFacts& facts, const TestConfig& test,
                           const std::vector<StepReport>& steps);
std::string report_html(const nlohmann::json& report);
// report.json's text: dump(1)'s layout with arrays of plain values (the scalogram's rows, the
// valid band) on one line.
std::string report_json_text(const nlohmann::json& report);

// <run_dir>/report.json for a run that ended without its analysis (interrupted, or an escape
// the last-resort handler caught): {"run_id", "state", "verdict": "error", "reason",
// "software_version", "traceability", "steps": []}, the traceability block as the run recorded
// it in its (first step's) config.json (null when no step got that far). With a test.json
// `units[]` (several units, docs/daemon.md "Several units per sweep"): first each unit's short
// units/<serial>/report.json (its own UUID; one already there is kept), then report.json with
// `units[]` (docs/results.md "Several units in one sweep"). Throws DiskWriteError
// (daemon/record/disk.h).
void write_short_report(const std::string& run_dir, const std::string& run_id,
                        const std::string& state, const std::string& reason);
// The "traceability" a run's recorders wrote into config.json (the run directory's, or its first
// step directory's), or null.
nlohmann::json recorded_traceability(const std::string& run_dir);

// Writes report.json, report.html and bode.csv (of the first analysed step; every step's
// bode.csv also in its own directory when there are several) into run_dir, atomically.
void write_report_files(const std::string& run_dir, const nlohmann::json& report,
                        const std::vector<StepReport>& steps);

}  // namespace sweepbench::daemon
