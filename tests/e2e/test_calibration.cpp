// The bench calibration procedure (docs/timing.md) end to end: benchsim with an ideal reference
// IMU (H = 1, no averaging) behind 2 ms +-0.1 ms of serial transport latency, `sweepbench
// capture` with the uncalibrated bench (imu.latency_s = 0), `sweepbench calibrate --update-bench`;
// then the same bench with the paper IMU, captured with the calibrated config: its phase must be
// the IMU's alone (truth.json imu_points) within what the arrival-time jitter leaves.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "tests/sim/benchsim_process.h"
#include "tests/support/short_scenario.h"
#include "tests/support/truth_table.h"

namespace {

using sweepbench::sim::testing::LiveBenchsim;
using sweepbench::sim::testing::ScratchDir;
namespace fs = std::filesystem;

constexpr double kLatency_s = 0.002;
constexpr double kJitter_s = 0.0001;

nlohmann::json scenario(const char* model, int average) {
  auto j = sweepbench::testing::short_scenario("calibration-e2e", R"({"seed": 11})");
  j["imu"]["model"] = model;
  j["imu"]["average"] = average;
  j["imu"]["latency_s"] = kLatency_s;
  j["imu"]["jitter_s"] = kJitter_s;
  return j;
}

int run(const std::string& command) {
  return std::system(command.c_str());
}

const std::string kSweepbench = std::string(SWEEPBENCH_BINARY_DIR) + "/daemon/sweepbench";

void capture(const ScratchDir& dir, const std::string& bench, const std::string& out) {
  ASSERT_EQ(
      run(kSweepbench + " capture --config " + bench + " --endpoints " +
          (dir.path() / "endpoints.json").string() +
          " --seconds 6.5 --sweep 2,40,4 --amplitude-dps 20 --out " + out + " > " + out + ".json"),
      0);
}

TEST(Calibration, IdealImuRunCalibratesTheLatencyAndTheNextRunReadsTheImuAlone) {
  ScratchDir dir;
  const std::string bench = (dir.path() / "bench.json").string();
  fs::copy_file(std::string(SWEEPBENCH_SOURCE_DIR) + "/config/benches/sim-serial.json", bench);
  {
    LiveBenchsim sim(scenario("ideal", 1).dump(), dir);
    capture(dir, bench, (dir.path() / "cal").string());
  }
  const std::string cal_json = (dir.path() / "cal-result.json").string();
  ASSERT_EQ(run(kSweepbench + " calibrate --run " + (dir.path() / "cal").string() + " --json " +
                cal_json + " --update-bench " + bench),
            0);
  const auto cal = nlohmann::json::parse(std::ifstream(cal_json));
  const double tau = cal["residual_delay_s"];
  std::printf("calibrated residual delay %.4f ms +- %.4f ms (benchsim: %.1f +- %.1f ms)\n",
              tau * 1e3, cal["uncertainty_s"].get<double>() * 1e3, kLatency_s * 1e3,
              kJitter_s * 1e3);
  EXPECT_EQ(cal["setting"], "imu.latency_s");
  EXPECT_EQ(cal["time_basis"], "host_arrival");
  // The one-sided clock fit finds the least delay (latency - jitter) plus the reader's own
  // wake-up delay (up to a few tenths of a ms on this VM).
  EXPECT_GE(tau, kLatency_s - kJitter_s - 50e-6);
  EXPECT_LE(tau, kLatency_s + 1e-3);
  EXPECT_LT(std::abs(cal["mag_mean_db"].get<double>()), 0.01) << "the ideal IMU has unit gain";
  const auto updated = nlohmann::json::parse(std::ifstream(bench));
  EXPECT_DOUBLE_EQ(updated["imu"]["latency_s"].get<double>(), tau);

  // The unit under test on the calibrated bench.
  ScratchDir dir2;
  LiveBenchsim sim(scenario("paper", 5).dump(), dir2);
  const std::string run_dir = (dir2.path() / "run").string();
  capture(dir2, bench, run_dir);
  ASSERT_EQ(run(kSweepbench + " analyze --run " + run_dir + " --f-min 3 --f-max 35 --json " +
                run_dir + "/report.json"),
            0);
  const auto report = nlohmann::json::parse(std::ifstream(run_dir + "/report.json"));
  const auto truth =
      nlohmann::json::parse(std::ifstream(sim.endpoints()["truth"].get<std::string>()));
  double max_phase = 0.0;
  int n = 0;
  for (const auto& p : report["points"]) {
    const double f = p["f_hz"];
    if (f < 8 || f > 35) continue;
    max_phase = std::max(max_phase, std::abs(p["phase_deg"].get<double>() -
                                             sweepbench::testing::truth_at(truth["imu_points"], f, "phase_deg")));
    ++n;
  }
  std::printf("calibrated bench, paper IMU: max |phase err| %.3f deg over 8-35 Hz (%d points)\n",
              max_phase, n);
  EXPECT_GT(n, 50);
  // What is left is run-to-run variation of the least delay (reader wake-ups, load): bounded
  // here by 0.5 ms at 35 Hz; docs/timing.md has the measured table.
  EXPECT_LE(max_phase, 360 * 35 * 0.5e-3);
}

TEST(Calibration, BadInputsAreClearErrors) {
  ScratchDir dir;
  const std::string out = (dir.path() / "err.txt").string();
  EXPECT_EQ(WEXITSTATUS(run(kSweepbench + " calibrate --run " + (dir.path() / "nope").string() +
                            " 2> " + out)),
            2);
  std::stringstream s;
  s << std::ifstream(out).rdbuf();
  EXPECT_NE(s.str().find("nope"), std::string::npos) << s.str();
  EXPECT_EQ(WEXITSTATUS(run(kSweepbench + " calibrate --run " + dir.path().string() + " --known " +
                            (dir.path() / "missing.json").string() + " 2> " + out)),
            2);
  std::stringstream s2;
  s2 << std::ifstream(out).rdbuf();
  EXPECT_NE(s2.str().find("missing.json"), std::string::npos) << s2.str();
}

}  // namespace
