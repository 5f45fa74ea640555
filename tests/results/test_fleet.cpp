// The fleet database (daemon/results/pg_sink.h) and the bench's outbox and its sender
// (daemon/results/outbox_sender.h) against real PostgreSQL servers started here
// (tests/support/pg_server.h: initdb in a temporary directory, pg_ctl on a free loopback port,
// stopped at the end). Never a mock. The benches here are the daemon's ResultsService and
// OutboxSender in this process (or results_sender_probe, to kill -9) over known run
// directories, so outages last about a second (the backoff configured at 0.1 s doubling to
// 0.5 s); three sweepbenchd processes at once and the minute-long outage are in
// test_fleet_daemons.cpp. Waits poll with a generous deadline that only a broken feature reaches.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <fstream>
#include <functional>
#include <thread>

#include "daemon/results/history_index.h"
#include "daemon/results/outbox_sender.h"
#include "daemon/results/pg_sink.h"
#include "daemon/results/results_service.h"
#include "tests/results/results_fixtures.h"
#include "tests/support/pg_server.h"

namespace {

namespace fs = std::filesystem;
namespace d = sweepbench::daemon;
namespace r = sweepbench::daemon::results;
using Json = nlohmann::json;
using sweepbench::testing::KnownRun;
using sweepbench::testing::PgTestServer;
using namespace std::chrono_literals;

// Polls `done` every 50 ms; false after `limit` (a broken feature, not a slow machine).
bool eventually(const std::function<bool()>& done, std::chrono::seconds limit = 60s) {
  const auto end = std::chrono::steady_clock::now() + limit;
  while (std::chrono::steady_clock::now() < end) {
    if (done()) return true;
    std::this_thread::sleep_for(50ms);
  }
  return done();
}

std::string bin(const std::string& name) {
  return std::string(SWEEPBENCH_BINARY_DIR) + "/" + name;
}

std::pair<int, std::string> cli(const std::string& args) {
  return sweepbench::testing::run_sweepbench(args, "/tmp/sweepbench-fleet-cli.err");
}

std::vector<KnownRun> three_runs(const std::string& tag) {
  return {{"20261210T080000Z-" + tag + "1", tag + "1", "IMU-F", "pass", 55.0},
          {"20261210T090000Z-" + tag + "2", tag + "2", "IMU-F", "fail", 45.0},
          {"20261210T100000Z-" + tag + "3", tag + "3", "IMU-F", "pass", 61.0}};
}

class FleetTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (const std::string why = PgTestServer::unavailable(); !why.empty())
      GTEST_SKIP() << "skipped: " << why;
    dir_ = sweepbench::testing::temp_dir(
        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    server_ = std::make_unique<PgTestServer>();
  }
  void TearDown() override {
    server_.reset();
    if (!dir_.empty()) fs::remove_all(dir_);
  }

  void migrate() {
    r::PgConnection db(server_->conninfo());
    r::migrate(db);
  }
  // {rows, distinct run UUIDs} in the fleet database.
  std::pair<int, int> fleet_runs() {
    r::PgConnection db(server_->conninfo());
    const auto rows =
        db.exec("SELECT count(*), count(DISTINCT run_uuid) FROM sweepbench.runs", {}, "count");
    return {std::stoi(*rows.rows[0][0]), std::stoi(*rows.rows[0][1])};
  }
  std::vector<r::OutboxEntry> outbox(const fs::path& data_dir) {
    r::HistoryIndex index(r::HistoryIndex::file_in(data_dir.string()),
                          r::SqliteDb::Mode::read_only);
    return index.pending();
  }
  d::BenchConfig bench(const fs::path& data_dir, const std::string& conninfo_file) {
    d::BenchConfig b;
    b.name = "fleet-test";
    b.data_dir = data_dir.string();
    d::PostgresSinkConfig pg;
    pg.conninfo_file = conninfo_file;
    pg.retry_initial_s = 0.1;
    pg.retry_max_s = 0.5;
    b.results.postgres = pg;
    return b;
  }
  fs::path conninfo_file(const std::string& conninfo, const std::string& name = "fleet.conninfo") {
    const fs::path f = dir_ / name;
    std::ofstream(f) << "# the fleet database\n" << conninfo << "\n";
    return f;
  }

  fs::path dir_;
  std::unique_ptr<PgTestServer> server_;
};

