// Integer fields of a scenario are range-checked where they are parsed, so a bad value is
// reported with its JSON path instead of failing later inside a simulator.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

#include "drivers/config_json.h"
#include "sim/scenario.h"

namespace sweepbench::sim {
namespace {

std::string error_of(const nlohmann::json& scenario) {
  try {
    parse_scenario(scenario);
  } catch (const ScenarioError& e) {
    return e.what();
  }
  return "";
}

nlohmann::json physics_short() {
  std::ifstream in(std::string(SWEEPBENCH_SOURCE_DIR) + "/sim/scenarios/physics-short.json");
  return nlohmann::json::parse(in);
}

TEST(BenchsimScenarioFields, ImuAverageZeroIsRejectedNamingTheField) {
  auto j = physics_short();
  ASSERT_EQ(error_of(j), "") << "the shipped scenario parses";
  // 0 parses as an unsigned JSON number: the lower bound must hold for it too.
  j["imu"]["average"] = 0;
  const std::string err = error_of(j);
  EXPECT_NE(err.find("imu.average"), std::string::npos) << err;
  EXPECT_NE(err.find("in [1, "), std::string::npos) << err;
  j["imu"]["average"] = -3;
  EXPECT_NE(error_of(j).find("imu.average"), std::string::npos);
  j["imu"]["average"] = 1;
  j["imu"]["decimation"] = 0;
  EXPECT_NE(error_of(j).find("imu.decimation"), std::string::npos);
}

// The scenario is read with the drivers' strict reader (drivers/config_json.h), whose
// integer() judges the exact JSON value against both bounds.
TEST(BenchsimScenarioFields, ReadIntegerChecksBothBoundsForUnsignedLiterals) {
  const drivers::config_json::Reader reader(kScenarioContext);
  auto read = [&reader](const char* text, std::int64_t min, std::int64_t max) {
    return reader.integer(nlohmann::json::parse(text), "a.b", min, max);
  };
  const nlohmann::json zero = nlohmann::json::parse("0");
  ASSERT_TRUE(zero.is_number_unsigned());
  EXPECT_THROW(read("0", 1, 10), std::invalid_argument);
  EXPECT_EQ(read("0", 0, 10), 0);
  EXPECT_EQ(read("10", 1, 10), 10);
  EXPECT_THROW(read("11", 1, 10), std::invalid_argument);
  // A negative upper bound: an unsigned literal is always above it.
  EXPECT_THROW(read("5", -10, -1), std::invalid_argument);
  EXPECT_EQ(read("-5", -10, -1), -5);
  // Beyond int64: still an error naming the path, not a wrap-around.
  try {
    read("18446744073709551615", 0, 100);
    ADD_FAILURE() << "accepted 2^64 - 1";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("scenario: a.b: "), std::string::npos) << e.what();
  }
}

TEST(BenchsimScenarioFields, SeedTakesTheWholeUint64RangeAndNothingElse) {
  auto j = physics_short();
  j["seed"] = nlohmann::json::parse("18446744073709551615");
  EXPECT_EQ(parse_scenario(j).seed, 18446744073709551615u);
  j["seed"] = "7";
  EXPECT_EQ(error_of(j), "scenario: seed: expected an integer >= 0, got string");
  j["seed"] = 1.5;
  EXPECT_EQ(error_of(j), "scenario: seed: expected an integer >= 0, got 1.5");
}

}  // namespace
}  // namespace sweepbench::sim
