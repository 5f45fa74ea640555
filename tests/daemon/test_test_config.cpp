// Test config validation: every mistake is an error naming its JSON path; the bench check
// refuses sweeps beyond the table's limits or above the IMU's Nyquist before anything moves.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <stdexcept>
#include <string>

#include "daemon/config/test_config.h"

namespace {

using sweepbench::daemon::BenchCapabilities;
using sweepbench::daemon::check_against_bench;
using sweepbench::daemon::parse_test_config;
using ::testing::HasSubstr;
using Json = nlohmann::json;

Json valid() {
  return Json::parse(R"({
    "name": "t",
    "unit": {"serial_number": "SN-1", "part_number": "PN"},
    "steps": [{"axis": "x", "sign": 1}, {"axis": "y", "sign": -1}],
    "sweep": {"law": "log", "f_start_hz": 2, "f_end_hz": 40, "duration_s": 4},
    "amplitude": {"value": 20, "unit": "deg/s"},
    "analysis": {"f_min_hz": 3, "f_max_hz": 35, "points": 100},
    "limits": {"min_bandwidth_hz": 10, "phase_at_bandwidth_deg": {"min": -120},
               "gains": [{"f_hz": 5, "mag_db": 0, "tolerance_db": 0.5}]}
  })");
}

std::string error_of(const Json& j) {
  try {
    parse_test_config(j, "t.json");
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST(TestConfig, ValidConfigParsesWithDefaults) {
  const auto t = parse_test_config(valid(), "t.json");
  EXPECT_EQ(t.serial_number, "SN-1");
  ASSERT_EQ(t.steps.size(), 2u);
  EXPECT_EQ(t.steps[1].axis, 1);
  EXPECT_EQ(t.steps[1].sign, -1);
  EXPECT_TRUE(t.confirm_between_steps);
  EXPECT_DOUBLE_EQ(t.sweep.preroll_s, 1.0);
  EXPECT_DOUBLE_EQ(t.sweep.total_s(), 5.5);
  EXPECT_EQ(t.analysis.points, 100);
  ASSERT_TRUE(t.limits.phase_at_bandwidth_min_deg);
  EXPECT_FALSE(t.limits.phase_at_bandwidth_max_deg);
  ASSERT_EQ(t.limits.gains.size(), 1u);
}

TEST(TestConfig, ShippedExampleParses) {
  EXPECT_NO_THROW(sweepbench::daemon::load_test_config(std::string(SWEEPBENCH_SOURCE_DIR) +
                                                       "/config/tests/sim-short-x.json"));
  const auto three = sweepbench::daemon::load_test_config(std::string(SWEEPBENCH_SOURCE_DIR) +
                                                          "/config/tests/sim-three-axis.json");
  ASSERT_EQ(three.steps.size(), 3u);
  EXPECT_EQ(three.steps[1].sign, -1);
  EXPECT_TRUE(three.confirm_between_steps);
  ASSERT_TRUE(three.limits.max_cross_coupling_pct);
  EXPECT_DOUBLE_EQ(*three.limits.max_cross_coupling_pct, 2.5);
}

TEST(TestConfig, CrossCouplingLimitAloneIsALimit) {
  Json j = valid();
  j["limits"] = {{"max_cross_coupling_pct", 1.5}};
  const auto t = parse_test_config(j, "t.json");
  ASSERT_TRUE(t.limits.max_cross_coupling_pct);
  EXPECT_DOUBLE_EQ(*t.limits.max_cross_coupling_pct, 1.5);
}

TEST(TestConfig, EachMistakeNamesItsPath) {
  struct Case {
    const char* pointer;  // JSON pointer to change
    Json value;
    const char* expected;
  };
  const Case cases[] = {
      {"/unit/serial_numbr", "x", "unit.serial_numbr: unknown key"},
      {"/unit/serial_number", 5, "unit.serial_number"},
      {"/unit/serial_number", "a/b", "unit.serial_number"},
      {"/steps/1/axis", "w", "steps[1].axis"},
      {"/steps/0/sign", 2, "steps[0].sign"},
      {"/sweep/law", "cubic", "sweep.law"},
      {"/sweep/f_start_hz", -1, "sweep.f_start_hz"},
      {"/sweep/f_end_hz", 1, "sweep.f_end_hz"},
      {"/sweep/duration_s", "4", "sweep.duration_s"},
      {"/sweep/preroll_s", -0.5, "sweep.preroll_s"},
      {"/amplitude/unit", "rad", "amplitude.unit"},
      {"/amplitude/value", 0, "amplitude.value"},
      {"/analysis/f_min_hz", 1, "analysis.f_min_hz"},
      {"/analysis/f_max_hz", 50, "analysis.f_max_hz"},
      {"/analysis/method", "best", "analysis.method"},
      {"/analysis/points", 1, "analysis.points"},
      {"/limits/min_bandwidth_hz", 36, "limits.min_bandwidth_hz"},
      {"/limits/gains/0/f_hz", 39, "limits.gains[0].f_hz"},
      {"/limits/gains/0/tolerance_db", 0, "limits.gains[0].tolerance_db"},
      {"/limits/phase_at_bandwidth_deg/max", -130, "limits.phase_at_bandwidth_deg.min"},
      {"/limits/max_cross_coupling_pct", 0, "limits.max_cross_coupling_pct"},
      {"/limits/max_cross_coupling_pct", "2", "limits.max_cross_coupling_pct"},
      {"/extra", 1, "extra: unknown key"},
      {"/sweep/rest_s", -1, "sweep.rest_s"},
      {"/sweep/rest_s", 601, "sweep.rest_s"},
      {"/sweep/rest_s", "2", "sweep.rest_s"},
      {"/sweep/sweep_after_rest_failure", 1, "sweep.sweep_after_rest_failure"},
      {"/limits/max_bias_dps", -0.1, "limits.max_bias_dps"},
      {"/limits/max_noise_density_dps_per_rthz", 0, "limits.max_noise_density_dps_per_rthz"},
      {"/limits/min_noise_density_dps_per_rthz", "1e-4", "limits.min_noise_density_dps_per_rthz"},
  };
  for (const auto& c : cases) {
    Json j = valid();
    j[Json::json_pointer(c.pointer)] = c.value;
    const std::string e = error_of(j);
    EXPECT_THAT(e, HasSubstr(c.expected)) << c.pointer;
    EXPECT_THAT(e, HasSubstr("t.json")) << c.pointer;
  }
}

TEST(TestConfig, RestLimitsNeedARestAndAConsistentRange) {
  Json j = valid();
  j["limits"]["min_noise_density_dps_per_rthz"] = 0.01;
  j["limits"]["max_noise_density_dps_per_rthz"] = 0.001;
  EXPECT_THAT(error_of(j), HasSubstr("limits.min_noise_density_dps_per_rthz: must not be above"));
  j["limits"].erase("min_noise_density_dps_per_rthz");
  j["sweep"]["rest_s"] = 0;
  EXPECT_THAT(error_of(j), HasSubstr("sweep.rest_s: is 0, but the limits judge the unit at rest"));
  // A rest limit alone is a limit; the rest defaults to 2 s and skips the sweep on failure.
  Json only = valid();
  only["limits"] = {{"max_bias_dps", 0.5}};
  const sweepbench::daemon::TestConfig t = parse_test_config(only, "t.json");
  EXPECT_DOUBLE_EQ(t.sweep.rest_s, 2.0);
  EXPECT_FALSE(t.sweep.sweep_after_rest_failure);
  EXPECT_TRUE(t.limits.has_rest_limits());
}

TEST(TestConfig, MissingRequiredFieldsAreNamed) {
  for (const char* key : {"name", "unit", "steps", "sweep", "amplitude", "limits"}) {
    Json j = valid();
    j.erase(key);
    EXPECT_THAT(error_of(j), HasSubstr(key)) << key;
  }
  Json j = valid();
  j["steps"] = Json::array();
  EXPECT_THAT(error_of(j), HasSubstr("steps"));
  j = valid();
  j["limits"] = Json::object();
  EXPECT_THAT(error_of(j), HasSubstr("no acceptance limit"));
}

TEST(TestConfig, BenchCheckRefusesMotionBeyondTableLimits) {
  const auto t = parse_test_config(valid(), "t.json");
  BenchCapabilities bench;
  bench.table_limits.max_angle_deg = 5;
  bench.table_limits.max_rate_dps = 300;
  bench.table_limits.max_accel_dps2 = 100000;
  bench.table_limits.f_max_hz = 100;
  bench.imu_rate_hz = 400;
  EXPECT_TRUE(check_against_bench(t, bench).empty());

  // 20 deg/s at 2 Hz is 1.59 deg: a 1 deg table refuses, naming the amplitude.
  BenchCapabilities small = bench;
  small.table_limits.max_angle_deg = 1;
  auto p = check_against_bench(t, small);
  ASSERT_EQ(p.size(), 1u);
  EXPECT_THAT(p[0], HasSubstr("amplitude.value"));
  EXPECT_THAT(p[0], HasSubstr("max_angle_deg"));

  BenchCapabilities slow = bench;
  slow.table_limits.f_max_hz = 30;
  p = check_against_bench(t, slow);
  ASSERT_EQ(p.size(), 1u);
  EXPECT_THAT(p[0], HasSubstr("sweep.f_end_hz"));

  BenchCapabilities weak = bench;
  weak.table_limits.max_accel_dps2 = 1000;  // 20 deg/s * 2 pi 40 Hz = 5027 deg/s^2
  p = check_against_bench(t, weak);
  ASSERT_EQ(p.size(), 1u);
  EXPECT_THAT(p[0], HasSubstr("max_accel_dps2"));
}

TEST(TestConfig, BenchCheckRefusesSweepAboveImuNyquist) {
  const auto t = parse_test_config(valid(), "t.json");
  BenchCapabilities bench;
  bench.imu_rate_hz = 60;  // Nyquist 30 Hz < 40 Hz
  const auto p = check_against_bench(t, bench);
  ASSERT_EQ(p.size(), 1u);
  EXPECT_THAT(p[0], HasSubstr("sweep.f_end_hz"));
  EXPECT_THAT(p[0], HasSubstr("Nyquist"));
}

TEST(TestConfig, HashIsStableAndSensitive) {
  const Json a = valid();
  Json b = valid();
  EXPECT_EQ(sweepbench::daemon::config_hash(a), sweepbench::daemon::config_hash(b));
  b["name"] = "u";
  EXPECT_NE(sweepbench::daemon::config_hash(a), sweepbench::daemon::config_hash(b));
  EXPECT_EQ(sweepbench::daemon::config_hash(a).size(), 16u);
}

// Integers are judged on their exact JSON value: get<int>() took 4294967295 for -1.
TEST(TestConfig, IntegersAreCheckedBeforeAnyConversion) {
  const struct {
    const char* pointer;
    Json value;
    const char* expected;
  } cases[] = {
      {"/steps/0/sign", 4294967295u,
       "steps[0].sign: must be an integer in [-1, 1] (got 4294967295)"},
      {"/steps/0/sign", -4294967297ll, "steps[0].sign"},
      {"/steps/0/sign", 18446744073709551615ull, "steps[0].sign"},
      {"/steps/0/sign", 0, "steps[0].sign: must be 1 or -1"},
      {"/steps/1/sign", 1.0, "steps[1].sign: expected an integer"},
      {"/steps/1/sign", "-1", "steps[1].sign: expected an integer"},
      {"/analysis/points", 4294967298u, "analysis.points: must be an integer in [2, 100000]"},
      {"/analysis/points", -5, "analysis.points"},
      {"/analysis/points", 100.5, "analysis.points: expected an integer"},
  };
  for (const auto& c : cases) {
    Json j = valid();
    j[Json::json_pointer(c.pointer)] = c.value;
    EXPECT_THAT(error_of(j), HasSubstr(c.expected)) << c.pointer << " = " << c.value.dump();
  }
  Json j = valid();
  j["steps"][0]["sign"] = -1;
  EXPECT_EQ(parse_test_config(j, "t.json").steps[0].sign, -1);
}

// The sweep goes to the table as f32: values that become infinite or flush to zero there, and
// durations beyond the documented bounds, are refused with their path.
TEST(TestConfig, SweepNumbersMustFitTheTablesFloatsAndBounds) {
  const struct {
    const char* pointer;
    Json value;
    const char* expected;
  } cases[] = {
      {"/sweep/duration_s", 1e30, "sweep.duration_s: 1e+30 s is above the limit of 86400 s"},
      {"/sweep/duration_s", 1e39, "sweep.duration_s: 1e+39 does not fit the table's 32-bit float"},
      {"/sweep/duration_s", 86401, "sweep.duration_s: 86401 s is above the limit of 86400 s"},
      {"/sweep/preroll_s", 601, "sweep.preroll_s: 601 s is above the limit of 600 s"},
      {"/sweep/postroll_s", 1e6, "sweep.postroll_s"},
      {"/sweep/preroll_s", 1e-45, "sweep.preroll_s: 1e-45 is too small for the table's 32-bit"},
      {"/amplitude/value", 3.5e38, "amplitude.value: 3.5e+38 does not fit the table's 32-bit"},
      {"/amplitude/value", 1e-300, "amplitude.value"},
      {"/sweep/f_end_hz", 1e39, "sweep.f_end_hz"},
      {"/sweep/f_start_hz", 1e-39, "sweep.f_start_hz"},
      {"/sweep/f_end_hz", 2.0000000001,
       "sweep.f_end_hz: must be above sweep.f_start_hz (2 Hz) also"},
  };
  for (const auto& c : cases) {
    Json j = valid();
    j[Json::json_pointer(c.pointer)] = c.value;
    const std::string e = error_of(j);
    EXPECT_THAT(e, HasSubstr(c.expected)) << c.pointer << " = " << c.value.dump();
    EXPECT_THAT(e, HasSubstr("t.json")) << c.pointer;
  }
  Json j = valid();
  j["sweep"]["duration_s"] = 86400;
  j["sweep"]["preroll_s"] = 600;
  j["sweep"]["postroll_s"] = 0;
  EXPECT_NO_THROW(parse_test_config(j, "t.json"));
}

TEST(TestConfig, SerialNumberLengthIsLimited) {
  Json j = valid();
  j["unit"]["serial_number"] = std::string(sweepbench::daemon::kMaxSerialNumberBytes, 'A');
  EXPECT_NO_THROW(parse_test_config(j, "t.json"));
  j["unit"]["serial_number"] = std::string(200, 'A');
  EXPECT_THAT(error_of(j), HasSubstr("unit.serial_number: longer than 64 characters (got 200)"));
}

// Issue 12: spec masks, peaking, a bandwidth maximum, the guard band and the unit's firmware and
// revision, with their defaults.
Json acceptance() {
  Json j = valid();
  j["unit"]["firmware"] = "fw 2.4.1-rc1 (build 7)";
  j["unit"]["revision"] = "C";
  j["limits"]["max_bandwidth_hz"] = 30;
  j["limits"]["max_peaking_db"] = 1.5;
  j["limits"]["guard_sigma"] = 3;
  j["limits"]["magnitude_mask"] = Json::parse(R"([
    {"f_hz": 3, "min_db": -0.5, "max_db": 0.5},
    {"f_hz": 10, "max_db": 0.3},
    {"f_hz": 35, "min_db": -3, "max_db": 1}])");
  j["limits"]["phase_mask"] = Json::parse(R"([
    {"f_hz": 3, "min_deg": -5, "max_deg": 5},
    {"f_hz": 20, "min_deg": -25},
    {"f_hz": 35, "min_deg": -40, "max_deg": 5}])");
  return j;
}

