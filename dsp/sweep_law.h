// Sweep laws: the frequency trajectory a vibration table follows during a test.
//
// Time origin: t_s = 0 is the start of motion, i.e. the start of the pre-roll dwell. The law is
//   [0, preroll_s)                     dwell at the first segment's start frequency
//   [preroll_s, preroll_s + sweep)     the segments, one after another
//   [.., .. + postroll_s]              dwell at the last segment's end frequency
// Phase is continuous and starts at 0 rad at t_s = 0. Before 0 and after the end the
// frequency holds its end values (callers decide whether the table moves there).
//
// Logarithmic segment (PAPER.md): f(t) = f0 * 2^(lambda*t), lambda = log2(f1/f0)/T octaves/s,
//   phi(t) = 2*pi*f0*(2^(lambda*t) - 1)/(lambda*ln 2).
// Linear segment: f(t) = f0 + k*t, k = (f1 - f0)/T, phi(t) = 2*pi*(f0*t + k*t^2/2).
#pragma once

#include <string>
#include <vector>

namespace sweepbench::dsp {

enum class SweepKind { logarithmic, linear };

struct SweepSegment {
  SweepKind kind = SweepKind::logarithmic;
  double f_start_hz = 1.0;
  double f_end_hz = 180.0;
  double duration_s = 240.0;
};

class SweepLaw {
 public:
  // Throws std::invalid_argument naming the bad parameter (non-positive frequency or duration,
  // negative dwell, empty segment list, a segment not starting where the previous one ended).
  SweepLaw(std::vector<SweepSegment> segments, double preroll_s = 0.0, double postroll_s = 0.0);

  static SweepLaw logarithmic(double f_start_hz, double f_end_hz, double duration_s,
                              double preroll_s = 0.0, double postroll_s = 0.0);
  static SweepLaw linear(double f_start_hz, double f_end_hz, double duration_s,
                         double preroll_s = 0.0, double postroll_s = 0.0);

  double frequency_hz(double t_s) const;
  // d f / d t in Hz/s (0 in the dwells).
  double frequency_rate_hz_per_s(double t_s) const;
  // Instantaneous phase in rad, continuous, phi(0) = 0.
  double phase_rad(double t_s) const;
  // First time the sweep proper reaches f_hz (inside the segments, not the dwells). Throws
  // std::out_of_range if the law never reaches f_hz. Requires a monotonic law.
  double time_at_frequency_s(double f_hz) const;

  double preroll_s() const { return preroll_s_; }
  double postroll_s() const { return postroll_s_; }
  double sweep_start_s() const { return preroll_s_; }
  double sweep_end_s() const { return preroll_s_ + sweep_duration_s_; }
  double total_duration_s() const { return sweep_end_s() + postroll_s_; }
  double f_start_hz() const { return segments_.front().f_start_hz; }
  double f_end_hz() const { return segments_.back().f_end_hz; }
  double f_min_hz() const;
  double f_max_hz() const;
  const std::vector<SweepSegment>& segments() const { return segments_; }

  // A one-line description, e.g. "log 1-180 Hz in 240 s (+2 s pre, +1 s post)".
  std::string describe() const;

 private:
  struct Located {
    std::size_t index;   // segment
    double tau_s;        // time inside that segment
  };
  Located locate(double t_sweep_s) const;

  std::vector<SweepSegment> segments_;
  std::vector<double> segment_start_s_;     // relative to sweep start
  std::vector<double> segment_phase_rad_;   // phase at each segment's start (relative to sweep start)
  double preroll_s_ = 0.0;
  double postroll_s_ = 0.0;
  double sweep_duration_s_ = 0.0;
  double sweep_phase_rad_ = 0.0;            // phase accumulated over the segments
};

// Phase accumulated by one segment after tau_s seconds, and its frequency there.
double segment_phase_rad(const SweepSegment& segment, double tau_s);
double segment_frequency_hz(const SweepSegment& segment, double tau_s);

}  // namespace sweepbench::dsp
