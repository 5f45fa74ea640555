// End to end: benchsim live, `sweepbench capture` (table commanded over Modbus, IMU via serial
// or CAN, angle via IIO), `sweepbench analyze --run`, compared with benchsim's truth.json.
//
// Bounds (stated here, measured values printed): magnitude within 0.05 dB over 8-35 Hz (the
// response uses the counter-based device-time model, so magnitude is essentially exact).
// Phase: the IMU clock is fitted to arrival times with the one-sided (lower envelope) model,
// so model time = sample time + the *minimum* transport latency, while truth carries the mean
// (latency_s = 1 ms, jitter +-0.2 ms uniform): a lead of up to jitter_s = 0.2 ms is expected,
// i.e. 360 * f * 0.2e-3 deg (2.5 deg at 35 Hz); on a loaded machine benchsim's sender runs
// late too, which shows as a lag (measured down to -0.31 ms). We allow 360 * f * 0.6e-3 +
// 0.3 deg: this checks the arrival path is sane, not accurate; the strobe is for accuracy.
// With the strobe (benchsim's GPIO, bench configs *-strobe.json) each sample is timed by its
// own edge: the phase is the IMU's alone (truth.json "imu_points", no transport latency) and
// must meet the accuracy suite's 0.1 deg.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "tests/sim/benchsim_process.h"
#include "tests/support/short_scenario.h"
#include "tests/support/strobe_checks.h"
#include "tests/support/truth_table.h"

