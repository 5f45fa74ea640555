// The report files in a run directory (daemon/report/report.h): report.json, report.html and
// bode.csv of a finished run, the short report.json of one that ended without its analysis.
#include <algorithm>
#include <filesystem>
#include <fstream>

#include "daemon/record/disk.h"
#include "daemon/report/report.h"

namespace sweepbench::daemon {

namespace fs = std::filesystem;
using Json = nlohmann::json;

Json recorded_traceability(const std::string& run_dir) {
  std::vector<fs::path> configs = {fs::path(run_dir) / "config.json"};
  std::error_code ec;
  std::vector<fs::path> steps;
  for (const auto& e : fs::directory_iterator(run_dir, ec))
    if (e.is_directory(ec) && e.path().filename().string().rfind("step", 0) == 0)
      steps.push_back(e.path() / "config.json");
  std::sort(steps.begin(), steps.end());
  configs.insert(configs.end(), steps.begin(), steps.end());
  for (const auto& c : configs) {
    std::ifstream in(c);
    if (!in) continue;
    const Json j = Json::parse(in, nullptr, false);
    if (j.is_object() && j.contains("traceability") && j["traceability"].is_object())
      return j["traceability"];
  }
  return nullptr;
}

namespace {

// <run_dir>/test.json's units[] (a several-unit run), or null.
Json recorded_units(const std::string& run_dir) {
  std::ifstream in(fs::path(run_dir) / "test.json");
  if (!in) return nullptr;
  const Json t = Json::parse(in, nullptr, false);
  if (!t.is_object() || !t.contains("units") || !t["units"].is_array()) return nullptr;
  return t["units"];
}

std::string text_of(const Json& obj, const char* key) {
  const auto it = obj.find(key);
  return it != obj.end() && it->is_string() ? it->get<std::string>() : "";
}

// units/<serial>/report.json for each unit in test.json's units[] that has no report yet (one
// that has is kept: that unit finished), then report.json's "units" list (a kept report's own
// state, reason and verdict). A serial that cannot name a directory is left out.
Json write_unit_short_reports(const std::string& run_dir, const std::string& run_id,
                              const std::string& state, const std::string& reason,
                              const Json& units, const Json& traceability) {
  const Json run_uuid = traceability.is_object() && traceability.contains("run_uuid")
                            ? traceability["run_uuid"]
                            : Json(nullptr);
  Json list = Json::array();
  for (const auto& u : units) {
    if (!u.is_object()) continue;
    const std::string serial = text_of(u, "serial_number"), position = text_of(u, "position");
    if (serial.empty() || serial == "." || serial == ".." || serial.find('/') != serial.npos)
      continue;
    const std::string rel = "units/" + serial + "/report.json";
    const fs::path file = fs::path(run_dir) / rel;
    Json entry = {{"position", position},
                  {"serial_number", serial},
                  {"part_number", text_of(u, "part_number")},
                  {"state", state},
                  {"reason", reason},
                  {"verdict", "error"},
                  {"report", rel}};
    if (fs::exists(file)) {
      std::ifstream in(file);
      const Json kept = Json::parse(in, nullptr, false);
      if (kept.is_object())
        for (const char* key : {"state", "reason", "verdict"})
          if (kept.contains(key) && kept[key].is_string()) entry[key] = kept[key];
    } else {
      Json trace = traceability;
      if (trace.is_object()) trace["run_uuid"] = random_uuid_v4();  // each unit its own result
      fs::create_directories(file.parent_path());
      write_file_atomically(file.string(), Json({{"run_id", run_id + "/" + serial},
                                                 {"state", state},
                                                 {"verdict", "error"},
                                                 {"reason", reason},
                                                 {"software_version", SWEEPBENCH_VERSION},
                                                 {"unit",
                                                  {{"serial_number", serial},
                                                   {"part_number", text_of(u, "part_number")},
                                                   {"position", position}}},
                                                 {"traceability", trace},
                                                 {"sweep",
                                                  {{"run_id", run_id},
                                                   {"run_uuid", run_uuid},
                                                   {"position", position},
                                                   {"units", units.size()}}},
                                                 {"steps", Json::array()}})
                                                   .dump() +
                                               "\n");
    }
    list.push_back(std::move(entry));
  }
  return list;
}

}  // namespace

void write_short_report(const std::string& run_dir, const std::string& run_id,
                        const std::string& state, const std::string& reason) {
  const Json traceability = recorded_traceability(run_dir);
  Json report = {{"run_id", run_id},
                 {"state", state},
                 {"verdict", "error"},
                 {"reason", reason},
                 {"software_version", SWEEPBENCH_VERSION},
                 {"traceability", traceability},
                 {"steps", Json::array()}};
  // A several-unit run: every unit's short report first (report.json's presence means finished).
  if (const Json units = recorded_units(run_dir); units.is_array())
    report["units"] = write_unit_short_reports(run_dir, run_id, state, reason, units, traceability);
  write_file_atomically((fs::path(run_dir) / "report.json").string(), report.dump() + "\n");
}

void write_report_files(const std::string& run_dir, const Json& report,
                        const std::vector<StepReport>& steps) {
  bool first = true;
  for (const auto& st : steps) {
    if (!st.analysed) continue;
    const std::string csv = bode_csv(st.result.summary);
    if (first) write_file_atomically((fs::path(run_dir) / "bode.csv").string(), csv);
    if (st.dir != run_dir) write_file_atomically((fs::path(st.dir) / "bode.csv").string(), csv);
    first = false;
  }
  write_file_atomically((fs::path(run_dir) / "report.html").string(), report_html(report));
  // report.json last: its presence says the run was finished (list, interrupted detection).
  write_file_atomically((fs::path(run_dir) / "report.json").string(), report_json_text(report));
}

}  // namespace sweepbench::daemon
