// `sweepbench plan` as a user runs it (docs/plan.md): the real binary, its table, its --json
// file and its exit status; bad input gives exit 2 and one line naming the file and JSON path,
// never a crash and no output file.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "tests/support/shell.h"

namespace fs = std::filesystem;

namespace {

const std::string kSweepbench = std::string(SWEEPBENCH_BINARY_DIR) + "/daemon/sweepbench";
const std::string kSource = SWEEPBENCH_SOURCE_DIR;
const std::string kTest = kSource + "/config/tests/sim-short-x.json";
const std::string kBench = kSource + "/config/benches/sim-serial-strobe.json";
const std::string kModel = kSource + "/sim/scenarios/paper-live.json";

using sweepbench::testing::CommandResult;
using sweepbench::testing::Shell;

std::string Write(const std::string& name, const std::string& text) {
  const fs::path p = fs::temp_directory_path() / ("sweepbench-plan-cli-" + name);
  std::ofstream(p, std::ios::binary) << text;
  return p.string();
}

std::string Plan(const std::string& test, const std::string& model, const std::string& extra) {
  return kSweepbench + " plan " + test + " --bench " + kBench +
         (model.empty() ? "" : " --unit-model " + model) + " " + extra;
}

TEST(PlanCli, ShortTestTableJsonAndProposal) {
  const fs::path json_file = fs::temp_directory_path() / "sweepbench-plan-cli.json";
  fs::remove(json_file);
  const CommandResult r = Shell(Plan(kTest, kModel, "--recordings 2 --json " + json_file.string()));
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("proposal: sweep.duration_s"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("assumptions:"), std::string::npos) << r.output;
  std::ifstream in(json_file);
  const nlohmann::json j = nlohmann::json::parse(in);
  ASSERT_TRUE(j["candidates"].is_array());
  ASSERT_FALSE(j["candidates"].empty());
  EXPECT_EQ(j["candidates"][0]["duration_s"], 4.0);  // the test's own first
  EXPECT_EQ(j["recordings"], 2);
  for (const auto& c : j["candidates"]) {
    EXPECT_TRUE(c.contains("table_s"));
    for (const auto& l : c["limits"]) {
      EXPECT_TRUE(l.contains("sigma"));
      EXPECT_TRUE(l.contains("fraction"));
      EXPECT_TRUE(l.contains("tolerance_basis"));
    }
  }
  ASSERT_TRUE(j["proposal"].is_object());
  const double d = j["proposal"]["duration_s"];
  EXPECT_LE(d, 4.0);
  EXPECT_EQ(j["proposal"]["sweep"]["duration_s"], d);
  EXPECT_EQ(j["proposal"]["sweep"]["f_end_hz"], 40);
  EXPECT_FALSE(j["assumptions"].empty());
}

// Bad input: exit 2, the message names `names`, and no --json file.
void ExpectRejected(const std::string& command, const std::string& names) {
  const fs::path json_file = fs::temp_directory_path() / "sweepbench-plan-cli-bad.json";
  fs::remove(json_file);
  const CommandResult r = Shell(command + " --json " + json_file.string());
  EXPECT_EQ(r.status, 2) << command << "\n" << r.output;
  EXPECT_NE(r.output.find(names), std::string::npos) << command << "\n" << r.output;
  EXPECT_FALSE(fs::exists(json_file)) << command;
}

TEST(PlanCli, BadInputNamesTheFileAndThePath) {
  ExpectRejected(Plan(kTest, "", ""), "--unit-model");
  ExpectRejected(Plan(kTest, "/nonexistent/m.json", ""), "/nonexistent/m.json");
  ExpectRejected(Plan("/nonexistent/t.json", kModel, ""), "/nonexistent/t.json");
  ExpectRejected(Plan(kTest, Write("notjson.json", "{"), ""), "notjson.json");
  ExpectRejected(Plan(kTest, Write("rate.json", R"({"imu": {}, "reference": {}})"), ""),
                 "rate.json: reference.quantity");
  ExpectRejected(Plan(kTest, Write("avg.json", R"({"imu": {"average": -3},
                                           "reference": {"quantity": "angle"}})"),
                      ""),
                 "avg.json: imu.average");
  ExpectRejected(Plan(kTest, Write("big.json", R"({"imu": {"noise": {"white_dps": 1e308}},
                                           "reference": {"quantity": "angle",
                                                         "rate_hz": 1e300}})"),
                      ""),
                 "big.json");
  ExpectRejected(Plan(kTest, kModel, "--max-sigma-fraction nan"), "--max-sigma-fraction");
  ExpectRejected(Plan(kTest, kModel, "--max-sigma-fraction -1"), "--max-sigma-fraction");
  ExpectRejected(Plan(kTest, kModel, "--min-duration-s 0"), "--min-duration-s");
  ExpectRejected(Plan(kTest, kModel, "--imu-noise-density inf"), "--imu-noise-density");
  ExpectRejected(Plan(kTest, kModel, "--recordings 0"), "--recordings");
}

}  // namespace
