#include "sim/scenario.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

namespace sweepbench::sim {
namespace {

using json = nlohmann::json;
namespace fs = std::filesystem;

const fs::path kScenarioDir = fs::path(SWEEPBENCH_SOURCE_DIR) / "sim" / "scenarios";

json minimal() {
  return json::parse(
      R"({"name": "t", "sweep": {"f_start_hz": 1, "f_end_hz": 100, "duration_s": 10}})");
}

// The message of the ScenarioError parse_scenario throws, or "" if it does not.
std::string error_of(const json& j) {
  try {
    parse_scenario(j);
  } catch (const ScenarioError& e) {
    return e.what();
  }
  return "";
}

TEST(Scenario, EveryShippedScenarioParses) {
  int count = 0;
  for (const auto& entry : fs::directory_iterator(kScenarioDir)) {
    if (entry.path().extension() != ".json") continue;
    ++count;
    EXPECT_NO_THROW({
      const Scenario sc = load_scenario(entry.path());
      EXPECT_EQ(sc.name, entry.path().stem().string());
      EXPECT_FALSE(sc.description.empty());
    }) << entry.path();
  }
  EXPECT_GE(count, 8);
}

TEST(Scenario, PaperScenarioIsThePapersCase) {
  const Scenario sc = load_scenario(kScenarioDir / "paper.json");
  ASSERT_EQ(sc.sweep.segments().size(), 1u);
  EXPECT_EQ(sc.sweep.segments()[0].kind, dsp::SweepKind::logarithmic);
  EXPECT_EQ(sc.sweep.f_start_hz(), 1.0);
  EXPECT_EQ(sc.sweep.f_end_hz(), 180.0);
  EXPECT_EQ(sc.sweep.sweep_end_s() - sc.sweep.sweep_start_s(), 240.0);
  EXPECT_EQ(sc.table.motion.amplitude, 10.0);
  EXPECT_EQ(sc.table.motion.amplitude_unit, drivers::AmplitudeUnitCode::dps);
  EXPECT_EQ(sc.reference.quantity, ReferenceQuantity::rate);
  EXPECT_EQ(sc.reference.rate_hz, 2000.0);
  EXPECT_EQ(sc.reference.noise_rms, 2e-4);
  EXPECT_EQ(sc.imu.model.name(), "paper");
  EXPECT_EQ(sc.imu.internal_rate_hz, 2000.0);
  EXPECT_EQ(sc.imu.average, 5);
  EXPECT_EQ(sc.imu.decimation, 5);
  EXPECT_GT(sc.imu.noise.white_rms, 0.0);
  EXPECT_GT(sc.imu.noise.random_walk_per_sqrt_s, 0.0);
  EXPECT_GT(sc.imu.noise.drift_per_s, 0.0);
}

TEST(Scenario, MinimalScenarioGetsTheDocumentedDefaults) {
  const Scenario sc = parse_scenario(minimal());
  EXPECT_EQ(sc.seed, 1u);
  EXPECT_EQ(sc.sweep.preroll_s(), 2.0);
  EXPECT_EQ(sc.sweep.postroll_s(), 1.0);
  EXPECT_EQ(sc.table.motion.amplitude, 10.0);
  EXPECT_EQ(sc.table.motion.ramp_s, 1.0);
  EXPECT_EQ(sc.reference.quantity, ReferenceQuantity::rate);
  EXPECT_EQ(sc.imu.model.name(), "paper");
  EXPECT_EQ(sc.imu.average, 5);
  EXPECT_TRUE(sc.transports.is_null());
  EXPECT_TRUE(sc.faults.is_null());
}

TEST(Scenario, ErrorsNameTheJsonPath) {
  struct Case {
    const char* patch;  // merged into the minimal scenario
    const char* message;
  };
  const Case cases[] = {
      {R"({"imu": {"average": 0}})",
       "scenario: imu.average: must be an integer in [1, 2147483647] (got 0)"},
      {R"({"imu": {"average": 2.5}})",
       "scenario: imu.average: expected an integer in [1, 2147483647], got 2.5"},
      {R"({"imu": {"average": "5"}})",
       "scenario: imu.average: expected an integer in [1, 2147483647], got string"},
      {R"({"imu": {"noise": {"whit_dps": 1}}})", "scenario: imu.noise.whit_dps: unknown key"},
      {R"({"imu": {"noise": {"white_dps": -1}}})",
       "scenario: imu.noise.white_dps: must be a number >= 0"},
      {R"({"imu": {"model": "paperr"}})", "scenario: imu.model: unknown model preset \"paperr\""},
      {R"({"imu": {"model": {"denominator": [{"f_hz": 10, "zeta": 0}]}}})",
       "scenario: imu.model.denominator[0].zeta: must be a number > 0"},
      {R"({"imu": {"model": {"numerator": [{"f_hz": 10, "zeta": 0.1}], "denominator": [{"f_hz": 20}]}}})",
       "scenario: imu.model: model is improper"},
      {R"({"imu": {"model": {"preset": "paper", "gain": 2}}})",
       "scenario: imu.model.gain: unknown key"},
      {R"({"imu": {"axis_sign": 2}})", "scenario: imu.axis_sign: must be an integer in [-1, 1] (got 2)"},
      {R"({"imu": {"axis_sign": 0}})", "scenario: imu.axis_sign: must be 1 or -1"},
      {R"({"imu": {"axis": "w"}})", "scenario: imu.axis: unknown axis 'w' (expected x, y or z)"},
      {R"({"imu": {"jitter_s": 0.002}})",
       "scenario: imu.jitter_s: must be < half the output period"},
      {R"({"imu": {"clock": {"drift_ppm": 1e6}}})",
       "scenario: imu.clock.drift_ppm: must be a number in [-10000, 10000]"},
      {R"({"sweep": {"kind": "sine"}})",
       "scenario: sweep.kind: unknown sweep kind 'sine' (expected log, linear or segmented)"},
      {R"({"sweep": {"f_start_hz": -1}})", "scenario: sweep.f_start_hz: must be a number > 0"},
      {R"({"sweep": {"f_end_hz": 300}})",
       "scenario: sweep: highest frequency 300 Hz must be below the IMU output's Nyquist"},
      {R"({"sweep": {"kind": "segmented"}})",
       "scenario: sweep.f_start_hz: not used with kind \"segmented\""},
      {R"({"table": {"amplitude_unit": "rad"}})",
       "scenario: table.amplitude_unit: unknown amplitude unit 'rad' (expected deg or deg/s)"},
      {R"({"table": {"ramp_s": 7}})",
       "scenario: table.ramp_s: must be <= half the motion's duration"},
      {R"({"table": {"amplitude": 100, "amplitude_unit": "deg"}})",
       "scenario: table.limits.max_angle_deg: the sweep needs 100 deg"},
      {R"({"table": {"limits": {"max_accel_dps2": 1000}}})",
       "scenario: table.limits.max_accel_dps2: the sweep needs"},
      {R"({"reference": {"noise_deg": 1e-4}})",
       "scenario: reference.noise_deg: only with quantity \"angle\""},
      {R"({"reference": {"adc": {"gain_deg_per_v": 1}}})",
       "scenario: reference.adc: only with quantity \"angle\""},
      {R"({"reference": {"quantity": "angle", "adc": {"bits": 40, "gain_deg_per_v": 1}}})",
       "scenario: reference.adc.bits: must be an integer in [2, 31]"},
      {R"({"reference": {"quantity": "angle", "adc": {}}})",
       "scenario: reference.adc.gain_deg_per_v: missing"},
      {R"({"reference": {"rate_hz": 100}})",
       "scenario: sweep: highest frequency 100 Hz must be below the reference's Nyquist"},
      {R"({"transports": []})", "scenario: transports: expected an object, got array"},
      {R"({"seed": -3})", "scenario: seed: must be an integer >= 0"},
      {R"({"name": ""})", "scenario: name: must be a non-empty string"},
      {R"({"colour": "red"})",
       "scenario: colour: unknown key (expected one of: name, description, seed, sweep"},
  };
  for (const Case& c : cases) {
    json j = minimal();
    j.merge_patch(json::parse(c.patch));
    const std::string msg = error_of(j);
    EXPECT_EQ(msg.rfind(c.message, 0), 0u) << "patch " << c.patch << "\n  got: " << msg;
  }
  json no_sweep = minimal();
  no_sweep.erase("sweep");
  EXPECT_EQ(error_of(no_sweep), "scenario: sweep: missing");
  json partial = minimal();
  partial["sweep"].erase("duration_s");
  EXPECT_EQ(error_of(partial), "scenario: sweep.duration_s: missing");
  EXPECT_EQ(error_of(json::array()), "scenario: expected an object, got array");
}

TEST(Scenario, SegmentedSweepsAreCheckedSegmentBySegment) {
  json j = minimal();
  j["sweep"] = json::parse(R"({"kind": "segmented", "segments": [
      {"kind": "log", "f_start_hz": 1, "f_end_hz": 20, "duration_s": 10},
      {"kind": "linear", "f_start_hz": 20, "f_end_hz": 150, "duration_s": 20}]})");
  const Scenario sc = parse_scenario(j);
  ASSERT_EQ(sc.sweep.segments().size(), 2u);
  EXPECT_EQ(sc.sweep.segments()[1].kind, dsp::SweepKind::linear);
  EXPECT_EQ(sc.sweep.total_duration_s(), 33.0);
  j["sweep"]["segments"][1]["f_start_hz"] = 25;
  EXPECT_EQ(error_of(j).rfind("scenario: sweep.segments[1].f_start_hz: must equal the previous", 0),
            0u)
      << error_of(j);
  j["sweep"]["segments"][1]["f_start_hz"] = 20;
  j["sweep"]["segments"][1]["durration_s"] = 20;
  EXPECT_EQ(error_of(j).rfind("scenario: sweep.segments[1].durration_s: unknown key", 0), 0u)
      << error_of(j);
}

