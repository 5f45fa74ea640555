// The reference channel: the table's motion feedback as the bench records it.
//
// Two kinds (ReferenceSpec::quantity):
//  - angle: the table's angle-feedback voltage through an ADC (what Linux IIO delivers), or,
//    without an ADC section, an ideal angle sensor (deg, with noise, no quantisation);
//  - rate: a tachometer-like rate output (deg/s, with noise, no quantisation), the paper's case.
//
// Sampling: sample k is taken at host time clock.host_time_s(k, 1/rate_hz) (DeviceClock) and
// holds the motion at that instant minus delay_s (the ADC's filter group delay, or the rate
// pick-off's delay): value_k = q(t_k - delay_s) + noise. Its stamp is the sample's host time.
//
// ADC conversion (the same a driver does with IIO's in_voltage0_scale):
//   volts  = angle_deg / gain_deg_per_v + offset_v + noise_v * N(0,1)
//   raw    = clamp(round(volts / lsb_v), -2^(bits-1), 2^(bits-1) - 1),  lsb_v = 2 range_v / 2^bits
//   scale_mv_per_lsb = lsb_v * 1000
//   back:  volts = raw * scale_mv_per_lsb / 1000;  angle_deg = (volts - offset_v) * gain_deg_per_v
// (offset_v is the bench's calibrated feedback offset, so the back conversion removes it.)
//
// Truth of the reference, expressed as a RATE (an angle reference is turned into rate by
// multiplying by j 2 pi f, exactly): R(f) = exp(-j 2 pi f delay_s); gain and offset cancel in
// the conversion back to degrees, noise and quantisation are zero-mean errors.
#pragma once

#include <complex>
#include <cstdint>
#include <functional>
#include <optional>

#include "sim/device_clock.h"
#include "sim/noise.h"
#include "sim/table_model.h"

namespace sweepbench::sim {

enum class ReferenceQuantity { angle, rate };

const char* to_string(ReferenceQuantity q);

struct AdcSpec {
  int bits = 16;                // 2..31
  double range_v = 10.0;        // symmetric input range +-range_v, V
  double gain_deg_per_v = 1.0;  // table feedback gain: deg of table angle per V at the input
  double offset_v = 0.0;        // analog offset at the input, V
  double noise_v = 0.0;         // white noise at the input, V rms

  double lsb_v() const;
  double scale_mv_per_lsb() const { return lsb_v() * 1000.0; }
  std::int32_t raw_min() const;
  std::int32_t raw_max() const;
  // Round to nearest, saturating at the code range.
  std::int32_t volts_to_raw(double volts) const;
  double raw_to_volts(std::int32_t raw) const { return raw * scale_mv_per_lsb() / 1000.0; }
  double raw_to_deg(std::int32_t raw) const {
    return (raw_to_volts(raw) - offset_v) * gain_deg_per_v;
  }
};

struct ReferenceSpec {
  ReferenceQuantity quantity = ReferenceQuantity::rate;
  double rate_hz = 2000.0;  // nominal sample rate on the device's clock
  double noise_rms = 0.0;   // white noise on the sensed quantity: deg/s (rate) or deg (angle)
  DeviceClock clock;
  double delay_s = 0.0;        // group delay, s (>= 0)
  std::optional<AdcSpec> adc;  // angle only
};

struct ReferenceSample {
  std::int64_t index = 0;      // device sample number (0 at the device clock's origin)
  double host_time_s = 0.0;    // the sample instant on the host clock (its stamp)
  double device_time_s = 0.0;  // index / rate_hz
  bool has_raw = false;        // true with an ADC
  std::int32_t raw = 0;        // ADC code
  double value = 0.0;          // deg (angle, converted from raw with an ADC) or deg/s (rate)
};

class ReferenceSensor {
 public:
  using Emit = std::function<void(const ReferenceSample&)>;

  // Samples start at the first one with host time >= start_time_s.
  // Throws std::invalid_argument naming the bad parameter.
  ReferenceSensor(ReferenceSpec spec, TableMotion motion, std::uint64_t seed,
                  double start_time_s = 0.0);

  // Emits, in order, every sample not yet emitted whose host time is <= t_host_s.
  void advance_to(double t_host_s, const Emit& emit);

  // The reference as a rate, relative to the table's true rate (see the file comment).
  std::complex<double> truth_rate_response(double f_hz) const;
  const ReferenceSpec& spec() const { return spec_; }

 private:
  ReferenceSpec spec_;
  TableMotion motion_;
  NoiseGenerator noise_;
  RandomSource adc_noise_;
  std::int64_t next_k_ = 0;
};

}  // namespace sweepbench::sim
