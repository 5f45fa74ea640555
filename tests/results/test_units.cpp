// Several units (IMUs) tested in one sweep, on the results side (docs/results.md "Several units
// in one sweep"): one results record per unit, read from units/<serial>/report.json, with its
// position, its own run UUID in the outbox; the short reports of such a run
// (daemon/report/report.h write_short_report); the index's schema version 1 -> 2 migration.
// Run directories are written by hand per the daemon's contract (results_fixtures.h).
#include <gtest/gtest.h>

#include <fstream>
#include <memory>
#include <regex>
#include <set>
#include <sstream>

#include "daemon/config/bench_config.h"
#include "daemon/report/report.h"
#include "daemon/results/history_index.h"
#include "daemon/results/results_service.h"
#include "tests/results/results_fixtures.h"

namespace {

namespace fs = std::filesystem;
namespace d = sweepbench::daemon;
namespace r = sweepbench::daemon::results;
using Json = nlohmann::json;
using sweepbench::testing::KnownUnit;
using sweepbench::testing::uuid_for;

constexpr const char* kRun = "20261210T080000Z-Q1";   // four units, Q2 fails
constexpr const char* kRun2 = "20261211T080000Z-Q2";  // Q2 again, alone on the table

std::vector<KnownUnit> four_units() {
  return {{"P1", "Q1", "IMU-Q", "pass", 60.0},
          {"P2", "Q2", "IMU-Q", "fail", 45.0},
          {"P3", "Q3", "IMU-Q", "pass", 62.0},
          {"P4", "R1", "IMU-R", "pass", 80.0}};
}

std::pair<int, std::string> cli(const std::string& args) {
  return sweepbench::testing::run_sweepbench(args, "/tmp/sweepbench-units-cli.err");
}

std::string cli_stderr() {
  return sweepbench::testing::read_text("/tmp/sweepbench-units-cli.err");
}

Json read_json(const fs::path& file) {
  std::ifstream in(file);
  return Json::parse(in);
}

std::string file_text(const fs::path& file) {
  std::ifstream in(file);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

class UnitsTest : public sweepbench::testing::RunsDirTest {
 protected:
  // A bench with a fleet database that refuses connections (port 1): run_ended queues, the
  // sender's attempts fail and the entries stay in the outbox.
  d::BenchConfig bench_with_sink() const {
    d::BenchConfig b;
    b.name = "units-test";
    b.data_dir = dir_.string();
    d::PostgresSinkConfig pg;
    pg.conninfo = "host=127.0.0.1 port=1 connect_timeout=1";
    pg.retry_initial_s = 30;
    pg.retry_max_s = 60;
    b.results.postgres = pg;
    return b;
  }
  // The daemon's ResultsService with that sink. The index is created first, as at the daemon's
  // start-up (ResultsService::index_runs_left runs before the service exists), so that the
  // sender's thread and run_ended do not both create a new file at once.
  std::unique_ptr<r::ResultsService> service() const {
    r::HistoryIndex(r::HistoryIndex::file_in(dir_.string()), r::SqliteDb::Mode::read_write);
    return std::make_unique<r::ResultsService>(bench_with_sink());
  }
  r::HistoryIndex index() const {
    return r::HistoryIndex(r::HistoryIndex::file_in(dir_.string()), r::SqliteDb::Mode::read_only);
  }
  std::string data_dir_arg() const { return "--data-dir " + dir_.string(); }
};

TEST_F(UnitsTest, ASeveralUnitRunIsOneRecordPerUnit) {
  const fs::path run = sweepbench::testing::write_units_run(runs_, kRun, four_units());
  {
    const auto results = service();
    results->run_ended(run.string(), runs_.string());
  }
  auto idx = index();
  const auto rows = idx.runs({});
  ASSERT_EQ(rows.size(), 4u) << "one row per unit, none for the run's report.json";
  const auto units = four_units();
  for (std::size_t i = 0; i < 4; ++i) {
    EXPECT_EQ(rows[i].run_id, std::string(kRun) + "/" + units[i].serial);
    EXPECT_EQ(rows[i].serial_number, units[i].serial);
    EXPECT_EQ(rows[i].part_number, units[i].part);
    EXPECT_EQ(rows[i].position, units[i].position);
    EXPECT_EQ(rows[i].verdict, units[i].verdict);
    EXPECT_EQ(rows[i].run_uuid, uuid_for(std::string(kRun) + "/" + units[i].serial));
    EXPECT_EQ(rows[i].run_dir, (run / "units" / units[i].serial).string());
    EXPECT_EQ(rows[i].started_utc, "2026-12-10T08:00:00Z");
    EXPECT_EQ(rows[i].test_name, "known-test");
    ASSERT_EQ(rows[i].steps.size(), 1u);
    EXPECT_EQ(*rows[i].steps[0].bandwidth_hz, *units[i].bandwidth_hz);
  }
  r::HistoryFilter f;
  f.position = "P2";
  const auto p2 = idx.runs(f);
  ASSERT_EQ(p2.size(), 1u);
  EXPECT_EQ(p2[0].serial_number, "Q2");
  f = {};
  f.part_number = "IMU-R";
  ASSERT_EQ(idx.runs(f).size(), 1u);
  EXPECT_EQ(idx.runs(f)[0].position, "P4");

  // The outbox: one entry per unit under the unit's own UUID, never the run's.
  const auto pending = idx.pending();
  ASSERT_EQ(pending.size(), 4u);
  std::set<std::string> uuids;
  for (const auto& e : pending) {
    uuids.insert(e.run_uuid);
    EXPECT_NE(e.run_uuid, uuid_for(kRun));
    EXPECT_EQ(e.run_uuid, uuid_for(e.run_id)) << e.run_id;
  }
  EXPECT_EQ(uuids.size(), 4u);
  const auto due = idx.due(10);
  ASSERT_EQ(due.size(), 4u);
  for (const auto& e : due) {  // the payload the fleet database gets: the unit, its position
    const r::RunRecord sent = r::run_record_from_json(Json::parse(e.payload), "payload");
    EXPECT_EQ(sent.run_id, e.run_id);
    for (const auto& u : units)
      if (e.run_id == std::string(kRun) + "/" + u.serial) {
        EXPECT_EQ(sent.position, u.position);
        EXPECT_EQ(sent.serial_number, u.serial);
      }
  }
}

TEST_F(UnitsTest, HistoryAndStatsPerUnitAndRebuildGivesTheSameRows) {
  sweepbench::testing::write_units_run(runs_, kRun, four_units());
  // Q2 tested again the next day, with a new unit beside it.
  sweepbench::testing::write_units_run(
      runs_, kRun2, {{"P1", "Q2", "IMU-Q", "pass", 58.0}, {"P2", "Q4", "IMU-Q", "pass", 61.0}});
  EXPECT_EQ(d::results::ResultsService::index_runs_left(bench_with_sink(), runs_.string()), 6);

  const auto [rc, out] = cli("history --json " + data_dir_arg());
  ASSERT_EQ(rc, 0) << cli_stderr();
  const Json before = Json::parse(out);
  ASSERT_EQ(before["runs"].size(), 6u);
  EXPECT_EQ(before["runs"][1]["run_id"], std::string(kRun) + "/Q2");
  EXPECT_EQ(before["runs"][1]["position"], "P2");
  EXPECT_EQ(before["runs"][1]["serial_number"], "Q2");
  EXPECT_EQ(before["runs"][1]["part_number"], "IMU-Q");
  EXPECT_EQ(before["runs"][1]["verdict"], "fail");
  const auto [tc, text] = cli("history " + data_dir_arg());
  ASSERT_EQ(tc, 0) << cli_stderr();
  EXPECT_NE(text.find("position"), std::string::npos) << text;
  EXPECT_TRUE(std::regex_search(text, std::regex(std::string(kRun) + "/Q2 .* Q2 +IMU-Q +P2 ")))
      << text;
  EXPECT_NE(text.find("6 run(s)"), std::string::npos) << text;

  // Part IMU-Q: runs Q1 60, Q2 45 (fail), Q3 62, Q2 58, Q4 61: 5 runs of 4 units; last runs
  // all pass -> yield 1; first runs: Q2's failed -> 3/4; retests per unit (5 - 4) / 4.
  const auto [sc, sout] = cli("stats --part IMU-Q --json " + data_dir_arg());
  ASSERT_EQ(sc, 0) << cli_stderr();
  const Json s = Json::parse(sout);
  EXPECT_EQ(s["runs"], 5);
  EXPECT_EQ(s["units"], 4);
  EXPECT_EQ(s["count"], 5);
  EXPECT_NEAR(s["mean"].get<double>(), (60 + 45 + 62 + 58 + 61) / 5.0, 1e-12);
  EXPECT_NEAR(s["yield"].get<double>(), 1.0, 1e-12);
  EXPECT_NEAR(s["first_pass_yield"].get<double>(), 0.75, 1e-12);
  EXPECT_NEAR(s["retests_per_unit"].get<double>(), 0.25, 1e-12);
  const auto [qc, qout] = cli("stats --serial Q2 --json " + data_dir_arg());
  ASSERT_EQ(qc, 0) << cli_stderr();
  EXPECT_EQ(Json::parse(qout)["runs"], 2);

  for (const char* suffix : {"", "-wal", "-shm"})
    fs::remove(r::HistoryIndex::file_in(dir_.string()) + suffix);
  const auto [bc, after] = cli("history --rebuild --json " + data_dir_arg());
  ASSERT_EQ(bc, 0) << cli_stderr();
  EXPECT_EQ(Json::parse(after), before);
  EXPECT_NE(cli_stderr().find("6 run(s)"), std::string::npos) << cli_stderr();
}

TEST_F(UnitsTest, RunEndedTwiceDoesNotDuplicate) {
  const fs::path run = sweepbench::testing::write_units_run(runs_, kRun, four_units());
  {
    const auto results = service();
    results->run_ended(run.string(), runs_.string());
    results->run_ended(run.string(), runs_.string());
  }
  // And the start-up catch-up finds nothing left to add.
  EXPECT_EQ(r::ResultsService::index_runs_left(bench_with_sink(), runs_.string()), 0);
  auto idx = index();
  EXPECT_EQ(idx.runs({}).size(), 4u);
  EXPECT_EQ(idx.pending().size(), 4u);
}

TEST_F(UnitsTest, AMissingOrMalformedUnitReportIsNamedAndTheOthersAreIndexed) {
  const fs::path run = sweepbench::testing::write_units_run(runs_, kRun, four_units());
  fs::remove(run / "units" / "Q3" / "report.json");
  Json bad = read_json(run / "units" / "R1" / "report.json");
  bad["steps"][0]["bandwidth_hz"] = "eighty";
  std::ofstream(run / "units" / "R1" / "report.json") << bad.dump();
  {
    const auto results = service();
    results->run_ended(run.string(), runs_.string());
  }
  auto idx = index();
  const auto rows = idx.runs({});
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[0].serial_number, "Q1");
  EXPECT_EQ(rows[1].serial_number, "Q2");
  EXPECT_EQ(idx.pending().size(), 2u);

  r::HistoryIndex rw(r::HistoryIndex::file_in(dir_.string()), r::SqliteDb::Mode::read_write);
  const auto result = rw.rebuild(runs_.string(), false);
  EXPECT_EQ(result.indexed, 2);
  ASSERT_EQ(result.errors.size(), 2u);
  EXPECT_NE(
      result.errors[0].find((run / "units" / "Q3" / "report.json").string() + ": no such file"),
      std::string::npos)
      << result.errors[0];
  EXPECT_NE(result.errors[0].find("report.json units[2]"), std::string::npos) << result.errors[0];
  EXPECT_NE(result.errors[1].find((run / "units" / "R1" / "report.json").string() +
                                  ": steps[0].bandwidth_hz: not a number or null"),
            std::string::npos)
      << result.errors[1];
  EXPECT_EQ(rw.runs({}).size(), 2u);
}

TEST_F(UnitsTest, AUnitReportOfAnotherRunOrABadUnitsListIsAnError) {
  const fs::path run = sweepbench::testing::write_units_run(runs_, kRun, four_units());
  Json other = read_json(run / "units" / "Q2" / "report.json");
  other["run_id"] = "20261210T080000Z-Q9/Q2";
  std::ofstream(run / "units" / "Q2" / "report.json") << other.dump();
  const auto read = r::read_run_results(run.string());
  EXPECT_EQ(read.records.size(), 3u);
  ASSERT_EQ(read.errors.size(), 1u);
  EXPECT_NE(read.errors[0].find("Q2/report.json: run_id: '20261210T080000Z-Q9/Q2' is not '" +
                                std::string(kRun) + "/Q2'"),
            std::string::npos)
      << read.errors[0];

  Json top = read_json(run / "report.json");
  top["units"][0]["report"] = "../elsewhere/report.json";
  top["units"][1]["position"] = 2;
  std::ofstream(run / "report.json") << top.dump();
  const auto bad = r::read_run_results(run.string());
  EXPECT_EQ(bad.records.size(), 2u);
  ASSERT_EQ(bad.errors.size(), 2u);
  EXPECT_NE(bad.errors[0].find("report.json: units[0].report: '../elsewhere/report.json' is not "
                               "a path inside the run directory"),
            std::string::npos)
      << bad.errors[0];
  EXPECT_NE(bad.errors[1].find("report.json: units[1].position: not a string"), std::string::npos)
      << bad.errors[1];
  top["units"] = Json::object();
  std::ofstream(run / "report.json") << top.dump();
  try {
    r::read_run_results(run.string());
    ADD_FAILURE() << "units not an array read";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("report.json: units: not an array"), std::string::npos)
        << e.what();
  }
}

