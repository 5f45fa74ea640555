#include "dsp/bode_analyzer.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <tuple>

namespace sweepbench::dsp {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;
constexpr double kPaperW0 = 5.0;
constexpr double kPassageMargin = 0.02;  // schedule a point once the sweep is 2 % above it
constexpr double kNoiseOffsetSigmas = 6.0;
constexpr double kDb = 20.0 / std::numbers::ln10;  // relative amplitude -> dB
constexpr double kDeg = 180.0 / std::numbers::pi;

// Window of tracker knots for the local sweep rate at f, and how long after it knots appear.
double rate_window_s(double f_hz) { return std::max(0.5, 8.0 / f_hz); }
double knot_lag_s(double f_hz) { return 6.0 / f_hz; }

double nyquist_hz(const StreamGrid& g) { return 0.5 / g.dt_s; }

// Checked before any member that depends on the options is built.
BodeOptions validated(const BodeOptions& o, const StreamGrid& reference, const StreamGrid& response) {
  if (!(o.f_min_hz > 0.0)) throw std::invalid_argument("analysis: f_min_hz must be > 0");
  if (!(o.f_max_hz > o.f_min_hz))
    throw std::invalid_argument("analysis: f_max_hz must be above f_min_hz");
  if (o.n_points < 2) throw std::invalid_argument("analysis: points must be >= 2");
  if (o.w0 < 0.0 || (o.w0 > 0.0 && o.w0 < 3.0))
    throw std::invalid_argument("analysis: w0 must be >= 3 (or 0 for the method's default)");
  if (!(o.w0_min >= 3.0) || !(o.w0_max >= o.w0_min))
    throw std::invalid_argument("analysis: need 3 <= w0_min <= w0_max");
  if (!(reference.dt_s > 0.0) || !(response.dt_s > 0.0))
    throw std::invalid_argument("analysis: sample periods must be > 0");
  return o;
}

// Pyramid levels for a stream: down to a rate of about 8 * f_min (a window at f_min needs no
// less), at most 12.
std::size_t pyramid_levels(const StreamGrid& grid, double f_min_hz) {
  std::size_t levels = 1;
  double rate = 1.0 / grid.dt_s;
  while (levels < 12 && rate / 2.0 >= 8.0 * f_min_hz) {
    rate /= 2.0;
    ++levels;
  }
  return levels;
}

// A read at f with window sigma uses a level whose rate is at least this: the signal, its noise
// probes (f + 6 sigma_f) and their images stay far from the level's Nyquist, and the averaging
// gain's slope across the window's frequencies stays below 1e-4 per Hz.
double minimum_read_rate_hz(double f_hz, double sigma_t_s) {
  const double sigma_f = 1.0 / (kTwoPi * sigma_t_s);
  return 16.0 * (f_hz + 8.0 * sigma_f);
}

using Complex = std::complex<double>;
using ReferenceInputs = std::array<Complex, 4>;
using ResponseInputs = std::array<Complex, 3>;

// The same-instant ratio from x, the reference-rate coefficient and its first three
// b-derivatives, and y, the response's and its first two; with the envelope correction unless
// `correct` is false. D = x'/x and its derivatives; R = y/x and its derivatives. envelope_rate
// gets Re D.
Complex corrected_ratio(const ReferenceInputs& x, const ResponseInputs& y, bool correct,
                        double* envelope_rate) {
  const Complex q1 = x[1] / x[0], q2 = x[2] / x[0], q3 = x[3] / x[0];
  const Complex d = q1;
  const Complex d1 = q2 - d * d;
  const Complex d2 = q3 - q2 * d - 2.0 * d * d1;
  const Complex r = y[0] / x[0];
  const Complex r1 = y[1] / x[0] - r * d;
  const Complex r2 = y[2] / x[0] - 2.0 * r1 * d - r * q2;
  if (envelope_rate) *envelope_rate = std::real(d);
  // Along the sweep R(b) = H(D) + D'/2 H''(D), so to leading order R' = H_s D' and
  // R'' = H_ss D'^2 + H_s D'' (the D'' term matters: H_s ~ tau H dwarfs H_ss ~ tau^2 H). While
  // the sweep dwells D' vanishes, and so does the correction.
  if (!correct || !(std::abs(d1) > 1e-9 * std::norm(d))) return r;
  const Complex h_s = r1 / d1;
  const Complex h_ss = (r2 - h_s * d2) / (d1 * d1);
  return r - std::real(d) * h_s - 0.5 * d1 * h_ss;
}

// The noise's coefficient at f, n(b) = exp(j 2 pi f b) m(b), has a slow baseband m: for white
// noise a stationary process with E[m(b) conj(m(b - tau))] = P g(tau), g = exp(-tau^2 /
// (4 sigma^2)), so E[m^(j) conj(m^(l))] = P (-1)^l g^(j+l)(0), and
// g^(2q)(0) = (2q)! / q! (-1 / (4 sigma^2))^q (odd orders vanish). n^(k) = sum_j C(k, j)
// (j 2 pi f)^(k-j) m^(j). Working on m keeps the carrier's (2 pi f)^k out of the sums (they
// would cancel to 1e-7 and leave rounding).
constexpr int kMaxBasebandOrders = 5;
using BasebandCovariance = std::array<std::array<double, kMaxBasebandOrders>, kMaxBasebandOrders>;

BasebandCovariance baseband_covariance(double sigma_t_s) {
  BasebandCovariance c{};
  const double q = -1.0 / (4.0 * sigma_t_s * sigma_t_s);
  for (int j = 0; j < kMaxBasebandOrders; ++j) {
    for (int l = 0; l < kMaxBasebandOrders; ++l) {
      const int n = j + l;
      if (n % 2 != 0) continue;
      double value = 1.0;  // n! / (n/2)! q^(n/2)
      for (int k = n / 2 + 1; k <= n; ++k) value *= k;
      value *= std::pow(q, n / 2);
      c[static_cast<std::size_t>(j)][static_cast<std::size_t>(l)] = (l % 2 == 0 ? 1.0 : -1.0) * value;
    }
  }
  return c;
}

// Variance of Re(dF / scale) and Im(dF / scale) per unit noise power P, where dF is the response
// of F (of `inputs`: one channel's coefficient derivatives of orders n_first .. n_first + N - 1)
// to that channel's noise. Along each baseband derivative m^(j) the inputs move by
// v_j[i] = C(k, j) (j 2 pi f)^(k - j), k = n_first + i; dF = sum_j a_j m^(j) + b_j conj(m^(j))
// (Wirtinger derivatives along v_j, numerically), and for circular noise
// E|dF|^2 = a^T G conj(a) + b^T G conj(b), E[dF^2] = 2 a^T G b, G the baseband covariance.
template <std::size_t N, typename Function>
std::pair<double, double> relative_variance(const std::array<Complex, N>& inputs, int n_first,
                                            double f_hz, double sigma_t_s,
                                            const BasebandCovariance& g, Complex scale,
                                            Function function) {
  const int orders = n_first + static_cast<int>(N);
  const Complex jw(0.0, kTwoPi * f_hz);
  std::array<Complex, kMaxBasebandOrders> a{}, b{};
  for (int j = 0; j < orders; ++j) {
    std::array<Complex, N> v{};
    for (std::size_t i = 0; i < N; ++i) {
      const int k = n_first + static_cast<int>(i);
      if (k < j) continue;
      double binomial = 1.0;
      for (int t = 1; t <= j; ++t) binomial = binomial * (k - j + t) / t;
      v[i] = binomial * std::pow(jw, k - j);
    }
    // A step of 1e-6 of the coefficient's own size in m^(j) ~ m / sigma^j.
    const double h = 1e-6 * std::abs(inputs[0]) / std::pow(std::abs(jw), n_first) /
                     std::pow(sigma_t_s, j);
    if (!(h > 0.0)) continue;
    auto at = [&](Complex step) {
      std::array<Complex, N> moved = inputs;
      for (std::size_t i = 0; i < N; ++i) moved[i] += step * v[i];
      return function(moved);
    };
    const Complex d_re = (at(h) - at(-h)) / (2.0 * h);
    const Complex d_im = (at(Complex(0.0, h)) - at(Complex(0.0, -h))) / (2.0 * h);
    a[static_cast<std::size_t>(j)] = 0.5 * (d_re - Complex(0.0, 1.0) * d_im);
    b[static_cast<std::size_t>(j)] = 0.5 * (d_re + Complex(0.0, 1.0) * d_im);
  }
  Complex abs_sq = 0.0, square = 0.0;
  for (std::size_t j = 0; j < static_cast<std::size_t>(orders); ++j) {
    for (std::size_t l = 0; l < static_cast<std::size_t>(orders); ++l) {
      abs_sq += g[j][l] * (a[j] * std::conj(a[l]) + b[j] * std::conj(b[l]));
      square += 2.0 * g[j][l] * a[j] * b[l];
    }
  }
  const double u_abs_sq = std::real(abs_sq) / std::norm(scale);
  const double u_square = std::real(square / (scale * scale));
  return {std::max(0.0, 0.5 * (u_abs_sq + u_square)), std::max(0.0, 0.5 * (u_abs_sq - u_square))};
}

}  // namespace

