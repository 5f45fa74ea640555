// A sweep's motion against a table's limits: the sweep the table is told to run (SweepCommand),
// its worst-case angle, rate and acceleration (sweep_peaks), and the check of those against the
// limits (check_sweep). Pure maths, shared by the table driver (which refuses a sweep before
// writing anything), the daemon's config checks and the simulated table (which faults the same
// way a real one does).
//
// For a sine of amplitude A at frequency f (w = 2 pi f), swept over [f_min, f_max] (log or
// linear, the law does not matter for the extremes, pre/post-roll dwell at the end
// frequencies):
//   amplitude in deg:   angle = A,        rate = A w,   accel = A w^2   -> rate, accel at f_max
//   amplitude in deg/s: angle = A / w,    rate = A,     accel = A w     -> angle at f_min,
//                                                                          accel at f_max
// and f_max must not exceed f_max_hz. Servo attenuation is ignored: these are upper bounds.
#pragma once

#include <limits>
#include <string>

#include "drivers/register_map.h"

namespace sweepbench::drivers {

inline constexpr double kNoLimit = std::numeric_limits<double>::infinity();

// The four motion limits of a table; kNoLimit where a source says nothing.
struct MotionLimits {
  double max_angle_deg = kNoLimit;
  double max_rate_dps = kNoLimit;
  double max_accel_dps2 = kNoLimit;
  double f_max_hz = kNoLimit;
  // Per field, the smaller of the two.
  static MotionLimits stricter(const MotionLimits& a, const MotionLimits& b);
};

// What TableDriver::start_sweep sends.
struct SweepCommand {
  SweepModeCode mode = SweepModeCode::logarithmic;
  AmplitudeUnitCode amplitude_unit = AmplitudeUnitCode::deg;
  double f_start_hz = 0;
  double f_end_hz = 0;
  double duration_s = 0;
  double amplitude = 0;  // deg or deg/s per amplitude_unit
  double preroll_s = 0;
  double postroll_s = 0;
};

// Worst-case motion of a sweep (formulas in the header comment).
struct SweepPeaks {
  double angle_deg = 0;
  double rate_dps = 0;
  double accel_dps2 = 0;
  double f_max_hz = 0;
};
// `amplitude` in deg or deg/s per `unit`, swept between f_min_hz and f_max_hz (either order).
SweepPeaks sweep_peaks(AmplitudeUnitCode unit, double amplitude, double f_min_hz, double f_max_hz);
inline SweepPeaks sweep_peaks(const SweepCommand& sweep) {
  return sweep_peaks(sweep.amplitude_unit, sweep.amplitude, sweep.f_start_hz, sweep.f_end_hz);
}
// "" when the sweep is within `limits`, else why not, naming the quantity, the value, the
// frequency where it peaks and the limit, e.g. "peak rate 628.3 deg/s (at 10 Hz) exceeds
// max_rate_dps 300". Also rejects non-finite or non-positive parameters.
std::string check_sweep(const SweepCommand& sweep, const MotionLimits& limits);

}  // namespace sweepbench::drivers