TEST_F(UnitsTest, ShortReportsOfASeveralUnitRunOnePerUnitKeepingAFinishedOne) {
  const std::string id = "20261212T080000Z-S1";
  const fs::path run = runs_ / id;
  fs::create_directories(run);
  const std::string run_uuid = "0b9a7d2e-6f1c-4a3b-9d8e-1234567890ab";
  std::ofstream(run / "test.json")
      << Json({{"name", "four-up"},
               {"limits", {{"min_bandwidth_hz", 50.0}}},
               {"units",
                {{{"position", "P1"}, {"serial_number", "S1"}, {"part_number", "IMU-S"}},
                 {{"position", "P2"},
                  {"serial_number", "S2"},
                  {"part_number", "IMU-S"},
                  {"firmware", "1.2"}},
                 {{"position", "P3"}, {"serial_number", "S3"}, {"part_number", "IMU-S"}}}}})
             .dump();
  std::ofstream(run / "config.json")
      << Json({{"run_uuid", run_uuid},
               {"traceability", {{"run_uuid", run_uuid}, {"station_id", "ST-07"}}}})
             .dump();
  // S2 finished (its complete report written) before the daemon died.
  const fs::path kept_dir = sweepbench::testing::write_units_run(
      dir_ / "scratch", id, {{"P2", "S2", "IMU-S", "pass", 57.0}});
  fs::create_directories(run / "units" / "S2");
  fs::copy_file(kept_dir / "units" / "S2" / "report.json", run / "units" / "S2" / "report.json");
  const std::string kept = file_text(run / "units" / "S2" / "report.json");

  d::write_short_report(run.string(), id, "interrupted", "the daemon stopped during the run");

  EXPECT_EQ(file_text(run / "units" / "S2" / "report.json"), kept) << "not overwritten";
  const std::regex v4("[0-9a-f]{8}-[0-9a-f]{4}-4[0-9a-f]{3}-[89ab][0-9a-f]{3}-[0-9a-f]{12}");
  std::set<std::string> uuids;
  for (const auto& [serial, position] : {std::pair{"S1", "P1"}, {"S3", "P3"}}) {
    const Json u = read_json(run / "units" / serial / "report.json");
    EXPECT_EQ(u["run_id"], id + "/" + serial);
    EXPECT_EQ(u["state"], "interrupted");
    EXPECT_EQ(u["verdict"], "error");
    EXPECT_EQ(u["reason"], "the daemon stopped during the run");
    EXPECT_EQ(u["unit"],
              Json({{"serial_number", serial}, {"part_number", "IMU-S"}, {"position", position}}));
    EXPECT_EQ(u["sweep"],
              Json({{"run_id", id}, {"run_uuid", run_uuid}, {"position", position}, {"units", 3}}));
    EXPECT_EQ(u["traceability"]["station_id"], "ST-07");
    const std::string uuid = u["traceability"]["run_uuid"];
    EXPECT_TRUE(std::regex_match(uuid, v4)) << uuid;
    EXPECT_NE(uuid, run_uuid);
    uuids.insert(uuid);
    EXPECT_EQ(u["steps"], Json::array());
  }
  EXPECT_EQ(uuids.size(), 2u);
  const Json top = read_json(run / "report.json");
  EXPECT_FALSE(top.contains("unit"));
  EXPECT_EQ(top["verdict"], "error");
  EXPECT_EQ(top["traceability"]["run_uuid"], run_uuid);
  ASSERT_EQ(top["units"].size(), 3u);
  EXPECT_EQ(top["units"][0], Json({{"position", "P1"},
                                   {"serial_number", "S1"},
                                   {"part_number", "IMU-S"},
                                   {"state", "interrupted"},
                                   {"reason", "the daemon stopped during the run"},
                                   {"verdict", "error"},
                                   {"report", "units/S1/report.json"}}));
  EXPECT_EQ(top["units"][1]["verdict"], "pass") << "the kept report's";
  EXPECT_EQ(top["units"][2]["report"], "units/S3/report.json");

  // Indexed: one row per unit, the short ones with verdict error and the test from test.json.
  EXPECT_EQ(r::ResultsService::index_runs_left(bench_with_sink(), runs_.string()), 3);
  const auto rows = index().runs({});
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[0].serial_number, "S1");
  EXPECT_EQ(rows[0].verdict, "error");
  EXPECT_EQ(rows[0].state, "interrupted");
  EXPECT_EQ(rows[0].position, "P1");
  EXPECT_EQ(rows[0].test_name, "four-up");
  EXPECT_EQ(rows[0].limits, Json({{"min_bandwidth_hz", 50.0}}));
  EXPECT_EQ(rows[0].started_utc, "2026-12-12T08:00:00Z");
  EXPECT_EQ(rows[1].verdict, "pass");
  EXPECT_EQ(rows[2].verdict, "error");
  std::set<std::string> queued;
  for (const auto& e : index().pending()) queued.insert(e.run_uuid);
  EXPECT_EQ(queued.size(), 3u);
  EXPECT_FALSE(queued.count(run_uuid)) << "each unit under its own UUID";
}