std::pair<double, double> VariancePerDensity::at(double reference_density,
                                                 double response_density) const {
  return {mag_per_reference * reference_density + mag_per_response * response_density,
          phase_per_reference * reference_density + phase_per_response * response_density};
}

std::pair<double, double> PointNoise::sigmas(double reference_density,
                                             double response_density) const {
  const auto [mag_var, phase_var] = ratio.at(reference_density, response_density);
  return {std::sqrt(std::max(0.0, mag_var)), std::sqrt(std::max(0.0, phase_var))};
}

BodeAnalyzer::BodeAnalyzer(const BodeOptions& options, StreamGrid reference, StreamGrid response)
    : options_(validated(options, reference, response)),
      reference_(reference, pyramid_levels(reference, std::max(options.f_min_hz, 1e-3))),
      response_(response, pyramid_levels(response, std::max(options.f_min_hz, 1e-3))),
      tracker_(options.f_min_hz, reference.t0_s, reference.dt_s) {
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
  double b = 0.0;
  if (!passage_s(f_targets_hz_[next_to_schedule_], &b)) return false;
  b_targets_s_[next_to_schedule_++] = b;
  return true;
}

bool BodeAnalyzer::passage_s(double f, double* b_s) const {
  double margin = kPassageMargin;
  if (options_.method == BodeMethod::paper) {
    const double w0 = options_.w0 > 0.0 ? options_.w0 : kPaperW0;
    margin = 3.0 / w0 + kPassageMargin;
  }
  if (tracker_.passage_time_s(f, margin, b_s)) return true;
  if (!finished_) return false;
  // At the end of the data: the top of the sweep may never rise a margin above f.
  if (tracker_.knots().empty() || tracker_.f_highest_hz() < f * (1.0 - kPassageMargin))
    return false;
  *b_s = tracker_.time_at_frequency_s(f);
  return true;
}

