#include "dsp/bode_analyzer.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>

namespace sweepbench::dsp {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;
constexpr double kPaperW0 = 5.0;
constexpr double kPassageMargin = 0.02;  // schedule a point once the sweep is 2 % above it
constexpr double kNoiseOffsetSigmas = 6.0;
constexpr std::size_t kTrimSlack = 1u << 13;  // erase stale samples in chunks of at least this

// Window of tracker knots for the local sweep rate at f, and how long after it knots appear.
double rate_window_s(double f_hz) { return std::max(0.5, 8.0 / f_hz); }
double knot_lag_s(double f_hz) { return 6.0 / f_hz; }

double wrap_deg(double deg) {
  double w = std::remainder(deg, 360.0);
  if (w <= -180.0) w += 360.0;
  return w;
}

double nyquist_hz(const StreamGrid& g) { return 0.5 / g.dt_s; }

}  // namespace

UniformView BodeAnalyzer::Channel::view() const {
  return {grid.t0_s + grid.dt_s * static_cast<double>(first), grid.dt_s,
          std::span<const double>(values)};
}

void BodeAnalyzer::Channel::trim_before(double t_s) {
  const double n = std::floor((t_s - grid.t0_s) / grid.dt_s);
  if (!(n > static_cast<double>(first))) return;
  const auto drop = std::min<unsigned long long>(static_cast<unsigned long long>(n) - first,
                                                 values.size());
  if (drop < kTrimSlack) return;
  values.erase(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(drop));
  first += drop;
}

BodeAnalyzer::BodeAnalyzer(const BodeOptions& options, StreamGrid reference, StreamGrid response)
    : options_(options),
      reference_{reference, {}, 0, 0},
      response_{response, {}, 0, 0},
      tracker_(options.f_min_hz, reference.t0_s, reference.dt_s) {
  if (!(options_.f_min_hz > 0.0)) throw std::invalid_argument("analysis: f_min_hz must be > 0");
  if (!(options_.f_max_hz > options_.f_min_hz))
    throw std::invalid_argument("analysis: f_max_hz must be above f_min_hz");
  if (options_.n_points < 2) throw std::invalid_argument("analysis: points must be >= 2");
  if (options_.w0 < 0.0 || (options_.w0 > 0.0 && options_.w0 < 3.0))
    throw std::invalid_argument("analysis: w0 must be >= 3 (or 0 for the method's default)");
  if (!(options_.w0_min >= 3.0) || !(options_.w0_max >= options_.w0_min))
    throw std::invalid_argument("analysis: need 3 <= w0_min <= w0_max");
  if (!(reference.dt_s > 0.0) || !(response.dt_s > 0.0))
    throw std::invalid_argument("analysis: sample periods must be > 0");
  const auto n = static_cast<std::size_t>(options_.n_points);
  f_targets_hz_.resize(n);
  const double ratio = options_.f_max_hz / options_.f_min_hz;
  for (std::size_t i = 0; i < n; ++i)
    f_targets_hz_[i] = options_.f_min_hz * std::pow(ratio, static_cast<double>(i) / double(n - 1));
  f_targets_hz_.back() = options_.f_max_hz;
  b_targets_s_.assign(n, 0.0);
}

double BodeAnalyzer::sigma_for(double f_hz, double rate_hz_per_s) const {
  double w0 = options_.w0;
  if (w0 <= 0.0 && options_.method == BodeMethod::paper) w0 = kPaperW0;
  if (w0 <= 0.0) {
    const double rate = std::abs(rate_hz_per_s);
    const double sigma_chirp =
        rate > 0.0 ? 1.0 / std::sqrt(kTwoPi * rate) : std::numeric_limits<double>::infinity();
    w0 = std::clamp(morlet_w0(sigma_chirp, f_hz), options_.w0_min, options_.w0_max);
  }
  return morlet_sigma_t_s(w0, f_hz);
}