TEST(TestConfig, AcceptanceFieldsParse) {
  const auto t = parse_test_config(acceptance(), "t.json");
  EXPECT_EQ(t.firmware, "fw 2.4.1-rc1 (build 7)");
  EXPECT_EQ(t.revision, "C");
  ASSERT_TRUE(t.limits.max_bandwidth_hz);
  EXPECT_DOUBLE_EQ(*t.limits.max_bandwidth_hz, 30);
  ASSERT_TRUE(t.limits.max_peaking_db);
  EXPECT_DOUBLE_EQ(*t.limits.max_peaking_db, 1.5);
  EXPECT_DOUBLE_EQ(t.limits.guard_sigma, 3);
  ASSERT_EQ(t.limits.magnitude_mask.size(), 3u);
  EXPECT_DOUBLE_EQ(t.limits.magnitude_mask[1].f_hz, 10);
  EXPECT_FALSE(t.limits.magnitude_mask[1].min);
  EXPECT_DOUBLE_EQ(*t.limits.magnitude_mask[1].max, 0.3);
  ASSERT_EQ(t.limits.phase_mask.size(), 3u);
  EXPECT_DOUBLE_EQ(*t.limits.phase_mask[1].min, -25);
  EXPECT_FALSE(t.limits.phase_mask[1].max);
  EXPECT_DOUBLE_EQ(*t.limits.phase_mask[2].max, 5);

  const auto d = parse_test_config(valid(), "t.json");  // defaults
  EXPECT_TRUE(d.firmware.empty());
  EXPECT_TRUE(d.revision.empty());
  EXPECT_DOUBLE_EQ(d.limits.guard_sigma, 2.0);
  EXPECT_TRUE(d.limits.magnitude_mask.empty());
  EXPECT_TRUE(d.limits.phase_mask.empty());
  EXPECT_FALSE(d.limits.max_peaking_db);
  EXPECT_FALSE(d.limits.max_bandwidth_hz);

  // Each alone is a limit; guard_sigma alone is not.
  for (const char* key : {"magnitude_mask", "phase_mask", "max_peaking_db", "max_bandwidth_hz"}) {
    Json j = acceptance();
    j["limits"] = {{key, acceptance()["limits"][key]}};
    EXPECT_NO_THROW(parse_test_config(j, "t.json")) << key;
  }
  Json j = valid();
  j["limits"] = {{"guard_sigma", 1}};
  EXPECT_THAT(error_of(j), HasSubstr("no acceptance limit"));
  j = acceptance();
  j["limits"]["guard_sigma"] = 0;
  EXPECT_DOUBLE_EQ(parse_test_config(j, "t.json").limits.guard_sigma, 0.0);
}