TEST_F(UnitsTest, AOneUnitShortReportIsUnchanged) {
  const std::string id = "20261212T090000Z-A1";
  const fs::path run = runs_ / id;
  fs::create_directories(run);
  std::ofstream(run / "test.json")
      << Json({{"name", "one"}, {"unit", {{"serial_number", "A1"}, {"part_number", "P"}}}}).dump();
  d::write_short_report(run.string(), id, "fault", "boom");
  const Json top = read_json(run / "report.json");
  EXPECT_FALSE(top.contains("units"));
  EXPECT_FALSE(fs::exists(run / "units"));
  EXPECT_EQ(top["verdict"], "error");
  const auto rec = r::read_run_results(run.string());
  ASSERT_EQ(rec.records.size(), 1u);
  EXPECT_EQ(rec.records[0].run_id, id);
  EXPECT_EQ(rec.records[0].serial_number, "A1");
  EXPECT_EQ(rec.records[0].position, "");
}

TEST_F(UnitsTest, PositionTravelsThroughTheOutboxPayloadStrictly) {
  const fs::path run = sweepbench::testing::write_units_run(runs_, kRun, four_units());
  const auto read = r::read_run_results(run.string());
  ASSERT_EQ(read.records.size(), 4u);
  Json payload = r::to_json(read.records[2]);
  EXPECT_EQ(payload["position"], "P3");
  EXPECT_EQ(r::run_record_from_json(payload, "payload").position, "P3");
  payload.erase("position");  // an entry queued by an older daemon
  EXPECT_EQ(r::run_record_from_json(payload, "payload").position, "");
  payload["position"] = 3;
  try {
    r::run_record_from_json(payload, "outbox entry of run X");
    ADD_FAILURE() << "a number read as a position";
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "outbox entry of run X: position: not a string");
  }
}

