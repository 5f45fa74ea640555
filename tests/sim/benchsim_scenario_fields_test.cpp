// Integer fields of a scenario are range-checked where they are parsed, so a bad value is
// reported with its JSON path instead of failing later inside a simulator.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "sim/json_fields.h"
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
  EXPECT_NE(err.find(">= 1"), std::string::npos) << err;
  j["imu"]["average"] = -3;
  EXPECT_NE(error_of(j).find("imu.average"), std::string::npos);
  j["imu"]["average"] = 1;
  j["imu"]["decimation"] = 0;
  EXPECT_NE(error_of(j).find("imu.decimation"), std::string::npos);
}

TEST(BenchsimScenarioFields, ReadIntegerChecksBothBoundsForUnsignedLiterals) {
  const nlohmann::json zero = nlohmann::json::parse("0");
  ASSERT_TRUE(zero.is_number_unsigned());
  EXPECT_THROW(read_integer(zero, "a.b", 1, 10), ScenarioError);
  EXPECT_EQ(read_integer(zero, "a.b", 0, 10), 0);
  EXPECT_EQ(read_integer(nlohmann::json::parse("10"), "a.b", 1, 10), 10);
  EXPECT_THROW(read_integer(nlohmann::json::parse("11"), "a.b", 1, 10), ScenarioError);
  // A negative upper bound: an unsigned literal is always above it.
  EXPECT_THROW(read_integer(nlohmann::json::parse("5"), "a.b", -10, -1), ScenarioError);
  EXPECT_EQ(read_integer(nlohmann::json::parse("-5"), "a.b", -10, -1), -5);
  // Beyond int64: still an error naming the path, not a wrap-around.
  try {
    read_integer(nlohmann::json::parse("18446744073709551615"), "a.b", 0, 100);
    ADD_FAILURE() << "accepted 2^64 - 1";
  } catch (const ScenarioError& e) {
    EXPECT_NE(std::string(e.what()).find("a.b"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace sweepbench::sim
