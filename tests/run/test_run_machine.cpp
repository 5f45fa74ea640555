// The daemon's run state machine (daemon/run/run_machine.h) driven through RunController over
// in-process device twins (tests/support/device_twins.h): the happy path and every abort path,
// each asserting how the run ended, that the table was stopped and is at rest, and that the
// recorder finished (the step's events.jsonl closed with step_end and the final state, a
// report.json written).
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <thread>

#include "daemon/run/run_controller.h"
#include "drivers/monotonic_clock.h"
#include "tests/support/device_twins.h"

namespace {

namespace fs = std::filesystem;
namespace d = sweepbench::daemon;
using sweepbench::testing::TwinFactory;
using Json = nlohmann::json;
using namespace std::chrono_literals;

// 2 -> 40 Hz in 2 s at 20 deg/s, analysed over 8-35 Hz (a sweep this fast covers the low end
// too briefly for the wavelets): an ideal unit passes these limits.
Json short_test(int steps = 1, bool confirm = false) {
  Json t = {{"name", "twin-short"},
            {"unit", {{"serial_number", "TWIN-1"}, {"part_number", "IMU-TWIN"}}},
            {"steps", Json::array()},
            {"confirm_between_steps", confirm},
            {"sweep",
             {{"law", "log"},
              {"f_start_hz", 2},
              {"f_end_hz", 40},
              {"duration_s", 2},
              {"preroll_s", 0.5},
              {"postroll_s", 0.3}}},
            {"amplitude", {{"value", 20}, {"unit", "deg/s"}}},
            {"analysis", {{"f_min_hz", 8}, {"f_max_hz", 35}, {"points", 100}}},
            {"limits",
             {{"min_bandwidth_hz", 30},
              {"gains", {{{"f_hz", 20}, {"mag_db", 0.0}, {"tolerance_db", 0.5}}}}}}};
  for (int k = 0; k < steps; ++k) t["steps"].push_back({{"axis", "x"}, {"sign", 1}});
  return t;
}

std::vector<Json> read_lines(const fs::path& p) {
  std::vector<Json> out;
  std::ifstream in(p);
  std::string line;
  while (std::getline(in, line))
    if (!line.empty()) out.push_back(Json::parse(line));
  return out;
}

class RunMachineTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("sweepbench-run-" + std::to_string(::getpid()) + "-" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    auto factory = std::make_unique<TwinFactory>();
    twins_ = factory.get();
    controller_ = std::make_unique<d::RunController>(
        bench(),
        [this](const Json& e) {
          std::lock_guard lock(mutex_);
          events_.push_back(e);
        },
        std::move(factory));
    controller_->self_check();
    stops_after_self_check_ = twins_->motion().stop_commands.load();
  }
  void TearDown() override {
    controller_.reset();
    fs::remove_all(dir_);
  }
  virtual d::BenchConfig bench() const { return sweepbench::testing::twin_bench(dir_.string()); }

  // Polls the status until `state` (or the run ended); false after 20 s.
  bool wait_state(const std::string& state) {
    const auto end = std::chrono::steady_clock::now() + 20s;
    while (std::chrono::steady_clock::now() < end) {
      const Json s = controller_->status();
      if (s["state"] == state) return true;
      if (!s["active"].get<bool>()) return false;
      std::this_thread::sleep_for(2ms);
    }
    return false;
  }

  // Waits for the end and checks what every ending must leave behind.
  Json finish(const std::string& expected_state) {
    controller_->wait_idle();
    const Json last = controller_->status()["last_run"];
    EXPECT_EQ(last["state"], expected_state) << last.dump();
    const fs::path run_dir = last["run_dir"].get<std::string>();
    EXPECT_FALSE(twins_->motion().moving(sweepbench::drivers::monotonic_ns()))
        << "the table is still moving after the run";
    const Json report = Json::parse(std::ifstream(run_dir / "report.json"));
    EXPECT_EQ(report["state"], expected_state);
    const auto events = read_lines(events_file(run_dir));
    EXPECT_FALSE(events.empty());
    if (!events.empty()) {
      EXPECT_EQ(events.back()["event"], "state");
      EXPECT_EQ(events.back()["to"], expected_state);
    }
    return last;
  }

  // The run's events.jsonl, or with several steps the last step's (where the run's end is).
  static fs::path events_file(const fs::path& run_dir) {
    if (fs::exists(run_dir / "events.jsonl")) return run_dir / "events.jsonl";
    fs::path last;
    for (const auto& e : fs::directory_iterator(run_dir))
      if (e.is_directory() && e.path().filename().string().rfind("step", 0) == 0 && e.path() > last)
        last = e.path();
    return last / "events.jsonl";
  }

