// The bench session (daemon/session/bench_session.h) over in-process twins: the order of
// configure/activate/teardown, the settle, the drain, and `sweepbench capture` built on it.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "daemon/session/capture.h"
#include "drivers/monotonic_clock.h"
#include "tests/support/device_twins.h"

namespace {

namespace fs = std::filesystem;
namespace d = sweepbench::daemon;
using sweepbench::testing::TwinFactory;
using namespace std::chrono_literals;

TEST(BenchSession, ConfigureFailureNamesTheDeviceAndActivatesNothing) {
  const auto bench = sweepbench::testing::twin_bench("/nonexistent");
  TwinFactory twins;
  twins.fail_configure("adc", "adc-twin: in_voltage0_raw: no such file");
  d::BenchSession session(bench, twins, {});
  try {
    session.configure();
    FAIL() << "configure() succeeded";
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "adc-twin: in_voltage0_raw: no such file");
  }
  EXPECT_EQ(twins.imu()->state(), sweepbench::drivers::LifecycleState::inactive)
      << "the IMU is configured first";
  EXPECT_EQ(twins.table()->state(), sweepbench::drivers::LifecycleState::unconfigured)
      << "nothing after the failing device is touched";
}

TEST(BenchSession, SettlesDrainsAndTearsDownInReverse) {
  const auto bench = sweepbench::testing::twin_bench("/nonexistent");
  TwinFactory twins;
  d::BenchSession session(bench, twins, {.table = true, .adc = true, .imu_rate_hz = 1000.0});
  session.configure();
  session.activate();
  int windows = 1;
  while (!session.settle_window()) ++windows;
  EXPECT_FALSE(session.settle_timed_out());
  EXPECT_GE(windows, 6) << "at least kSettleMin (300 ms) of 50 ms windows";
  EXPECT_GT(session.imu_discarded(), 0u);
  std::uint64_t rates = 0, angles = 0;
  const d::SampleSink sink{
      [&](std::size_t, const sweepbench::drivers::RateSample*, std::size_t n) { rates += n; },
      [&](const sweepbench::drivers::AngleSample*, std::size_t n) { angles += n; }};
  std::this_thread::sleep_for(200ms);
  session.drain(sink);
  EXPECT_GT(rates, 100u);
  EXPECT_GT(angles, 200u);
  EXPECT_TRUE(session.teardown(sink).empty());
  EXPECT_EQ(session.imu_samples(), rates);
  EXPECT_EQ(session.adc_samples(), angles);
  EXPECT_GE(twins.motion().stop_commands.load(), 1u) << "teardown stops the table";
  for (const sweepbench::drivers::Device* dev :
       {static_cast<const sweepbench::drivers::Device*>(twins.table()),
        static_cast<const sweepbench::drivers::Device*>(twins.imu()),
        static_cast<const sweepbench::drivers::Device*>(twins.adc()),
        static_cast<const sweepbench::drivers::Device*>(twins.gpio())})
    EXPECT_EQ(dev->state(), sweepbench::drivers::LifecycleState::inactive) << dev->name();
}

// A bench with fixture positions: one driver (and ring) per IMU, each drained into its own
// index, counted apart; counters keyed by each stream's name.
TEST(BenchSession, SeveralImusAreDrainedEachIntoItsOwnIndex) {
  auto bench = sweepbench::testing::twin_bench("/nonexistent");
  bench.imus.assign(3, bench.imu());
  for (std::size_t i = 0; i < 3; ++i) bench.imus[i].position = "P" + std::to_string(i + 1);
  TwinFactory twins;
  d::BenchSession session(bench, twins, {.table = true, .adc = true, .imu_rate_hz = 1000.0});
  ASSERT_EQ(session.imu_count(), 3u);
  session.configure();
  session.activate();
  while (!session.settle_window()) {
  }
  std::array<std::uint64_t, 3> rates{};
  std::array<std::uint32_t, 3> last_counter{};
  bool ordered = true;
  const d::SampleSink sink{
      [&](std::size_t imu, const sweepbench::drivers::RateSample* s, std::size_t n) {
        ASSERT_LT(imu, 3u);
        for (std::size_t k = 0; k < n; ++k) {
          if (rates[imu] + k > 0 && s[k].counter <= last_counter[imu]) ordered = false;
          last_counter[imu] = s[k].counter;
        }
        rates[imu] += n;
      },
      {}};
  std::this_thread::sleep_for(200ms);
  session.drain(sink);
  EXPECT_TRUE(session.teardown(sink).empty());
  EXPECT_TRUE(ordered) << "each index carries one IMU's stream, in order";
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_GT(rates[i], 100u) << i;
    EXPECT_EQ(session.imu_samples(i), rates[i]) << i;
    EXPECT_EQ(twins.imu(i)->state(), sweepbench::drivers::LifecycleState::inactive) << i;
  }
  EXPECT_EQ(session.imu_samples(), rates[0] + rates[1] + rates[2]);
  const auto counters = session.counters();
  for (const char* name : {"imu-P1", "imu-P2", "imu-P3"})
    EXPECT_TRUE(counters.contains(name)) << name;
  EXPECT_FALSE(counters.contains("imu"));
}

