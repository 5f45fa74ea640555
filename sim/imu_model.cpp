#include "sim/imu_model.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace sweepbench::sim {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

const ImuSpec& validated(const ImuSpec& s) {
  auto fail = [](const std::string& what) { throw std::invalid_argument("imu: " + what); };
  if (!(s.internal_rate_hz > 0.0) || !std::isfinite(s.internal_rate_hz))
    fail("internal_rate_hz must be > 0");
  if (s.average < 1) fail("average must be >= 1");
  if (s.decimation < 1) fail("decimation must be >= 1");
  if (!(s.quantisation_dps >= 0.0) || !std::isfinite(s.quantisation_dps))
    fail("quantisation_dps must be >= 0");
  if (s.sensitive_axis < 0 || s.sensitive_axis > 2) fail("sensitive_axis must be 0, 1 or 2");
  if (s.axis_sign != 1.0 && s.axis_sign != -1.0) fail("axis_sign must be +1 or -1");
  if (!std::isfinite(s.scale_factor) || s.scale_factor == 0.0)
    fail("scale_factor must be finite and non-zero");
  if (!std::isfinite(s.cross_coupling)) fail("cross_coupling must be finite");
  for (const auto& v : s.stuck_dps)
    if (v && !std::isfinite(*v)) fail("a stuck axis' value must be finite");
  if (!std::isfinite(s.clock.offset_s)) fail("clock.offset_s must be finite");
  if (!std::isfinite(s.clock.drift_ppm) || !(s.clock.drift_ppm > -1e5) || s.clock.drift_ppm > 1e5)
    fail("clock.drift_ppm must be in (-1e5, 1e5)");
  return s;
}

std::int64_t floor_div(std::int64_t a, std::int64_t b) {
  std::int64_t q = a / b;
  if ((a % b != 0) && ((a < 0) != (b < 0))) --q;
  return q;
}

}  // namespace

std::complex<double> ImuChain::response(double f_hz) const {
  std::complex<double> avg = 0.0;
  for (int i = 0; i < average; ++i)
    avg += std::polar(1.0, -kTwoPi * f_hz * i * internal_period_host_s);
  return sensitivity * model.response(f_hz) * (avg / static_cast<double>(average));
}

double ImuChain::linear_phase_delay_s() const {
  return model.delay_s() + 0.5 * (average - 1) * internal_period_host_s;
}

std::complex<double> ImuChain::residual_response(double f_hz) const {
  // The window centred on its middle sample: a real (Dirichlet) kernel.
  const double mid = 0.5 * (average - 1);
  double avg = 0.0;
  for (int i = 0; i < average; ++i)
    avg += std::cos(kTwoPi * f_hz * (i - mid) * internal_period_host_s);
  return sensitivity * model.rational_response(f_hz) * (avg / average);
}

ImuSimulator::ImuSimulator(ImuSpec spec, AnalyticSignal table_rate_dps, std::uint64_t seed,
                           double start_time_s)
    : spec_(validated(spec)),
      chain_{spec_.model, spec_.average, spec_.clock.host_period_s(1.0 / spec_.internal_rate_hz),
             spec_.axis_sign * spec_.scale_factor},
      period_host_s_(chain_.internal_period_host_s),
      start_time_s_(start_time_s),
      system_(spec_.model, period_host_s_, table_rate_dps, spec_.quadrature_nodes),
      noise_{NoiseGenerator(spec_.sensitive_axis == 0 ? spec_.noise : spec_.cross_axis_noise,
                            derive_seed(seed, 100)),
             NoiseGenerator(spec_.sensitive_axis == 1 ? spec_.noise : spec_.cross_axis_noise,
                            derive_seed(seed, 101)),
             NoiseGenerator(spec_.sensitive_axis == 2 ? spec_.noise : spec_.cross_axis_noise,
                            derive_seed(seed, 102))},
      window_(static_cast<std::size_t>(spec_.average)) {
  if (!std::isfinite(start_time_s_)) throw std::invalid_argument("imu: start time must be finite");
  remount(spec_.sensitive_axis, spec_.axis_sign);
  // Start from rest before the input starts and with a full window (plus one output period)
  // of history before the first requested output.
  const double t_rest = std::min(start_time_s_, table_rate_dps.zero_before_s);
  const double nominal = 1.0 / spec_.internal_rate_hz;
  first_k_ =
      spec_.clock.first_index_at_or_after(t_rest, nominal) - spec_.average - spec_.decimation - 1;
  next_k_ = first_k_;
  system_.reset();
}

void ImuSimulator::remount(int sensitive_axis, double axis_sign) {
  if (sensitive_axis < 0 || sensitive_axis > 2)
    throw std::invalid_argument("imu: remount: axis must be 0, 1 or 2");
  if (axis_sign != 1.0 && axis_sign != -1.0)
    throw std::invalid_argument("imu: remount: sign must be +1 or -1");
  mounted_axis_ = sensitive_axis;
  mounted_sign_ = axis_sign;
  for (int a = 0; a < 3; ++a)
    axis_gain_[a] = a == sensitive_axis ? axis_sign * spec_.scale_factor : spec_.cross_coupling;
}

void ImuSimulator::advance_to(double t_host_s, const Emit& emit) {
  const double nominal = 1.0 / spec_.internal_rate_hz;
  const auto n = static_cast<std::int64_t>(spec_.average);
  const std::int64_t m = spec_.decimation;
  const double q = spec_.quantisation_dps;
  for (;;) {
    const double t_k = spec_.clock.host_time_s(next_k_, nominal);
    if (t_k > t_host_s) break;
    const double clean = system_.step(t_k);
    auto& slot = window_[static_cast<std::size_t>((next_k_ - first_k_) % n)];
    for (int a = 0; a < 3; ++a) slot[a] = axis_gain_[a] * clean + noise_[a].next(t_k);

    const std::int64_t k = next_k_++;
    if (k - first_k_ + 1 < n || t_k < start_time_s_) continue;
    if (k - floor_div(k, m) * m != 0) continue;
    ImuOutputSample out;
    out.index = floor_div(k, m);
    out.counter = static_cast<std::uint16_t>(static_cast<std::uint64_t>(out.index) & 0xFFFFu);
    out.host_time_s = t_k;
    out.device_time_s = static_cast<double>(k) * nominal;
    for (int a = 0; a < 3; ++a) {
      double sum = 0.0;
      for (const auto& w : window_) sum += w[a];
      double v = sum / static_cast<double>(n);
      if (q > 0.0) v = std::nearbyint(v / q) * q;
      out.rate_dps[a] = spec_.stuck_dps[static_cast<std::size_t>(a)].value_or(v);
    }
    emit(out);
  }
}

}  // namespace sweepbench::sim
