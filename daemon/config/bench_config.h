// The bench configuration: which devices a bench has, how to reach them, and the constants of
// the bench itself (feedback gain, known latencies, where runs go). JSON, read strictly like
// the drivers' layout files (drivers/config_json.h): unknown keys, wrong types and bad values
// throw std::invalid_argument "bench config: <file>: <json.path>: <problem>".
//
//   {
//     "name": "sim-serial",
//     "station_id": "ST-03",                       // optional: which station (report traceability)
//     "fixture_id": "FX-12",                       // optional: which mounting fixture
//     "calibrations": [                            // optional: the reference chain's records
//       {"item": "angle sensor", "serial_number": "AS-778", "certificate": "DKD-2026-0456",
//        "calibrated_on": "2026-01-15", "due": "2027-01-15"}
//     ],
//     "data_dir": "/var/lib/sweepbench",           // runs go to <data_dir>/runs/<run_id>/
//     "storage": {"min_free_mb": 64, "reserve_mb": 4},  // optional (docs/daemon.md "Disk"):
//                                                   //   a run starts only with its estimated
//                                                   //   recording + min_free_mb free; reserve_mb
//                                                   //   is held back for its report files
//     "from_endpoints": "/tmp/bench/endpoints.json", // optional: benchsim's endpoints file;
//                                                   //   fills every address left out below
//     "imu": {                                     // or "imus": [...], one per fixture
//                                                  //   position (imu_config.h)
//       "transport": "serial" | "can",
//       "layout": "config/imus/default-serial.json", // frame or CAN signal layout
//       "serial": {"path": "/dev/ttyUSB0", "baud": 921600, "parity": "N", "stop_bits": 1},
//       "can": {"kind": "socketcan", "interface": "can0"}   // or
//              {"kind": "seqpacket", "socket_path": "/run/imu_can.sock"},
//              // either with "id_offset": 0 (added to every frame id of the layout)
//       "sensitive_axis": "x",                     // the axis aligned with the table
//       "latency_s": 0.0,                          // known fixed transport latency, subtracted
//       "nominal_rate_hz": 400,                    // optional: datasheet output rate (drift_ppm)
//       "stall_timeout_ms": 200
//     },
//     "adc": {                                     // optional: the angle feedback
//       "sysfs_dir": "/sys/bus/iio/devices/iio:device0", "device": "/dev/iio:device0",
//       "channel": "voltage0", "gain_deg_per_v": 1.0, "offset_v": 0.0,
//       "scale_mv_per_lsb": null, "offset_lsb": null,   // null/absent: read from sysfs
//       "buffer_length": 4096, "latency_s": 0.0,    // latency: the ADC filter's group delay
//       "timestamp": "auto"                        // auto | required | off: the IIO timestamp
//     },                                           //   channel (auto: used when it exists)
//     "table": {                                   // optional: the table over Modbus TCP
//       "modbus_tcp": {"host": "127.0.0.1", "port": 502},
//       "register_map": "config/tables/generic.json",
//       "keepalive_timeout_ms": 500,               // the table stops itself this long after
//                                                  //   the daemon's keep-alive stops; 0 = off
//       "heartbeat_timeout_ms": 1000               // the table's heartbeat unchanged this long
//     },                                           //   = table hung: the run ends as a fault
//     "gpio": {                                    // optional: e-stop and IMU strobe inputs
//       "backend": "libgpiod" | "sim",
//       "chip": "/dev/gpiochip0",                  // libgpiod
//       "lines": {"estop": 17, "imu_strobe": 27, "table_enable": 22},  // libgpiod offsets
//       "socket_path": "/tmp/bench/gpio.sock",     // sim: benchsim's GPIO socket
//       "estop": true,                             // the e-stop input stops the table
//       "estop_active_low": true,
//       "imu_strobe": true,                        // IMU samples timed by their strobe edge
//       "strobe_offset_s": 0.0                     // strobe edge minus sample instant (the IMU's
//     }                                            //   declared convention), subtracted
//   }
// Relative file names resolve against the config file's folder, then the source tree.
// Only the serial path, the CAN socket path, the ADC paths, the Modbus address and the sim GPIO
// socket may come from the endpoints file; anything given in the config wins over it.
// With a strobe, imu.latency_s is not subtracted from the IMU's times (the edge marks the
// sample instant); it tells the strobe matcher the least delay from edge to frame
// (drivers/strobe_matcher.h).
//
// station_id, fixture_id and every text of a calibration record: 1-64 printable ASCII
// characters. A calibration's dates are real calendar dates written YYYY-MM-DD, `due` not before
// `calibrated_on`; `item`, `serial_number` and `due` are required, `certificate` and
// `calibrated_on` optional. A record is expired on any date after its `due` (valid through its
// due day); the daemon refuses a run on a date when one is (docs/daemon.md "Traceability").
#pragma once

