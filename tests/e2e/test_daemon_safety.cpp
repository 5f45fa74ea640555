// End to end, the safety issue's reproductions: inputs and conditions that used to kill or hang
// sweepbenchd, or leave the table moving. Each one runs mid-sweep where it matters, and checks
// that the daemon still answers status, the active run ends as it should (table stopped,
// report written) and the next run passes.
// - hostile control-socket lines (invalid UTF-8, 1e309, deep nesting) mid-sweep;
// - the data disk filling mid-run (a small tmpfs): a fault naming the free space, table
//   stopped, streams intact, no .tmp left; a daemon restarted on the full disk starts, reports
//   the condition in status and refuses runs with the numbers; freed, it runs again;
// - a second daemon on the same bench refuses to start, naming the first one's pid, and leaves
//   the first one's run alone;
// - whatever escapes the run thread ends the run as a fault with the table stopped;
// - `analyze --run` writes nothing into a run directory unasked, and the recovery command an
//   interrupted run's report prints works as printed.
#include <gtest/gtest.h>
#include <sys/mount.h>

#include <map>
#include <regex>
#include <iterator>
#include <sstream>

#include "daemon/config/bench_config.h"
#include "daemon/record/disk.h"
#include "daemon/record/recorder.h"
#include "daemon/run/run_controller.h"
#include "daemon/config/test_config.h"
#include "tests/support/daemon_fixture.h"

namespace {

using namespace sweepbench::testing::daemon_e2e;
namespace fs = std::filesystem;
using Json = nlohmann::json;
using sweepbench::sim::testing::ModbusClient;


// Everything below data_dir whose name ends in .tmp (a half-written file left behind).
std::vector<fs::path> tmp_files(const fs::path& dir) {
  std::vector<fs::path> out;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(dir, ec); it != fs::end(it); it.increment(ec))
    if (it->path().extension() == ".tmp") out.push_back(it->path());
  return out;
}

class DaemonSafetyTest : public DaemonTest {
 protected:
  // The run in progress, once it sweeps.
  std::string start_sweeping_run() {
    const Cmd started = cli("run " + write_test(shipped_test()) + " --json");
    EXPECT_EQ(started.code, 0) << started.err;
    const std::string run_id = Json::parse(started.out)["run_id"];
    EXPECT_TRUE(wait_status([](const Json& s) { return s["state"] == "sweeping"; }, 15000));
    return run_id;
  }
  Json wait_report(const std::string& run_id) {
    EXPECT_TRUE(wait_status([](const Json& s) { return !s["active"].get<bool>(); }, 30000));
    return Json::parse(std::ifstream(runs() / run_id / "report.json"));
  }
  void expect_next_run_passes() {
    const Cmd next = cli("run " + write_test(shipped_test()) + " --wait");
    EXPECT_EQ(next.code, 0) << next.out << next.err << slurp(dir_.path() / "daemon.log");
  }
};

TEST_F(DaemonSafetyTest, HostileLinesMidSweepGetErrorsAndTheRunGoesOnToPass) {
  const std::string run_id = start_sweeping_run();
  const std::string deep = std::string(100000, '[') + std::string(100000, ']');
  const std::vector<std::string> hostile = {
      "{\"cmd\":\xc3\xa9}\n",
      "{\"cmd\":\"get\",\"run_id\":\"\xff\"}\n",
      "{\"cmd\":\"status\",\"x\":1e309}\n",
      "{\"cmd\":\"run\",\"test\":{\"comment\":" + deep + "}}\n",
      "{\"cmd\":\"status\",\"x\":" + std::string(10000, '[') + std::string(10000, ']') + "}\n",
  };
  for (const auto& line : hostile) {
    const std::string reply = raw_request(socket_, line);
    ASSERT_FALSE(reply.empty()) << "no reply to a hostile line of " << line.size() << " bytes\n"
                                << slurp(dir_.path() / "daemon.log");
    const Json r = Json::parse(reply);  // the reply itself is valid JSON (valid UTF-8)
    EXPECT_FALSE(r["ok"].get<bool>()) << reply;
    // The daemon still answers, and the run is still sweeping.
    EXPECT_EQ(status()["state"], "sweeping");
  }
  const Json report = wait_report(run_id);
  EXPECT_EQ(report["state"], "done") << report.dump();
  EXPECT_EQ(report["verdict"], "pass");
  // Configs are written compactly: the run's config.json stays small.
  EXPECT_LT(fs::file_size(runs() / run_id / "config.json"), 64u * 1024);
  expect_next_run_passes();
}

