#include "daemon/run/unit_runs.h"

#include <algorithm>
#include <filesystem>
#include <stdexcept>

#include "daemon/record/disk.h"

namespace sweepbench::daemon {

namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;

int severity(const std::string& verdict) {
  static const char* const kOrder[] = {"pass", "retest", "invalid", "error", "fail"};
  for (int i = 0; i < 5; ++i)
    if (verdict == kOrder[i]) return i;
  return 3;  // anything else is no result
}

Json unit_report(const RunFacts& facts, const UnitRun& u, std::size_t unit_count) {
  RunFacts f = facts;
  f.run_id = facts.run_id + "/" + u.spec.serial_number;
  if (!u.fault.empty()) {
    f.state = "fault";
    f.reason = u.fault;
  }
  if (f.traceability) f.traceability->run_uuid = u.run_uuid;
  Json j = report_json(f, u.test, u.steps);
  j["unit"]["position"] = u.spec.position;
  j["sweep"] = {{"run_id", facts.run_id},
                {"run_uuid", facts.traceability ? Json(facts.traceability->run_uuid) : Json()},
                {"position", u.spec.position},
                {"units", unit_count}};
  return j;
}

}  // namespace

std::vector<UnitRun> make_unit_runs(const TestConfig& test, const std::string& run_dir,
                                    const std::string& run_uuid) {
  std::vector<UnitRun> out;
  const auto specs = test.tested_units();
  const bool several = !test.units.empty();
  for (std::size_t i = 0; i < specs.size(); ++i) {
    UnitRun u;
    u.spec = specs[i];
    u.test = test.for_unit(i);
    u.stream = several ? "imu-" + u.spec.position : "imu";
    u.report_dir =
        several ? (fs::path(run_dir) / "units" / u.spec.serial_number).string() : run_dir;
    u.run_uuid = several ? random_uuid_v4() : run_uuid;
    out.push_back(std::move(u));
  }
  return out;
}

BenchConfig bench_for_units(const BenchConfig& bench, const std::vector<UnitRun>& units) {
  if (!bench.has_positions()) return bench;
  BenchConfig b = bench;
  b.imus.clear();
  for (const UnitRun& u : units) {
    const auto it = std::find_if(bench.imus.begin(), bench.imus.end(),
                                 [&](const ImuConfig& c) { return c.position == u.spec.position; });
    if (it == bench.imus.end())
      throw std::invalid_argument("test config: units: position '" + u.spec.position +
                                  "' is not on the bench");
    b.imus.push_back(*it);
  }
  return b;
}

UnitsDeviceFactory::UnitsDeviceFactory(DeviceFactory& base, const BenchConfig& bench,
                                       const std::vector<UnitRun>& units)
    : base_(base) {
  for (const UnitRun& u : units) {
    std::size_t k = 0;
    while (k < bench.imus.size() && bench.imus[k].position != u.spec.position) ++k;
    // check_against_bench refused a test whose position the bench lacks: this is a bug.
    if (k == bench.imus.size())
      throw std::logic_error("units: position '" + u.spec.position + "' is not on the bench");
    bench_index_.push_back(k);
  }
}

std::string worst_verdict(const std::vector<std::string>& verdicts) {
  if (verdicts.empty()) return "error";
  std::string worst = verdicts.front();
  for (const auto& v : verdicts)
    if (severity(v) > severity(worst)) worst = v;
  return worst;
}

RunReports run_reports(const RunFacts& facts, const TestConfig& test,
                       const std::vector<UnitRun>& units) {
  RunReports r;
  if (test.units.empty()) {
    r.run = report_json(facts, test, units.at(0).steps);
    return r;
  }
  Json list = Json::array();
  Json summaries = Json::array();
  std::vector<std::string> verdicts;
  for (const UnitRun& u : units) {
    r.units.push_back(unit_report(facts, u, units.size()));
    const Json& j = r.units.back();
    verdicts.push_back(j["verdict"]);
    list.push_back({{"position", u.spec.position},
                    {"serial_number", u.spec.serial_number},
                    {"part_number", u.spec.part_number},
                    {"state", j["state"]},
                    {"reason", j["reason"]},
                    {"verdict", j["verdict"]},
                    {"report", "units/" + u.spec.serial_number + "/report.json"}});
    Json s = j["summary"];
    s["position"] = u.spec.position;
    s["serial_number"] = u.spec.serial_number;
    summaries.push_back(std::move(s));
  }
  // The run's facts as report_json gives them; the steps are the units'.
  r.run = report_json(facts, test, {});
  r.run.erase("unit");
  r.run["units"] = list;
  r.run["verdict"] = worst_verdict(verdicts);
  r.run["summary"] = {{"verdict", r.run["verdict"]},
                      {"state", facts.state},
                      {"reason", facts.reason},
                      {"units", summaries}};
  return r;
}

void write_run_reports(const RunReports& reports, const std::vector<UnitRun>& units,
                       const std::string& run_dir) {
  if (reports.units.empty()) {
    write_report_files(run_dir, reports.run, units.at(0).steps);
    return;
  }
  for (std::size_t k = 0; k < units.size(); ++k) {
    const UnitRun& u = units[k];
    // Each step's bode.csv goes to the unit's directory, not to the recording it shares.
    std::vector<StepReport> steps = u.steps;
    for (StepReport& st : steps) {
      st.dir = st.dir == run_dir ? u.report_dir
                                 : (fs::path(u.report_dir) / fs::path(st.dir).filename()).string();
      fs::create_directories(st.dir);
    }
    fs::create_directories(u.report_dir);
    write_report_files(u.report_dir, reports.units[k], steps);
  }
  // Last: its presence says the run was finished.
  write_file_atomically((fs::path(run_dir) / "report.json").string(),
                        report_json_text(reports.run));
}

}  // namespace sweepbench::daemon
