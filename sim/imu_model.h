// The IMU under test: three rate channels sampled on the IMU's own clock, averaged, decimated.
//
// Chain of the sensitive axis (x unless chosen otherwise), per internal sample k:
//   u(t)  = axis_sign * scale_factor * table rate (deg/s)          (mounting sign, sensitivity)
//   y_k   = model(u) at host time t_k = clock.offset_s + k * Ts * (1 + drift_ppm * 1e-6),
//           Ts = 1 / internal_rate_hz, simulated exactly (SampledSystem), starting from rest
//   y_k  += noise (white + random walk + drift, deg/s), one draw per internal sample
// and every decimation-th internal sample (k = 0 mod M) one output sample:
//   out   = (1/N) * sum_{i=0}^{N-1} y_{k-i}        (the N newest internal samples)
//   out   = round(out / quantisation_dps) * quantisation_dps   (if quantisation_dps > 0)
// stamped with t_k, the host time of the NEWEST sample in the window, and counter
// (k / M) mod 65536. The cross axes see cross_coupling * table rate through the same model
// (by linearity: cross_coupling / (axis_sign * scale_factor) times the sensitive axis' clean
// output) plus their own independent noise.
//
// Truth (sensitive axis; response of `out` at its stamp to the table rate, per unit HOST time):
//   T(f) = axis_sign * scale_factor * model.response(f) * (1/N) sum_{i=0}^{N-1} e^{-j 2 pi f i Th}
//   Th   = Ts * (1 + drift_ppm * 1e-6)   (the internal period in host seconds)
// The convention: the channel model is a physical system, so it acts in physical (= host) time;
// the average spans N internal samples, which are Th host seconds apart; the stamp is the
// newest sample's exact host time, so the window's (N-1)/2 * Th delay is part of the truth and
// the clock offset is not (it only moves the sampling grid). For drift 0, Th = Ts.
// Noise (with its bias), quantisation, a stuck axis and transport latency/jitter are not in the
// truth (zero-mean or applied by
// the recorder).
//
// Re-mount (remount(), benchsim's magic register inject 7): the operator turns the IMU so that
// another axis, with another sign, is aligned with the table. From the next internal sample on,
// the new sensitive axis gets new_sign * scale_factor and the two others cross_coupling (as
// given, not turned by the sign: the cross axes see the table rate itself). The truth then still
// applies: the new sensitive axis is the same chain T(f) with the new sign (T(f) * new_sign /
// axis_sign); each cross axis is cross_coupling / (new_sign * scale_factor) * T(f) for the new
// sign, i.e. cross_coupling * model.response(f) * average kernel. The noise stays with its channel
// (the scenario's first sensitive axis keeps `noise`, the others `cross_axis_noise`). Meant while
// the table is at rest (a real IMU cannot be turned on a moving table); during motion the gains
// simply switch between two internal samples.
#pragma once

#include <array>
#include <complex>
#include <cstdint>
#include <functional>
#include <optional>
#include <vector>

#include "sim/channel_model.h"
#include "sim/device_clock.h"
#include "sim/noise.h"

namespace sweepbench::sim {

struct ImuSpec {
  ContinuousModel model = ContinuousModel::preset("paper");
  double internal_rate_hz = 2000.0;  // nominal, on the IMU's clock
  int average = 5;                   // N, internal samples per output average, >= 1
  int decimation = 5;                // M, internal samples per output sample, >= 1
  NoiseSpec noise;                   // sensitive axis, deg/s, per internal sample
  NoiseSpec cross_axis_noise;        // each cross axis (own realisation), deg/s
  DeviceClock clock;
  double quantisation_dps = 0.0;  // output LSB, deg/s; 0 = none
  int sensitive_axis = 0;         // 0 x, 1 y, 2 z: the axis aligned with the table
  double axis_sign = 1.0;         // +1 or -1: mounting direction
  double scale_factor = 1.0;      // sensitivity of the sensitive axis (1 = ideal)
  double cross_coupling = 0.0;    // cross axes' fraction of the table rate
  int quadrature_nodes = 0;       // 0 = automatic (see SampledSystem)
  // A dead channel: an axis with a value here outputs exactly it (deg/s), whatever moves or
  // the noise (a stuck sensor). Not in the truth: an output fault.
  std::array<std::optional<double>, 3> stuck_dps{};
};

// The analytic whole-chain response of an IMU axis (see the file comment).
struct ImuChain {
  ContinuousModel model;
  int average = 1;
  double internal_period_host_s = 1.0;
  double sensitivity = 1.0;  // axis_sign * scale_factor

