#include "daemon/config/bench_config.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <stdexcept>

#include "drivers/config_json.h"
#include "drivers/table_driver.h"

namespace sweepbench::daemon {

namespace {

namespace fs = std::filesystem;
using drivers::config_json::index_path;
using drivers::config_json::Json;
using drivers::config_json::key_path;
using drivers::config_json::number_field;
using drivers::config_json::NumberRange;
using drivers::config_json::Reader;

// Calibration records a bench may list: a reference chain has a handful of instruments.
constexpr std::size_t kMaxCalibrationRecords = 64;

// text for a message, quoted: escaped (drivers/config_json.h escape_bytes), at most 24 bytes shown.
std::string message_quote(std::string_view text) {
  return "'" + drivers::config_json::escape_bytes(text.substr(0, 24)) +
         (text.size() > 24 ? "...'" : "'");
}

// A traceability text: 1-64 printable ASCII characters.
std::string trace_text(const Reader& r, const Json& v, const std::string& path) {
  const std::string& s = r.string(v, path);
  if (s.empty()) r.fail(path, "must not be empty");
  if (s.size() > kMaxTraceTextBytes)
    r.fail(path, "longer than " + std::to_string(kMaxTraceTextBytes) + " characters (got " +
                     std::to_string(s.size()) + ")");
  for (std::size_t i = 0; i < s.size(); ++i) {
    const auto c = static_cast<unsigned char>(s[i]);
    if (c < 0x20 || c > 0x7E) {
      char hex[8];
      std::snprintf(hex, sizeof hex, "\\x%02X", static_cast<unsigned>(c));
      r.fail(path,
             "must be printable ASCII (character " + std::to_string(i + 1) + " is " + hex + ")");
    }
  }
  return s;
}

CalendarDate date_field(const Reader& r, const Json& v, const std::string& path) {
  const std::string& s = r.string(v, path);
  const auto d = parse_iso_date(s);
  if (!d) r.fail(path, message_quote(s) + " is not a calendar date written YYYY-MM-DD");
  return *d;
}

CalibrationRecord parse_calibration(const Reader& r, const Json& j, const std::string& path) {
  r.expect_object(j, path, {"item", "serial_number", "certificate", "calibrated_on", "due"});
  CalibrationRecord c;
  const std::string item_path = key_path(path, "item");
  c.item = r.string(r.required(j, path, "item"), item_path);
  bool known = false;
  std::string expected;
  const std::size_t n = std::size(kCalibrationItems);
  for (std::size_t i = 0; i < n; ++i) {
    known = known || c.item == kCalibrationItems[i];
    expected += (i == 0 ? "" : i + 1 == n ? " or " : ", ") + std::string(kCalibrationItems[i]);
  }
  if (!known)
    r.fail(item_path, "unknown item " + message_quote(c.item) + " (expected " + expected + ")");
  c.serial_number =
      trace_text(r, r.required(j, path, "serial_number"), key_path(path, "serial_number"));
  if (const Json* v = Reader::optional(j, "certificate"))
    c.certificate = trace_text(r, *v, key_path(path, "certificate"));
  if (const Json* v = Reader::optional(j, "calibrated_on"))
    c.calibrated_on = date_field(r, *v, key_path(path, "calibrated_on"));
  c.due = date_field(r, r.required(j, path, "due"), key_path(path, "due"));
  if (c.calibrated_on && c.due < *c.calibrated_on)
    r.fail(key_path(path, "due"), c.due.iso() + " is before " + key_path(path, "calibrated_on") +
                                      " " + c.calibrated_on->iso());
  return c;
}

std::vector<CalibrationRecord> parse_calibrations(const Reader& r, const Json& j) {
  const Json& arr = r.expect_array(j, "calibrations");
  if (arr.size() > kMaxCalibrationRecords)
    r.fail("calibrations", "more than " + std::to_string(kMaxCalibrationRecords) +
                               " records (got " + std::to_string(arr.size()) + ")");
  std::vector<CalibrationRecord> out;
  for (std::size_t i = 0; i < arr.size(); ++i)
    out.push_back(parse_calibration(r, arr[i], index_path("calibrations", i)));
  return out;
}

using config_detail::resolve;
using config_detail::string_or_endpoint;

const Json* endpoint(const Json& endpoints, const char* key) {
  const auto it = endpoints.find(key);
  return it == endpoints.end() ? nullptr : &*it;
}

AdcConfig parse_adc(const Reader& r, const Json& j, const Json& ep) {
  r.expect_object(j, "adc",
                  {"sysfs_dir", "device", "channel", "gain_deg_per_v", "offset_v",
                   "scale_mv_per_lsb", "offset_lsb", "buffer_length", "latency_s", "timestamp"});
  AdcConfig c;
  c.iio.sysfs_dir = string_or_endpoint(r, j, "adc", "sysfs_dir", ep, "iio_dir");
  c.iio.device_path = string_or_endpoint(r, j, "adc", "device", ep, "iio_device");
  if (const Json* v = Reader::optional(j, "channel")) c.iio.channel = r.string(*v, "adc.channel");
  c.iio.gain_deg_per_v = r.number(r.required(j, "adc", "gain_deg_per_v"), "adc.gain_deg_per_v");
  if (c.iio.gain_deg_per_v == 0.0) r.fail("adc.gain_deg_per_v", "must not be 0");
  if (const Json* v = Reader::optional(j, "offset_v"))
    c.iio.feedback_offset_v = r.number(*v, "adc.offset_v");
  if (const Json* v = Reader::optional(j, "scale_mv_per_lsb"); v && !v->is_null()) {
    c.iio.scale_mv_per_lsb = r.number(*v, "adc.scale_mv_per_lsb");
    if (*c.iio.scale_mv_per_lsb <= 0) r.fail("adc.scale_mv_per_lsb", "must be > 0");
  }
  if (const Json* v = Reader::optional(j, "offset_lsb"); v && !v->is_null())
    c.iio.offset_lsb = r.number(*v, "adc.offset_lsb");
  if (const Json* v = Reader::optional(j, "buffer_length")) {
    c.iio.buffer_length_scans =
        static_cast<int>(r.unsigned_integer(*v, "adc.buffer_length", 1 << 20));
    if (c.iio.buffer_length_scans < 2) r.fail("adc.buffer_length", "must be >= 2");
  }
  if (const Json* v = Reader::optional(j, "latency_s")) {
    c.latency_s = r.number(*v, "adc.latency_s");
    if (c.latency_s < 0 || c.latency_s > 1) r.fail("adc.latency_s", "must be in [0, 1] s");
  }
  if (const Json* v = Reader::optional(j, "timestamp")) {
    const std::string& mode = r.string(*v, "adc.timestamp");
    if (mode == "auto")
      c.iio.timestamp = drivers::IioTimestampMode::automatic;
    else if (mode == "required")
      c.iio.timestamp = drivers::IioTimestampMode::required;
    else if (mode == "off")
      c.iio.timestamp = drivers::IioTimestampMode::off;
    else
      r.fail("adc.timestamp", "must be \"auto\", \"required\" or \"off\" (got \"" + mode + "\")");
  }
  return c;
}

TableConfig parse_table(const Reader& r, const Json& j, const std::string& base, const Json& ep) {
  r.expect_object(j, "table",
                  {"modbus_tcp", "register_map", "keepalive_timeout_ms", "heartbeat_timeout_ms"});
  TableConfig c;
  static const Json kEmpty = Json::object();
  const Json* m = Reader::optional(j, "modbus_tcp");
  const Json& mj = m ? *m : kEmpty;
  r.expect_object(mj, "table.modbus_tcp", {"host", "port"});
  const Json* e = endpoint(ep, "modbus_tcp");
  if (const Json* v = Reader::optional(mj, "host"))
    c.host = r.string(*v, "table.modbus_tcp.host");
  else if (e && e->contains("host"))
    c.host = (*e)["host"].get<std::string>();
  if (const Json* v = Reader::optional(mj, "port"))
    c.port = static_cast<int>(r.unsigned_integer(*v, "table.modbus_tcp.port", 65535));
  else if (e && e->contains("port"))
    c.port = (*e)["port"].get<int>();
  else
    r.fail("table.modbus_tcp.port", "missing (and no \"modbus_tcp\" in the endpoints file)");
  c.register_map_file = resolve(Reader::optional(j, "register_map")
                                    ? r.string(j["register_map"], "table.register_map")
                                    : std::string("config/tables/generic.json"),
                                base);
  if (!fs::exists(c.register_map_file))
    r.fail("table.register_map", "no such file " + c.register_map_file);
  if (const Json* v = Reader::optional(j, "keepalive_timeout_ms")) {
    c.keepalive_timeout_ms =
        static_cast<int>(r.unsigned_integer(*v, "table.keepalive_timeout_ms", 60000));
    // The driver refuses a timeout one unanswered request could exhaust; say so here, before
    // the self-check.
    const int response_ms = drivers::TableDriverConfig{}.response_timeout_ms;
    if (c.keepalive_timeout_ms != 0 && c.keepalive_timeout_ms <= response_ms)
      r.fail("table.keepalive_timeout_ms",
             "must be 0 (off) or above the table driver's response timeout (" +
                 std::to_string(response_ms) + " ms)");
  }
  if (const Json* v = Reader::optional(j, "heartbeat_timeout_ms")) {
    c.heartbeat_timeout_ms =
        static_cast<int>(r.unsigned_integer(*v, "table.heartbeat_timeout_ms", 60000));
    if (c.heartbeat_timeout_ms < kMinHeartbeatTimeout_ms)
      r.fail("table.heartbeat_timeout_ms",
             "must be at least " + std::to_string(kMinHeartbeatTimeout_ms) +
                 " ms (the heartbeat steps every 100 ms; one poll may take the 300 ms response "
                 "timeout)");
  }
  return c;
}

GpioBenchConfig parse_gpio(const Reader& r, const Json& j, const Json& ep) {
  r.expect_object(j, "gpio",
                  {"backend", "chip", "lines", "socket_path", "estop", "estop_active_low",
                   "imu_strobe", "strobe_offset_s"});
  GpioBenchConfig c;
  const std::string& backend = r.string(r.required(j, "gpio", "backend"), "gpio.backend");
  if (backend == "libgpiod") {
    c.backend = GpioBenchConfig::Backend::libgpiod;
  } else if (backend == "sim") {
    c.backend = GpioBenchConfig::Backend::sim;
  } else {
    r.fail("gpio.backend", "'" + backend + "' is not libgpiod or sim");
  }
  if (const Json* v = Reader::optional(j, "estop")) c.estop = r.boolean(*v, "gpio.estop");
  if (const Json* v = Reader::optional(j, "imu_strobe"))
    c.imu_strobe = r.boolean(*v, "gpio.imu_strobe");
  if (const Json* v = Reader::optional(j, "estop_active_low"))
    c.lines.estop_active_low = r.boolean(*v, "gpio.estop_active_low");
  if (const Json* v = Reader::optional(j, "strobe_offset_s")) {
    c.strobe_offset_s = r.number(*v, "gpio.strobe_offset_s");
    if (std::abs(c.strobe_offset_s) > 0.1)
      r.fail("gpio.strobe_offset_s", "must be in [-0.1, 0.1] s");
  }
  if (c.backend == GpioBenchConfig::Backend::sim) {
    for (const char* k : {"chip", "lines"})
      if (Reader::optional(j, k)) r.fail(key_path("gpio", k), "not used by the sim backend");
    c.lines.sim_socket_path = string_or_endpoint(r, j, "gpio", "socket_path", ep, "gpio_socket");
    return c;
  }
  if (Reader::optional(j, "socket_path")) r.fail("gpio.socket_path", "only for the sim backend");
  if (const Json* v = Reader::optional(j, "chip")) c.lines.chip_path = r.string(*v, "gpio.chip");
  const Json& lines = r.required(j, "gpio", "lines");
  r.expect_object(lines, "gpio.lines", {"estop", "imu_strobe", "table_enable"});
  auto offset = [&](const char* k, bool needed) {
    const Json* v = Reader::optional(lines, k);
    if (!v) {
      if (needed) r.fail(key_path("gpio.lines", k), "missing (the bench uses this input)");
      return -1;
    }
    return static_cast<int>(r.unsigned_integer(*v, key_path("gpio.lines", k), 1023));
  };
  c.lines.estop_offset = offset("estop", c.estop);
  c.lines.imu_strobe_offset = offset("imu_strobe", c.imu_strobe);
  c.lines.table_enable_offset = offset("table_enable", false);
  return c;
}

}  // namespace

std::string CalendarDate::iso() const {
  char text[16];
  std::snprintf(text, sizeof text, "%04d-%02d-%02d", year, month, day);
  return text;
}

std::optional<CalendarDate> parse_iso_date(std::string_view text) {
  if (text.size() != 10 || text[4] != '-' || text[7] != '-') return std::nullopt;
  auto digits = [&](std::size_t from, std::size_t count) -> int {
    int v = 0;
    for (std::size_t i = from; i < from + count; ++i) {
      if (text[i] < '0' || text[i] > '9') return -1;
      v = v * 10 + (text[i] - '0');
    }
    return v;
  };
  const CalendarDate d{digits(0, 4), digits(5, 2), digits(8, 2)};
  if (d.year < 1 || d.month < 1 || d.month > 12 || d.day < 1) return std::nullopt;
  const bool leap = (d.year % 4 == 0 && d.year % 100 != 0) || d.year % 400 == 0;
  static constexpr int kDays[] = {31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31};
  const int days = kDays[d.month - 1] + (d.month == 2 && leap ? 1 : 0);
  if (d.day > days) return std::nullopt;
  return d;
}

std::vector<CalibrationRecord> expired_calibrations(const BenchConfig& config,
                                                    const CalendarDate& date) {
  std::vector<CalibrationRecord> out;
  for (const auto& c : config.calibrations)
    if (c.expired_on(date)) out.push_back(c);
  return out;
}

namespace {

// "results": {"postgres": {...}} (bench_config.h PostgresSinkConfig).
ResultsConfig parse_results(const Reader& r, const Json& j, const std::string& base_dir) {
  r.expect_object(j, "results", {"postgres"});
  ResultsConfig c;
  const Json* pg = Reader::optional(j, "postgres");
  if (!pg) return c;
  r.expect_object(*pg, "results.postgres",
                  {"conninfo", "conninfo_file", "retry_initial_s", "retry_max_s"});
  PostgresSinkConfig p;
  const Json* info = Reader::optional(*pg, "conninfo");
  const Json* file = Reader::optional(*pg, "conninfo_file");
  if (info && file) r.fail("results.postgres", "give conninfo or conninfo_file, not both");
  if (!info && !file)
    r.fail("results.postgres", "needs conninfo (a libpq connection string) or conninfo_file");
  if (info) p.conninfo = r.non_empty_string(*info, "results.postgres.conninfo");
  if (file)
    p.conninfo_file =
        resolve(r.non_empty_string(*file, "results.postgres.conninfo_file"), base_dir);
  if (const Json* v = Reader::optional(*pg, "retry_initial_s"))
    p.retry_initial_s =
        r.number(*v, "results.postgres.retry_initial_s", {0.0, 3600.0, true, false, false});
  if (const Json* v = Reader::optional(*pg, "retry_max_s"))
    p.retry_max_s = r.number(*v, "results.postgres.retry_max_s",
                             {p.retry_initial_s, 86400.0, false, false, false});
  else
    p.retry_max_s = std::max(p.retry_max_s, p.retry_initial_s);
  c.postgres = p;
  return c;
}

}  // namespace

BenchConfig parse_bench_config(const Json& j, const std::string& base_dir,
                               const std::string& context, const std::string& endpoints_file) {
  const Reader r(context);
  r.expect_object(j, "",
                  {"name", "station_id", "fixture_id", "calibrations", "data_dir", "storage",
                   "validity", "from_endpoints", "imu", "imus", "adc", "table", "gpio", "results"});
  BenchConfig c;
  c.name = r.string(r.required(j, "", "name"), "name");
  if (const Json* v = Reader::optional(j, "station_id"))
    c.station_id = trace_text(r, *v, "station_id");
  if (const Json* v = Reader::optional(j, "fixture_id"))
    c.fixture_id = trace_text(r, *v, "fixture_id");
  if (const Json* v = Reader::optional(j, "calibrations"))
    c.calibrations = parse_calibrations(r, *v);
  c.data_dir = Reader::optional(j, "data_dir")
                   ? resolve(r.string(j["data_dir"], "data_dir"), base_dir)
                   : std::string("/var/lib/sweepbench");
  if (const Json* st = Reader::optional(j, "storage")) {
    r.expect_object(*st, "storage", {"min_free_mb", "reserve_mb"});
    if (const Json* v = Reader::optional(*st, "min_free_mb"))
      c.storage.min_free_mb = r.unsigned_integer(*v, "storage.min_free_mb", 1 << 20);
    if (const Json* v = Reader::optional(*st, "reserve_mb"))
      c.storage.reserve_mb = r.unsigned_integer(*v, "storage.reserve_mb", 4096);
  }
  if (const Json* v = Reader::optional(j, "validity")) {
    ValidityLimits& l = c.validity;
    r.read_object(
        *v, "validity",
        {number_field("max_tracking_error_pct", l.max_tracking_error_pct, NumberRange::positive()),
         number_field("table_ramp_s", l.table_ramp_s, {0.0, 600.0}),
         number_field("max_thd_pct", l.max_thd_pct, NumberRange::positive()),
         number_field("max_low_snr_points_pct", l.max_low_snr_points_pct, {0.0, 100.0}),
         {"max_lost_samples",
          [&l](const Reader& rl, const Json& x, const std::string& p) {
            l.max_lost_samples = rl.unsigned_integer(x, p, std::uint64_t{1} << 40);
          }},
         number_field("max_clock_residual_us", l.max_clock_residual_us, NumberRange::positive())});
  }
  Json endpoints = Json::object();
  std::string ep_file = endpoints_file;
  if (ep_file.empty() && Reader::optional(j, "from_endpoints"))
    ep_file = resolve(r.string(j["from_endpoints"], "from_endpoints"), base_dir);
  if (!ep_file.empty()) {
    endpoints = drivers::config_json::load_file(context + ": from_endpoints", ep_file);
    if (!endpoints.is_object()) r.fail("from_endpoints", ep_file + ": not a JSON object");
  }
  c.imus = parse_imu_section(r, Reader::optional(j, "imu"), Reader::optional(j, "imus"), base_dir,
                             endpoints);
  if (const Json* v = Reader::optional(j, "adc")) c.adc = parse_adc(r, *v, endpoints);
  if (const Json* v = Reader::optional(j, "table"))
    c.table = parse_table(r, *v, base_dir, endpoints);
  if (const Json* v = Reader::optional(j, "gpio")) c.gpio = parse_gpio(r, *v, endpoints);
  if (c.gpio && c.gpio->imu_strobe && c.imus.size() > 1)
    r.fail("gpio.imu_strobe", "the strobe times a single IMU, the bench has " +
                                  std::to_string(c.imus.size()) + " (imus)");
  if (const Json* v = Reader::optional(j, "results")) c.results = parse_results(r, *v, base_dir);
  return c;
}

BenchConfig load_bench_config(const std::string& file, const std::string& endpoints_file) {
  const std::string context = "bench config: " + file;
  const Json j = drivers::config_json::load_file("bench config", file);
  BenchConfig c =
      parse_bench_config(j, fs::absolute(file).parent_path().string(), context, endpoints_file);
  c.file = fs::absolute(file).string();
  return c;
}

namespace {

Json validity_json(const ValidityLimits& v) {
  return {{"max_tracking_error_pct", v.max_tracking_error_pct},
          {"table_ramp_s", v.table_ramp_s},
          {"max_thd_pct", v.max_thd_pct},
          {"max_low_snr_points_pct", v.max_low_snr_points_pct},
          {"max_lost_samples", v.max_lost_samples},
          {"max_clock_residual_us", v.max_clock_residual_us}};
}

}  // namespace

Json to_json(const BenchConfig& c) {
  Json j = {
      {"name", c.name},
      {"data_dir", c.data_dir},
      {"storage", {{"min_free_mb", c.storage.min_free_mb}, {"reserve_mb", c.storage.reserve_mb}}},
      {"validity", validity_json(c.validity)}};
  if (c.has_positions()) {
    j["imus"] = Json::array();
    for (const ImuConfig& imu : c.imus) j["imus"].push_back(imu_to_json(imu));
  } else {
    j["imu"] = imu_to_json(c.imu());
  }
  if (!c.station_id.empty()) j["station_id"] = c.station_id;
  if (!c.fixture_id.empty()) j["fixture_id"] = c.fixture_id;
  if (!c.calibrations.empty()) {
    Json cal = Json::array();
    for (const auto& k : c.calibrations) {
      Json e = {{"item", k.item}, {"serial_number", k.serial_number}, {"due", k.due.iso()}};
      if (!k.certificate.empty()) e["certificate"] = k.certificate;
      if (k.calibrated_on) e["calibrated_on"] = k.calibrated_on->iso();
      cal.push_back(e);
    }
    j["calibrations"] = cal;
  }
  if (c.adc) {
    const auto& a = c.adc->iio;
    j["adc"] = {
        {"sysfs_dir", a.sysfs_dir},
        {"device", a.device_path},
        {"channel", a.channel},
        {"gain_deg_per_v", a.gain_deg_per_v},
        {"offset_v", a.feedback_offset_v},
        {"scale_mv_per_lsb", a.scale_mv_per_lsb ? Json(*a.scale_mv_per_lsb) : Json(nullptr)},
        {"offset_lsb", a.offset_lsb ? Json(*a.offset_lsb) : Json(nullptr)},
        {"buffer_length", a.buffer_length_scans},
        {"latency_s", c.adc->latency_s},
        {"timestamp", a.timestamp == drivers::IioTimestampMode::required ? "required"
                      : a.timestamp == drivers::IioTimestampMode::off    ? "off"
                                                                         : "auto"}};
  }
  if (c.table) {
    j["table"] = {{"modbus_tcp", {{"host", c.table->host}, {"port", c.table->port}}},
                  {"register_map", c.table->register_map_file},
                  {"keepalive_timeout_ms", c.table->keepalive_timeout_ms},
                  {"heartbeat_timeout_ms", c.table->heartbeat_timeout_ms}};
  }
  if (c.gpio) {
    const auto& g = *c.gpio;
    Json gj = {{"estop", g.estop},
               {"estop_active_low", g.lines.estop_active_low},
               {"imu_strobe", g.imu_strobe},
               {"strobe_offset_s", g.strobe_offset_s}};
    if (g.backend == GpioBenchConfig::Backend::sim) {
      gj["backend"] = "sim";
      gj["socket_path"] = g.lines.sim_socket_path;
    } else {
      gj["backend"] = "libgpiod";
      gj["chip"] = g.lines.chip_path;
      Json lines = Json::object();
      if (g.lines.estop_offset >= 0) lines["estop"] = g.lines.estop_offset;
      if (g.lines.imu_strobe_offset >= 0) lines["imu_strobe"] = g.lines.imu_strobe_offset;
      if (g.lines.table_enable_offset >= 0) lines["table_enable"] = g.lines.table_enable_offset;
      gj["lines"] = lines;
    }
    j["gpio"] = gj;
  }
  return j;
}

}  // namespace sweepbench::daemon
