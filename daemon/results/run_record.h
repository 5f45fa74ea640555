// One run's result as the results index and the fleet sink keep it: the facts a query needs,
// read from the run directory (its report.json, and for a short report of an interrupted or
// faulted run its test.json and config.json), which stays the source of truth.
//
// Reading is strict about what it uses: a field of the wrong type is an error naming the file
// and the JSON path ("<run>/report.json: steps[0].bandwidth_hz: not a number or null"); fields
// it does not use are ignored (report.json grows). The same record travels through the outbox
// as JSON (to_json / run_record_from_json, strict the same way) to the fleet database.
//
// A run that tested several units in one sweep (its report.json has "units") is one record per
// unit, read from that unit's own complete report (units/<serial>/report.json, run id
// "<run_id>/<serial>"); its report.json itself is not a record (read_run_results).
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

namespace sweepbench::daemon::results {

// One limit's verdict of a step (report.json steps[].verdicts[]).
struct LimitRecord {
  std::string limit;    // "min_bandwidth_hz", "gain@10Hz", ...
  std::string outcome;  // pass, fail, retest (indeterminate), not_evaluated, ...
  std::optional<double> measured, bound, margin, sigma;  // null when not evaluated
};

// A step's Bode points, as parallel arrays (the fleet database stores them as array columns).
struct BodePoints {
  std::vector<double> f_hz, mag_db, phase_deg, mag_sigma_db, phase_sigma_deg;
};

struct StepRecord {
  int index = 1;  // 1-based, in run order
  std::string axis;
  int sign = 1;
  std::string verdict;  // pass, fail, invalid, retest, error (not analysed)
  bool analysed = false;
  std::optional<double> bandwidth_hz, phase_at_bandwidth_deg, low_frequency_gain_db;
  // The smallest margin over the evaluated limits (>0 inside), in each limit's own unit.
  std::optional<double> min_margin;
  std::vector<LimitRecord> limits;
  BodePoints points;
};

struct RunRecord {
  std::string run_id, run_uuid;  // run_uuid "" when the run directory has none (old runs)
  std::string run_dir;
  std::string bench, station_id, fixture_id;  // "" when not given
  std::string serial_number, part_number, test_name;
  std::string position;  // the unit's fixture position (unit.position); "" for a one-unit run
  std::string bench_config_hash, test_config_hash;
  std::string started_utc;  // "YYYY-MM-DDTHH:MM:SSZ"
  std::string ended_utc;    // started + wall_s ("" when unknown)
  std::optional<double> wall_s;
  std::string state, verdict, reason;
  std::string software_version, build_id;
  nlohmann::json limits = nlohmann::json::object();  // the test's limits as given
  std::vector<StepRecord> steps;
};

// Reads <run_dir>/report.json (and for a short report test.json, config.json). Throws
// std::runtime_error naming the file and JSON path; a missing report.json too.
RunRecord read_run_record(const std::string& run_dir);
// The records of one run directory: one for a one-unit run (read_run_record); for a several-unit
// run one per entry of its report.json's units[], read from the entry's "report" (default
// "units/<serial>/report.json"), run_dir the unit's directory, run_id checked to be
// "<run_id>/<serial>", position from the unit report's unit.position (else the entry's). A unit
// report that is missing or unreadable is an error in `errors` naming its file (and JSON path);
// the other units are still read (an entry of units[] without a serial number is such an error
// too). Throws as read_run_record when report.json itself cannot be read, or its units is not a
// non-empty array.
struct RunDirResults {
  std::vector<RunRecord> records;
  std::vector<std::string> errors;
};
RunDirResults read_run_results(const std::string& run_dir);
// From a report already in memory; `source` names it in messages.
RunRecord run_record_from_report(const nlohmann::json& report, const std::string& run_dir,
                                 const std::string& source);

// The outbox payload and the record read back from it (strict: errors name `source`).
nlohmann::json to_json(const RunRecord& run);
RunRecord run_record_from_json(const nlohmann::json& j, const std::string& source);

// "20261217T122847Z-SIM-0001" -> "2026-12-17T12:28:47Z"; "" when the id has no such prefix.
std::string started_utc_from_run_id(const std::string& run_id);
// Seconds since the epoch of "YYYY-MM-DDTHH:MM:SS[.fff]Z" (or a date alone); nullopt otherwise.
std::optional<double> parse_utc_seconds(const std::string& text);
// The reverse (whole seconds).
std::string utc_text(double epoch_s);

}  // namespace sweepbench::daemon::results
