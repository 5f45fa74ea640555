// The drivers a bench config describes, built one way for `sweepbench capture` and the daemon.
#pragma once

#include <memory>
#include <nlohmann/json.hpp>

#include "daemon/config/bench_config.h"
#include "daemon/session/bench_session.h"
#include "drivers/gpio_lines.h"
#include "drivers/iio_adc_driver.h"
#include "drivers/imu_stream_driver.h"
#include "drivers/table_driver.h"

namespace sweepbench::daemon {

// The IMU driver of the configured transport (serial or CAN) with its frame layout (the
// shipped default when the config names none; CAN ids shifted by the position's id_offset),
// named config.stream_name(). Throws std::invalid_argument for a bad layout.
std::unique_ptr<drivers::ImuStreamDriver> make_imu_driver(const ImuConfig& config);

// The GPIO backend the config names (libgpiod chip or benchsim's socket), not yet configured.
std::unique_ptr<drivers::GpioLines> make_gpio(const GpioBenchConfig& config);

// The streams' descriptions in a run's config.json, the same for capture and the daemon: what
// the analysis applies to them later (latencies, time basis, strobe offset, nominal rates).
//   imu: device ("imu" or "imu-<position>"), quantity, sensitive axis and mounting sign,
//        latency_s, time_basis, strobe_offset_s, nominal_rate_hz (null when the bench does not
//        give it), position (only with the bench's `imus`);
//   adc: device, quantity, sysfs sampling rate and scaling, latency_s (the filter's delay).
nlohmann::json imu_stream_description(const BenchConfig& bench, const ImuConfig& imu, int axis,
                                      int sign, bool strobed);
nlohmann::json adc_stream_description(const BenchConfig& bench,
                                      const drivers::AngleStreamDevice& adc);

// The table driver's settings from the bench config.
drivers::TableDriverConfig table_driver_config(const TableConfig& config);

// The real drivers of a bench config (Modbus table, IIO ADC, serial/CAN IMU, libgpiod or
// benchsim GPIO). The config must outlive the factory.
class BenchDeviceFactory final : public DeviceFactory {
 public:
  explicit BenchDeviceFactory(const BenchConfig& bench) : bench_(bench) {}
  std::unique_ptr<drivers::TableDevice> make_table() override;
  std::unique_ptr<drivers::AngleStreamDevice> make_adc() override;
  std::unique_ptr<drivers::RateStreamDevice> make_imu(std::size_t index) override;
  std::unique_ptr<drivers::GpioLines> make_gpio() override;

 private:
  const BenchConfig& bench_;
};

}  // namespace sweepbench::daemon
