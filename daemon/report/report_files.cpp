// The report files in a run directory (daemon/report/report.h): report.json, report.html and
// bode.csv of a finished run, the short report.json of one that ended without its analysis.
#include <filesystem>

#include "daemon/record/disk.h"
#include "daemon/report/report.h"

namespace sweepbench::daemon {

namespace fs = std::filesystem;
using Json = nlohmann::json;

void write_short_report(const std::string& run_dir, const std::string& run_id,
                        const std::string& state, const std::string& reason) {
  write_file_atomically((fs::path(run_dir) / "report.json").string(),
                        Json({{"run_id", run_id},
                              {"state", state},
                              {"verdict", "error"},
                              {"reason", reason},
                              {"software_version", SWEEPBENCH_VERSION},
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