// CPU time (user + system) of a process so far, in seconds (/proc/<pid>/stat).
double cpu_seconds(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/stat");
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::istringstream rest(text.substr(text.rfind(')') + 2));
  std::string field;
  double utime = 0, stime = 0;
  for (int i = 3; i <= 15 && rest >> field; ++i) {
    if (i == 14) utime = std::stod(field);
    if (i == 15) stime = std::stod(field);
  }
  return (utime + stime) / static_cast<double>(sysconf(_SC_CLK_TCK));
}

// Out of file descriptors mid-sweep (`prlimit --nofile=64` and 80 idle clients): the clients
// past the limit get a refusal, the control thread does not spin, and once they are gone the
// daemon answers status and the run goes on to pass.
class DaemonFdTest : public DaemonSafetyTest {
 protected:
  void SetUp() override {
    nofile_limit_ = 64;
    DaemonSafetyTest::SetUp();
  }
};

TEST_F(DaemonFdTest, OutOfDescriptorsMidSweepRefusesClientsWithoutSpinningAndTheRunPasses) {
  const std::string run_id = start_sweeping_run();
  std::vector<int> idle;
  std::size_t refused = 0;
  for (int i = 0; i < 80; ++i) {
    const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::strncpy(a.sun_path, socket_.c_str(), sizeof a.sun_path - 1);
    ASSERT_EQ(::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0) << i;
    idle.push_back(fd);
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  for (const int fd : idle) {  // a refused client got one line and was closed
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 0) > 0) {
      char buf[512];
      const ssize_t n = ::read(fd, buf, sizeof buf);
      if (n > 0 && std::string(buf, static_cast<std::size_t>(n)).find("\"ok\":false") !=
                       std::string::npos)
        ++refused;
    }
  }
  EXPECT_GT(refused, 0u);
  // The whole daemon (its run is sweeping too) well below a core while the clients wait.
  const double cpu0 = cpu_seconds(pid_);
  std::this_thread::sleep_for(std::chrono::seconds(1));
  const double busy = cpu_seconds(pid_) - cpu0;
  EXPECT_LT(busy, 0.6) << "the daemon used " << busy << " s of CPU in 1 s";
  for (const int fd : idle) ::close(fd);
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  const Json s = status();  // answered (the run may be sweeping or settling by now)
  EXPECT_TRUE(s["state"].is_string()) << s.dump();
  const Json report = wait_report(run_id);
  EXPECT_EQ(report["state"], "done") << report.dump();
  EXPECT_EQ(report["verdict"], "pass");
  expect_next_run_passes();
}

// Modbus errors the driver absorbs (one exception reply, one stalled reply, one dropped
// connection mid-sweep) leave the run passing, and a trace: events.jsonl and the log.
TEST_F(DaemonSafetyTest, AbsorbedModbusErrorsAreLoggedAndInEventsWithTheirCounts) {
  const std::string run_id = start_sweeping_run();
  auto inject_next = [&](std::uint16_t what) {
    ModbusClient m(bench_->endpoints());
    ASSERT_EQ(modbus_write_register(m.ctx(), 102, 500), 1);  // a stall: 500 ms
    ASSERT_EQ(modbus_write_register(m.ctx(), 100, what), 1);  // acts on the daemon's next poll
  };
  for (const std::uint16_t what : {std::uint16_t{1}, std::uint16_t{2}, std::uint16_t{3}}) {
    inject_next(what);
    std::this_thread::sleep_for(std::chrono::milliseconds(700));
  }
  const Json report = wait_report(run_id);
  EXPECT_EQ(report["state"], "done") << report.dump();
  EXPECT_EQ(report["verdict"], "pass");
  std::ifstream ev(runs() / run_id / "events.jsonl");
  std::string line;
  std::map<std::string, std::uint64_t> kinds;
  while (std::getline(ev, line)) {
    const Json e = Json::parse(line);
    if (e["event"] != "table_io") continue;
    EXPECT_FALSE(e["what"].get<std::string>().empty()) << line;
    kinds[e["kind"]] = std::max(kinds[e["kind"]], e["count"].get<std::uint64_t>());
  }
  EXPECT_GE(kinds["exception"], 1u) << slurp(runs() / run_id / "events.jsonl");
  EXPECT_GE(kinds["timeout"], 1u);
  EXPECT_GE(kinds["reconnect"], 1u);
  const std::string log = slurp(dir_.path() / "daemon.log");
  EXPECT_NE(log.find("table: exception #1"), std::string::npos) << log;
  EXPECT_NE(log.find("table: reconnect #1"), std::string::npos) << log;
}