void BodeAnalyzer::revisit_computed() {
  tracker_drops_seen_ = tracker_.drops();
  std::size_t stale = next_to_compute_;
  for (std::size_t i = 0; i < next_to_compute_; ++i) {
    double b = 0.0;
    const double was = b_targets_s_[i];
    if (!passage_s(f_targets_hz_[i], &b) || std::abs(b - was) > 1e-9 * std::max(1.0, std::abs(was))) {
      stale = i;
      break;
    }
  }
  if (stale == next_to_compute_) return;
  // Points [stale, next_to_compute_) go; those not yet taken are simply dropped.
  const std::size_t first_ready = next_to_compute_ - ready_.size();
  ready_.resize(stale > first_ready ? stale - first_ready : 0);
  next_to_compute_ = next_to_schedule_ = stale;
}

void BodeAnalyzer::compute_ready(bool final) {
  if (tracker_.drops() != tracker_drops_seen_) revisit_computed();
  while (schedule_next()) {
  }
  while (next_to_compute_ < next_to_schedule_) {
    const double f = f_targets_hz_[next_to_compute_];
    // The tracker may since have dropped the knots that scheduled this point (noise before the
    // motion started): take the passage again, and if it has not happened, schedule it again.
    if (!passage_s(f, &b_targets_s_[next_to_compute_])) {
      next_to_schedule_ = next_to_compute_;
      break;
    }
    const double b = b_targets_s_[next_to_compute_];
    const double available = std::min(reference_.t_end_s(), response_.t_end_s());
    if (!final && available < data_needed_until_s(f, b)) break;
    BodePoint p = options_.method == BodeMethod::paper ? compute_paper(f) : compute_same_instant(f, b);
    judge(p, f);
    ready_.push_back(std::move(p));
    ++next_to_compute_;
  }
}

