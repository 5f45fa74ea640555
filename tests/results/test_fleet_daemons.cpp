// Several benches into one fleet database, as processes: each bench is its own benchsim (live,
// tests/sim/benchsim_process.h) and its own sweepbenchd with results.postgres in its bench
// config, all delivering to one real PostgreSQL server (tests/support/pg_server.h). Runs go at
// the same time on every bench; what arrives is counted by run UUID in the server against the
// UUIDs in each bench's `sweepbench history --json`. The outage is the minute, with the
// benches running runs through it. Runs use the shipped short test cut to a 2 s sweep.
#include <gtest/gtest.h>

#include <ctime>
#include <functional>
#include <future>
#include <map>
#include <set>

#include "daemon/results/pg_sink.h"
#include "tests/support/daemon_fixture.h"
#include "tests/support/pg_server.h"

namespace {

namespace fs = std::filesystem;
namespace r = sweepbench::daemon::results;
using namespace sweepbench::testing::daemon_e2e;
using sweepbench::testing::PgTestServer;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

bool eventually(const std::function<bool()>& done, std::chrono::seconds limit = 60s) {
  const auto end = Clock::now() + limit;
  while (Clock::now() < end) {
    if (done()) return true;
    std::this_thread::sleep_for(100ms);
  }
  return done();
}

// The shipped short test (config/tests/sim-short-x.json) with a 2 s sweep and no rest: about 4 s
// a run. The verdict does not matter here, only that the run ends and is delivered.
Json quick_test() {
  Json t = shipped_test();
  t["sweep"]["duration_s"] = 2;
  t["sweep"]["preroll_s"] = 0.5;
  t["sweep"]["postroll_s"] = 0.3;
  t["sweep"].erase("rest_s");
  t["analysis"]["points"] = 60;
  return t;
}

// "2026-12-17T18:00:05Z" -> seconds since the epoch.
long utc_seconds(const std::string& text) {
  std::tm tm{};
  strptime(text.c_str(), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return static_cast<long>(timegm(&tm));
}

// One bench: benchsim and sweepbenchd in a scratch directory of their own (the e2e fixture's
// set-up, tests/support/daemon_fixture.h, for one of several).
class BenchProcesses {
 public:
  BenchProcesses(const std::string& station_id, const std::string& conninfo, const Json& postgres) {
    bench_ = std::make_unique<LiveBenchsim>(scenario().dump(), dir_);
    const std::string src = SWEEPBENCH_SOURCE_DIR;
    Json b = Json::parse(std::ifstream(src + "/config/benches/sim-serial.json"));
    b["name"] = "fleet-" + station_id;
    b["station_id"] = station_id;
    b["data_dir"] = (dir_.path() / "data").string();
    b["from_endpoints"] = (dir_.path() / "endpoints.json").string();
    b["imu"]["layout"] = src + "/config/imus/default-serial.json";
    b["table"]["register_map"] = src + "/config/tables/generic.json";
    std::ofstream(dir_.path() / "fleet.conninfo") << conninfo << "\n";
    Json pg = postgres;
    pg["conninfo_file"] = (dir_.path() / "fleet.conninfo").string();
    b["results"] = {{"postgres", pg}};
    dir_.write("bench.json", b.dump());
    socket_ = (dir_.path() / "d.sock").string();
    notify_ = std::make_unique<NotifySocket>(dir_.path() / "notify.sock");
    dir_.write("test.json", quick_test().dump());
  }
  ~BenchProcesses() { stop_daemon(SIGTERM); }

  // Forks sweepbenchd; ready() waits for its READY=1 (so several start at once).
  void start_daemon() {
    notify_->clear();
    const std::string log = (dir_.path() / "daemon.log").string();
    const std::string bench = (dir_.path() / "bench.json").string();
    const std::string bin = kBin + "sweepbenchd";
    pid_ = fork();
    if (pid_ == 0) {
      const int fd = open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      dup2(fd, 1);
      dup2(fd, 2);
      setenv("NOTIFY_SOCKET", notify_->path().c_str(), 1);
      execl(bin.c_str(), "sweepbenchd", "--bench", bench.c_str(), "--socket", socket_.c_str(),
            static_cast<char*>(nullptr));
      _exit(127);
    }
  }
  bool ready() { return notify_->wait_for("READY=1", 20000); }
  int stop_daemon(int sig) {
    if (pid_ <= 0) return -1;
    kill(pid_, sig);
    int status = 0;
    for (int i = 0; i < 200 && waitpid(pid_, &status, WNOHANG) != pid_; ++i)
      std::this_thread::sleep_for(100ms);
    if (waitpid(pid_, &status, WNOHANG) == 0) {  // 20 s: never hang the suite
      kill(pid_, SIGKILL);
      waitpid(pid_, &status, 0);
    }
    pid_ = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  }

  // The CLI against this bench's socket (`socket`) or data directory; safe from several threads.
  Cmd cli(const std::string& args, bool socket = true) {
    const std::string n = std::to_string(calls_++);
    const auto out = dir_.path() / ("cli" + n + ".out"), err = dir_.path() / ("cli" + n + ".err");
    const std::string where = socket ? " --socket " + socket_ : " --data-dir " + data_dir();
    const std::string cmd = "timeout 60 " + kBin + "sweepbench " + args + where + " > " +
                            out.string() + " 2> " + err.string();
    const int rc = std::system(cmd.c_str());
    Cmd c{WIFEXITED(rc) ? WEXITSTATUS(rc) : -1, slurp(out), slurp(err)};
    fs::remove(out);
    fs::remove(err);
    return c;
  }
  // One run to its end (`run --wait`; any verdict). Its exit status.
  int run() { return cli("run " + (dir_.path() / "test.json").string() + " --wait").code; }
  Json results(const std::string& command) {
    const Cmd c = cli(command + " --json", false);
    return c.code == 0 ? Json::parse(c.out) : Json();
  }
  std::set<std::string> history_uuids() {
    std::set<std::string> uuids;
    const Json history = results("history");
    for (const auto& run : history["runs"]) uuids.insert(run["run_uuid"]);
    return uuids;
  }
  std::size_t pending() {
    const Json o = results("outbox");
    return o.is_object() ? o["pending"].size() : 9999;
  }
  std::string data_dir() const { return (dir_.path() / "data").string(); }
  std::string log() const { return slurp(dir_.path() / "daemon.log"); }

 private:
  ScratchDir dir_;
  std::unique_ptr<LiveBenchsim> bench_;
  std::unique_ptr<NotifySocket> notify_;
  std::string socket_;
  pid_t pid_ = -1;
  std::atomic<int> calls_{0};
};

class FleetDaemonsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (const std::string why = PgTestServer::unavailable(); !why.empty())
      GTEST_SKIP() << "skipped: " << why;
    server_ = std::make_unique<PgTestServer>();
    r::PgConnection db(server_->conninfo());
    r::migrate(db);
  }
  void TearDown() override {
    benches_.clear();
    server_.reset();
  }

