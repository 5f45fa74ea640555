#include "sim/table_model.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>

namespace sweepbench::sim {
namespace {
constexpr double kTwoPi = 2.0 * std::numbers::pi;
}  // namespace

TableMotion::TableMotion(dsp::SweepLaw sweep, TableMotionSpec spec)
    : sweep_(std::move(sweep)), spec_(spec), end_s_(sweep_.total_duration_s()) {
  if (!(spec_.amplitude > 0.0) || !std::isfinite(spec_.amplitude))
    throw std::invalid_argument("table: amplitude must be > 0");
  if (!(spec_.ramp_s > 0.0) || !std::isfinite(spec_.ramp_s))
    throw std::invalid_argument("table: ramp_s must be > 0");
  if (spec_.ramp_s > 0.5 * end_s_)
    throw std::invalid_argument("table: ramp_s must be <= half the motion's duration");
  if (!(spec_.servo_bandwidth_hz >= 0.0) || !std::isfinite(spec_.servo_bandwidth_hz))
    throw std::invalid_argument("table: servo_bandwidth_hz must be >= 0");
  if (!(spec_.amplitude_error_pct > -100.0) || !std::isfinite(spec_.amplitude_error_pct))
    throw std::invalid_argument("table: amplitude_error_pct must be > -100");
  for (double h : spec_.harmonics)
    if (!(h >= 0.0 && h < 1.0)) throw std::invalid_argument("table: a harmonic must be in [0, 1)");

  breakpoints_s_ = {0.0,    spec_.ramp_s,           end_s_ - spec_.ramp_s,
                    end_s_, sweep_.sweep_start_s(), sweep_.sweep_end_s()};
  double t = sweep_.sweep_start_s();
  for (const auto& seg : sweep_.segments()) {
    breakpoints_s_.push_back(t);
    t += seg.duration_s;
  }
  std::sort(breakpoints_s_.begin(), breakpoints_s_.end());
  breakpoints_s_.erase(std::unique(breakpoints_s_.begin(), breakpoints_s_.end()),
                       breakpoints_s_.end());
}

double TableMotion::envelope(double t_s) const {
  if (t_s <= 0.0 || t_s >= end_s_) return 0.0;
  const double r = spec_.ramp_s;
  if (t_s < r) return 0.5 * (1.0 - std::cos(std::numbers::pi * t_s / r));
  if (t_s > end_s_ - r) return 0.5 * (1.0 - std::cos(std::numbers::pi * (end_s_ - t_s) / r));
  return 1.0;
}

std::complex<double> TableMotion::servo_response(double f_hz) const {
  if (spec_.servo_bandwidth_hz == 0.0) return 1.0;
  return 1.0 / std::complex<double>(1.0, f_hz / spec_.servo_bandwidth_hz);
}

TableMotion::State TableMotion::state(double t_s) const {
  if (t_s <= 0.0 || t_s >= end_s_) return {};
  const double r = spec_.ramp_s;
  double e = 1.0;
  double de = 0.0;  // d e / d t
  if (t_s < r) {
    const double q = std::numbers::pi / r;
    e = 0.5 * (1.0 - std::cos(q * t_s));
    de = 0.5 * q * std::sin(q * t_s);
  } else if (t_s > end_s_ - r) {
    const double q = std::numbers::pi / r;
    e = 0.5 * (1.0 - std::cos(q * (end_s_ - t_s)));
    de = -0.5 * q * std::sin(q * (end_s_ - t_s));
  }

  const double f = sweep_.frequency_hz(t_s);
  const double df = sweep_.frequency_rate_hz_per_s(t_s);
  const double phi = sweep_.phase_rad(t_s);

  // Servo lag at the instantaneous frequency, and its derivatives with respect to f.
  double g = 1.0;
  double dg = 0.0;
  double theta = 0.0;
  double dtheta = 0.0;
  if (spec_.servo_bandwidth_hz > 0.0) {
    const double fb = spec_.servo_bandwidth_hz;
    const double q = f / fb;
    const double g2 = 1.0 / (1.0 + q * q);
    g = std::sqrt(g2);
    dg = -(f / (fb * fb)) * g2 * g;
    theta = -std::atan(q);
    dtheta = -g2 / fb;
  }

  // Amplitude factor c(f) and dc/df.
  const double a = spec_.amplitude * (1.0 + 0.01 * spec_.amplitude_error_pct);
  const bool in_dps = spec_.amplitude_unit == drivers::AmplitudeUnitCode::dps;
  const double c = in_dps ? a / (kTwoPi * f) : a;
  const double dc = in_dps ? -a / (kTwoPi * f * f) : 0.0;

  const double k = g * c;
  const double dk = dg * c + g * dc;
  const double big_e = e * k;
  const double d_big_e = de * k + e * dk * df;
  const double psi = phi + theta;
  const double dpsi = kTwoPi * f + dtheta * df;
  State out;
  for (std::size_t order = 1; order < spec_.harmonics.size(); ++order) {
    const double h = order == 1 ? 1.0 : spec_.harmonics[order];
    if (h == 0.0) continue;
    const double n = static_cast<double>(order);
    const double s = std::sin(n * psi);
    const double co = std::cos(n * psi);
    if (in_dps) {
      out.angle_deg += -h * big_e * co;
      out.rate_dps += h * (-d_big_e * co + big_e * s * n * dpsi);
    } else {
      out.angle_deg += h * big_e * s;
      out.rate_dps += h * (d_big_e * s + big_e * co * n * dpsi);
    }
  }
  return out;
}

AnalyticSignal TableMotion::rate_signal() const {
  return {[self = *this](double t) { return self.state(t).rate_dps; }, breakpoints_s_, 0.0};
}

AnalyticSignal TableMotion::angle_signal() const {
  return {[self = *this](double t) { return self.state(t).angle_deg; }, breakpoints_s_, 0.0};
}

drivers::SweepPeaks TableMotion::nominal_peaks() const {
  return drivers::sweep_peaks(spec_.amplitude_unit, spec_.amplitude, sweep_.f_min_hz(),
                              sweep_.f_max_hz());
}

}  // namespace sweepbench::sim
