#include "daemon/session/bench_devices.h"

#include "drivers/can_transport.h"
#include "drivers/imu_can_driver.h"
#include "drivers/imu_serial_driver.h"

namespace sweepbench::daemon {

std::unique_ptr<drivers::ImuStreamDriver> make_imu_driver(const ImuConfig& c) {
  drivers::ImuStreamOptions o;
  o.stall_timeout_ms = c.stall_timeout_ms;
  o.read_wait_us = c.read_wait_us.value_or(-1);
  if (c.transport == ImuConfig::Transport::serial) {
    auto layout = c.layout_file.empty() ? drivers::ImuFrameLayout::default_serial()
                                        : drivers::ImuFrameLayout::load(c.layout_file);
    return std::make_unique<drivers::ImuSerialDriver>(c.stream_name(), c.serial, std::move(layout),
                                                      o);
  }
  auto layout = (c.layout_file.empty() ? drivers::CanImuLayout::default_can()
                                       : drivers::CanImuLayout::load(c.layout_file))
                    .with_id_offset(c.can_id_offset);
  drivers::CanTransportOptions can = c.can;
  for (const auto& f : layout.frames()) can.accept_ids.push_back(f.can_id);  // kernel filter
  return std::make_unique<drivers::ImuCanDriver>(c.stream_name(), drivers::make_can_transport(can),
                                                 std::move(layout), o);
}

drivers::TableDriverConfig table_driver_config(const TableConfig& t) {
  drivers::TableDriverConfig tc;
  tc.host = t.host;
  tc.port = t.port;
  tc.register_map_file = t.register_map_file;
  tc.keepalive_timeout_ms = t.keepalive_timeout_ms;
  tc.heartbeat_stall_ms = t.heartbeat_timeout_ms;
  return tc;
}

std::unique_ptr<drivers::GpioLines> make_gpio(const GpioBenchConfig& config) {
  if (config.backend == GpioBenchConfig::Backend::sim)
    return std::make_unique<drivers::SimGpio>(config.lines);
  return std::make_unique<drivers::LibgpiodGpio>(config.lines);
}

nlohmann::json imu_stream_description(const BenchConfig& bench, const ImuConfig& imu, int axis,
                                      int sign, bool strobed) {
  nlohmann::json d = {{"device", imu.stream_name()},
                      {"quantity", "rate_dps"},
                      {"sensitive_axis", std::string(1, "xyz"[axis])},
                      {"sign", sign},
                      {"latency_s", imu.latency_s},
                      {"time_basis", strobed ? "strobe" : "arrival"},
                      {"strobe_offset_s", strobed ? bench.gpio->strobe_offset_s : 0.0},
                      {"nominal_rate_hz", imu.nominal_rate_hz ? nlohmann::json(*imu.nominal_rate_hz)
                                                              : nlohmann::json(nullptr)}};
  if (!imu.position.empty()) d["position"] = imu.position;
  return d;
}

nlohmann::json adc_stream_description(const BenchConfig& bench,
                                      const drivers::AngleStreamDevice& adc) {
  return {{"device", "adc"},
          {"quantity", "angle_deg"},
          {"sampling_frequency_hz", adc.sampling_frequency_hz()},
          {"scale_mv_per_lsb", adc.scale_mv_per_lsb()},
          {"offset_lsb", adc.offset_lsb()},
          {"latency_s", bench.adc ? bench.adc->latency_s : 0.0}};
}

std::unique_ptr<drivers::TableDevice> BenchDeviceFactory::make_table() {
  if (!bench_.table) return nullptr;
  return std::make_unique<drivers::TableDriver>(table_driver_config(*bench_.table));
}

std::unique_ptr<drivers::AngleStreamDevice> BenchDeviceFactory::make_adc() {
  if (!bench_.adc) return nullptr;
  return std::make_unique<drivers::IioAdcDriver>("adc", bench_.adc->iio);
}

std::unique_ptr<drivers::RateStreamDevice> BenchDeviceFactory::make_imu(std::size_t index) {
  return make_imu_driver(bench_.imus.at(index));
}

std::unique_ptr<drivers::GpioLines> BenchDeviceFactory::make_gpio() {
  if (!bench_.gpio) return nullptr;
  return daemon::make_gpio(*bench_.gpio);
}

}  // namespace sweepbench::daemon
