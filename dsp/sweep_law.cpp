#include "dsp/sweep_law.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <sstream>
#include <stdexcept>

namespace sweepbench::dsp {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

double log_rate_oct_per_s(const SweepSegment& s) {
  return std::log2(s.f_end_hz / s.f_start_hz) / s.duration_s;
}

}  // namespace

double segment_frequency_hz(const SweepSegment& s, double tau_s) {
  if (s.kind == SweepKind::linear) {
    return s.f_start_hz + (s.f_end_hz - s.f_start_hz) / s.duration_s * tau_s;
  }
  return s.f_start_hz * std::exp2(log_rate_oct_per_s(s) * tau_s);
}

double segment_phase_rad(const SweepSegment& s, double tau_s) {
  if (s.kind == SweepKind::linear) {
    const double k = (s.f_end_hz - s.f_start_hz) / s.duration_s;
    return kTwoPi * (s.f_start_hz * tau_s + 0.5 * k * tau_s * tau_s);
  }
  const double lambda = log_rate_oct_per_s(s);
  if (std::abs(lambda) < 1e-15) return kTwoPi * s.f_start_hz * tau_s;
  // expm1 keeps full precision where lambda*tau is small (the start of a slow sweep).
  return kTwoPi * s.f_start_hz * std::expm1(lambda * tau_s * std::numbers::ln2) /
         (lambda * std::numbers::ln2);
}

SweepLaw::SweepLaw(std::vector<SweepSegment> segments, double preroll_s, double postroll_s)
    : segments_(std::move(segments)), preroll_s_(preroll_s), postroll_s_(postroll_s) {
  if (segments_.empty()) throw std::invalid_argument("sweep: no segments");
  if (!(preroll_s_ >= 0.0) || !std::isfinite(preroll_s_))
    throw std::invalid_argument("sweep: preroll_s must be >= 0");
  if (!(postroll_s_ >= 0.0) || !std::isfinite(postroll_s_))
    throw std::invalid_argument("sweep: postroll_s must be >= 0");
  double start_s = 0.0;
  double phase = 0.0;
  for (std::size_t i = 0; i < segments_.size(); ++i) {
    const SweepSegment& s = segments_[i];
    const std::string where = "sweep: segment " + std::to_string(i) + ": ";
    if (!(s.f_start_hz > 0.0) || !std::isfinite(s.f_start_hz))
      throw std::invalid_argument(where + "f_start_hz must be > 0");
    if (!(s.f_end_hz > 0.0) || !std::isfinite(s.f_end_hz))
      throw std::invalid_argument(where + "f_end_hz must be > 0");
    if (!(s.duration_s > 0.0) || !std::isfinite(s.duration_s))
      throw std::invalid_argument(where + "duration_s must be > 0");
    if (i > 0 && std::abs(s.f_start_hz - segments_[i - 1].f_end_hz) >
                     1e-9 * std::max(1.0, s.f_start_hz))
      throw std::invalid_argument(where + "f_start_hz must equal the previous segment's f_end_hz");
    segment_start_s_.push_back(start_s);
    segment_phase_rad_.push_back(phase);
    start_s += s.duration_s;
    phase += segment_phase_rad(s, s.duration_s);
  }
  sweep_duration_s_ = start_s;
  sweep_phase_rad_ = phase;
}

SweepLaw SweepLaw::logarithmic(double f0, double f1, double T, double pre, double post) {
  return SweepLaw({{SweepKind::logarithmic, f0, f1, T}}, pre, post);
}

SweepLaw SweepLaw::linear(double f0, double f1, double T, double pre, double post) {
  return SweepLaw({{SweepKind::linear, f0, f1, T}}, pre, post);
}

SweepLaw::Located SweepLaw::locate(double t_sweep_s) const {
  auto it = std::upper_bound(segment_start_s_.begin(), segment_start_s_.end(), t_sweep_s);
  std::size_t index = it == segment_start_s_.begin() ? 0 : std::size_t(it - segment_start_s_.begin()) - 1;
  return {index, t_sweep_s - segment_start_s_[index]};
}

double SweepLaw::frequency_hz(double t_s) const {
  const double ts = t_s - preroll_s_;
  if (ts <= 0.0) return f_start_hz();
  if (ts >= sweep_duration_s_) return f_end_hz();
  const Located l = locate(ts);
  return segment_frequency_hz(segments_[l.index], l.tau_s);
}

double SweepLaw::frequency_rate_hz_per_s(double t_s) const {
  const double ts = t_s - preroll_s_;
  if (ts <= 0.0 || ts >= sweep_duration_s_) return 0.0;
  const Located l = locate(ts);
  const SweepSegment& s = segments_[l.index];
  if (s.kind == SweepKind::linear) return (s.f_end_hz - s.f_start_hz) / s.duration_s;
  return segment_frequency_hz(s, l.tau_s) * log_rate_oct_per_s(s) * std::numbers::ln2;
}

double SweepLaw::phase_rad(double t_s) const {
  if (t_s <= preroll_s_) return kTwoPi * f_start_hz() * t_s;
  const double pre_phase = kTwoPi * f_start_hz() * preroll_s_;
  const double ts = t_s - preroll_s_;
  if (ts >= sweep_duration_s_)
    return pre_phase + sweep_phase_rad_ + kTwoPi * f_end_hz() * (ts - sweep_duration_s_);
  const Located l = locate(ts);
  return pre_phase + segment_phase_rad_[l.index] + segment_phase_rad(segments_[l.index], l.tau_s);
}

double SweepLaw::time_at_frequency_s(double f_hz) const {
  for (std::size_t i = 0; i < segments_.size(); ++i) {
    const SweepSegment& s = segments_[i];
    const double lo = std::min(s.f_start_hz, s.f_end_hz);
    const double hi = std::max(s.f_start_hz, s.f_end_hz);
    if (f_hz < lo || f_hz > hi) continue;
    double tau = 0.0;
    if (s.f_end_hz == s.f_start_hz) {
      tau = 0.0;
    } else if (s.kind == SweepKind::linear) {
      tau = (f_hz - s.f_start_hz) / (s.f_end_hz - s.f_start_hz) * s.duration_s;
    } else {
      tau = std::log2(f_hz / s.f_start_hz) / log_rate_oct_per_s(s);
    }
    return preroll_s_ + segment_start_s_[i] + tau;
  }
  throw std::out_of_range("sweep never reaches " + std::to_string(f_hz) + " Hz");
}

double SweepLaw::f_min_hz() const {
  double f = segments_.front().f_start_hz;
  for (const auto& s : segments_) f = std::min({f, s.f_start_hz, s.f_end_hz});
  return f;
}

double SweepLaw::f_max_hz() const {
  double f = segments_.front().f_start_hz;
  for (const auto& s : segments_) f = std::max({f, s.f_start_hz, s.f_end_hz});
  return f;
}

std::string SweepLaw::describe() const {
  std::ostringstream out;
  for (std::size_t i = 0; i < segments_.size(); ++i) {
    const auto& s = segments_[i];
    if (i) out << ", ";
    out << (s.kind == SweepKind::linear ? "linear " : "log ") << s.f_start_hz << "-" << s.f_end_hz
        << " Hz in " << s.duration_s << " s";
  }
  if (preroll_s_ > 0 || postroll_s_ > 0)
    out << " (+" << preroll_s_ << " s pre, +" << postroll_s_ << " s post)";
  return out.str();
}

}  // namespace sweepbench::dsp