TEST(TestConfig, EachAcceptanceMistakeNamesItsPath) {
  const struct {
    const char* pointer;
    Json value;
    const char* expected;
  } cases[] = {
      {"/unit/firmware", 5, "unit.firmware"},
      {"/unit/revision", std::string(65, 'r'), "unit.revision: longer than 64 characters (got 65)"},
      {"/unit/firmware", "2.4\n", "unit.firmware: control characters"},
      {"/unit/serial", "x", "unit.serial: unknown key"},
      {"/limits/guard_sigma", -1, "limits.guard_sigma: must be >= 0"},
      {"/limits/guard_sigma", "2", "limits.guard_sigma"},
      {"/limits/max_bandwidth_hz", 0, "limits.max_bandwidth_hz: must be > 0"},
      {"/limits/max_bandwidth_hz", 9,
       "limits.max_bandwidth_hz: 9 Hz is below limits.min_bandwidth_hz 10 Hz"},
      {"/limits/max_bandwidth_hz", 3,
       "limits.max_bandwidth_hz: 3 Hz is not above analysis.f_min_hz"},
      {"/limits/max_peaking_db", "1", "limits.max_peaking_db"},
      {"/limits/max_peaking_dB", 1, "limits.max_peaking_dB: unknown key"},
      {"/limits/magnitude_mask", Json::object(), "limits.magnitude_mask"},
      {"/limits/magnitude_mask", Json::array(), "limits.magnitude_mask: at least two breakpoints"},
      {"/limits/magnitude_mask/0/f_hz", 2,
       "limits.magnitude_mask[0].f_hz: 2 Hz is outside the analysis range 3-35 Hz"},
      {"/limits/magnitude_mask/2/f_hz", 36,
       "limits.magnitude_mask[2].f_hz: 36 Hz is outside the analysis range"},
      {"/limits/magnitude_mask/1/f_hz", 3,
       "limits.magnitude_mask[1].f_hz: 3 Hz is not above the previous"},
      {"/limits/magnitude_mask/1/f_hz", 0, "limits.magnitude_mask[1].f_hz: must be > 0"},
      {"/limits/magnitude_mask/1/f_hz", "10", "limits.magnitude_mask[1].f_hz"},
      {"/limits/magnitude_mask/1/max_db", "x", "limits.magnitude_mask[1].max_db"},
      {"/limits/magnitude_mask/1/min_deg", -1, "limits.magnitude_mask[1].min_deg: unknown key"},
      {"/limits/magnitude_mask/0/min_db", 0.6,
       "limits.magnitude_mask[0].min_db: 0.6 is above max_db 0.5"},
      {"/limits/magnitude_mask/1", Json::parse(R"({"f_hz": 10})"),
       "limits.magnitude_mask[1]: give min_db, max_db or both"},
      {"/limits/magnitude_mask/1", 7, "limits.magnitude_mask[1]"},
      // Interpolated min at 10 Hz is -1.725 dB (-0.5 -> -3 in log f): a max of -2 there crosses it.
      {"/limits/magnitude_mask/1/max_db", -2,
       "limits.magnitude_mask[1]: min_db -1.72518 is above max_db -2 at 10 Hz"},
      {"/limits/phase_mask/0/max_deg", -6, "limits.phase_mask[0].min_deg: -5 is above max_deg -6"},
      {"/limits/phase_mask/1/min_deg", "-40", "limits.phase_mask[1].min_deg"},
      {"/limits/phase_mask/1/max_db", 0, "limits.phase_mask[1].max_db: unknown key"},
      {"/limits/phase_mask/2/f_hz", 40,
       "limits.phase_mask[2].f_hz: 40 Hz is outside the analysis range"},
      {"/limits/phase_mask/1/f_hz", 40,
       "limits.phase_mask[1].f_hz: 40 Hz is outside the analysis range"},
      {"/limits/phase_mask/1/f_hz", 3, "limits.phase_mask[1].f_hz: 3 Hz is not above the previous"},
  };
  for (const auto& c : cases) {
    Json j = acceptance();
    j[Json::json_pointer(c.pointer)] = c.value;
    const std::string e = error_of(j);
    EXPECT_THAT(e, HasSubstr(c.expected)) << c.pointer << " = " << c.value.dump();
    EXPECT_THAT(e, HasSubstr("t.json")) << c.pointer;
  }
  // A bound carried by one breakpoint only spans no band.
  Json j = acceptance();
  j["limits"]["phase_mask"] = Json::parse(R"([{"f_hz": 3, "min_deg": -5, "max_deg": 5},
                                              {"f_hz": 35, "min_deg": -40}])");
  j["limits"]["phase_mask"][0].erase("min_deg");
  EXPECT_THAT(error_of(j), HasSubstr("limits.phase_mask[1].min_deg: the only breakpoint"));
  // Too many breakpoints.
  j = acceptance();
  Json many = Json::array();
  for (std::size_t i = 0; i <= sweepbench::daemon::kMaxMaskBreakpoints; ++i)
    many.push_back({{"f_hz", 3.0 + 32.0 * static_cast<double>(i) / 1001.0}, {"max_db", 1}});
  j["limits"]["magnitude_mask"] = many;
  EXPECT_THAT(error_of(j), HasSubstr("limits.magnitude_mask: at most 1000 breakpoints (got 1001)"));
  many.erase(many.size() - 1);
  j["limits"]["magnitude_mask"] = many;
  EXPECT_NO_THROW(parse_test_config(j, "t.json"));
}

