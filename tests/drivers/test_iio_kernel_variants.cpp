// The IIO ADC driver against each way a kernel driver may present the device (docs/benchsim.md
// "ADC variants", drivers/iio_adc_driver.h): the sampling frequency under each of the kernel's
// names, the scale shared by the channel type, no timestamp channel (timed by reads), scan
// types with other storage bits, shifts and byte orders, channels a previous user left
// enabled. Each live case reads benchsim's FIFO and checks the decoded angles against the
// scan's raw values and a smooth table motion; hand-made trees cover the refusals.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <thread>

#include "drivers/iio_adc_driver.h"
#include "tests/drivers/test_util.h"
#include "tests/sim/benchsim_process.h"
#include "tests/support/modbus_test_client.h"

namespace sweepbench::drivers {
namespace {

using sim::testing::LiveBenchsim;
using sim::testing::ScratchDir;
using testing::drain;
using testing::wait_for;
namespace fs = std::filesystem;

std::string attr(const std::string& dir, const std::string& rel) {
  std::ifstream in(fs::path(dir) / rel);
  std::string s;
  std::getline(in, s);
  return s;
}

struct Variant {
  const char* name;
  const char* iio;  // transports.iio of the scenario
  bool timestamp;   // whether the driver should find and use one
  const char* frequency_attr;
};

class IioKernelVariant : public ::testing::TestWithParam<Variant> {};

// The table at rest reads raw 0 through the 16-bit ADC (no noise in the short scenario), so
// a layout mistake (a wrong offset, shift or byte order) shows as nonzero raw values or as a
// timestamp that is not the CLOCK_MONOTONIC time of the read; a sweep started over Modbus
// makes the raw values move, and their run must be smooth.
TEST_P(IioKernelVariant, ReadsTheScansWithTheRightLayoutFrequencyAndTiming) {
  const Variant& v = GetParam();
  ScratchDir dir;
  nlohmann::json scenario = sim::testing::short_scenario();
  scenario["transports"]["iio"] = nlohmann::json::parse(v.iio);
  LiveBenchsim bench(scenario.dump(), dir);
  const std::string iio_dir = bench.endpoints()["iio_dir"];
  IioAdcOptions o;
  o.sysfs_dir = iio_dir;
  o.device_path = bench.endpoints()["iio_device"];
  o.gain_deg_per_v = 1.0;
  IioAdcDriver adc("adc", o);
  const DeviceStatus configured = adc.configure();
  ASSERT_TRUE(configured.ok) << configured.message;
  EXPECT_DOUBLE_EQ(adc.sampling_frequency_hz(), 2000.0);
  EXPECT_EQ(adc.sampling_frequency_attr(), v.frequency_attr);
  EXPECT_EQ(adc.uses_timestamp(), v.timestamp);
  EXPECT_NEAR(adc.scale_mv_per_lsb(), 20000.0 / 65536.0, 1e-9);
  // Only what the run needs is enabled.
  for (const auto& e : fs::directory_iterator(fs::path(iio_dir) / "scan_elements")) {
    const std::string f = e.path().filename().string();
    if (f.size() < 3 || f.substr(f.size() - 3) != "_en") continue;
    const bool want = f == "in_voltage0_en" || (v.timestamp && f == "in_timestamp_en");
    EXPECT_EQ(attr(iio_dir, "scan_elements/" + f), want ? "1" : "0") << f;
  }
  ASSERT_TRUE(adc.activate().ok);
  {
    sim::testing::ModbusClient table(bench.endpoints());
    table.sweep_parameters(2.0, 10.0, 1.0, 2.0, 0);  // 2 deg = 2 V = 6554 LSB at 1 deg/V
    table.write(table_points::command, 1);
  }
  ASSERT_TRUE(wait_for([&] { return adc.counter(IioAdcDriver::kScans) >= 3000; },
                       std::chrono::seconds(10)));
  adc.deactivate();
  const auto s = drain(adc.samples());
  ASSERT_GE(s.size(), 3000u);
  EXPECT_EQ(adc.counter(IioAdcDriver::kShortReads), 0u);
  std::int32_t max_raw = 0;
  std::size_t jumps = 0;
  for (std::size_t i = 1; i < s.size(); ++i) {
    EXPECT_EQ(s[i].index, s[i - 1].index + 1) << i;
    max_raw = std::max(max_raw, std::abs(s[i].raw));
    // 2 deg at 10 Hz and 2 kHz: at most 2*pi*10*2/2000 deg = 0.063 deg = 206 LSB per scan.
    if (std::abs(s[i].raw - s[i - 1].raw) > 500) ++jumps;
    EXPECT_DOUBLE_EQ(s[i].angle_deg, s[i].raw * adc.scale_mv_per_lsb() * 1e-3);
    if (v.timestamp) {
      EXPECT_NEAR(static_cast<double>(s[i].t_device_ns - s[i - 1].t_device_ns), 500'000.0, 2.0);
      EXPECT_LT(s[i].t_device_ns, s[i].t_host_after_ns);
    } else {
      EXPECT_EQ(s[i].t_device_ns, -1);
      EXPECT_GE(s[i].t_host_before_ns, s[i - 1].t_host_before_ns);
    }
  }
  EXPECT_EQ(jumps, 0u);
  EXPECT_GT(max_raw, 6000);  // the table moved by about 2 deg and the driver saw it
  EXPECT_LE(max_raw, 6600);
}

INSTANTIATE_TEST_SUITE_P(
    Kernel, IioKernelVariant,
    ::testing::Values(
        Variant{"Default", "{}", true, "sampling_frequency"},
        Variant{"FrequencyByType",
                R"({"sampling_frequency_attr": "in_voltage_sampling_frequency"})", true,
                "in_voltage_sampling_frequency"},
        Variant{"FrequencyByChannel",
                R"({"sampling_frequency_attr": "in_voltage0_sampling_frequency"})", true,
                "in_voltage0_sampling_frequency"},
        Variant{"NoTimestampChannel",
                R"({"timestamp": false, "sampling_frequency_attr": "in_voltage_sampling_frequency",
                    "scale_attr": "in_voltage_scale"})",
                false, "in_voltage_sampling_frequency"},
        Variant{"BigEndian", R"({"voltage_type": "be:s16/16>>0"})", true, "sampling_frequency"},
        Variant{"Signed16In32Shift4", R"({"voltage_type": "le:s16/32>>4"})", true,
                "sampling_frequency"},
        Variant{"BigEndian24In32Shift8", R"({"voltage_type": "be:s24/32>>8", "timestamp": false})",
                false, "sampling_frequency"},
        Variant{"ExtraChannelsLeftEnabled", R"({"extra_channels": 3})", true,
                "sampling_frequency"},
        Variant{"ExtraChannelsNoTimestamp",
                R"({"extra_channels": 2, "timestamp": false, "voltage_type": "le:s16/64>>0"})",
                false, "sampling_frequency"}),
    [](const ::testing::TestParamInfo<Variant>& p) { return std::string(p.param.name); });

// A hand-made tree: one channel, its files, and what else a test wants.
struct Tree {
  explicit Tree(const ScratchDir& dir) : root(dir.path() / "iio:device0") {
    fs::create_directories(root / "scan_elements");
    fs::create_directories(root / "buffer");
    put("scan_elements/in_voltage0_en", "0");
    put("scan_elements/in_voltage0_index", "0");
    put("scan_elements/in_voltage0_type", "le:s16/16>>0");
    put("in_voltage0_scale", "0.5");
    put("buffer/enable", "1");  // left running by a previous user
    put("buffer/length", "2");
  }
  void put(const std::string& rel, const std::string& text) const {
    std::ofstream(root / rel) << text << "\n";
  }
  IioAdcOptions options() const {
    IioAdcOptions o;
    o.sysfs_dir = root.string();
    o.device_path = (root.parent_path() / "dev").string();
    return o;
  }
  fs::path root;
};

TEST(IioKernelNames, TheMostSpecificNameWinsAndTheSharedScaleIsRead) {
  ScratchDir dir;
  Tree t(dir);
  t.put("sampling_frequency", "1000");
  t.put("in_voltage_sampling_frequency", "2000");
  t.put("in_voltage0_sampling_frequency", "4000");
  fs::remove(t.root / "in_voltage0_scale");
  t.put("in_voltage_scale", "0.25");
  t.put("in_voltage_offset", "-3");
  IioAdcDriver adc("adc", t.options());
  const DeviceStatus s = adc.configure();
  ASSERT_TRUE(s.ok) << s.message;
  EXPECT_DOUBLE_EQ(adc.sampling_frequency_hz(), 4000.0);
  EXPECT_EQ(adc.sampling_frequency_attr(), "in_voltage0_sampling_frequency");
  EXPECT_DOUBLE_EQ(adc.scale_mv_per_lsb(), 0.25);
  EXPECT_DOUBLE_EQ(adc.offset_lsb(), -3.0);
  EXPECT_FALSE(adc.uses_timestamp());
  // The buffer was disabled before the channel was enabled and the length written.
  EXPECT_EQ(attr(t.root.string(), "buffer/enable"), "0");
  EXPECT_EQ(attr(t.root.string(), "buffer/length"), "4096");
  EXPECT_EQ(attr(t.root.string(), "scan_elements/in_voltage0_en"), "1");
}

TEST(IioKernelNames, NoSamplingFrequencyNamesEveryNameTried) {
  ScratchDir dir;
  Tree t(dir);
  IioAdcDriver adc("adc", t.options());
  const DeviceStatus s = adc.configure();
  ASSERT_FALSE(s.ok);
  for (const char* name : {"in_voltage0_sampling_frequency", "in_voltage_sampling_frequency",
                           "sampling_frequency"})
    EXPECT_NE(s.message.find(name), std::string::npos) << s.message;
}

TEST(IioTimestampModes, RequiredWithoutTheChannelIsAnErrorAndOffIgnoresIt) {
  ScratchDir dir;
  Tree t(dir);
  t.put("sampling_frequency", "1000");
  IioAdcOptions o = t.options();
  o.timestamp = IioTimestampMode::required;
  IioAdcDriver required("adc", o);
  DeviceStatus s = required.configure();
  ASSERT_FALSE(s.ok);
  EXPECT_NE(s.message.find("in_timestamp_en: no such channel"), std::string::npos) << s.message;

  t.put("scan_elements/in_timestamp_en", "1");
  t.put("scan_elements/in_timestamp_index", "1");
  t.put("scan_elements/in_timestamp_type", "le:s64/64>>0");
  t.put("current_timestamp_clock", "realtime");
  o.timestamp = IioTimestampMode::off;
  IioAdcDriver off("adc", o);
  s = off.configure();
  ASSERT_TRUE(s.ok) << s.message;  // the clock does not matter when the channel is not used
  EXPECT_FALSE(off.uses_timestamp());
  EXPECT_EQ(attr(t.root.string(), "scan_elements/in_timestamp_en"), "0");
  EXPECT_EQ(off.layout()->scan_bytes(), 2u);

  t.put("current_timestamp_clock", "monotonic");
  o.timestamp = IioTimestampMode::automatic;
  IioAdcDriver automatic("adc", o);
  s = automatic.configure();
  ASSERT_TRUE(s.ok) << s.message;
  EXPECT_TRUE(automatic.uses_timestamp());
  EXPECT_EQ(attr(t.root.string(), "scan_elements/in_timestamp_en"), "1");
  // s16 then the s64 timestamp at its natural alignment: byte 8 of a 16-byte scan.
  EXPECT_EQ(automatic.layout()->find("timestamp")->offset_bytes, 8u);
  EXPECT_EQ(automatic.layout()->scan_bytes(), 16u);
}

TEST(IioScanTypes, ARepeatedVoltageChannelIsRefusedNamingItsType) {
  ScratchDir dir;
  Tree t(dir);
  t.put("sampling_frequency", "1000");
  t.put("scan_elements/in_voltage0_type", "le:s16/16X2>>0");
  IioAdcDriver adc("adc", t.options());
  const DeviceStatus s = adc.configure();
  ASSERT_FALSE(s.ok);
  EXPECT_NE(s.message.find("in_voltage0_type: le:s16/16X2>>0 repeats"), std::string::npos)
      << s.message;
}

}  // namespace
}  // namespace sweepbench::drivers