// The version 1 schema as sweepbench 0.1.0 created it (daemon/results/history_index.cpp before
// the position column).
constexpr const char* kSchemaV1 = R"sql(
CREATE TABLE runs(
  run_id TEXT PRIMARY KEY, run_uuid TEXT, run_dir TEXT NOT NULL, bench TEXT, station_id TEXT,
  fixture_id TEXT, serial_number TEXT NOT NULL, part_number TEXT, test_name TEXT,
  bench_config_hash TEXT, test_config_hash TEXT, started_utc TEXT, ended_utc TEXT, wall_s REAL,
  state TEXT, verdict TEXT, reason TEXT, software_version TEXT, build_id TEXT,
  limits_json TEXT NOT NULL);
CREATE INDEX runs_by_serial ON runs(serial_number, started_utc);
CREATE INDEX runs_by_part ON runs(part_number, started_utc);
CREATE TABLE steps(
  run_id TEXT NOT NULL REFERENCES runs(run_id) ON DELETE CASCADE, step INTEGER NOT NULL,
  axis TEXT, sign INTEGER, verdict TEXT, analysed INTEGER, bandwidth_hz REAL,
  phase_at_bandwidth_deg REAL, low_frequency_gain_db REAL, min_margin REAL,
  PRIMARY KEY(run_id, step));
