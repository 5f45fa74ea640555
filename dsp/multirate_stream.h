// A uniformly sampled stream kept at several rates at once: level 0 is the stream itself, level
// l+1 averages consecutive pairs of level l (so it has half the rate, and its sample n sits at the
// midpoint of the two it averages). A wavelet read at a low frequency can then use a level whose
// rate still suits it instead of summing tens of thousands of oversampled points.
//
// Averaging is a known filter. Averaging commutes with the wavelet transform, so a coefficient
// read at level l is that of the stream itself averaged at b +- d_i over the levels below
// (d_i = dt_i / 2). With D = d ln W / db = eps + j*w (the coefficient's own log-derivative), to
// first order in the sweep rate
//     W_l(b) = G_l(D) * W(b),   G_l(D) = prod_{i < l} cosh(d_i * D)
// which for a steady tone is the real prod cos(pi f dt_i); the imaginary part is the envelope
// slope's share (eps d sin(w d)). The neglected factor prod (1 + d_i^2 dD/db / 2) is a phase of
// (1/2) (dw/dt) sum d_i^2, below 1e-7 rad for the levels the analyser uses.
// A missing sample (NaN) makes the pair's average missing.
#pragma once

#include <complex>
#include <cstddef>
#include <span>
#include <vector>

#include "dsp/morlet.h"

namespace sweepbench::dsp {

struct StreamGrid {
  double t0_s = 0.0;  // model time of sample 0
  double dt_s = 0.0;  // model period
};

class MultirateStream {
 public:
  // levels >= 1 (1 = no pyramid).
  MultirateStream(StreamGrid grid, std::size_t levels);

  void push(std::span<const double> values);
  // Drops samples of every level before t_s (in chunks, to amortise the moves).
  void trim_before(double t_s);

  std::size_t levels() const { return levels_.size(); }
  UniformView view(std::size_t level) const;
  const StreamGrid& grid() const { return levels_[0].grid; }
  double t_end_s() const;  // end of level 0 (time of the next sample)
  unsigned long long pushed() const { return levels_[0].pushed; }
  std::size_t buffered_samples() const;  // all levels

  // The coarsest level whose rate is at least min_rate_hz (level 0 if none is).
  std::size_t level_for_rate(double min_rate_hz) const;
  // G_l for a steady tone at f (real), and for a coefficient with log-derivative D (complex).
  double gain(std::size_t level, double f_hz) const;
  std::complex<double> gain(std::size_t level, std::complex<double> log_derivative) const;
  // d ln G_l / db for a coefficient with log-derivative D changing at dD/db.
  std::complex<double> log_gain_rate(std::size_t level, std::complex<double> log_derivative,
                                     std::complex<double> log_derivative_rate) const;

 private:
  struct Level {
    StreamGrid grid;
    // Samples [first, pushed) are values[head..]; the dropped ones before head are erased only
    // once they are at least half the buffer, so that each sample is moved at most about once
    // (erasing every trim moved the whole window each time).
    std::vector<double> values;
    std::size_t head = 0;
    unsigned long long first = 0;
    unsigned long long pushed = 0;
  };
  std::vector<Level> levels_;
};

}  // namespace sweepbench::dsp
