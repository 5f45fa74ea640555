// Several units in one sweep through the real daemon, on the results side: benchsim's four-unit
// fixture (sim/scenarios/four-units.json), sweepbenchd with config/benches/sim-four-units.json
// and a fleet database of its own (tests/support/pg_server.h), `sweepbench run` with
// config/tests/sim-four-units.json. The run is four rows in `history --json` and in the fleet
// database, each with its position and its unit's own UUID; killed with -9 during the sweep and
// started again, the daemon's short reports make it four interrupted rows, delivered once.
#include <gtest/gtest.h>

#include <functional>
#include <map>
#include <set>

#include "tests/results/daemon_fleet_fixture.h"

namespace {

namespace fs = std::filesystem;
namespace r = sweepbench::daemon::results;
using namespace sweepbench::testing::daemon_e2e;
using namespace std::chrono_literals;

const std::string kSrc = SWEEPBENCH_SOURCE_DIR;

Json four_units_test() {
  return Json::parse(std::ifstream(kSrc + "/config/tests/sim-four-units.json"));
}

class DaemonUnitsResultsTest : public DaemonFleetTest {
 protected:
  const char* bench_file() const override { return "sim-four-units.json"; }
  Json transports() const override { return base_scenario()["transports"]; }
  Json base_scenario() const override {
    return Json::parse(std::ifstream(kSrc + "/sim/scenarios/four-units.json"));
  }
  const char* station_id() const override { return "ST-UNITS"; }
  Json history() {
    const Cmd c = results_cli("history --json");
    EXPECT_EQ(c.code, 0) << c.err;
    return c.code == 0 ? Json::parse(c.out)["runs"] : Json::array();
  }
  // {run_id, position, run_uuid, state} of every row in the fleet database, by run id.
  std::vector<std::vector<std::string>> fleet_rows() {
    r::PgConnection db(server_->conninfo());
    const auto rows = db.exec(
        "SELECT run_id, coalesce(position, '-'), run_uuid::text, state, station_id "
        "FROM sweepbench.runs ORDER BY run_id",
        {}, "the fleet's runs");
    std::vector<std::vector<std::string>> out;
    for (const auto& row : rows.rows) {
      out.emplace_back();
      for (const auto& c : row) out.back().push_back(c.value_or("null"));
    }
    return out;
  }
  // Each unit's run UUID from its report, by serial.
  std::map<std::string, std::string> unit_uuids(const fs::path& run) {
    std::map<std::string, std::string> out;
    const Json report = Json::parse(std::ifstream(run / "report.json"));
    for (const auto& u : report["units"]) {
      const Json unit = Json::parse(std::ifstream(run / u["report"].get<std::string>()));
      out[u["serial_number"]] = unit["traceability"]["run_uuid"];
    }
    return out;
  }
  // The four rows of `run_id`, in `rows` (history --json or the fleet's), checked.
  void expect_four_units(const Json& runs, const std::string& run_id, const fs::path& run,
                         const std::string& state, const std::string& verdict) {
    ASSERT_EQ(runs.size(), 4u) << runs.dump();
    const auto uuids = unit_uuids(run);
    const Json report = Json::parse(std::ifstream(run / "report.json"));
    std::set<std::string> distinct;
    for (int k = 1; k <= 4; ++k) {
      const Json& h = runs[k - 1];
      const std::string serial = "SIM-4U-" + std::to_string(k);
      EXPECT_EQ(h["run_id"], run_id + "/" + serial);
      EXPECT_EQ(h["serial_number"], serial);
      EXPECT_EQ(h["part_number"], "IMU-PAPER-1");
      EXPECT_EQ(h["position"], "P" + std::to_string(k));
      EXPECT_EQ(h["state"], state) << serial;
      EXPECT_EQ(h["verdict"], verdict) << serial;
      EXPECT_EQ(h["run_dir"], (run / "units" / serial).string());
      EXPECT_EQ(h["run_uuid"], uuids.at(serial));
      EXPECT_NE(h["run_uuid"], report["traceability"]["run_uuid"]);
      distinct.insert(h["run_uuid"].get<std::string>());
    }
    EXPECT_EQ(distinct.size(), 4u);
  }
};

TEST_F(DaemonUnitsResultsTest, FourUnitsInOneSweepAreFourRowsHereAndInTheFleet) {
  const Cmd c = cli("run " + write_test(four_units_test()) + " --wait --json");
  ASSERT_EQ(c.code, 0) << c.out << c.err << slurp(dir_.path() / "daemon.log");
  std::string run_id;
  for (const auto& e : fs::directory_iterator(runs()))
    if (e.is_directory()) run_id = e.path().filename().string();  // the one run
  ASSERT_FALSE(run_id.empty());
  // In the history as soon as `run --wait` returns.
  expect_four_units(history(), run_id, runs() / run_id, "done", "pass");
  const Cmd p3 = results_cli("history --json --serial SIM-4U-3");
  ASSERT_EQ(p3.code, 0) << p3.err;
  EXPECT_EQ(Json::parse(p3.out)["runs"][0]["position"], "P3");
  // (the 3-35 Hz band holds no -3 dB point: the bandwidth is missing, the gain is not)
  const Cmd stats = results_cli("stats --part IMU-PAPER-1 --metric low_frequency_gain_db --json");
  ASSERT_EQ(stats.code, 0) << stats.err;
  const Json s = Json::parse(stats.out);
  EXPECT_EQ(s["runs"], 4);
  EXPECT_EQ(s["units"], 4);
  EXPECT_EQ(s["count"], 4) << "one value per unit";
  EXPECT_EQ(s["yield"], 1.0);

  ASSERT_TRUE(eventually([&] { return fleet_rows().size() == 4; }))
      << slurp(dir_.path() / "daemon.log");
  const auto rows = fleet_rows();
  for (int k = 1; k <= 4; ++k) {
    EXPECT_EQ(rows[k - 1][0], run_id + "/SIM-4U-" + std::to_string(k));
    EXPECT_EQ(rows[k - 1][1], "P" + std::to_string(k));
    EXPECT_EQ(rows[k - 1][4], "ST-UNITS");
  }
  ASSERT_TRUE(eventually([&] {
    return results_cli("outbox --json").out.find("\"pending\": []") != std::string::npos;
  }));
  EXPECT_EQ(fleet_rows().size(), 4u) << "delivered once";
}

TEST_F(DaemonUnitsResultsTest, KilledDuringTheSweepEachUnitIsAnInterruptedRowAfterTheRestart) {
  const Cmd started = cli("run " + write_test(four_units_test()) + " --json");
  ASSERT_EQ(started.code, 0) << started.err;
  const std::string run_id = Json::parse(started.out)["run_id"];
  ASSERT_TRUE(wait_status([](const Json& st) { return st["state"] == "sweeping"; }, 15000));
  EXPECT_EQ(stop_daemon(SIGKILL), -1);
  ASSERT_FALSE(fs::exists(runs() / run_id / "report.json"));

  start_daemon();  // marks the run interrupted and indexes it before READY=1
  const fs::path run = runs() / run_id;
  for (int k = 1; k <= 4; ++k)
    EXPECT_TRUE(fs::exists(run / "units" / ("SIM-4U-" + std::to_string(k)) / "report.json")) << k;
  expect_four_units(history(), run_id, run, "interrupted", "error");
  ASSERT_TRUE(eventually([&] { return fleet_rows().size() == 4; }))
      << slurp(dir_.path() / "daemon.log");
  for (const auto& row : fleet_rows()) EXPECT_EQ(row[3], "interrupted") << row[0];
  EXPECT_EQ(status()["state"], "idle") << "no run was needed for it";
}

}  // namespace
