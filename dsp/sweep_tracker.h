// Coarse, streaming estimate of a swept sinusoid's instantaneous frequency from its upward zero
// crossings. It only has to be good to a few percent: it tells the Bode analyser *when* each
// analysis frequency was swept; the analyser then refines the instant with the wavelet itself.
//
// The signal first goes through a DC blocker (corner f_min/20) so that an angle feedback offset or
// slow drift does not bias the crossings, then through a hysteresis comparator (threshold a share
// of the last cycle's amplitude) so that noise near zero cannot add crossings.
//
// A record usually starts before the table moves: its first "cycles" are the feedback's noise
// (ADC codes toggling by an LSB, hum), at arbitrary frequencies. Each knot carries its cycles'
// amplitude, and only knots within kSignalShare of the largest amplitude seen so far are kept:
// once the motion starts, the knots of the quiet start are dropped. (A constant-rate sweep's angle
// falls as 1/f, 180x over the paper's 1-180 Hz; the share leaves room for that.)
//
// A knot needs several cycles, so the first one comes seven upward crossings into the motion: a
// linear 1->180 Hz sweep in 15 s is at 8 Hz by then. Without a pre-roll dwell the frequencies
// swept before it would be lost, so the law of the first knots (logarithmic or linear, whichever
// fits them better) is extrapolated back to where the motion began: one cycle of that law before
// the first upward crossing the knots measured, or the record's start (StartLaw). The analyser
// only needs the instant to a few percent; it refines it on the wavelet's phase.
#pragma once

#include <optional>
#include <span>
#include <vector>

namespace sweepbench::dsp {

struct FrequencyKnot {
  double t_s = 0.0;        // mid-time of the cycles measured
  double f_hz = 0.0;       // median-smoothed frequency there
  double amplitude = 0.0;  // smallest peak |signal| of those cycles (after the DC blocker)
  double t_first_s = 0.0;  // the upward crossing that begins the first of those cycles
};

// f(t) = exp(a + k (t - t_ref)) (logarithmic) or a + k (t - t_ref) (linear), over
// [t_begin_s, t_end_s]: before the first knot (t_end_s) back to where the motion began.
struct StartLaw {
  bool logarithmic = false;
  double t_ref_s = 0.0;
  double a = 0.0;
  double k = 0.0;
  double t_begin_s = 0.0;
  double t_end_s = 0.0;

  double frequency_hz(double t_s) const;
  double rate_hz_per_s(double t_s) const;
  // The instant in [t_begin_s, t_end_s] at which the law is at f_hz (clamped to that span).
  double time_at_frequency_s(double f_hz) const;
};

class SweepTracker {
 public:
  // f_min_hz: the lowest frequency of interest (sets the DC blocker); dt_s: sample period.
  SweepTracker(double f_min_hz, double t0_s, double dt_s);

  // Consecutive samples of the stream (NaN = missing: the comparator holds its state).
  void push(std::span<const double> values);

  // Knots below this share of the largest knot amplitude so far are not the sweep.
  static constexpr double kSignalShare = 1e-3;
  // The first this many knots define the start law.
  static constexpr std::size_t kStartKnots = 6;

  // Smoothed knots of the sweep in time order. Knots are appended as cycles complete; knots
  // found to be noise before the motion (see above) are removed.
  const std::vector<FrequencyKnot>& knots() const { return knots_; }
  // How many times knots have been dropped as noise (a passage taken before may have moved).
  std::size_t drops() const { return drops_; }
  // Time of the newest sample seen.
  double t_now_s() const { return t0_s_ + dt_s_ * static_cast<double>(n_); }

  // The time at which the smoothed frequency last rose through f_hz before first exceeding
  // f_hz * (1 + margin); false if that has not happened yet. Below the first knot the passage
  // is the start law's (the start of the motion for f below the law's start), and it waits for
  // that law (kStartKnots knots).
  bool passage_time_s(double f_hz, double margin, double* t_s) const;
  // Local frequency slope df/dt (Hz/s): least squares over the knots within +-half_window_s of
  // t_s (0 if fewer than three); before the first knot, the start law's (once it is known).
  // Deterministic once the stream has passed t_s + half_window_s plus a few periods (knots
  // appear about four periods after the cycles they measure) and the start law is known.
  double frequency_rate_hz_per_s(double t_s, double half_window_s) const;
  // Time at which the smoothed frequency first reaches f_hz (interpolated), or the nearest end;
  // below the first knot, the start law's when it is known.
  double time_at_frequency_s(double f_hz) const;
  // The law of the first kStartKnots knots extrapolated back: none until they exist, nor where
  // it rises less than 5 % (a pre-roll dwell: nothing to extrapolate).
  const std::optional<StartLaw>& start_law() const { return start_law_; }
  // The lowest frequency swept: the start law's at its beginning, or the lowest knot's.
  double f_lowest_hz() const;
  double f_highest_hz() const;

 private:
  void on_crossing(double t_cross_s);
  std::optional<StartLaw> fit_start_law() const;

  double t0_s_;
  double dt_s_;
  unsigned long long n_ = 0;
  // DC blocker y[n] = x[n] - x[n-1] + pole * y[n-1]
  double pole_;
  double x_prev_ = 0.0;
  double y_prev_ = 0.0;
  bool primed_ = false;
  // Comparator
  bool below_ = false;          // has been below -threshold since the last upward crossing
  double peak_ = 0.0;           // decaying peak |y|
  double peak_decay_ = 0.0;     // per-sample decay factor
  double cycle_peak_ = 0.0;     // largest |y| since the last upward crossing
  double max_amplitude_ = 0.0;  // largest knot amplitude so far
  std::vector<double> crossings_s_;
  std::vector<double> cycle_amplitude_;  // peak |y| of the cycle ending at each crossing
  std::vector<double> raw_f_hz_;
  std::vector<double> raw_t_s_;
  std::vector<double> raw_amplitude_;
  std::vector<double> raw_first_s_;  // the crossing that begins each raw estimate's cycles
  std::vector<FrequencyKnot> knots_;
  std::size_t drops_ = 0;
  std::optional<StartLaw> start_law_;  // fit_start_law() of the current first knots
};

}  // namespace sweepbench::dsp