double BodeAnalyzer::data_needed_until_s(double f_hz, double b_s) const {
  if (options_.method == BodeMethod::paper) {
    const double w0 = options_.w0 > 0.0 ? options_.w0 : kPaperW0;
    const double t_hi = tracker_.time_at_frequency_s(f_hz * (1.0 + 3.0 / w0));
    return t_hi + kMorletSupportSigmas * morlet_sigma_t_s(w0, f_hz);
  }
  const double rate = tracker_.frequency_rate_hz_per_s(b_s, rate_window_s(f_hz));
  const double newton_margin_s =
      rate > 0.0 ? std::min(5.0, 1.5 * kPassageMargin * f_hz / rate) : 0.0;
  return std::max(b_s + kMorletSupportSigmas * sigma_for(f_hz, rate) + newton_margin_s,
                  b_s + rate_window_s(f_hz) + knot_lag_s(f_hz));
}

bool BodeAnalyzer::schedule_next() {
  if (next_to_schedule_ >= f_targets_hz_.size()) return false;
  const double f = f_targets_hz_[next_to_schedule_];
  double margin = kPassageMargin;
  if (options_.method == BodeMethod::paper) {
    const double w0 = options_.w0 > 0.0 ? options_.w0 : kPaperW0;
    margin = 3.0 / w0 + kPassageMargin;
  }
  double b = 0.0;
  if (!tracker_.passage_time_s(f, margin, &b)) {
    if (!finished_) return false;
    // At the end of the data: the top of the sweep may never rise a margin above f.
    if (tracker_.knots().empty() || tracker_.f_highest_hz() < f * (1.0 - kPassageMargin))
      return false;
    b = tracker_.time_at_frequency_s(f);
  }
  b_targets_s_[next_to_schedule_++] = b;
  return true;
}

void BodeAnalyzer::compute_ready(bool final) {
  while (schedule_next()) {
  }
  while (next_to_compute_ < next_to_schedule_) {
    const double f = f_targets_hz_[next_to_compute_];
    const double b = b_targets_s_[next_to_compute_];
    const double available = std::min(reference_.t_end_s(), response_.t_end_s());
    if (!final && available < data_needed_until_s(f, b)) break;
    BodePoint p = options_.method == BodeMethod::paper ? compute_paper(f) : compute_same_instant(f, b);
    judge(p);
    computed_.push_back(std::move(p));
    ++next_to_compute_;
  }
  emit_ready(final);
}

namespace {
// First and second derivatives in w of the quadratic through three (w, R) points, at the middle.
void quadratic_derivatives(const double w[3], const std::complex<double> r[3],
                           std::complex<double>* d1, std::complex<double>* d2) {
  const double h0 = w[1] - w[0];
  const double h1 = w[2] - w[1];
  const std::complex<double> s0 = (r[1] - r[0]) / h0;
  const std::complex<double> s1 = (r[2] - r[1]) / h1;
  *d2 = 2.0 * (s1 - s0) / (h0 + h1);
  *d1 = (s0 * h1 + s1 * h0) / (h0 + h1);
}
}  // namespace