  std::complex<double> response(double f_hz) const;
  // Pure delay contained in response(): model delay + (N-1)/2 * Th.
  double linear_phase_delay_s() const;
  // response(f) * exp(+j 2 pi f linear_phase_delay_s()): the part whose phase stays small and
  // smooth, for unwrapping.
  std::complex<double> residual_response(double f_hz) const;
};

struct ImuOutputSample {
  std::int64_t index = 0;      // output number: internal index / decimation (k = 0 at power-on)
  std::uint16_t counter = 0;   // index mod 65536, as on the wire
  double host_time_s = 0.0;    // host time of the newest internal sample in the window
  double device_time_s = 0.0;  // the same instant on the IMU's clock: k * Ts
  std::array<double, 3> rate_dps{};  // x, y, z
};

class ImuSimulator {
 public:
  using Emit = std::function<void(const ImuOutputSample&)>;

  // table_rate_dps: the table's angular rate about the sensitive axis. Outputs are produced for
  // stamps >= start_time_s; the internal simulation starts from rest early enough to be exact
  // (before table_rate_dps.zero_before_s and a full window before start_time_s).
  // Throws std::invalid_argument naming the bad parameter.
  ImuSimulator(ImuSpec spec, AnalyticSignal table_rate_dps, std::uint64_t seed,
               double start_time_s = 0.0);

  // Emits, in order, every output sample not yet emitted whose stamp is <= t_host_s. Calls may
  // come in any increments (a real-time loop or one call for a whole recording).
  void advance_to(double t_host_s, const Emit& emit);

  // The mounting from the next internal sample on (see the file comment). axis 0..2, sign +-1;
  // throws std::invalid_argument otherwise. Not thread-safe: call from the thread that advances.
  void remount(int sensitive_axis, double axis_sign);
  int mounted_axis() const { return mounted_axis_; }
  double mounted_sign() const { return mounted_sign_; }

  // Truth of the sensitive axis as the scenario mounts it (see the file comment).
  std::complex<double> truth_response(double f_hz) const { return chain_.response(f_hz); }
  const ImuChain& chain() const { return chain_; }
  const ImuSpec& spec() const { return spec_; }
  double internal_period_host_s() const { return period_host_s_; }
  double output_rate_nominal_hz() const { return spec_.internal_rate_hz / spec_.decimation; }
  double host_time_of_internal_sample(std::int64_t k) const {
    return spec_.clock.host_time_s(k, 1.0 / spec_.internal_rate_hz);
  }
  int quadrature_nodes() const { return system_.quadrature_nodes(); }

 private:
  ImuSpec spec_;
  ImuChain chain_;
  double period_host_s_ = 0.0;
  double start_time_s_ = 0.0;
  SampledSystem system_;
  std::array<NoiseGenerator, 3> noise_;
  std::array<double, 3> axis_gain_{};  // multiplies the clean model output of u = table rate
  int mounted_axis_ = 0;
  double mounted_sign_ = 1.0;
  std::vector<std::array<double, 3>> window_;  // ring of the N newest internal samples
  std::int64_t first_k_ = 0;
  std::int64_t next_k_ = 0;
};

}  // namespace sweepbench::sim