BodeAnalyzer::Reading BodeAnalyzer::read(const MultirateStream& stream, double f_hz, double b_s,
                                         double sigma_t_s, bool derivative,
                                         double spread_hz) const {
  // The pair averages are weak anti-alias filters: broadband events (the abrupt start or end of a
  // record) alias into a coarse level. Windows that reach an end of the record (the start, or
  // the end once the data is complete; live, the data simply has not arrived yet) read level 0.
  const double reach_s = (kMorletSupportSigmas + 0.5) * sigma_t_s;
  const bool near_end = b_s - reach_s < stream.grid().t0_s ||
                        (finished_ && b_s + reach_s > stream.t_end_s());
  const std::size_t level =
      near_end ? 0 : stream.level_for_rate(minimum_read_rate_hz(f_hz, sigma_t_s));
  const UniformView v = stream.view(level);
  // One pass gives the coefficient at f and two probes of the same instant at frequencies where
  // the swept signal has no weight (6 ridge widths away: the window's own sigma_f, widened by the
  // sweep across the window): what the wavelet picks up there is the noise in its band. Probes
  // that would not fit below Nyquist or above 0.25 f are left out.
  const double sigma_f = 1.0 / (kTwoPi * sigma_t_s);
  const double nyquist = 0.5 / v.dt_s;
  std::array<double, 3> f{f_hz, 0.0, 0.0};
  std::size_t n = 1;
  for (double sign : {1.0, -1.0}) {
    const double f_probe = f_hz + sign * kNoiseOffsetSigmas * std::max(sigma_f, spread_hz);
    if (f_probe < 0.25 * f_hz || f_probe + options_.nyquist_sigmas * sigma_f > nyquist) continue;
    f[n++] = f_probe;
  }
  std::array<MorletCoefficient, 3> c;
  morlet_coefficients(v, std::span<const double>(f.data(), n), b_s, sigma_t_s, c);
  Reading r;
  r.c = c[0];
  if (level > 0 && std::abs(c[0].w) > 0.0) {
    // W_l = G(D) W with G(D) = prod cosh(d_i D), D = W'/W; with L = (ln G)' (from the measured
    // dD/db; (ln G)'' neglected), 1/G has derivatives (-L)^k / G, and by Leibniz
    // W^(n) = sum_k C(n, k) W_l^(k) (-L)^(n-k) / G.
    const std::complex<double> d_log = c[0].dw_db / c[0].w;
    const std::complex<double> d_log_rate = c[0].d2w_db2 / c[0].w - d_log * d_log;
    const std::complex<double> g = stream.gain(level, d_log);
    const std::complex<double> m = -stream.log_gain_rate(level, d_log, d_log_rate);
    const std::array<std::complex<double>, 5> wl{c[0].w, c[0].dw_db, c[0].d2w_db2, c[0].d3w_db3,
                                                 c[0].d4w_db4};
    std::array<std::complex<double>, 5> wt{};
    constexpr int kBinomial[5][5] = {{1}, {1, 1}, {1, 2, 1}, {1, 3, 3, 1}, {1, 4, 6, 4, 1}};
    for (int order = 0; order < 5; ++order) {
      std::complex<double> sum = 0.0, power = 1.0;
      for (int k = order; k >= 0; --k) {  // power = m^(order - k)
        sum += static_cast<double>(kBinomial[order][k]) * wl[k] * power;
        power *= m;
      }
      wt[order] = sum / g;
    }
    r.c.w = wt[0];
    r.c.dw_db = wt[1];
    r.c.d2w_db2 = wt[2];
    r.c.d3w_db3 = wt[3];
    r.c.d4w_db4 = wt[4];
  }
  double power = 0.0;  // mean |W_noise|^2 of the stream itself
  for (std::size_t i = 1; i < n; ++i) power += std::norm(c[i].w / stream.gain(level, f[i]));
  r.probes = static_cast<int>(n - 1);
  if (r.probes > 0) power /= r.probes;
  // For a rate made from an angle, the noise of dW/db at f is |W_noise| * 2*pi*f.
  r.noise = std::sqrt(power) * (derivative ? kTwoPi * f_hz : 1.0);
  // White noise of two-sided density S gives E|W|^2 = 2 S / (sigma sqrt(pi)) (amplitude-
  // preserving normalisation, morlet.h).
  r.psd = power * sigma_t_s * std::sqrt(std::numbers::pi) / 2.0;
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
  const UniformView ref = reference_.view(0);
  const bool angle = options_.reference == ReferenceQuantity::angle;
  // The sweep rate is taken once, at the scheduled instant, from a fixed window of knots, so the
  // result does not depend on how the data was cut into blocks.
  const double rate = tracker_.frequency_rate_hz_per_s(b_s, rate_window_s(f_hz));
  double sigma = sigma_for(f_hz, rate);
  // Near the start of the record the window shrinks to fit (down to w0_min; a forced w0 is kept):
  // at the end of a pre-roll dwell the sweep rate is near zero and the chirp-matched window
  // would reach tens of seconds back, past the start.
  if (options_.w0 <= 0.0) {
    const double room_s = b_s - std::max(reference_.grid().t0_s, response_.grid().t0_s);
    sigma = std::min(sigma, std::max(room_s / kMorletSupportSigmas,
                                     morlet_sigma_t_s(options_.w0_min, f_hz)));
  }
  // Newton steps on the reference's instantaneous frequency, with a quarter-length window (the
  // instant only has to be close: the point is given the frequency measured there at the end).
  const double sigma_newton = std::max(0.25 * sigma, morlet_sigma_t_s(kPaperW0, f_hz));
  const bool near_start =
      b_s - (kMorletSupportSigmas + 0.5) * sigma_newton < reference_.grid().t0_s;
  const UniformView ref_newton = reference_.view(
      near_start ? 0 : reference_.level_for_rate(minimum_read_rate_hz(f_hz, sigma_newton)));
  double f_read = f_hz;
  for (int iteration = 0; iteration < 4 && rate > 0.0; ++iteration) {
    const MorletCoefficient c =
        morlet_coefficient(ref_newton, f_hz, b_s, sigma_newton, kMorletSupportSigmas, 1);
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
  // The swept signal's ridge in this window: sigma_f, and the sweep across sigma_t.
  const double spread_hz = std::hypot(1.0 / (kTwoPi * sigma), rate * sigma);
  const Reading r_ref = read(reference_, f_read, b_s, sigma, angle, spread_hz);
  const Reading r_resp = read(response_, f_read, b_s, sigma, false, spread_hz);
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
    p.raw_ratio = r_resp.c.w / ref_rate;
    const MorletCoefficient& c = r_ref.c;
    const std::array<std::complex<double>, 4> x =
        angle ? std::array<std::complex<double>, 4>{c.dw_db, c.d2w_db2, c.d3w_db3, c.d4w_db4}
              : std::array<std::complex<double>, 4>{c.w, c.dw_db, c.d2w_db2, c.d3w_db3};
    const ResponseInputs y{r_resp.c.w, r_resp.c.dw_db, r_resp.c.d2w_db2};
    p.ratio = corrected_ratio(x, y, options_.envelope_correction, &p.envelope_rate_per_s);
    fill_quality(p, ref_rate, r_ref.noise, r_resp.c.w, r_resp.noise);
    p.noise.reference_psd = r_ref.psd;
    p.noise.response_psd = r_resp.psd;
    p.noise.reference_probes = r_ref.probes;
    p.noise.response_probes = r_resp.probes;
    propagate_noise(p, x, y, sigma, angle ? 1 : 0);
    p.mag_db = 20.0 * std::log10(std::abs(p.ratio));
    p.phase_deg = std::arg(p.ratio) * 180.0 / std::numbers::pi;
    std::tie(p.mag_sigma_db, p.phase_sigma_deg) = p.noise.sigmas(r_ref.psd, r_resp.psd);
    return p;
  }
  fill_quality(p, ref_rate, r_ref.noise, r_resp.c.w, r_resp.noise);
  return p;
}

