// The angular vibration table's motion, in closed form.
//
// Time t_s is host time; the table's motion starts at t_s = 0 (the sweep law's origin, the
// start of its pre-roll dwell) and ends at sweep.total_duration_s(); outside that the table is
// at rest (angle 0, rate 0). With phi(t), f(t), f'(t) from the sweep law:
//
//   envelope  e(t): raised-cosine fade-in over [0, ramp_s] and fade-out over the last ramp_s,
//                   e = (1 - cos(pi t / ramp_s)) / 2 on the way in, 1 in between.
//   servo lag G(f) = 1 / (1 + j f / servo_bandwidth_hz): the table's own tracking error,
//                   applied as gain g(f) = |G| and phase theta(f) = arg G at the
//                   instantaneous frequency (slowly varying); bandwidth 0 = perfect tracking.
//   psi(t)  = phi(t) + theta(f(t))
//   E(t)    = e(t) * g(f(t)) * c(f(t))
//
//   amplitude_unit deg:   c(f) = A,             angle = E sin(psi)    rate ~= A 2 pi f cos(psi)
//   amplitude_unit deg/s: c(f) = A / (2 pi f),  angle = -E cos(psi)   rate ~= A sin(psi)
//
// with A = amplitude * (1 + amplitude_error_pct / 100). Harmonic distortion (a fixture fault)
// adds sum_k h_k E w(k psi) to the angle (w = sin or -cos as above), its rate the exact
// derivative h_k (E' w(k psi) + E w'(k psi) k psi').
//
// rate_dps is the EXACT time derivative of angle_deg (not the "~=" approximations above):
//   rate = E' w(psi) + E w'(psi) psi',   E' = e' g c + e (g c)'(f) f',   psi' = 2 pi f + theta'(f)
//   f'
// with w = sin or -cos. Both the reference and the IMU see this same actual motion, so the
// servo lag never enters the truth of a test; it only makes the motion realistic.
// The rate has small jumps where f' jumps (segment boundaries, start and end of the sweep
// proper); those instants are listed in breakpoints_s() so simulators split their quadrature.
#pragma once

#include <array>
#include <complex>
#include <vector>

#include "drivers/motion_limits.h"
#include "dsp/sweep_law.h"
#include "sim/channel_model.h"

namespace sweepbench::sim {

struct TableMotionSpec {
  double amplitude = 10.0;  // deg or deg/s, per amplitude_unit; > 0
  drivers::AmplitudeUnitCode amplitude_unit = drivers::AmplitudeUnitCode::dps;
  // Raised-cosine fade in and out, s; > 0 (a table never steps) and <= half the motion.
  double ramp_s = 1.0;
  // First-order tracking bandwidth of the table's servo, Hz; 0 = perfect tracking.
  double servo_bandwidth_hz = 0.0;
  // A fixture fault: the servo's gain error, %: the table moves (1 + this / 100) x the commanded
  // amplitude at every frequency (before the servo lag). 0 = none; > -100.
  double amplitude_error_pct = 0.0;
  // A fixture fault: harmonic distortion of the motion. harmonics[k] (k = 2..9) is the angle's
  // k-th harmonic as a fraction of its fundamental, in phase with it: angle += harmonics[k] *
  // E w(k psi). 0 = none; each in [0, 1).
  std::array<double, 10> harmonics{};
};

class TableMotion {
 public:
  // Throws std::invalid_argument naming the bad parameter.
  TableMotion(dsp::SweepLaw sweep, TableMotionSpec spec);

  struct State {
    double angle_deg = 0.0;
    double rate_dps = 0.0;
  };
  // Angle and rate together (one sweep-law evaluation).
  State state(double t_s) const;
  double angle_deg(double t_s) const { return state(t_s).angle_deg; }
  double rate_dps(double t_s) const { return state(t_s).rate_dps; }

  double envelope(double t_s) const;
  double frequency_hz(double t_s) const { return sweep_.frequency_hz(t_s); }
  // Actual / commanded motion at f_hz (the servo lag G above; 1 when bandwidth is 0).
  std::complex<double> servo_response(double f_hz) const;

  // Sorted instants where the rate (or its derivatives) may be discontinuous.
  const std::vector<double>& breakpoints_s() const { return breakpoints_s_; }
  // The rate (deg/s) and angle (deg) as simulator inputs (copies of this motion).
  AnalyticSignal rate_signal() const;
  AnalyticSignal angle_signal() const;

  // Upper bounds of the commanded motion (servo attenuation ignored), for limit checks: the
  // same drivers::sweep_peaks the table driver checks a sweep command with.
  drivers::SweepPeaks nominal_peaks() const;
  double start_s() const { return 0.0; }
  double end_s() const { return end_s_; }
  const dsp::SweepLaw& sweep() const { return sweep_; }
  const TableMotionSpec& spec() const { return spec_; }

 private:
  dsp::SweepLaw sweep_;
  TableMotionSpec spec_;
  double end_s_ = 0.0;
  std::vector<double> breakpoints_s_;
};

}  // namespace sweepbench::sim
