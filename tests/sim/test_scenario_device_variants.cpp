// benchsim's knobs for the IIO kernel variants (transports.iio) and the non-conforming table
// (faults.table.nonconforming), docs/benchsim.md: parsed strictly, every bad value refused
// naming its JSON path.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <string>

#include "sim/scenario.h"
#include "sim/scenario_devices.h"
#include "tests/support/short_scenario.h"

namespace sweepbench::sim {
namespace {

DeviceScenario devices(const nlohmann::json& patch) {
  nlohmann::json j = ::sweepbench::testing::short_scenario("variants");
  j.merge_patch(patch);
  return parse_device_scenario(parse_scenario(j), ".");
}

std::string error_of(const nlohmann::json& patch) {
  try {
    devices(patch);
  } catch (const ScenarioError& e) {
    return e.what();
  }
  return "";
}

TEST(ScenarioDeviceVariants, IioVariantsParse) {
  const DeviceScenario d = devices(nlohmann::json::parse(
      R"({"transports": {"iio": {"sampling_frequency_attr": "in_voltage0_sampling_frequency",
          "scale_attr": "in_voltage_scale", "timestamp": false, "voltage_type": "be:s24/32>>8",
          "extra_channels": 3}}})"));
  EXPECT_EQ(d.transports.iio.sampling_frequency_attr, "in_voltage0_sampling_frequency");
  EXPECT_EQ(d.transports.iio.scale_attr, "in_voltage_scale");
  EXPECT_FALSE(d.transports.iio.timestamp);
  EXPECT_EQ(d.transports.iio.voltage_type, "be:s24/32>>8");
  EXPECT_EQ(d.transports.iio.extra_channels, 3);
}

TEST(ScenarioDeviceVariants, BadIioVariantsNameThePath) {
  const std::pair<const char*, const char*> cases[] = {
      {R"({"sampling_frequency_attr": "freq"})", "transports.iio.sampling_frequency_attr"},
      {R"({"scale_attr": "in_voltage1_scale"})", "transports.iio.scale_attr"},
      {R"({"voltage_type": "le:s16/15>>0"})", "transports.iio.voltage_type"},
      {R"({"voltage_type": "le:u16/16>>0"})", "transports.iio.voltage_type"},  // unsigned
      {R"({"voltage_type": "le:s12/16>>0"})", "transports.iio.voltage_type"},  // < 16 bits
      {R"({"voltage_type": "le:s16/16X2>>0"})", "transports.iio.voltage_type"},
      {R"({"extra_channels": 9})", "transports.iio.extra_channels"},
      {R"({"timestamp": 1})", "transports.iio.timestamp"}};
  for (const auto& [iio, path] : cases) {
    const std::string e =
        error_of({{"transports", {{"iio", nlohmann::json::parse(iio)}}}});
    EXPECT_NE(e.find(path), std::string::npos) << iio << ": " << e;
  }
}

TEST(ScenarioDeviceVariants, NonConformingTableNamesParseAndUnknownOnesAreRefused) {
  const DeviceScenario d = devices(nlohmann::json::parse(
      R"({"faults": {"table": {"nonconforming": ["stop_ends_done", "heartbeat_frozen"]}}})"));
  EXPECT_TRUE(d.faults.table.nonconforming.stop_ends_done);
  EXPECT_TRUE(d.faults.table.nonconforming.heartbeat_frozen);
  EXPECT_FALSE(d.faults.table.nonconforming.command_not_cleared);
  const std::string e = error_of(nlohmann::json::parse(
      R"({"faults": {"table": {"nonconforming": ["stop_ends_done", "sloppy"]}}})"));
  EXPECT_NE(e.find("faults.table.nonconforming[1]: unknown deviation 'sloppy' (known: "
                   "command_not_cleared"),
            std::string::npos)
      << e;
  EXPECT_NE(error_of(nlohmann::json::parse(R"({"faults": {"table": {"nonconforming": "x"}}})"))
                .find("faults.table.nonconforming: expected an array"),
            std::string::npos);
}

}  // namespace
}  // namespace sweepbench::sim
