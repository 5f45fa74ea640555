// End to end, several units in one daemon run: benchsim's four-unit fixture
// (sim/scenarios/four-units.json: P1, P2 serial, P3, P4 on one CAN bus), sweepbenchd with
// config/benches/sim-four-units.json, `sweepbench run --wait` with
// config/tests/sim-four-units.json.
// - all four pass, each with its own report under units/<serial>/ whose points match that
//   unit's own truth (the arrival-time path's bounds, tests/e2e/test_capture.cpp), and the
//   run's report.json lists them; the CLI prints one verdict line per unit;
// - one unit's stream stalled mid-sweep (benchsim inject 6 at that position alone) is a fault
//   for that unit only: the table runs the sweep out for the others, which pass;
// - a unit mounted with the wrong sign fails (polarity) alone; the exit status is the worst.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <thread>

#include "sim/sim_table_server.h"
#include "tests/support/daemon_fixture.h"
#include "tests/support/truth_table.h"

namespace {

using namespace sweepbench::testing::daemon_e2e;
using sweepbench::sim::testing::ModbusClient;

const std::string kSrc = SWEEPBENCH_SOURCE_DIR;

Json four_units_scenario() {
  return Json::parse(std::ifstream(kSrc + "/sim/scenarios/four-units.json"));
}

Json four_units_test() {
  return Json::parse(std::ifstream(kSrc + "/config/tests/sim-four-units.json"));
}

class DaemonUnitsTest : public DaemonTest {
 protected:
  const char* bench_file() const override { return "sim-four-units.json"; }
  Json transports() const override { return base_scenario()["transports"]; }
  Json base_scenario() const override { return scenario_; }

  void SetUp() override {
    scenario_ = four_units_scenario();
    adjust_scenario(scenario_);
    DaemonTest::SetUp();
  }
  virtual void adjust_scenario(Json& /*scenario*/) const {}

  // The run's report.json and each unit's, by serial number.
  Json run_report(const fs::path& run) { return Json::parse(std::ifstream(run / "report.json")); }
  std::map<std::string, Json> unit_reports(const fs::path& run) {
    std::map<std::string, Json> out;
    const Json report = run_report(run);
    for (const auto& u : report["units"])
      out[u["serial_number"].get<std::string>()] =
          Json::parse(std::ifstream(run / u["report"].get<std::string>()));
    return out;
  }
  // Each unit's points against its own truth: max |mag err| over 8-35 Hz, and the phase inside
  // the arrival path's bound.
  void expect_matches_truth(const Json& unit_report, const std::string& position) {
    Json truth;
    for (const auto& e : bench_->endpoints()["imus"])
      if (e["position"] == position)
        truth = Json::parse(std::ifstream(e["truth"].get<std::string>()));
    ASSERT_TRUE(truth.is_object()) << position;
    double max_mag = 0;
    int checked = 0;
    for (const auto& p : unit_report["steps"][0]["points"]) {
      const double f = p["f_hz"];
      if (f < 8 || f > 35) continue;
      using sweepbench::testing::truth_at;
      max_mag = std::max(
          max_mag, std::abs(p["mag_db"].get<double>() - truth_at(truth["points"], f, "mag_db")));
      EXPECT_LE(std::abs(p["phase_deg"].get<double>() - truth_at(truth["points"], f, "phase_deg")),
                360 * f * 0.6e-3 + 0.3)
          << position << " at " << f << " Hz";
      ++checked;
    }
    EXPECT_GT(checked, 50) << position;
    EXPECT_LT(max_mag, 0.05) << position;
    std::printf("[ %s ] max |mag err| %.4f dB over 8-35 Hz\n", position.c_str(), max_mag);
  }

