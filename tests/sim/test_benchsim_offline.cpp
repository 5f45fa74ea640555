// benchsim's offline mode as `sweepbench simulate` runs it: files, message, exit codes.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "sim/scenario.h"
#include "sim/scenario_devices.h"
#include "tests/sim/benchsim_process.h"

namespace sweepbench::sim::testing {
namespace {

TEST(BenchsimOffline, WritesReferenceResponseAndTruth) {
  ScratchDir dir;
  const auto scenario = dir.write("s.json", short_scenario().dump());
  const auto out = dir.path() / "out";
  const RunResult r = run_benchsim({"--scenario", scenario, "--offline-out", out}, dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("reference.csv"), std::string::npos) << r.out;
  for (const char* f : {"reference.csv", "response.csv", "truth.json"})
    EXPECT_TRUE(std::filesystem::exists(out / f)) << f;
  std::ifstream ref(out / "reference.csv");
  std::string header;
  std::getline(ref, header);
  EXPECT_EQ(header, "t_s,value");
  const auto truth = nlohmann::json::parse(std::ifstream(out / "truth.json"));
  EXPECT_FALSE(truth.at("points").empty());
}

TEST(BenchsimOffline, BadScenarioNamesTheFieldAndExitsTwo) {
  ScratchDir dir;
  auto j = short_scenario();
  j["sweep"].erase("duration_s");
  const auto scenario = dir.write("s.json", j.dump());
  const RunResult r = run_benchsim({"--scenario", scenario, "--offline-out", dir.path() / "o"}, dir);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("sweep.duration_s"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir.path() / "o" / "truth.json"));
}

TEST(BenchsimOffline, BadDeviceSectionNamesThePath) {
  ScratchDir dir;
  auto j = short_scenario();
  j["faults"] = {{"imu_serial", {{"drop_evry_n", 3}}}};
  const auto scenario = dir.write("s.json", j.dump());
  const RunResult r = run_benchsim({"--scenario", scenario, "--endpoints", dir.path() / "e.json"}, dir);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("faults.imu_serial.drop_evry_n"), std::string::npos) << r.err;
}

TEST(BenchsimScenarios, EveryShippedScenarioParsesWithItsDeviceSections) {
  int n = 0;
  for (const auto& e :
       std::filesystem::directory_iterator(std::filesystem::path(SWEEPBENCH_SOURCE_DIR) / "sim/scenarios")) {
    if (e.path().extension() != ".json") continue;
    SCOPED_TRACE(e.path().string());
    const Scenario sc = load_scenario(e.path());
    EXPECT_NO_THROW(parse_device_scenario(sc, e.path().parent_path().string()));
    ++n;
  }
  EXPECT_GE(n, 8);
}

TEST(BenchsimScenarios, DeviceSectionErrorsNameTheJsonPath) {
  auto j = short_scenario();
  j["transports"] = {{"modbus_tcp", {{"port", 70000}}}};
  Scenario sc = parse_scenario(j);
  try {
    parse_device_scenario(sc, ".");
    FAIL() << "accepted port 70000";
  } catch (const ScenarioError& e) {
    EXPECT_NE(std::string(e.what()).find("transports.modbus_tcp.port"), std::string::npos) << e.what();
  }
  j = short_scenario();
  j["reference"] = {{"quantity", "rate"}, {"rate_hz", 2000}};
  j["transports"] = {{"iio", nlohmann::json::object()}};
  sc = parse_scenario(j);
  EXPECT_THROW(parse_device_scenario(sc, "."), ScenarioError) << "iio without an ADC";
}

}  // namespace
}  // namespace sweepbench::sim::testing