  // Three benches ST-1..ST-3, their daemons started together.
  void start_benches(const Json& postgres) {
    for (int k = 1; k <= 3; ++k)
      benches_.push_back(std::make_unique<BenchProcesses>("ST-" + std::to_string(k),
                                                          server_->conninfo(), postgres));
    for (auto& b : benches_) b->start_daemon();
    for (auto& b : benches_) ASSERT_TRUE(b->ready()) << b->log();
  }
  // One run on every bench at the same time, each to its end.
  void run_everywhere() {
    std::vector<std::future<int>> runs;
    for (auto& b : benches_)
      runs.push_back(std::async(std::launch::async, [&b] { return b->run(); }));
    for (std::size_t k = 0; k < runs.size(); ++k) {
      const int code = runs[k].get();
      ASSERT_TRUE(code >= 0 && code <= 4) << "bench " << k + 1 << ": " << benches_[k]->log();
    }
  }
  bool outboxes_empty() {
    for (auto& b : benches_)
      if (b->pending() != 0) return false;
    return true;
  }
  // Run UUID -> {rows with it, its station} in the fleet database.
  std::map<std::string, std::pair<int, std::string>> fleet_runs() {
    r::PgConnection db(server_->conninfo());
    const auto rows = db.exec(
        "SELECT run_uuid::text, count(*), min(station_id) FROM sweepbench.runs GROUP BY run_uuid",
        {}, "count by run UUID");
    std::map<std::string, std::pair<int, std::string>> out;
    for (const auto& row : rows.rows)
      out[*row[0]] = {std::stoi(*row[1]), row[2].value_or("(none)")};
    return out;
  }
  // Every run in every bench's history is in the fleet database exactly once, under its bench's
  // station, and nothing else is. Returns how many runs that is.
  std::size_t expect_every_run_once() {
    const auto fleet = fleet_runs();
    std::size_t runs = 0;
    for (std::size_t k = 0; k < benches_.size(); ++k) {
      const auto uuids = benches_[k]->history_uuids();
      runs += uuids.size();
      for (const auto& u : uuids) {
        const auto it = fleet.find(u);
        if (it == fleet.end()) {
          ADD_FAILURE() << "run " << u << " of bench " << k + 1 << " never arrived";
          continue;
        }
        EXPECT_EQ(it->second.first, 1) << u;
        EXPECT_EQ(it->second.second, "ST-" + std::to_string(k + 1)) << u;
      }
    }
    EXPECT_EQ(fleet.size(), runs) << "rows in the fleet database that no bench made";
    return runs;
  }

  std::unique_ptr<PgTestServer> server_;
  std::vector<std::unique_ptr<BenchProcesses>> benches_;
};