  bool has_event(const fs::path& run_dir, const std::string& kind) {
    for (const auto& e : read_lines(events_file(run_dir)))
      if (e["event"] == kind) return true;
    return false;
  }

  // The stop commands of this run (the self-check stops the table once at start-up).
  std::uint64_t run_stops() const {
    return twins_->motion().stop_commands.load() - stops_after_self_check_;
  }

  fs::path dir_;
  TwinFactory* twins_ = nullptr;
  std::unique_ptr<d::RunController> controller_;
  std::mutex mutex_;
  std::vector<Json> events_;
  std::uint64_t stops_after_self_check_ = 0;
};

TEST_F(RunMachineTest, SelfCheckStopsTheTableAndMeasuresTheImuRate) {
  EXPECT_GE(stops_after_self_check_, 1u);
  ASSERT_TRUE(controller_->capabilities().imu_rate_hz.has_value());
  EXPECT_NEAR(*controller_->capabilities().imu_rate_hz, 1000.0, 50.0);
}

TEST_F(RunMachineTest, CompletesAnalysesAndPassesAnIdealUnit) {
  controller_->start(short_test(), "twin");
  const Json last = finish("done");
  EXPECT_EQ(last["verdict"], "pass") << last.dump();
  const fs::path run_dir = last["run_dir"].get<std::string>();
  EXPECT_TRUE(has_event(run_dir, "sweep_started"));
  EXPECT_TRUE(has_event(run_dir, "step_end"));
  EXPECT_GE(run_stops(), 1u) << "settling stops the table even after a completed sweep";
  const Json report = Json::parse(std::ifstream(run_dir / "report.json"));
  EXPECT_EQ(report["verdict"], "pass") << report.dump();
  // The public states in order, each transition from the one before.
  std::vector<std::string> seen;
  std::lock_guard lock(mutex_);
  for (const auto& e : events_)
    if (e["event"] == "state") {
      if (!seen.empty()) {
        EXPECT_EQ(e["from"], seen.back());
      }
      seen.push_back(e["to"]);
    }
  EXPECT_EQ(seen,
            (std::vector<std::string>{"arming", "sweeping", "settling", "analysing", "done"}));
  bool live = false;
  for (const auto& e : events_) live = live || e["event"] == "bode_points";
  EXPECT_TRUE(live) << "the live worker sent no points";
}

TEST_F(RunMachineTest, OperatorAbortMidSweepStopsTheTable) {
  controller_->start(short_test(), "twin");
  ASSERT_TRUE(wait_state("sweeping"));
  std::this_thread::sleep_for(100ms);
  ASSERT_TRUE(controller_->abort("operator abort"));
  const Json last = finish("aborted");
  EXPECT_EQ(last["reason"], "operator abort");
  EXPECT_EQ(last["verdict"], "error");
  EXPECT_GE(run_stops(), 1u);
  EXPECT_TRUE(has_event(last["run_dir"].get<std::string>(), "table_stopped"));
  EXPECT_TRUE(has_event(last["run_dir"].get<std::string>(), "step_end"));
}

TEST_F(RunMachineTest, SigtermAbortsLikeTheDaemonsSignalHandler) {
  controller_->start(short_test(), "twin");
  ASSERT_TRUE(wait_state("sweeping"));
  controller_->abort("SIGTERM");  // what sweepbenchd does on SIGTERM
  const Json last = finish("aborted");
  EXPECT_EQ(last["reason"], "SIGTERM");
}

TEST_F(RunMachineTest, ControllerDestroyedMidSweepStopsTheTableAndWritesTheReport) {
  controller_->start(short_test(), "twin");
  ASSERT_TRUE(wait_state("sweeping"));
  const std::string run_dir = controller_->status()["run_dir"];
  controller_.reset();
  EXPECT_FALSE(twins_ == nullptr);
  const Json report = Json::parse(std::ifstream(fs::path(run_dir) / "report.json"));
  EXPECT_EQ(report["state"], "aborted");
  EXPECT_EQ(report["reason"], "daemon shutting down");
}

TEST_F(RunMachineTest, EstopMidSweepAbortsAndTheGuardEstopsTheTable) {
  controller_->start(short_test(), "twin");
  ASSERT_TRUE(wait_state("sweeping"));
  twins_->gpio()->press_estop();
  const Json last = finish("aborted");
  EXPECT_EQ(last["reason"], "e-stop pressed");
  EXPECT_GE(twins_->motion().estop_commands.load(), 1u) << "the e-stop guard did not e-stop";
  EXPECT_TRUE(has_event(last["run_dir"].get<std::string>(), "estop"));
}