void BodeAnalyzer::propagate_noise(BodePoint& p, const ReferenceInputs& x, const ResponseInputs& y,
                                   double sigma_t_s, int reference_order) const {
  // Variances of the point's ratio (with its envelope correction, whose derivatives carry noise
  // of their own) per unit of each channel's noise power E|n|^2, then per unit of its density
  // (E|n|^2 = 2 S / (sigma sqrt(pi))). The reference's inputs are its coefficient's derivatives
  // from `reference_order` (1 for an angle: its rate is dW/db), the response's from 0.
  const double f = p.f_hz > 0.0 ? p.f_hz : 1.0;
  const BasebandCovariance g = baseband_covariance(sigma_t_s);
  const double per_psd = 2.0 / (sigma_t_s * std::sqrt(std::numbers::pi));
  // One function of the inputs, and what its noise is relative to `scale`.
  auto variances = [&](auto function, Complex scale) {
    const auto [ref_re, ref_im] = relative_variance(
        x, reference_order, f, sigma_t_s, g, scale,
        [&](const ReferenceInputs& xi) { return function(xi, y); });
    const auto [resp_re, resp_im] = relative_variance(
        y, 0, f, sigma_t_s, g, scale, [&](const ResponseInputs& yi) { return function(x, yi); });
    return VariancePerDensity{ref_re * per_psd * kDb * kDb, ref_im * per_psd * kDeg * kDeg,
                              resp_re * per_psd * kDb * kDb, resp_im * per_psd * kDeg * kDeg};
  };
  const bool correct = options_.envelope_correction;
  auto ratio = [&](const ReferenceInputs& xi, const ResponseInputs& yi) {
    return corrected_ratio(xi, yi, correct, nullptr);
  };
  auto raw = [](const ReferenceInputs& xi, const ResponseInputs& yi) { return yi[0] / xi[0]; };
  p.noise.ratio = variances(ratio, p.ratio);
  if (!correct) return;
  p.noise.raw_ratio = variances(raw, p.raw_ratio);
  p.noise.correction = variances(
      [&](const ReferenceInputs& xi, const ResponseInputs& yi) {
        return ratio(xi, yi) / raw(xi, yi) - 1.0;
      },
      Complex(1.0, 0.0));
}

