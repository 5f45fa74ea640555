// End to end (benchsim live + sweepbenchd + `sweepbench run --wait`): production acceptance
// with spec masks and guard bands, each a short run of the shared fixture's scenario (the paper
// IMU, 2-40 Hz in 4 s, analysed 3-35 Hz):
// - a unit inside its magnitude and phase masks and its peaking limit passes (exit 0), and a
//   gain limit whose bound sits on the unit's measured gain, within the guard band, gives
//   `retest` (exit 4);
// - a magnitude mask the simulated IMU violates fails (exit 1) and names its worst point;
// - a unit mounted with the wrong sign (step sign -1 against benchsim's axis_sign +1) fails
//   with "polarity reversed".
// Every wait is bounded by the fixture; no test asserts a wall-clock time.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <string>

#include "tests/support/daemon_fixture.h"

namespace {

using namespace sweepbench::testing::daemon_e2e;
namespace fs = std::filesystem;
using Json = nlohmann::json;

// The step's verdict of `limit` in report.json.
Json limit_verdict(const Json& step, const std::string& limit) {
  for (const auto& v : step["verdicts"])
    if (v["limit"] == limit) return v;
  ADD_FAILURE() << "no verdict " << limit << " in " << step["verdicts"].dump();
  return Json::object();
}

class AcceptanceTest : public DaemonTest {
 protected:
  // `run TEST --wait --json`: the exit status, and the run's report.json.
  std::pair<int, Json> run_test(const Json& test, Cmd* text = nullptr) {
    const Cmd c = cli("run " + write_test(test) + " --wait --json");
    const Json out = Json::parse(c.out, nullptr, false);
    if (!out.is_object() || !out.contains("run_dir")) {
      ADD_FAILURE() << c.out << c.err << slurp(dir_.path() / "daemon.log");
      return {c.code, Json()};
    }
    if (text) *text = cli("report " + out["run_id"].get<std::string>());
    const Json report =
        Json::parse(std::ifstream(fs::path(out["run_dir"].get<std::string>()) / "report.json"));
    EXPECT_EQ(out["verdict"], report["verdict"]);
    return {c.code, report};
  }
};

// The valid points of the short run start near 4.1 Hz (the windows of lower points are cut by
// the sweep's start): a mask from 3 Hz would not be covered (not evaluated, `invalid`), so the
// masks here span 5-35 Hz.
//
// Masks around the paper IMU over 5-35 Hz: it is within 0.3 dB of 0 dB, its phase lags by the
// chain's delay (about 1 ms of transport latency plus the averaging: some 30 deg at 35 Hz).
Json masked_test() {
  Json t = shipped_test();
  t["limits"]["magnitude_mask"] = Json::parse(R"([
    {"f_hz": 5, "min_db": -0.5, "max_db": 0.5},
    {"f_hz": 20, "min_db": -0.7, "max_db": 0.5},
    {"f_hz": 35, "min_db": -1.0, "max_db": 0.5}])");
  t["limits"]["phase_mask"] = Json::parse(R"([
    {"f_hz": 5, "min_deg": -15, "max_deg": 5},
    {"f_hz": 35, "min_deg": -60, "max_deg": 5}])");
  t["limits"]["max_peaking_db"] = 0.5;
  return t;
}

TEST_F(AcceptanceTest, UnitInsideItsMasksPassesAndALimitInItsGuardBandGivesRetest) {
  Cmd text;
  const auto [code, report] = run_test(masked_test(), &text);
  ASSERT_EQ(code, 0) << report["steps"][0]["verdicts"].dump();
  EXPECT_EQ(report["verdict"], "pass");
  const Json& step = report["steps"][0];
  EXPECT_EQ(step["verdict"], "pass");
  for (const auto& v : step["verdicts"]) {
    EXPECT_EQ(v["outcome"], "pass") << v.dump();
    EXPECT_TRUE(v["sigma"].is_number()) << v.dump();
    EXPECT_EQ(v["guard_sigma"], 2.0) << v.dump();
  }
  for (const char* mask : {"magnitude_mask", "phase_mask", "max_peaking_db"}) {
    const Json v = limit_verdict(step, mask);
    ASSERT_TRUE(v.contains("worst")) << v.dump();
    EXPECT_GT(v["worst"]["points_judged"].get<int>(), 100) << mask;
    EXPECT_GE(v["worst"]["margin"].get<double>(), 2.0 * v["worst"]["sigma"].get<double>());
  }
  EXPECT_EQ(limit_verdict(step, "polarity")["outcome"], "pass");
  // `report` prints one line per limit and exits with the verdict's status.
  EXPECT_EQ(text.code, 0);
  EXPECT_NE(text.out.find("pass magnitude_mask"), std::string::npos) << text.out;
  EXPECT_NE(text.out.find("polarity right"), std::string::npos) << text.out;

  // gains[0] (10 Hz) as measured, with its sigma: a lower bound placed exactly there leaves the
  // next run's margin within its run-to-run change, far inside a guard of 0.05 dB.
  const Json gain = limit_verdict(step, "gains[0]");
  const double measured_db = gain["measured"], sigma_db = gain["sigma"];
  ASSERT_GT(sigma_db, 0.0) << gain.dump();
  const double guard_sigma = 0.05 / sigma_db;
  // The guard must leave the polarity check (90 deg from its bound) clear.
  const Json polarity = limit_verdict(step, "polarity");
  ASSERT_LT(guard_sigma * polarity["sigma"].get<double>(), 45.0) << polarity.dump();
  Json t = shipped_test();
  Json g10 = Json::object();
  g10["f_hz"] = 10;
  g10["mag_db"] = measured_db + 0.5;
  g10["tolerance_db"] = 0.5;
  t["limits"] = Json::object();
  t["limits"]["gains"] = Json::array({g10});
  t["limits"]["guard_sigma"] = guard_sigma;
  const auto [retest_code, retest] = run_test(t);
  EXPECT_EQ(retest_code, 4) << retest["steps"][0]["verdicts"].dump();
  EXPECT_EQ(retest["verdict"], "retest");
  const Json& retest_step = retest["steps"][0];
  EXPECT_EQ(retest_step["verdict"], "retest");
  const Json g = limit_verdict(retest_step, "gains[0]");
  EXPECT_EQ(g["outcome"], "indeterminate") << g.dump();
  EXPECT_LT(std::abs(g["margin"].get<double>()),
            g["guard_sigma"].get<double>() * g["sigma"].get<double>());
  EXPECT_EQ(limit_verdict(retest_step, "polarity")["outcome"], "pass");
}

