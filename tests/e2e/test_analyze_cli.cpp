// `sweepbench analyze` and `sweepbench simulate` as users and scripts run them (DESIGN.md
// "Offline analysis"): the real binaries, files on disk, exit codes, and no output on bad input.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "tests/support/shell.h"

namespace fs = std::filesystem;

namespace {
const std::string kBin = SWEEPBENCH_BINARY_DIR;
const std::string kSweepbench = kBin + "/daemon/sweepbench";
const std::string kScenarios = std::string(SWEEPBENCH_SOURCE_DIR) + "/sim/scenarios/";

using sweepbench::testing::CommandResult;
using sweepbench::testing::Shell;

// One simulated recording (the CI scenario) shared by the tests.
const fs::path& Recording() {
  static const fs::path dir = [] {
    const fs::path d = fs::temp_directory_path() / "sweepbench-cli-ci-short";
    fs::remove_all(d);
    const CommandResult r = Shell(kSweepbench + " simulate --scenario " + kScenarios +
                                  "ci-short.json --out " + d.string());
    EXPECT_EQ(r.status, 0) << r.output;
    return d;
  }();
  return dir;
}

std::string Analyze(const std::string& ref, const std::string& resp, const std::string& json,
                    const std::string& extra = "") {
  return kSweepbench + " analyze --reference " + ref + " --response " + resp +
         " --reference-quantity rate --f-min 1 --f-max 180 --json " + json + " " + extra;
}

std::string Write(const std::string& name, const std::string& text) {
  const fs::path p = fs::temp_directory_path() / ("sweepbench-cli-" + name);
  std::ofstream(p, std::ios::binary) << text;
  return p.string();
}

// Bad input: exit 2, one line on stderr naming `names`, and no output file.
void ExpectRejected(const std::string& ref, const std::string& resp, const std::string& names,
                    const std::string& extra = "") {
  const fs::path out = fs::temp_directory_path() / "sweepbench-cli-rejected.json";
  fs::remove(out);
  const CommandResult r =
      Shell(Analyze(ref, resp, out.string(), "--csv " + out.string() + ".csv " + extra));
  EXPECT_EQ(r.status, 2) << r.output;
  EXPECT_NE(r.output.find(names), std::string::npos) << r.output;
  EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
  EXPECT_FALSE(fs::exists(out));
  EXPECT_FALSE(fs::exists(out.string() + ".csv"));
}
}  // namespace

TEST(AnalyzeCli, SimulatedRecordingGivesTheDesignJson) {
  const fs::path out = Recording() / "analysis.json";
  const CommandResult r = Shell(Analyze(
      (Recording() / "reference.csv").string(), (Recording() / "response.csv").string(),
      out.string(), "--csv " + (Recording() / "bode.csv").string() + " --at-hz 10 --at-hz 100"));
  ASSERT_EQ(r.status, 0) << r.output;
  std::ifstream in(out);
  const auto j = nlohmann::json::parse(in);
  ASSERT_TRUE(j.contains("points"));
  EXPECT_GT(j["points"].size(), 300u);
  for (const char* key : {"f_hz", "mag_db", "phase_deg"}) EXPECT_TRUE(j["points"][0].contains(key));
  EXPECT_TRUE(j["bandwidth_hz"].is_number());
  EXPECT_TRUE(j["phase_at_bandwidth_deg"].is_number());
  EXPECT_NEAR(j["points"][0]["phase_deg"].get<double>(), 0.0, 5.0);  // about 0 at the low end
  EXPECT_EQ(j["at"].size(), 2u);
  EXPECT_TRUE(fs::exists(Recording() / "bode.csv"));
  EXPECT_TRUE(fs::exists(Recording() / "truth.json"));
}