TEST(Scenario, ReadsCustomModelsAndOpaqueSections) {
  json j = minimal();
  j.merge_patch(json::parse(R"({
    "imu": {"model": {"name": "mine", "gain": 1.5, "numerator": [{"f_hz": -300}],
                      "denominator": [{"f_hz": 250, "zeta": 0.5}, {"f_hz": 400}], "delay_s": 0.0002},
            "cross_axis": {"coupling": 0.01}, "axis": "y", "axis_sign": -1,
            "noise": {"white_dps": 1e-4}},
    "reference": {"quantity": "angle", "noise_deg": 1e-6, "clock": {"offset_s": 0.001, "drift_ppm": -20},
                  "adc": {"bits": 18, "range_v": 5, "gain_deg_per_v": 0.5}},
    "transports": {"serial": {"baud": 921600}}, "faults": {}, "gpio": {"estop_at_s": 3}
  })"));
  const Scenario sc = parse_scenario(j);
  EXPECT_EQ(sc.imu.model.name(), "mine");
  EXPECT_EQ(sc.imu.model.numerator()[0].f_hz, -300.0);
  EXPECT_EQ(sc.imu.model.denominator()[0].order, 2);
  EXPECT_EQ(sc.imu.model.denominator()[1].order, 1);
  EXPECT_EQ(sc.imu.model.delay_s(), 0.0002);
  EXPECT_EQ(sc.imu.sensitive_axis, 1);
  EXPECT_EQ(sc.imu.axis_sign, -1.0);
  EXPECT_EQ(sc.imu.cross_coupling, 0.01);
  EXPECT_EQ(sc.imu.cross_axis_noise.white_rms, 1e-4);  // defaults to the sensitive axis' noise
  EXPECT_EQ(sc.reference.quantity, ReferenceQuantity::angle);
  ASSERT_TRUE(sc.reference.adc.has_value());
  EXPECT_EQ(sc.reference.adc->bits, 18);
  EXPECT_EQ(sc.reference.clock.drift_ppm, -20.0);
  EXPECT_EQ(sc.transports["serial"]["baud"], 921600);
  EXPECT_TRUE(sc.faults.is_object());
  EXPECT_EQ(sc.gpio["estop_at_s"], 3);
}

