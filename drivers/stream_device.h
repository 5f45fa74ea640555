// What the daemon needs of a sampled stream, whatever produces it: the IMU's rate output
// (drivers/imu_stream_driver.h: serial or CAN) and the table's angle feedback
// (drivers/iio_adc_driver.h), or in-process twins in tests (tests/support/device_twins.h).
// A device's samples come out of its SPSC ring in order (one consumer thread, the recorder's);
// the lifecycle is drivers/device.h's.
#pragma once

#include <functional>
#include <string>

#include "drivers/device.h"
#include "drivers/samples.h"
#include "drivers/spsc_ring.h"

namespace sweepbench::drivers {

// Called from the capture thread with the new link status (timeout or disconnected) and a
// message naming the device and what happened.
using StreamLostCallback = std::function<void(IoStatus, const std::string&)>;

class RateStreamDevice : public Device {
 public:
  virtual SpscRing<RateSample>& samples() = 0;
  // Set before activate(); called once per loss (keep it short and thread-safe: the daemon
  // stops the table there).
  virtual void set_on_stream_lost(StreamLostCallback callback) = 0;
};

class AngleStreamDevice : public Device {
 public:
  virtual SpscRing<AngleSample>& samples() = 0;
  // Known after configure(): the sampling rate and the scaling the angle came through.
  virtual double sampling_frequency_hz() const = 0;
  virtual double scale_mv_per_lsb() const = 0;
  virtual double offset_lsb() const = 0;
};

}  // namespace sweepbench::drivers