TEST(AnalyzeCli, PaperMethodAndAngleOptionsRun) {
  const fs::path out = Recording() / "analysis-paper.json";
  const CommandResult r =
      Shell(Analyze((Recording() / "reference.csv").string(),
                    (Recording() / "response.csv").string(), out.string(), "--method paper"));
  ASSERT_EQ(r.status, 0) << r.output;
  std::ifstream in(out);
  EXPECT_EQ(nlohmann::json::parse(in)["method"], "paper");
}

TEST(AnalyzeCli, BadInputIsRejectedWithFileAndLineAndNoOutput) {
  const std::string ref = (Recording() / "reference.csv").string();
  const std::string resp = (Recording() / "response.csv").string();
  ExpectRejected("/nonexistent/ref.csv", resp, "/nonexistent/ref.csv: cannot open");
  const std::string header = Write("bad-header.csv", "time,value\n0,1\n");
  ExpectRejected(header, resp, header + ":1: header");
  const std::string nonnum = Write("nonnum.csv", "t_s,value\n0,1\n0.001,x\n");
  ExpectRejected(ref, nonnum, nonnum + ":3: value 'x' is not a number");
  const std::string back = Write("backwards.csv", "t_s,value\n0,1\n0.002,1\n0.001,1\n");
  ExpectRejected(back, resp, back + ":4: time");
  const std::string shortf = Write("short.csv", "t_s,value\n0,1\n0.001,1\n");
  ExpectRejected(shortf, resp, shortf + ": too short");
}

TEST(AnalyzeCli, ASweepCoveringPartOfTheRangeIsAnalysedOverTheOverlapOrRejectedOnRequest) {
  // A reference that only sweeps up to ~12 Hz: the CI recording cut at 16 s.
  std::ifstream in(Recording() / "reference.csv");
  std::string line, text;
  std::getline(in, line);
  text = line + "\n";
  while (std::getline(in, line) && std::stod(line.substr(0, line.find(','))) < 16.0)
    text += line + "\n";
  const std::string cut = Write("cut-ref.csv", text);
  const std::string resp = (Recording() / "response.csv").string();
  // By default: the overlap, a warning naming the covered band, exit 0.
  const std::string out = (fs::temp_directory_path() / "sweepbench-cli-cut.json").string();
  fs::remove(out);
  const CommandResult r = Shell(Analyze(cut, resp, out));
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("warning: the sweep in the data covers"), std::string::npos) << r.output;
  const auto j = nlohmann::json::parse(std::ifstream(out));
  const double hi = j["covered_band_hz"][1];
  EXPECT_EQ(j["covered_band_hz"][0], 1.0);
  EXPECT_EQ(hi, j["swept_band_hz"][1].get<double>());  // cut where the sweep stops
  EXPECT_LT(hi, 60.0);
  EXPECT_GT(hi, 5.0);
  EXPECT_GT(j["points"].size(), 20u);
  EXPECT_EQ(j["requested_band_hz"][1], 180.0);
  for (const auto& p : j["points"]) EXPECT_LE(p["f_hz"].get<double>(), hi);
  bool outside = false;
  for (const auto& p : j["rejected_points"])
    outside = outside || p["reason"].get<std::string>().rfind("outside the sweep", 0) == 0;
  EXPECT_TRUE(outside) << j["rejected_points"].dump();
  // --require-band: the strict rule.
  ExpectRejected(cut, resp, cut + ": the sweep in this file covers", "--require-band");
  // No overlap at all, and no recognisable sweep: bad input either way.
  const CommandResult none =
      Shell(kSweepbench + " analyze --reference " + cut + " --response " + resp +
            " --reference-quantity rate --f-min 100 --f-max 180" + " --json " + out + ".none");
  EXPECT_EQ(none.status, 2) << none.output;
  EXPECT_NE(none.output.find(cut + ": the sweep in this file covers"), std::string::npos)
      << none.output;
  EXPECT_NE(none.output.find("nothing of the requested 100-180 Hz"), std::string::npos)
      << none.output;
  EXPECT_FALSE(fs::exists(out + ".none"));
  std::string flat = "t_s,value\n";
  for (int i = 0; i < 20000; ++i) flat += std::to_string(i * 0.0005) + ",1.0\n";
  const std::string flat_ref = Write("flat-ref.csv", flat);
  ExpectRejected(flat_ref, resp,
                 flat_ref + ": the sweep in this file covers no recognisable sweep");
  // And a response that stops early.
  std::ifstream rin(Recording() / "response.csv");
  std::getline(rin, line);
  text = line + "\n";
  while (std::getline(rin, line) && std::stod(line.substr(0, line.find(','))) < 10.0)
    text += line + "\n";
  const std::string cut_resp = Write("cut-resp.csv", text);
  ExpectRejected((Recording() / "reference.csv").string(), cut_resp, cut_resp + ": spans");
}

