// End to end: benchsim live + sweepbenchd + `sweepbench run`, over the serial IMU.
// - a short single-axis sweep reaches a pass verdict; report.json/bode.csv/report.html exist
//   and parse; the magnitude matches benchsim's truth (bounds as in test_capture.cpp);
// - limits it cannot meet give exit status 1;
// - a config beyond the table's limits is refused before anything moves (exit 2, no run dir,
//   the table never started);
// - operator abort and SIGTERM mid-sweep stop the table, keep the run directory, and (abort)
//   the daemon serves the next run;
// - malformed, unknown and oversized requests get error replies and the daemon goes on;
// - sd_notify: READY=1, STATUS= and WATCHDOG=1 arrive on an emulated NOTIFY_SOCKET.
// Every wait is bounded (a few seconds beyond the sweep) and no test asserts a wall-clock time.
#include <gtest/gtest.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <sstream>
#include <thread>

#include "daemon/record/recorder.h"
#include "drivers/register_map.h"
#include "dsp/bode_metrics.h"
#include "sim/imu_model.h"
#include "sim/scenario.h"
#include "tests/sim/benchsim_process.h"
#include "tests/support/strobe_checks.h"
#include "tests/support/truth_table.h"
#include "tests/support/daemon_fixture.h"
#include "tests/support/modbus_test_client.h"