BodePoint BodeAnalyzer::compute_paper(double f_hz) const {
  // The paper's method is kept as the paper used it: on the streams as sampled (level 0).
  const UniformView ref = reference_.view(0);
  const UniformView resp = response_.view(0);
  const bool angle = options_.reference == ReferenceQuantity::angle;
  const double w0 = options_.w0 > 0.0 ? options_.w0 : kPaperW0;
  const double sigma = morlet_sigma_t_s(w0, f_hz);
  const double t_lo = std::max(tracker_.time_at_frequency_s(f_hz * (1.0 - 3.0 / w0)), ref.t0_s);
  const double t_hi = std::min(tracker_.time_at_frequency_s(f_hz * (1.0 + 3.0 / w0)),
                               std::min(ref.t_end_s(), resp.t_end_s()));

  // The ridge of one channel at this scale: argmax over b of |W|, grid then golden section.
  auto ridge = [&](const UniformView& v, bool derivative) {
    auto value = [&](double b) {
      const MorletCoefficient c =
          morlet_coefficient(v, f_hz, b, sigma, kMorletSupportSigmas, derivative ? 1 : 0);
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
  const double sigma_f = 1.0 / (kTwoPi * sigma);
  const Reading r_ref = read(reference_, f_hz, b_ref, sigma, angle, sigma_f);
  const Reading r_resp = read(response_, f_hz, b_resp, sigma, false, sigma_f);
  // Phase: both channels at the response's ridge instant (the sweep's own phase cancels there).
  const Reading r_ref_at_resp = read(reference_, f_hz, b_resp, sigma, angle, sigma_f);
  const std::complex<double> ref_rate = angle ? r_ref.c.dw_db : r_ref.c.w;
  const std::complex<double> ref_rate_at_resp = angle ? r_ref_at_resp.c.dw_db : r_ref_at_resp.c.w;
  p.t_s = b_ref;
  p.t_response_s = b_resp;
  p.coverage = std::min(r_ref.c.coverage, r_resp.c.coverage);
  if (std::abs(ref_rate) > 0.0 && std::abs(ref_rate_at_resp) > 0.0) {
    p.mag_db = 20.0 * std::log10(std::abs(r_resp.c.w) / std::abs(ref_rate));
    p.phase_deg = std::arg(r_resp.c.w / ref_rate_at_resp) * 180.0 / std::numbers::pi;
    p.ratio = p.raw_ratio =
        std::polar(std::pow(10.0, p.mag_db / 20.0), p.phase_deg * std::numbers::pi / 180.0);
  }
  fill_quality(p, ref_rate, r_ref.noise, r_resp.c.w, r_resp.noise);
  return p;
}

namespace {
// A window cut by the record's ends loses the same share of both channels when both streams
// start and end together (to this share of the window's weight), and no sample inside is
// missing: then the ratio of the two cut coefficients is still H.
constexpr double kCutAlike = 1e-3;
// Even so, at least this share of the window must be in the record.
constexpr double kMinCutCoverage = 0.5;

// The share of a window's weight (Gaussian sigma_s at b_s, +-kMorletSupportSigmas) that lies
// within [t0_s, t_end_s].
double share_within(double t0_s, double t_end_s, double b_s, double sigma_s) {
  const double reach_s = kMorletSupportSigmas * sigma_s;
  auto cdf = [&](double t_s) {
    const double u = std::clamp(t_s - b_s, -reach_s, reach_s) / (std::numbers::sqrt2 * sigma_s);
    return 0.5 * std::erf(u);
  };
  const double full = cdf(b_s + reach_s) - cdf(b_s - reach_s);
  return std::max(0.0, cdf(t_end_s) - cdf(t0_s)) / full;
}

// Cut alike, the two cut coefficients still have the ratio H but for what the response's memory
// carries across the cut: just inside the record the response still holds the channel's
// response to motion outside it, in all about |x_edge| * integral of s |h(s)| ds ~ |x_edge| *
// delay * |H| (x_edge: the reference at the edge; the next term, from its slope, is smaller by
// the phase the signal advances over the delay, 2 pi f delay, small where records start).
// Through the window that is
//     2 |x_edge| g(t_edge - b) delay / (sqrt(2 pi) sigma |W_ref|)
// of the coefficient, relative, in magnitude and phase alike. A record that starts or stops
// with the table at rest loses nothing (x_edge is noise); one cut mid-motion does. The delay is
// five times the point's phase delay: records start at the lowest frequencies, where a channel
// is delay-like, but its impulse response is spread (the paper's channel cut mid-motion at
// 1.5 Hz showed 2.3 times the bound with twice the phase delay:
// tests/accuracy/test_coverage_accuracy.cpp). A cut point is kept only while the bound is
// within these (the suite's accuracy bounds).
constexpr double kCutBoundDb = 0.01;
constexpr double kCutBoundDeg = 0.1;
constexpr double kCutDelayFactor = 5.0;

// |x| of the view's first (at_start) or last sample present.
double edge_level(const UniformView& v, bool at_start) {
  for (std::size_t i = 0; i < v.value.size(); ++i) {
    const double x = v.value[at_start ? i : v.value.size() - 1 - i];
    if (!std::isnan(x)) return std::abs(x);
  }
  return 0.0;
}

// The bound above (relative) for a window sigma_s at b_s in the reference's level-0 view, which
// must still hold the edges the window reaches (infinite if it does not).
double cut_error_bound(const UniformView& reference, double record_t0_s, bool record_complete,
                       double f_hz, double b_s, double sigma_s, std::complex<double> ratio) {
  const double delay_s = kCutDelayFactor * std::abs(std::arg(ratio)) / (kTwoPi * f_hz);
  const MorletCoefficient c =
      morlet_coefficient(reference, f_hz, b_s, sigma_s, kMorletSupportSigmas, 0);
  const double reach_s = kMorletSupportSigmas * sigma_s;
  double bound = 0.0;
  auto add_edge = [&](double t_edge_s, bool at_start) {
    const double u = (t_edge_s - b_s) / sigma_s;
    bound += 2.0 * edge_level(reference, at_start) * std::exp(-0.5 * u * u) * delay_s /
             (std::sqrt(kTwoPi) * sigma_s * std::abs(c.w));
  };
  if (b_s - reach_s < reference.t0_s) {
    if (reference.t0_s > record_t0_s + 0.5 * reference.dt_s)
      return std::numeric_limits<double>::infinity();  // the start is no longer buffered
    add_edge(reference.t0_s, true);
  }
  if (b_s + reach_s > reference.t_end_s()) {
    if (!record_complete) return std::numeric_limits<double>::infinity();
    add_edge(reference.t_end_s(), false);
  }
  return std::abs(c.w) > 0.0 ? bound : std::numeric_limits<double>::infinity();
}

// Whether a cut window is cut alike in both streams (see kCutAlike), for a window sigma_s at b_s.
bool cut_alike(const MultirateStream& reference, const MultirateStream& response, double b_s,
               double sigma_s, double coverage) {
  const double in_reference =
      share_within(reference.grid().t0_s, reference.t_end_s(), b_s, sigma_s);
  const double in_response = share_within(response.grid().t0_s, response.t_end_s(), b_s, sigma_s);
  return std::abs(in_reference - in_response) <= kCutAlike &&
         coverage >= std::min(in_reference, in_response) - kCutAlike &&
         coverage >= kMinCutCoverage;
}
}  // namespace

void BodeAnalyzer::judge(BodePoint& p, double f_target_hz) const {
  if (!p.reason.empty()) return;
  const double sigma_f = p.f_hz / p.w0;
  const double nyquist = std::min(nyquist_hz(reference_.grid()), nyquist_hz(response_.grid()));
  const bool angle = options_.reference == ReferenceQuantity::angle;
  const bool cut = p.coverage < (angle ? options_.min_coverage_angle : options_.min_coverage);
  // A window cut by the record's ends is kept where both channels are cut alike and the bound
  // of what the cut costs is within the accuracy bounds (above). An angle's rate coefficient
  // dW/db has a boundary term of its own where the window is cut (BodeOptions): only a rate
  // reference qualifies. The window was sized at the point's target frequency.
  bool kept_cut = false;
  if (cut && !angle && options_.method == BodeMethod::same_instant) {
    const double sigma_s = morlet_sigma_t_s(p.w0, f_target_hz);
    if (cut_alike(reference_, response_, p.t_s, sigma_s, p.coverage)) {
      const double bound = cut_error_bound(reference_.view(0), reference_.grid().t0_s, finished_,
                                           f_target_hz, p.t_s, sigma_s, p.ratio);
      kept_cut = kDb * bound <= kCutBoundDb && kDeg * bound <= kCutBoundDeg;
    }
  }
  if (p.ratio == std::complex<double>(0.0, 0.0))
    p.reason = "no reference signal at this frequency";
  else if (cut && !kept_cut)
    p.reason = "window cut by the start or end of the record";
  else if (options_.method == BodeMethod::same_instant &&
           p.f_hz + options_.nyquist_sigmas * sigma_f > nyquist)
    p.reason = "too close to Nyquist for the window";
  else if (p.f_hz >= nyquist)  // the paper method is judged as the paper used it
    p.reason = "at or above Nyquist";
  else if (p.snr_db < options_.min_snr_db && !kept_cut)
    p.reason = "signal-to-noise ratio below the limit";
  p.valid = p.reason.empty();
  // A cut window's noise probes see the record's abrupt start or end, a transient common to both
  // channels (so not in the ratio, but not noise either): its SNR only bounds the true one from
  // below and is not applied (the bound is). Marked, it adds nothing to the noise pool, and its
  // envelope correction stays the one the bound was judged on: it is not smoothed with its
  // neighbours' (dsp/envelope_smoothing.h), nor theirs with it (smoothed across cut windows it
  // was 0.04 dB off on a linear 30 s sweep without pre-roll).
  p.window_cut = p.valid && kept_cut;
}

void BodeAnalyzer::trim() {
  // Keep what a pending or future point can still need: its window (at the local sweep rate),
  // the Newton margin, and for the next unscheduled point the tracker's lag.
  auto window_start = [&](double f, double b) {
    const double rate = tracker_.frequency_rate_hz_per_s(b, rate_window_s(f));
    if (options_.method == BodeMethod::paper)
      return tracker_.time_at_frequency_s(f * (1.0 - 3.0 / kPaperW0)) -
             kMorletSupportSigmas * sigma_for(f, rate);
    const double newton_margin_s =
        rate > 0.0 ? std::min(5.0, 2.0 * kPassageMargin * f / rate) : 0.0;
    return b - kMorletSupportSigmas * sigma_for(f, rate) - newton_margin_s - 1.0;
  };
  double keep_from = std::numeric_limits<double>::infinity();
  for (std::size_t i = next_to_compute_; i < next_to_schedule_; ++i)
    keep_from = std::min(keep_from, window_start(f_targets_hz_[i], b_targets_s_[i]));
  if (next_to_schedule_ < f_targets_hz_.size()) {
    const double f = f_targets_hz_[next_to_schedule_];
    const double t_now = tracker_.t_now_s();
    // It will be scheduled at a passage no earlier than the tracker's lag behind now. While the
    // sweep dwells (or its rate is not known yet) the widest window bounds what it can need.
    const double b_earliest = t_now - knot_lag_s(f) - rate_window_s(f);
    if (tracker_.frequency_rate_hz_per_s(t_now, rate_window_s(f)) > 0.0)
      keep_from = std::min(keep_from, window_start(f, b_earliest));
    else
      keep_from = std::min(keep_from, b_earliest - kMorletSupportSigmas * sigma_for(f, 0.0) - 5.0);
  }
  if (!std::isfinite(keep_from)) return;
  reference_.trim_before(keep_from);
  response_.trim_before(keep_from);
}

void BodeAnalyzer::push_reference(std::span<const double> values) {
  reference_.push(values);
  tracker_.push(values);
  peak_buffered_ = std::max(peak_buffered_, reference_.buffered_samples() + response_.buffered_samples());
  compute_ready(false);
  trim();
}

void BodeAnalyzer::push_response(std::span<const double> values) {
  response_.push(values);
  peak_buffered_ = std::max(peak_buffered_, reference_.buffered_samples() + response_.buffered_samples());
  compute_ready(false);
  trim();
}

void BodeAnalyzer::finish() {
  finished_ = true;
  compute_ready(true);
}

BodeAnalyzer::Batch BodeAnalyzer::take_new_points() {
  Batch out;
  out.first = next_to_compute_ - ready_.size();
  out.points.swap(ready_);
  return out;
}

void BodeAnalyzer::Batch::append_to(std::vector<BodePoint>& all) const {
  if (all.size() > first) all.resize(first);
  all.insert(all.end(), points.begin(), points.end());
}

std::vector<BodePoint> feed_streams(BodeAnalyzer& analyzer, std::span<const double> reference_values,
                                    std::span<const double> response_values,
                                    std::size_t block_samples) {
  const StreamGrid ref = analyzer.reference_grid();
  const StreamGrid resp = analyzer.response_grid();
  std::vector<BodePoint> points;
  std::size_t i_ref = 0;
  std::size_t i_resp = 0;
  while (i_ref < reference_values.size() || i_resp < response_values.size()) {
    const std::size_t n = std::min(block_samples, reference_values.size() - i_ref);
    analyzer.push_reference(reference_values.subspan(i_ref, n));
    i_ref += n;
    // The response up to the reference's end so far (all of it after the reference's last).
    std::size_t end = response_values.size();
    if (i_ref < reference_values.size()) {
      const double t_until = ref.t0_s + ref.dt_s * static_cast<double>(i_ref);
      const double until = std::ceil((t_until - resp.t0_s) / resp.dt_s);
      end = static_cast<std::size_t>(std::clamp(until, static_cast<double>(i_resp),
                                                static_cast<double>(response_values.size())));
    }
    analyzer.push_response(response_values.subspan(i_resp, end - i_resp));
    i_resp = end;
    analyzer.take_new_points().append_to(points);
  }
  analyzer.finish();
  analyzer.take_new_points().append_to(points);
  return points;
}

std::vector<BodePoint> analyze_streams(const BodeOptions& options, StreamGrid reference,
                                       std::span<const double> reference_values,
                                       StreamGrid response,
                                       std::span<const double> response_values,
                                       std::size_t block_samples) {
  BodeAnalyzer analyzer(options, reference, response);
  return feed_streams(analyzer, reference_values, response_values, block_samples);
}

}  // namespace sweepbench::dsp