void BodeAnalyzer::emit_ready(bool final) {
  // Point i is emitted when point i+1 is known (or at the end), so that the envelope correction
  // can use central differences.
  while (next_to_emit_ < computed_.size() &&
         (next_to_emit_ + 1 < computed_.size() || final)) {
    BodePoint p = computed_[next_to_emit_];
    if (options_.method == BodeMethod::same_instant && p.valid) {
      // Neighbours: the nearest valid points below and above (one-sided at the ends).
      std::array<const BodePoint*, 3> n{nullptr, &computed_[next_to_emit_], nullptr};
      if (next_to_emit_ > 0 && computed_[next_to_emit_ - 1].valid)
        n[0] = &computed_[next_to_emit_ - 1];
      if (next_to_emit_ + 1 < computed_.size() && computed_[next_to_emit_ + 1].valid)
        n[2] = &computed_[next_to_emit_ + 1];
      if (!n[0] && next_to_emit_ + 2 < computed_.size() && n[2] && computed_[next_to_emit_ + 2].valid) {
        n = {n[1], n[2], &computed_[next_to_emit_ + 2]};
      } else if (!n[2] && next_to_emit_ >= 2 && n[0] && computed_[next_to_emit_ - 2].valid) {
        n = {&computed_[next_to_emit_ - 2], n[0], n[1]};
      }
      if (n[0] && n[2]) {
        const double w[3] = {kTwoPi * n[0]->f_hz, kTwoPi * n[1]->f_hz, kTwoPi * n[2]->f_hz};
        const std::complex<double> r[3] = {n[0]->raw_ratio, n[1]->raw_ratio, n[2]->raw_ratio};
        if (w[0] < w[1] && w[1] < w[2]) {
          std::complex<double> d1, d2;
          quadratic_derivatives(w, r, &d1, &d2);
          // Derivatives at the point itself (the stencil may be one-sided): Taylor from the middle.
          const double dw = kTwoPi * p.f_hz - w[1];
          const std::complex<double> dr_dw = d1 + d2 * dw;
          const std::complex<double> j(0.0, 1.0);
          const std::complex<double> dh_ds = -j * dr_dw;  // d/ds = -j d/dw on s = j w
          const std::complex<double> d2h_ds2 = -d2;
          const std::complex<double> dD_db = j * kTwoPi * p.sweep_rate_hz_per_s;
          p.ratio = p.raw_ratio - p.envelope_rate_per_s * dh_ds - 0.5 * dD_db * d2h_ds2;
          p.mag_db = 20.0 * std::log10(std::abs(p.ratio));
          p.phase_deg = std::arg(p.ratio) * 180.0 / std::numbers::pi;
        }
      }
    }
    ready_.push_back(std::move(p));
    ++next_to_emit_;
  }
}

BodeAnalyzer::Reading BodeAnalyzer::read(const UniformView& v, double f_hz, double b_s,
                                         double sigma_t_s, bool derivative) const {
  // One pass gives the coefficient at f and two probes of the same instant at frequencies where
  // the swept signal has no weight (f +- 6 sigma_f): what the wavelet picks up there is the noise
  // in its band. Probes that would not fit below Nyquist or above 0.25 f are left out.
  const double sigma_f = 1.0 / (kTwoPi * sigma_t_s);
  const double nyquist = 0.5 / v.dt_s;
  std::array<double, 3> f{f_hz, 0.0, 0.0};
  std::size_t n = 1;
  for (double sign : {1.0, -1.0}) {
    const double f_probe = f_hz + sign * kNoiseOffsetSigmas * sigma_f;
    if (f_probe < 0.25 * f_hz || f_probe + options_.nyquist_sigmas * sigma_f > nyquist) continue;
    f[n++] = f_probe;
  }
  std::array<MorletCoefficient, 3> c;
  morlet_coefficients(v, std::span<const double>(f.data(), n), b_s, sigma_t_s, c);
  Reading r;
  r.c = c[0];
  double sum_sq = 0.0;
  for (std::size_t i = 1; i < n; ++i) {
    // For a rate made from an angle, the noise of dW/db at f is |W_noise| * 2*pi*f.
    const double level = std::abs(c[i].w) * (derivative ? kTwoPi * f_hz : 1.0);
    sum_sq += level * level;
  }
  r.noise = n > 1 ? std::sqrt(sum_sq / static_cast<double>(n - 1)) : 0.0;
  return r;
}

void BodeAnalyzer::fill_quality(BodePoint& p, std::complex<double> ref_rate, double ref_noise,
                                std::complex<double> resp, double resp_noise) {
  const double rel_ref = std::abs(ref_rate) > 0.0 ? ref_noise / std::abs(ref_rate) : 1.0;
  const double rel_resp = std::abs(resp) > 0.0 ? resp_noise / std::abs(resp) : 1.0;
  const double rel = std::hypot(rel_ref, rel_resp);
  p.snr_db = rel > 0.0 ? std::min(200.0, -20.0 * std::log10(rel)) : 200.0;
  // Complex noise of relative size rel: each quadrature carries rel/sqrt(2).
  p.mag_sigma_db = 20.0 / std::numbers::ln10 * rel / std::numbers::sqrt2;
  p.phase_sigma_deg = 180.0 / std::numbers::pi * rel / std::numbers::sqrt2;
}

