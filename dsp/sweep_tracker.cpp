#include "dsp/sweep_tracker.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>

namespace sweepbench::dsp {
namespace {
constexpr double kThresholdShare = 0.3;  // hysteresis: share of the recent peak amplitude
constexpr std::size_t kMedian = 5;       // knots smoothed by a running median of this many
// A start law that rises less than this over its span is a dwell (a pre-roll at the start
// frequency): the first knot is already at the sweep's start, and nothing is extrapolated.
constexpr double kStartLawRise = 0.05;
}  // namespace

double StartLaw::frequency_hz(double t_s) const {
  const double v = a + k * (t_s - t_ref_s);
  return logarithmic ? std::exp(v) : v;
}

double StartLaw::rate_hz_per_s(double t_s) const {
  return logarithmic ? k * frequency_hz(t_s) : k;
}

double StartLaw::time_at_frequency_s(double f_hz) const {
  if (f_hz <= frequency_hz(t_begin_s)) return t_begin_s;
  if (f_hz >= frequency_hz(t_end_s)) return t_end_s;
  const double v = logarithmic ? std::log(f_hz) : f_hz;
  return std::clamp(t_ref_s + (v - a) / k, t_begin_s, t_end_s);
}

SweepTracker::SweepTracker(double f_min_hz, double t0_s, double dt_s) : t0_s_(t0_s), dt_s_(dt_s) {
  pole_ = std::exp(-2.0 * std::numbers::pi * (f_min_hz / 20.0) * dt_s);
  // The peak detector forgets with a time constant of two periods of the lowest frequency until
  // the first cycles tell the actual period.
  peak_decay_ = std::exp(-dt_s * f_min_hz / 2.0);
}

void SweepTracker::push(std::span<const double> values) {
  for (double x : values) {
    const double t = t0_s_ + dt_s_ * static_cast<double>(n_);
    ++n_;
    if (std::isnan(x)) continue;
    if (!primed_) {
      x_prev_ = x;
      primed_ = true;
      continue;
    }
    const double y = x - x_prev_ + pole_ * y_prev_;
    x_prev_ = x;
    peak_ = std::max(std::abs(y), peak_ * peak_decay_);
    cycle_peak_ = std::max(cycle_peak_, std::abs(y));
    const double threshold = kThresholdShare * peak_;
    if (y < -threshold) below_ = true;
    if (below_ && y_prev_ < 0.0 && y >= 0.0 && peak_ > 0.0) {
      below_ = false;
      const double frac = -y_prev_ / (y - y_prev_);
      on_crossing(t - dt_s_ + frac * dt_s_);
      cycle_peak_ = 0.0;
    }
    y_prev_ = y;
  }
}

namespace {
double median_of_last(const std::vector<double>& v) {
  std::array<double, kMedian> window;
  std::copy(v.end() - kMedian, v.end(), window.begin());
  std::nth_element(window.begin(), window.begin() + kMedian / 2, window.end());
  return window[kMedian / 2];
}
}  // namespace

void SweepTracker::on_crossing(double t_cross_s) {
  crossings_s_.push_back(t_cross_s);
  cycle_amplitude_.push_back(cycle_peak_);
  const std::size_t n = crossings_s_.size();
  if (n < 3) return;
  // Frequency and amplitude over the last two cycles.
  const double period = 0.5 * (crossings_s_[n - 1] - crossings_s_[n - 3]);
  if (!(period > 0.0)) return;
  peak_decay_ = std::exp(-dt_s_ / (2.0 * period));
  raw_f_hz_.push_back(1.0 / period);
  raw_t_s_.push_back(crossings_s_[n - 2]);
  raw_amplitude_.push_back(std::min(cycle_amplitude_[n - 1], cycle_amplitude_[n - 2]));
  raw_first_s_.push_back(crossings_s_[n - 3]);
  if (raw_f_hz_.size() < kMedian) return;
  // The knot's amplitude is its weakest cycle's: a median that mixes noise cycles from before
  // the motion with its first swing must not pass for the sweep.
  const FrequencyKnot knot{raw_t_s_[raw_t_s_.size() - 1 - kMedian / 2], median_of_last(raw_f_hz_),
                           *std::min_element(raw_amplitude_.end() - kMedian, raw_amplitude_.end()),
                           raw_first_s_[raw_first_s_.size() - kMedian]};
  bool dropped = false;
  if (knot.amplitude > max_amplitude_) {
    max_amplitude_ = knot.amplitude;
    const double gate = kSignalShare * max_amplitude_;
    dropped =
        std::erase_if(knots_, [gate](const FrequencyKnot& k) { return k.amplitude < gate; }) > 0;
    if (dropped) ++drops_;
  }
  if (knot.amplitude >= kSignalShare * max_amplitude_) knots_.push_back(knot);
  // The start law depends on the first kStartKnots knots only (and the raw estimates behind
  // them, all in by then): fitted once they exist, again only if knots were dropped.
  if (dropped || knots_.size() == kStartKnots) start_law_ = fit_start_law();
}

bool SweepTracker::passage_time_s(double f_hz, double margin, double* t_s) const {
  // Find the first knot above f*(1+margin); then walk back to the last rise through f.
  const double f_above = f_hz * (1.0 + margin);
  std::size_t i = 0;
  for (; i < knots_.size(); ++i)
    if (knots_[i].f_hz > f_above) break;
  if (i == knots_.size()) return false;
  std::size_t j = i;
  while (j > 0 && knots_[j - 1].f_hz >= f_hz) --j;
  if (j == 0) {
    // The stream's first knot is above f: the sweep passed f before it, on the start law. Wait
    // for the law (a few more cycles) so that the passage does not change once taken.
    if (knots_.size() < kStartKnots) return false;
    const std::optional<StartLaw>& law = start_law();
    *t_s = law ? law->time_at_frequency_s(f_hz) : knots_[0].t_s;
    return true;
  }
  const FrequencyKnot& a = knots_[j - 1];
  const FrequencyKnot& b = knots_[j];
  const double frac = (f_hz - a.f_hz) / (b.f_hz - a.f_hz);
  *t_s = a.t_s + frac * (b.t_s - a.t_s);
  return true;
}

double SweepTracker::frequency_rate_hz_per_s(double t_s, double half_window_s) const {
  if (!knots_.empty() && t_s < knots_[0].t_s)
    if (const std::optional<StartLaw>& law = start_law())
      return law->rate_hz_per_s(std::max(t_s, law->t_begin_s));
  auto lo = std::lower_bound(knots_.begin(), knots_.end(), t_s - half_window_s,
                             [](const FrequencyKnot& k, double t) { return k.t_s < t; });
  auto hi = std::upper_bound(knots_.begin(), knots_.end(), t_s + half_window_s,
                             [](double t, const FrequencyKnot& k) { return t < k.t_s; });
  if (hi - lo < 3) return 0.0;
  double st = 0, sf = 0, stt = 0, stf = 0;
  const double n = static_cast<double>(hi - lo);
  for (auto it = lo; it != hi; ++it) {
    const double t = it->t_s - t_s;
    st += t;
    sf += it->f_hz;
    stt += t * t;
    stf += t * it->f_hz;
  }
  const double den = n * stt - st * st;
  return den > 0.0 ? (n * stf - st * sf) / den : 0.0;
}

double SweepTracker::time_at_frequency_s(double f_hz) const {
  if (knots_.empty()) return t0_s_;
  if (f_hz <= knots_.front().f_hz) {
    const std::optional<StartLaw>& law = start_law();
    return law ? law->time_at_frequency_s(f_hz) : knots_.front().t_s;
  }
  for (std::size_t i = 1; i < knots_.size(); ++i) {
    if (knots_[i].f_hz >= f_hz) {
      const FrequencyKnot& a = knots_[i - 1];
      const FrequencyKnot& b = knots_[i];
      if (b.f_hz == a.f_hz) return b.t_s;
      return a.t_s + (f_hz - a.f_hz) / (b.f_hz - a.f_hz) * (b.t_s - a.t_s);
    }
  }
  return knots_.back().t_s;
}

double SweepTracker::f_lowest_hz() const {
  double f = 0.0;
  for (std::size_t i = 0; i < knots_.size(); ++i)
    f = i ? std::min(f, knots_[i].f_hz) : knots_[i].f_hz;
  if (const std::optional<StartLaw>& law = start_law())
    f = std::min(f, law->frequency_hz(law->t_begin_s));
  return f;
}

namespace {
// Least squares y = a + k (t - t_ref) through (t_s[i], f_hz[i]), y = ln f or f; returns the sum
// of squared relative residuals.
double fit_line(const std::vector<double>& t_s, const std::vector<double>& f_hz, bool logarithmic,
                StartLaw* law) {
  const double n = static_cast<double>(t_s.size());
  auto y_of = [&](std::size_t i) { return logarithmic ? std::log(f_hz[i]) : f_hz[i]; };
  double t_mean = 0.0, y_mean = 0.0;
  for (std::size_t i = 0; i < t_s.size(); ++i) {
    t_mean += t_s[i] / n;
    y_mean += y_of(i) / n;
  }
  double stt = 0.0, sty = 0.0;
  for (std::size_t i = 0; i < t_s.size(); ++i) {
    stt += (t_s[i] - t_mean) * (t_s[i] - t_mean);
    sty += (t_s[i] - t_mean) * (y_of(i) - y_mean);
  }
  law->logarithmic = logarithmic;
  law->t_ref_s = t_mean;
  law->a = y_mean;
  law->k = stt > 0.0 ? sty / stt : 0.0;
  double residual = 0.0;
  for (std::size_t i = 0; i < t_s.size(); ++i) {
    const double e =
        (y_of(i) - law->a - law->k * (t_s[i] - t_mean)) / (logarithmic ? 1.0 : f_hz[i]);
    residual += e * e;
  }
  return residual;
}

// How long before t_s the law was one cycle earlier (the phase it accumulates is 1 cycle):
// infinite if the law reaches 0 Hz first.
double one_cycle_before_s(const StartLaw& law, double t_s) {
  const double f = law.frequency_hz(t_s);
  if (law.k <= 0.0) return 1.0 / f;
  if (law.logarithmic) {
    // integral of f over the cycle = (f(t) - f(t - d)) / k
    const double f_before = f - law.k;
    return f_before > 0.0 ? std::log(f / f_before) / law.k
                          : std::numeric_limits<double>::infinity();
  }
  // (f + (f - k d)) d / 2 = 1
  const double disc = f * f - 2.0 * law.k;
  return disc >= 0.0 ? (f - std::sqrt(disc)) / law.k : std::numeric_limits<double>::infinity();
}
}  // namespace

std::optional<StartLaw> SweepTracker::fit_start_law() const {
  if (knots_.size() < kStartKnots) return std::nullopt;
  // Fitted to the raw two-cycle estimates behind the first kStartKnots knots, each at the middle
  // of its two cycles (where a linear sweep is at their mean frequency; a knot's time is their
  // middle crossing, late by the chirp's share of a cycle, which extrapolated back to 1 Hz from
  // 8 Hz would be a 15 % error).
  const auto first =
      std::lower_bound(raw_first_s_.begin(), raw_first_s_.end(), knots_[0].t_first_s);
  const auto last = std::upper_bound(raw_first_s_.begin(), raw_first_s_.end(),
                                     knots_[kStartKnots - 1].t_first_s) +
                    (kMedian - 1);
  // The first of them begins at the motion's first upward crossing, which the table's ramp-in
  // (its envelope's own derivative, a lobe of up to several times the amplitude) distorts: it is
  // left out of the fit.
  const auto i0 = static_cast<std::size_t>(first - raw_first_s_.begin()) + 1;
  const std::size_t i1 =
      std::min(raw_first_s_.size(), static_cast<std::size_t>(last - raw_first_s_.begin()));
  std::vector<double> t_s, f_hz;
  for (std::size_t i = i0; i < i1; ++i) {
    t_s.push_back(raw_first_s_[i] + 1.0 / raw_f_hz_[i]);
    f_hz.push_back(raw_f_hz_[i]);
  }
  if (t_s.size() < 3) return std::nullopt;
  StartLaw log_law, linear_law;
  const double log_residual = fit_line(t_s, f_hz, true, &log_law);
  const double linear_residual = fit_line(t_s, f_hz, false, &linear_law);
  StartLaw law = log_residual <= linear_residual ? log_law : linear_law;
  if (!(law.k > 0.0)) return std::nullopt;
  law.t_end_s = knots_[0].t_s;
  // The first upward crossing the knots measured ends the motion's first whole cycle: the
  // motion began about one cycle of the law before it, or before the record did.
  const double t_first_s = knots_[0].t_first_s;
  if (!(law.frequency_hz(t_first_s) > 0.0)) return std::nullopt;
  const double t_begin_s = t_first_s - one_cycle_before_s(law, t_first_s);
  law.t_begin_s = std::min(law.t_end_s, std::max(t0_s_, t_begin_s));
  // A law that falls below a tenth of the first crossing's frequency within that cycle (a
  // linear one would reach 0 Hz) is wrong there: it stops at that tenth.
  const double f_floor_hz = 0.1 * law.frequency_hz(t_first_s);
  if (law.frequency_hz(law.t_begin_s) < f_floor_hz)
    law.t_begin_s =
        law.t_ref_s + ((law.logarithmic ? std::log(f_floor_hz) : f_floor_hz) - law.a) / law.k;
  if (law.frequency_hz(law.t_end_s) < (1.0 + kStartLawRise) * law.frequency_hz(law.t_begin_s))
    return std::nullopt;
  return law;
}

double SweepTracker::f_highest_hz() const {
  double f = 0.0;
  for (const auto& k : knots_) f = std::max(f, k.f_hz);
  return f;
}

}  // namespace sweepbench::dsp
