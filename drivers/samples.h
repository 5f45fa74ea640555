// Sample types carried from capture on: what a driver pushes into its ring, what the recorder
// writes and what the analysis reads. Device time and host time stay together in one struct
// from the moment of capture, so no later stage has to guess which read delivered a sample.
//
// Times are ns of CLOCK_MONOTONIC unless stated; -1 means "not available". All types are
// trivially copyable so rings and raw stream files can move them with memcpy.
#pragma once

#include <cstdint>
#include <type_traits>

namespace sweepbench::drivers {

// One angular-rate sample of the IMU under test (all three axes).
struct RateSample {
  // Device sample counter, unwrapped (continues across the wire counter's wrap) where the
  // transport carries one; strictly increasing within a stream.
  std::uint32_t counter = 0;
  // CLOCK_MONOTONIC just before and just after the read() that delivered the sample's last
  // byte/frame: the true arrival lies between them.
  std::int64_t t_host_before_ns = -1;
  std::int64_t t_host_after_ns = -1;
  // Kernel receive timestamp (SO_TIMESTAMPNS on CAN), or -1.
  std::int64_t t_kernel_ns = -1;
  // Kernel timestamp of the IMU's sample-strobe GPIO edge matched to this sample, or -1.
  std::int64_t t_strobe_ns = -1;
  double rate_dps[3] = {0.0, 0.0, 0.0};  // x, y, z in deg/s
  std::uint8_t status = 0;               // device status byte, 0 = ok
};

// One sample of the table's angle feedback (ADC via IIO).
struct AngleSample {
  std::uint64_t index = 0;  // scan number since the capture started
  std::int64_t t_host_before_ns = -1;
  std::int64_t t_host_after_ns = -1;
  // The IIO timestamp channel (ns of the clock in current_timestamp_clock), or -1.
  std::int64_t t_device_ns = -1;
  std::int32_t raw = 0;    // ADC code, sign-extended
  double angle_deg = 0.0;  // raw -> volts -> deg through the bench's feedback gain
};

// What an IMU puts on the wire for one sample, before any host timestamp: the common currency
// of the serial frame codec and the CAN codec (encode takes it, decoders produce it).
struct ImuFrameFields {
  std::uint32_t counter = 0;  // as on the wire: truncated to the counter field's width
  double rate_dps[3] = {0.0, 0.0, 0.0};
  std::uint8_t status = 0;
};

// A sample as a streaming decoder emits it.
struct DecodedImuSample {
  ImuFrameFields wire;
  // The wire counter unwrapped: strictly increasing across emitted samples. Across a detected
  // counter reset it advances by 1, since how many samples the reset swallowed is unknown.
  std::uint32_t counter_unwrapped = 0;
  // Samples missing (by the counter) between the previously emitted sample and this one.
  std::uint32_t lost_before = 0;
  // True when the wire counter jumped backwards (device restart): the time base of the stream
  // is discontinuous here and a clock model must not bridge it.
  bool counter_reset = false;
};

static_assert(std::is_trivially_copyable_v<RateSample>);
static_assert(std::is_trivially_copyable_v<AngleSample>);
static_assert(std::is_trivially_copyable_v<ImuFrameFields>);
static_assert(std::is_trivially_copyable_v<DecodedImuSample>);

}  // namespace sweepbench::drivers