BodePoint BodeAnalyzer::compute_same_instant(double f_hz, double b_s) const {
  const UniformView ref = reference_.view();
  const UniformView resp = response_.view();
  const bool angle = options_.reference == ReferenceQuantity::angle;
  // The sweep rate is taken once, at the scheduled instant, from a fixed window of knots, so the
  // result does not depend on how the data was cut into blocks.
  const double rate = tracker_.frequency_rate_hz_per_s(b_s, rate_window_s(f_hz));
  const double sigma = sigma_for(f_hz, rate);
  // Newton steps on the reference's instantaneous frequency, with a quarter-length window (the
  // instant only has to be close: the point is given the frequency measured there at the end).
  const double sigma_newton = std::max(0.25 * sigma, morlet_sigma_t_s(kPaperW0, f_hz));
  double f_read = f_hz;
  for (int iteration = 0; iteration < 4 && rate > 0.0; ++iteration) {
    const MorletCoefficient c = morlet_coefficient(ref, f_hz, b_s, sigma_newton);
    if (std::abs(c.w) == 0.0) break;
    const double f_inst = std::imag(c.dw_db / c.w) / kTwoPi;
    if (!(f_inst > 0.0)) break;
    f_read = f_inst;
    if (std::abs(f_inst - f_hz) < 1e-4 * f_hz) break;
    const double limit = 2.0 * sigma + 2.0 * kPassageMargin * f_hz / rate;
    const double step = std::clamp((f_hz - f_inst) / rate, -limit, limit);
    b_s = std::clamp(b_s + step, ref.t0_s, ref.t_end_s());
    f_read = f_hz;
  }
  // Read both channels at the same instant and scale.
  const Reading r_ref = read(ref, f_read, b_s, sigma, angle);
  const Reading r_resp = read(resp, f_read, b_s, sigma, false);
  const std::complex<double> ref_rate = angle ? r_ref.c.dw_db : r_ref.c.w;

  BodePoint p;
  p.t_s = p.t_response_s = b_s;
  p.w0 = morlet_w0(sigma, f_read);
  // The point's frequency: the instantaneous frequency of the reference RATE coefficient (for an
  // angle that is d2W/db2 over dW/db: the angle's own phase runs slightly differently while its
  // amplitude changes with frequency).
  {
    const std::complex<double> c0 = angle ? r_ref.c.dw_db : r_ref.c.w;
    const std::complex<double> c1 = angle ? r_ref.c.d2w_db2 : r_ref.c.dw_db;
    p.f_hz = std::abs(c0) > 0.0 ? std::imag(c1 / c0) / kTwoPi : f_read;
  }
  p.coverage = std::min(r_ref.c.coverage, r_resp.c.coverage);
  p.sweep_rate_hz_per_s = rate;
  if (std::abs(ref_rate) > 0.0) {
    p.ratio = p.raw_ratio = r_resp.c.w / ref_rate;
    p.mag_db = 20.0 * std::log10(std::abs(p.ratio));
    p.phase_deg = std::arg(p.ratio) * 180.0 / std::numbers::pi;
    // Envelope slope of the reference-rate coefficient: Re(d ln W / db).
    const std::complex<double> d_ref_rate = angle ? r_ref.c.d2w_db2 : r_ref.c.dw_db;
    p.envelope_rate_per_s = std::real(d_ref_rate / ref_rate);
  }
  fill_quality(p, ref_rate, r_ref.noise, r_resp.c.w, r_resp.noise);
  return p;
}

