// The bench's IMUs under test: one `imu`, or `imus` (one entry per fixture position, up to
// kMaxImuPositions, serial and CAN mixed; docs/daemon.md "Several units per sweep"). Parsed
// strictly as part of the bench config (bench_config.h): messages name the JSON path, e.g.
// "bench config: B.json: imus[2].can.id_offset: ...".
//
//   "imus": [
//     {"position": "P1", "transport": "serial", "serial": {"path": "/dev/ttyUSB0"}, ...},
//     {"position": "P3", "transport": "can",
//      "can": {"kind": "socketcan", "interface": "can0", "id_offset": "0x10"}, ...}
//   ]
// Each entry has every key of `imu` plus `position` (required: 1-16 characters of
// [A-Za-z0-9_-], unique). can.id_offset (default 0; allowed with `imu` too) is added to every
// frame id of the layout: CAN positions on one bus (the same interface or socket) must not
// share an id. With benchsim's endpoints file, an entry's addresses come from the endpoints'
// "imus" entry of the same position; a CAN entry falls back to the shared bus
// (imu_can_socket / imu_can_interface).
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "drivers/can_transport.h"
#include "drivers/config_json.h"
#include "drivers/imu_serial_driver.h"

namespace sweepbench::daemon {

inline constexpr std::size_t kMaxImuPositions = 8;
inline constexpr std::size_t kMaxPositionChars = 16;
inline constexpr std::uint64_t kMaxReadWaitUs = 20000;  // imu.read_wait_us

struct ImuConfig {
  enum class Transport { serial, can };
  // "" for a bench's single `imu`; the fixture position of an `imus` entry.
  std::string position;
  Transport transport = Transport::serial;
  std::string layout_file;  // resolved; empty = the DESIGN.md default of the transport
  drivers::SerialPortOptions serial;
  drivers::CanTransportOptions can;
  std::uint32_t can_id_offset = 0;  // added to every frame id of the CAN layout
  int sensitive_axis = 0;           // 0 x, 1 y, 2 z
  double latency_s = 0.0;
  std::optional<double> nominal_rate_hz;
  int stall_timeout_ms = 200;
  // Wait after a read that delivered data, us (docs/daemon.md `imu.read_wait_us`); unset: the
  // transport's default (serial 0, CAN 4000).
  std::optional<int> read_wait_us;

  // The device's and its recorded stream's name: "imu", or "imu-<position>".
  std::string stream_name() const { return position.empty() ? "imu" : "imu-" + position; }
};

namespace config_detail {
using drivers::config_json::Json;
using drivers::config_json::Reader;
// A relative name against base_dir, then the source tree.
std::string resolve(const std::string& name, const std::string& base_dir);
// A string member, or the endpoints file's key, or a failure naming both.
std::string string_or_endpoint(const Reader& r, const Json& obj, const std::string& path,
                               const char* key, const Json& endpoints, const char* endpoint_key);
}  // namespace config_detail

// The bench config's "imu" object (position "") or its "imus" array, checked across entries.
std::vector<ImuConfig> parse_imu_section(const drivers::config_json::Reader& r,
                                         const nlohmann::json* imu, const nlohmann::json* imus,
                                         const std::string& base_dir,
                                         const nlohmann::json& endpoints);
// One entry as to_json(BenchConfig) writes it (with "position" when it has one).
nlohmann::json imu_to_json(const ImuConfig& c);

}  // namespace sweepbench::daemon
