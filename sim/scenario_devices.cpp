#include "sim/scenario_devices.h"

#include <net/if.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <stdexcept>
#include <vector>

#include "drivers/can_codec.h"
#include "drivers/config_json.h"
#include "drivers/iio_scan.h"

namespace sweepbench::sim {
namespace {

namespace fs = std::filesystem;
using drivers::config_json::boolean_field;
using drivers::config_json::Field;
using drivers::config_json::FieldRead;
using drivers::config_json::index_path;
using drivers::config_json::integer_field;
using drivers::config_json::key_path;
using drivers::config_json::number_field;
using drivers::config_json::NumberRange;
using drivers::config_json::object_field;
using drivers::config_json::Reader;
using drivers::config_json::string_field;
using drivers::config_json::uint64_field;
using nlohmann::json;

// A device section: an object enables it (with its options), true enables it with the
// defaults, false disables it.
FieldRead device_section(bool& enabled, std::vector<Field> options) {
  return [&enabled, options = std::move(options)](const Reader& r, const json& v,
                                                  const std::string& p) {
    if (v.is_boolean()) {
      enabled = v.get<bool>();
      return;
    }
    if (!v.is_object())
      r.fail(p, "expected an object (enabled, with options) or false, got " +
                    std::string(v.type_name()));
    enabled = true;
    r.read_object(v, p, options);
  };
}

// A layout/map file: absolute, else relative to the scenario's folder, else to the source tree.
std::string resolve_file(const Reader& r, const std::string& file, const std::string& base_dir,
                         const std::string& path) {
  if (file.empty()) return file;
  const fs::path f(file);
  if (f.is_absolute()) {
    if (!fs::exists(f)) r.fail(path, "no such file '" + file + "'");
    return file;
  }
  for (const fs::path& dir : {fs::path(base_dir), fs::path(SWEEPBENCH_SOURCE_DIR)}) {
    if (fs::exists(dir / f)) return (dir / f).string();
  }
  r.fail(path, "no such file '" + file + "' (looked in " + base_dir + " and " +
                   SWEEPBENCH_SOURCE_DIR + ")");
}

// faults.table.nonconforming: an array of deviation names (scenario_devices.h TableDeviations).
FieldRead read_table_deviations(TableFaults& table) {
  return [&table](const Reader& r, const json& v, const std::string& p) {
    if (!v.is_array()) r.fail(p, "expected an array of names");
    TableDeviations& d = table.nonconforming;
    const std::pair<const char*, bool*> names[] = {
        {"command_not_cleared", &d.command_not_cleared}, {"stop_ends_done", &d.stop_ends_done},
        {"start_restarts", &d.start_restarts},           {"reset_keeps_estop", &d.reset_keeps_estop},
        {"freq_held_at_rest", &d.freq_held_at_rest},     {"heartbeat_frozen", &d.heartbeat_frozen},
        {"ignore_keepalive", &d.ignore_keepalive}};
    for (std::size_t i = 0; i < v.size(); ++i) {
      const std::string path = p + "[" + std::to_string(i) + "]";
      const std::string& name = r.string(v[i], path);
      bool found = false;
      std::string known;
      for (const auto& [n, flag] : names) {
        known += (known.empty() ? "" : ", ") + std::string(n);
        if (name == n) *flag = found = true;
      }
      if (!found) r.fail(path, "unknown deviation '" + name + "' (known: " + known + ")");
    }
  };
}

// The IIO variant knobs (scenario_devices.h IioTransport): names the kernel uses, a voltage
// type that holds the ADC's bits.
void check_iio_variant(const Reader& r, const IioTransport& iio, int adc_bits) {
  const std::string& f = iio.sampling_frequency_attr;
  if (f != "sampling_frequency" && f != "in_voltage_sampling_frequency" &&
      f != "in_voltage0_sampling_frequency")
    r.fail("transports.iio.sampling_frequency_attr",
           "must be \"sampling_frequency\", \"in_voltage_sampling_frequency\" or "
           "\"in_voltage0_sampling_frequency\" (got \"" + f + "\")");
  if (iio.scale_attr != "in_voltage0_scale" && iio.scale_attr != "in_voltage_scale")
    r.fail("transports.iio.scale_attr",
           "must be \"in_voltage0_scale\" or \"in_voltage_scale\" (got \"" + iio.scale_attr +
               "\")");
  if (iio.voltage_type.empty() || adc_bits == 0) return;
  drivers::IioScanType type;
  try {
    type = drivers::parse_iio_scan_type(iio.voltage_type);
  } catch (const std::invalid_argument& e) {
    r.fail("transports.iio.voltage_type", e.what());
  }
  if (!type.is_signed || type.repeat != 1 || static_cast<int>(type.real_bits) < adc_bits)
    r.fail("transports.iio.voltage_type",
           "'" + iio.voltage_type + "' must be signed, without repeat, with at least the " +
               std::to_string(adc_bits) + " real bits of reference.adc.bits");
}

void read_stream_faults(const Reader& r, const json& v, const std::string& p, ImuStreamFaults& f,
                        bool serial) {
  std::vector<Field> fields = {
      uint64_field("drop_every_n", f.drop_every_n),
      number_field("stall_at_s", f.stall_at_s, NumberRange::non_negative()),
      number_field("stall_s", f.stall_s, NumberRange::positive()),
      number_field("close_at_s", f.close_at_s, NumberRange::non_negative())};
  if (serial) {
    fields.push_back(uint64_field("corrupt_every_n", f.corrupt_every_n));
    fields.push_back(uint64_field("garbage_every_n", f.garbage_every_n));
    fields.push_back(integer_field("garbage_bytes", f.garbage_bytes, 1, 256));
  }
  r.read_object(v, p, fields);
}

// "imus[2] (\"P3\")": how errors name a position.
std::string position_label(const Scenario& sc, std::size_t i) {
  return index_path("imus", i) + " (\"" + sc.imus[i].position + "\")";
}

drivers::CanImuLayout load_can_layout(const Reader& r, const std::string& file) {
  try {
    return file.empty() ? drivers::CanImuLayout::default_can() : drivers::CanImuLayout::load(file);
  } catch (const std::invalid_argument& e) {
    r.fail("transports.imu_can.layout", e.what());
  }
}

// The CAN buses of the positions (scenario_devices.h CanBusSpec), in order of first use. On
// SocketCAN a bus is an interface, so a can_bus naming the default interface is the default bus.
std::vector<CanBusSpec> group_can_buses(const Reader& r, const Scenario& sc,
                                        const std::string& interface) {
  std::vector<CanBusSpec> buses;
  for (std::size_t i = 0; i < sc.imus.size(); ++i) {
    const ImuPosition& u = sc.imus[i];
    if (u.transport != ImuTransportKind::can) continue;
    std::string name = u.can_bus;
    if (!interface.empty() && name.size() >= IFNAMSIZ)
      r.fail(key_path(index_path("imus", i), "can_bus"),
             "\"" + name + "\" is not a SocketCAN interface name (at most " +
                 std::to_string(IFNAMSIZ - 1) +
                 " characters; transports.imu_can.interface is set)");
    if (!interface.empty() && name == interface) name.clear();
    auto bus = std::find_if(buses.begin(), buses.end(),
                            [&name](const CanBusSpec& b) { return b.name == name; });
    if (bus == buses.end()) {
      CanBusSpec b;
      b.name = name;
      if (!interface.empty())
        b.interface = name.empty() ? interface : name;
      else
        b.socket_file = name.empty() ? "imu_can.sock" : "imu_can-" + name + ".sock";
      buses.push_back(std::move(b));
      bus = buses.end() - 1;
    }
    bus->positions.push_back(i);
  }
  return buses;
}

// Each CAN position's ids (layout + offset) valid; on one bus, no id used twice.
void check_can_ids(const Reader& r, const Scenario& sc, const std::string& layout_file,
                   const std::vector<CanBusSpec>& buses) {
  const drivers::CanImuLayout base = load_can_layout(r, layout_file);
  for (const CanBusSpec& bus : buses) {
    const std::string where = bus.name.empty() ? "the shared bus" : "bus \"" + bus.name + "\"";
    std::vector<std::pair<std::size_t, std::vector<canid_t>>> seen;
    for (const std::size_t i : bus.positions) {
      const ImuPosition& u = sc.imus[i];
      const std::string path = key_path(index_path("imus", i), "can_id_offset");
      std::vector<canid_t> ids;
      try {
        const drivers::CanImuLayout shifted = base.with_id_offset(u.can_id_offset);
        for (const auto& f : shifted.frames()) ids.push_back(f.can_id);
      } catch (const std::invalid_argument& e) {
        r.fail(path, e.what());
      }
      for (const auto& [k, other] : seen)
        for (const canid_t id : ids)
          if (std::find(other.begin(), other.end(), id) != other.end()) {
            char hex[16];
            std::snprintf(hex, sizeof hex, "0x%X", static_cast<unsigned>(id & CAN_EFF_MASK));
            r.fail(path, position_label(sc, i) + " and " + position_label(sc, k) +
                             " both send CAN id " + hex + " on " + where +
                             " (give them can_id_offsets whose ids do not overlap)");
          }
      seen.emplace_back(i, std::move(ids));
    }
  }
}

bool explicitly_disabled(const Scenario& sc, const char* transport) {
  const json& t = sc.transports;
  return t.is_object() && t.contains(transport) && t[transport].is_boolean() &&
         !t[transport].get<bool>();
}

// scenario.imus: per-position faults, the transports they need, the CAN buses and their ids.
void read_imu_positions(const Reader& r, const Scenario& sc, DeviceScenario& d) {
  for (const char* key : {"imu_serial", "imu_can"})
    if (sc.faults.is_object() && sc.faults.contains(key))
      r.fail(key_path("faults", key),
             "not with imus (give each position's faults in imus[i].faults)");
  bool serial = false;
  bool can = false;
  for (std::size_t i = 0; i < sc.imus.size(); ++i) {
    const ImuPosition& u = sc.imus[i];
    const bool on_serial = u.transport == ImuTransportKind::serial;
    (on_serial ? serial : can) = true;
    ImuStreamFaults f;
    if (!u.faults.is_null())
      read_stream_faults(r, u.faults, key_path(index_path("imus", i), "faults"), f, on_serial);
    d.position_faults.push_back(f);
    const char* transport = on_serial ? "imu_serial" : "imu_can";
    if (explicitly_disabled(sc, transport))
      r.fail(key_path("transports", transport),
             "false, but " + position_label(sc, i) + " sends on it");
  }
  d.transports.imu_serial.enabled = serial;
  d.transports.imu_can.enabled = can;
  if (!can) return;
  d.can_buses = group_can_buses(r, sc, d.transports.imu_can.interface);
  check_can_ids(r, sc, d.transports.imu_can.layout, d.can_buses);
}

DeviceScenario parse_devices(const Scenario& scenario, const std::string& base_dir) {
  const Reader r(kScenarioContext);
  DeviceScenario d;
  DeviceTransports& t = d.transports;
  const bool has_adc =
      scenario.reference.quantity == ReferenceQuantity::angle && scenario.reference.adc;
  t.iio.enabled = has_adc;

  if (!scenario.transports.is_null()) {
    r.read_object(
        scenario.transports, "transports",
        {string_field("run_dir", t.run_dir, true),
         {"modbus_tcp", device_section(t.modbus_tcp.enabled,
                                       {string_field("host", t.modbus_tcp.host, true),
                                        integer_field("port", t.modbus_tcp.port, 0, 65535),
                                        string_field("register_map", t.modbus_tcp.register_map,
                                                     true)})},
         {"modbus_rtu", device_section(t.modbus_rtu.enabled, {})},
         {"imu_serial",
          device_section(t.imu_serial.enabled, {string_field("layout", t.imu_serial.layout, true)})},
         {"imu_can",
          device_section(t.imu_can.enabled, {string_field("layout", t.imu_can.layout, true),
                                             string_field("interface", t.imu_can.interface, true)})},
         {"iio", device_section(
                     t.iio.enabled,
                     {integer_field("buffer_length", t.iio.buffer_length, 2, 1 << 20),
                      string_field("sampling_frequency_attr", t.iio.sampling_frequency_attr, true),
                      string_field("scale_attr", t.iio.scale_attr, true),
                      boolean_field("timestamp", t.iio.timestamp),
                      string_field("voltage_type", t.iio.voltage_type),
                      integer_field("extra_channels", t.iio.extra_channels, 0, 8)})},
         {"gpio", device_section(t.gpio.enabled, {})}});
    t.modbus_tcp.register_map =
        resolve_file(r, t.modbus_tcp.register_map, base_dir, "transports.modbus_tcp.register_map");
    t.imu_serial.layout =
        resolve_file(r, t.imu_serial.layout, base_dir, "transports.imu_serial.layout");
    t.imu_can.layout = resolve_file(r, t.imu_can.layout, base_dir, "transports.imu_can.layout");
    if (t.iio.enabled && !has_adc)
      r.fail("transports.iio",
              "needs reference.quantity \"angle\" with reference.adc (the IIO device is the "
              "angle-feedback ADC)");
    check_iio_variant(r, t.iio, has_adc ? scenario.reference.adc->bits : 0);
  }

  DeviceFaults& f = d.faults;
  if (!scenario.faults.is_null()) {
    r.read_object(
        scenario.faults, "faults",
        {object_field("modbus",
                      [&f](const Reader& rm, const json& v, const std::string& p) {
                        rm.read_object(
                            v, p,
                            {uint64_field("exception_at_request", f.modbus.exception_at_request),
                             integer_field("exception_code", f.modbus.exception_code, 1, 255),
                             uint64_field("stall_at_request", f.modbus.stall_at_request),
                             number_field("stall_s", f.modbus.stall_s, {0.0, 60.0, true}),
                             uint64_field("drop_at_request", f.modbus.drop_at_request)});
                      }),
         object_field("table",
                      [&f](const Reader& rt, const json& v, const std::string& p) {
                        rt.read_object(v, p,
                                    {boolean_field("refuse_start", f.table.refuse_start),
                                     number_field("fault_after_start_s",
                                                  f.table.fault_after_start_s,
                                                  NumberRange::non_negative()),
                                     {"nonconforming", read_table_deviations(f.table)}});
                      }),
         object_field("imu_serial",
                      [&f](const Reader& rs, const json& v, const std::string& p) {
                        read_stream_faults(rs, v, p, f.imu_serial, true);
                      }),
         object_field("imu_can",
                      [&f](const Reader& rc, const json& v, const std::string& p) {
                        read_stream_faults(rc, v, p, f.imu_can, false);
                      }),
         object_field("adc", [&f](const Reader& ra, const json& v, const std::string& p) {
           ra.read_object(v, p,
                       {number_field("overrun_at_s", f.adc.overrun_at_s,
                                     NumberRange::non_negative()),
                        number_field("overrun_s", f.adc.overrun_s, NumberRange::positive())});
         })});
  }

  if (!scenario.gpio.is_null()) {
    r.read_object(scenario.gpio, "gpio",
                  {number_field("estop_at_s", d.gpio.estop_at_s, NumberRange::non_negative()),
                   boolean_field("imu_strobe", d.gpio.imu_strobe)});
    if (!t.gpio.enabled && (d.gpio.imu_strobe || d.gpio.estop_at_s != kNever))
      r.fail("gpio", "needs transports.gpio enabled");
    if (d.gpio.imu_strobe && !scenario.imus.empty())
      r.fail("gpio.imu_strobe", "the strobe times a single IMU; use imu (not imus)");
  }
  if (!scenario.imus.empty()) read_imu_positions(r, scenario, d);
  return d;
}

}  // namespace

DeviceScenario parse_device_scenario(const Scenario& scenario, const std::string& base_dir) {
  try {
    return parse_devices(scenario, base_dir);
  } catch (const ScenarioError&) {
    throw;
  } catch (const std::invalid_argument& e) {  // the reader's errors: "scenario: <path>: ..."
    throw ScenarioError(e.what());
  }
}

}  // namespace sweepbench::sim
