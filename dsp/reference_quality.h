// The table's motion as the reference saw it, at a Bode point: the fundamental's amplitude (for
// the tracking error against the commanded amplitude) and harmonics 2-5 (THD), read at the same
// instant with the point's own window (docs/analysis.md "Validity of the motion").
//
// At a point read at t0 with frequency f0, sweep rate fdot, its rate of change fddot and window
// sigma_t (w0 / (2 pi f0)), harmonic k's complex amplitude is the Gaussian-windowed
// demodulation of the reference by the point's local chirp:
//   c_k = sum_n x(t_n) g(t_n - t0) exp(-j 2 pi k (f0 tau + fdot tau^2 / 2 + fddot tau^3 / 6))
//         / sum_n g(t_n - t0),
//   tau = t_n - t0, g(tau) = exp(-tau^2 / (2 sigma_t^2)), over |tau| <= 6 sigma_t,
// and its amplitude 2 |c_k|: exact for a harmonic that follows the sweep's phase k phi(t) to
// third order, whatever the chirp (no window loss to correct; a log sweep's curvature, fddot =
// fdot^2 / f, matters over a low-frequency window). The sum strides over the
// samples (every s-th, s = floor(1 / (dt * 40 f0)), at least 1): the motion below 5 f0 is then
// still sampled 8 times per period of the highest harmonic, and the stride only folds the
// reference's broadband noise, which the window averages. A missing sample (NaN) is left out
// of both sums. Harmonics whose frequency plus 4 window widths (4 f0 / w0 per harmonic order)
// passes the reference's Nyquist are not measured (harmonics_measured says how many were).
//   thd = sqrt(sum_{k=2..5} |c_k|^2) / |c_1|
#pragma once

#include <array>
#include <span>
#include <vector>

#include "dsp/bode_analyzer.h"
#include "dsp/multirate_stream.h"

namespace sweepbench::dsp {

struct MotionAtPoint {
  double amplitude = 0.0;                 // 2 |c_1|, the reference's unit
  std::array<double, 4> harmonic_ratio{};  // |c_k| / |c_1|, k = 2..5
  int harmonics_measured = 0;             // 0..4
  double thd = 0.0;                       // over the measured harmonics; 0 when none
  bool measured = false;                  // the window held samples and c_1 != 0
};

inline constexpr int kHighestHarmonic = 5;

// values[i] is the reference at grid.t0_s + i * grid.dt_s (NaN missing).
MotionAtPoint motion_at_point(std::span<const double> values, const StreamGrid& grid, double t0_s,
                              double f0_hz, double sweep_rate_hz_per_s,
                              double sweep_accel_hz_per_s2, double w0);

// motion_at_point at every Bode point (valid, increasing f), the sweep's local rate and its
// change from a least-squares parabola f = c + a tau + b tau^2 through the points' frequencies
// (exact) and instants (the analyser's) within 2 window sigmas: rate a, change 2 b (the
// tracker's own rate estimates differ too much from point to point to be differentiated). With
// fewer than 5 such points, the point's own rate and no change.
std::vector<MotionAtPoint> motion_at_points(std::span<const double> values, const StreamGrid& grid,
                                            std::span<const BodePoint> points, double w0);

}  // namespace sweepbench::dsp
