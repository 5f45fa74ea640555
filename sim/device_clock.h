// A sampling device's own clock, as seen from host time.
//
// The device takes sample k (k = 0 at its power-on, negative before) at host time
//   t_host(k) = offset_s + k * T * (1 + drift_ppm * 1e-6),      T = its nominal period,
// i.e. a positive drift_ppm is a device clock running slow (its nominal second lasts longer
// than a host second). Its own notion of that instant is k * T (device time).
#pragma once

#include <cmath>
#include <cstdint>

namespace sweepbench::sim {

struct DeviceClock {
  double offset_s = 0.0;   // host time of device sample 0, s
  double drift_ppm = 0.0;  // fractional lengthening of the device's period, ppm

  double host_period_s(double nominal_period_s) const {
    return nominal_period_s * (1.0 + drift_ppm * 1e-6);
  }
  double host_time_s(std::int64_t k, double nominal_period_s) const {
    return offset_s + static_cast<double>(k) * host_period_s(nominal_period_s);
  }
  // The first sample index whose host time is >= t_host_s.
  std::int64_t first_index_at_or_after(double t_host_s, double nominal_period_s) const {
    auto k = static_cast<std::int64_t>(
        std::ceil((t_host_s - offset_s) / host_period_s(nominal_period_s)));
    // Guard the rounding of the division at exact grid points.
    while (host_time_s(k - 1, nominal_period_s) >= t_host_s) --k;
    while (host_time_s(k, nominal_period_s) < t_host_s) ++k;
    return k;
  }
};

}  // namespace sweepbench::sim
