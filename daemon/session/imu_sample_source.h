// The consumer side of the IMU stream, shared by `sweepbench capture` and the daemon: pops the
// driver's ring and, when the bench has a strobe (bench config gpio.imu_strobe), the GPIO strobe
// ring too, and hands out samples carrying their strobe edge's time (drivers/strobe_matcher.h).
// Without a strobe it passes the ring's samples straight through.
//
// One thread (the recorder's). The GPIO lines must outlive it.
#pragma once

#include <nlohmann/json.hpp>
#include <optional>
#include <vector>

#include "drivers/gpio_lines.h"
#include "drivers/stream_device.h"
#include "drivers/strobe_matcher.h"

namespace sweepbench::daemon {

class ImuSampleSource {
 public:
  // gpio: nullptr, or the bench's lines; use_strobe: match its strobe edges to the samples;
  // latency_hint_s: the bench's known least delay from strobe edge to frame (imu.latency_s).
  ImuSampleSource(drivers::RateStreamDevice& imu, drivers::GpioLines* gpio, bool use_strobe,
                  double latency_hint_s);

  // Replaces `out` with the samples ready now, oldest first.
  void pop(std::vector<drivers::RateSample>& out);
  // After the driver has stopped: every sample still held (its edge is not coming).
  void finish(std::vector<drivers::RateSample>& out);

  bool strobed() const { return matcher_.has_value(); }
  // {"matched", "unmatched", "relocks", "late", "edges", "period_ns"} with a strobe, else empty.
  nlohmann::json counters() const;

 private:
  void pull();

  drivers::RateStreamDevice& imu_;
  drivers::GpioLines* gpio_;
  std::optional<drivers::StrobeMatcher> matcher_;
  std::vector<drivers::RateSample> buf_;
  std::vector<drivers::GpioEdge> edges_;
};

}  // namespace sweepbench::daemon
