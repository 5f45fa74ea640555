// The bench config (daemon/config/bench_config.h): the shipped sim benches load, to_json round-trips,
// and bad values are refused naming their JSON path (nothing is built from a config that fails).
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "daemon/config/bench_config.h"

namespace sweepbench::daemon {
namespace {

using nlohmann::json;

const std::string kSrc = SWEEPBENCH_SOURCE_DIR;

json endpoints() {
  return {{"imu_serial_pty", "/dev/pts/9"},
          {"iio_dir", "/tmp/iio"},
          {"iio_device", "/tmp/iio/dev"},
          {"modbus_tcp", {{"host", "127.0.0.1"}, {"port", 1502}}},
          {"gpio_socket", "/tmp/gpio.sock"}};
}

json strobe_bench() {
  json b = json::parse(std::ifstream(kSrc + "/config/benches/sim-serial-strobe.json"));
  b.erase("from_endpoints");
  return b;
}

BenchConfig parse(const json& j) {
  // The endpoints as a file, as benchsim writes them.
  const std::string ep = ::testing::TempDir() + "/bench-config-endpoints.json";
  std::ofstream(ep) << endpoints().dump();
  return parse_bench_config(j, kSrc, "bench config: test.json", ep);
}

std::string error_of(const json& j) {
  try {
    parse(j);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST(BenchConfig, StrobeBenchLoadsWithGpioFromTheEndpointsAndRoundTrips) {
  const BenchConfig c = parse(strobe_bench());
  ASSERT_TRUE(c.gpio.has_value());
  EXPECT_EQ(c.gpio->backend, GpioBenchConfig::Backend::sim);
  EXPECT_EQ(c.gpio->lines.sim_socket_path, "/tmp/gpio.sock");
  EXPECT_TRUE(c.gpio->estop);
  EXPECT_TRUE(c.gpio->imu_strobe);
  ASSERT_TRUE(c.imu.nominal_rate_hz.has_value());
  EXPECT_EQ(*c.imu.nominal_rate_hz, 400.0);
  EXPECT_EQ(c.table->port, 1502);
  // The config as run parses back to the same thing.
  const json out = to_json(c);
  const BenchConfig again = parse(out);
  EXPECT_EQ(to_json(again), out);
}

TEST(BenchConfig, LibgpiodLinesRoundTrip) {
  json b = strobe_bench();
  b["gpio"] = {{"backend", "libgpiod"},
               {"chip", "/dev/gpiochip2"},
               {"lines", {{"estop", 17}, {"imu_strobe", 27}, {"table_enable", 22}}},
               {"estop_active_low", false},
               {"strobe_offset_s", -1e-5}};
  const BenchConfig c = parse(b);
  EXPECT_EQ(c.gpio->lines.chip_path, "/dev/gpiochip2");
  EXPECT_EQ(c.gpio->lines.estop_offset, 17);
  EXPECT_EQ(c.gpio->lines.imu_strobe_offset, 27);
  EXPECT_EQ(c.gpio->lines.table_enable_offset, 22);
  EXPECT_FALSE(c.gpio->lines.estop_active_low);
  EXPECT_EQ(to_json(parse(to_json(c))), to_json(c));
}

TEST(BenchConfig, BadGpioAndImuValuesNameTheirPath) {
  struct Case {
    const char* path;  // the field set to a bad value
    json value;
    const char* expect;  // in the message
  };
  const Case cases[] = {
      {"/gpio/backend", "spi", "gpio.backend: 'spi' is not libgpiod or sim"},
      {"/gpio/strobe_offset_s", 0.5, "gpio.strobe_offset_s: must be in [-0.1, 0.1] s"},
      {"/gpio/estop", "yes", "gpio.estop"},
      {"/gpio/chip", "/dev/gpiochip0", "gpio.chip: not used by the sim backend"},
      {"/gpio/colour", "red", "gpio.colour: unknown key"},
      {"/imu/nominal_rate_hz", 0, "imu.nominal_rate_hz: must be > 0"},
      {"/imu/nominal_rate_hz", "fast", "imu.nominal_rate_hz"},
  };
  for (const auto& c : cases) {
    json b = strobe_bench();
    b[json::json_pointer(c.path)] = c.value;
    const std::string e = error_of(b);
    EXPECT_NE(e.find(c.expect), std::string::npos) << c.path << ": " << e;
    EXPECT_NE(e.find("test.json"), std::string::npos) << e;
  }
  // libgpiod: a used input needs its line offset; the socket is the sim's only.
  json b = strobe_bench();
  b["gpio"] = {{"backend", "libgpiod"}, {"lines", {{"estop", 3}}}};
  EXPECT_NE(error_of(b).find("gpio.lines.imu_strobe: missing (the bench uses this input)"),
            std::string::npos)
      << error_of(b);
  b["gpio"] = {{"backend", "libgpiod"}, {"socket_path", "/x"}, {"lines", json::object()}};
  EXPECT_NE(error_of(b).find("gpio.socket_path: only for the sim backend"), std::string::npos)
      << error_of(b);
  b["gpio"] = {{"backend", "libgpiod"}, {"imu_strobe", false}, {"lines", {{"estop", 5000}}}};
  EXPECT_NE(error_of(b).find("gpio.lines.estop"), std::string::npos) << error_of(b);
}

}  // namespace
}  // namespace sweepbench::daemon
