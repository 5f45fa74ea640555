#include "dsp/sweep_tracker.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>

namespace sweepbench::dsp {
namespace {
constexpr double kThresholdShare = 0.3;  // hysteresis: share of the recent peak amplitude
constexpr std::size_t kMedian = 5;       // knots smoothed by a running median of this many
}  // namespace

SweepTracker::SweepTracker(double f_min_hz, double t0_s, double dt_s)
    : t0_s_(t0_s), dt_s_(dt_s) {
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
  if (raw_f_hz_.size() < kMedian) return;
  // The knot's amplitude is its weakest cycle's: a median that mixes noise cycles from before
  // the motion with its first swing must not pass for the sweep.
  const FrequencyKnot knot{
      raw_t_s_[raw_t_s_.size() - 1 - kMedian / 2], median_of_last(raw_f_hz_),
      *std::min_element(raw_amplitude_.end() - kMedian, raw_amplitude_.end())};
  if (knot.amplitude > max_amplitude_) {
    max_amplitude_ = knot.amplitude;
    const double gate = kSignalShare * max_amplitude_;
    if (std::erase_if(knots_, [gate](const FrequencyKnot& k) { return k.amplitude < gate; }) > 0)
      ++drops_;
  }
  if (knot.amplitude >= kSignalShare * max_amplitude_) knots_.push_back(knot);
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
    *t_s = knots_[0].t_s;  // the stream starts above f
    return true;
  }
  const FrequencyKnot& a = knots_[j - 1];
  const FrequencyKnot& b = knots_[j];
  const double frac = (f_hz - a.f_hz) / (b.f_hz - a.f_hz);
  *t_s = a.t_s + frac * (b.t_s - a.t_s);
  return true;
}

double SweepTracker::frequency_rate_hz_per_s(double t_s, double half_window_s) const {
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
  if (f_hz <= knots_.front().f_hz) return knots_.front().t_s;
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
  for (std::size_t i = 0; i < knots_.size(); ++i) f = i ? std::min(f, knots_[i].f_hz) : knots_[i].f_hz;
  return f;
}

double SweepTracker::f_highest_hz() const {
  double f = 0.0;
  for (const auto& k : knots_) f = std::max(f, k.f_hz);
  return f;
}

}  // namespace sweepbench::dsp