TEST(TestConfig, NumberBeyondDoubleRangeInAFileIsAClearError) {
  const std::string file = (std::filesystem::temp_directory_path() /
                            ("sweepbench-test-config-" + std::to_string(::getpid()) + ".json"))
                               .string();
  std::string text = valid().dump();
  text.replace(text.find("\"duration_s\":4"), 14, "\"duration_s\":1e309");
  std::ofstream(file) << text;
  try {
    sweepbench::daemon::load_test_config(file);
    ADD_FAILURE() << "accepted 1e309";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr(file));
    EXPECT_THAT(e.what(), HasSubstr("1e309"));
  }
  std::filesystem::remove(file);
}

}  // namespace

namespace {

Json with_units() {
  Json j = valid();
  j.erase("unit");
  j["units"] = Json::parse(R"([
    {"position": "P1", "serial_number": "SN-1", "part_number": "PN"},
    {"position": "P2", "serial_number": "SN-2", "part_number": "PN-B", "firmware": "1.2"}])");
  return j;
}

TEST(TestConfig, SeveralUnitsEachHaveTheirPositionAndTheirOwnTest) {
  const auto t = parse_test_config(with_units(), "t.json");
  ASSERT_EQ(t.units.size(), 2u);
  EXPECT_EQ(t.units[1].position, "P2");
  EXPECT_EQ(t.units[1].firmware, "1.2");
  EXPECT_EQ(t.serial_number, "SN-1") << "the run is named after its first unit";
  const auto second = t.for_unit(1);
  EXPECT_TRUE(second.units.empty());
  EXPECT_EQ(second.serial_number, "SN-2");
  EXPECT_EQ(second.part_number, "PN-B");
  EXPECT_EQ(second.firmware, "1.2");
  EXPECT_EQ(second.steps.size(), t.steps.size());
  // One unit: tested_units() is it, at no position.
  const auto one = parse_test_config(valid(), "t.json");
  ASSERT_EQ(one.tested_units().size(), 1u);
  EXPECT_EQ(one.tested_units()[0].position, "");
  EXPECT_EQ(one.tested_units()[0].serial_number, "SN-1");
}

