// End to end, operator recovery (docs/daemon.md "Operator recovery") and the ADC as a kernel
// may present it:
// - a servo fault mid-sweep ends the run as a fault; the next run is refused up front naming
//   the table's state (no run directory); `sweepbench reset` is refused while a run is active,
//   clears the fault (recorded in the daemon's log), and the next run passes;
// - an e-stop (the table's e-stop command) is refused and cleared the same way;
// - a whole daemon run over an IIO device with kernel names (in_voltage_sampling_frequency,
//   in_voltage_scale), no timestamp channel and channels a previous user left enabled: timed by
//   its reads (docs/timing.md), it passes.
#include <gtest/gtest.h>

#include <map>

#include "tests/support/daemon_fixture.h"

namespace {

using namespace sweepbench::testing::daemon_e2e;
namespace fs = std::filesystem;
using Json = nlohmann::json;
using sweepbench::sim::testing::ModbusClient;

std::size_t run_count(const fs::path& runs) {
  std::size_t n = 0;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(runs, ec))
    if (e.is_directory()) ++n;
  return n;
}

class DaemonRecoveryTest : public DaemonTest {
 protected:
  std::string start_sweeping_run() {
    const Cmd started = cli("run " + write_test(shipped_test()) + " --json");
    EXPECT_EQ(started.code, 0) << started.err;
    if (started.code != 0) return "";
    const std::string run_id = Json::parse(started.out)["run_id"];
    EXPECT_TRUE(wait_status([](const Json& s) { return s["state"] == "sweeping"; }, 15000));
    return run_id;
  }
  void wait_idle() {
    ASSERT_TRUE(wait_status([](const Json& s) { return !s["active"].get<bool>(); }, 30000));
  }
  // A run refused up front: exit 2, the reason on stderr, no run directory.
  void expect_run_refused(const std::string& state_words) {
    const std::size_t before = run_count(runs());
    const Cmd refused = cli("run " + write_test(shipped_test()) + " --wait");
    EXPECT_EQ(refused.code, 2) << refused.out << refused.err;
    EXPECT_NE(refused.err.find("the table is " + state_words), std::string::npos) << refused.err;
    EXPECT_NE(refused.err.find("sweepbench reset"), std::string::npos) << refused.err;
    EXPECT_EQ(run_count(runs()), before) << "a refused run left a run directory";
    EXPECT_EQ(status()["state"], "idle");
  }
};

TEST_F(DaemonRecoveryTest, ServoFaultMidSweepIsRefusedUntilResetThenTheNextRunPasses) {
  const std::string run_id = start_sweeping_run();
  ASSERT_FALSE(run_id.empty());
  // Refused while the run is active, and the run goes on.
  const Cmd during = cli("reset");
  EXPECT_EQ(during.code, 2);
  EXPECT_NE(during.err.find("reset: refused: run " + run_id + " is active"), std::string::npos)
      << during.err;
  EXPECT_EQ(status()["state"], "sweeping");

  {
    ModbusClient m(bench_->endpoints());
    ASSERT_EQ(modbus_write_register(m.ctx(), 100, 4), 1);  // benchsim: servo fault now
    (void)m.input("state");
  }
  wait_idle();
  const Json report = Json::parse(std::ifstream(runs() / run_id / "report.json"));
  EXPECT_EQ(report["state"], "fault");
  EXPECT_EQ(table("state"), 3.0);
  EXPECT_EQ(table("fault_code"), 7.0);

  expect_run_refused("fault (fault_code 7 servo_fault)");

  const Cmd reset = cli("reset");
  ASSERT_EQ(reset.code, 0) << reset.out << reset.err;
  EXPECT_NE(reset.out.find("table reset: fault (fault_code 7 servo_fault) -> idle (fault_code 0 "
                           "none)"),
            std::string::npos)
      << reset.out;
  EXPECT_EQ(table("state"), 0.0);
  EXPECT_EQ(table("fault_code"), 0.0);
  const std::string log = slurp(dir_.path() / "daemon.log");
  EXPECT_NE(log.find("reset by uid " + std::to_string(getuid())), std::string::npos) << log;
  EXPECT_NE(log.find("the table was fault (fault_code 7 servo_fault); reset_fault sent, now idle"),
            std::string::npos)
      << log;

  const Cmd next = cli("run " + write_test(shipped_test()) + " --wait");
  EXPECT_EQ(next.code, 0) << next.out << next.err << slurp(dir_.path() / "daemon.log");
}