// The issue-11 user's case: a log sweep 1 -> 180 Hz recorded from its first sample to its last
// (no pre-roll, no post-roll), as the paper recorded it. The whole band is analysed: exit 0,
// the covered band is the requested one, and so even under --require-band.
TEST(AnalyzeCli, ARecordingWithoutPrerollIsAnalysedOverItsWholeBand) {
  nlohmann::json scenario = nlohmann::json::parse(std::ifstream(kScenarios + "ci-short.json"));
  scenario["sweep"]["preroll_s"] = 0.0;
  scenario["sweep"]["postroll_s"] = 0.0;
  scenario["table"]["ramp_s"] = 0.05;
  const std::string scenario_file = Write("no-preroll.json", scenario.dump());
  const fs::path d = fs::temp_directory_path() / "sweepbench-cli-no-preroll";
  fs::remove_all(d);
  const CommandResult sim =
      Shell(kSweepbench + " simulate --scenario " + scenario_file + " --out " + d.string());
  ASSERT_EQ(sim.status, 0) << sim.output;
  const std::string ref = (d / "reference.csv").string(), resp = (d / "response.csv").string();
  for (const std::string extra : {"", "--require-band"}) {
    const std::string out = (d / "out.json").string();
    fs::remove(out);
    const CommandResult r = Shell(Analyze(ref, resp, out, extra));
    ASSERT_EQ(r.status, 0) << extra << ": " << r.output;
    EXPECT_EQ(r.output.find("warning"), std::string::npos) << r.output;
    const auto j = nlohmann::json::parse(std::ifstream(out));
    EXPECT_EQ(j["covered_band_hz"][0], 1.0);
    EXPECT_EQ(j["covered_band_hz"][1], 180.0);
    // Valid points from within 2 % of the bottom and up to f_end / 1.05.
    const auto& points = j["points"];
    ASSERT_GT(points.size(), 300u);
    EXPECT_LT(points.front()["f_hz"].get<double>(), 1.2);
    EXPECT_GT(points.back()["f_hz"].get<double>(), 180.0 / 1.05);
  }
}

TEST(AnalyzeCli, MissingRequiredOptionsExitTwo) {
  const CommandResult r = Shell(kSweepbench + " analyze --reference x.csv");
  EXPECT_EQ(r.status, 2) << r.output;
  const CommandResult bad = Shell(kSweepbench +
                                  " analyze --reference a --response b --reference-quantity speed "
                                  "--f-min 1 --f-max 2 --json o");
  EXPECT_EQ(bad.status, 2) << bad.output;
}

TEST(SimulateCli, BadScenarioIsRejected) {
  const std::string bad = Write("bad-scenario.json", R"({"name":"x","sweep":{"kind":"log"}})");
  const CommandResult r =
      Shell(kSweepbench + " simulate --scenario " + bad + " --out /tmp/sweepbench-cli-never");
  EXPECT_EQ(r.status, 2) << r.output;
  EXPECT_NE(r.output.find("sweep"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists("/tmp/sweepbench-cli-never/reference.csv"));
}