#include <compare>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "daemon/config/imu_config.h"
#include "drivers/can_transport.h"
#include "drivers/gpio_lines.h"
#include "drivers/iio_adc_driver.h"
#include "drivers/imu_serial_driver.h"

namespace sweepbench::daemon {

struct AdcConfig {
  drivers::IioAdcOptions iio;
  double latency_s = 0.0;
};

struct TableConfig {
  std::string host = "127.0.0.1";
  int port = 502;
  std::string register_map_file;  // resolved
  // drivers::TableDriverConfig::keepalive_timeout_ms (its default): 0 off, else above the
  // driver's response timeout and at most 60000.
  int keepalive_timeout_ms = 500;
  // drivers::TableDriverConfig::heartbeat_stall_ms: the table's heartbeat unchanged this long
  // (or unread: link lost) ends a run as a fault (docs/table-interface.md "Heartbeat").
  // kMinHeartbeatTimeout_ms..60000.
  int heartbeat_timeout_ms = 1000;
};
inline constexpr int kMinHeartbeatTimeout_ms = 500;

struct GpioBenchConfig {
  enum class Backend { libgpiod, sim };
  Backend backend = Backend::libgpiod;
  drivers::GpioConfig lines;  // chip and offsets (libgpiod) or socket (sim)
  bool estop = true;
  bool imu_strobe = true;
  double strobe_offset_s = 0.0;
};

// A step's validity checks (docs/daemon.md "Validity checks"): a step whose measurement fails
// one is "invalid", never "fail" (a fixture fault must not reject a good unit).
struct ValidityLimits {
  // The reference's amplitude against the commanded one at every valid point, |A/A_cmd - 1|.
  double max_tracking_error_pct = 20.0;
  // The table's fade in and out, s: points whose window reaches within this of the motion's
  // first or last instant are not judged for tracking.
  double table_ramp_s = 1.0;
  // The reference's harmonics 2-5 at every valid point, sqrt(sum h_k^2) / h_1.
  double max_thd_pct = 5.0;
  // Analysis points inside the limits' band rejected for a low SNR, in % of those points.
  double max_low_snr_points_pct = 10.0;
  // Samples missing from either stream's clock grid over the step.
  std::uint64_t max_lost_samples = 0;
  // Each stream's timestamp residual around its clock model (robust sigma), us.
  double max_clock_residual_us = 50000.0;
};

// The data disk's margins (docs/daemon.md "Disk").
struct StorageConfig {
  // A run is refused unless its estimated recording plus this much is free on data_dir.
  std::uint64_t min_free_mb = 64;
  // Held back (a preallocated file in the run directory) for the report files; recording
  // stops as a fault ("no space left on device ...") when less than this is left free.
  std::uint64_t reserve_mb = 4;
};

// Where the bench's results go beyond its own index (docs/results.md): the fleet database.
//   "results": {"postgres": {"conninfo_file": "/etc/sweepbench/fleet.conninfo",  // or
//                            "conninfo": "host=db.factory port=5432 dbname=results user=bench",
//                            "retry_initial_s": 1, "retry_max_s": 60}}
// Exactly one of conninfo (a libpq connection string or URI) and conninfo_file (a file holding
// one, so no password sits in the bench config; read at each connection). A failed delivery is
// retried after retry_initial_s, doubling up to retry_max_s. Not part of to_json(): where results
// go is not a fact of the bench as run (its hash, config.json), and a conninfo may hold a password.
struct PostgresSinkConfig {
  std::string conninfo;          // "" when conninfo_file is given
  std::string conninfo_file;     // resolved; "" when conninfo is given
  double retry_initial_s = 1.0;  // (0, 3600]
  double retry_max_s = 60.0;     // [retry_initial_s, 86400]
};
struct ResultsConfig {
  std::optional<PostgresSinkConfig> postgres;
};

// station_id, fixture_id and the texts of a calibration record: at most this many bytes.
inline constexpr std::size_t kMaxTraceTextBytes = 64;

// A calendar date (proleptic Gregorian), as calibration records and the run date carry it.
struct CalendarDate {
  int year = 1970;
  int month = 1;  // 1-12
  int day = 1;    // 1-31, valid for the month
  auto operator<=>(const CalendarDate&) const = default;
  std::string iso() const;  // "2026-12-17"
};

// "YYYY-MM-DD" as a real calendar date (2026-02-29 is refused); nullopt otherwise.
std::optional<CalendarDate> parse_iso_date(std::string_view text);

// The items of the reference chain a calibration record may name.
inline constexpr const char* kCalibrationItems[] = {"angle sensor", "signal conditioner", "adc",
                                                    "table", "reference imu"};

// One calibration of the bench's reference chain.
struct CalibrationRecord {
  std::string item;  // one of kCalibrationItems
  std::string serial_number;
  std::string certificate;  // "" when not given
  std::optional<CalendarDate> calibrated_on;
  CalendarDate due;
  // Past due on `date`: date is after the due date (a record is valid through its due day).
  bool expired_on(const CalendarDate& date) const { return date > due; }
};

struct BenchConfig {
  std::string name;
  std::string station_id;  // "" when not given
  std::string fixture_id;  // "" when not given
  std::vector<CalibrationRecord> calibrations;
  std::string file;  // where it was read from ("" when parsed from memory)
  std::string data_dir;
  StorageConfig storage;
  ValidityLimits validity;
  ResultsConfig results;  // "results" (daemon/results/): the fleet database, if any
  // The units under test: one entry without a position (`imu`), or one per fixture position
  // (`imus`, imu_config.h), in config order. Never empty.
  std::vector<ImuConfig> imus{ImuConfig{}};
  std::optional<AdcConfig> adc;
  std::optional<TableConfig> table;
  std::optional<GpioBenchConfig> gpio;

  // The first (with `imu`: the only) IMU.
  ImuConfig& imu() { return imus.front(); }
  const ImuConfig& imu() const { return imus.front(); }
  // The bench lists fixture positions (`imus`), however many.
  bool has_positions() const { return !imus.front().position.empty(); }
};

// endpoints_file, if not empty, replaces the config's "from_endpoints".
BenchConfig load_bench_config(const std::string& file, const std::string& endpoints_file = "");
// base_dir: where relative paths resolve first. context: names the source in messages.
BenchConfig parse_bench_config(const nlohmann::json& j, const std::string& base_dir,
                               const std::string& context, const std::string& endpoints_file = "");
// The records of `config` past due on `date`, in config order.
std::vector<CalibrationRecord> expired_calibrations(const BenchConfig& config,
                                                    const CalendarDate& date);

// The config as it will be run: every path resolved, every default written out. Parsing this
// again gives the same BenchConfig.
nlohmann::json to_json(const BenchConfig& config);

}  // namespace sweepbench::daemon
