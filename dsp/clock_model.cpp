#include "dsp/clock_model.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <queue>
#include <stdexcept>
#include <string>
#include <utility>

#include "dsp/robust_stats.h"

namespace sweepbench::dsp {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
// Points used for MAD scale estimates (1% relative precision, cost independent of N).
constexpr std::size_t kScaleSubsample = 16384;
// Points the robust fit converges on before it touches every sample: full-data passes are
// then only a final polish (1-3 passes), which keeps 500k samples at a few milliseconds.
constexpr std::size_t kStartSubsample = 32768;
// Pair slopes for the robust starting line.
constexpr std::size_t kStartPairs = 4096;
// one_sided: k-th smallest residual used to estimate the density of delays at the minimum.
constexpr std::size_t kEnvelopeRank = 32;
// one_sided uncertainty constants, from simulation with exponential delays (see header).
constexpr double kEnvelopeOffsetGaps = 1.0;
constexpr double kEnvelopePeriodGaps = 2.0;

std::string to_string_g(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

// A segment's samples in centred coordinates: x = index - index_ref, y = t - t_origin.
struct SegmentView {
  const double* index = nullptr;
  const double* t = nullptr;
  std::size_t n = 0;
  double index_ref = 0.0;
  double t_origin = 0.0;
  double x(std::size_t i) const { return index[i] - index_ref; }
  double y(std::size_t i) const { return t[i] - t_origin; }
};

// y = a + b * x in a SegmentView's coordinates.
struct Line {
  double a = 0.0;
  double b = 0.0;
  double residual(const SegmentView& v, std::size_t i) const {
    return v.y(i) - (a + b * v.x(i));
  }
};

SegmentView make_view(std::span<const double> index, std::span<const double> t) {
  SegmentView v{index.data(), t.data(), index.size(), 0.0, t.front()};
  // Mean relative to the first index keeps precision for large counters.
  double sum = 0.0;
  for (std::size_t i = 0; i < v.n; ++i) sum += index[i] - index[0];
  v.index_ref = index[0] + sum / static_cast<double>(v.n);
  return v;
}

std::size_t stride_for(std::size_t n, std::size_t max_points) {
  return max_points == 0 || n <= max_points ? 1 : (n + max_points - 1) / max_points;
}

// Median and MAD-sigma of residuals from a strided subsample; `keep` (may be null) marks usable
// points. Returns {median, sigma}.
std::pair<double, double> residual_location_scale(const SegmentView& v, const Line& line,
                                                  const std::vector<char>* keep,
                                                  std::vector<double>& buffer) {
  const std::size_t stride = stride_for(v.n, kScaleSubsample);
  buffer.clear();
  for (std::size_t i = 0; i < v.n; i += stride) {
    if (keep == nullptr || (*keep)[i]) buffer.push_back(line.residual(v, i));
  }
  if (buffer.empty()) return {0.0, 0.0};
  const double center = median_inplace(buffer);
  for (double& r : buffer) r = std::abs(r - center);
  return {center, kMadToSigma * median_inplace(buffer)};
}

// Robust start: median of slopes between points half a segment apart (long baselines, so each
// slope is already precise; a median of them ignores outliers), then the median intercept.
// Returns false when all sampled pairs share an index.
bool starting_line(const SegmentView& v, Line& line, std::vector<double>& buffer) {
  const std::size_t half = v.n / 2;
  if (half == 0) return false;
  const std::size_t pairs = std::min(half, kStartPairs);
  const std::size_t stride = half / pairs;
  buffer.clear();
  for (std::size_t k = 0; k < pairs; ++k) {
    const std::size_t i = k * stride;
    const std::size_t j = i + half;
    const double dx = v.x(j) - v.x(i);
    if (dx > 0.0) buffer.push_back((v.y(j) - v.y(i)) / dx);
  }
  if (buffer.empty()) return false;
  line.b = median_inplace(buffer);
  buffer.clear();
  const std::size_t s = stride_for(v.n, kScaleSubsample);
  for (std::size_t i = 0; i < v.n; i += s) buffer.push_back(v.y(i) - line.b * v.x(i));
  line.a = median_inplace(buffer);
  return true;
}

// One Tukey-biweight IRLS step over every stride-th point: the weighted least-squares
// correction to `line`. Returns false if the weighted design is singular.
bool tukey_step(const SegmentView& v, Line& line, double cutoff_s, std::size_t stride) {
  const double inv_c2 = 1.0 / (cutoff_s * cutoff_s);
  double sw = 0.0, swx = 0.0, swxx = 0.0, swr = 0.0, swxr = 0.0;
  for (std::size_t i = 0; i < v.n; i += stride) {
    const double x = v.x(i);
    const double r = v.y(i) - (line.a + line.b * x);
    const double u2 = r * r * inv_c2;
    if (u2 < 1.0) {
      const double w = (1.0 - u2) * (1.0 - u2);
      sw += w;
      swx += w * x;
      swxx += w * x * x;
      swr += w * r;
      swxr += w * x * r;
    }
  }
  const double det = sw * swxx - swx * swx;
  if (!(sw > 0.0) || !(det > 0.0)) return false;
  const double db = (sw * swxr - swx * swr) / det;
  const double da = (swr - db * swx) / sw;
  line.a += da;
  line.b += db;
  return true;
}

double half_span(const SegmentView& v) { return 0.5 * (v.x(v.n - 1) - v.x(0)); }

// Iterates Tukey IRLS to convergence on every stride-th point. With `rescale`, the MAD scale is
// re-estimated each iteration (the start); otherwise `sigma` stays fixed (M-estimate with a
// preliminary scale, the usual MM recipe).
void tukey_converge(const SegmentView& v, Line& line, double& sigma, double threshold_sigma,
                    std::size_t stride, bool rescale, std::vector<double>& buffer) {
  const double n_eff = static_cast<double>(v.n / stride + 1);
  const double span = std::max(half_span(v), 1.0);
  for (int iteration = 0; iteration < 50; ++iteration) {
    if (rescale || !(sigma > 0.0)) {
      sigma = residual_location_scale(v, line, nullptr, buffer).second;
    }
    if (!(sigma > 0.0)) return;  // residuals (nearly) all zero: the line is exact
    const Line before = line;
    if (!tukey_step(v, line, threshold_sigma * sigma, stride)) {
      line = before;
      return;
    }
    // Stop once further change is a small fraction of the statistical uncertainty.
    const double tol = 0.01 * sigma / std::sqrt(n_eff);
    if (std::abs(line.a - before.a) <= tol && std::abs(line.b - before.b) * span <= tol) return;
  }
}

struct SegmentFit {
  ClockLine line;
  std::vector<double> residual_s;  // per sample of the segment, w.r.t. the final line
};

void finish_line(const SegmentView& v, const Line& line, ClockLine& out) {
  out.index_ref = v.index_ref;
  out.t_origin_s = v.t_origin;
  out.offset_from_origin_s = line.a;
  out.offset_s = v.t_origin + line.a;
  out.period_s = line.b;
}

SegmentFit fit_symmetric(const SegmentView& v, const ClockFitOptions& options,
                         std::vector<double>& buffer) {
  SegmentFit fit;
  Line line;
  starting_line(v, line, buffer);  // caller guarantees two distinct indices
  double sigma = 0.0;
  const std::size_t stride = stride_for(v.n, kStartSubsample);
  tukey_converge(v, line, sigma, options.outlier_threshold_sigma, stride, true, buffer);
  if (stride > 1) {
    tukey_converge(v, line, sigma, options.outlier_threshold_sigma, 1, false, buffer);
  }

  // Final pass: residuals, outliers, and the sandwich covariance
  //   Cov = A^-1 B A^-1 * n/(n-2),  A = sum psi'(r) [1 x; x x^2],  B = sum psi(r)^2 [1 x; x x^2]
  // which stays honest when the jitter is not Gaussian.
  fit.residual_s.resize(v.n);
  std::vector<char> used(v.n, 0);
  const double cutoff = options.outlier_threshold_sigma * sigma;
  const double inv_c2 = cutoff > 0.0 ? 1.0 / (cutoff * cutoff) : kInf;
  double a0 = 0.0, a1 = 0.0, a2 = 0.0, b0 = 0.0, b1 = 0.0, b2 = 0.0, sum_r2 = 0.0;
  std::size_t n_used = 0;
  for (std::size_t i = 0; i < v.n; ++i) {
    const double x = v.x(i);
    const double r = v.y(i) - (line.a + line.b * x);
    fit.residual_s[i] = r;
    const double u2 = sigma > 0.0 ? r * r * inv_c2 : 0.0;
    if (u2 >= 1.0) continue;
    used[i] = 1;
    ++n_used;
    sum_r2 += r * r;
    const double psi = r * (1.0 - u2) * (1.0 - u2);
    const double dpsi = (1.0 - u2) * (1.0 - 5.0 * u2);
    a0 += dpsi;
    a1 += dpsi * x;
    a2 += dpsi * x * x;
    b0 += psi * psi;
    b1 += psi * psi * x;
    b2 += psi * psi * x * x;
  }
  ClockLine& out = fit.line;
  finish_line(v, line, out);
  out.n_used = n_used;
  out.n_outliers = v.n - n_used;
  out.residual_rms_s = n_used > 0 ? std::sqrt(sum_r2 / static_cast<double>(n_used)) : 0.0;
  const auto [center, jitter] = residual_location_scale(v, line, &used, buffer);
  out.residual_median_s = center;
  out.jitter_s = jitter;
  const double det_a = a0 * a2 - a1 * a1;
  if (n_used >= 3 && det_a > 0.0) {
    // A^-1 = [a2 -a1; -a1 a0] / det_a
    const double i00 = a2 / det_a, i01 = -a1 / det_a, i11 = a0 / det_a;
    const double dof = static_cast<double>(n_used) / static_cast<double>(n_used - 2);
    const double var_a = (i00 * i00 * b0 + 2 * i00 * i01 * b1 + i01 * i01 * b2) * dof;
    const double var_b = (i01 * i01 * b0 + 2 * i01 * i11 * b1 + i11 * i11 * b2) * dof;
    out.offset_uncertainty_s = std::sqrt(std::max(var_a, 0.0));
    out.period_uncertainty_s = std::sqrt(std::max(var_b, 0.0));
  } else {
    out.offset_uncertainty_s = kInf;
    out.period_uncertainty_s = kInf;
  }
  return fit;
}

// Positions of the m points with the lowest residual w.r.t. `line`, sorted. O(N log m) with
// early rejection, so effectively one pass for small m.
std::vector<std::size_t> lowest_points(const SegmentView& v, const Line& line, std::size_t m) {
  std::vector<std::size_t> out;
  if (m == 0) return out;
  std::priority_queue<std::pair<double, std::size_t>> heap;  // max-heap of the m lowest
  for (std::size_t i = 0; i < v.n; ++i) {
    const double r = line.residual(v, i);
    if (heap.size() < m) {
      heap.emplace(r, i);
    } else if (r < heap.top().first) {
      heap.pop();
      heap.emplace(r, i);
    }
  }
  while (!heap.empty()) {
    out.push_back(heap.top().second);
    heap.pop();
  }
  std::sort(out.begin(), out.end());
  return out;
}

// Lower envelope of the points not in `excluded` (sorted): the lower-convex-hull edge above the
// mean x of those points, which is the line maximising sum(line) subject to line <= points.
// Works on residuals from `base` so that the hull's cross products see small numbers.
Line envelope_line(const SegmentView& v, const Line& base,
                   const std::vector<std::size_t>& excluded) {
  std::vector<double> hx, hz;
  hx.reserve(64);
  hz.reserve(64);
  auto skip = excluded.begin();
  double sum_x = 0.0;
  std::size_t count = 0;
  for (std::size_t i = 0; i < v.n; ++i) {
    if (skip != excluded.end() && *skip == i) {
      ++skip;
      continue;
    }
    const double x = v.x(i);
    const double z = base.residual(v, i);
    sum_x += x;
    ++count;
    // Monotone chain: drop the last vertex while it does not make a strict left turn.
    while (hx.size() >= 2) {
      const std::size_t k = hx.size();
      const double cross = (hx[k - 1] - hx[k - 2]) * (z - hz[k - 2]) -
                           (hz[k - 1] - hz[k - 2]) * (x - hx[k - 2]);
      if (cross > 0.0) break;
      hx.pop_back();
      hz.pop_back();
    }
    hx.push_back(x);
    hz.push_back(z);
  }
  if (count == 0) return base;
  const double x_mean = sum_x / static_cast<double>(count);
  for (std::size_t e = 0; e + 1 < hx.size(); ++e) {
    const double dx = hx[e + 1] - hx[e];
    if (!(dx > 0.0) || hx[e + 1] < x_mean) continue;
    double slope = (hz[e + 1] - hz[e]) / dx;
    if (hx[e + 1] == x_mean && e + 2 < hx.size() && hx[e + 2] > hx[e + 1]) {
      // The mean sits on a vertex: every slope between the two edges is optimal; take the
      // middle of that set rather than favouring one side.
      slope = 0.5 * (slope + (hz[e + 2] - hz[e + 1]) / (hx[e + 2] - hx[e + 1]));
      return Line{base.a + hz[e + 1] - slope * hx[e + 1], base.b + slope};
    }
    return Line{base.a + hz[e] - slope * hx[e], base.b + slope};
  }
  // All kept points share one index: keep the base slope, touch the lowest point.
  return Line{base.a + *std::min_element(hz.begin(), hz.end()), base.b};
}

SegmentFit fit_one_sided(const SegmentView& v, const ClockFitOptions& options,
                         std::vector<double>& buffer) {
  SegmentFit fit;
  // A robust line first: its slope ranks the points for trimming, and the envelope is
  // computed in residuals from it.
  Line base;
  starting_line(v, base, buffer);
  double sigma = 0.0;
  tukey_converge(v, base, sigma, options.outlier_threshold_sigma,
                 stride_for(v.n, kStartSubsample), true, buffer);

  std::size_t n_trim = 0;
  if (options.one_sided_trim_fraction > 0.0 && v.n > 2) {
    n_trim = static_cast<std::size_t>(
        std::ceil(options.one_sided_trim_fraction * static_cast<double>(v.n)));
    n_trim = std::clamp<std::size_t>(n_trim, 1, v.n - 2);
  }
  // Trim relative to the robust line, envelope, then trim again relative to the envelope
  // (which ranks "earliest" exactly) and take the final envelope.
  std::vector<std::size_t> excluded = lowest_points(v, base, n_trim);
  Line line = envelope_line(v, base, excluded);
  if (n_trim > 0) {
    excluded = lowest_points(v, line, n_trim);
    line = envelope_line(v, line, excluded);
  }

  fit.residual_s.resize(v.n);
  std::vector<char> used(v.n, 1);
  for (std::size_t i : excluded) used[i] = 0;
  double sum_r2 = 0.0;
  std::priority_queue<double> lowest;  // the kEnvelopeRank smallest used residuals
  const std::size_t rank =
      std::clamp<std::size_t>((v.n - n_trim) / 4, 1, kEnvelopeRank);
  for (std::size_t i = 0; i < v.n; ++i) {
    const double r = line.residual(v, i);
    fit.residual_s[i] = r;
    if (!used[i]) continue;
    sum_r2 += r * r;
    if (lowest.size() < rank) {
      lowest.push(r);
    } else if (r < lowest.top()) {
      lowest.pop();
      lowest.push(r);
    }
  }
  ClockLine& out = fit.line;
  finish_line(v, line, out);
  out.n_used = v.n - n_trim;
  out.n_outliers = n_trim;
  out.residual_rms_s = std::sqrt(sum_r2 / static_cast<double>(out.n_used));
  const auto [center, jitter] = residual_location_scale(v, line, &used, buffer);
  out.residual_median_s = center;
  out.jitter_s = jitter;
  // Mean gap between the lowest delays ~ 1 / (delay density at the minimum * N).
  const double gap_s = std::max(lowest.top(), 0.0) / static_cast<double>(lowest.size());
  const double trimmed = static_cast<double>(n_trim);
  if (out.n_used >= 3) {
    out.offset_uncertainty_s =
        std::sqrt(kEnvelopeOffsetGaps * kEnvelopeOffsetGaps + trimmed * trimmed) * gap_s;
    out.period_uncertainty_s = kEnvelopePeriodGaps * gap_s / std::max(half_span(v), 0.5);
  } else {
    out.offset_uncertainty_s = kInf;
    out.period_uncertainty_s = kInf;
  }
  return fit;
}

bool has_two_distinct_indices(const SegmentView& v) { return v.x(v.n - 1) > v.x(0); }

// Positions (relative to the segment) where residuals change level: the first sample after each
// step. See the header for the method; O(N) plus O(W) per step found.
std::vector<std::size_t> find_time_jumps(std::span<const double> r, std::size_t w,
                                         double threshold_sigma, double clip_sigma,
                                         std::vector<double>& buffer) {
  std::vector<std::size_t> jumps;
  const std::size_t n = r.size();
  if (n < 4 * w) return jumps;

  // Clip range from first differences: a step spoils one difference, not the scale.
  const std::size_t stride = stride_for(n - 1, kScaleSubsample);
  buffer.clear();
  for (std::size_t i = 0; i + 1 < n; i += stride) buffer.push_back(r[i + 1] - r[i]);
  const double diff_center = median_inplace(buffer);
  for (double& d : buffer) d = std::abs(d - diff_center);
  const double scale = kMadToSigma * median_inplace(buffer) / std::numbers::sqrt2;
  if (!(scale > 0.0)) return jumps;
  buffer.clear();
  for (std::size_t i = 0; i < n; i += stride_for(n, kScaleSubsample)) buffer.push_back(r[i]);
  const double center = median_inplace(buffer);
  const double lo = center - clip_sigma * scale;
  const double hi = center + clip_sigma * scale;
  auto c = [&](std::size_t i) { return std::clamp(r[i], lo, hi); };

  // Noise of D = mean(after) - mean(before): from the variance of the clipped values
  // (differences again, immune to steps), and, on long segments, also from the spread of D
  // itself, which catches correlated noise the independent-sample formula misses.
  double sum_d2 = 0.0;
  double prev = c(0);
  for (std::size_t i = 1; i < n; ++i) {
    const double ci = c(i);
    sum_d2 += (ci - prev) * (ci - prev);
    prev = ci;
  }
  const double wd = static_cast<double>(w);
  double sigma_d = std::sqrt(sum_d2 / (2.0 * static_cast<double>(n - 1))) * std::sqrt(2.0 / wd);
  auto window_d = [&](std::size_t j) {
    double before = 0.0, after = 0.0;
    for (std::size_t i = j - w; i < j; ++i) before += c(i);
    for (std::size_t i = j; i < j + w; ++i) after += c(i);
    return (after - before) / wd;
  };
  if (n >= 16 * w) {
    const std::size_t positions = n - 2 * w + 1;
    const std::size_t d_stride = stride_for(positions, 4096);
    buffer.clear();
    for (std::size_t j = w; j <= n - w; j += d_stride) buffer.push_back(window_d(j));
    const double d_center = median_inplace(buffer);
    for (double& d : buffer) d = std::abs(d - d_center);
    sigma_d = std::max(sigma_d, kMadToSigma * median_inplace(buffer));
  }
  if (!(sigma_d > 0.0)) return jumps;
  const double threshold = threshold_sigma * sigma_d;

  // Scan with running window sums; each excursion above threshold yields its peak.
  double before = 0.0, after = 0.0;
  for (std::size_t i = 0; i < w; ++i) before += c(i);
  for (std::size_t i = w; i < 2 * w; ++i) after += c(i);
  bool inside = false;
  double peak = 0.0;
  std::size_t peak_at = 0;
  std::vector<std::size_t> peaks;
  for (std::size_t j = w;; ++j) {
    const double d = std::abs(after - before) / wd;
    if (d > threshold) {
      if (!inside || d > peak) {
        peak = d;
        peak_at = j;
      }
      inside = true;
    } else if (inside) {
      peaks.push_back(peak_at);
      inside = false;
    }
    if (j + w >= n) break;
    // Slide: sample j moves from "after" to "before"; j - w leaves, j + w enters.
    const double cj = c(j);
    before += cj - c(j - w);
    after += c(j + w) - cj;
  }
  if (inside) peaks.push_back(peak_at);

  // Refine each peak to the split minimising the two-level squared error within +-W.
  for (std::size_t p : peaks) {
    const std::size_t from = p - w;
    const std::size_t to = std::min(n, p + w);
    double total = 0.0, total2 = 0.0;
    for (std::size_t i = from; i < to; ++i) {
      total += c(i);
      total2 += c(i) * c(i);
    }
    double left = 0.0, left2 = 0.0, best_cost = kInf;
    std::size_t best = p;
    for (std::size_t s = from + 1; s < to; ++s) {
      left += c(s - 1);
      left2 += c(s - 1) * c(s - 1);
      const double nl = static_cast<double>(s - from), nr = static_cast<double>(to - s);
      const double right = total - left, right2 = total2 - left2;
      const double cost = (left2 - left * left / nl) + (right2 - right * right / nr);
      if (cost < best_cost) {
        best_cost = cost;
        best = s;
      }
    }
    best = std::clamp(best, w, n - w);
    if (jumps.empty() || best >= jumps.back() + w) jumps.push_back(best);
  }
  return jumps;
}

struct WorkSegment {
  std::size_t first = 0;
  std::size_t count = 0;
  bool reset_before = false;  // a counter reset separates it from the previous segment
  bool settled = false;
  ClockLine line;
  bool fitted = false;
};

void validate(std::span<const double> index, std::span<const double> t_s,
              const ClockFitOptions& o) {
  if (index.size() != t_s.size()) {
    throw std::invalid_argument("fit_clock: index has " + std::to_string(index.size()) +
                                " values but t_s has " + std::to_string(t_s.size()));
  }
  if (index.size() < 2) {
    throw std::invalid_argument("fit_clock: need at least 2 samples, got " +
                                std::to_string(index.size()));
  }
  for (std::size_t i = 0; i < index.size(); ++i) {
    if (!std::isfinite(index[i]) || !std::isfinite(t_s[i])) {
      throw std::invalid_argument("fit_clock: non-finite index or time at position " +
                                  std::to_string(i));
    }
  }
  if (o.nominal_period_s && !(*o.nominal_period_s > 0.0 && std::isfinite(*o.nominal_period_s))) {
    throw std::invalid_argument("fit_clock: nominal_period_s must be positive, got " +
                                to_string_g(*o.nominal_period_s));
  }
  if (!(o.outlier_threshold_sigma > 1.0)) {
    throw std::invalid_argument("fit_clock: outlier_threshold_sigma must exceed 1, got " +
                                to_string_g(o.outlier_threshold_sigma));
  }
  if (!(o.one_sided_trim_fraction >= 0.0 && o.one_sided_trim_fraction < 0.5)) {
    throw std::invalid_argument("fit_clock: one_sided_trim_fraction must be in [0, 0.5), got " +
                                to_string_g(o.one_sided_trim_fraction));
  }
  if (o.step_window < 4) {
    throw std::invalid_argument("fit_clock: step_window must be at least 4, got " +
                                std::to_string(o.step_window));
  }
  if (!(o.step_threshold_sigma > 0.0)) {
    throw std::invalid_argument("fit_clock: step_threshold_sigma must be positive, got " +
                                to_string_g(o.step_threshold_sigma));
  }
}

}  // namespace

double ClockFit::time_s(double index) const {
  if (segments.empty()) return ClockLine::time_s(index);
  for (auto it = segments.rbegin(); it != segments.rend(); ++it) {
    if (index >= it->index_first && index <= it->index_last) return it->line.time_s(index);
  }
  const ClockSegment* nearest = &segments.front();
  double best = kInf;
  for (const ClockSegment& s : segments) {
    const double d = std::max(s.index_first - index, index - s.index_last);
    if (d <= best) {
      best = d;
      nearest = &s;
    }
  }
  return nearest->line.time_s(index);
}

ClockFit fit_clock(std::span<const double> index, std::span<const double> t_s,
                   const ClockFitOptions& options) {
  validate(index, t_s, options);
  const std::size_t n = index.size();
  std::vector<double> buffer;
  buffer.reserve(kScaleSubsample + 1);

  // Counter resets split the stream before any fitting.
  std::vector<WorkSegment> work;
  work.push_back({0, 0, false, false, {}, false});
  for (std::size_t i = 1; i < n; ++i) {
    if (index[i] < index[i - 1]) {
      work.back().count = i - work.back().first;
      work.push_back({i, 0, true, false, {}, false});
    }
  }
  work.back().count = n - work.back().first;

  auto view_of = [&](const WorkSegment& s) {
    return make_view(index.subspan(s.first, s.count), t_s.subspan(s.first, s.count));
  };
  auto fit_segment = [&](const SegmentView& v) {
    return options.delay_model == DelayModel::symmetric ? fit_symmetric(v, options, buffer)
                                                        : fit_one_sided(v, options, buffer);
  };

  // Fit, look for time jumps in the residuals, split, refit the pieces; a few rounds suffice
  // (a step hidden by a neighbouring one shows once they are apart).
  constexpr int kMaxRounds = 8;
  for (int round = 0; round < kMaxRounds; ++round) {
    bool split = false;
    std::vector<WorkSegment> next;
    for (WorkSegment& s : work) {
      if (s.settled) {
        next.push_back(std::move(s));
        continue;
      }
      const SegmentView v = view_of(s);
      if (!has_two_distinct_indices(v)) {
        s.settled = true;  // fitted later with a borrowed period
        next.push_back(std::move(s));
        continue;
      }
      SegmentFit fit = fit_segment(v);
      s.line = fit.line;
      s.fitted = true;
      std::vector<std::size_t> jumps;
      if (options.detect_steps && round + 1 < kMaxRounds) {
        jumps = find_time_jumps(fit.residual_s, options.step_window, options.step_threshold_sigma,
                                options.outlier_threshold_sigma, buffer);
      }
      if (jumps.empty()) {
        s.settled = true;
        next.push_back(std::move(s));
        continue;
      }
      split = true;
      std::size_t start = 0;
      bool reset = s.reset_before;
      jumps.push_back(s.count);
      for (std::size_t end : jumps) {
        next.push_back({s.first + start, end - start, reset, false, {}, false});
        reset = false;
        start = end;
      }
    }
    work = std::move(next);
    if (!split) break;
  }

  ClockFit result;
  result.n_samples = n;
  std::size_t primary = work.size();
  for (std::size_t k = 0; k < work.size(); ++k) {
    if (work[k].fitted && (primary == work.size() || work[k].line.n_used > work[primary].line.n_used)) {
      primary = k;
    }
  }
  if (primary == work.size() && !options.nominal_period_s) {
    throw std::invalid_argument(
        "fit_clock: no segment has two distinct indices and no nominal_period_s was given");
  }
  // Segments too short to fit a period take the nominal (else the primary) period and fit
  // only their offset.
  for (WorkSegment& s : work) {
    if (s.fitted) continue;
    const SegmentView v = view_of(s);
    const double period =
        options.nominal_period_s ? *options.nominal_period_s : work[primary].line.period_s;
    buffer.clear();
    for (std::size_t i = 0; i < v.n; ++i) buffer.push_back(v.y(i) - period * v.x(i));
    finish_line(v, Line{median_inplace(buffer), period}, s.line);
    s.line.n_used = v.n;
    s.line.period_borrowed = true;
    const double jitter = primary < work.size() ? work[primary].line.jitter_s : 0.0;
    s.line.jitter_s = jitter;
    s.line.offset_uncertainty_s = jitter / std::sqrt(static_cast<double>(v.n));
    s.line.period_uncertainty_s = kInf;
    s.fitted = true;
  }
  if (primary == work.size()) primary = 0;

  const double reference_period_s =
      options.nominal_period_s ? *options.nominal_period_s : work[primary].line.period_s;
  for (WorkSegment& s : work) {
    s.line.drift_ppm = (s.line.period_s / reference_period_s - 1.0) * 1e6;
    ClockSegment segment;
    segment.first = s.first;
    segment.count = s.count;
    const auto [lo, hi] = std::minmax_element(index.begin() + static_cast<std::ptrdiff_t>(s.first),
                                              index.begin() +
                                                  static_cast<std::ptrdiff_t>(s.first + s.count));
    segment.index_first = *lo;
    segment.index_last = *hi;
    segment.line = s.line;
    result.segments.push_back(segment);
  }
  for (std::size_t k = 1; k < result.segments.size(); ++k) {
    const ClockSegment& before = result.segments[k - 1];
    const ClockSegment& after = result.segments[k];
    ClockStep step;
    step.kind = work[k].reset_before ? ClockStepKind::counter_reset : ClockStepKind::time_jump;
    step.position = after.first;
    step.index_before = index[after.first - 1];
    step.index_after = index[after.first];
    const double expected_index =
        step.kind == ClockStepKind::counter_reset ? step.index_before + 1.0 : step.index_after;
    step.size_s = after.line.time_s(step.index_after) - before.line.time_s(expected_index);
    result.steps.push_back(step);
  }
  result.primary_segment = primary;
  static_cast<ClockLine&>(result) = result.segments[primary].line;
  return result;
}

// ---------------------------------------------------------------------------------------------
// Index inference.

namespace {

const std::string kNotUniform = "timestamps are not a uniform stream: ";

struct PhasePeak {
  double f_hz = 0.0;
  double resultant = 0.0;        // |mean exp(2 pi i f tau)| at the peak, 1 = perfectly regular
  double second = 0.0;           // best resultant outside the peak's main lobe
  double phase_cycles = 0.0;     // samples sit at f * tau = k + phase_cycles
};

// Periodogram of arrival phases, tau[j] relative to the chunk's first sample, over the grid
// f_lo + m * df. Uses a rotation recurrence (four samples interleaved for throughput) rather
// than a sin/cos per grid point.
PhasePeak phase_periodogram(const double* tau, std::size_t n, double f_lo, double df,
                            std::size_t grid, std::size_t guard_bins) {
  std::vector<double> sr(grid, 0.0), si(grid, 0.0);
  constexpr double kTwoPi = 2.0 * std::numbers::pi;
  std::size_t j = 0;
  for (; j < n; j += 4) {
    const std::size_t lanes = std::min<std::size_t>(4, n - j);
    double zr[4] = {0, 0, 0, 0}, zi[4] = {0, 0, 0, 0}, wr[4] = {1, 1, 1, 1}, wi[4] = {0, 0, 0, 0};
    for (std::size_t l = 0; l < lanes; ++l) {
      zr[l] = std::cos(kTwoPi * f_lo * tau[j + l]);
      zi[l] = std::sin(kTwoPi * f_lo * tau[j + l]);
      wr[l] = std::cos(kTwoPi * df * tau[j + l]);
      wi[l] = std::sin(kTwoPi * df * tau[j + l]);
    }
    for (std::size_t m = 0; m < grid; ++m) {
      double accr = 0.0, acci = 0.0;
      for (std::size_t l = 0; l < 4; ++l) {
        accr += zr[l];
        acci += zi[l];
        const double r = zr[l] * wr[l] - zi[l] * wi[l];
        zi[l] = zr[l] * wi[l] + zi[l] * wr[l];
        zr[l] = r;
      }
      sr[m] += accr;
      si[m] += acci;
    }
  }
  PhasePeak peak;
  std::size_t best = 0;
  double best_p = -1.0;
  for (std::size_t m = 0; m < grid; ++m) {
    const double p = sr[m] * sr[m] + si[m] * si[m];
    if (p > best_p) {
      best_p = p;
      best = m;
    }
  }
  double second_p = 0.0;
  for (std::size_t m = 0; m < grid; ++m) {
    const std::size_t distance = m > best ? m - best : best - m;
    if (distance > guard_bins) second_p = std::max(second_p, sr[m] * sr[m] + si[m] * si[m]);
  }
  const double nd = static_cast<double>(n);
  peak.f_hz = f_lo + static_cast<double>(best) * df;
  peak.resultant = std::sqrt(best_p) / nd;
  peak.second = std::sqrt(second_p) / nd;
  peak.phase_cycles = std::atan2(si[best], sr[best]) / kTwoPi;
  return peak;
}

// Least-squares clock line over assigned samples [lo, hi): tau = tau_c + period * (k - k_c).
struct LocalLine {
  double k_c = 0.0;
  double tau_c = 0.0;
  double period = 0.0;
  double slot(double tau) const { return k_c + (tau - tau_c) / period; }
  double residual(double tau, double k) const { return tau - (tau_c + period * (k - k_c)); }
};

LocalLine fit_local(const std::vector<double>& tau, const std::vector<double>& k, std::size_t lo,
                    std::size_t hi, double fallback_period) {
  LocalLine line;
  const double count = static_cast<double>(hi - lo);
  for (std::size_t i = lo; i < hi; ++i) {
    line.k_c += k[i];
    line.tau_c += tau[i];
  }
  line.k_c /= count;
  line.tau_c /= count;
  double skk = 0.0, skt = 0.0;
  for (std::size_t i = lo; i < hi; ++i) {
    skk += (k[i] - line.k_c) * (k[i] - line.k_c);
    skt += (k[i] - line.k_c) * (tau[i] - line.tau_c);
  }
  line.period = skk > 0.0 ? skt / skk : fallback_period;
  return line;
}

// First chunk of `length` samples with few gaps (span close to length periods); else the
// chunk with the shortest span.
std::size_t pick_chunk(const std::vector<double>& tau, std::size_t length, double period) {
  const std::size_t n = tau.size();
  std::size_t best = 0;
  double best_span = kInf;
  for (std::size_t s = 0; s + length <= n; ++s) {
    const double span = tau[s + length - 1] - tau[s];
    if (span <= 1.5 * static_cast<double>(length - 1) * period) return s;
    if (span < best_span) {
      best_span = span;
      best = s;
    }
  }
  return best;
}

}  // namespace

InferredIndex infer_sample_indices(std::span<const double> t_s, const InferIndexOptions& options) {
  const std::size_t n = t_s.size();
  if (n < 3) {
    throw std::invalid_argument(kNotUniform + "need at least 3 timestamps, got " +
                                std::to_string(n));
  }
  std::vector<double> tau(n);
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(t_s[i])) {
      throw std::invalid_argument(kNotUniform + "non-finite time at sample " + std::to_string(i));
    }
    if (i > 0 && !(t_s[i] > t_s[i - 1])) {
      throw std::invalid_argument(kNotUniform + "time does not increase at sample " +
                                  std::to_string(i) + " (" + to_string_g(t_s[i]) + " s after " +
                                  to_string_g(t_s[i - 1]) + " s)");
    }
    tau[i] = t_s[i] - t_s[0];  // small numbers: 1e9 s timestamps would waste the mantissa
  }

  // Period, first guess: median difference (ignores gaps while they are fewer than half).
  std::vector<double> buffer;
  const std::size_t d_stride = stride_for(n - 1, 65536);
  for (std::size_t i = 1; i < n; i += d_stride) buffer.push_back(tau[i] - tau[i - 1]);
  const double period_guess = median_inplace(buffer);

  // Arrival-phase periodogram over a first chunk: gaps do not disturb it, and it averages the
  // jitter of many samples instead of trusting single differences.
  std::size_t chunk_len = std::min<std::size_t>(n, 256);
  std::size_t chunk = 0;
  PhasePeak peak;
  double df = 0.0;
  for (;;) {
    chunk = pick_chunk(tau, chunk_len, period_guess);
    const double span = tau[chunk + chunk_len - 1] - tau[chunk];
    const double f_lo = 1.0 / (1.3 * period_guess);
    const double f_hi = 1.0 / (0.55 * period_guess);
    // Grid fine enough that the phase error across the chunk stays below 0.1 cycle.
    df = std::max(0.2 / span, (f_hi - f_lo) / 65536.0);
    const auto grid = static_cast<std::size_t>(std::ceil((f_hi - f_lo) / df)) + 1;
    const auto guard = static_cast<std::size_t>(std::ceil(1.5 / (span * df)));
    std::vector<double> chunk_tau(tau.begin() + static_cast<std::ptrdiff_t>(chunk),
                                  tau.begin() + static_cast<std::ptrdiff_t>(chunk + chunk_len));
    for (double& v : chunk_tau) v -= tau[chunk];
    peak = phase_periodogram(chunk_tau.data(), chunk_len, f_lo, df, grid, guard);
    // A rival peak nearly as strong means too few samples to tell: look at more.
    if (peak.second < 0.75 * peak.resultant || chunk_len >= std::min<std::size_t>(n, 1024)) break;
    chunk_len = std::min<std::size_t>(n, chunk_len * 4);
  }
  const double coherence_needed = std::min(0.5, 4.0 / std::sqrt(static_cast<double>(chunk_len)));
  if (peak.resultant < coherence_needed) {
    throw std::invalid_argument(kNotUniform + "no dominant period (phase coherence " +
                                to_string_g(peak.resultant) + " at " + to_string_g(1.0 / peak.f_hz) +
                                " s, needed " + to_string_g(coherence_needed) + ")");
  }

  // Refine on a longer chunk around the first one, within the first peak's bin.
  const std::size_t fine_len = std::min<std::size_t>(n, std::max<std::size_t>(chunk_len, 2048));
  const std::size_t fine_start =
      std::min(n - fine_len, chunk > (fine_len - chunk_len) / 2 ? chunk - (fine_len - chunk_len) / 2
                                                                 : std::size_t{0});
  {
    const double span = tau[fine_start + fine_len - 1] - tau[fine_start];
    double df_fine = 0.05 / span;
    double f_lo = peak.f_hz - 2.0 * df;
    auto grid = static_cast<std::size_t>(std::ceil(4.0 * df / df_fine)) + 1;
    if (grid > 4097) {
      grid = 4097;
      df_fine = 4.0 * df / 4096.0;
    }
    std::vector<double> fine_tau(tau.begin() + static_cast<std::ptrdiff_t>(fine_start),
                                 tau.begin() + static_cast<std::ptrdiff_t>(fine_start + fine_len));
    for (double& v : fine_tau) v -= tau[fine_start];
    peak = phase_periodogram(fine_tau.data(), fine_len, f_lo, df_fine, grid, 0);
  }

  // Slots for the fine chunk from the periodogram, then iterate: line fit, reassign.
  std::vector<double> k(n, 0.0);
  for (std::size_t i = fine_start; i < fine_start + fine_len; ++i) {
    k[i] = std::round(peak.f_hz * (tau[i] - tau[fine_start]) - peak.phase_cycles);
  }
  for (int iteration = 0; iteration < 10; ++iteration) {
    const LocalLine line =
        fit_local(tau, k, fine_start, fine_start + fine_len, 1.0 / peak.f_hz);
    bool changed = false;
    for (std::size_t i = fine_start; i < fine_start + fine_len; ++i) {
      const double slot = std::round(line.slot(tau[i]));
      changed |= slot != k[i];
      k[i] = slot;
    }
    if (!changed) break;
  }

  // Extend both ways: each block takes its slots from a line fitted to the ~kWindow samples
  // already assigned next to it, so single differences never decide and drift is tracked.
  constexpr std::size_t kWindow = 1024;
  constexpr std::size_t kBlock = 256;
  const double period0 = 1.0 / peak.f_hz;
  std::size_t collisions = 0;
  std::size_t first_collision = 0;
  auto note_collision = [&](std::size_t i) {
    if (collisions++ == 0) first_collision = i;
  };
  for (std::size_t j = fine_start + fine_len; j < n;) {
    const std::size_t lo = j - std::min(j - fine_start, kWindow);
    const LocalLine line = fit_local(tau, k, lo, j, period0);
    const std::size_t end = std::min(n, j + kBlock);
    for (; j < end; ++j) {
      k[j] = std::round(line.slot(tau[j]));
      if (k[j] <= k[j - 1]) {
        note_collision(j);
        k[j] = k[j - 1] + 1.0;
      }
    }
  }
  for (std::size_t j = fine_start; j > 0;) {
    const std::size_t hi = j + std::min(n - j, kWindow);
    const LocalLine line = fit_local(tau, k, j, hi, period0);
    const std::size_t end = j > kBlock ? j - kBlock : 0;
    while (j > end) {
      --j;
      k[j] = std::round(line.slot(tau[j]));
      if (k[j] >= k[j + 1]) {
        note_collision(j + 1);
        k[j] = k[j + 1] - 1.0;
      }
    }
  }

  // Check every sample against lines centred on its block (two-sided, so better than the
  // extrapolation that assigned it); reassign and repeat while that changes anything.
  std::vector<double> residual(n);
  std::vector<double> k_new(n);
  for (int pass = 0; pass < 3; ++pass) {
    bool changed = false;
    for (std::size_t b = 0; b < n; b += kBlock) {
      const std::size_t e = std::min(n, b + kBlock);
      const std::size_t mid = (b + e) / 2;
      // A window of kWindow samples centred on the block, shifted inwards at the ends.
      std::size_t lo = mid > kWindow / 2 ? mid - kWindow / 2 : 0;
      const std::size_t hi = std::min(n, lo + kWindow);
      lo = hi > kWindow ? std::min(lo, hi - kWindow) : 0;
      const LocalLine line = fit_local(tau, k, lo, hi, period0);
      for (std::size_t i = b; i < e; ++i) {
        k_new[i] = std::round(line.slot(tau[i]));
        residual[i] = line.residual(tau[i], k_new[i]);
        changed |= k_new[i] != k[i];
      }
    }
    k.swap(k_new);
    if (!changed) break;
  }
  for (std::size_t i = 1; i < n; ++i) {
    if (k[i] <= k[i - 1]) note_collision(i);
  }
  if (collisions > 0) {
    throw std::invalid_argument(kNotUniform + "samples " + std::to_string(first_collision - 1) +
                                " and " + std::to_string(first_collision) +
                                " fall into the same slot of period " + to_string_g(period0) +
                                " s (" + std::to_string(collisions) + " such collisions)");
  }

  InferredIndex out;
  // Whole-stream least-squares period.
  const LocalLine global = fit_local(tau, k, 0, n, period0);
  out.period_s = global.period;
  std::size_t ambiguous = 0;
  double worst = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const double periods = std::abs(residual[i]) / global.period;
    worst = std::max(worst, periods);
    if (periods > 0.45) ++ambiguous;
  }
  out.worst_residual_periods = worst;
  if (static_cast<double>(ambiguous) > options.max_ambiguous_fraction * static_cast<double>(n)) {
    throw std::invalid_argument(
        kNotUniform + std::to_string(ambiguous) + " of " + std::to_string(n) +
        " samples lie between slots (more than 0.45 period of " + to_string_g(global.period) +
        " s off the clock line; allowed fraction " + to_string_g(options.max_ambiguous_fraction) +
        ")");
  }
  const double slots = k[n - 1] - k[0] + 1.0;
  out.n_lost = static_cast<std::size_t>(slots) - n;
  if (static_cast<double>(out.n_lost) > options.max_lost_fraction * slots) {
    throw std::invalid_argument(kNotUniform + "period " + to_string_g(global.period) +
                                " s would leave " + std::to_string(out.n_lost) + " of " +
                                to_string_g(slots) +
                                " slots empty; the stream is slower or irregular");
  }
  out.index.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    out.index[i] = k[i] - k[0];
    if (i > 0 && k[i] - k[i - 1] > 1.0) ++out.n_gaps;
  }
  out.jitter_s = mad_sigma(strided_subsample(residual, kScaleSubsample), 0.0);
  return out;
}

}  // namespace sweepbench::dsp
