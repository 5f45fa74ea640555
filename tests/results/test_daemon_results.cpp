// sweepbenchd's results end to end: benchsim, the daemon as a process with results.postgres in
// its bench config, a real PostgreSQL server (tests/support/pg_server.h), the CLI. A run's
// history row is there when `run --wait` returns; with the server down the run does not wait,
// its result waits in the outbox (shown with the error); the daemon killed with -9 and started
// again after the server is back delivers it, once. A run cut by kill -9 is marked interrupted
// at the next start-up and is in the history (and on its way to the fleet database) as soon as
// that daemon is up, before any new run.
#include <gtest/gtest.h>

#include <functional>

#include "tests/results/daemon_fleet_fixture.h"

namespace {

namespace fs = std::filesystem;
namespace r = sweepbench::daemon::results;
using namespace sweepbench::testing::daemon_e2e;
using sweepbench::testing::PgTestServer;
using namespace std::chrono_literals;

class DaemonResultsTest : public DaemonFleetTest {
 protected:
  Json outbox_json() {
    const Cmd c = results_cli("outbox --json");
    return c.code == 0 ? Json::parse(c.out) : Json();
  }
  int fleet_rows() {
    r::PgConnection db(server_->conninfo());
    return std::stoi(*db.exec("SELECT count(*) FROM sweepbench.runs", {}, "count").rows[0][0]);
  }
};

TEST_F(DaemonResultsTest, KilledWithARunInItsOutboxTheRunArrivesOnceAfterARestart) {
  server_->stop();
  const Cmd run = cli("run " + write_test(shipped_test()) + " --wait");
  ASSERT_NE(run.code, 2) << run.out << run.err << slurp(dir_.path() / "daemon.log");
  // The history row is there when run --wait returns.
  const Cmd history = results_cli("history --json");
  ASSERT_EQ(history.code, 0) << history.err;
  const Json h = Json::parse(history.out);
  ASSERT_EQ(h["runs"].size(), 1u);
  const Json report = Json::parse(
      std::ifstream(fs::path(h["runs"][0]["run_dir"].get<std::string>()) / "report.json"));
  EXPECT_EQ(h["runs"][0]["run_uuid"], report["traceability"]["run_uuid"]);
  EXPECT_EQ(h["runs"][0]["station_id"], "ST-E2E");
  EXPECT_EQ(h["runs"][0]["verdict"], report["verdict"]);
  // The server is down: the result waits, with the reason.
  ASSERT_TRUE(eventually([&] {
    const Json o = outbox_json();
    return o.is_object() && o["pending"].size() == 1 && o["pending"][0]["attempts"] >= 1;
  }));
  EXPECT_NE(outbox_json()["pending"][0]["last_error"].get<std::string>().find("cannot connect"),
            std::string::npos);

  stop_daemon(SIGKILL);
  server_->start();
  start_daemon();
  ASSERT_TRUE(eventually([&] {
    const Json o = outbox_json();
    return o.is_object() && o["pending"].empty();
  })) << outbox_json().dump()
      << slurp(dir_.path() / "daemon.log");
  EXPECT_EQ(fleet_rows(), 1);

  // The next run goes straight through.
  const Cmd second = cli("run " + write_test(shipped_test()) + " --wait");
  ASSERT_NE(second.code, 2) << second.out << second.err;
  ASSERT_TRUE(eventually([&] { return fleet_rows() == 2; }));
  EXPECT_TRUE(outbox_json()["pending"].empty());
  r::PgConnection db(server_->conninfo());
  EXPECT_EQ(*db.exec("SELECT count(DISTINCT run_uuid) FROM sweepbench.runs WHERE station_id = "
                     "'ST-E2E'",
                     {}, "count")
                 .rows[0][0],
            "2");
}

// The daemon killed with -9 during a sweep: the next daemon marks the run interrupted and
// indexes it at start-up (daemon/service/sweepbenchd_main.cpp, settle_runs_left), in one
// transaction with its outbox entry, so the history shows it as soon as the daemon is up and the
// fleet database gets it without waiting for another run.
TEST_F(DaemonResultsTest, ARunCutByKill9IsInTheHistoryAndDeliveredRightAfterTheRestart) {
  const Cmd started = cli("run " + write_test(shipped_test()) + " --json");
  ASSERT_EQ(started.code, 0) << started.err;
  const std::string run_id = Json::parse(started.out)["run_id"];
  ASSERT_TRUE(wait_status([](const Json& s) { return s["state"] == "sweeping"; }, 15000));
  EXPECT_EQ(stop_daemon(SIGKILL), -1);
  ASSERT_FALSE(fs::exists(runs() / run_id / "report.json"));
  {
    const Cmd before = results_cli("history --json");
    ASSERT_EQ(before.code, 0) << before.err;
    EXPECT_TRUE(Json::parse(before.out)["runs"].empty()) << before.out;
  }

  start_daemon();  // returns at READY=1: no run has been started since
  const Cmd history = results_cli("history --json");
  ASSERT_EQ(history.code, 0) << history.err;
  const Json h = Json::parse(history.out);
  ASSERT_EQ(h["runs"].size(), 1u) << h.dump() << slurp(dir_.path() / "daemon.log");
  EXPECT_EQ(h["runs"][0]["run_id"], run_id);
  EXPECT_EQ(h["runs"][0]["state"], "interrupted");
  EXPECT_EQ(h["runs"][0]["serial_number"], shipped_test()["unit"]["serial_number"]);
  const Json config = Json::parse(std::ifstream(runs() / run_id / "config.json"));
  const std::string uuid = config["run_uuid"];
  EXPECT_EQ(h["runs"][0]["run_uuid"], uuid);
  EXPECT_EQ(status()["state"], "idle");

  // Queued with the history row and delivered by the new daemon's sender, once.
  const auto fleet_states = [&] {
    r::PgConnection db(server_->conninfo());
    const auto rows =
        db.exec("SELECT state FROM sweepbench.runs WHERE run_uuid = $1::uuid", {uuid}, "the run");
    std::vector<std::string> states;
    for (const auto& row : rows.rows) states.push_back(row[0].value_or("null"));
    return states;
  };
  ASSERT_TRUE(eventually([&] { return fleet_states().size() == 1; }))
      << outbox_json().dump() << slurp(dir_.path() / "daemon.log");
  EXPECT_EQ(fleet_states(), std::vector<std::string>{"interrupted"});
  ASSERT_TRUE(eventually([&] { return outbox_json()["pending"].empty(); }));
  EXPECT_EQ(fleet_rows(), 1);
  EXPECT_EQ(status()["state"], "idle") << "no run was needed for it";
}

}  // namespace
