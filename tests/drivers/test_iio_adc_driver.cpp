// The IIO ADC driver against benchsim's sysfs-like tree and FIFO, and against a hand-made tree
// for the errors benchsim never produces.
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <thread>

#include "drivers/iio_adc_driver.h"
#include "tests/drivers/test_util.h"
#include "tests/sim/benchsim_process.h"

namespace sweepbench::drivers {
namespace {

using sim::testing::LiveBenchsim;
using sim::testing::ScratchDir;
using testing::drain;
using testing::wait_for;

std::string attr(const std::string& dir, const std::string& rel) {
  std::ifstream in(std::filesystem::path(dir) / rel);
  std::string s;
  std::getline(in, s);
  return s;
}

IioAdcOptions options_for(const LiveBenchsim& bench) {
  IioAdcOptions o;
  o.sysfs_dir = bench.endpoints()["iio_dir"];
  o.device_path = bench.endpoints()["iio_device"];
  o.gain_deg_per_v = 2.0;
  o.buffer_length_scans = 2048;
  return o;
}

TEST(IioAdcDriver, ReadsBenchsimScansWithTimestampsScaleAndGain) {
  ScratchDir dir;
  LiveBenchsim bench(sim::testing::short_scenario().dump(), dir);
  IioAdcDriver adc("adc", options_for(bench));
  ASSERT_TRUE(adc.configure().ok);
  EXPECT_DOUBLE_EQ(adc.sampling_frequency_hz(), 2000.0);
  EXPECT_EQ(attr(bench.endpoints()["iio_dir"], "buffer/length"), "2048");
  ASSERT_TRUE(adc.activate().ok);
  EXPECT_EQ(attr(bench.endpoints()["iio_dir"], "buffer/enable"), "1");
  ASSERT_TRUE(wait_for([&] { return adc.counter(IioAdcDriver::kScans) >= 2000; },
                       std::chrono::seconds(10)));
  adc.deactivate();
  EXPECT_EQ(attr(bench.endpoints()["iio_dir"], "buffer/enable"), "0");
  const auto s = drain(adc.samples());
  ASSERT_GE(s.size(), 2000u);
  EXPECT_EQ(adc.counter(IioAdcDriver::kOverruns), 0u);
  for (std::size_t i = 1; i < s.size(); ++i) {
    EXPECT_EQ(s[i].index, s[i - 1].index + 1);
    EXPECT_NEAR(static_cast<double>(s[i].t_device_ns - s[i - 1].t_device_ns), 500'000.0, 2.0) << i;
    EXPECT_DOUBLE_EQ(s[i].angle_deg, s[i].raw * adc.scale_mv_per_lsb() * 1e-3 * 2.0);
    // The scan is stamped when sampled, before it can be read.
    EXPECT_LT(s[i].t_device_ns, s[i].t_host_after_ns);
  }
}

TEST(IioAdcDriver, BenchsimOverrunCountsTheLostScansAndKeepsIndexOnSlots) {
  ScratchDir dir;
  nlohmann::json scenario = sim::testing::short_scenario();
  scenario["faults"] = {{"adc", {{"overrun_at_s", 1.5}, {"overrun_s", 0.2}}}};
  LiveBenchsim bench(scenario.dump(), dir);
  IioAdcDriver adc("adc", options_for(bench));
  ASSERT_TRUE(adc.configure().ok);
  ASSERT_TRUE(adc.activate().ok);
  ASSERT_TRUE(wait_for(
      [&] {
        return adc.counter(IioAdcDriver::kOverruns) > 0 && adc.counter(IioAdcDriver::kScans) > 500;
      },
      std::chrono::seconds(10)));
  adc.deactivate();
  // 0.2 s at 2 kHz = 400 scans (+-1 for where the window edges fall between samples).
  EXPECT_NEAR(static_cast<double>(adc.counter(IioAdcDriver::kOverruns)), 400.0, 1.0);
  const auto s = drain(adc.samples());
  for (std::size_t i = 1; i < s.size(); ++i) {
    const auto slots = static_cast<double>(s[i].index - s[i - 1].index);
    EXPECT_NEAR(static_cast<double>(s[i].t_device_ns - s[i - 1].t_device_ns), slots * 500'000.0,
                2.0);
  }
}

TEST(IioAdcDriver, NonMonotonicTimestampClockAndMissingFilesAreClearErrors) {
  ScratchDir dir;
  const auto root = dir.path() / "iio:device0";
  std::filesystem::create_directories(root / "scan_elements");
  std::filesystem::create_directories(root / "buffer");
  std::ofstream(root / "current_timestamp_clock") << "realtime\n";
  std::ofstream(root / "scan_elements" / "in_timestamp_en") << "0\n";  // a timestamp channel
  IioAdcOptions o;
  o.sysfs_dir = root.string();
  o.device_path = (dir.path() / "dev").string();
  IioAdcDriver adc("adc", o);
  DeviceStatus s = adc.configure();
  ASSERT_FALSE(s.ok);
  EXPECT_NE(s.message.find("current_timestamp_clock"), std::string::npos) << s.message;
  EXPECT_NE(s.message.find("realtime"), std::string::npos) << s.message;

  std::ofstream(root / "current_timestamp_clock") << "monotonic\n";
  IioAdcDriver adc2("adc", o);
  s = adc2.configure();
  ASSERT_FALSE(s.ok);
  EXPECT_NE(s.message.find("in_voltage0_en: no such channel"), std::string::npos) << s.message;

  o.sysfs_dir = (dir.path() / "nope").string();
  IioAdcDriver adc3("adc", o);
  s = adc3.configure();
  EXPECT_NE(s.message.find("nope: no such IIO device directory"), std::string::npos) << s.message;
}

}  // namespace
}  // namespace sweepbench::drivers