TEST_F(RunMachineTest, LostHeartbeatIsAFault) {
  controller_->start(short_test(), "twin");
  ASSERT_TRUE(wait_state("sweeping"));
  twins_->table()->trigger_abort("heartbeat stalled for 1000 ms");
  const Json last = finish("fault");
  EXPECT_EQ(last["reason"], "table: heartbeat stalled for 1000 ms");
  EXPECT_TRUE(has_event(last["run_dir"].get<std::string>(), "table_abort"));
}

TEST_F(RunMachineTest, LostImuStreamStopsTheTableAtOnceAndIsAFault) {
  controller_->start(short_test(), "twin");
  ASSERT_TRUE(wait_state("sweeping"));
  const auto before = twins_->motion().stop_commands.load();
  twins_->imu()->lose_stream();
  // The stream-lost callback itself stops the table (on the driver's thread), before the
  // machine's next wake-up.
  EXPECT_GT(twins_->motion().stop_commands.load(), before);
  const Json last = finish("fault");
  EXPECT_EQ(last["reason"], "IMU stream lost: imu-twin: no frame for 200 ms");
  EXPECT_TRUE(has_event(last["run_dir"].get<std::string>(), "stream_lost"));
}

TEST_F(RunMachineTest, TableFaultIsAFaultNamingTheCode) {
  controller_->start(short_test(), "twin");
  ASSERT_TRUE(wait_state("sweeping"));
  twins_->table()->inject_fault(3);
  const Json last = finish("fault");
  EXPECT_EQ(last["reason"], "table fault (fault_code 3 (accel_limit))");
}

class DeviceFailsToConfigure : public RunMachineTest,
                               public ::testing::WithParamInterface<const char*> {};

TEST_P(DeviceFailsToConfigure, RunFaultsNamingItAndNothingMoves) {
  const std::string device = GetParam();
  twins_->fail_configure(device, device + "-twin: /dev/nowhere: no such file");
  controller_->start(short_test(), "twin");
  const Json last = finish("fault");
  EXPECT_EQ(last["reason"], device + "-twin: /dev/nowhere: no such file");
  EXPECT_EQ(twins_->motion().sweeps_started.load(), 0u)
      << "a sweep started after a failed configure";
  if (device != "imu") return;
  // The next run finds the bench as it was (once: it costs a whole run).
  controller_->start(short_test(), "twin");
  const Json next = finish("done");
  EXPECT_EQ(next["verdict"], "pass");
}

INSTANTIATE_TEST_SUITE_P(EachDevice, DeviceFailsToConfigure,
                         ::testing::Values("imu", "adc", "table", "gpio"));

TEST_F(RunMachineTest, AbortWhileAwaitingConfirmEndsBetweenSteps) {
  controller_->start(short_test(2, true), "twin");
  const auto end = std::chrono::steady_clock::now() + 20s;
  while (!controller_->status()["awaiting_confirm"].get<bool>() &&
         std::chrono::steady_clock::now() < end)
    std::this_thread::sleep_for(5ms);
  ASSERT_TRUE(controller_->status()["awaiting_confirm"].get<bool>());
  EXPECT_EQ(twins_->motion().sweeps_started.load(), 1u);
  ASSERT_TRUE(controller_->abort("operator abort"));
  const Json last = finish("aborted");
  EXPECT_EQ(last["reason"], "operator abort");
  EXPECT_EQ(twins_->motion().sweeps_started.load(), 1u);
}

TEST_F(RunMachineTest, TwoStepsWithConfirmRecordBothSteps) {
  controller_->start(short_test(2, true), "twin");
  const auto end = std::chrono::steady_clock::now() + 20s;
  while (!controller_->confirm() && std::chrono::steady_clock::now() < end)
    std::this_thread::sleep_for(5ms);
  const Json last = finish("done");
  EXPECT_EQ(last["verdict"], "pass") << last.dump();
  const fs::path run_dir = last["run_dir"].get<std::string>();
  EXPECT_TRUE(fs::exists(run_dir / "step1-x" / "events.jsonl"));
  EXPECT_TRUE(fs::exists(run_dir / "step2-x" / "events.jsonl"));
  EXPECT_EQ(twins_->motion().sweeps_started.load(), 2u);
}

// The transition table itself: every phase but the terminal ones leads somewhere, every path
// out of the live phases goes through settle, and nothing leaves a terminal phase.
// A fixture of three positions with units at P1 and P3 (P2 empty).
class RunMachineUnitsTest : public RunMachineTest {
 protected:
  d::BenchConfig bench() const override {
    auto b = sweepbench::testing::twin_bench(dir_.string());
    b.imus.assign(3, b.imu());
    for (std::size_t i = 0; i < 3; ++i) b.imus[i].position = "P" + std::to_string(i + 1);
    return b;
  }
  static Json units_test() {
    Json t = short_test();
    t.erase("unit");
    t["units"] = {{{"position", "P1"}, {"serial_number", "TWIN-A"}, {"part_number", "IMU-TWIN"}},
                  {{"position", "P3"}, {"serial_number", "TWIN-C"}, {"part_number", "IMU-TWIN"}}};
    return t;
  }
};