TEST_F(FleetTest, MigrationsAreVersionedAndIdempotent) {
  r::PgConnection db(server_->conninfo());
  EXPECT_EQ(r::fleet_schema_version(db), 0);
  EXPECT_THROW(r::check_fleet_schema(db), r::PgError);
  EXPECT_EQ(r::migrate(db), (std::pair<int, int>{0, r::kFleetSchemaVersion}));
  EXPECT_EQ(r::migrate(db), (std::pair<int, int>{r::kFleetSchemaVersion, r::kFleetSchemaVersion}));
  EXPECT_NO_THROW(r::check_fleet_schema(db));
  const auto [rc, out] = cli("db migrate --postgres '" + server_->conninfo() + "'");
  EXPECT_EQ(rc, 0);
  EXPECT_NE(out.find("nothing to do"), std::string::npos) << out;
}

// Migration 2 (runs.position) on a database at version 1 (made by undoing it): its runs are kept,
// their position NULL; a several-unit run then arrives as one row per unit with its position.
TEST_F(FleetTest, AVersion1DatabaseIsMigratedTo2AndUnitsArriveOneRowEach) {
  migrate();
  {
    r::PgConnection db(server_->conninfo());
    db.exec("ALTER TABLE sweepbench.runs DROP COLUMN position", "undo migration 2");
    db.exec("DELETE FROM sweepbench.schema_version WHERE version = 2", "back to version 1");
    db.exec(
        "INSERT INTO sweepbench.runs(run_uuid, run_id, serial_number) VALUES "
        "('a5f0c2de-2b1e-4c3d-8e9f-000000000001', '20261201T080000Z-OLD', 'OLD')",
        "a version 1 run");
    EXPECT_EQ(r::fleet_schema_version(db), 1);
    EXPECT_THROW(r::check_fleet_schema(db), r::PgError) << "older than the software's";
  }
  const auto [mc, mout] = cli("db migrate --postgres '" + server_->conninfo() + "'");
  EXPECT_EQ(mc, 0);
  EXPECT_NE(mout.find("migrated from version 1 to 2"), std::string::npos) << mout;
  const fs::path run = sweepbench::testing::write_units_run(
      dir_ / "runs", "20261210T080000Z-M1",
      {{"P1", "M1", "IMU-M", "pass", 60.0}, {"P2", "M2", "IMU-M", "fail", 44.0}});
  {
    r::ResultsService service(bench(dir_, conninfo_file(server_->conninfo()).string()));
    service.run_ended(run.string(), (dir_ / "runs").string());
    ASSERT_TRUE(eventually([&] { return outbox(dir_).empty(); }));
  }
  r::PgConnection db(server_->conninfo());
  const auto rows = db.exec(
      "SELECT run_id, serial_number, position, run_uuid::text, verdict FROM sweepbench.runs "
      "ORDER BY run_id",
      {}, "runs");
  ASSERT_EQ(rows.rows.size(), 3u);
  EXPECT_EQ(rows.rows[0][0], "20261201T080000Z-OLD");
  EXPECT_FALSE(rows.rows[0][2]) << "position NULL";
  EXPECT_EQ(rows.rows[1][0], "20261210T080000Z-M1/M1");
  EXPECT_EQ(rows.rows[1][2], "P1");
  EXPECT_EQ(rows.rows[1][3], sweepbench::testing::uuid_for("20261210T080000Z-M1/M1"));
  EXPECT_EQ(rows.rows[2][1], "M2");
  EXPECT_EQ(rows.rows[2][2], "P2");
  EXPECT_EQ(rows.rows[2][4], "fail");
  const auto [sc, sout] = cli("stats --part IMU-M --json --postgres '" + server_->conninfo() + "'");
  ASSERT_EQ(sc, 0);
  const Json st = Json::parse(sout);
  EXPECT_EQ(st["runs"], 2);
  EXPECT_EQ(st["units"], 2);
  EXPECT_NEAR(st["yield"].get<double>(), 0.5, 1e-12);
}