TEST(Scenario, LoadNamesTheFileOnMissingFilesAndBadJson) {
  const fs::path dir = fs::temp_directory_path() / "sweepbench_scenario_test";
  fs::create_directories(dir);
  try {
    load_scenario(dir / "missing.json");
    FAIL();
  } catch (const ScenarioError& e) {
    EXPECT_NE(std::string(e.what()).find("missing.json: cannot open"), std::string::npos)
        << e.what();
  }
  const fs::path bad = dir / "bad.json";
  std::ofstream(bad) << "{\n  \"name\": \"x\",\n  \"sweep\": {,}\n}\n";
  try {
    load_scenario(bad);
    FAIL();
  } catch (const ScenarioError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("bad.json: invalid JSON"), std::string::npos) << msg;
    EXPECT_NE(msg.find("line 3"), std::string::npos) << msg;
  }
  const fs::path invalid = dir / "invalid.json";
  std::ofstream(invalid)
      << R"({"name": "x", "sweep": {"f_start_hz": 1, "f_end_hz": 10, "duration_s": 0}})";
  try {
    load_scenario(invalid);
    FAIL();
  } catch (const ScenarioError& e) {
    EXPECT_NE(std::string(e.what()).find(
                  "invalid.json: scenario: sweep.duration_s: must be a number > 0"),
              std::string::npos)
        << e.what();
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace sweepbench::sim