BodePoint BodeAnalyzer::compute_paper(double f_hz) const {
  const UniformView ref = reference_.view();
  const UniformView resp = response_.view();
  const bool angle = options_.reference == ReferenceQuantity::angle;
  const double w0 = options_.w0 > 0.0 ? options_.w0 : kPaperW0;
  const double sigma = morlet_sigma_t_s(w0, f_hz);
  const double t_lo = std::max(tracker_.time_at_frequency_s(f_hz * (1.0 - 3.0 / w0)), ref.t0_s);
  const double t_hi = std::min(tracker_.time_at_frequency_s(f_hz * (1.0 + 3.0 / w0)),
                               std::min(ref.t_end_s(), resp.t_end_s()));

  // The ridge of one channel at this scale: argmax over b of |W|, grid then golden section.
  auto ridge = [&](const UniformView& v, bool derivative) {
    auto value = [&](double b) {
      const MorletCoefficient c = morlet_coefficient(v, f_hz, b, sigma);
      return std::abs(derivative ? c.dw_db : c.w);
    };
    constexpr int kGrid = 48;
    double best_b = t_lo;
    double best = -1.0;
    const double step = (t_hi - t_lo) / kGrid;
    for (int i = 0; i <= kGrid; ++i) {
      const double b = t_lo + step * i;
      const double m = value(b);
      if (m > best) {
        best = m;
        best_b = b;
      }
    }
    double lo = std::max(t_lo, best_b - step);
    double hi = std::min(t_hi, best_b + step);
    const double golden = (std::sqrt(5.0) - 1.0) / 2.0;
    double x1 = hi - golden * (hi - lo);
    double x2 = lo + golden * (hi - lo);
    double v1 = value(x1);
    double v2 = value(x2);
    for (int i = 0; i < 40 && hi - lo > 1e-6; ++i) {
      if (v1 > v2) {
        hi = x2;
        x2 = x1;
        v2 = v1;
        x1 = hi - golden * (hi - lo);
        v1 = value(x1);
      } else {
        lo = x1;
        x1 = x2;
        v1 = v2;
        x2 = lo + golden * (hi - lo);
        v2 = value(x2);
      }
    }
    return 0.5 * (lo + hi);
  };

  BodePoint p;
  p.f_hz = f_hz;
  p.w0 = w0;
  if (!(t_hi > t_lo)) {
    p.reason = "scale outside the recorded sweep";
    return p;
  }
  const double b_ref = ridge(ref, angle);
  const double b_resp = ridge(resp, false);
  const Reading r_ref = read(ref, f_hz, b_ref, sigma, angle);
  const Reading r_resp = read(resp, f_hz, b_resp, sigma, false);
  const std::complex<double> ref_rate = angle ? r_ref.c.dw_db : r_ref.c.w;
  p.t_s = b_ref;
  p.t_response_s = b_resp;
  p.coverage = std::min(r_ref.c.coverage, r_resp.c.coverage);
  if (std::abs(ref_rate) > 0.0) {
    p.mag_db = 20.0 * std::log10(std::abs(r_resp.c.w) / std::abs(ref_rate));
    const double phase_rad =
        std::arg(r_resp.c.w) - std::arg(ref_rate) - kTwoPi * f_hz * (b_resp - b_ref);
    p.phase_deg = wrap_deg(phase_rad * 180.0 / std::numbers::pi);
    p.ratio = p.raw_ratio =
        std::polar(std::pow(10.0, p.mag_db / 20.0), p.phase_deg * std::numbers::pi / 180.0);
  }
  fill_quality(p, ref_rate, r_ref.noise, r_resp.c.w, r_resp.noise);
  return p;
}

void BodeAnalyzer::judge(BodePoint& p) const {
  if (!p.reason.empty()) return;
  const double sigma_f = p.f_hz / p.w0;
  const double nyquist = std::min(nyquist_hz(reference_.grid), nyquist_hz(response_.grid));
  if (p.ratio == std::complex<double>(0.0, 0.0))
    p.reason = "no reference signal at this frequency";
  else if (p.coverage < (options_.reference == ReferenceQuantity::angle
                              ? options_.min_coverage_angle
                              : options_.min_coverage))
    p.reason = "window cut by the start or end of the record";
  else if (options_.method == BodeMethod::same_instant &&
           p.f_hz + options_.nyquist_sigmas * sigma_f > nyquist)
    p.reason = "too close to Nyquist for the window";
  else if (p.f_hz >= nyquist)  // the paper method is judged as the paper used it
    p.reason = "at or above Nyquist";
  else if (p.snr_db < options_.min_snr_db)
    p.reason = "signal-to-noise ratio below the limit";
  p.valid = p.reason.empty();
}

