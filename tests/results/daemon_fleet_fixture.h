// The daemon fixture (tests/support/daemon_fixture.h) with a fleet database of its own: a real
// PostgreSQL server (tests/support/pg_server.h, migrated), the bench config's results.postgres
// pointed at it (fast retries), and the results commands run against the daemon's data
// directory. Shared by the daemon's results tests (test_daemon_results.cpp,
// test_daemon_units_results.cpp).
#pragma once

#include <chrono>
#include <functional>
#include <thread>

#include "daemon/results/pg_sink.h"
#include "tests/support/daemon_fixture.h"
#include "tests/support/pg_server.h"

namespace sweepbench::testing::daemon_e2e {

// Polls `done` every 100 ms; false after `limit` (a broken feature, not a slow machine).
inline bool eventually(const std::function<bool()>& done,
                       std::chrono::seconds limit = std::chrono::seconds(60)) {
  const auto end = std::chrono::steady_clock::now() + limit;
  while (std::chrono::steady_clock::now() < end) {
    if (done()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  return done();
}

class DaemonFleetTest : public DaemonTest {
 protected:
  virtual const char* station_id() const { return "ST-E2E"; }
  void SetUp() override {
    if (const std::string why = PgTestServer::unavailable(); !why.empty())
      GTEST_SKIP() << "skipped: " << why;
    server_ = std::make_unique<PgTestServer>();
    daemon::results::PgConnection db(server_->conninfo());
    daemon::results::migrate(db);
    DaemonTest::SetUp();
  }
  void TearDown() override {
    if (!server_) return;
    DaemonTest::TearDown();
    server_.reset();
  }
  void adjust_bench(Json& bench) const override {
    const fs::path info = dir_.path() / "fleet.conninfo";
    std::ofstream(info) << server_->conninfo() << "\n";
    bench["station_id"] = station_id();
    bench["results"] = {
        {"postgres",
         {{"conninfo_file", info.string()}, {"retry_initial_s", 0.2}, {"retry_max_s", 0.5}}}};
  }
  std::string data_arg() const { return "--data-dir " + (dir_.path() / "data").string(); }
  // The results commands read the data directory, not the socket (the fixture's cli() adds one).
  Cmd results_cli(const std::string& args) {
    const auto out = dir_.path() / "results.out", err = dir_.path() / "results.err";
    const std::string cmd = "timeout 60 " + kBin + "sweepbench " + args + " " + data_arg() + " > " +
                            out.string() + " 2> " + err.string();
    const int rc = std::system(cmd.c_str());
    return {WIFEXITED(rc) ? WEXITSTATUS(rc) : -1, slurp(out), slurp(err)};
  }

  std::unique_ptr<PgTestServer> server_;
};

}  // namespace sweepbench::testing::daemon_e2e
