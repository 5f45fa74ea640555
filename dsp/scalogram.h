// The picture of a sweep for reports: |W(b, f)| of one stream (dsp/morlet.h, amplitude-normalised:
// a steady sine of amplitude A reads A at its own frequency) on a coarse grid of instants b x
// log-spaced frequencies f, with a constant-Q window sigma_t = w0 / (2*pi*f). A few hundred by a
// few dozen cells, each one coefficient read at its own instant: a picture, not an analysis (the
// Bode points come from dsp/bode_analyzer.h).
//
// Cost: a cell is one window-length inner product (morlet_coefficient), read from the coarsest
// level of a half-band decimation pyramid whose clean band still holds the cell's band
// (f + 4 sigma_f), so a window holds at most about 90 samples at any frequency and input rate.
// Why not the analyser's pyramid (dsp/multirate_stream.h): its pair averages are weak anti-alias
// filters (a tone near the level's rate R -+ f reaches the cell at f attenuated only to about
// f / R). The analyser reads where the sweep is, so the signal dominates its own windows; a
// picture shows every cell, and ghosts of the sweep below -40 dB would need R >= 100 f, on a
// 400 Hz stream level 0 almost everywhere (6.5 M samples for the paper case's 200 x 60 cells,
// against 0.7 M here). Each level here is a 31-tap Kaiser half-band low-pass (stopband below
// -70 dB), and its passband gain is divided out per row.
//
// Windows that reach an end of the record are read at level 0 (the record is zero outside, as
// the Morlet code treats it). Missing samples (NaN) count as 0 in every level, as
// morlet_coefficient treats them: a cell whose window lost a share p of its weight reads about
// (1 - p) of the amplitude.
//
// On a sweep the ridge's magnitude is the sine's amplitude times (1 + (2*pi*r*sigma_t^2)^2)^(-1/4)
// for a sweep rate r in Hz/s: within 1 % where 2*pi*r*sigma_t^2 < 0.3 (the paper's 240 s sweep at
// w0 = 8, everywhere), lower at the slow end of a fast sweep, where the window spans a wide
// stretch of the chirp.
#pragma once

#include <cstddef>
#include <span>
#include <vector>

#include "dsp/multirate_stream.h"

namespace sweepbench::dsp {

// The window's half-width in sigmas: beyond 4 sigma the Gaussian is below 3.4e-4 of its peak,
// its truncation's sidelobes near -80 dB of the tone: invisible in a picture.
inline constexpr double kScalogramSupportSigmas = 4.0;

struct ScalogramOptions {
  double f_min_hz = 1.0;           // lowest row
  double f_max_hz = 180.0;         // highest row
  std::size_t n_frequencies = 60;  // rows, log-spaced over [f_min, f_max], both ends included
  std::size_t n_times = 200;       // columns: the centres of equal slices of the stream's span
  double w0 = 8.0;                 // Morlet w0 (>= 3): sigma_f = f / w0
};

struct Scalogram {
  std::vector<double> t_s;        // column instants, increasing (the stream's model time)
  std::vector<double> f_hz;       // row frequencies, increasing
  std::vector<double> magnitude;  // |W| in the stream's unit, row-major: [row * t_s.size() + col]
  double w0 = 0.0;

  double at(std::size_t row, std::size_t col) const { return magnitude[row * t_s.size() + col]; }
};

// The scalogram of a uniformly sampled stream: values[n] at grid.t0_s + n * grid.dt_s, NaN for a
// missing sample. Throws std::invalid_argument for inconsistent options (f_min <= 0,
// f_max <= f_min, fewer than 2 rows, no column, w0 < 3) or an empty stream.
Scalogram compute_scalogram(StreamGrid grid, std::span<const double> values,
                            const ScalogramOptions& options);

}  // namespace sweepbench::dsp
