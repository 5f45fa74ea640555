#include "sim/adc_model.h"

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace sweepbench::sim {
namespace {

const ReferenceSpec& validated(const ReferenceSpec& s) {
  auto fail = [](const std::string& what) { throw std::invalid_argument("reference: " + what); };
  if (!(s.rate_hz > 0.0) || !std::isfinite(s.rate_hz)) fail("rate_hz must be > 0");
  if (!(s.noise_rms >= 0.0) || !std::isfinite(s.noise_rms)) fail("noise must be >= 0");
  if (!(s.delay_s >= 0.0) || !std::isfinite(s.delay_s)) fail("delay_s must be >= 0");
  if (!std::isfinite(s.clock.offset_s)) fail("clock.offset_s must be finite");
  if (!std::isfinite(s.clock.drift_ppm) || !(s.clock.drift_ppm > -1e5) || s.clock.drift_ppm > 1e5)
    fail("clock.drift_ppm must be in (-1e5, 1e5)");
  if (s.adc) {
    if (s.quantity != ReferenceQuantity::angle) fail("adc needs quantity angle");
    const AdcSpec& a = *s.adc;
    if (a.bits < 2 || a.bits > 31) fail("adc.bits must be in [2, 31]");
    if (!(a.range_v > 0.0) || !std::isfinite(a.range_v)) fail("adc.range_v must be > 0");
    if (!std::isfinite(a.gain_deg_per_v) || a.gain_deg_per_v == 0.0)
      fail("adc.gain_deg_per_v must be finite and non-zero");
    if (!std::isfinite(a.offset_v)) fail("adc.offset_v must be finite");
    if (!(a.noise_v >= 0.0) || !std::isfinite(a.noise_v)) fail("adc.noise_v must be >= 0");
  }
  return s;
}

}  // namespace

const char* to_string(ReferenceQuantity q) {
  return q == ReferenceQuantity::angle ? "angle" : "rate";
}

double AdcSpec::lsb_v() const {
  return 2.0 * range_v / std::ldexp(1.0, bits);
}

std::int32_t AdcSpec::raw_min() const {
  return static_cast<std::int32_t>(-(std::int64_t{1} << (bits - 1)));
}

std::int32_t AdcSpec::raw_max() const {
  return static_cast<std::int32_t>((std::int64_t{1} << (bits - 1)) - 1);
}

std::int32_t AdcSpec::volts_to_raw(double volts) const {
  const double code = std::nearbyint(volts / lsb_v());
  if (!(code > raw_min())) return raw_min();  // also NaN
  if (code > raw_max()) return raw_max();
  return static_cast<std::int32_t>(code);
}

ReferenceSensor::ReferenceSensor(ReferenceSpec spec, TableMotion motion, std::uint64_t seed,
                                 double start_time_s)
    : spec_(validated(spec)),
      motion_(std::move(motion)),
      noise_(NoiseSpec{spec_.noise_rms, 0.0, 0.0}, derive_seed(seed, 200)),
      adc_noise_(derive_seed(seed, 201)) {
  if (!std::isfinite(start_time_s))
    throw std::invalid_argument("reference: start time must be finite");
  next_k_ = spec_.clock.first_index_at_or_after(start_time_s, 1.0 / spec_.rate_hz);
}

void ReferenceSensor::advance_to(double t_host_s, const Emit& emit) {
  const double nominal = 1.0 / spec_.rate_hz;
  const bool angle = spec_.quantity == ReferenceQuantity::angle;
  for (;;) {
    const double t_k = spec_.clock.host_time_s(next_k_, nominal);
    if (t_k > t_host_s) break;
    const TableMotion::State st = motion_.state(t_k - spec_.delay_s);
    ReferenceSample out;
    out.index = next_k_;
    out.host_time_s = t_k;
    out.device_time_s = static_cast<double>(next_k_) * nominal;
    const double sensed = (angle ? st.angle_deg : st.rate_dps) + noise_.next(t_k);
    if (spec_.adc) {
      const AdcSpec& a = *spec_.adc;
      double volts = sensed / a.gain_deg_per_v + a.offset_v;
      if (a.noise_v > 0.0) volts += a.noise_v * adc_noise_.normal();
      out.has_raw = true;
      out.raw = a.volts_to_raw(volts);
      out.value = a.raw_to_deg(out.raw);
    } else {
      out.value = sensed;
    }
    ++next_k_;
    emit(out);
  }
}

std::complex<double> ReferenceSensor::truth_rate_response(double f_hz) const {
  return std::polar(1.0, -2.0 * std::numbers::pi * f_hz * spec_.delay_s);
}

}  // namespace sweepbench::sim
