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

void write_short_report(const std::string& run_dir, const std::string& run_id,
                        const std::string& state, const std::string& reason) {
  write_file_atomically((fs::path(run_dir) / "report.json").string(),
                        Json({{"run_id", run_id},
                              {"state", state},
                              {"verdict", "error"},
                              {"reason", reason},
                              {"software_version", SWEEPBENCH_VERSION},
                              {"traceability", recorded_traceability(run_dir)},
                              {"steps", Json::array()}})
                                .dump() +
                            "\n");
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
