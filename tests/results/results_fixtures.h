// Run directories with known results for the results tests: a report.json shaped like the
// daemon's (docs/daemon.md "Run directory"; the fields daemon/results/run_record.h reads), so
// the statistics can be computed by hand.
#pragma once

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace sweepbench::testing {

// `<build>/daemon/sweepbench ARGS`, stderr to err_file: its exit status and stdout.
inline std::pair<int, std::string> run_sweepbench(const std::string& args,
                                                  const std::string& err_file) {
  const std::string cmd =
      std::string(SWEEPBENCH_BINARY_DIR) + "/daemon/sweepbench " + args + " 2>" + err_file;
  FILE* p = popen(cmd.c_str(), "r");
  std::string out;
  char buf[4096];
  std::size_t n;
  while ((n = fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
  const int status = pclose(p);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

inline std::string read_text(const std::string& file) {
  std::ifstream in(file);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

struct KnownRun {
  KnownRun(std::string id, std::string serial_number, std::string part_number,
           std::string run_verdict, std::optional<double> bw_hz, bool with_step = true,
           std::string station_id = "ST-01")
      : run_id(std::move(id)),
        serial(std::move(serial_number)),
        part(std::move(part_number)),
        verdict(std::move(run_verdict)),
        bandwidth_hz(bw_hz),
        has_step(with_step),
        station(std::move(station_id)) {}
  std::string run_id;  // <yyyymmddThhmmssZ>-<serial>
  std::string serial, part;
  std::string verdict;  // pass, fail, retest, error
  std::optional<double> bandwidth_hz;
  bool has_step = true;  // false: aborted before any step was analysed
  std::string station = "ST-01";
  std::string uuid;  // "" = derived from run_id
};

inline std::string uuid_for(const std::string& run_id) {
  // A fixed, valid UUID per run id (FNV-1a 64 of it, twice).
  std::uint64_t h = 1469598103934665603ull;
  for (char c : run_id) h = (h ^ static_cast<unsigned char>(c)) * 1099511628211ull;
  char buf[40];
  std::snprintf(buf, sizeof buf, "%08x-%04x-4%03x-8%03x-%012llx", static_cast<unsigned>(h >> 32),
                static_cast<unsigned>(h >> 16) & 0xffff, static_cast<unsigned>(h) & 0xfff,
                static_cast<unsigned>(h >> 40) & 0xfff,
                static_cast<unsigned long long>(h & 0xffffffffffffull));
  return buf;
}

inline nlohmann::json known_report(const KnownRun& r) {
  using Json = nlohmann::json;
  const std::string t = r.run_id.substr(0, 16);
  const std::string started = t.substr(0, 4) + "-" + t.substr(4, 2) + "-" + t.substr(6, 2) + "T" +
                              t.substr(9, 2) + ":" + t.substr(11, 2) + ":" + t.substr(13, 2) + "Z";
  Json steps = Json::array();
  if (r.has_step) {
    Json points = Json::array();
    for (double f : {5.0, 10.0, 20.0})
      points.push_back({{"f_hz", f},
                        {"mag_db", -0.01 * f},
                        {"phase_deg", -0.5 * f},
                        {"mag_sigma_db", 0.001},
                        {"phase_sigma_deg", 0.01},
                        {"snr_db", 70.0}});
    const Json bw = r.bandwidth_hz ? Json(*r.bandwidth_hz) : Json(nullptr);
    steps.push_back(
        {{"axis", "x"},
         {"sign", 1},
         {"analysed", true},
         {"verdict", r.verdict},
         {"bandwidth_hz", bw},
         {"phase_at_bandwidth_deg", r.bandwidth_hz ? Json(-0.9 * *r.bandwidth_hz) : Json(nullptr)},
         {"low_frequency_gain_db", -0.01},
         {"points", points},
         {"verdicts",
          {{{"limit", "min_bandwidth_hz"},
            {"outcome", r.verdict == "error" ? "not_evaluated" : r.verdict},
            {"pass", r.verdict == "pass"},
            {"evaluated", r.bandwidth_hz.has_value()},
            {"measured", bw},
            {"bound", 50.0},
            {"margin", r.bandwidth_hz ? Json(*r.bandwidth_hz - 50.0) : Json(nullptr)},
            {"sigma", 0.1},
            {"guard_sigma", 2.0},
            {"text", "bandwidth"}}}}});
  }
  return {{"run_id", r.run_id},
          {"state", r.has_step ? "done" : "aborted"},
          {"reason", r.has_step ? "" : "operator abort"},
          {"started_utc", started},
          {"wall_s", 6.5},
          {"bench", "bench-" + r.station},
          {"config_hash", "00000000000000aa"},
          {"software_version", "0.1.0"},
          {"traceability",
           {{"run_uuid", r.uuid.empty() ? uuid_for(r.run_id) : r.uuid},
            {"station_id", r.station},
            {"fixture_id", nullptr},
            {"config_hashes", {{"bench", "1111111111111111"}, {"test", "2222222222222222"}}},
            {"software", {{"version", "0.1.0"}, {"build_id", "test"}}}}},
          {"unit", {{"serial_number", r.serial}, {"part_number", r.part}}},
          {"test",
           {{"name", "known-test"},
            {"limits", {{"min_bandwidth_hz", 50.0}, {"max_bandwidth_hz", 70.0}}}}},
          {"steps", steps},
          {"verdict", r.verdict}};
}

inline std::filesystem::path write_known_run(const std::filesystem::path& runs_dir,
                                             const KnownRun& r) {
  const auto dir = runs_dir / r.run_id;
  std::filesystem::create_directories(dir);
  std::ofstream(dir / "report.json") << known_report(r).dump(1) << "\n";
  return dir;
}

// A unit of a several-unit run (one sweep, several IMUs on the table).
struct KnownUnit {
  std::string position, serial, part, verdict;
  std::optional<double> bandwidth_hz;
};

// The daemon's several-unit run directory (docs/results.md "Several units in one sweep"): the
// run's report.json with "units" and no "unit", and units/<serial>/report.json, a complete
// one-unit report with run_id "<run_id>/<serial>", unit.position, its own run UUID and "sweep".
// The unit UUIDs are uuid_for("<run_id>/<serial>"), the run's uuid_for(run_id).
inline std::filesystem::path write_units_run(const std::filesystem::path& runs_dir,
                                             const std::string& run_id,
                                             const std::vector<KnownUnit>& units) {
  using Json = nlohmann::json;
  const auto dir = runs_dir / run_id;
  const auto rank = [](const std::string& v) {
    const char* order[] = {"pass", "retest", "fail", "invalid", "error"};
    for (int i = 0; i < 5; ++i)
      if (v == order[i]) return i;
    return 4;
  };
  Json list = Json::array();
  std::string worst = "pass";
  for (const auto& u : units) {
    KnownRun k(run_id + "/" + u.serial, u.serial, u.part, u.verdict, u.bandwidth_hz);
    Json report = known_report(k);
    report["unit"]["position"] = u.position;
    report["sweep"] = {{"run_id", run_id},
                       {"run_uuid", uuid_for(run_id)},
                       {"position", u.position},
                       {"units", units.size()}};
    const std::string rel = "units/" + u.serial + "/report.json";
    std::filesystem::create_directories(dir / "units" / u.serial);
    std::ofstream(dir / rel) << report.dump(1) << "\n";
    list.push_back({{"position", u.position},
                    {"serial_number", u.serial},
                    {"part_number", u.part},
                    {"state", "done"},
                    {"reason", ""},
                    {"verdict", u.verdict},
                    {"report", rel}});
    if (rank(u.verdict) > rank(worst)) worst = u.verdict;
  }
  Json run = known_report(KnownRun(run_id, "", "", worst, std::nullopt, false));
  run.erase("unit");
  run["state"] = "done";
  run["reason"] = "";
  run["units"] = list;
  std::ofstream(dir / "report.json") << run.dump(1) << "\n";
  return dir;
}

inline std::filesystem::path temp_dir(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() /
                   ("sweepbench-results-" + std::to_string(::getpid()) + "-" + name);
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

// A test's own scratch directory (dir_, named after the test) with runs/ in it (runs_); removed
// afterwards.
class RunsDirTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = temp_dir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    runs_ = dir_ / "runs";
    std::filesystem::create_directories(runs_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::filesystem::path dir_, runs_;
};

}  // namespace sweepbench::testing