CREATE TABLE limits(
  run_id TEXT NOT NULL, step INTEGER NOT NULL, ordinal INTEGER NOT NULL, limit_name TEXT NOT NULL,
  outcome TEXT, measured REAL, bound REAL, margin REAL, sigma REAL,
  PRIMARY KEY(run_id, step, ordinal),
  FOREIGN KEY(run_id, step) REFERENCES steps(run_id, step) ON DELETE CASCADE);
CREATE TABLE outbox(
  run_uuid TEXT PRIMARY KEY, run_id TEXT NOT NULL, queued_utc TEXT NOT NULL, payload TEXT NOT NULL,
  attempts INTEGER NOT NULL DEFAULT 0, last_attempt_utc TEXT, next_attempt_utc TEXT,
  last_error TEXT);
CREATE TABLE sink_status(
  id INTEGER PRIMARY KEY CHECK (id = 1), last_attempt_utc TEXT, last_success_utc TEXT,
  last_error TEXT, delivered INTEGER NOT NULL DEFAULT 0);
INSERT INTO sink_status(id) VALUES (1);
INSERT INTO runs VALUES ('20261201T080000Z-OLD', 'a5f0c2de-2b1e-4c3d-8e9f-000000000001',
  '/old/run', 'b', 'ST-01', NULL, 'OLD', 'IMU-A', 'known-test', NULL, NULL,
  '2026-12-01T08:00:00Z', NULL, 6.5, 'done', 'pass', '', '0.1.0', 'x', '{}');