TEST_F(FleetTest, ASecondDeliveryOfARunChangesNothing) {
  migrate();
  const auto run_dir = sweepbench::testing::write_known_run(dir_ / "runs", three_runs("D")[0]);
  const r::RunRecord run = r::read_run_record(run_dir.string());
  r::PgConnection db(server_->conninfo());
  // What the outbox carries: the record through its JSON and back.
  const r::RunRecord sent = r::run_record_from_json(r::to_json(run), "payload");
  EXPECT_TRUE(r::deliver(db, sent));
  EXPECT_FALSE(r::deliver(db, sent));
  EXPECT_EQ(fleet_runs(), (std::pair<int, int>{1, 1}));
  const auto steps = db.exec(
      "SELECT count(*), max(array_length(f_hz, 1)), max(bandwidth_hz), "
      "(SELECT count(*) FROM sweepbench.limits) FROM sweepbench.steps",
      {}, "steps");
  EXPECT_EQ(steps.rows[0][0], "1");
  EXPECT_EQ(steps.rows[0][1], "3") << "the Bode points as arrays";
  EXPECT_EQ(std::stod(*steps.rows[0][2]), 55.0);
  EXPECT_EQ(steps.rows[0][3], "1");
}

TEST_F(FleetTest, FleetStatsOfTheKnownSetAreTheBenchsOwn) {
  migrate();
  const fs::path info = conninfo_file(server_->conninfo());
  std::vector<KnownRun> set = {{"20261201T080000Z-U1", "U1", "IMU-A", "fail", 48.0},
                               {"20261201T090000Z-U2", "U2", "IMU-A", "pass", 60.0},
                               {"20261201T100000Z-U3", "U3", "IMU-A", "error", std::nullopt, false},
                               {"20261202T080000Z-U1", "U1", "IMU-A", "pass", 52.0},
                               {"20261202T090000Z-U3", "U3", "IMU-A", "pass", 58.0},
                               {"20261202T100000Z-U4", "U4", "IMU-A", "fail", 66.0},
                               {"20261203T080000Z-U5", "U5", "IMU-A", "pass", std::nullopt}};
  {
    r::ResultsService service(bench(dir_, info.string()));
    for (const auto& k : set)
      service.run_ended(sweepbench::testing::write_known_run(dir_ / "runs", k).string(),
                        (dir_ / "runs").string());
    ASSERT_TRUE(eventually([&] { return outbox(dir_).empty(); }));
  }
  const auto [lc, local] = cli("stats --part IMU-A --json --data-dir " + dir_.string());
  const auto [fc, fleet] =
      cli("stats --part IMU-A --json --postgres '" + server_->conninfo() + "'");
  ASSERT_EQ(lc, 0);
  ASSERT_EQ(fc, 0);
  Json l = Json::parse(local), f = Json::parse(fleet);
  EXPECT_NEAR(f["cpk"].get<double>(), 6.8 / (3 * std::sqrt(49.2)), 1e-12);
  EXPECT_NEAR(f["first_pass_yield"].get<double>(), 0.4, 1e-12);
  l.erase("source");
  f.erase("source");
  EXPECT_EQ(l, f);
}

TEST_F(FleetTest, ServerDownMeanwhileTheRunsWaitQueuedAndArriveOnce) {
  migrate();
  const fs::path info = conninfo_file(server_->conninfo());
  server_->stop();
  r::ResultsService service(bench(dir_, info.string()));
  for (const auto& k : three_runs("O"))
    service.run_ended(sweepbench::testing::write_known_run(dir_ / "runs", k).string(),
                      (dir_ / "runs").string());
  ASSERT_TRUE(eventually([&] {
    const auto p = outbox(dir_);
    return p.size() == 3 && p[0].attempts >= 2;
  }));
  const auto [rc, out] = cli("outbox --json --data-dir " + dir_.string());
  ASSERT_EQ(rc, 0);
  const Json o = Json::parse(out);
  ASSERT_EQ(o["pending"].size(), 3u);
  EXPECT_NE(o["pending"][0]["last_error"].get<std::string>().find("cannot connect"),
            std::string::npos)
      << o.dump();
  EXPECT_NE(o["sink"]["last_error"].get<std::string>().find("cannot connect"), std::string::npos);
  server_->start();
  ASSERT_TRUE(eventually([&] { return outbox(dir_).empty(); }));
  EXPECT_EQ(fleet_runs(), (std::pair<int, int>{3, 3}));
}