TEST(TestConfig, BadUnitsNameTheirEntry) {
  struct Case {
    std::function<void(Json&)> change;
    const char* expected;
  };
  const Case cases[] = {
      {[](Json& j) {
         j["unit"] = {{"serial_number", "X"}, {"part_number", "P"}};
       },
       "give either unit (one unit) or units"},
      {[](Json& j) { j["units"] = Json::array(); }, "units: must hold 1-8 units (got 0)"},
      {[](Json& j) {
         for (int k = 0; k < 8; ++k) j["units"].push_back(j["units"][0]);
       },
       "units: must hold 1-8 units (got 10)"},
      {[](Json& j) { j["units"][1]["position"] = "P1"; }, "units[1].position: 'P1' is given twice"},
      {[](Json& j) { j["units"][1]["serial_number"] = "SN-1"; },
       "units[1].serial_number: 'SN-1' is given twice"},
      {[](Json& j) { j["units"][0].erase("position"); }, "units[0].position"},
      {[](Json& j) { j["units"][0]["position"] = "P 1"; }, "units[0].position: only letters"},
      {[](Json& j) { j["units"][0]["position"] = std::string(17, 'P'); }, "units[0].position"},
      {[](Json& j) { j["units"][1]["serial_number"] = "../x"; }, "units[1].serial_number"},
      {[](Json& j) { j["units"][1]["serial_number"] = ".."; }, "units[1].serial_number"},
      {[](Json& j) { j["units"][1].erase("part_number"); }, "units[1].part_number"},
      {[](Json& j) { j["units"][0]["slot"] = 1; }, "units[0].slot: unknown key"},
      {[](Json& j) { j["units"][0] = 3; }, "units[0]"},
      {[](Json& j) { j["units"] = "P1"; }, "units"},
  };
  for (const auto& c : cases) {
    Json j = with_units();
    c.change(j);
    EXPECT_THAT(error_of(j), HasSubstr(c.expected)) << c.expected;
  }
  Json j = with_units();
  j.erase("units");
  EXPECT_THAT(error_of(j), HasSubstr("unit: missing"));
}