  Json scenario_;
};

TEST_F(DaemonUnitsTest, FourUnitsInOneSweepEachGetTheirOwnVerdictAndReport) {
  const Cmd c = cli("run " + write_test(four_units_test()) + " --wait");
  ASSERT_EQ(c.code, 0) << c.out << c.err << slurp(dir_.path() / "daemon.log");
  for (int k = 1; k <= 4; ++k) {
    const std::string line =
        "unit SIM-4U-" + std::to_string(k) + " at P" + std::to_string(k) + ": pass (done)";
    EXPECT_NE(c.out.find(line), std::string::npos) << line << "\n" << c.out;
  }
  fs::path run;
  for (const auto& e : fs::directory_iterator(runs()))
    if (e.is_directory()) run = e.path();  // the one run
  ASSERT_FALSE(run.empty());
  const Json report = run_report(run);
  EXPECT_EQ(report["state"], "done");
  EXPECT_EQ(report["verdict"], "pass");
  EXPECT_TRUE(report["steps"].empty());
  EXPECT_FALSE(report.contains("unit"));
  ASSERT_EQ(report["units"].size(), 4u);
  const auto units = unit_reports(run);
  std::set<std::string> uuids;
  for (const auto& u : report["units"]) {
    const std::string serial = u["serial_number"], position = u["position"];
    EXPECT_EQ(u["verdict"], "pass") << serial;
    const Json& r = units.at(serial);
    EXPECT_EQ(r["run_id"], report["run_id"].get<std::string>() + "/" + serial);
    EXPECT_EQ(r["unit"]["position"], position);
    EXPECT_EQ(r["unit"]["serial_number"], serial);
    EXPECT_EQ(r["sweep"]["run_uuid"], report["traceability"]["run_uuid"]);
    uuids.insert(r["traceability"]["run_uuid"].get<std::string>());
    ASSERT_EQ(r["steps"].size(), 1u);
    EXPECT_EQ(r["steps"][0]["stream"], "imu-" + position);
    EXPECT_EQ(r["steps"][0]["counters"]["imu"]["lost_samples"], 0) << serial;
    EXPECT_GT(r["steps"][0]["imu_samples"].get<int>(), 1500) << serial;
    EXPECT_TRUE(fs::exists(run / "units" / serial / "report.html")) << serial;
    EXPECT_TRUE(fs::exists(run / "units" / serial / "bode.csv")) << serial;
    expect_matches_truth(r, position);
  }
  EXPECT_EQ(uuids.size(), 4u) << "each unit's result has its own UUID";
  // One recording for all: a stream per unit and the one reference.
  for (int k = 1; k <= 4; ++k)
    EXPECT_TRUE(fs::exists(run / "streams" / ("imu-P" + std::to_string(k) + ".sbs"))) << k;
  EXPECT_TRUE(fs::exists(run / "streams" / "adc.sbs"));
  const std::string events = slurp(run / "events.jsonl");
  EXPECT_EQ(events.find("unit_fault"), std::string::npos) << events;
}

TEST_F(DaemonUnitsTest, AUnitStalledMidSweepIsAFaultAloneTheOthersPass) {
  const Cmd started = cli("run " + write_test(four_units_test()) + " --json");
  ASSERT_EQ(started.code, 0) << started.err;
  const std::string run_id = Json::parse(started.out)["run_id"];
  ASSERT_TRUE(wait_status([](const Json& s) { return s["state"] == "sweeping"; }, 15000));
  std::this_thread::sleep_for(std::chrono::milliseconds(1000));  // a second of the sweep
  {
    // P2 (the 2nd of the scenario's imus) sends nothing for 2 s, the others go on.
    ModbusClient m(bench_->endpoints());
    ASSERT_EQ(modbus_write_register(m.ctx(), sweepbench::sim::kMagicImuStallMsRegister, 2000), 1);
    ASSERT_EQ(modbus_write_register(m.ctx(), sweepbench::sim::kMagicImuStallPositionRegister, 2),
              1);
    ASSERT_EQ(modbus_write_register(m.ctx(), sweepbench::sim::kMagicInjectRegister, 6), 1);
    (void)m.input("state");  // the inject acts on the next request
  }
  ASSERT_TRUE(wait_status([](const Json& s) { return !s["active"].get<bool>(); }, 30000));
  const fs::path run = runs() / run_id;
  const Json report = run_report(run);
  EXPECT_EQ(report["state"], "done") << report["reason"];
  std::map<std::string, Json> by_position;
  for (const auto& u : report["units"]) by_position[u["position"].get<std::string>()] = u;
  ASSERT_EQ(by_position.size(), 4u);
  EXPECT_EQ(by_position["P2"]["state"], "fault");
  EXPECT_EQ(by_position["P2"]["verdict"], "error");
  EXPECT_NE(by_position["P2"]["reason"].get<std::string>().find("IMU stream lost"),
            std::string::npos)
      << by_position["P2"]["reason"];
  const auto units = unit_reports(run);
  for (const char* p : {"P1", "P3", "P4"}) {
    EXPECT_EQ(by_position[p]["verdict"], "pass") << p << by_position[p].dump();
    expect_matches_truth(units.at(by_position[p]["serial_number"].get<std::string>()), p);
  }
  EXPECT_EQ(report["verdict"], "error") << "the worst of the units'";
  // The table ran the sweep out: it was never stopped for the lost stream.
  std::ifstream ev(run / "events.jsonl");
  std::string line, states;
  int unit_faults = 0, stopped = 0;
  bool sweeping = false, fault_while_sweeping = false;
  while (std::getline(ev, line)) {
    const Json e = Json::parse(line);
    if (e["event"] == "state") {
      states += e["to"].get<std::string>() + " ";
      sweeping = e["to"] == "sweeping";
    }
    if (e["event"] == "unit_fault") {
      ++unit_faults;
      EXPECT_EQ(e["position"], "P2");
      fault_while_sweeping = fault_while_sweeping || sweeping;
    }
    if (e["event"] == "table_stopped") ++stopped;
  }
  EXPECT_EQ(unit_faults, 1);
  EXPECT_TRUE(fault_while_sweeping);
  EXPECT_EQ(stopped, 0);
  EXPECT_EQ(states, "arming sweeping settling analysing done ");
  // `report` prints every unit's line; its exit status is the worst verdict's (error: 2).
  const Cmd rep = cli("report " + run_id);
  EXPECT_EQ(rep.code, 2) << rep.out;
  EXPECT_NE(rep.out.find("unit SIM-4U-2 at P2: error (fault): IMU stream lost"), std::string::npos)
      << rep.out;
  EXPECT_NE(rep.out.find("unit SIM-4U-3 at P3: pass (done)"), std::string::npos) << rep.out;
}

class DaemonUnitsWrongSignTest : public DaemonUnitsTest {
 protected:
  void adjust_scenario(Json& scenario) const override { scenario["imus"][3]["axis_sign"] = -1; }
};

TEST_F(DaemonUnitsWrongSignTest, AUnitMountedWithTheWrongSignFailsAlone) {
  const Cmd c = cli("run " + write_test(four_units_test()) + " --wait");
  EXPECT_EQ(c.code, 1) << c.out << c.err << slurp(dir_.path() / "daemon.log");
  EXPECT_NE(c.out.find("unit SIM-4U-4 at P4: fail (done)"), std::string::npos) << c.out;
  EXPECT_NE(c.out.find("polarity reversed"), std::string::npos) << c.out;
  for (int k = 1; k <= 3; ++k)
    EXPECT_NE(c.out.find("unit SIM-4U-" + std::to_string(k) + " at P" + std::to_string(k) +
                         ": pass (done)"),
              std::string::npos)
        << k << "\n"
        << c.out;
}

}  // namespace