void BodeAnalyzer::trim() {
  // Keep what a pending or future point can still need.
  double keep_from = std::numeric_limits<double>::infinity();
  for (std::size_t i = next_to_compute_; i < next_to_schedule_; ++i) {
    const double f = f_targets_hz_[i];
    double lo = b_targets_s_[i] - kMorletSupportSigmas * sigma_for(f, 0.0) - 5.0;
    if (options_.method == BodeMethod::paper)
      lo = tracker_.time_at_frequency_s(f * (1.0 - 3.0 / kPaperW0)) -
           kMorletSupportSigmas * sigma_for(f, 0.0);
    keep_from = std::min(keep_from, lo);
  }
  if (next_to_schedule_ < f_targets_hz_.size()) {
    const double f = f_targets_hz_[next_to_schedule_];
    const double rate = tracker_.frequency_rate_hz_per_s(tracker_.t_now_s(), rate_window_s(f));
    if (!(rate > 0.0)) return;  // dwelling or not yet known: keep everything
    double lo = tracker_.t_now_s() - kMorletSupportSigmas * sigma_for(f, 0.0) -
                (2.0 * kPassageMargin * f / rate) - 12.0 / f - 5.0;
    if (options_.method == BodeMethod::paper)
      lo = std::min(lo, tracker_.time_at_frequency_s(f * (1.0 - 3.0 / kPaperW0)) -
                            kMorletSupportSigmas * sigma_for(f, 0.0));
    keep_from = std::min(keep_from, lo);
  }
  if (!std::isfinite(keep_from)) return;
  reference_.trim_before(keep_from);
  response_.trim_before(keep_from);
}

void BodeAnalyzer::push_reference(std::span<const double> values) {
  reference_.values.insert(reference_.values.end(), values.begin(), values.end());
  reference_.pushed += values.size();
  tracker_.push(values);
  peak_buffered_ = std::max(peak_buffered_, reference_.values.size() + response_.values.size());
  compute_ready(false);
  trim();
}

void BodeAnalyzer::push_response(std::span<const double> values) {
  response_.values.insert(response_.values.end(), values.begin(), values.end());
  response_.pushed += values.size();
  peak_buffered_ = std::max(peak_buffered_, reference_.values.size() + response_.values.size());
  compute_ready(false);
  trim();
}

void BodeAnalyzer::finish() {
  finished_ = true;
  compute_ready(true);
}

std::vector<BodePoint> BodeAnalyzer::take_new_points() {
  std::vector<BodePoint> out;
  out.swap(ready_);
  return out;
}

std::vector<BodePoint> analyze_streams(const BodeOptions& options, StreamGrid reference,
                                       std::span<const double> reference_values,
                                       StreamGrid response,
                                       std::span<const double> response_values,
                                       std::size_t block_samples) {
  BodeAnalyzer analyzer(options, reference, response);
  std::vector<BodePoint> points;
  // Feed both streams in time order, one block of the reference at a time, as a live run would.
  std::size_t ref_done = 0;
  std::size_t resp_done = 0;
  while (ref_done < reference_values.size() || resp_done < response_values.size()) {
    const std::size_t ref_n = std::min(block_samples, reference_values.size() - ref_done);
    analyzer.push_reference(reference_values.subspan(ref_done, ref_n));
    ref_done += ref_n;
    const double t_until = ref_done < reference_values.size()
                               ? reference.t0_s + reference.dt_s * static_cast<double>(ref_done)
                               : std::numeric_limits<double>::infinity();
    std::size_t resp_n = 0;
    while (resp_done + resp_n < response_values.size() &&
           response.t0_s + response.dt_s * static_cast<double>(resp_done + resp_n) < t_until)
      ++resp_n;
    analyzer.push_response(response_values.subspan(resp_done, resp_n));
    resp_done += resp_n;
    auto fresh = analyzer.take_new_points();
    points.insert(points.end(), fresh.begin(), fresh.end());
  }
  analyzer.finish();
  auto fresh = analyzer.take_new_points();
  points.insert(points.end(), fresh.begin(), fresh.end());
  return points;
}

}  // namespace sweepbench::dsp
