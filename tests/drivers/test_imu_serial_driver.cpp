// The serial IMU driver against benchsim's pty (its real transport) and against a pty of the
// test's own for the reconnect path. Waits are bounded loops on counters, never deadlines.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <pty.h>
#include <termios.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <functional>
#include <thread>

#include "drivers/imu_serial_driver.h"
#include "tests/drivers/test_util.h"
#include "tests/sim/benchsim_process.h"

namespace sweepbench::drivers {
namespace {

using sim::testing::LiveBenchsim;
using sim::testing::ScratchDir;
using testing::drain;
using testing::wait_for;

TEST(ImuSerialDriver, DecodesBenchsimFramesWithHostTimesAndNoLoss) {
  ScratchDir dir;
  nlohmann::json scenario = sim::testing::short_scenario();
  LiveBenchsim bench(scenario.dump(), dir);
  ImuSerialDriver driver("imu", {bench.endpoints()["imu_serial_pty"].get<std::string>()},
                         ImuFrameLayout::default_serial());
  const auto samples = testing::record_samples(driver, 400);
  ASSERT_GE(samples.size(), 400u);
  EXPECT_EQ(driver.counter(ImuStreamDriver::kFrames), samples.size());
  EXPECT_EQ(driver.counter(ImuStreamDriver::kLostSamples), 0u);
  EXPECT_EQ(driver.counter(ImuSerialDriver::kBadCrc), 0u);
  EXPECT_EQ(driver.counter(ImuStreamDriver::kOverruns), 0u);
  for (std::size_t i = 1; i < samples.size(); ++i) {
    EXPECT_EQ(samples[i].counter, samples[i - 1].counter + 1) << i;
    EXPECT_LE(samples[i].t_host_before_ns, samples[i].t_host_after_ns);
    EXPECT_GE(samples[i].t_host_before_ns, samples[i - 1].t_host_before_ns);
    EXPECT_EQ(samples[i].t_kernel_ns, -1);
  }
  // 400 Hz output: the arrival-time rate over the run matches within 2 %.
  const double span_s =
      static_cast<double>(samples.back().t_host_before_ns - samples.front().t_host_before_ns) *
      1e-9;
  EXPECT_NEAR(static_cast<double>(samples.size() - 1) / span_s, 400.0, 8.0);
}

// ImuStreamOptions::read_wait_us (bench config imu.read_wait_us): after a read the thread
// waits, so a read takes what came meanwhile. At 400 Hz a 20 ms wait gathers ~8 frames a read;
// without it (the serial default) each frame is read as it comes. Nothing is lost either way.
TEST(ImuSerialDriver, AReadWaitGathersSeveralFramesPerRead) {
  ScratchDir dir;
  LiveBenchsim bench(sim::testing::short_scenario().dump(), dir);
  ImuStreamOptions options;
  options.read_wait_us = 20000;
  ImuSerialDriver driver("imu", {bench.endpoints()["imu_serial_pty"].get<std::string>()},
                         ImuFrameLayout::default_serial(), options);
  const auto samples = testing::record_samples(driver, 400);
  ASSERT_GE(samples.size(), 400u);
  EXPECT_EQ(driver.counter(ImuStreamDriver::kLostSamples), 0u);
  std::size_t reads = 1;
  for (std::size_t i = 1; i < samples.size(); ++i) {
    EXPECT_EQ(samples[i].counter, samples[i - 1].counter + 1) << i;
    if (samples[i].t_host_before_ns != samples[i - 1].t_host_before_ns) ++reads;
  }
  EXPECT_LE(reads * 3, samples.size()) << reads << " reads for " << samples.size() << " samples";
}

TEST(ImuSerialDriver, BenchsimFaultsShowInCountersAndFlags) {
  ScratchDir dir;
  nlohmann::json scenario = sim::testing::short_scenario();
  scenario["faults"] = {{"imu_serial",
                         {{"drop_every_n", 50},
                          {"corrupt_every_n", 37},
                          {"garbage_every_n", 23},
                          {"garbage_bytes", 7},
                          {"stall_at_s", 1.5},
                          {"stall_s", 0.5},
                          {"close_at_s", 3.0}}}};
  LiveBenchsim bench(scenario.dump(), dir);
  ImuStreamOptions options;
  options.stall_timeout_ms = 200;
  ImuSerialDriver driver("imu", {bench.endpoints()["imu_serial_pty"].get<std::string>()},
                         ImuFrameLayout::default_serial(), options);
  std::atomic<int> timeouts_seen{0}, disconnects_seen{0};
  driver.set_on_stream_lost([&](IoStatus s, const std::string& message) {
    EXPECT_NE(message.find("imu"), std::string::npos);
    if (s == IoStatus::timeout) ++timeouts_seen;
    if (s == IoStatus::disconnected) ++disconnects_seen;
  });
  ASSERT_TRUE(driver.configure().ok);
  ASSERT_TRUE(driver.activate().ok);
  ASSERT_TRUE(wait_for([&] { return disconnects_seen.load() > 0; }, std::chrono::seconds(10)));
  EXPECT_EQ(driver.link_status(), IoStatus::disconnected);
  driver.deactivate();
  EXPECT_GT(driver.counter(ImuStreamDriver::kLostSamples), 0u);  // drops (and corrupt frames)
  EXPECT_GT(driver.counter(ImuSerialDriver::kBadCrc), 0u);
  EXPECT_GT(driver.counter(ImuSerialDriver::kGarbageBytes), 0u);
  EXPECT_GE(driver.counter(ImuStreamDriver::kTimeouts), 1u);
  EXPECT_GE(timeouts_seen.load(), 1);
  EXPECT_GE(driver.counter(ImuStreamDriver::kDisconnects), 1u);
  EXPECT_GE(driver.stream_lost_events(), 2u);
  // Garbage never costs a frame: every good frame was delivered, and the loss equals the gaps.
  const auto samples = drain(driver.samples());
  EXPECT_EQ(samples.size(), driver.counter(ImuStreamDriver::kFrames));
  std::uint64_t gaps = 0;
  for (std::size_t i = 1; i < samples.size(); ++i)
    gaps += samples[i].counter - samples[i - 1].counter - 1;
  EXPECT_EQ(gaps, driver.counter(ImuStreamDriver::kLostSamples));
}

// A pty behind a symlink, as udev's /dev/serial/by-id links are: the device goes away and comes
// back under the same name, and the driver reopens it.
TEST(ImuSerialDriver, ReopensAfterHangUp) {
  ScratchDir dir;
  const std::string link = (dir.path() / "ttyIMU").string();
  auto make_pty = [&](int& master) {
    int slave = -1;
    char name[128];
    ASSERT_EQ(openpty(&master, &slave, name, nullptr, nullptr), 0);
    close(slave);
    std::filesystem::remove(link);
    std::filesystem::create_symlink(name, link);
  };
  auto send = [&](int master, std::uint32_t counter) {
    ImuFrameFields f;
    f.counter = counter;
    f.rate_dps[0] = 1.5;
    const auto frame = encode(ImuFrameLayout::default_serial(), f);
    ASSERT_EQ(write(master, frame.data(), frame.size()), static_cast<ssize_t>(frame.size()));
  };
  int master = -1;
  make_pty(master);
  ImuStreamOptions options;
  options.reopen_min_ms = 20;
  ImuSerialDriver driver("imu", {link, 115200, 'E', 2}, ImuFrameLayout::default_serial(), options);
  ASSERT_TRUE(driver.configure().ok) << driver.configure().message;
  ASSERT_TRUE(driver.activate().ok);
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  for (std::uint32_t c = 0; c < 10; ++c) send(master, c);
  ASSERT_TRUE(wait_for([&] { return driver.counter(ImuStreamDriver::kSamples) == 10; },
                       std::chrono::seconds(5)));
  close(master);  // hang-up
  ASSERT_TRUE(wait_for([&] { return driver.counter(ImuStreamDriver::kDisconnects) == 1; },
                       std::chrono::seconds(5)));
  make_pty(master);
  ASSERT_TRUE(wait_for([&] { return driver.counter(ImuStreamDriver::kReconnects) == 1; },
                       std::chrono::seconds(5)));
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  for (std::uint32_t c = 100; c < 110; ++c) send(master, c);
  ASSERT_TRUE(wait_for([&] { return driver.counter(ImuStreamDriver::kSamples) == 20; },
                       std::chrono::seconds(5)));
  EXPECT_TRUE(
      wait_for([&] { return driver.link_status() == IoStatus::ok; }, std::chrono::seconds(2)));
  driver.deactivate();
  close(master);
  const auto samples = drain(driver.samples());
  ASSERT_EQ(samples.size(), 20u);
  EXPECT_DOUBLE_EQ(samples[15].rate_dps[0], 1.5);
}

TEST(ImuSerialDriver, MissingPortAndBadSettingsAreClearErrors) {
  ImuSerialDriver driver("imu", {"/dev/does-not-exist-imu"}, ImuFrameLayout::default_serial());
  const DeviceStatus s = driver.configure();
  EXPECT_FALSE(s.ok);
  EXPECT_NE(s.message.find("/dev/does-not-exist-imu"), std::string::npos) << s.message;
  EXPECT_EQ(driver.state(), LifecycleState::error);
  EXPECT_THROW(ImuSerialDriver("imu", {"/dev/null", 12345}, ImuFrameLayout::default_serial()),
               std::invalid_argument);
  EXPECT_THROW(ImuSerialDriver("imu", {"/dev/null", 9600, 'X'}, ImuFrameLayout::default_serial()),
               std::invalid_argument);
  ImuSerialDriver not_tty("imu", {"/dev/null"}, ImuFrameLayout::default_serial());
  const DeviceStatus t = not_tty.configure();
  EXPECT_FALSE(t.ok);
  EXPECT_NE(t.message.find("not a terminal"), std::string::npos) << t.message;
}

}  // namespace
}  // namespace sweepbench::drivers