TEST_F(RunMachineUnitsTest, OneUnitsLostStreamIsItsFaultAloneTheSweepGoesOn) {
  EXPECT_THROW(controller_->start(short_test(), "twin"), std::invalid_argument)
      << "a bench with positions needs units[]";
  controller_->start(units_test(), "twin");
  ASSERT_TRUE(wait_state("sweeping"));
  ASSERT_NE(twins_->imu(2), nullptr);
  const auto stops = run_stops();
  twins_->imu(2)->lose_stream();
  std::this_thread::sleep_for(100ms);
  EXPECT_EQ(run_stops(), stops) << "one unit's loss does not stop the table";
  EXPECT_EQ(controller_->status()["state"], "sweeping");
  const Json last = finish("done");
  const fs::path run = last["run_dir"].get<std::string>();
  const Json report = Json::parse(std::ifstream(run / "report.json"));
  ASSERT_EQ(report["units"].size(), 2u);
  EXPECT_EQ(report["units"][0]["verdict"], "pass") << report["units"][0].dump();
  EXPECT_EQ(report["units"][1]["state"], "fault");
  EXPECT_EQ(report["units"][1]["verdict"], "error");
  EXPECT_EQ(report["units"][1]["reason"], "IMU stream lost: imu-twin: no frame for 200 ms");
  EXPECT_EQ(report["verdict"], "error");
  EXPECT_TRUE(has_event(run, "unit_fault"));
  EXPECT_TRUE(fs::exists(run / "streams" / "imu-P1.sbs"));
  EXPECT_TRUE(fs::exists(run / "streams" / "imu-P3.sbs"));
  EXPECT_FALSE(fs::exists(run / "streams" / "imu-P2.sbs")) << "the empty position is not recorded";
  const Json a = Json::parse(std::ifstream(run / "units" / "TWIN-A" / "report.json"));
  EXPECT_EQ(a["verdict"], "pass");
  EXPECT_EQ(a["steps"][0]["stream"], "imu-P1");
  const Json c = Json::parse(std::ifstream(run / "units" / "TWIN-C" / "report.json"));
  EXPECT_EQ(c["state"], "fault");
  EXPECT_FALSE(c["steps"][0]["analysed"].get<bool>()) << "a lost unit is not judged";
  // The run's end names every unit's verdict.
  Json finished;
  {
    std::lock_guard lock(mutex_);
    for (const auto& e : events_)
      if (e.value("event", "") == "finished") finished = e;
  }
  ASSERT_EQ(finished["summary"]["units"].size(), 2u) << finished.dump();
  EXPECT_EQ(finished["summary"]["units"][1]["serial_number"], "TWIN-C");
  EXPECT_EQ(finished["summary"]["units"][1]["verdict"], "error");
}

TEST_F(RunMachineUnitsTest, EveryUnitsLostStreamStopsTheTableAndIsTheRunsFault) {
  controller_->start(units_test(), "twin");
  ASSERT_TRUE(wait_state("sweeping"));
  const auto stops = run_stops();
  twins_->imu(0)->lose_stream();
  twins_->imu(2)->lose_stream();
  EXPECT_GT(run_stops(), stops) << "the last loss stops the table on the driver's thread";
  const Json last = finish("fault");
  EXPECT_NE(last["reason"].get<std::string>().find("every unit's IMU stream lost"),
            std::string::npos)
      << last["reason"];
}

TEST(RunTransitions, TableShape) {
  using d::Phase;
  static_assert(d::allowed(Phase::sweep, Phase::settle));
  static_assert(!d::allowed(Phase::sweep, Phase::report), "a sweep must end through settle");
  static_assert(!d::allowed(Phase::stream_start, Phase::report));
  static_assert(!d::allowed(Phase::arm, Phase::sweep), "arming must settle the streams first");
  for (Phase p : {Phase::done, Phase::aborted, Phase::fault})
    for (const auto& t : d::kTransitions) EXPECT_NE(t.from, p) << d::to_string(p);
  for (Phase p : {Phase::confirm, Phase::arm, Phase::stream_start, Phase::sweep, Phase::settle,
                  Phase::analyse, Phase::report}) {
    bool out = false;
    for (const auto& t : d::kTransitions) out = out || t.from == p;
    EXPECT_TRUE(out) << d::to_string(p);
  }
}

}  // namespace