TEST_F(DaemonRecoveryTest, EstopIsRefusedUntilResetAndAResetWithNothingToClearSaysSo) {
  {
    ModbusClient m(bench_->endpoints());
    m.write(sweepbench::drivers::table_points::command, 4);  // the table's e-stop
    ASSERT_EQ(m.wait_state(4, std::chrono::milliseconds(2000)), 4);
  }
  expect_run_refused("e-stopped (fault_code 6 estop)");
  {
    const Cmd refused = cli("run " + write_test(shipped_test()) + " --json");
    EXPECT_NE(refused.err.find("release the e-stop"), std::string::npos) << refused.err;
  }

  const Cmd reset = cli("reset --json");
  ASSERT_EQ(reset.code, 0) << reset.out << reset.err;
  const Json r = Json::parse(reset.out);
  EXPECT_EQ(r["before"]["state"], "estopped");
  EXPECT_EQ(r["before"]["fault"], "estop");
  EXPECT_EQ(r["after"]["state"], "idle");
  EXPECT_TRUE(r["reset_sent"].get<bool>());
  EXPECT_EQ(table("state"), 0.0);

  const Cmd again = cli("reset");
  EXPECT_EQ(again.code, 0) << again.err;
  EXPECT_NE(again.out.find("table idle (fault_code 0 none): nothing to reset"), std::string::npos)
      << again.out;

  // Runs are accepted again (the run's own end is not what this test is about).
  const std::string run_id = start_sweeping_run();
  ASSERT_FALSE(run_id.empty());
  EXPECT_EQ(cli("abort").code, 0);
  wait_idle();
}

// The kernel's names and no timestamp channel: benchsim presents in_voltage_sampling_frequency,
// in_voltage_scale, no in_timestamp, and two extra channels enabled; the daemon reads the
// frequency and scale by those names, disables the extras, and times the ADC by its reads.
class DaemonKernelIioTest : public DaemonTest {
 protected:
  Json transports() const override {
    return Json::parse(R"({"iio": {"timestamp": false,
                                   "sampling_frequency_attr": "in_voltage_sampling_frequency",
                                   "scale_attr": "in_voltage_scale", "extra_channels": 2}})");
  }
};

TEST_F(DaemonKernelIioTest, ARunWithoutATimestampChannelIsTimedByReadsAndPasses) {
  const Cmd run = cli("run " + write_test(shipped_test()) + " --wait --json");
  ASSERT_EQ(run.code, 0) << run.out << run.err << slurp(dir_.path() / "daemon.log");
  std::string run_id;
  for (const auto& e : fs::directory_iterator(runs())) run_id = e.path().filename().string();
  const Json report = Json::parse(std::ifstream(runs() / run_id / "report.json"));
  EXPECT_EQ(report["verdict"], "pass");
  const Json& ref = report["steps"][0]["streams"]["reference"];
  EXPECT_EQ(ref["time_basis"], "host_arrival") << ref.dump();
  EXPECT_NEAR(ref["rate_hz"].get<double>(), 2000.0, 2.0) << ref.dump();
  const Json config = Json::parse(std::ifstream(runs() / run_id / "config.json"));
  EXPECT_EQ(config["bench"]["adc"]["timestamp"], "auto");
  const std::string iio_dir = bench_->endpoints()["iio_dir"];
  EXPECT_EQ(slurp(fs::path(iio_dir) / "scan_elements" / "in_voltage1_en"), "0\n");
  EXPECT_EQ(slurp(fs::path(iio_dir) / "scan_elements" / "in_voltage0_en"), "1\n");
}

}  // namespace

namespace {

// `sweepbench table-check` as an operator runs it: refused while the bench's daemon owns the
// table, then, with the daemon stopped, benchsim's table conforms to every rule.
class TableCheckCli : public DaemonTest {
 protected:
  Cmd table_check(const std::string& extra) {
    const auto out = dir_.path() / "tc.out", err = dir_.path() / "tc.err";
    const std::string cmd = "timeout 60 " + kBin + "sweepbench table-check --bench " +
                            (dir_.path() / "bench.json").string() + " " + extra + " > " +
                            out.string() + " 2> " + err.string();
    const int rc = std::system(cmd.c_str());
    return {WIFEXITED(rc) ? WEXITSTATUS(rc) : -1, slurp(out), slurp(err)};
  }
};

TEST_F(TableCheckCli, RefusedWhileTheDaemonOwnsTheBenchThenBenchsimConforms) {
  const Cmd refused = table_check("");
  EXPECT_EQ(refused.code, 2) << refused.out << refused.err;
  EXPECT_NE(refused.err.find("sweepbenchd owns this bench"), std::string::npos) << refused.err;
  ASSERT_EQ(stop_daemon(SIGTERM), 0);

  const Cmd text = table_check("");
  EXPECT_EQ(text.code, 0) << text.out << text.err;
  EXPECT_NE(text.out.find("the table conforms to docs/table-interface.md"), std::string::npos)
      << text.out;
  EXPECT_NE(text.out.find("pass     command_reads_back_0"), std::string::npos) << text.out;
  EXPECT_EQ(text.out.find("FAIL"), std::string::npos) << text.out;

  const Cmd json = table_check("--json --skip-estop");
  ASSERT_EQ(json.code, 0) << json.out << json.err;
  const Json r = Json::parse(json.out);
  EXPECT_TRUE(r["conforms"].get<bool>());
  std::map<std::string, std::string> outcome;
  for (const auto& rule : r["rules"]) outcome[rule["rule"]] = rule["outcome"];
  EXPECT_EQ(outcome["estop_at_rest"], "skipped");
  EXPECT_EQ(outcome["comm_loss_stops_the_table"], "pass");
  EXPECT_EQ(table("state"), 0.0);  // left at rest (idle after its last reset)
}

}  // namespace
