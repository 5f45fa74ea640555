#include "dsp/envelope_smoothing.h"

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <cmath>
#include <complex>
#include <numbers>
#include <vector>

namespace sweepbench::dsp {
namespace {

constexpr double kDb = 20.0 / std::numbers::ln10;
constexpr double kDeg = 180.0 / std::numbers::pi;
// Half-widths tried, in window sigmas (f / w0) on either side; never past a factor
// exp(kMaxHalfWidthLn) in frequency.
constexpr std::array<double, 8> kSpansSigmas = {0.0, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0};
constexpr double kMaxHalfWidthLn = 0.7;
// A span's fit uses at most this many points (every k-th of a dense grid: neighbours closer
// than their windows' overlap add nothing independent).
constexpr std::size_t kMaxFitPoints = 128;
constexpr double kIndependentSigmas = 2.5;

// The correction's noise, per point, in relative units (Re q, Im q) and the plain ratio's.
struct PointTerms {
  std::complex<double> q;
  double var_q_re = 0.0, var_q_im = 0.0;
  double var_raw_re = 0.0, var_raw_im = 0.0;
  double cov_re = 0.0, cov_im = 0.0;  // of the plain ratio's noise with q's
  double weight = 0.0;                // 1 / (var_q_re + var_q_im)
  double ln_f = 0.0;
  bool usable = false;
};

PointTerms terms_of(const BodePoint& p, double reference_density, double response_density) {
  PointTerms t;
  if (p.window_cut || !p.noise.correction.known() || std::abs(p.raw_ratio) == 0.0) return t;
  const auto [q_mag, q_phase] = p.noise.correction.at(reference_density, response_density);
  const auto [raw_mag, raw_phase] = p.noise.raw_ratio.at(reference_density, response_density);
  const auto [all_mag, all_phase] = p.noise.ratio.at(reference_density, response_density);
  t.q = p.ratio / p.raw_ratio - 1.0;
  t.ln_f = std::log(p.f_hz);
  t.var_q_re = q_mag / (kDb * kDb);
  t.var_q_im = q_phase / (kDeg * kDeg);
  t.var_raw_re = raw_mag / (kDb * kDb);
  t.var_raw_im = raw_phase / (kDeg * kDeg);
  t.cov_re = 0.5 * (all_mag - raw_mag - q_mag) / (kDb * kDb);
  t.cov_im = 0.5 * (all_phase - raw_phase - q_phase) / (kDeg * kDeg);
  const double v = t.var_q_re + t.var_q_im;
  t.usable = std::isfinite(t.q.real()) && std::isfinite(t.q.imag()) && v > 0.0 && std::isfinite(v);
  t.weight = t.usable ? 1.0 / v : 0.0;
  return t;
}

struct Fit {
  std::complex<double> q;
  double var_re = 0.0, var_im = 0.0;
  double own_share = 1.0;  // how much of q's own noise is in the fit (for the covariance)
};

// Weighted local quadratic fit of q against u = ln(f / f_i) over the usable points in [lo, hi),
// every `stride`-th plus point i itself (lower degrees where the span has too few points); its
// variance counts the windows' overlap in time. A quadratic, not a line: at a resonance's peak
// a line's error is the correction's curvature across the span, which the wider spans the noise
// asks for would turn into a bias.
Fit fit_span(std::span<const BodePoint> points, std::span<const PointTerms> terms, std::size_t i,
             std::size_t lo, std::size_t hi, std::vector<std::size_t>& members) {
  const std::size_t stride = std::max<std::size_t>(1, (hi - lo) / kMaxFitPoints);
  const double x_i = terms[i].ln_f;
  members.clear();
  for (std::size_t j = lo; j < hi; j += stride)
    if (j != i && terms[j].usable) members.push_back(j);
  members.push_back(i);
  auto basis = [&](std::size_t j) {
    const double u = terms[j].ln_f - x_i;
    return Eigen::Vector3d(1.0, u, u * u);
  };
  // Normal equations of the highest degree (<= 2) they determine well.
  Eigen::Matrix3d normal = Eigen::Matrix3d::Zero();
  for (std::size_t j : members) normal += terms[j].weight * basis(j) * basis(j).transpose();
  Eigen::Vector3d row = Eigen::Vector3d::Zero();  // e_0^T normal^-1 on the degree used
  for (int degree = std::min<int>(2, static_cast<int>(members.size()) - 1); degree >= 0; --degree) {
    const int n = degree + 1;
    const Eigen::MatrixXd m = normal.topLeftCorner(n, n);
    const Eigen::LDLT<Eigen::MatrixXd> ldlt(m);
    const double conditioning =
        ldlt.vectorD().cwiseAbs().minCoeff() / ldlt.vectorD().cwiseAbs().maxCoeff();
    if (degree > 0 && !(conditioning > 1e-12)) continue;
    row.head(n) = ldlt.solve(Eigen::VectorXd::Unit(n, 0));
    break;
  }
  Fit fit;
  fit.q = 0.0;
  double own = 0.0;
  double t_first = points[i].t_s, t_last = points[i].t_s;
  for (std::size_t j : members) {
    const double l = terms[j].weight * row.dot(basis(j));
    fit.q += l * terms[j].q;
    fit.var_re += l * l * terms[j].var_q_re;
    fit.var_im += l * l * terms[j].var_q_im;
    if (j == i) own = l;
    t_first = std::min(t_first, points[j].t_s);
    t_last = std::max(t_last, points[j].t_s);
  }
  // Windows closer than kIndependentSigmas in time share their noise: the sum over the members
  // has the variance of about members / overlap independent ones.
  const double used = static_cast<double>(members.size());
  const double sigma_t = points[i].w0 / (2.0 * std::numbers::pi * points[i].f_hz);
  const double spacing = used > 1.0 ? (t_last - t_first) / (used - 1.0) : 0.0;
  const double overlap =
      std::min(used, spacing > 0.0 ? std::max(1.0, kIndependentSigmas * sigma_t / spacing) : 1.0);
  fit.var_re *= overlap;
  fit.var_im *= overlap;
  fit.own_share = std::min(1.0, std::abs(own) * overlap);
  return fit;
}

struct Interval {
  double lo = -INFINITY, hi = INFINITY;
  bool meet(double centre, double sigma) {
    lo = std::max(lo, centre - kIciGamma * sigma);
    hi = std::min(hi, centre + kIciGamma * sigma);
    return lo <= hi;
  }
};

// The widest span whose fit still agrees with every narrower one's (see the header).
Fit choose_fit(std::span<const BodePoint> points, std::span<const PointTerms> terms,
               std::size_t i) {
  const double f = points[i].f_hz;
  Fit chosen{terms[i].q, terms[i].var_q_re, terms[i].var_q_im, 1.0};
  Interval re, im;
  std::vector<std::size_t> members;  // scratch for the fits
  re.meet(chosen.q.real(), std::sqrt(chosen.var_re));
  im.meet(chosen.q.imag(), std::sqrt(chosen.var_im));
  const auto by_f = [](const BodePoint& p, double value) { return p.f_hz < value; };
  for (std::size_t k = 1; k < kSpansSigmas.size(); ++k) {
    const double half_ln = std::min(kMaxHalfWidthLn, kSpansSigmas[k] / std::max(points[i].w0, 1.0));
    const auto lo = static_cast<std::size_t>(
        std::lower_bound(points.begin(), points.end(), f * std::exp(-half_ln), by_f) -
        points.begin());
    const auto hi =
        static_cast<std::size_t>(std::lower_bound(points.begin(), points.end(),
                                                  f * std::exp(half_ln) * (1.0 + 1e-12), by_f) -
                                 points.begin());
    const Fit fit = fit_span(points, terms, i, lo, hi, members);
    if (!re.meet(fit.q.real(), std::sqrt(fit.var_re)) ||
        !im.meet(fit.q.imag(), std::sqrt(fit.var_im)))
      break;
    // Overlapping windows (or a one-sided span at the band's end) can leave a wider fit no
    // better than a narrower one: only a smaller variance is worth its extra reach.
    if (fit.var_re + fit.var_im < chosen.var_re + chosen.var_im) chosen = fit;
    if (half_ln >= kMaxHalfWidthLn) break;
  }
  return chosen;
}

}  // namespace

void smooth_envelope_correction(std::vector<BodePoint>& points,
                                std::span<const double> reference_density,
                                std::span<const double> response_density) {
  const std::size_t n = points.size();
  std::vector<PointTerms> terms(n);
  for (std::size_t i = 0; i < n; ++i)
    terms[i] = terms_of(points[i], reference_density[i], response_density[i]);
  std::vector<Fit> fits(n);
  for (std::size_t i = 0; i < n; ++i)
    if (terms[i].usable) fits[i] = choose_fit(points, terms, i);
  for (std::size_t i = 0; i < n; ++i) {
    if (!terms[i].usable) continue;
    BodePoint& p = points[i];
    const PointTerms& t = terms[i];
    const Fit& fit = fits[i];
    p.ratio = p.raw_ratio * (1.0 + fit.q);
    p.mag_db = 20.0 * std::log10(std::abs(p.ratio));
    p.phase_deg = std::arg(p.ratio) * kDeg;
    const double var_re = t.var_raw_re + fit.var_re + 2.0 * fit.own_share * t.cov_re;
    const double var_im = t.var_raw_im + fit.var_im + 2.0 * fit.own_share * t.cov_im;
    p.mag_sigma_db = kDb * std::sqrt(std::max(var_re, 0.0));
    p.phase_sigma_deg = kDeg * std::sqrt(std::max(var_im, 0.0));
  }
}

}  // namespace sweepbench::dsp