namespace {

using sweepbench::sim::testing::LiveBenchsim;
using sweepbench::sim::testing::ScratchDir;

// vcan: benchsim sends the IMU's frames on that SocketCAN interface instead of its test socket.
nlohmann::json scenario(bool strobe, const std::string& vcan = "") {
  auto j = sweepbench::testing::short_scenario("capture-e2e", R"({"transports": {"imu_can": {}}})");
  if (!vcan.empty()) j["transports"]["imu_can"]["interface"] = vcan;
  if (strobe) {
    j["transports"]["gpio"] = nlohmann::json::object();
    j["gpio"] = {{"imu_strobe", true}};
  }
  return j;
}

int run(const std::string& command) {
  return std::system(command.c_str());
}

// Captures the short sweep on the bench config `bench_file`, analyses it and checks it against
// benchsim's truth (the bounds at the top).
void capture_and_check(const char* bench_file, const std::string& vcan = "") {
  const bool strobe = std::string(bench_file).find("strobe") != std::string::npos;
  ScratchDir dir;
  LiveBenchsim bench(scenario(strobe, vcan).dump(), dir);
  const std::string sweepbench = std::string(SWEEPBENCH_BINARY_DIR) + "/daemon/sweepbench";
  const std::string config = std::string(SWEEPBENCH_SOURCE_DIR) + "/config/benches/" + bench_file;
  const std::string run_dir = (dir.path() / "run").string();
  const std::string endpoints = (dir.path() / "endpoints.json").string();
  ASSERT_EQ(run(sweepbench + " capture --config " + config + " --endpoints " + endpoints +
                " --seconds 6.5 --sweep 2,40,4 --amplitude-dps 20 --out " + run_dir + " > " +
                (dir.path() / "capture.json").string()),
            0);
  const auto cap = nlohmann::json::parse(std::ifstream(dir.path() / "capture.json"));
  EXPECT_TRUE(cap["table_used"].get<bool>());
  EXPECT_EQ(cap["counters"]["imu"]["lost_samples"], 0) << cap["counters"]["imu"].dump();
  EXPECT_EQ(cap["counters"]["imu"]["overruns"], 0);
  EXPECT_EQ(cap["counters"]["adc"]["overruns"], 0);
  EXPECT_GT(cap["imu_samples"].get<int>(), 2000);
  if (strobe) {
    // The session's counters include the stream's start (tests/support/strobe_checks.h). The
    // phase bound below is the check that every sample kept its own edge.
    const auto& c = cap["counters"]["strobe"];
    sweepbench::testing::expect_strobe_counters_sane(c);
    EXPECT_LT(sweepbench::testing::unmatched_share_in_recording(run_dir + "/streams/imu.sbs"), 0.01);
    // Every sample passed the strobe matcher: those recorded and those the settle discarded.
    EXPECT_EQ(c["matched"].get<int>() + c["unmatched"].get<int>(),
              cap["imu_samples"].get<int>() + cap["imu_discarded"].get<int>());
  }

  // Nothing is written into the run directory unless asked; --json/--csv say where.
  ASSERT_EQ(run(sweepbench + " analyze --run " + run_dir + " --f-min 3 --f-max 35"), 0);
  EXPECT_FALSE(std::filesystem::exists(run_dir + "/report.json"));
  EXPECT_FALSE(std::filesystem::exists(run_dir + "/bode.csv"));
  ASSERT_EQ(run(sweepbench + " analyze --run " + run_dir + " --f-min 3 --f-max 35 --json " +
                run_dir + "/report.json --csv " + run_dir + "/bode.csv"),
            0);
  const auto report = nlohmann::json::parse(std::ifstream(run_dir + "/report.json"));
  EXPECT_TRUE(std::filesystem::exists(run_dir + "/bode.csv"));
  const auto truth =
      nlohmann::json::parse(std::ifstream(bench.endpoints()["truth"].get<std::string>()));
  const auto& truth_points = truth[strobe ? "imu_points" : "points"];
  double max_mag = 0, max_phase_excess = 0, phase_err_at_30 = 0;
  int checked = 0;
  for (const auto& p : report["points"]) {
    const double f = p["f_hz"];
    if (f < 8 || f > 35) continue;
    const double mag_err = p["mag_db"].get<double>() - sweepbench::testing::truth_at(truth_points, f, "mag_db");
    const double phase_err =
        p["phase_deg"].get<double>() - sweepbench::testing::truth_at(truth_points, f, "phase_deg");
    max_mag = std::max(max_mag, std::abs(mag_err));
    const double phase_bound_deg = strobe ? 0.1 : 360 * f * 0.6e-3 + 0.3;
    max_phase_excess = std::max(max_phase_excess, std::abs(phase_err) - phase_bound_deg);
    if (std::abs(f - 30) < 0.5) phase_err_at_30 = phase_err;
    ++checked;
  }
  std::printf(
      "[ %s ] time source %s; %d points 8-35 Hz: max |mag err| %.4f dB, phase err at 30 Hz "
      "%+.3f deg (%.3f ms)\n",
      bench_file, report["run"]["time_source"]["response"].get<std::string>().c_str(), checked,
      max_mag, phase_err_at_30, phase_err_at_30 / (360 * 30) * 1e3);
  EXPECT_GT(checked, 50);
  EXPECT_LT(max_mag, strobe ? 0.01 : 0.05);  // with the strobe: the accuracy suite's bounds
  EXPECT_LE(max_phase_excess, 0.0);
  const bool can = std::string(bench_file).find("can") != std::string::npos;
  EXPECT_EQ(report["run"]["time_source"]["response"],
            strobe ? "strobe" : can ? "kernel" : "host_arrival");
}

class CaptureEndToEnd : public ::testing::TestWithParam<const char*> {};

TEST_P(CaptureEndToEnd, SweepCapturedAndAnalysedMatchesTruth) { capture_and_check(GetParam()); }

// The same on a real SocketCAN interface: benchsim sends on it as an IMU on the bus would, the
// driver reads it through AF_CAN with the kernel's filter and receive timestamps. Runs in
// scripts/vm-test.sh's VM (SWEEPBENCH_VCAN=vcan0); skipped elsewhere.
TEST(CaptureOnSocketCan, SweepCapturedOnVcanAndAnalysedMatchesTruth) {
  const char* vcan = std::getenv("SWEEPBENCH_VCAN");
  if (vcan == nullptr) GTEST_SKIP() << "SWEEPBENCH_VCAN is not set (scripts/vm-test.sh sets it)";
  capture_and_check("sim-socketcan.json", vcan);
}

INSTANTIATE_TEST_SUITE_P(Transports, CaptureEndToEnd,
                         ::testing::Values("sim-serial.json", "sim-can.json",
                                           "sim-serial-strobe.json", "sim-can-strobe.json"),
                         [](const ::testing::TestParamInfo<const char*>& param_info) {
                           const std::string p = param_info.param;
                           return std::string(p.find("can") != std::string::npos ? "Can"
                                                                                 : "Serial") +
                                  (p.find("strobe") != std::string::npos ? "Strobe" : "");
                         });

}  // namespace
