// The bench config (daemon/config/bench_config.h): the shipped sim benches load, to_json
// round-trips, and bad values are refused naming their JSON path (nothing is built from a config
// that fails). The traceability fields: station_id, fixture_id and calibration records (real
// calendar dates, due not before calibrated_on), each bad value refused at its path; expiry by the
// run's date.
#include <gtest/gtest.h>

#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>

#include "daemon/config/bench_config.h"
#include "daemon/session/bench_devices.h"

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
  ASSERT_TRUE(c.imu().nominal_rate_hz.has_value());
  EXPECT_EQ(*c.imu().nominal_rate_hz, 400.0);
  EXPECT_EQ(c.table->port, 1502);
  // The config as run parses back to the same thing.
  const json out = to_json(c);
  const BenchConfig again = parse(out);
  EXPECT_EQ(to_json(again), out);
}

TEST(BenchConfig, SocketCanInterfaceFromTheConfigOrTheEndpoints) {
  json b = json::parse(std::ifstream(kSrc + "/config/benches/sim-socketcan.json"));
  b.erase("from_endpoints");
  // No interface in the config and none in the endpoints: named, with where it was looked for.
  const std::string missing = error_of(b);
  EXPECT_NE(missing.find("imu.can.interface: missing (and no \"imu_can_interface\""),
            std::string::npos)
      << missing;
  const std::string ep = ::testing::TempDir() + "/bench-config-endpoints-can.json";
  json e = endpoints();
  e["imu_can_interface"] = "vcan0";
  std::ofstream(ep) << e.dump();
  const BenchConfig from_endpoints = parse_bench_config(b, kSrc, "bench config: test.json", ep);
  EXPECT_EQ(from_endpoints.imu().can.kind,
            sweepbench::drivers::CanTransportOptions::Kind::socketcan);
  EXPECT_EQ(from_endpoints.imu().can.interface, "vcan0");
  b["imu"]["can"]["interface"] = "can1";  // the config's own wins
  EXPECT_EQ(parse_bench_config(b, kSrc, "bench config: test.json", ep).imu().can.interface, "can1");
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

TEST(BenchConfig, ValidityLimitsHaveDefaultsAndRoundTrip) {
  json b = strobe_bench();
  const BenchConfig defaults = parse(b);
  EXPECT_DOUBLE_EQ(defaults.validity.max_tracking_error_pct, 20.0);
  EXPECT_DOUBLE_EQ(defaults.validity.max_thd_pct, 5.0);
  EXPECT_EQ(defaults.validity.max_lost_samples, 0u);
  b["validity"] = {{"max_thd_pct", 2.5}, {"max_lost_samples", 10}, {"table_ramp_s", 0.5}};
  const BenchConfig c = parse(b);
  EXPECT_DOUBLE_EQ(c.validity.max_thd_pct, 2.5);
  EXPECT_EQ(c.validity.max_lost_samples, 10u);
  const BenchConfig again = parse(to_json(c));
  EXPECT_DOUBLE_EQ(again.validity.max_thd_pct, 2.5);
  EXPECT_DOUBLE_EQ(again.validity.table_ramp_s, 0.5);
  EXPECT_EQ(again.validity.max_lost_samples, 10u);
}

// imu.read_wait_us: unset (the transport's default) leaves the config and its hash as they
// were; set, it reaches the driver options and round-trips.
TEST(BenchConfig, ReadWaitIsOptionalAndRoundTrips) {
  const BenchConfig plain = parse(strobe_bench());
  EXPECT_FALSE(plain.imu().read_wait_us.has_value());
  EXPECT_FALSE(to_json(plain)["imu"].contains("read_wait_us"));
  json b = strobe_bench();
  b["imu"]["read_wait_us"] = 1500;
  const BenchConfig c = parse(b);
  ASSERT_TRUE(c.imu().read_wait_us.has_value());
  EXPECT_EQ(*c.imu().read_wait_us, 1500);
  const json j = to_json(c);
  EXPECT_EQ(j["imu"]["read_wait_us"], 1500);
  EXPECT_EQ(to_json(parse_bench_config(j, kSrc, "again")), j);
  // The drivers built from them: the serial default is no wait, the given value reaches it.
  EXPECT_EQ(make_imu_driver(plain.imu())->read_wait_us(), 0);
  EXPECT_EQ(make_imu_driver(c.imu())->read_wait_us(), 1500);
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
      {"/imu/read_wait_us", 20001, "imu.read_wait_us"},
      {"/imu/read_wait_us", -1, "imu.read_wait_us"},
      {"/imu/read_wait_us", 1.5, "imu.read_wait_us"},
      {"/validity/max_thd_pct", 0, "validity.max_thd_pct"},
      {"/validity/max_tracking_error_pct", "20", "validity.max_tracking_error_pct"},
      {"/validity/table_ramp_s", -1, "validity.table_ramp_s"},
      {"/validity/max_low_snr_points_pct", 101, "validity.max_low_snr_points_pct"},
      {"/validity/max_lost_samples", -1, "validity.max_lost_samples"},
      {"/validity/max_clock_residual_us", 0, "validity.max_clock_residual_us"},
      {"/validity/max_thd", 5, "validity.max_thd: unknown key"},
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

// The shipped four-position bench: two serial, two CAN on one seqpacket bus told apart by
// id_offset; addresses from the endpoints' "imus" entries of the same position, the bus from
// the top.
json four_position_bench() {
  json b = json::parse(std::ifstream(kSrc + "/config/benches/sim-four-units.json"));
  b.erase("from_endpoints");
  return b;
}

BenchConfig parse_positions(const json& b) {
  json ep = endpoints();
  ep["imu_can_socket"] = "/tmp/bus.sock";
  ep["imus"] = {{{"position", "P1"}, {"imu_serial_pty", "/dev/pts/11"}},
                {{"position", "P2"}, {"imu_serial_pty", "/dev/pts/12"}},
                {{"position", "P3"}, {"imu_can_socket", "/tmp/bus.sock"}},
                {{"position", "P4"}, {"imu_can_socket", "/tmp/bus.sock"}}};
  const std::string file = ::testing::TempDir() + "/bench-config-endpoints-imus.json";
  std::ofstream(file) << ep.dump();
  return parse_bench_config(b, kSrc, "bench config: test.json", file);
}

std::string positions_error(const json& b) {
  try {
    parse_positions(b);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST(BenchConfig, FixturePositionsTakeTheirOwnAddressesAndRoundTrip) {
  const BenchConfig c = parse_positions(four_position_bench());
  ASSERT_EQ(c.imus.size(), 4u);
  EXPECT_TRUE(c.has_positions());
  EXPECT_EQ(c.imus[0].position, "P1");
  EXPECT_EQ(c.imus[0].serial.path, "/dev/pts/11");
  EXPECT_EQ(c.imus[1].serial.path, "/dev/pts/12");
  EXPECT_EQ(c.imus[2].can.socket_path, "/tmp/bus.sock");
  EXPECT_EQ(c.imus[2].can_id_offset, 0u);
  EXPECT_EQ(c.imus[3].can_id_offset, 0x10u);
  EXPECT_EQ(c.imus[3].stream_name(), "imu-P4");
  EXPECT_EQ(make_imu_driver(c.imus[2])->read_wait_us(), 4000);  // CAN's default wait
  const json j = to_json(c);
  EXPECT_FALSE(j.contains("imu"));
  ASSERT_EQ(j["imus"].size(), 4u);
  EXPECT_EQ(j["imus"][3]["can"]["id_offset"], 16);
  const BenchConfig again = parse_bench_config(j, kSrc, "again");
  EXPECT_EQ(to_json(again), j);
  // A single imu is no position: its config (and so its hash) is as it always was.
  const BenchConfig one = parse(strobe_bench());
  EXPECT_FALSE(one.has_positions());
  EXPECT_EQ(one.imu().stream_name(), "imu");
  EXPECT_FALSE(to_json(one).contains("imus"));
  EXPECT_FALSE(to_json(one)["imu"].contains("position"));
}

TEST(BenchConfig, BadFixturePositionsNameTheirEntry) {
  struct Case {
    const char* what;
    std::function<void(json&)> edit;
    const char* expect;
  };
  const Case cases[] = {
      {"both", [](json& b) { b["imu"] = b["imus"][0]; }, "imus: give either imu"},
      {"neither", [](json& b) { b.erase("imus"); }, "imu: missing (or imus"},
      {"empty", [](json& b) { b["imus"] = json::array(); },
       "imus: must hold 1-8 positions (got 0)"},
      {"nine",
       [](json& b) {
         while (b["imus"].size() < 9) b["imus"].push_back(b["imus"][0]);
       },
       "imus: must hold 1-8 positions (got 9)"},
      {"no position", [](json& b) { b["imus"][1].erase("position"); }, "imus[1].position: missing"},
      {"twice", [](json& b) { b["imus"][1]["position"] = "P1"; },
       "imus[1].position: 'P1' is given twice"},
      {"bad name", [](json& b) { b["imus"][2]["position"] = "P 3"; },
       "imus[2].position: 'P 3' may hold only"},
      {"long name", [](json& b) { b["imus"][2]["position"] = std::string(17, 'P'); },
       "imus[2].position: must be 1-16"},
      {"shared ids", [](json& b) { b["imus"][3]["can"].erase("id_offset"); },
       "imus[3].can.id_offset: frame id 0x101 on socket /tmp/bus.sock is also imus[2]'s (position "
       "P3)"},
      {"offset too far", [](json& b) { b["imus"][3]["can"]["id_offset"] = 0x700; },
       "imus[3].can.id_offset: can layout: id 0x101 + offset 0x700 exceeds 0x7FF"},
      {"serial with can",
       [](json& b) {
         b["imus"][0]["can"] = {{"kind", "seqpacket"}};
       },
       "imus[0].can: only for transport can"},
      {"bad axis", [](json& b) { b["imus"][1]["sensitive_axis"] = "w"; },
       "imus[1].sensitive_axis: 'w' is not x, y or z"},
      {"unknown key", [](json& b) { b["imus"][2]["colour"] = 1; }, "imus[2].colour: unknown key"},
      {"strobe",
       [](json& b) {
         b["gpio"] = {{"backend", "sim"}, {"socket_path", "/x"}, {"imu_strobe", true}};
       },
       "gpio.imu_strobe: the strobe times a single IMU, the bench has 4"},
  };
  for (const auto& c : cases) {
    json b = four_position_bench();
    c.edit(b);
    const std::string e = positions_error(b);
    EXPECT_NE(e.find(c.expect), std::string::npos) << c.what << ": " << e;
    EXPECT_NE(e.find("test.json"), std::string::npos) << c.what << ": " << e;
  }
  // A position without its own endpoints entry has no serial port to take.
  json b = four_position_bench();
  b["imus"][0]["position"] = "P9";
  EXPECT_NE(positions_error(b).find("imus[0].serial.path: missing (and no \"imu_serial_pty\""),
            std::string::npos)
      << positions_error(b);
}

json traced_bench() {
  json b = strobe_bench();
  b["station_id"] = "ST-03";
  b["fixture_id"] = "FX-12 rev B";
  b["calibrations"] = json::parse(R"([
    {"item": "angle sensor", "serial_number": "AS-778", "certificate": "DKD-2026-0456",
     "calibrated_on": "2026-01-15", "due": "2027-01-15"},
    {"item": "adc", "serial_number": "ADC-9", "due": "2024-02-29"}
  ])");
  return b;
}

TEST(BenchConfig, TraceabilityFieldsLoadAndRoundTrip) {
  const BenchConfig c = parse(traced_bench());
  EXPECT_EQ(c.station_id, "ST-03");
  EXPECT_EQ(c.fixture_id, "FX-12 rev B");
  ASSERT_EQ(c.calibrations.size(), 2u);
  EXPECT_EQ(c.calibrations[0].item, "angle sensor");
  EXPECT_EQ(c.calibrations[0].serial_number, "AS-778");
  EXPECT_EQ(c.calibrations[0].certificate, "DKD-2026-0456");
  ASSERT_TRUE(c.calibrations[0].calibrated_on.has_value());
  EXPECT_EQ(c.calibrations[0].calibrated_on->iso(), "2026-01-15");
  EXPECT_EQ(c.calibrations[0].due, (CalendarDate{2027, 1, 15}));
  EXPECT_EQ(c.calibrations[1].certificate, "");  // optional
  EXPECT_FALSE(c.calibrations[1].calibrated_on.has_value());
  EXPECT_EQ(c.calibrations[1].due.iso(), "2024-02-29");  // a leap day
  const json out = to_json(c);
  EXPECT_EQ(out["station_id"], "ST-03");
  EXPECT_EQ(out["calibrations"][0]["due"], "2027-01-15");
  EXPECT_EQ(to_json(parse(out)), out);
  // Without them: empty, and nothing written out.
  const BenchConfig plain = parse(strobe_bench());
  EXPECT_TRUE(plain.station_id.empty());
  EXPECT_TRUE(plain.calibrations.empty());
  EXPECT_FALSE(to_json(plain).contains("calibrations"));
  EXPECT_FALSE(to_json(plain).contains("station_id"));
}

TEST(BenchConfig, BadTraceabilityValuesNameTheirPath) {
  struct Case {
    const char* path;  // the field set to a bad value
    json value;
    const char* expect;  // in the message
  };
  const Case cases[] = {
      {"/station_id", "", "station_id: must not be empty"},
      {"/station_id", std::string(65, 'S'), "station_id: longer than 64 characters (got 65)"},
      {"/station_id", "ST\n1", "station_id: must be printable ASCII (character 3 is \\x0A)"},
      {"/station_id", 7, "station_id"},
      {"/fixture_id", "F\xc3\xa9", "fixture_id: must be printable ASCII (character 2 is \\xC3)"},
      {"/calibrations", json::object(), "calibrations"},
      {"/calibrations/0", "angle sensor", "calibrations[0]"},
      {"/calibrations/1/item", "thermometer",
       "calibrations[1].item: unknown item 'thermometer' (expected angle sensor, signal "
       "conditioner, adc, table or reference imu)"},
      {"/calibrations/1/serial_number", "", "calibrations[1].serial_number: must not be empty"},
      {"/calibrations/0/certificate", std::string(70, 'C'),
       "calibrations[0].certificate: longer than 64 characters (got 70)"},
      {"/calibrations/1/due", "2023-02-29",
       "calibrations[1].due: '2023-02-29' is not a calendar date written YYYY-MM-DD"},
      {"/calibrations/1/due", "2026-13-01", "calibrations[1].due: '2026-13-01' is not a calendar"},
      {"/calibrations/1/due", "2026-04-31", "calibrations[1].due: '2026-04-31' is not a calendar"},
      {"/calibrations/1/due", "2026-4-30", "calibrations[1].due: '2026-4-30' is not a calendar"},
      {"/calibrations/1/due", "20260430", "calibrations[1].due: '20260430' is not a calendar"},
      {"/calibrations/1/due", 20260430, "calibrations[1].due"},
      {"/calibrations/0/calibrated_on", "2026-00-10",
       "calibrations[0].calibrated_on: '2026-00-10' is not a calendar date"},
      {"/calibrations/0/due", "2026-01-14",
       "calibrations[0].due: 2026-01-14 is before calibrations[0].calibrated_on 2026-01-15"},
      {"/calibrations/1/colour", "red", "calibrations[1].colour: unknown key"},
  };
  for (const auto& c : cases) {
    json b = traced_bench();
    b[json::json_pointer(c.path)] = c.value;
    const std::string e = error_of(b);
    EXPECT_NE(e.find(c.expect), std::string::npos) << c.path << ": " << e;
    EXPECT_NE(e.find("test.json"), std::string::npos) << e;
  }
  // The required keys of a record.
  for (const char* key : {"item", "serial_number", "due"}) {
    json b = traced_bench();
    b["calibrations"][1].erase(key);
    const std::string e = error_of(b);
    EXPECT_NE(e.find(std::string("calibrations[1].") + key), std::string::npos) << key << ": " << e;
  }
  // Due on its calibration day is fine.
  json b = traced_bench();
  b["calibrations"][0]["due"] = "2026-01-15";
  EXPECT_EQ(error_of(b), "");
}

TEST(BenchConfig, CalendarDatesAndExpiryByTheRunDate) {
  EXPECT_EQ(parse_iso_date("2000-02-29"), (CalendarDate{2000, 2, 29}));  // divisible by 400
  EXPECT_FALSE(parse_iso_date("1900-02-29"));                            // by 100, not 400
  EXPECT_FALSE(parse_iso_date("2026-12-32"));
  EXPECT_FALSE(parse_iso_date("2026-12-1x"));
  EXPECT_FALSE(parse_iso_date(" 2026-12-17"));
  EXPECT_EQ(parse_iso_date("2026-12-31")->iso(), "2026-12-31");
  const BenchConfig c = parse(traced_bench());
  // The adc was due 2024-02-29: valid through that day, expired the day after.
  EXPECT_TRUE(expired_calibrations(c, {2024, 2, 29}).empty());
  const auto after = expired_calibrations(c, {2024, 3, 1});
  ASSERT_EQ(after.size(), 1u);
  EXPECT_EQ(after[0].serial_number, "ADC-9");
  EXPECT_EQ(expired_calibrations(c, {2027, 1, 16}).size(), 2u);
  EXPECT_EQ(expired_calibrations(c, {2027, 1, 15}).size(), 1u);
}

}  // namespace
}  // namespace sweepbench::daemon