// The data disk: a small tmpfs mounted over data/ (needs root, as CI has; skipped otherwise).
class DaemonDiskTest : public DaemonSafetyTest {
 protected:
  void adjust_bench(Json& bench) const override {
    bench["storage"] = {{"min_free_mb", 1}, {"reserve_mb", 1}};
  }
  void SetUp() override {
    data_ = dir_.path() / "data";
    fs::create_directories(data_);
    if (::mount("tmpfs", data_.c_str(), "tmpfs", 0, "size=8m") != 0)
      GTEST_SKIP() << "cannot mount a tmpfs (" << std::strerror(errno) << "): needs root";
    mounted_ = true;
    DaemonSafetyTest::SetUp();
  }
  void TearDown() override {
    if (!mounted_) return;
    DaemonSafetyTest::TearDown();
    ::umount2(data_.c_str(), MNT_DETACH);
  }
  // Writes a file until the disk refuses (leave_bytes from the end). Returns its size.
  std::uint64_t fill_disk(std::uint64_t leave_bytes = 0) {
    const int fd = ::open((data_ / "filler").c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    std::vector<char> chunk(16384, 'x');
    std::uint64_t written = 0;
    while (true) {
      const auto space = sweepbench::daemon::disk_space(data_.string());
      if (space && space->free_bytes <= leave_bytes + chunk.size()) break;
      const ssize_t n = ::write(fd, chunk.data(), chunk.size());
      if (n <= 0) break;
      written += static_cast<std::uint64_t>(n);
    }
    ::close(fd);
    return written;
  }
  void free_disk() { fs::remove(data_ / "filler"); }

  fs::path data_;
  bool mounted_ = false;
};

TEST_F(DaemonDiskTest, DiskFillingMidRunEndsItAsAFaultWithTheTableStoppedAndItsReport) {
  const std::string run_id = start_sweeping_run();
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  fill_disk();  // every byte
  const Json report = wait_report(run_id);
  EXPECT_EQ(report["state"], "fault") << report.dump();
  EXPECT_EQ(report["verdict"], "error");
  const std::string reason = report["reason"];
  EXPECT_EQ(reason.rfind("no space left on device (data_dir " + data_.string() + ", ", 0), 0u)
      << reason;
  EXPECT_NE(reason.find(" bytes free)"), std::string::npos) << reason;
  EXPECT_NE(table("state"), 1.0);  // not running
  // The streams read back intact up to their last complete block; nothing half-written.
  const fs::path run = runs() / run_id;
  const auto imu = sweepbench::daemon::read_rate_stream((run / "streams" / "imu.sbs").string());
  const auto adc = sweepbench::daemon::read_angle_stream((run / "streams" / "adc.sbs").string());
  EXPECT_TRUE(imu.report.complete) << imu.report.problem;
  EXPECT_TRUE(adc.report.complete) << adc.report.problem;
  EXPECT_GT(adc.report.records, 0u);
  EXPECT_TRUE(tmp_files(data_).empty());
  EXPECT_FALSE(fs::exists(runs() / (".reserve-" + run_id)));
  EXPECT_NE(slurp(run / "events.jsonl").find("no space left on device"), std::string::npos);
  // Still serving; the next run is refused while the disk is full, with the numbers.
  const Json s = status();
  EXPECT_EQ(s["state"], "idle");
  EXPECT_TRUE(s["disk"]["low"].get<bool>()) << s.dump();
  const Cmd refused = cli("run " + write_test(shipped_test()));
  EXPECT_EQ(refused.code, 2);
  EXPECT_NE(refused.err.find("not enough free space on data_dir"), std::string::npos)
      << refused.err;
  free_disk();
  expect_next_run_passes();
}

TEST_F(DaemonDiskTest, ADaemonRestartedOnAFullDiskStartsServesAndRefusesRunsWithTheNumbers) {
  EXPECT_EQ(stop_daemon(SIGTERM), 0);
  fill_disk();
  start_daemon();  // asserts READY=1
  const Json s = status();
  EXPECT_EQ(s["state"], "idle");
  EXPECT_TRUE(s["disk"]["low"].get<bool>()) << s.dump();
  EXPECT_LT(s["disk"]["free_bytes"].get<std::uint64_t>(), 1u << 20);
  const Cmd refused = cli("run " + write_test(shipped_test()));
  EXPECT_EQ(refused.code, 2);
  EXPECT_NE(refused.err.find("not enough free space on data_dir " + data_.string()),
            std::string::npos)
      << refused.err;
  EXPECT_NE(refused.err.find("storage.min_free_mb"), std::string::npos) << refused.err;
  EXPECT_TRUE(fs::is_empty(runs()));  // refused before any run directory exists
  free_disk();
  EXPECT_FALSE(status()["disk"]["low"].get<bool>());
  expect_next_run_passes();
}

TEST_F(DaemonSafetyTest, ASecondDaemonOnTheSameBenchRefusesNamingTheFirstAndLeavesItsRunAlone) {
  const std::string run_id = start_sweeping_run();
  const std::string bench = (dir_.path() / "bench.json").string();
  const std::string log = (dir_.path() / "second.log").string();
  // Same data_dir: the lock. The other socket path makes sure it is the lock that refuses.
  const std::string second = kBin + "sweepbenchd --bench " + bench + " --socket " +
                             (dir_.path() / "other.sock").string() + " > " + log + " 2>&1";
  int rc = std::system(("timeout 30 " + second).c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 1);
  EXPECT_NE(slurp(log).find("another sweepbenchd (pid " + std::to_string(pid_) + ")"),
            std::string::npos)
      << slurp(log);
  // Same socket, another data_dir: the live socket refuses.
  Json b = Json::parse(std::ifstream(bench));
  b["data_dir"] = (dir_.path() / "data2").string();
  const std::string bench2 = dir_.write("bench2.json", b.dump()).string();
  rc = std::system(("timeout 30 " + kBin + "sweepbenchd --bench " + bench2 + " --socket " +
                    socket_ + " > " + log + " 2>&1")
                       .c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 1);
  EXPECT_NE(slurp(log).find("is served by another process (pid " + std::to_string(pid_) + ")"),
            std::string::npos)
      << slurp(log);
  // The first daemon's run went on undisturbed (its table was never stopped by the second).
  EXPECT_TRUE(fs::exists(socket_));
  const Json report = wait_report(run_id);
  EXPECT_EQ(report["state"], "done") << report.dump();
  EXPECT_EQ(report["verdict"], "pass");
}

TEST_F(DaemonSafetyTest, AnalyzeRunWritesNothingUnaskedAndTheRecoveryCommandWorksAsPrinted) {
  const Cmd started = cli("run " + write_test(shipped_test()) + " --json");
  ASSERT_EQ(started.code, 0) << started.err;
  const std::string run_id = Json::parse(started.out)["run_id"];
  // Killed in the post-roll: the sweep is recorded, the report never written.
  ASSERT_TRUE(wait_status(
      [](const Json& s) { return s["state"] == "sweeping" && s.value("elapsed_s", 0.0) > 5.1; },
      15000));
  EXPECT_EQ(stop_daemon(SIGKILL), -1);
  start_daemon();
  const fs::path run = runs() / run_id;
  const Json report = Json::parse(std::ifstream(run / "report.json"));
  EXPECT_EQ(report["state"], "interrupted");
  const std::string reason = report["reason"];
  std::smatch m;
  ASSERT_TRUE(std::regex_search(reason, m, std::regex("`sweepbench (analyze [^`]+)`"))) << reason;
  const std::string before = slurp(run / "report.json");
  // As printed, with the binary's path.
  const int recovered = std::system((kBin + "sweepbench " + m[1].str() + " > " +
                                     (dir_.path() / "recovered.out").string() + " 2>&1")
                                        .c_str());
  EXPECT_EQ(WEXITSTATUS(recovered), 0) << slurp(dir_.path() / "recovered.out");
  const Json re = Json::parse(std::ifstream(run / "reanalysis.json"));
  EXPECT_GT(re["points"].size(), 50u);
  // The mounting sign is applied as the daemon did: about 0 deg at the low end.
  EXPECT_LT(std::abs(re["points"][0]["phase_deg"].get<double>()), 10.0);
  // Without --json nothing is written, and the daemon's report.json is never touched.
  const int plain = std::system((kBin + "sweepbench analyze --run " + run.string() + " > " +
                                 (dir_.path() / "plain.out").string() + " 2>&1")
                                    .c_str());
  EXPECT_EQ(WEXITSTATUS(plain), 0) << slurp(dir_.path() / "plain.out");
  EXPECT_EQ(slurp(run / "report.json"), before);
  EXPECT_FALSE(fs::exists(run / "bode.csv"));
  const Json list = Json::parse(cli("list --json").out);
  for (const auto& r : list["runs"])
    if (r["run_id"] == run_id) {
      EXPECT_EQ(r["state"], "interrupted");
    }
}

// A run that ended (a fault) but could not write its report, as on a disk that stayed full: the
// next daemon keeps its recorded end instead of calling it interrupted.
TEST_F(DaemonSafetyTest, ARunThatEndedWithoutItsReportKeepsItsRecordedEndAtTheNextStart) {
  EXPECT_EQ(stop_daemon(SIGTERM), 0);
  const fs::path run = runs() / "20260101T000000Z-SIM-0009";
  fs::create_directories(run);
  std::ofstream(run / "events.jsonl")
      << R"({"t_ns":1,"event":"state","from":"idle","to":"arming","step":0,"reason":""})" << "\n"
      << R"({"t_ns":2,"event":"state","from":"sweeping","to":"settling","step":0,"reason":"x"})"
      << "\n"
      << R"x({"t_ns":3,"event":"state","from":"settling","to":"fault","step":0,"reason":"no space left on device (data_dir D, 0 bytes free)"})x"
      << "\n";
  start_daemon();
  const Json report = Json::parse(std::ifstream(run / "report.json"));
  EXPECT_EQ(report["state"], "fault");
  EXPECT_EQ(report["reason"].get<std::string>().rfind("no space left on device", 0), 0u)
      << report["reason"];
}

// In process: a RunController whose event sink throws something that is no std::exception as
// the sweep starts (with the table moving), or a std::exception where no step handler is (the
// analysing transition). Either escapes the run thread's body; the last-resort handler must
// have the table stopped, record the fault and leave the controller idle for the next run.
TEST_F(DaemonSafetyTest, WhateverEscapesTheRunThreadEndsTheRunAsAFaultWithTheTableStopped) {
  EXPECT_EQ(stop_daemon(SIGTERM), 0);  // the bench is ours now
  namespace d = sweepbench::daemon;
  const d::BenchConfig bench = d::load_bench_config((dir_.path() / "bench.json").string());
  std::atomic<int> sabotage{1};
  d::RunController controller(bench, [&](const Json& e) {
    if (e.value("event", "") != "state") return;
    if (sabotage == 1 && e.value("to", "") == "sweeping") throw 42;
    if (sabotage == 2 && e.value("to", "") == "analysing")
      throw std::runtime_error("sink exploded");
  });
  controller.self_check();
  auto table_at_rest = [&] {
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(3);
    while (table("state") == 1.0 && std::chrono::steady_clock::now() < until)
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    return table("state") != 1.0;
  };
  for (const auto& [mode, reason] :
       {std::pair{1, std::string("internal error: unknown exception")},
        std::pair{2, std::string("internal error: sink exploded")}}) {
    sabotage = mode;
    const std::string run_id = controller.start(shipped_test(), "test");
    controller.wait_idle();
    const Json s = controller.status();
    EXPECT_EQ(s["state"], "idle");
    EXPECT_EQ(s["last_run"]["state"], "fault");
    EXPECT_EQ(s["last_run"]["reason"], reason);
    EXPECT_TRUE(table_at_rest());  // the ramped stop ends at rest
    const Json report = Json::parse(std::ifstream(runs() / run_id / "report.json"));
    EXPECT_EQ(report["state"], "fault");
    EXPECT_EQ(report["reason"], reason);
    EXPECT_FALSE(fs::exists(runs() / (".reserve-" + run_id)));
  }
  sabotage = 0;
  const std::string next = controller.start(shipped_test(), "test");
  controller.wait_idle();
  EXPECT_EQ(controller.status()["last_run"]["verdict"], "pass")
      << controller.status().dump();
}

}  // namespace