TEST_F(FleetDaemonsTest, ThreeDaemonsRunningAtOnceDeliverEveryRunExactlyOnce) {
  start_benches({{"retry_initial_s", 0.2}, {"retry_max_s", 1}});
  run_everywhere();
  ASSERT_TRUE(eventually([&] { return outboxes_empty(); }))
      << benches_[0]->log() << benches_[1]->log() << benches_[2]->log();
  EXPECT_EQ(expect_every_run_once(), 3u);

  // Every run of a bench queued again (its index rebuilt with --requeue, the daemon restarted so
  // its sender finds them at once) changes nothing in the fleet database.
  BenchProcesses& first = *benches_[0];
  EXPECT_EQ(first.stop_daemon(SIGTERM), 0);
  ASSERT_EQ(first.cli("history --rebuild --requeue", false).code, 0);
  EXPECT_EQ(first.pending(), 1u);
  first.start_daemon();
  ASSERT_TRUE(first.ready()) << first.log();
  ASSERT_TRUE(eventually([&] { return first.pending() == 0; })) << first.log();
  EXPECT_NE(first.log().find("was there already"), std::string::npos) << first.log();
  EXPECT_EQ(expect_every_run_once(), 3u);

  // Fleet statistics see every bench, per station.
  const Cmd stats =
      first.cli("stats --postgres '" + server_->conninfo() + "' --part " +
                    quick_test()["unit"]["part_number"].get<std::string>() + " --by-station --json",
                false);
  ASSERT_EQ(stats.code, 0) << stats.err;
  const Json s = Json::parse(stats.out);
  EXPECT_EQ(s["runs"], 3);
  EXPECT_EQ(s["units"], 1) << "one serial number on three benches";
  EXPECT_NEAR(s["retests_per_unit"].get<double>(), 2.0, 1e-12);
  for (const char* st : {"ST-1", "ST-2", "ST-3"}) EXPECT_EQ(s["by_station"][st]["runs"], 1) << st;
}

// The server stopped during a run on every bench and started again 60 s later, the benches
// running runs all along: the runs made meanwhile wait in the outboxes (with the error, retried
// at most retry_max_s apart) and arrive once, within retry_max_s of the server's return.
TEST_F(FleetDaemonsTest, ServerStoppedForAMinuteDuringRunsTheRunsMadeMeanwhileArriveOnce) {
  constexpr double kRetryMaxS = 2;
  constexpr auto kOutage = 60s;
  start_benches({{"retry_initial_s", 0.5}, {"retry_max_s", kRetryMaxS}});
  run_everywhere();  // delivered before the outage: the senders' connections are open when it
                     // starts
  ASSERT_TRUE(eventually([&] { return outboxes_empty(); }));
  EXPECT_EQ(expect_every_run_once(), 3u);

  // Runs back to back on every bench until the outage is nearly over (2 min at most, whatever
  // fails here: the loops end before the test does).
  const auto give_up = Clock::now() + 120s;
  Clock::time_point stopped{};
  std::atomic<bool> server_down{false};
  std::vector<std::future<void>> loops;
  for (auto& b : benches_)
    loops.push_back(std::async(std::launch::async, [&] {
      while (Clock::now() < give_up && (!server_down || Clock::now() < stopped + kOutage - 6s))
        (void)b->run();
    }));
  std::this_thread::sleep_for(2s);  // every bench in its first run's sweep
  stopped = Clock::now();
  server_->stop();
  server_down = true;

  std::this_thread::sleep_until(stopped + kOutage - 1s);
  for (std::size_t k = 0; k < benches_.size(); ++k) {
    const Json o = benches_[k]->results("outbox");
    ASSERT_TRUE(o.is_object());
    ASSERT_GE(o["pending"].size(), 3u) << "bench " << k + 1 << ": runs made during the outage";
    // The oldest entry: every failed connection is written to all the entries it kept.
    const Json& e = o["pending"][0];
    EXPECT_GE(e["attempts"], 2) << e.dump();
    EXPECT_NE(e["last_error"].get<std::string>().find("cannot connect"), std::string::npos)
        << e.dump();
    // The backoff's cap: uncapped, the delay would be 16 s or more by now.
    EXPECT_LE(utc_seconds(e["next_attempt_utc"]) - utc_seconds(e["last_attempt_utc"]),
              static_cast<long>(kRetryMaxS) + 1)
        << e.dump();
  }
  std::this_thread::sleep_until(stopped + kOutage);
  server_->start();
  const auto back = Clock::now();
  for (auto& l : loops) l.get();
  ASSERT_TRUE(eventually([&] { return outboxes_empty(); }))
      << benches_[0]->log() << benches_[1]->log() << benches_[2]->log();
  const double delivered_after_s = std::chrono::duration<double>(Clock::now() - back).count();
  const std::size_t runs = expect_every_run_once();
  std::cout << runs - 3 << " runs made during the outage; every outbox empty " << delivered_after_s
            << " s after the server came back\n";
  EXPECT_GE(runs, 3u + 3 * 3) << "at least three runs per bench during the outage";
  // The last runs end a few seconds before the server's return; each outbox then waits at most
  // retry_max_s for the sender's next attempt.
  EXPECT_LT(delivered_after_s, kRetryMaxS + 5) << "delivery resumes within retry_max_s";
}

}  // namespace
