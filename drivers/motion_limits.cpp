#include "drivers/motion_limits.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>

namespace sweepbench::drivers {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

std::string number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

}  // namespace

MotionLimits MotionLimits::stricter(const MotionLimits& a, const MotionLimits& b) {
  return {std::min(a.max_angle_deg, b.max_angle_deg), std::min(a.max_rate_dps, b.max_rate_dps),
          std::min(a.max_accel_dps2, b.max_accel_dps2), std::min(a.f_max_hz, b.f_max_hz)};
}

SweepPeaks sweep_peaks(AmplitudeUnitCode unit, double amplitude, double f_min_hz, double f_max_hz) {
  const double f_lo = std::min(f_min_hz, f_max_hz);
  const double f_hi = std::max(f_min_hz, f_max_hz);
  const double w_lo = kTwoPi * f_lo;
  const double w_hi = kTwoPi * f_hi;
  SweepPeaks p;
  p.f_max_hz = f_hi;
  if (unit == AmplitudeUnitCode::deg) {
    p.angle_deg = amplitude;
    p.rate_dps = amplitude * w_hi;
    p.accel_dps2 = amplitude * w_hi * w_hi;
  } else {
    p.angle_deg = amplitude / w_lo;
    p.rate_dps = amplitude;
    p.accel_dps2 = amplitude * w_hi;
  }
  return p;
}

std::string check_sweep(const SweepCommand& s, const MotionLimits& lim) {
  const auto finite_positive = [](double v) { return std::isfinite(v) && v > 0; };
  const auto finite_non_negative = [](double v) { return std::isfinite(v) && v >= 0; };
  if (!finite_positive(s.f_start_hz)) return "f_start_hz " + number(s.f_start_hz) + " must be > 0";
  if (!finite_positive(s.f_end_hz)) return "f_end_hz " + number(s.f_end_hz) + " must be > 0";
  if (!finite_positive(s.duration_s)) return "duration_s " + number(s.duration_s) + " must be > 0";
  if (!finite_positive(s.amplitude)) return "amplitude " + number(s.amplitude) + " must be > 0";
  if (!finite_non_negative(s.preroll_s))
    return "preroll_s " + number(s.preroll_s) + " must be >= 0";
  if (!finite_non_negative(s.postroll_s))
    return "postroll_s " + number(s.postroll_s) + " must be >= 0";
  if (s.mode != SweepModeCode::logarithmic && s.mode != SweepModeCode::linear)
    return "unknown sweep mode " + std::to_string(static_cast<int>(s.mode));
  if (s.amplitude_unit != AmplitudeUnitCode::deg && s.amplitude_unit != AmplitudeUnitCode::dps)
    return "unknown amplitude unit " + std::to_string(static_cast<int>(s.amplitude_unit));
  const SweepPeaks p = sweep_peaks(s);
  const double f_lo = std::min(s.f_start_hz, s.f_end_hz);
  const bool deg = s.amplitude_unit == AmplitudeUnitCode::deg;
  if (p.f_max_hz > lim.f_max_hz)
    return "frequency " + number(p.f_max_hz) + " Hz exceeds f_max_hz " + number(lim.f_max_hz);
  if (p.angle_deg > lim.max_angle_deg)
    return "peak angle " + number(p.angle_deg) + " deg (at " + number(deg ? p.f_max_hz : f_lo) +
           " Hz) exceeds max_angle_deg " + number(lim.max_angle_deg);
  if (p.rate_dps > lim.max_rate_dps)
    return "peak rate " + number(p.rate_dps) + " deg/s (at " + number(p.f_max_hz) +
           " Hz) exceeds max_rate_dps " + number(lim.max_rate_dps);
  if (p.accel_dps2 > lim.max_accel_dps2)
    return "peak acceleration " + number(p.accel_dps2) + " deg/s^2 (at " + number(p.f_max_hz) +
           " Hz) exceeds max_accel_dps2 " + number(lim.max_accel_dps2);
  return "";
}

}  // namespace sweepbench::drivers