TEST_F(AcceptanceTest, ViolatedMagnitudeMaskFailsAndNamesItsWorstPoint) {
  // The paper IMU falls to about -0.2 dB at 35 Hz; this mask's max falls from 0.5 dB at 20 Hz to
  // -0.5 dB at 35 Hz, so the top of the band is outside by about 0.3 dB.
  Json t = shipped_test();
  t["limits"]["magnitude_mask"] = Json::parse(R"([
    {"f_hz": 5, "min_db": -1, "max_db": 0.5},
    {"f_hz": 20, "max_db": 0.5},
    {"f_hz": 35, "min_db": -1, "max_db": -0.5}])");
  const Cmd c = cli("run " + write_test(t) + " --wait");
  EXPECT_EQ(c.code, 1) << c.out << c.err;
  EXPECT_NE(c.out.find("FAIL magnitude_mask"), std::string::npos) << c.out;
  EXPECT_NE(c.out.find("worst at 3"), std::string::npos) << c.out;  // 3x.x Hz

  const auto [code, report] = run_test(t);
  EXPECT_EQ(code, 1);
  EXPECT_EQ(report["verdict"], "fail");
  const Json& step = report["steps"][0];
  EXPECT_EQ(step["verdict"], "fail");
  const Json v = limit_verdict(step, "magnitude_mask");
  EXPECT_EQ(v["outcome"], "fail") << v.dump();
  ASSERT_TRUE(v.contains("worst")) << v.dump();
  const Json& w = v["worst"];
  // The worst point is near the top, where the max bound is lowest.
  EXPECT_GT(w["f_hz"].get<double>(), 30.0) << v.dump();
  EXPECT_LT(w["margin"].get<double>(), -0.1) << v.dump();
  EXPECT_NEAR(w["margin"].get<double>(), w["bound"].get<double>() - w["value"].get<double>(),
              1e-9);
  char worst_at[64];
  std::snprintf(worst_at, sizeof worst_at, "worst at %.4g Hz", w["f_hz"].get<double>());
  EXPECT_NE(v["text"].get<std::string>().find(worst_at), std::string::npos) << v.dump();
  // Every other limit of the shipped test still passes: only the mask fails.
  for (const auto& other : step["verdicts"]) {
    if (other["limit"] != "magnitude_mask") {
      EXPECT_EQ(other["outcome"], "pass") << other.dump();
    }
  }
}

TEST_F(AcceptanceTest, UnitMountedWithTheWrongSignFailsAsPolarityReversed) {
  Json t = shipped_test();
  t["steps"][0]["sign"] = -1;  // benchsim's IMU is mounted with axis_sign +1
  const Cmd c = cli("run " + write_test(t) + " --wait");
  EXPECT_EQ(c.code, 1) << c.out << c.err;
  EXPECT_NE(c.out.find("polarity reversed"), std::string::npos) << c.out;
  const fs::path run = runs();
  ASSERT_TRUE(fs::exists(run));
  Json report;
  for (const auto& e : fs::directory_iterator(run))
    if (fs::exists(e.path() / "report.json"))
      report = Json::parse(std::ifstream(e.path() / "report.json"));
  ASSERT_TRUE(report.is_object());
  EXPECT_EQ(report["verdict"], "fail");
  const Json& step = report["steps"][0];
  EXPECT_EQ(step["sign"], -1);
  EXPECT_EQ(step["verdict"], "fail");
  const Json p = limit_verdict(step, "polarity");
  EXPECT_EQ(p["outcome"], "fail") << p.dump();
  EXPECT_GT(std::abs(p["measured"].get<double>()), 170.0) << p.dump();
  EXPECT_NE(p["text"].get<std::string>().find("polarity reversed"), std::string::npos);
  // The magnitude does not see the sign: the gain limits still pass.
  EXPECT_EQ(limit_verdict(step, "gains[0]")["outcome"], "pass");
}

}  // namespace
