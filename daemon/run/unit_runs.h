// The units one daemon run tests (docs/daemon.md "Several units per sweep"): the test config's
// one `unit`, or its `units` on a bench with fixture positions, all on the table in one sweep.
// Each unit has its own IMU stream in the step's recording, its own analysis, coupling, rest
// checks and verdict, and its own report. A unit whose stream is lost ends as a fault alone:
// the table keeps running for the others until every unit has lost its stream.
//
// The run directory of several units: the recording as for one unit (config.json, events.jsonl
// and streams/ with imu-<position>.sbs per unit, or one step<k>-<axis>/ per step), each unit's
// report in units/<serial>/ (report.json, report.html, bode.csv; with several steps also
// step<k>-<axis>/bode.csv there), and the run's report.json listing the units with their
// verdicts (docs/run-directory.md).
#pragma once

#include <cstddef>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "daemon/config/bench_config.h"
#include "daemon/config/test_config.h"
#include "daemon/report/report.h"
#include "daemon/session/bench_session.h"

namespace sweepbench::daemon {

struct UnitRun {
  UnitSpec spec;
  TestConfig test;                // the test as this unit sees it (TestConfig::for_unit)
  std::string stream;             // its IMU stream: "imu", or "imu-<position>"
  std::string report_dir;         // the run directory, or <run_dir>/units/<serial> of several units
  std::string run_uuid;           // its report's traceability run_uuid: the run's for one unit
  std::vector<StepReport> steps;  // the steps recorded so far
  StepReport current;             // the step being recorded
  // Why the unit ended as a fault alone (its stream lost), "" while it is tested.
  std::string fault;
};

// The units of `test`, each with its stream, report directory and (several units) own UUID.
std::vector<UnitRun> make_unit_runs(const TestConfig& test, const std::string& run_dir,
                                    const std::string& run_uuid);

// The bench a run's session drives: its fixture positions reduced to the tested units', in the
// test's units order (an empty position has nothing to stream). A bench of one IMU is itself.
BenchConfig bench_for_units(const BenchConfig& bench, const std::vector<UnitRun>& units);

// The devices of bench_for_units' bench: IMU k is the base factory's IMU of the k-th unit's
// position in `bench`; the rest is the base factory's.
class UnitsDeviceFactory final : public DeviceFactory {
 public:
  UnitsDeviceFactory(DeviceFactory& base, const BenchConfig& bench,
                     const std::vector<UnitRun>& units);
  std::unique_ptr<drivers::TableDevice> make_table() override { return base_.make_table(); }
  std::unique_ptr<drivers::AngleStreamDevice> make_adc() override { return base_.make_adc(); }
  std::unique_ptr<drivers::RateStreamDevice> make_imu(std::size_t index) override {
    return base_.make_imu(bench_index_.at(index));
  }
  std::unique_ptr<drivers::GpioLines> make_gpio() override { return base_.make_gpio(); }

 private:
  DeviceFactory& base_;
  std::vector<std::size_t> bench_index_;
};

// The worst of several verdicts: fail > error > invalid > retest > pass (a definite rejection
// first, then no result, a fixture's fault, a retest); "error" for none.
std::string worst_verdict(const std::vector<std::string>& verdicts);

// The run's reports. One unit: `run` is its report_json, as ever. Several: `units[k]` is unit
// k's report (report_json with run_id "<run_id>/<serial>", its own state and reason when it
// ended alone, unit.position, its own traceability run_uuid, and "sweep": {run_id, run_uuid,
// position, units}); `run` holds the run's facts, "units": [{position, serial_number,
// part_number, state, reason, verdict, report, summary}], "steps": [], "verdict": the worst,
// "summary": {verdict, state, reason, units}.
struct RunReports {
  nlohmann::json run;
  std::vector<nlohmann::json> units;  // empty for one unit
};
RunReports run_reports(const RunFacts& facts, const TestConfig& test,
                       const std::vector<UnitRun>& units);
// Writes them: one unit's files in the run directory; several units' each in its report_dir
// (with several steps each step's bode.csv in report_dir/step<k>-<axis>/), then the run's
// report.json. Throws DiskWriteError (daemon/record/disk.h).
void write_run_reports(const RunReports& reports, const std::vector<UnitRun>& units,
                       const std::string& run_dir);

}  // namespace sweepbench::daemon