TEST(TestConfig, BenchCheckMatchesUnitsToTheBenchsPositions) {
  BenchCapabilities positioned;
  positioned.positions = {"P1", "P2", "P3"};
  const auto units = parse_test_config(with_units(), "t.json");
  EXPECT_TRUE(check_against_bench(units, positioned).empty());
  BenchCapabilities other = positioned;
  other.positions = {"P1", "P3"};
  auto p = check_against_bench(units, other);
  ASSERT_EQ(p.size(), 1u);
  EXPECT_THAT(p[0], HasSubstr("units[1].position: 'P2' is not one of the bench's fixture "
                              "positions (P1, P3)"));
  p = check_against_bench(units, BenchCapabilities{});
  ASSERT_EQ(p.size(), 1u);
  EXPECT_THAT(p[0], HasSubstr("units: the bench has one IMU"));
  p = check_against_bench(parse_test_config(valid(), "t.json"), positioned);
  ASSERT_EQ(p.size(), 1u);
  EXPECT_THAT(p[0], HasSubstr("unit: the bench has fixture positions"));
  EXPECT_NO_THROW(sweepbench::daemon::load_test_config(std::string(SWEEPBENCH_SOURCE_DIR) +
                                                       "/config/tests/sim-four-units.json"));
}

}  // namespace