namespace {

using namespace sweepbench::testing::daemon_e2e;
namespace fs = std::filesystem;
using Json = nlohmann::json;
using sweepbench::sim::testing::LiveBenchsim;
using sweepbench::sim::testing::ModbusClient;
using sweepbench::sim::testing::ScratchDir;

TEST_F(DaemonTest, ShortSweepReachesPassVerdictWithReportsAndNotifications) {
  struct stat st {};
  ASSERT_EQ(stat(socket_.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0660u);

  const Cmd c = cli("run " + write_test(shipped_test()) + " --wait --json");
  ASSERT_EQ(c.code, 0) << c.out << c.err << slurp(dir_.path() / "daemon.log");
  const Json out = Json::parse(c.out);
  EXPECT_EQ(out["verdict"], "pass");
  const fs::path run = out["run_dir"].get<std::string>();
  const Json report = Json::parse(std::ifstream(run / "report.json"));
  EXPECT_EQ(report["state"], "done");
  EXPECT_EQ(report["verdict"], "pass");
  EXPECT_EQ(report["config_hash"].get<std::string>().size(), 16u);
  EXPECT_FALSE(report["software_version"].get<std::string>().empty());
  ASSERT_EQ(report["steps"].size(), 1u);
  const Json& step = report["steps"][0];
  EXPECT_EQ(step["verdicts"].size(), 4u);  // the test's three and the polarity check
  for (const auto& v : step["verdicts"]) EXPECT_TRUE(v["pass"].get<bool>()) << v.dump();
  EXPECT_EQ(step["counters"]["imu"]["lost_samples"], 0);
  EXPECT_GT(step["imu_samples"].get<int>(), 1500);

  // Results against benchsim's truth (test_capture.cpp's bounds).
  const Json truth = Json::parse(std::ifstream(bench_->endpoints()["truth"].get<std::string>()));
  double max_mag = 0;
  int checked = 0;
  for (const auto& p : step["points"]) {
    const double f = p["f_hz"];
    if (f < 8 || f > 35) continue;
    max_mag = std::max(
        max_mag, std::abs(p["mag_db"].get<double>() - sweepbench::testing::truth_at(truth["points"], f, "mag_db")));
    const double phase_err =
        p["phase_deg"].get<double>() - sweepbench::testing::truth_at(truth["points"], f, "phase_deg");
    EXPECT_LE(std::abs(phase_err), 360 * f * 0.6e-3 + 0.3) << f;
    ++checked;
  }
  EXPECT_GT(checked, 50);
  EXPECT_LT(max_mag, 0.05);

  // bode.csv: the analyze header, one row per valid point.
  std::ifstream csv(run / "bode.csv");
  std::string header;
  std::getline(csv, header);
  EXPECT_EQ(header.rfind("f_hz,mag_db,phase_deg", 0), 0u) << header;
  const std::string html = slurp(run / "report.html");
  EXPECT_NE(html.find("<svg"), std::string::npos);
  EXPECT_NE(html.find("pass"), std::string::npos);
  EXPECT_NE(html.find("</html>"), std::string::npos);

  // Every transition is in events.jsonl, in order.
  std::ifstream ev(run / "events.jsonl");
  std::string line, states;
  while (std::getline(ev, line)) {
    const Json e = Json::parse(line);
    if (e["event"] == "state") states += e["to"].get<std::string>() + " ";
  }
  EXPECT_EQ(states, "arming sweeping settling analysing done ");

  // The run is listed, and `report` prints its summary with the verdict's exit status.
  const Cmd list = cli("list --json");
  EXPECT_NE(list.out.find(report["run_id"].get<std::string>()), std::string::npos);
  const Cmd rep = cli("report " + report["run_id"].get<std::string>());
  EXPECT_EQ(rep.code, 0);
  EXPECT_NE(rep.out.find("pass"), std::string::npos);

  EXPECT_TRUE(notify_->wait_for("WATCHDOG=1", 3000)) << notify_->seen();
  EXPECT_NE(notify_->seen().find("STATUS="), std::string::npos);
  EXPECT_EQ(stop_daemon(SIGTERM), 0);
}

TEST_F(DaemonTest, UnmetLimitGivesFailVerdictAndExitOne) {
  Json t = shipped_test();
  // The paper IMU is -0.16 dB at 30 Hz: a 0.01 dB tolerance around 0 dB cannot be met.
  t["limits"]["gains"][1]["tolerance_db"] = 0.01;
  const Cmd c = cli("run " + write_test(t) + " --wait");
  EXPECT_EQ(c.code, 1) << c.out << c.err;
  EXPECT_NE(c.out.find("FAIL gains[1]"), std::string::npos) << c.out;
}

TEST_F(DaemonTest, ConfigBeyondTableLimitsIsRefusedBeforeMotion) {
  Json t = shipped_test();
  t["amplitude"]["value"] = 400;
  Cmd c = cli("run " + write_test(t) + " --wait");
  EXPECT_EQ(c.code, 2);
  EXPECT_NE(c.err.find("amplitude.value"), std::string::npos) << c.err;
  // 400 deg/s is 31.8 deg at 2 Hz: the angle limit is the first one it breaks.
  EXPECT_NE(c.err.find("exceeds max_angle_deg"), std::string::npos) << c.err;
  t = shipped_test();
  t["sweep"]["f_end_hz"] = "40";
  c = cli("run " + write_test(t));
  EXPECT_EQ(c.code, 2);
  EXPECT_NE(c.err.find("sweep.f_end_hz"), std::string::npos) << c.err;
  // Nothing started: no run directory, the table idle with no sweep behind it.
  EXPECT_TRUE(fs::is_empty(runs()));
  EXPECT_EQ(table("state"), 0.0);
  EXPECT_EQ(table("elapsed_s"), 0.0);
  EXPECT_EQ(status()["state"], "idle");
}

TEST_F(DaemonTest, OperatorAbortStopsTableAndDaemonServesNextRun) {
  const std::string test = write_test(shipped_test());
  const Cmd started = cli("run " + test + " --json");
  ASSERT_EQ(started.code, 0) << started.err;
  const std::string run_id = Json::parse(started.out)["run_id"];
  ASSERT_TRUE(wait_status([](const Json& s) { return s["state"] == "sweeping"; }, 10000));
  // A second run while one is active is refused.
  const Cmd second = cli("run " + test);
  EXPECT_EQ(second.code, 2);
  EXPECT_NE(second.err.find("a run is active"), std::string::npos) << second.err;

  EXPECT_EQ(cli("abort").code, 0);
  ASSERT_TRUE(wait_status([](const Json& s) { return !s["active"].get<bool>(); }, 10000));
  EXPECT_NE(table("state"), 1.0);  // not running
  const Json report = Json::parse(std::ifstream(runs() / run_id / "report.json"));
  EXPECT_EQ(report["state"], "aborted");
  EXPECT_EQ(report["verdict"], "error");
  EXPECT_EQ(report["reason"], "operator abort");
  const std::string events = slurp(runs() / run_id / "events.jsonl");
  EXPECT_NE(events.find("table_stopped"), std::string::npos);
  EXPECT_TRUE(fs::file_size(runs() / run_id / "streams" / "imu.sbs") > 64);
  EXPECT_EQ(cli("report " + run_id).code, 2);

  const Cmd next = cli("run " + test + " --wait");
  EXPECT_EQ(next.code, 0) << next.out << next.err;
}

TEST_F(DaemonTest, SigtermMidSweepStopsTableFinishesRecorderExitsZero) {
  const Cmd started = cli("run " + write_test(shipped_test()) + " --json");
  ASSERT_EQ(started.code, 0) << started.err;
  const std::string run_id = Json::parse(started.out)["run_id"];
  ASSERT_TRUE(wait_status([](const Json& s) { return s["state"] == "sweeping"; }, 10000));
  EXPECT_EQ(stop_daemon(SIGTERM), 0);
  EXPECT_NE(table("state"), 1.0);
  const Json report = Json::parse(std::ifstream(runs() / run_id / "report.json"));
  EXPECT_EQ(report["state"], "aborted");
  EXPECT_EQ(report["reason"], "SIGTERM");
  EXPECT_TRUE(notify_->wait_for("STOPPING=1", 2000)) << notify_->seen();
}

TEST_F(DaemonTest, KillNineMidSweepKeepsIntactDataAndRestartReportsInterrupted) {
  const Cmd started = cli("run " + write_test(shipped_test()) + " --json");
  ASSERT_EQ(started.code, 0) << started.err;
  const std::string run_id = Json::parse(started.out)["run_id"];
  ASSERT_TRUE(wait_status(
      [](const Json& s) { return s["state"] == "sweeping" && s.value("elapsed_s", 0.0) > 1.5; },
      10000));
  EXPECT_EQ(stop_daemon(SIGKILL), -1);  // killed, no exit status
  // Nobody feeds the table's keep-alive now: it stops itself (table.keepalive_timeout_ms,
  // 500 ms by default, then its ramped stop). A loose bound: timers jitter here.
  const auto killed = std::chrono::steady_clock::now();
  while (table("state") == 1.0 &&
         std::chrono::steady_clock::now() - killed < std::chrono::seconds(5))
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  const double to_rest_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - killed).count();
  std::printf("kill -9 -> table at rest: %.3f s (state %g, fault_code %g)\n", to_rest_s,
              table("state"), table("fault_code"));
  EXPECT_NE(table("state"), 1.0) << "the table still runs " << to_rest_s << " s after kill -9";
  EXPECT_LT(to_rest_s, 0.5 + 0.2 + 1.5);
  // What was flushed reads back with every block's CRC intact.
  const fs::path run = runs() / run_id;
  const auto imu = sweepbench::daemon::read_rate_stream((run / "streams" / "imu.sbs").string());
  const auto adc = sweepbench::daemon::read_angle_stream((run / "streams" / "adc.sbs").string());
  EXPECT_GT(imu.report.records, 100u);
  EXPECT_GT(adc.report.records, 500u);
  EXPECT_FALSE(fs::exists(run / "report.json"));

  // The restarted daemon stops the table (its self-check) and marks the run interrupted.
  start_daemon();
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(3);
  while (table("state") == 1.0 && std::chrono::steady_clock::now() < until)
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  EXPECT_NE(table("state"), 1.0);
  const Json list = Json::parse(cli("list --json").out);
  bool found = false;
  for (const auto& r : list["runs"])
    if (r["run_id"] == run_id) {
      found = true;
      EXPECT_EQ(r["state"], "interrupted");
    }
  EXPECT_TRUE(found);
  EXPECT_NE(slurp(run / "events.jsonl").find("interrupted"), std::string::npos);
  // The short report still says who, where and with what (the run's config.json kept it).
  const Json short_report = Json::parse(std::ifstream(run / "report.json"));
  const Json& trace = short_report["traceability"];
  ASSERT_TRUE(trace.is_object()) << short_report.dump();
  EXPECT_EQ(trace["run_uuid"].get<std::string>().size(), 36u);
  EXPECT_TRUE(trace.contains("operator")) << trace.dump();
  EXPECT_TRUE(trace.contains("config_hashes")) << trace.dump();
  EXPECT_EQ(cli("report " + run_id).code, 2);
  // And it serves the next run.
  const Cmd next = cli("run " + write_test(shipped_test()) + " --wait");
  EXPECT_EQ(next.code, 0) << next.out << next.err;
}

// The confirm flow of a multi-step plan. benchsim's IMU cannot be re-mounted, so both steps
// measure x: the point is the waiting, the confirmation and the per-step recordings.
TEST_F(DaemonTest, MultiStepPlanWaitsForConfirmBetweenSteps) {
  Json t = shipped_test();
  t["steps"] = Json::parse(R"([{"axis": "x", "sign": 1}, {"axis": "x", "sign": 1}])");
  t["confirm_between_steps"] = true;
  EXPECT_EQ(cli("confirm").code, 2);  // nothing waits yet
  const Cmd started = cli("run " + write_test(t) + " --json");
  ASSERT_EQ(started.code, 0) << started.err;
  const std::string run_id = Json::parse(started.out)["run_id"];
  ASSERT_TRUE(wait_status([](const Json& s) { return s["awaiting_confirm"].get<bool>(); }, 15000));
  EXPECT_EQ(status()["state"], "arming");
  EXPECT_EQ(cli("confirm").code, 0);
  // Generous: the second step and the analysis of both on a loaded 2-core machine.
  ASSERT_TRUE(wait_status([](const Json& s) { return !s["active"].get<bool>(); }, 60000));
  const fs::path run = runs() / run_id;
  const Json report = Json::parse(std::ifstream(run / "report.json"));
  EXPECT_EQ(report["verdict"], "pass") << report["reason"];
  ASSERT_EQ(report["steps"].size(), 2u);
  for (const char* step : {"step1-x", "step2-x"}) {
    EXPECT_TRUE(fs::exists(run / step / "streams" / "imu.sbs")) << step;
    EXPECT_TRUE(fs::exists(run / step / "bode.csv")) << step;
  }
  EXPECT_TRUE(fs::exists(run / "bode.csv"));
  EXPECT_TRUE(fs::exists(run / "report.html"));
}

TEST_F(DaemonTest, BadRequestsGetErrorRepliesAndDaemonGoesOn) {
  const int fd = socket(AF_UNIX, SOCK_STREAM, 0);
  sockaddr_un a{};
  a.sun_family = AF_UNIX;
  std::strncpy(a.sun_path, socket_.c_str(), sizeof a.sun_path - 1);
  ASSERT_EQ(connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  std::string buf;
  auto request = [&](const std::string& line) {
    std::size_t off = 0;
    while (off < line.size()) {
      const ssize_t n = send(fd, line.data() + off, line.size() - off, MSG_NOSIGNAL);
      if (n <= 0) break;
      off += static_cast<std::size_t>(n);
    }
    while (buf.find('\n') == std::string::npos) {
      pollfd p{fd, POLLIN, 0};
      if (poll(&p, 1, 5000) <= 0) return Json();
      char tmp[4096];
      const ssize_t n = read(fd, tmp, sizeof tmp);
      if (n <= 0) return Json();
      buf.append(tmp, static_cast<std::size_t>(n));
    }
    const auto pos = buf.find('\n');
    const Json j = Json::parse(buf.substr(0, pos));
    buf.erase(0, pos + 1);
    return j;
  };
  for (const char* bad : {"not json\n", "[1,2]\n", "{\"cmd\": 5}\n", "{\"cmd\": \"fly\"}\n",
                          "{\"cmd\": \"run\"}\n", "{\"cmd\": \"run\", \"test\": {\"name\": 1}}\n",
                          "{\"cmd\": \"get\", \"run_id\": \"../../etc\"}\n"}) {
    const Json r = request(bad);
    ASSERT_TRUE(r.is_object()) << bad;
    EXPECT_FALSE(r["ok"].get<bool>()) << bad;
    EXPECT_FALSE(r["error"].get<std::string>().empty()) << bad;
  }
  EXPECT_TRUE(request("{\"cmd\": \"status\"}\n")["ok"].get<bool>());
  // Oversized: an error, then the connection closes; a new one is served.
  const Json big = request(std::string(2 << 20, 'x') + "\n");
  ASSERT_TRUE(big.is_object());
  EXPECT_NE(big["error"].get<std::string>().find("longer than"), std::string::npos);
  close(fd);
  EXPECT_EQ(status()["state"], "idle");
}

// benchsim's magic holding registers (sim/sim_table_server.h): inject `what` now.
void inject(const Json& endpoints, int what, int ms_register, int ms) {
  ModbusClient m(endpoints);
  ASSERT_EQ(modbus_write_register(m.ctx(), ms_register, static_cast<std::uint16_t>(ms)), 1);
  ASSERT_EQ(modbus_write_register(m.ctx(), 100, static_cast<std::uint16_t>(what)), 1);
  (void)m.input("state");  // the injection acts after the next request
}

// The abort paths a bench meets without anyone pressing anything: the table's controller hangs
// (its heartbeat freezes while Modbus still answers), and the IMU stops talking. Each ends the
// run as a fault with the table stopped and the data kept, and the daemon runs the next test.
TEST_F(DaemonTest, LostTableHeartbeatStopsTheRunAsAFault) {
  const std::string test = write_test(shipped_test());
  const Cmd started = cli("run " + test + " --json");
  ASSERT_EQ(started.code, 0) << started.err;
  const std::string run_id = Json::parse(started.out)["run_id"];
  ASSERT_TRUE(wait_status([](const Json& s) { return s["state"] == "sweeping"; }, 10000));
  inject(bench_->endpoints(), 5, 103, 3000);  // heartbeat frozen for 3 s
  ASSERT_TRUE(wait_status([](const Json& s) { return !s["active"].get<bool>(); }, 15000));
  const Json report = Json::parse(std::ifstream(runs() / run_id / "report.json"));
  EXPECT_EQ(report["state"], "fault");
  EXPECT_NE(report["reason"].get<std::string>().find("heartbeat"), std::string::npos)
      << report["reason"];
  EXPECT_NE(table("state"), 1.0) << "the table is not running";
  const std::string events = slurp(runs() / run_id / "events.jsonl");
  EXPECT_NE(events.find("table_abort"), std::string::npos) << events;
  EXPECT_NE(events.find("table_stopped"), std::string::npos);
  EXPECT_TRUE(fs::file_size(runs() / run_id / "streams" / "imu.sbs") > 64);
  std::this_thread::sleep_for(std::chrono::milliseconds(3000));  // the freeze is over
  const Cmd next = cli("run " + test + " --wait");
  EXPECT_EQ(next.code, 0) << next.out << next.err << slurp(dir_.path() / "daemon.log");
}

TEST_F(DaemonTest, LostImuStreamStopsTheTableAndTheRunAsAFault) {
  const std::string test = write_test(shipped_test());
  const Cmd started = cli("run " + test + " --json");
  ASSERT_EQ(started.code, 0) << started.err;
  const std::string run_id = Json::parse(started.out)["run_id"];
  ASSERT_TRUE(wait_status([](const Json& s) { return s["state"] == "sweeping"; }, 10000));
  std::this_thread::sleep_for(std::chrono::milliseconds(1000));  // a second of data recorded
  inject(bench_->endpoints(), 6, 104, 2000);                     // the IMU sends nothing for 2 s
  ASSERT_TRUE(wait_status([](const Json& s) { return !s["active"].get<bool>(); }, 15000));
  const Json report = Json::parse(std::ifstream(runs() / run_id / "report.json"));
  EXPECT_EQ(report["state"], "fault");
  EXPECT_NE(report["reason"].get<std::string>().find("IMU stream lost"), std::string::npos)
      << report["reason"];
  EXPECT_NE(table("state"), 1.0) << "the table is not running";
  const std::string events = slurp(runs() / run_id / "events.jsonl");
  EXPECT_NE(events.find("stream_lost"), std::string::npos) << events;
  EXPECT_NE(events.find("table_stopped"), std::string::npos);
  const auto imu = sweepbench::daemon::read_rate_stream((runs() / run_id / "streams" / "imu.sbs").string());
  EXPECT_TRUE(imu.report.complete) << imu.report.problem;
  EXPECT_GT(imu.samples.size(), 200u) << "what came before the loss is kept";
  std::this_thread::sleep_for(std::chrono::milliseconds(2000));  // the IMU talks again
  const Cmd next = cli("run " + test + " --wait");
  EXPECT_EQ(next.code, 0) << next.out << next.err << slurp(dir_.path() / "daemon.log");
}

// benchsim's magic re-mount (sim/sim_table_server.h inject 7): the operator turns the IMU so
// that `axis` (0 x, 1 y, 2 z) is aligned with the table with `sign`.
void remount(const Json& endpoints, int axis, int sign) {
  ModbusClient m(endpoints);
  const std::uint16_t regs[2] = {static_cast<std::uint16_t>(axis),
                                 static_cast<std::uint16_t>(sign > 0 ? 1 : 0)};
  ASSERT_EQ(modbus_write_registers(m.ctx(), 105, 2, regs), 2);
  ASSERT_EQ(modbus_write_register(m.ctx(), 100, 7), 1);
  (void)m.input("state");
}

// Issue 5: a three-axis acceptance test. The IMU has 2 % cross-axis coupling; the plan measures
// x+, y- and z+, the operator re-mounts the IMU (benchsim's magic register) and confirms between
// steps. Each step is analysed on its own axis against the truth, and the two others' response
// is reported as coupling: 2 % of the table rate times the channel's |T(f)| (sim/imu_model.h).
// |measured coupling - truth|, % of the table rate: the sensitive axis' 0.05 dB bound (0.58 %
// relative) applied to the 2 % ratio, which goes through the same analysis and the same chain
// and here (no IMU noise) meets the same reference noise. Measured: <= 0.0003 %.
constexpr double kCouplingTolerancePct = 0.012;

class DaemonThreeAxisTest : public DaemonTest {
 protected:
  Json base_scenario() const override {
    Json sc = scenario();
    sc["imu"]["cross_axis"] = {{"coupling", 0.02}};
    return sc;
  }
  void run_three_axes();
};

void DaemonThreeAxisTest::run_three_axes() {
  Json t = Json::parse(
      std::ifstream(std::string(SWEEPBENCH_SOURCE_DIR) + "/config/tests/sim-three-axis.json"));
  const Cmd started = cli("run " + write_test(t) + " --json");
  ASSERT_EQ(started.code, 0) << started.err;
  const std::string run_id = Json::parse(started.out)["run_id"];
  const int axes[3] = {0, 1, 2};
  const int signs[3] = {1, -1, 1};
  for (int k = 1; k < 3; ++k) {
    ASSERT_TRUE(wait_status([](const Json& s) { return s["awaiting_confirm"].get<bool>(); }, 30000))
        << "step " << k + 1 << " never waited for confirmation\n"
        << slurp(dir_.path() / "daemon.log");
    EXPECT_EQ(status()["state"], "arming");
    remount(bench_->endpoints(), axes[k], signs[k]);
    ASSERT_EQ(cli("confirm").code, 0);
    ASSERT_TRUE(
        wait_status([](const Json& s) { return !s["awaiting_confirm"].get<bool>(); }, 5000));
  }
  ASSERT_TRUE(wait_status([](const Json& s) { return !s["active"].get<bool>(); }, 30000));
  const fs::path run = runs() / run_id;
  const Json report = Json::parse(std::ifstream(run / "report.json"));
  ASSERT_EQ(report["verdict"], "pass") << report["reason"] << " " << report.dump().substr(0, 3000);
  ASSERT_EQ(report["steps"].size(), 3u);

  const Json truth = Json::parse(std::ifstream(bench_->endpoints()["truth"].get<std::string>()));
  const char* names[3] = {"x", "y", "z"};
  for (int k = 0; k < 3; ++k) {
    const Json& step = report["steps"][static_cast<std::size_t>(k)];
    SCOPED_TRACE(std::string("step ") + names[k]);
    EXPECT_EQ(step["axis"], names[k]);
    EXPECT_EQ(step["sign"], signs[k]);
    for (const auto& v : step["verdicts"]) EXPECT_TRUE(v["pass"].get<bool>()) << v.dump();
    // The sensitive axis, sign applied, against the truth (ShortSweepReachesPassVerdict's bounds).
    double max_mag = 0, max_phase = 0;
    int checked = 0;
    for (const auto& p : step["points"]) {
      const double f = p["f_hz"];
      if (f < 8 || f > 35) continue;
      max_mag =
          std::max(max_mag, std::abs(p["mag_db"].get<double>() -
                                     sweepbench::testing::truth_at(truth["points"], f, "mag_db")));
      const double phase_err = p["phase_deg"].get<double>() -
                               sweepbench::testing::truth_at(truth["points"], f, "phase_deg");
      max_phase = std::max(max_phase, std::abs(phase_err));
      EXPECT_LE(std::abs(phase_err), 360 * f * 0.6e-3 + 0.3) << f;
      ++checked;
    }
    EXPECT_GT(checked, 50);
    EXPECT_LT(max_mag, 0.05);
    // The two other axes: 2 % of the table rate through the same chain.
    ASSERT_TRUE(step["coupling"].is_object()) << step.dump().substr(0, 1000);
    EXPECT_EQ(step["coupling"].size(), 2u);
    for (int other = 0; other < 3; ++other) {
      if (other == k) continue;
      const Json& c = step["coupling"][names[other]];
      ASSERT_TRUE(c.is_object()) << names[other];
      EXPECT_EQ(c["resolved_points"], c["points"]) << c["statement"];
      double max_err_pct = 0;
      int n = 0;
      const Json& curve = c["curve"];
      for (std::size_t i = 0; i < curve["f_hz"].size(); ++i) {
        const double f = curve["f_hz"][i];
        if (f < 8 || f > 35) continue;
        const double want =
            2.0 * std::pow(10.0, sweepbench::testing::truth_at(truth["points"], f, "mag_db") / 20);
        max_err_pct = std::max(max_err_pct, std::abs(curve["ratio_pct"][i].get<double>() - want));
        ++n;
      }
      EXPECT_GT(n, 50);
      EXPECT_LT(max_err_pct, kCouplingTolerancePct) << names[other];
      for (const auto& a : c["at"]) {
        const double f = a["f_hz"];
        ASSERT_TRUE(a["resolved"].get<bool>()) << a.dump();
        EXPECT_NEAR(
            a["ratio_pct"].get<double>(),
            2.0 * std::pow(10.0, sweepbench::testing::truth_at(truth["points"], f, "mag_db") / 20),
            kCouplingTolerancePct)
            << f;
        EXPECT_NEAR(a["ratio_db"].get<double>(),
                    20 * std::log10(a["ratio_pct"].get<double>() / 100), 1e-3);
      }
      ASSERT_TRUE(c["max"].is_object());
      EXPECT_NEAR(c["max"]["ratio_pct"].get<double>(), 2.0, 0.05) << c["statement"];
      std::printf(
          "step %s, coupling of %s: max |ratio - truth| %.4f %% (8-35 Hz, %d points); "
          "%s; noise floor %.2g %%\n",
          names[k], names[other], max_err_pct, n, c["statement"].get<std::string>().c_str(),
          c["noise_floor_pct"].get<double>());
    }
    std::printf("step %s: max |mag err| %.4f dB, max |phase err| %.4f deg (8-35 Hz)\n", names[k],
                max_mag, max_phase);
    EXPECT_TRUE(fs::exists(run / (std::string("step") + std::to_string(k + 1) + "-" + names[k]) /
                           "bode.csv"));
  }
  const std::string html = slurp(run / "report.html");
  EXPECT_NE(html.find("Cross-axis coupling"), std::string::npos);
}

TEST_F(DaemonThreeAxisTest, ThreeAxesWithConfirmationReportCrossAxisCoupling) {
  run_three_axes();
}

class DaemonCanThreeAxisTest : public DaemonThreeAxisTest {
 protected:
  const char* bench_file() const override { return "sim-can.json"; }
  Json transports() const override { return Json::parse(R"({"iio": {}, "imu_can": {}})"); }
};

TEST_F(DaemonCanThreeAxisTest, ThreeAxesOverCanWithConfirmationReportCrossAxisCoupling) {
  run_three_axes();
}

// Issue 6: the phase is the IMU's, not the bench's. Through the daemon with the strobe, against
// the exact truth: an IMU clock off by +-100 ppm and by 150 s (so its 16-bit counter wraps
// mid-sweep), transport latency 3 or 5 ms with 1 or 0.1 ms of one-sided jitter, an ADC clock
// 50 ppm off. The sweep reaches the IMU's -3 dB bandwidth; bounds: bandwidth within 0.05 %,
// phase there within 0.1 deg.
struct TimingCase {
  const char* name;
  const char* bench;
  double imu_drift_ppm;
  double imu_latency_s;
  double imu_jitter_s;      // +-: the spread is twice this
  // The bench config's imu.latency_s: the strobe matcher needs the least latency within one
  // strobe period (2.5 ms) above it (drivers/strobe_matcher.h); calibration finds it.
  double latency_hint_s;
};
void PrintTo(const TimingCase& c, std::ostream* os) { *os << c.name; }

class DaemonTimingTest : public DaemonTest, public ::testing::WithParamInterface<TimingCase> {
 protected:
  const char* bench_file() const override { return GetParam().bench; }
  Json transports() const override {
    Json t = Json::parse(R"({"iio": {}, "gpio": {}})");
    if (std::string(GetParam().bench).find("can") != std::string::npos) t["imu_can"] = Json::object();
    return t;
  }
  Json gpio() const override { return Json::parse(R"({"imu_strobe": true})"); }
  Json base_scenario() const override {
    Json sc = Json::parse(std::ifstream(std::string(SWEEPBENCH_SOURCE_DIR) +
                                        "/sim/scenarios/physics-short.json"));
    sc["name"] = std::string("timing-") + GetParam().name;
    sc["table"]["limits"] = {{"max_angle_deg", 5}, {"max_rate_dps", 300},
                             {"max_accel_dps2", 100000}, {"f_max_hz", 200}};
    sc["imu"]["clock"] = {{"offset_s", -150.0}, {"drift_ppm", GetParam().imu_drift_ppm}};
    sc["imu"]["latency_s"] = GetParam().imu_latency_s;
    sc["imu"]["jitter_s"] = GetParam().imu_jitter_s;
    sc["reference"]["clock"] = {{"offset_s", 0.0}, {"drift_ppm", 50.0}};
    return sc;
  }
  void adjust_bench(Json& b) const override {
    b["imu"]["latency_s"] = GetParam().latency_hint_s;
    // physics-short's ADC reads 0.2 deg per volt: the bench must say so, or the reference reads
    // 5x the table's motion (the tracking-error check calls such a step invalid).
    b["adc"]["gain_deg_per_v"] = 0.2;
  }

  Json sweep_test() const {
    Json t = shipped_test();
    t["name"] = "timing-2-150";
    t["sweep"] = {{"law", "log"}, {"f_start_hz", 2}, {"f_end_hz", 150}, {"duration_s", 12},
                  {"preroll_s", 1.5}, {"postroll_s", 0.5}};
    t["amplitude"] = {{"value", 20}, {"unit", "deg/s"}};
    t["analysis"] = {{"f_min_hz", 4}, {"f_max_hz", 140}, {"points", 300},
                     {"method", "same_instant"}};
    t["limits"] = {{"min_bandwidth_hz", 100}};
    return t;
  }
};

TEST_P(DaemonTimingTest, StrobeKeepsBandwidthAndPhaseExactThroughDriftLatencyAndWrap) {
  const Cmd c = cli("run " + write_test(sweep_test()) + " --wait --json");
  ASSERT_EQ(c.code, 0) << c.out << c.err << slurp(dir_.path() / "daemon.log");
  const fs::path run = Json::parse(c.out)["run_dir"].get<std::string>();
  const Json report = Json::parse(std::ifstream(run / "report.json"));
  const Json& step = report["steps"][0];
  EXPECT_EQ(step["time_source"]["response"], "strobe");
  sweepbench::testing::expect_strobe_counters_sane(step["counters"]["strobe"]);
  EXPECT_LT(sweepbench::testing::unmatched_share_in_recording(run / "streams" / "imu.sbs"), 0.01);
  EXPECT_EQ(step["counters"]["imu"]["lost_samples"], 0);

  // The exact truth of the IMU alone, by the same definitions (dsp/bode_metrics.h).
  const auto sc = sweepbench::sim::load_scenario((dir_.path() / "scenario.json").string());
  const sweepbench::sim::ImuSimulator imu(sc.imu, sc.table_motion().rate_signal(), 0, 0.0);
  const sweepbench::dsp::FrequencyResponse h = [&imu](double f) { return imu.chain().response(f); };
  ASSERT_FALSE(step["bandwidth_hz"].is_null()) << step.dump().substr(0, 2000);
  const double true_lf_db = sweepbench::dsp::exact_low_frequency_gain_db(
      h, step["low_frequency_hz"].get<std::vector<double>>());
  const auto true_bw = sweepbench::dsp::exact_bandwidth_hz(h, true_lf_db, 2.0, 150.0);
  ASSERT_TRUE(true_bw.has_value());
  const double f0 = step["points"][0]["f_hz"];
  const double true_phase_bw =
      sweepbench::dsp::exact_unwrapped_phase_deg(h, f0, std::vector<double>{*true_bw})[0];
  const double bw = step["bandwidth_hz"];
  const double phase_bw = step["phase_at_bandwidth_deg"];
  const double bw_err_pct = 100.0 * (bw / *true_bw - 1.0);
  std::printf("timing case %s: bandwidth %.4f Hz vs true %.4f Hz (%+.4f %%), phase there "
              "%.4f vs %.4f deg (%+.4f deg); IMU clock fitted at %.6f Hz\n",
              GetParam().name, bw, *true_bw, bw_err_pct, phase_bw, true_phase_bw,
              phase_bw - true_phase_bw, step["streams"]["response"]["rate_hz"].get<double>());
  EXPECT_LE(std::abs(bw_err_pct), 0.05);
  EXPECT_LE(std::abs(phase_bw - true_phase_bw), 0.1);

  // The report states the timing: basis per stream, the fitted drifts (benchsim's clocks) and
  // the phase sigma the clock models leave at the bandwidth.
  const Json& resp = step["streams"]["response"];
  const Json& ref = step["streams"]["reference"];
  EXPECT_EQ(resp["time_basis"], "strobe");
  EXPECT_EQ(ref["time_basis"], "iio_timestamp");
  ASSERT_TRUE(resp["drift_ppm"].is_number()) << resp.dump();
  EXPECT_NEAR(resp["drift_ppm"].get<double>(), GetParam().imu_drift_ppm, 0.5);
  ASSERT_TRUE(ref["drift_ppm"].is_number()) << ref.dump();
  EXPECT_NEAR(ref["drift_ppm"].get<double>(), 50.0, 0.5);
  ASSERT_TRUE(step["timing_phase_sigma_at_bandwidth_deg"].is_number())
      << step["streams"].dump() << " " << step["timing_phase_sigma_at_bandwidth_deg"].dump();
  EXPECT_LT(step["timing_phase_sigma_at_bandwidth_deg"].get<double>(), 0.01);
  std::printf("  fitted drift: IMU %+.3f ppm, ADC %+.3f ppm; timing phase sigma at the "
              "bandwidth %.2g deg\n",
              resp["drift_ppm"].get<double>(), ref["drift_ppm"].get<double>(),
              step["timing_phase_sigma_at_bandwidth_deg"].get<double>());
  const std::string html = slurp(run / "report.html");
  EXPECT_NE(html.find("time basis"), std::string::npos);
  EXPECT_NE(html.find("Phase sigma the clock models leave"), std::string::npos);
}

INSTANTIATE_TEST_SUITE_P(
    Cases, DaemonTimingTest,
    ::testing::Values(
        TimingCase{"serial_plus100ppm_3ms_1ms", "sim-serial-strobe.json", 100.0, 0.003, 0.0005,
                   0.002},
        TimingCase{"can_minus100ppm_5ms_0p1ms", "sim-can-strobe.json", -100.0, 0.005, 0.00005,
                   0.004}),
    [](const ::testing::TestParamInfo<TimingCase>& param_info) {
      return std::string(param_info.param.name);
    });

// The same acceptance run with the IMU on CAN (benchsim's SOCK_SEQPACKET stand-in for SocketCAN).
class DaemonCanTest : public DaemonTest {
 protected:
  const char* bench_file() const override { return "sim-can.json"; }
  Json transports() const override { return Json::parse(R"({"iio": {}, "imu_can": {}})"); }
};

TEST_F(DaemonCanTest, ShortSweepOverCanReachesPassVerdict) {
  const Cmd c = cli("run " + write_test(shipped_test()) + " --wait --json");
  ASSERT_EQ(c.code, 0) << c.out << c.err << slurp(dir_.path() / "daemon.log");
  const fs::path run = Json::parse(c.out)["run_dir"].get<std::string>();
  const Json report = Json::parse(std::ifstream(run / "report.json"));
  EXPECT_EQ(report["verdict"], "pass");
  EXPECT_EQ(report["steps"][0]["time_source"]["response"], "kernel");
  EXPECT_EQ(report["steps"][0]["counters"]["imu"]["lost_samples"], 0);
}

// The same run on a real SocketCAN interface: benchsim sends the IMU's frames on it as a node
// on the bus would; the daemon reads them through AF_CAN (kernel filter and receive stamps).
// Runs in scripts/vm-test.sh's VM (SWEEPBENCH_VCAN=vcan0, Debian's kernel); skipped elsewhere.
class DaemonSocketCanTest : public DaemonTest {
 protected:
  void SetUp() override {
    if (std::getenv("SWEEPBENCH_VCAN") == nullptr)
      GTEST_SKIP() << "SWEEPBENCH_VCAN is not set (scripts/vm-test.sh sets it)";
    DaemonTest::SetUp();
  }
  const char* bench_file() const override { return "sim-socketcan.json"; }
  Json transports() const override {
    Json t = Json::parse(R"({"iio": {}, "imu_can": {}})");
    t["imu_can"]["interface"] = std::getenv("SWEEPBENCH_VCAN");
    return t;
  }
};

TEST_F(DaemonSocketCanTest, ShortSweepOverVcanReachesPassVerdictWithinTheCanBounds) {
  const Cmd c = cli("run " + write_test(shipped_test()) + " --wait --json");
  ASSERT_EQ(c.code, 0) << c.out << c.err << slurp(dir_.path() / "daemon.log");
  const fs::path run = Json::parse(c.out)["run_dir"].get<std::string>();
  const Json report = Json::parse(std::ifstream(run / "report.json"));
  EXPECT_EQ(report["verdict"], "pass");
  const Json& step = report["steps"][0];
  EXPECT_EQ(step["time_source"]["response"], "kernel");
  EXPECT_EQ(step["counters"]["imu"]["lost_samples"], 0);
  EXPECT_EQ(step["counters"]["imu"]["unknown_ids"], 0) << "the kernel filter passes only ours";
  // Against benchsim's truth, with the bounds of the SEQPACKET capture (tests/e2e/
  // test_capture.cpp): magnitude 0.05 dB; the phase of an arrival-timed stream within
  // 360 f 0.6 ms + 0.3 deg.
  const Json truth = Json::parse(std::ifstream(bench_->endpoints()["truth"].get<std::string>()));
  double max_mag = 0, max_phase_excess = -1e9;
  int checked = 0;
  for (const auto& p : step["points"]) {
    const double f = p["f_hz"];
    if (f < 8 || f > 35) continue;
    max_mag = std::max(max_mag, std::abs(p["mag_db"].get<double>() -
                                         sweepbench::testing::truth_at(truth["points"], f, "mag_db")));
    const double phase_err =
        p["phase_deg"].get<double>() - sweepbench::testing::truth_at(truth["points"], f, "phase_deg");
    max_phase_excess = std::max(max_phase_excess, std::abs(phase_err) - (360 * f * 0.6e-3 + 0.3));
    ++checked;
  }
  std::printf("daemon run over %s: %d points 8-35 Hz, max |mag err| %.4f dB, phase within its "
              "bound by %.3f deg\n",
              std::getenv("SWEEPBENCH_VCAN"), checked, max_mag, -max_phase_excess);
  EXPECT_GT(checked, 50);
  EXPECT_LT(max_mag, 0.05);
  EXPECT_LE(max_phase_excess, 0.0);
}

// The bench with benchsim's GPIO: IMU samples timed by their strobe edges, the e-stop wired.
class DaemonStrobeTest : public DaemonTest {
 protected:
  const char* bench_file() const override { return "sim-serial-strobe.json"; }
  Json transports() const override { return Json::parse(R"({"iio": {}, "gpio": {}})"); }
  Json gpio() const override { return Json::parse(R"({"imu_strobe": true})"); }

  // Presses the e-stop as the operator would: another client on benchsim's GPIO socket.
  void press_estop() {
    const std::string path = bench_->endpoints()["gpio_socket"];
    const int fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::strncpy(a.sun_path, path.c_str(), sizeof a.sun_path - 1);
    ASSERT_EQ(connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0) << path;
    const std::string cmd = "{\"cmd\":\"press\",\"line\":\"estop\"}\n";
    ASSERT_EQ(write(fd, cmd.data(), cmd.size()), static_cast<ssize_t>(cmd.size()));
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    close(fd);
  }
};

TEST_F(DaemonStrobeTest, StrobeTimedRunReadsThePhaseOfTheImuAlone) {
  const Cmd c = cli("run " + write_test(shipped_test()) + " --wait --json");
  ASSERT_EQ(c.code, 0) << c.out << c.err << slurp(dir_.path() / "daemon.log");
  const fs::path run = Json::parse(c.out)["run_dir"].get<std::string>();
  const Json report = Json::parse(std::ifstream(run / "report.json"));
  EXPECT_EQ(report["verdict"], "pass");
  const Json& step = report["steps"][0];
  EXPECT_EQ(step["time_source"]["response"], "strobe");
  const Json& strobe = step["counters"]["strobe"];
  sweepbench::testing::expect_strobe_counters_sane(strobe);
  EXPECT_LT(sweepbench::testing::unmatched_share_in_recording(run / "streams" / "imu.sbs"), 0.01);
  // Timed by the strobe, the phase is the IMU's alone: truth.json "imu_points", no transport
  // latency, within the accuracy suite's 0.1 deg.
  const Json truth = Json::parse(std::ifstream(bench_->endpoints()["truth"].get<std::string>()));
  double max_mag = 0, max_phase = 0;
  int checked = 0;
  for (const auto& p : step["points"]) {
    const double f = p["f_hz"];
    if (f < 8 || f > 35) continue;
    max_mag = std::max(max_mag, std::abs(p["mag_db"].get<double>() -
                                         sweepbench::testing::truth_at(truth["imu_points"], f, "mag_db")));
    max_phase = std::max(max_phase, std::abs(p["phase_deg"].get<double>() -
                                             sweepbench::testing::truth_at(truth["imu_points"], f, "phase_deg")));
    ++checked;
  }
  std::printf("strobe-timed daemon run: %d points 8-35 Hz, max |mag err| %.4f dB, "
              "max |phase err| %.4f deg\n", checked, max_mag, max_phase);
  EXPECT_GT(checked, 50);
  EXPECT_LT(max_mag, 0.05);
  EXPECT_LE(max_phase, 0.1);
}

TEST_F(DaemonStrobeTest, EstopEdgeMidSweepStopsTableAndAbortsTheRun) {
  const std::string test = write_test(shipped_test());
  const Cmd started = cli("run " + test + " --json");
  ASSERT_EQ(started.code, 0) << started.err;
  const std::string run_id = Json::parse(started.out)["run_id"];
  ASSERT_TRUE(wait_status([](const Json& s) { return s["state"] == "sweeping"; }, 10000));
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  press_estop();
  ASSERT_TRUE(wait_status([](const Json& s) { return !s["active"].get<bool>(); }, 10000));
  EXPECT_NE(table("state"), 1.0) << "the table is not running";
  const Json report = Json::parse(std::ifstream(runs() / run_id / "report.json"));
  EXPECT_EQ(report["state"], "aborted");
  EXPECT_EQ(report["verdict"], "error");
  EXPECT_EQ(report["reason"], "e-stop pressed");
  const std::string events = slurp(runs() / run_id / "events.jsonl");
  EXPECT_NE(events.find("\"estop\""), std::string::npos) << events;
  EXPECT_NE(events.find("table_stopped"), std::string::npos);
  EXPECT_TRUE(fs::file_size(runs() / run_id / "streams" / "imu.sbs") > 64);
  EXPECT_EQ(report["steps"][0]["counters"]["estop"]["trips"], 1);

  // The daemon serves the next request. The table stays e-stopped until someone resets it at
  // the bench (the daemon never clears an e-stop by itself): the next run is refused, then
  // runs once the table is reset.
  EXPECT_EQ(status()["state"], "idle");
  const Cmd refused = cli("run " + test + " --wait");
  EXPECT_NE(refused.code, 0) << refused.out;
  std::printf("run on the e-stopped table: exit %d: %s%s", refused.code, refused.out.c_str(),
              refused.err.c_str());
  {
    ModbusClient m(bench_->endpoints());
    m.write("command", static_cast<double>(sweepbench::drivers::TableCommand::reset_fault));
  }
  const Cmd next = cli("run " + test + " --wait");
  EXPECT_EQ(next.code, 0) << next.out << next.err;
}

}  // namespace