INSERT INTO steps VALUES ('20261201T080000Z-OLD', 1, 'x', 1, 'pass', 1, 55.0, -50.0, -0.01, 5.0);
INSERT INTO outbox(run_uuid, run_id, queued_utc, payload) VALUES
  ('a5f0c2de-2b1e-4c3d-8e9f-000000000001', '20261201T080000Z-OLD', '2026-12-01T08:00:07Z', '{}');
PRAGMA user_version=1;
)sql";

TEST_F(UnitsTest, AVersion1IndexIsReadAsItIsAndMigratedInPlace) {
  const std::string file = r::HistoryIndex::file_in(dir_.string());
  {
    r::SqliteDb db(file, r::SqliteDb::Mode::read_write);
    db.exec(kSchemaV1, "a version 1 index");
  }
  {  // The CLI (read-only) before the daemon has opened it: read as it is, no positions.
    auto idx = index();
    const auto rows = idx.runs({});
    ASSERT_EQ(rows.size(), 1u);
    EXPECT_EQ(rows[0].position, "");
    r::HistoryFilter f;
    f.position = "P1";
    EXPECT_TRUE(idx.runs(f).empty());
    EXPECT_EQ(idx.db().user_version(), 1);
  }
  const auto [rc, out] = cli("history --json " + data_dir_arg());
  ASSERT_EQ(rc, 0) << cli_stderr();
  EXPECT_TRUE(Json::parse(out)["runs"][0]["position"].is_null());

  // The daemon: the run of four units recorded into the migrated file.
  const fs::path run = sweepbench::testing::write_units_run(runs_, kRun, four_units());
  {  // (its sender's thread and run_ended both open the version 1 file read-write at once)
    r::ResultsService service(bench_with_sink());
    service.run_ended(run.string(), runs_.string());
  }
  auto idx = index();
  EXPECT_EQ(idx.db().user_version(), 2);
  const auto rows = idx.runs({});
  ASSERT_EQ(rows.size(), 5u);
  EXPECT_EQ(rows[0].run_id, "20261201T080000Z-OLD") << "the old row kept";
  EXPECT_EQ(rows[0].position, "");
  ASSERT_EQ(rows[0].steps.size(), 1u);
  EXPECT_EQ(*rows[0].steps[0].bandwidth_hz, 55.0);
  EXPECT_EQ(rows[2].position, "P2");
  EXPECT_EQ(idx.pending().size(), 5u) << "the old entry kept, four new";
  {
    r::SqliteDb db(file, r::SqliteDb::Mode::read_only);
    r::SqliteStatement s(db,
                         "SELECT count(*) FROM pragma_table_info('runs') WHERE name = 'position'",
                         "look for the column");
    ASSERT_TRUE(s.step());
    EXPECT_EQ(s.integer(0), 1);
  }
  // Opened read-write again: nothing to do, nothing lost.
  r::HistoryIndex again(file, r::SqliteDb::Mode::read_write);
  EXPECT_EQ(again.runs({}).size(), 5u);
}

}  // namespace
