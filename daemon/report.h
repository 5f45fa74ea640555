// The run's reports (DESIGN.md "Run directory"): report.json (every result, the verdict per
// limit with its margin, counters, software version, config hash, each step's scalogram),
// bode.csv and report.html, a self-contained page (inline SVG Bode magnitude and phase with the
// limits drawn, the verdict, the run's facts, and per step the scalogram of the response as a PNG
// in a data: URI with its axes and colour bar; no script, no external resource). report.html is
// rendered from report.json alone, so a report can be redrawn from its JSON.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "daemon/offline_analysis.h"
#include "daemon/test_config.h"

namespace sweepbench::daemon {

// One limit applied to one step's result. margin > 0 is inside the limit, in the limit's unit
// (Hz, deg or dB); a limit that cannot be evaluated (bandwidth not reached where a phase at
// bandwidth is asked, a frequency outside the valid band) fails with evaluated = false.
struct LimitVerdict {
  std::string limit;  // "min_bandwidth_hz", "phase_at_bandwidth_deg", "gains[0]"
  bool pass = false;
  bool evaluated = false;
  double measured = 0.0;
  double margin = 0.0;
  std::string text;  // one line for humans
};

std::vector<LimitVerdict> judge(const AcceptanceLimits& limits, const OfflineResult& result);
// limits.max_cross_coupling_pct against each cross axis ("max_cross_coupling_pct.y"); empty
// without that limit. A cross axis without valid points fails, not evaluated.
std::vector<LimitVerdict> judge_coupling(const AcceptanceLimits& limits,
                                         const std::vector<CouplingResult>& coupling);

struct StepReport {
  AxisStep step;
  std::string dir;  // the step's recording
  bool analysed = false;
  OfflineResult result;  // when analysed
  std::vector<LimitVerdict> verdicts;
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
};

// verdict: "pass" (done and every limit of every step passed), "fail", or "error" (not done).
nlohmann::json report_json(const RunFacts& facts, const TestConfig& test,
                           const std::vector<StepReport>& steps);
std::string report_html(const nlohmann::json& report);
// report.json's text: dump(1)'s layout with arrays of plain values (the scalogram's rows, the
// valid band) on one line.
std::string report_json_text(const nlohmann::json& report);

// <run_dir>/report.json for a run that ended without its analysis (interrupted, or an escape
// the last-resort handler caught): {"run_id", "state", "verdict": "error", "reason",
// "software_version", "steps": []}. Throws DiskWriteError (daemon/disk.h).
void write_short_report(const std::string& run_dir, const std::string& run_id,
                        const std::string& state, const std::string& reason);

// Writes report.json, report.html and bode.csv (of the first analysed step; every step's
// bode.csv also in its own directory when there are several) into run_dir, atomically.
void write_report_files(const std::string& run_dir, const nlohmann::json& report,
                        const std::vector<StepReport>& steps);

}  // namespace sweepbench::daemon
