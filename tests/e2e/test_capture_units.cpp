// End to end, several units in one sweep: benchsim's four-unit fixture (sim/scenarios/
// four-units.json: P1, P2 serial, P3, P4 on one CAN bus with id offsets), `sweepbench capture`
// with config/benches/sim-four-units.json (one driver, ring and stream per position, the one
// ADC reference), `sweepbench analyze --run` analysing every unit, each compared with its own
// truth (the endpoints' imus[i].truth). Bounds as tests/e2e/test_capture.cpp's arrival-time
// path: magnitude 0.05 dB over 8-35 Hz, phase 360 f 0.6 ms + 0.3 deg.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "tests/sim/benchsim_process.h"
#include "tests/support/truth_table.h"

namespace {

using nlohmann::json;
using sweepbench::sim::testing::LiveBenchsim;
using sweepbench::sim::testing::ScratchDir;

const std::string kSrc = SWEEPBENCH_SOURCE_DIR;
const std::string kSweepbench = std::string(SWEEPBENCH_BINARY_DIR) + "/daemon/sweepbench";

json four_units() {
  return json::parse(std::ifstream(kSrc + "/sim/scenarios/four-units.json"));
}

// Captures the scenario's sweep with the four-unit bench (benchsim live, its endpoints in dir)
// into dir/run; the capture's JSON.
json capture(const ScratchDir& dir) {
  const std::string cmd = kSweepbench + " capture --config " + kSrc +
                          "/config/benches/sim-four-units.json --endpoints " +
                          (dir.path() / "endpoints.json").string() +
                          " --seconds 6.5 --sweep 2,40,4 --amplitude-dps 20 --out " +
                          (dir.path() / "run").string() + " > " +
                          (dir.path() / "capture.json").string();
  EXPECT_EQ(std::system(cmd.c_str()), 0);
  return json::parse(std::ifstream(dir.path() / "capture.json"));
}

// Max |mag err| and max phase excess over the bound, 8-35 Hz, of one unit's report points.
std::pair<double, double> errors(const json& points, const json& truth) {
  double max_mag = 0, max_excess = -1e9;
  int checked = 0;
  for (const auto& p : points) {
    const double f = p["f_hz"];
    if (f < 8 || f > 35) continue;
    const double mag =
        p["mag_db"].get<double>() - sweepbench::testing::truth_at(truth["points"], f, "mag_db");
    const double phase = p["phase_deg"].get<double>() -
                         sweepbench::testing::truth_at(truth["points"], f, "phase_deg");
    max_mag = std::max(max_mag, std::abs(mag));
    max_excess = std::max(max_excess, std::abs(phase) - (360 * f * 0.6e-3 + 0.3));
    ++checked;
  }
  EXPECT_GT(checked, 50);
  return {max_mag, max_excess};
}

std::map<std::string, json> truths(const LiveBenchsim& bench) {
  std::map<std::string, json> out;
  for (const auto& e : bench.endpoints()["imus"])
    out[e["position"]] = json::parse(std::ifstream(e["truth"].get<std::string>()));
  return out;
}

TEST(CaptureUnits, FourUnitsInOneSweepEachMatchTheirOwnTruth) {
  ScratchDir dir;
  LiveBenchsim bench(four_units().dump(), dir);
  const json cap = capture(dir);
  EXPECT_TRUE(cap["table_used"].get<bool>());
  EXPECT_FALSE(cap["stream_lost"].get<bool>());
  for (const char* p : {"imu-P1", "imu-P2", "imu-P3", "imu-P4"}) {
    EXPECT_GT(cap["imu_samples_by_stream"][p].get<int>(), 2000) << p;
    EXPECT_EQ(cap["counters"][p]["lost_samples"], 0) << p << cap["counters"][p].dump();
    EXPECT_EQ(cap["counters"][p]["overruns"], 0) << p;
  }
  // Frames of the other CAN position are on the bus but never decoded as this one's.
  EXPECT_GT(cap["counters"]["imu-P3"]["unknown_ids"].get<int>(), 0);

  const std::string run = (dir.path() / "run").string();
  const std::string report = (dir.path() / "units.json").string();
  ASSERT_EQ(std::system((kSweepbench + " analyze --run " + run + " --f-min 3 --f-max 35 --json " +
                         report + " > " + (dir.path() / "analyze.txt").string())
                            .c_str()),
            0);
  std::stringstream lines;
  lines << std::ifstream(dir.path() / "analyze.txt").rdbuf();
  const json units = json::parse(std::ifstream(report))["units"];
  ASSERT_EQ(units.size(), 4u);
  const auto truth = truths(bench);
  ASSERT_EQ(truth.size(), 4u);
  for (const auto& u : units) {
    const std::string position = u["position"];
    ASSERT_FALSE(u.contains("error")) << u["error"];
    EXPECT_NE(lines.str().find(position + ": "), std::string::npos) << "a line per unit";
    const auto [mag, excess] = errors(u["points"], truth.at(position));
    std::printf(
        "[ %s ] %s, time source %s: max |mag err| %.4f dB, phase within its bound by %.3f deg\n",
        position.c_str(), u["stream"].get<std::string>().c_str(),
        u["run"]["time_source"]["response"].get<std::string>().c_str(), mag, -excess);
    EXPECT_LT(mag, 0.05) << position;
    EXPECT_LE(excess, 0.0) << position;
  }
  // One unit alone: the same numbers as its entry above.
  const std::string one = (dir.path() / "p3.json").string();
  ASSERT_EQ(std::system((kSweepbench + " analyze --run " + run +
                         " --position P3 --f-min 3 --f-max 35 --json " + one + " > /dev/null")
                            .c_str()),
            0);
  EXPECT_EQ(json::parse(std::ifstream(one))["points"], units[2]["points"]);
  // A position the run did not record, and --csv without a position, are clear errors.
  EXPECT_NE(std::system((kSweepbench + " analyze --run " + run + " --position P9 --f-min 3 " +
                         "--f-max 35 2> " + (dir.path() / "err.txt").string())
                            .c_str()),
            0);
  std::stringstream err;
  err << std::ifstream(dir.path() / "err.txt").rdbuf();
  EXPECT_NE(err.str().find(
                "no IMU stream \"imu-P9\" recorded (recorded: imu-P1, imu-P2, imu-P3, imu-P4)"),
            std::string::npos)
      << err.str();
  EXPECT_NE(std::system((kSweepbench + " analyze --run " + run + " --f-min 3 --f-max 35 --csv " +
                         (dir.path() / "x.csv").string() + " 2> /dev/null")
                            .c_str()),
            0);
}

// Isolation: P2's stream stalls mid-sweep (its own fault knob). The stream is lost and
// reported for P2 alone; the table is not stopped for it and the three others record on and
// match their truths.
TEST(CaptureUnits, AUnitStalledMidSweepIsLostAloneTheOthersRecordOn) {
  ScratchDir dir;
  json scenario = four_units();
  scenario["imus"][1]["faults"] = {{"stall_at_s", 4.0}, {"stall_s", 1.5}};
  LiveBenchsim bench(scenario.dump(), dir);
  const json cap = capture(dir);
  EXPECT_TRUE(cap["stream_lost"].get<bool>());
  const std::string run = (dir.path() / "run").string();
  std::ifstream events(run + "/events.jsonl");
  std::string line;
  int lost_p2 = 0, lost_other = 0, stopped_for_loss = 0;
  while (std::getline(events, line)) {
    const json e = json::parse(line);
    if (e["event"] == "stream_lost") (e["device"] == "imu-P2" ? lost_p2 : lost_other)++;
    if (e["event"] == "table_stopped" && e["reason"] == "IMU stream lost") ++stopped_for_loss;
  }
  EXPECT_GE(lost_p2, 1);
  EXPECT_EQ(lost_other, 0);
  EXPECT_EQ(stopped_for_loss, 0) << "one unit's loss does not stop the sweep for the others";
  for (const char* p : {"imu-P1", "imu-P3", "imu-P4"})
    EXPECT_EQ(cap["counters"][p]["lost_samples"], 0) << p;
  EXPECT_GT(cap["counters"]["imu-P2"]["lost_samples"].get<int>(), 100);

  const std::string report = (dir.path() / "units.json").string();
  (void)std::system((kSweepbench + " analyze --run " + run + " --f-min 3 --f-max 35 --json " +
                     report + " > /dev/null")
                        .c_str());
  const json units = json::parse(std::ifstream(report))["units"];
  ASSERT_EQ(units.size(), 4u);
  const auto truth = truths(bench);
  for (const auto& u : units) {
    if (u["position"] == "P2") continue;  // its verdict is the daemon's validity check's
    ASSERT_FALSE(u.contains("error")) << u["error"];
    const auto [mag, excess] = errors(u["points"], truth.at(u["position"].get<std::string>()));
    EXPECT_LT(mag, 0.05) << u["position"];
    EXPECT_LE(excess, 0.0) << u["position"];
  }
}

}  // namespace