class CaptureTwins : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("sweepbench-capture-" + std::to_string(::getpid()) + "-" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST_F(CaptureTwins, RecordsASweepAndStopsTheTable) {
  const auto bench = sweepbench::testing::twin_bench(dir_.string());
  TwinFactory twins;
  d::CaptureOptions o;
  o.seconds = 1.0;
  o.out_dir = (dir_ / "run").string();
  o.sweep = d::SweepRequest{2.0, 20.0, 0.6, 10.0, 0.1, 0.1};
  const d::CaptureResult r = d::run_capture(bench, o, twins);
  EXPECT_TRUE(r.table_used);
  EXPECT_EQ(twins.motion().sweeps_started.load(), 1u);
  EXPECT_FALSE(twins.motion().moving(sweepbench::drivers::monotonic_ns()));
  EXPECT_NEAR(static_cast<double>(r.imu_samples), 1000.0, 150.0) << "1 s at 1 kHz after the settle";
  EXPECT_GT(r.imu_discarded, 0u) << "capture settles the streams like the daemon";
  EXPECT_TRUE(fs::exists(dir_ / "run" / "streams" / "imu.sbs"));
}

TEST_F(CaptureTwins, EstopEndsTheCaptureEarly) {
  const auto bench = sweepbench::testing::twin_bench(dir_.string());
  TwinFactory twins;
  d::CaptureOptions o;
  o.seconds = 30.0;
  o.out_dir = (dir_ / "run").string();
  o.sweep = d::SweepRequest{2.0, 20.0, 20.0, 10.0, 0.1, 0.1};
  std::thread press([&] {
    while (twins.motion().sweeps_started.load() == 0) std::this_thread::sleep_for(5ms);
    twins.gpio()->press_estop();
  });
  const auto t0 = std::chrono::steady_clock::now();
  const d::CaptureResult r = d::run_capture(bench, o, twins);
  press.join();
  EXPECT_TRUE(r.estop);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 20s) << "the capture ran on after the e-stop";
  EXPECT_GE(twins.motion().estop_commands.load(), 1u);
  EXPECT_FALSE(twins.motion().moving(sweepbench::drivers::monotonic_ns()));
}

// Several units: one unit's stream lost (twice) is that unit's event; the table keeps running
// for the other. Once every unit's stream has been lost, the capture stops the table.
std::vector<std::string> stop_reasons(const fs::path& run, int& lost_p1, int& lost_p2) {
  std::vector<std::string> reasons;
  std::ifstream events(run / "events.jsonl");
  std::string line;
  while (std::getline(events, line)) {
    const auto e = nlohmann::json::parse(line);
    if (e["event"] == "table_stopped") reasons.push_back(e["reason"]);
    if (e["event"] == "stream_lost") ++(e["device"] == "imu-P1" ? lost_p1 : lost_p2);
  }
  return reasons;
}

TEST_F(CaptureTwins, OneUnitsLostStreamLeavesTheTableToTheOthersTheLastOneStopsIt) {
  for (const bool both : {false, true}) {
    auto bench = sweepbench::testing::twin_bench(dir_.string());
    bench.imus.assign(2, bench.imu());
    bench.imus[0].position = "P1";
    bench.imus[1].position = "P2";
    TwinFactory twins;
    d::CaptureOptions o;
    o.seconds = 1.0;
    o.out_dir = (dir_ / (both ? "both" : "one")).string();
    o.sweep = d::SweepRequest{2.0, 20.0, 5.0, 10.0, 0.1, 0.1};
    std::thread lose([&] {
      while (twins.motion().sweeps_started.load() == 0) std::this_thread::sleep_for(5ms);
      std::this_thread::sleep_for(100ms);
      twins.imu(0)->lose_stream();
      twins.imu(0)->lose_stream();  // lost again: still one unit
      if (both) twins.imu(1)->lose_stream();
    });
    const d::CaptureResult r = d::run_capture(bench, o, twins);
    lose.join();
    EXPECT_TRUE(r.stream_lost);
    int lost_p1 = 0, lost_p2 = 0;
    const auto reasons = stop_reasons(o.out_dir, lost_p1, lost_p2);
    EXPECT_EQ(lost_p1, 2);
    EXPECT_EQ(lost_p2, both ? 1 : 0);
    const auto for_loss = std::count(reasons.begin(), reasons.end(), "IMU stream lost");
    EXPECT_EQ(for_loss, both ? 1 : 0)
        << (both ? "every unit lost: the table stops" : "one unit lost: the sweep goes on");
  }
}

}  // namespace
