// The bench config keys of operator recovery and the kernel's IIO conventions:
// table.heartbeat_timeout_ms (default 1000, 500..60000, reaches the table driver) and
// adc.timestamp (auto | required | off), each bad value refused naming its JSON path, and both
// written back by to_json so a run's config.json says what was used.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "daemon/config/bench_config.h"
#include "daemon/session/bench_devices.h"

namespace sweepbench::daemon {
namespace {

using nlohmann::json;

json bench() {
  json b = json::parse(std::ifstream(std::string(SWEEPBENCH_SOURCE_DIR) +
                                     "/config/benches/sim-serial.json"));
  b.erase("from_endpoints");
  b["imu"]["serial"]["path"] = "/dev/pts/9";
  b["adc"]["sysfs_dir"] = "/tmp/iio";
  b["adc"]["device"] = "/tmp/iio/dev";
  b["table"]["modbus_tcp"] = {{"host", "127.0.0.1"}, {"port", 1502}};
  return b;
}

BenchConfig parse(const json& j) {
  return parse_bench_config(j, SWEEPBENCH_SOURCE_DIR, "bench config: test.json");
}

std::string error_of(const json& j) {
  try {
    parse(j);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST(BenchConfigRecovery, HeartbeatTimeoutDefaultsReachesTheDriverAndRoundTrips) {
  const BenchConfig d = parse(bench());
  EXPECT_EQ(d.table->heartbeat_timeout_ms, 1000);
  json b = bench();
  b["table"]["heartbeat_timeout_ms"] = 2500;
  const BenchConfig c = parse(b);
  EXPECT_EQ(c.table->heartbeat_timeout_ms, 2500);
  EXPECT_EQ(table_driver_config(*c.table).heartbeat_stall_ms, 2500);
  const json back = to_json(c);
  EXPECT_EQ(back["table"]["heartbeat_timeout_ms"], 2500);
  EXPECT_EQ(parse(back).table->heartbeat_timeout_ms, 2500);
}

TEST(BenchConfigRecovery, BadHeartbeatTimeoutsNameThePath) {
  for (const json& bad : {json(100), json(-1), json(1.5), json(true), json(70000)}) {
    json b = bench();
    b["table"]["heartbeat_timeout_ms"] = bad;
    const std::string e = error_of(b);
    EXPECT_NE(e.find("test.json: table.heartbeat_timeout_ms"), std::string::npos)
        << bad << ": " << e;
  }
  json b = bench();
  b["table"]["heartbeat_timeout_ms"] = 499;
  EXPECT_NE(error_of(b).find("must be at least 500 ms"), std::string::npos) << error_of(b);
}

TEST(BenchConfigRecovery, AdcTimestampModesParseAndRoundTrip) {
  EXPECT_EQ(parse(bench()).adc->iio.timestamp, drivers::IioTimestampMode::automatic);
  const std::pair<const char*, drivers::IioTimestampMode> modes[] = {
      {"auto", drivers::IioTimestampMode::automatic},
      {"required", drivers::IioTimestampMode::required},
      {"off", drivers::IioTimestampMode::off}};
  for (const auto& [name, mode] : modes) {
    json b = bench();
    b["adc"]["timestamp"] = name;
    const BenchConfig c = parse(b);
    EXPECT_EQ(c.adc->iio.timestamp, mode) << name;
    EXPECT_EQ(to_json(c)["adc"]["timestamp"], name);
  }
  json b = bench();
  b["adc"]["timestamp"] = "sometimes";
  EXPECT_NE(error_of(b).find("adc.timestamp: must be \"auto\", \"required\" or \"off\" (got "
                             "\"sometimes\")"),
            std::string::npos)
      << error_of(b);
  b["adc"]["timestamp"] = true;
  EXPECT_NE(error_of(b).find("adc.timestamp"), std::string::npos) << error_of(b);
}

}  // namespace
}  // namespace sweepbench::daemon
