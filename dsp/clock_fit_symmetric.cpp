// The symmetric robust clock fit (Tukey-biweight M-estimate with sandwich uncertainties; see
// dsp/clock_fit.h, "Delay models") and the robust starting line that the one-sided fit
// shares.
#include <algorithm>
#include <cmath>
#include <optional>
#include <vector>

#include "dsp/clock_fit_internal.h"
#include "dsp/clock_step_detector.h"
#include "dsp/robust_stats.h"

namespace sweepbench::dsp::clock_detail {
namespace {

// Pair slopes for the robust starting line.
constexpr std::size_t kStartPairs = 4096;

// Robust start: median of slopes between points half a segment apart (long baselines, so each
// slope is already precise; their median ignores outliers), then the median intercept.
void starting_line(const SegmentView& v, Line& line, std::vector<double>& buffer) {
  const std::size_t half = v.n / 2;
  const std::size_t pairs = std::min(half, kStartPairs);
  const std::size_t stride = half / pairs;
  buffer.clear();
  for (std::size_t k = 0; k < pairs; ++k) {
    const std::size_t i = k * stride;
    const std::size_t j = i + half;
    const double dx = v.x(j) - v.x(i);
    if (dx > 0.0) buffer.push_back((v.y(j) - v.y(i)) / dx);
  }
  // All pairs sharing an index only happens with massively repeated indices: use the ends.
  line.b =
      buffer.empty() ? (v.y(v.n - 1) - v.y(0)) / (v.x(v.n - 1) - v.x(0)) : median_inplace(buffer);
  buffer.clear();
  const std::size_t s = stride_for(v.n, kQuickSubsample);
  for (std::size_t i = 0; i < v.n; i += s) buffer.push_back(v.y(i) - line.b * v.x(i));
  line.a = median_inplace(buffer);
}

// One Tukey-biweight IRLS step: the weighted least-squares correction to `line`. Returns false
// if the weighted design is singular.
bool tukey_step(const SegmentView& v, Line& line, double cutoff_s) {
  const double inv_c2 = 1.0 / (cutoff_s * cutoff_s);
  double sw = 0.0, swx = 0.0, swxx = 0.0, swr = 0.0, swxr = 0.0;
  for (std::size_t i = 0; i < v.n; ++i) {
    const double x = v.x(i);
    const double r = v.y(i) - line.at(x);
    const double tt = std::max(0.0, 1.0 - r * r * inv_c2);
    const double w = tt * tt;
    sw += w;
    swx += w * x;
    swxx += w * x * x;
    swr += w * r;
    swxr += w * x * r;
  }
  const double det = sw * swxx - swx * swx;
  if (!(sw > 0.0) || !(det > 0.0)) return false;
  const double db = (sw * swxr - swx * swr) / det;
  line.a += (swr - db * swx) / sw;
  line.b += db;
  return true;
}

// Robust start, continued: IRLS to convergence. The MAD scale is re-estimated in the first
// iterations and then held (an M-estimate with a preliminary scale, as in MM-estimation).
void tukey_converge(const SegmentView& v, Line& line, double& sigma, double threshold_sigma,
                    double rounding_s, std::vector<double>& buffer) {
  const double root_n = std::sqrt(static_cast<double>(v.n));
  const double span = std::max(v.half_span(), 1.0);
  for (int iteration = 0; iteration < 50; ++iteration) {
    if (iteration < 3) {
      sigma = residual_location_scale(v, line, kQuickSubsample, buffer, kKeepAll).second;
    }
    if (!(sigma > rounding_s)) {  // residuals at rounding level: the line is exact
      sigma = 0.0;
      return;
    }
    const Line before = line;
    if (!tukey_step(v, line, threshold_sigma * sigma)) {
      line = before;
      return;
    }
    // Stop once further change is a small fraction of the statistical uncertainty.
    const double tol = 0.05 * sigma / root_n;
    if (iteration >= 2 && std::abs(line.a - before.a) <= tol &&
        std::abs(line.b - before.b) * span <= tol) {
      return;
    }
  }
}

// Full-data sums of the Tukey M-estimate at a line: psi' and psi moments give the Newton step,
// psi^2 moments the sandwich covariance. Branch-free; ~3 ns per sample, flop-bound.
struct TukeySums {
  double a0 = 0, a1 = 0, a2 = 0;  // sum psi' * {1, x, x^2}
  double g0 = 0, g1 = 0;          // sum psi * {1, x}
  double b0 = 0, b1 = 0, b2 = 0;  // sum psi^2 * {1, x, x^2}
  double sum_r2 = 0;              // over used points
  std::size_t n_used = 0;
};

template <typename Sink>
TukeySums tukey_sums(const SegmentView& v, const Line& line, double inv_c2, Sink& sink) {
  TukeySums total;
  double r_block[kBlock];
  for (std::size_t first = 0; first < v.n; first += kBlock) {
    const std::size_t count = std::min(kBlock, v.n - first);
    double a0[2] = {}, a1[2] = {}, a2[2] = {}, g0[2] = {}, g1[2] = {}, b0[2] = {}, b1[2] = {},
           b2[2] = {}, sum_r2[2] = {}, used[2] = {};
    for_each_two_lanes(count, [&](std::size_t l, std::size_t k) {
      const double x = v.x(first + k);
      const double r = v.y(first + k) - line.at(x);
      r_block[k] = r;
      const double u2 = r * r * inv_c2;
      const double tt = std::max(0.0, 1.0 - u2);  // 0 beyond the cut-off
      const double psi = r * tt * tt;
      const double dpsi = tt * (1.0 - 5.0 * u2);
      const double p2 = psi * psi;
      const double in = u2 < 1.0 ? 1.0 : 0.0;
      a0[l] += dpsi;
      a1[l] += dpsi * x;
      a2[l] += dpsi * x * x;
      g0[l] += psi;
      g1[l] += psi * x;
      b0[l] += p2;
      b1[l] += p2 * x;
      b2[l] += p2 * x * x;
      sum_r2[l] += in * (r * r);
      used[l] += in;
    });
    total.a0 += a0[0] + a0[1];
    total.a1 += a1[0] + a1[1];
    total.a2 += a2[0] + a2[1];
    total.g0 += g0[0] + g0[1];
    total.g1 += g1[0] + g1[1];
    total.b0 += b0[0] + b0[1];
    total.b1 += b1[0] + b1[1];
    total.b2 += b2[0] + b2[1];
    total.sum_r2 += sum_r2[0] + sum_r2[1];
    total.n_used += static_cast<std::size_t>(used[0] + used[1]);
    sink.add_block(r_block, count);
  }
  return total;
}

// Newton step from the sums; false if the psi' moments are not positive definite (far from
// the optimum), when the caller falls back to an IRLS step.
bool newton_step(const TukeySums& s, double& da, double& db) {
  const double det = s.a0 * s.a2 - s.a1 * s.a1;
  if (!(s.a0 > 0.0) || !(det > 0.0)) return false;
  db = (s.a0 * s.g1 - s.a1 * s.g0) / det;
  da = (s.g0 - db * s.a1) / s.a0;
  return true;
}

// Full data: Newton steps from the subsample's answer. Once a step is small against the
// jitter the linearisation is exact to (step / sigma)^2, so the step lands on the optimum and
// no further pass is needed; the statistics of that pass are returned (they differ from
// those at the final line by far less than their own uncertainty). The first pass also feeds
// `scanner` (if any), on residuals from the line it starts from.
TukeySums newton_converge(const SegmentView& v, Line& line, double sigma, double cutoff,
                          double inv_c2, std::optional<JumpScanner>& scanner) {
  NoSink no_sink;
  TukeySums s;
  const double span = std::max(v.half_span(), 1.0);
  for (int pass = 0; pass < 6; ++pass) {
    s = pass == 0 && scanner ? tukey_sums(v, line, inv_c2, *scanner)
                             : tukey_sums(v, line, inv_c2, no_sink);
    double da = 0.0, db = 0.0;
    if (newton_step(s, da, db) && (cutoff == 0.0 || std::abs(da) < cutoff)) {
      line.a += da;
      line.b += db;
      if (cutoff == 0.0 || (std::abs(da) <= 0.1 * sigma && std::abs(db) * span <= 0.1 * sigma)) {
        break;
      }
    } else if (!tukey_step(v, line, cutoff)) {
      break;
    }
  }
  return s;
}

// 1-sigma offset and period uncertainties from the sandwich covariance
//   Cov = A^-1 B A^-1 * n/(n-2),  A = sum psi' [1 x; x x^2],  B = sum psi^2 [1 x; x x^2]
// which stays honest when the jitter is not Gaussian; infinite with < 3 used points or a
// singular A.
void sandwich_uncertainties(const TukeySums& s, ClockLine& out) {
  out.offset_uncertainty_s = kInf;
  out.period_uncertainty_s = kInf;
  const double det_a = s.a0 * s.a2 - s.a1 * s.a1;
  if (s.n_used >= 3 && det_a > 0.0) {
    const double i00 = s.a2 / det_a, i01 = -s.a1 / det_a, i11 = s.a0 / det_a;
    const double dof = static_cast<double>(s.n_used) / static_cast<double>(s.n_used - 2);
    const double var_a = (i00 * i00 * s.b0 + 2 * i00 * i01 * s.b1 + i01 * i01 * s.b2) * dof;
    const double var_b = (i01 * i01 * s.b0 + 2 * i01 * i11 * s.b1 + i11 * i11 * s.b2) * dof;
    out.offset_uncertainty_s = std::sqrt(std::max(0.0, var_a));
    out.period_uncertainty_s = std::sqrt(std::max(0.0, var_b));
  }
}

}  // namespace

Subsample gather(const SegmentView& v) {
  Subsample s;
  s.stride = stride_for(v.n, kSubsample);
  const std::size_t m = (v.n + s.stride - 1) / s.stride;
  s.x.resize(m);
  s.y.resize(m);
  s.x_next.resize(m);
  s.y_next.resize(m);
  for (std::size_t k = 0; k < m; ++k) {
    // The last point is the segment's last, so the subsample spans the segment.
    const std::size_t i = k + 1 == m ? v.n - 1 : k * s.stride;
    const std::size_t next = i + 1 < v.n ? i + 1 : i - 1;
    s.x[k] = v.x(i);
    s.y[k] = v.y(i);
    s.x_next[k] = v.x(next);
    s.y_next[k] = v.y(next);
  }
  return s;
}

Line robust_line(const SegmentView& sv, double threshold_sigma, double rounding_s,
                 double& sigma, std::vector<double>& buffer) {
  Line line;
  starting_line(sv, line, buffer);
  sigma = 0.0;
  tukey_converge(sv, line, sigma, threshold_sigma, rounding_s, buffer);
  return line;
}

SegmentFit fit_symmetric(const SegmentView& v, const ClockFitOptions& options, bool want_jumps,
                         std::vector<double>& buffer) {
  const Subsample sub = gather(v);
  const SegmentView sv = sub.view();
  double sigma = 0.0;
  // (the subsample is relative to the origin: the rounding of the stored times is v's)
  Line line = robust_line(sv, options.outlier_threshold_sigma, v.rounding_s(), sigma, buffer);
  const double cutoff = options.outlier_threshold_sigma * sigma;
  // sigma == 0: the data are exact to rounding; plain least squares (all weights one), whose
  // sandwich covariance is still the residuals' own (a Tukey weight on rounding noise can
  // make the psi' moments singular and the uncertainty infinite).
  const double inv_c2 = cutoff > 0.0 ? 1.0 / (cutoff * cutoff) : 0.0;

  // The first full-data pass also carries the step search, on residuals from the start line
  // (which differs from the final one by far less than the jitter).
  std::optional<JumpScanner> scanner;
  if (want_jumps) scanner = make_scanner(v, sub, line, options, buffer);
  const Line scan_line = line;
  const TukeySums s = newton_converge(v, line, sigma, cutoff, inv_c2, scanner);

  SegmentFit fit;
  ClockLine& out = fit.line;
  finish_line(v, line, out);
  fit.local = line;
  out.n_used = s.n_used;
  out.n_outliers = v.n - s.n_used;
  out.residual_rms_s = s.n_used > 0 ? std::sqrt(s.sum_r2 / static_cast<double>(s.n_used)) : 0.0;
  const auto [center, jitter] = residual_location_scale(
      sv, line, kSubsample, buffer, [&](std::size_t, double r) { return r * r * inv_c2 < 1.0; });
  out.residual_median_s = center;
  out.jitter_s = jitter;
  sandwich_uncertainties(s, out);
  if (want_jumps) {
    fit.jumps = finish_scan(scanner, v, sub, scan_line, line, 0.25 * sigma, options, buffer);
  }
  return fit;
}

}  // namespace sweepbench::dsp::clock_detail
