#include "sim/scenario_devices.h"

#include <filesystem>
#include <stdexcept>
#include <vector>

#include "drivers/config_json.h"

namespace sweepbench::sim {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using drivers::config_json::boolean_field;
using drivers::config_json::Field;
using drivers::config_json::FieldRead;
using drivers::config_json::integer_field;
using drivers::config_json::number_field;
using drivers::config_json::NumberRange;
using drivers::config_json::object_field;
using drivers::config_json::Reader;
using drivers::config_json::string_field;
using drivers::config_json::uint64_field;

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
          device_section(t.imu_can.enabled, {string_field("layout", t.imu_can.layout, true)})},
         {"iio", device_section(t.iio.enabled, {integer_field("buffer_length",
                                                              t.iio.buffer_length, 2, 1 << 20)})},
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
                                                  NumberRange::non_negative())});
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
  }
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
