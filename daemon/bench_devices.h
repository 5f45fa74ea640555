// The drivers a bench config describes, built one way for `sweepbench capture` and the daemon.
#pragma once

#include <memory>

#include "daemon/bench_config.h"
#include "drivers/gpio_lines.h"
#include "drivers/imu_stream_driver.h"
#include "drivers/table_driver.h"

namespace sweepbench::daemon {

// The IMU driver of the configured transport (serial or CAN) with its frame layout (the
// shipped default when the config names none). Throws std::invalid_argument for a bad layout.
std::unique_ptr<drivers::ImuStreamDriver> make_imu_driver(const ImuConfig& config);

// The GPIO backend the config names (libgpiod chip or benchsim's socket), not yet configured.
std::unique_ptr<drivers::GpioLines> make_gpio(const GpioBenchConfig& config);

// The table driver's settings from the bench config.
drivers::TableDriverConfig table_driver_config(const TableConfig& config);

}  // namespace sweepbench::daemon
