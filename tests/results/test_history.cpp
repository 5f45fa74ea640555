// The bench's results index (daemon/results/history_index.h), its statistics
// (daemon/results/stats.h) and the CLI's `history` and `stats` against a small known set whose
// Cpk and yields are computed by hand below; `history --rebuild` after deleting the index.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "daemon/config/bench_config.h"
#include "daemon/results/history_index.h"
#include "daemon/results/results_service.h"
#include "daemon/results/trend_html.h"
#include "tests/results/results_fixtures.h"

namespace {

namespace fs = std::filesystem;
namespace r = sweepbench::daemon::results;
using Json = nlohmann::json;
using sweepbench::testing::KnownRun;

// Part IMU-A, in time order (the daemon's run ids: <UTC start>-<serial>):
//   U1 fail 48 Hz, U2 pass 60, U3 aborted (no step, verdict error), U1 pass 52, U3 pass 58,
//   U4 fail 66, U5 pass with the bandwidth not reached (null).  Part IMU-B: B1 pass 80 (ST-02).
// By hand, IMU-A over all runs: values 48 52 60 58 66 -> n 5, mean 284/5 = 56.8, squares of the
// deviations 77.44 + 23.04 + 10.24 + 1.44 + 84.64 = 196.8, sd = sqrt(196.8 / 4) = sqrt(49.2);
// limits 50..70: Cpk = min(70 - 56.8, 56.8 - 50) / (3 sd) = 6.8 / (3 sqrt(49.2)) = 0.32315.
// Runs 7, units 5; last run per unit pass: U1 U2 U3 U5 -> yield 4/5; first run pass: U2 U5
// -> first-pass yield 2/5; retests per unit (7 - 5) / 5 = 0.4.
std::vector<KnownRun> known_set() {
  return {
      {"20261201T080000Z-U1", "U1", "IMU-A", "fail", 48.0},
      {"20261201T090000Z-U2", "U2", "IMU-A", "pass", 60.0},
      {"20261201T100000Z-U3", "U3", "IMU-A", "error", std::nullopt, false},
      {"20261202T080000Z-U1", "U1", "IMU-A", "pass", 52.0},
      {"20261202T090000Z-U3", "U3", "IMU-A", "pass", 58.0},
      {"20261202T100000Z-U4", "U4", "IMU-A", "fail", 66.0},
      {"20261203T080000Z-U5", "U5", "IMU-A", "pass", std::nullopt},
      {"20261201T120000Z-B1", "B1", "IMU-B", "pass", 80.0, true, "ST-02"},
  };
}

// Runs the CLI; returns {exit status, stdout}.
std::pair<int, std::string> cli(const std::string& args) {
  return sweepbench::testing::run_sweepbench(args, "/tmp/sweepbench-results-cli.err");
}

std::string cli_stderr() {
  return sweepbench::testing::read_text("/tmp/sweepbench-results-cli.err");
}

class HistoryTest : public sweepbench::testing::RunsDirTest {
 protected:
  // As the daemon does: each run's report written, then ResultsService::run_ended.
  void record_known_set() {
    sweepbench::daemon::BenchConfig bench;
    bench.data_dir = dir_.string();
    r::ResultsService service(bench);
    for (const auto& k : known_set())
      service.run_ended(sweepbench::testing::write_known_run(runs_, k).string(), runs_.string());
  }
  std::string data_dir_arg() const { return "--data-dir " + dir_.string(); }
};

TEST_F(HistoryTest, StatsOfTheKnownSetAreTheHandComputedOnes) {
  record_known_set();
  r::HistoryIndex index(r::HistoryIndex::file_in(dir_.string()), r::SqliteDb::Mode::read_only);
  r::HistoryFilter f;
  f.part_number = "IMU-A";
  const auto s =
      r::compute_stats("bandwidth_hz", index.stats_runs(f, *r::find_metric("bandwidth_hz")));
  EXPECT_EQ(s.count, 5);
  EXPECT_EQ(s.missing, 1);
  EXPECT_NEAR(*s.mean, 56.8, 1e-12);
  EXPECT_NEAR(*s.sd, std::sqrt(49.2), 1e-12);
  EXPECT_EQ(*s.min, 48.0);
  EXPECT_EQ(*s.max, 66.0);
  EXPECT_EQ(*s.lsl, 50.0);
  EXPECT_EQ(*s.usl, 70.0);
  EXPECT_FALSE(s.limits_vary);
  EXPECT_NEAR(*s.cpk, 6.8 / (3 * std::sqrt(49.2)), 1e-12);
  EXPECT_NEAR(*s.cpk, 0.32315, 5e-6);
  EXPECT_EQ(s.runs, 7);
  EXPECT_EQ(s.units, 5);
  EXPECT_NEAR(*s.yield, 0.8, 1e-12);
  EXPECT_NEAR(*s.first_pass_yield, 0.4, 1e-12);
  EXPECT_NEAR(*s.retests_per_unit, 0.4, 1e-12);
}

TEST_F(HistoryTest, SinceSelectsAWindowAndFirstPassIsTheFirstRunInIt) {
  record_known_set();
  r::HistoryIndex index(r::HistoryIndex::file_in(dir_.string()), r::SqliteDb::Mode::read_only);
  r::HistoryFilter f;
  f.part_number = "IMU-A";
  f.since_utc = r::normalize_since("2026-12-02", "--since");
  EXPECT_EQ(f.since_utc, "2026-12-02T00:00:00Z");
  // U1 pass 52, U3 pass 58, U4 fail 66, U5 pass (no bandwidth): mean 176 / 3.
  const auto s =
      r::compute_stats("bandwidth_hz", index.stats_runs(f, *r::find_metric("bandwidth_hz")));
  EXPECT_EQ(s.count, 3);
  EXPECT_NEAR(*s.mean, 176.0 / 3.0, 1e-12);
  EXPECT_EQ(s.runs, 4);
  EXPECT_EQ(s.units, 4);
  EXPECT_NEAR(*s.yield, 0.75, 1e-12);
  EXPECT_NEAR(*s.first_pass_yield, 0.75, 1e-12);
  EXPECT_NEAR(*s.retests_per_unit, 0.0, 1e-12);
}

TEST_F(HistoryTest, HistoryFiltersBySerialVerdictPartAndStation) {
  record_known_set();
  r::HistoryIndex index(r::HistoryIndex::file_in(dir_.string()), r::SqliteDb::Mode::read_only);
  r::HistoryFilter f;
  f.serial_number = "U1";
  const auto u1 = index.runs(f);
  ASSERT_EQ(u1.size(), 2u);
  EXPECT_EQ(u1[0].run_id, "20261201T080000Z-U1");  // start order
  EXPECT_EQ(u1[1].verdict, "pass");
  ASSERT_EQ(u1[1].steps.size(), 1u);
  EXPECT_EQ(*u1[1].steps[0].bandwidth_hz, 52.0);
  ASSERT_EQ(u1[1].steps[0].limits.size(), 1u);
  EXPECT_NEAR(*u1[1].steps[0].limits[0].margin, 2.0, 1e-12);
  EXPECT_NEAR(*u1[1].steps[0].min_margin, 2.0, 1e-12);
  f = {};
  f.verdict = "fail";
  EXPECT_EQ(index.runs(f).size(), 2u);
  f = {};
  f.part_number = "IMU-B";
  EXPECT_EQ(index.runs(f).size(), 1u);
  f = {};
  f.station_id = "ST-02";
  ASSERT_EQ(index.runs(f).size(), 1u);
  EXPECT_EQ(index.runs(f)[0].serial_number, "B1");
  EXPECT_EQ(index.runs({}).size(), 8u);
}

TEST_F(HistoryTest, RebuildAfterDeletingTheIndexGivesTheSameRows) {
  record_known_set();
  const auto [rc1, before] = cli("history --json " + data_dir_arg());
  ASSERT_EQ(rc1, 0) << cli_stderr();
  const Json j1 = Json::parse(before);
  ASSERT_EQ(j1["runs"].size(), 8u);
  for (const char* suffix : {"", "-wal", "-shm"})
    fs::remove(r::HistoryIndex::file_in(dir_.string()) + suffix);
  const auto [rc_gone, gone] = cli("history --json " + data_dir_arg());
  EXPECT_EQ(rc_gone, 2);
  EXPECT_NE(cli_stderr().find("history --rebuild"), std::string::npos) << cli_stderr();
  const auto [rc2, after] = cli("history --rebuild --json " + data_dir_arg());
  ASSERT_EQ(rc2, 0) << cli_stderr();
  EXPECT_EQ(Json::parse(after), j1);
}

TEST_F(HistoryTest, CliJsonShapesAndTheTrendPage) {
  record_known_set();
  const auto [rc, out] = cli("history --json --serial U3 " + data_dir_arg());
  ASSERT_EQ(rc, 0) << cli_stderr();
  const Json h = Json::parse(out);
  ASSERT_TRUE(h["runs"].is_array());
  ASSERT_EQ(h["runs"].size(), 2u);
  EXPECT_EQ(h["runs"][0]["verdict"], "error");
  EXPECT_EQ(h["runs"][0]["steps"].size(), 0u);
  EXPECT_EQ(h["runs"][1]["run_uuid"], sweepbench::testing::uuid_for("20261202T090000Z-U3"));

  const fs::path html = dir_ / "trend.html";
  const auto [rs, sout] =
      cli("stats --part IMU-A --json --html " + html.string() + " " + data_dir_arg());
  ASSERT_EQ(rs, 0) << cli_stderr();
  const Json s = Json::parse(sout);
  EXPECT_EQ(s["count"], 5);
  EXPECT_NEAR(s["cpk"].get<double>(), 0.32315, 5e-6);
  EXPECT_NEAR(s["first_pass_yield"].get<double>(), 0.4, 1e-12);
  EXPECT_EQ(s["metric"], "bandwidth_hz");
  std::ifstream in(html);
  const std::string page((std::istreambuf_iterator<char>(in)), {});
  const auto count = [&](const std::string& needle) {
    std::size_t n = 0;
    for (auto p = page.find(needle); p != std::string::npos; p = page.find(needle, p + 1)) ++n;
    return n;
  };
  EXPECT_EQ(count("<svg"), 1u);
  EXPECT_EQ(count("<circle"), 5u) << "one point per value";
  EXPECT_EQ(count("stroke-dasharray"), 2u) << "LSL and USL";
  EXPECT_EQ(page.find("<script"), std::string::npos);
  if (const char* keep = std::getenv("SWEEPBENCH_TREND_DIR")) {  // the browser check
    fs::create_directories(keep);
    fs::copy_file(html, fs::path(keep) / "trend.html", fs::copy_options::overwrite_existing);
  }

  const auto [rb, bad] = cli("stats --part IMU-A --verdict good " + data_dir_arg());
  EXPECT_EQ(rb, 2);
  EXPECT_NE(cli_stderr().find("--verdict: 'good' is not a verdict"), std::string::npos)
      << cli_stderr();
  const auto [rm, badm] = cli("stats --part IMU-A --metric speed " + data_dir_arg());
  EXPECT_EQ(rm, 2);
  EXPECT_NE(cli_stderr().find("--metric: 'speed'"), std::string::npos) << cli_stderr();
}

TEST_F(HistoryTest, ARunTheIndexMissedIsAddedWhenTheNextRunEnds) {
  sweepbench::daemon::BenchConfig bench;
  bench.data_dir = dir_.string();
  // A daemon killed after writing this report, before indexing it.
  sweepbench::testing::write_known_run(runs_, known_set()[0]);
  r::ResultsService service(bench);
  service.run_ended(sweepbench::testing::write_known_run(runs_, known_set()[1]).string(),
                    runs_.string());
  r::HistoryIndex index(r::HistoryIndex::file_in(dir_.string()), r::SqliteDb::Mode::read_only);
  EXPECT_EQ(index.runs({}).size(), 2u);
  EXPECT_TRUE(index.pending().empty()) << "no fleet database configured: nothing queued";
}

TEST_F(HistoryTest, AMalformedReportIsNamedWithItsJsonPathAndTheRestIsIndexed) {
  for (const auto& k : known_set()) sweepbench::testing::write_known_run(runs_, k);
  Json bad = sweepbench::testing::known_report(known_set()[1]);
  bad["steps"][0]["bandwidth_hz"] = "sixty";
  std::ofstream(runs_ / known_set()[1].run_id / "report.json") << bad.dump();
  fs::create_directories(runs_ / "20261204T000000Z-U9");  // unfinished: no report.json
  r::HistoryIndex index(r::HistoryIndex::file_in(dir_.string()), r::SqliteDb::Mode::read_write);
  const auto result = index.rebuild(runs_.string(), false);
  EXPECT_EQ(result.indexed, 7);
  EXPECT_EQ(result.skipped_unfinished, 1);
  ASSERT_EQ(result.errors.size(), 1u);
  EXPECT_NE(result.errors[0].find(known_set()[1].run_id + "/report.json: steps[0].bandwidth_hz: "
                                                          "not a number or null"),
            std::string::npos)
      << result.errors[0];
}

TEST(ResultsConfig, PostgresSinkIsParsedStrictlyWithJsonPaths) {
  namespace d = sweepbench::daemon;
  const Json base = {{"name", "b"},
                     {"imu", {{"transport", "serial"}, {"serial", {{"path", "/dev/null"}}}}}};
  const auto parse = [&](const Json& results) {
    Json j = base;
    j["results"] = results;
    return d::parse_bench_config(j, "/tmp", "bench config: t.json");
  };
  const auto error_of = [&](const Json& results) {
    try {
      parse(results);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  const auto c = parse(
      {{"postgres",
        {{"conninfo_file", "/etc/fleet.conninfo"}, {"retry_initial_s", 0.5}, {"retry_max_s", 4}}}});
  ASSERT_TRUE(c.results.postgres);
  EXPECT_EQ(c.results.postgres->conninfo_file, "/etc/fleet.conninfo");
  EXPECT_EQ(c.results.postgres->retry_initial_s, 0.5);
  EXPECT_EQ(c.results.postgres->retry_max_s, 4.0);
  EXPECT_FALSE(d::to_json(c).contains("results")) << "no conninfo in config.json or the hash";
  EXPECT_NE(error_of({{"postgres", {{"conninfo", "a"}, {"conninfo_file", "b"}}}})
                .find("results.postgres: give conninfo or conninfo_file, not both"),
            std::string::npos);
  EXPECT_NE(error_of({{"postgres", Json::object()}}).find("results.postgres: needs conninfo"),
            std::string::npos);
  EXPECT_NE(error_of({{"postgres", {{"conninfo", 5}}}}).find("results.postgres.conninfo"),
            std::string::npos);
  EXPECT_NE(error_of({{"postgres", {{"conninfo", "x"}, {"retry_initial_s", 0}}}})
                .find("results.postgres.retry_initial_s"),
            std::string::npos);
  EXPECT_NE(
      error_of({{"postgres", {{"conninfo", "x"}, {"retry_initial_s", 2}, {"retry_max_s", 1}}}})
          .find("results.postgres.retry_max_s"),
      std::string::npos);
  EXPECT_NE(error_of({{"postgres", {{"conninfo", "x"}, {"password", "y"}}}}).find("password"),
            std::string::npos);
  EXPECT_NE(error_of({{"sqlite", true}}).find("sqlite"), std::string::npos);
}

}  // namespace