TEST_F(FleetTest, KilledWithResultsInItsOutboxTheyArriveOnceAfterARestart) {
  migrate();
  const fs::path info = conninfo_file(server_->conninfo());
  server_->stop();
  std::string runs;
  for (const auto& k : three_runs("K"))
    runs += " " + sweepbench::testing::write_known_run(dir_ / "runs", k).string();
  const auto spawn = [&](const std::string& args) {
    // Built before fork: the child of a threaded process only calls exec.
    const std::string command =
        "exec " + bin("tests/results_sender_probe") + " " + args + " >/dev/null 2>&1";
    const pid_t pid = ::fork();
    if (pid == 0) {
      ::execl("/bin/sh", "sh", "-c", command.c_str(), nullptr);
      ::_exit(127);
    }
    return pid;
  };
  const pid_t first = spawn(dir_.string() + " " + info.string() + runs);
  ASSERT_TRUE(eventually([&] {
    try {  // the probe may be creating the file and its schema right now
      const auto p = outbox(dir_);
      return p.size() == 3 && p[0].attempts >= 1;
    } catch (const std::runtime_error&) {
      return false;
    }
  }));
  ::kill(first, SIGKILL);
  int status = 0;
  ::waitpid(first, &status, 0);
  EXPECT_TRUE(WIFSIGNALED(status));
  EXPECT_EQ(outbox(dir_).size(), 3u) << "the outbox survives kill -9";
  server_->start();
  const pid_t second = spawn(dir_.string() + " " + info.string());  // a restart: no new runs
  const bool arrived = eventually([&] { return outbox(dir_).empty(); });
  ::kill(second, SIGKILL);
  ::waitpid(second, &status, 0);
  ASSERT_TRUE(arrived);
  EXPECT_EQ(fleet_runs(), (std::pair<int, int>{3, 3}));
}

TEST_F(FleetTest, ABadPasswordIsShownInTheOutboxAndNothingIsLost) {
  migrate();
  const fs::path info = conninfo_file(server_->conninfo("wrong-password"));
  r::ResultsService service(bench(dir_, info.string()));
  for (const auto& k : three_runs("P"))
    service.run_ended(sweepbench::testing::write_known_run(dir_ / "runs", k).string(),
                      (dir_ / "runs").string());
  ASSERT_TRUE(eventually([&] {
    const auto p = outbox(dir_);
    return p.size() == 3 && p[2].attempts >= 2;
  }));
  const auto [rc, out] = cli("outbox --data-dir " + dir_.string());
  EXPECT_EQ(rc, 0);
  EXPECT_NE(out.find("3 run(s) pending"), std::string::npos) << out;
  EXPECT_NE(out.find("password authentication failed"), std::string::npos) << out;
  EXPECT_EQ(fleet_runs(), (std::pair<int, int>{0, 0}));
  // The password fixed in the file (read at each connection): everything arrives.
  conninfo_file(server_->conninfo());
  ASSERT_TRUE(eventually([&] { return outbox(dir_).empty(); }));
  EXPECT_EQ(fleet_runs(), (std::pair<int, int>{3, 3}));
}

TEST_F(FleetTest, ASchemaTooNewIsShownInTheOutboxAndNothingIsLost) {
  migrate();
  {
    r::PgConnection db(server_->conninfo());
    db.exec("INSERT INTO sweepbench.schema_version(version) VALUES (99)", "a newer schema");
  }
  const fs::path info = conninfo_file(server_->conninfo());
  r::ResultsService service(bench(dir_, info.string()));
  for (const auto& k : three_runs("S"))
    service.run_ended(sweepbench::testing::write_known_run(dir_ / "runs", k).string(),
                      (dir_ / "runs").string());
  ASSERT_TRUE(eventually([&] {
    const auto p = outbox(dir_);
    return p.size() == 3 && p[0].attempts >= 2;
  }));
  const auto [rc, out] = cli("outbox --json --data-dir " + dir_.string());
  const Json o = Json::parse(out);
  EXPECT_NE(o["pending"][0]["last_error"].get<std::string>().find(
                "schema version 99 is newer than this software's " +
                std::to_string(r::kFleetSchemaVersion)),
            std::string::npos)
      << o.dump();
  const auto [mc, mout] = cli("db migrate --postgres '" + server_->conninfo() + "'");
  EXPECT_EQ(mc, 2) << "a bench does not migrate a newer database down";
  EXPECT_EQ(fleet_runs(), (std::pair<int, int>{0, 0}));
  {
    r::PgConnection db(server_->conninfo());
    db.exec("DELETE FROM sweepbench.schema_version WHERE version = 99", "back to ours");
  }
  ASSERT_TRUE(eventually([&] { return outbox(dir_).empty(); }));
  EXPECT_EQ(fleet_runs(), (std::pair<int, int>{3, 3}));
}

}  // namespace
