// End to end (benchsim live + sweepbenchd + `sweepbench run --wait`): invalid is not fail, and
// the unit at rest. Each a short run of the shared fixture's scenario (the paper IMU, 2-40 Hz in
// 4 s) with one benchsim knob:
// - table harmonic distortion (10 % third harmonic): the step is `invalid` (exit 3), its THD
//   check names the measured distortion; the limits are still reported;
// - a table servo gain error of -30 %: `invalid` by the tracking-error check;
// - IMU bias and white noise: bias and noise density at rest (10 s) within 10 % of benchsim's
//   truth, and the unit passes its rest limits;
// - a stuck IMU axis: the unit fails at rest (exit 1) and its sweep is skipped (the table never
//   started: no "sweep_started" in events.jsonl).
// Every wait is bounded by the fixture; no test asserts a wall-clock time.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <string>

#include "tests/support/daemon_fixture.h"

namespace {

using namespace sweepbench::testing::daemon_e2e;
namespace fs = std::filesystem;
using Json = nlohmann::json;

class ValidityTest : public DaemonTest {
 protected:
  // The scenario's merge patch (RFC 7386) for this test's benchsim.
  virtual const char* patch() const = 0;
  Json base_scenario() const override {
    Json sc = scenario();
    sc.merge_patch(Json::parse(patch()));
    return sc;
  }
  // `run TEST --wait --json`: the exit status and the run's report.json.
  std::pair<int, Json> run_test(const Json& test) {
    const Cmd c = cli("run " + write_test(test) + " --wait --json");
    const Json out = Json::parse(c.out, nullptr, false);
    if (!out.is_object() || !out.contains("run_dir")) {
      ADD_FAILURE() << c.out << c.err << slurp(dir_.path() / "daemon.log");
      return {c.code, Json()};
    }
    run_dir_ = out["run_dir"].get<std::string>();
    return {c.code, Json::parse(std::ifstream(fs::path(run_dir_) / "report.json"))};
  }
  static Json check(const Json& step, const std::string& name) {
    for (const auto& c : step["validity"])
      if (c["check"] == name) return c;
    ADD_FAILURE() << "no check " << name << " in " << step["validity"].dump();
    return Json::object();
  }
  std::string run_dir_;
};

class DistortedTableTest : public ValidityTest {
  const char* patch() const override { return R"({"table": {"harmonics": {"h3": 0.1}}})"; }
};

TEST_F(DistortedTableTest, HarmonicDistortionMakesTheStepInvalidNotFailed) {
  const auto [code, report] = run_test(shipped_test());
  ASSERT_TRUE(report.is_object());
  EXPECT_EQ(code, 3) << report.dump().substr(0, 2000);
  EXPECT_EQ(report["verdict"], "invalid");
  const Json& step = report["steps"][0];
  EXPECT_EQ(step["verdict"], "invalid");
  const Json thd = check(step, "thd_pct");
  EXPECT_FALSE(thd["ok"].get<bool>()) << thd.dump();
  EXPECT_NEAR(thd["measured"].get<double>(), 10.0, 1.0) << thd.dump();
  EXPECT_EQ(thd["limit"], 5.0);
  EXPECT_TRUE(check(step, "tracking_error_pct")["ok"].get<bool>());
  bool named = false;
  for (const auto& why : step["verdict_reasons"])
    named = named || why.get<std::string>().find("distortion") != std::string::npos;
  EXPECT_TRUE(named) << step["verdict_reasons"].dump();
}

class TrackingErrorTest : public ValidityTest {
  const char* patch() const override { return R"({"table": {"amplitude_error_pct": -30}})"; }
};

TEST_F(TrackingErrorTest, AServoGainErrorMakesTheStepInvalidByItsTrackingError) {
  const auto [code, report] = run_test(shipped_test());
  ASSERT_TRUE(report.is_object());
  EXPECT_EQ(code, 3);
  EXPECT_EQ(report["verdict"], "invalid");
  const Json& step = report["steps"][0];
  const Json tracking = check(step, "tracking_error_pct");
  EXPECT_FALSE(tracking["ok"].get<bool>()) << tracking.dump();
  EXPECT_NEAR(tracking["measured"].get<double>(), 30.0, 1.5) << tracking.dump();
  EXPECT_TRUE(check(step, "thd_pct")["ok"].get<bool>());
  // The same-instant ratio does not care how far the table moved: the limits still pass.
  for (const auto& v : step["verdicts"]) EXPECT_EQ(v["outcome"], "pass") << v.dump();
}

// benchsim's IMU: 0.05 deg/s white per internal sample at 2 kHz, averaged over 5 and decimated
// by 5 (white at 400 Hz with sd 0.05 / sqrt(5)): density 0.05 / sqrt(5) * sqrt(2 / 400).
constexpr double kBiasDps = 0.5;
constexpr double kWhiteDps = 0.05;
const double kDensityTruth = kWhiteDps / std::sqrt(5.0) * std::sqrt(2.0 / 400.0);

class NoisyImuTest : public ValidityTest {
  const char* patch() const override {
    return R"({"imu": {"noise": {"bias_dps": 0.5, "white_dps": 0.05}}})";
  }
};

TEST_F(NoisyImuTest, BiasAndNoiseDensityAtRestMatchTheSimulatedImu) {
  Json t = shipped_test();
  // The density's precision is about 1 / sqrt(band x time) in power: 10 s over the 3-35 Hz
  // band give 3 % (1 sigma) in density, so 10 % is over 3 sigma (2 s would give 7 %).
  t["sweep"]["rest_s"] = 10;
  t["limits"]["max_bias_dps"] = 1.0;
  t["limits"]["max_noise_density_dps_per_rthz"] = 0.01;
  t["limits"]["min_noise_density_dps_per_rthz"] = 1e-4;
  const auto [code, report] = run_test(t);
  ASSERT_TRUE(report.is_object());
  EXPECT_EQ(code, 0) << report["steps"][0]["verdict_reasons"].dump();
  const Json& rest = report["steps"][0]["rest"];
  ASSERT_TRUE(rest.is_object()) << report["steps"][0].dump().substr(0, 1000);
  ASSERT_EQ(rest["axes"].size(), 3u);
  for (const auto& a : rest["axes"]) {
    EXPECT_NEAR(a["bias_dps"].get<double>(), kBiasDps, 0.1 * kBiasDps) << a.dump();
    EXPECT_NEAR(a["noise_density_dps_per_rthz"].get<double>(), kDensityTruth,
                0.1 * kDensityTruth)
        << a.dump();
    EXPECT_FALSE(a["stuck"].get<bool>());
  }
  int rest_verdicts = 0;
  for (const auto& v : report["steps"][0]["verdicts"])
    if (v["limit"].get<std::string>().rfind("rest.", 0) == 0) {
      ++rest_verdicts;
      EXPECT_EQ(v["outcome"], "pass") << v.dump();
    }
  EXPECT_EQ(rest_verdicts, 9);  // 3 limits x 3 axes
}

class StuckAxisTest : public ValidityTest {
  const char* patch() const override {
    return R"({"imu": {"noise": {"white_dps": 0.05}, "stuck_axes": {"y": 0.25}}})";
  }
};

TEST_F(StuckAxisTest, ADeadAxisFailsAtRestWithoutSweeping) {
  Json t = shipped_test();
  t["limits"]["min_noise_density_dps_per_rthz"] = 1e-4;
  const auto [code, report] = run_test(t);
  ASSERT_TRUE(report.is_object());
  EXPECT_EQ(code, 1);
  EXPECT_EQ(report["verdict"], "fail");
  const Json& step = report["steps"][0];
  EXPECT_FALSE(step["swept"].get<bool>());
  bool stuck_named = false;
  for (const auto& v : step["verdicts"]) {
    if (v["limit"] == "rest.min_noise_density_dps_per_rthz.y") {
      EXPECT_EQ(v["outcome"], "fail") << v.dump();
      stuck_named = v["text"].get<std::string>().find("stuck") != std::string::npos;
    } else {
      EXPECT_EQ(v["outcome"], "pass") << v.dump();
    }
  }
  EXPECT_TRUE(stuck_named) << step["verdicts"].dump();
  // The table never moved: no sweep was started, and the skip is in the step's events.
  const std::string events = slurp(fs::path(run_dir_) / "events.jsonl");
  EXPECT_EQ(events.find("\"sweep_started\""), std::string::npos);
  EXPECT_NE(events.find("\"sweep_skipped\""), std::string::npos);
}

}  // namespace
