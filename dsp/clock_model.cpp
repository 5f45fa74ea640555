#include "dsp/clock_model.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>

#include "dsp/robust_stats.h"

namespace sweepbench::dsp {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
// The robust start iterates on an evenly strided copy of at most this many points (it fits in
// cache); the reported median and jitter come from it too (~1% relative precision).
constexpr std::size_t kSubsample = 8192;
// Points behind internal scales (weights, clip ranges, candidate bands): 2% is plenty there.
constexpr std::size_t kQuickSubsample = 4096;
// Full-data passes run in blocks: a call-free loop computes residuals and block-local sums
// (which stay in registers, and add up pairwise-accurately), then the rarer bookkeeping runs
// over the block's residuals.
constexpr std::size_t kBlock = 512;
// Pair slopes for the robust starting line.
constexpr std::size_t kStartPairs = 4096;
// one_sided: about this many points nearest the line go into the hull (see fit_one_sided).
constexpr std::size_t kEnvelopeCandidates = 16384;
// one_sided: rank of the residual that estimates the delay density at the minimum.
constexpr std::size_t kEnvelopeRank = 32;
// one_sided: 1-sigma (RMS) errors in units of that gap, from simulation (see header).
constexpr double kEnvelopeOffsetGaps = 3.0;
constexpr double kEnvelopePeriodGaps = 5.0;

std::string to_string_g(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

std::size_t stride_for(std::size_t n, std::size_t max_points) {
  return max_points == 0 || n <= max_points ? 1 : (n + max_points - 1) / max_points;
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
  double half_span() const { return 0.5 * (x(n - 1) - x(0)); }
};

// Also checks that every value is finite (`first` is the segment's position in the input, for
// the message): fused here because this pass reads everything anyway.
SegmentView make_view(std::span<const double> index, std::span<const double> t, std::size_t first) {
  SegmentView v{index.data(), t.data(), index.size(), 0.0, t.front()};
  // Mean relative to the first index keeps precision for large counters; four partial sums
  // break the addition latency chain. x - x is 0 for finite x and NaN otherwise.
  double s[4] = {0.0, 0.0, 0.0, 0.0}, nan_probe[4] = {0.0, 0.0, 0.0, 0.0};
  const double i0 = index[0];
  std::size_t i = 0;
  for (; i + 4 <= v.n; i += 4) {
    for (std::size_t l = 0; l < 4; ++l) {
      s[l] += index[i + l] - i0;
      nan_probe[l] += (index[i + l] - index[i + l]) + (t[i + l] - t[i + l]);
    }
  }
  for (; i < v.n; ++i) {
    s[0] += index[i] - i0;
    nan_probe[0] += (index[i] - index[i]) + (t[i] - t[i]);
  }
  if (!((nan_probe[0] + nan_probe[1]) + (nan_probe[2] + nan_probe[3]) == 0.0)) {
    for (i = 0; i < v.n; ++i) {
      if (!std::isfinite(index[i]) || !std::isfinite(t[i])) {
        throw std::invalid_argument("fit_clock: non-finite index or time at position " +
                                    std::to_string(first + i));
      }
    }
  }
  v.index_ref = i0 + ((s[0] + s[1]) + (s[2] + s[3])) / static_cast<double>(v.n);
  return v;
}

// y = a + b * x in a SegmentView's coordinates.
struct Line {
  double a = 0.0;
  double b = 0.0;
  double at(double x) const { return a + b * x; }
  double residual(const SegmentView& v, std::size_t i) const { return v.y(i) - at(v.x(i)); }
};

// An evenly strided copy of a segment, already centred: cheap to iterate on many times. The
// *_next arrays hold each point's successor (predecessor for the last), for difference scales.
struct Subsample {
  std::vector<double> x, y, x_next, y_next;
  std::size_t stride = 1;
  SegmentView view() const { return {x.data(), y.data(), x.size(), 0.0, 0.0}; }
};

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

// Median and MAD-sigma of the residuals of at most max_points evenly spaced points of `v` for
// which keep(position, residual) holds.
template <typename Keep>
std::pair<double, double> residual_location_scale(const SegmentView& v, const Line& line,
                                                  std::size_t max_points,
                                                  std::vector<double>& buffer, Keep keep) {
  const std::size_t stride = stride_for(v.n, max_points);
  buffer.clear();
  for (std::size_t i = 0; i < v.n; i += stride) {
    const double r = line.residual(v, i);
    if (keep(i, r)) buffer.push_back(r);
  }
  if (buffer.empty()) return {0.0, 0.0};
  const double center = median_inplace(buffer);
  for (double& r : buffer) r = std::abs(r - center);
  return {center, kMadToSigma * median_inplace(buffer)};
}

const auto kKeepAll = [](std::size_t, double) { return true; };

// Residual below which about `fraction` of the points lie.
double residual_quantile(const SegmentView& v, const Line& line, double fraction,
                         std::vector<double>& buffer) {
  const std::size_t stride = stride_for(v.n, kQuickSubsample);
  buffer.clear();
  for (std::size_t i = 0; i < v.n; i += stride) buffer.push_back(line.residual(v, i));
  const auto k = static_cast<std::size_t>(std::clamp(fraction, 0.0, 1.0) *
                                          static_cast<double>(buffer.size() - 1));
  std::nth_element(buffer.begin(), buffer.begin() + static_cast<std::ptrdiff_t>(k), buffer.end());
  return buffer[k];
}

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
                    std::vector<double>& buffer) {
  const double root_n = std::sqrt(static_cast<double>(v.n));
  const double span = std::max(v.half_span(), 1.0);
  for (int iteration = 0; iteration < 50; ++iteration) {
    if (iteration < 3) {
      sigma = residual_location_scale(v, line, kQuickSubsample, buffer, kKeepAll).second;
    }
    if (!(sigma > 0.0)) return;  // (nearly) all residuals zero: the line is exact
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

// Receives each block of residuals of a pass, in order (JumpScanner, or nothing).
struct NoSink {
  void add_block(const double*, std::size_t) {}
};

template <typename Sink>
TukeySums tukey_sums(const SegmentView& v, const Line& line, double inv_c2, Sink& sink) {
  TukeySums total;
  double r_block[kBlock];
  for (std::size_t first = 0; first < v.n; first += kBlock) {
    const std::size_t count = std::min(kBlock, v.n - first);
    // Two interleaved lanes of partial sums: the compiler packs them into vector registers.
    double a0[2] = {}, a1[2] = {}, a2[2] = {}, g0[2] = {}, g1[2] = {}, b0[2] = {}, b1[2] = {},
           b2[2] = {}, sum_r2[2] = {}, used[2] = {};
    auto accumulate = [&](std::size_t l, std::size_t k) {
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
    };
    std::size_t k = 0;
    for (; k + 2 <= count; k += 2) {
      accumulate(0, k);
      accumulate(1, k + 1);
    }
    if (k < count) accumulate(0, k);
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

// The largest |a(x) - b(x)| over the segment (a line difference peaks at an end).
double max_line_gap(const SegmentView& v, const Line& a, const Line& b) {
  const double x0 = v.x(0), x1 = v.x(v.n - 1);
  return std::max(std::abs(a.at(x0) - b.at(x0)), std::abs(a.at(x1) - b.at(x1)));
}

// --- steps -----------------------------------------------------------------------------------

// Finds where residuals change level (the first sample after each step), fed one residual at a
// time in sample order so it can ride along the fitting pass (see the header for the method).
// D(j) = mean of the W clipped residuals from j on minus the mean of the W before j, with
// running sums over a small ring buffer. Its noise comes from the variance of the clipped
// values (via first differences, immune to steps) and, on long segments, also from the spread
// of D itself, which catches correlated noise the independent-sample formula misses. Since that
// is only known at the end, positions above a provisional threshold are kept and the final
// threshold is applied afterwards.
class JumpScanner {
 public:
  // `scale_s`: robust sigma of the residuals; center_s: their median.
  JumpScanner(std::size_t n, std::size_t w, double center_s, double scale_s,
              const ClockFitOptions& options)
      : n_(n),
        w_(w),
        center_(center_s),
        half_range_(options.outlier_threshold_sigma * scale_s),
        threshold_sigma_(options.step_threshold_sigma),
        store_above_(0.5 * options.step_threshold_sigma * scale_s *
                     std::sqrt(2.0 / static_cast<double>(w)) * static_cast<double>(w)),
        max_hits_(n / 16),
        spread_stride_(stride_for(n - 2 * w + 1, kQuickSubsample)) {
    std::size_t size = 1;
    while (size < 2 * w + 1) size *= 2;
    mask_ = size - 1;
    ring_.resize(size);
  }
  static bool worthwhile(std::size_t n, std::size_t w) { return n >= 4 * w; }

  // The next `count` residuals, in sample order.
  void add_block(const double* r, std::size_t count) {
    std::size_t k = 0;
    for (; k < count && i_ < 2 * w_; ++k) {  // filling the first two windows
      const double c = clip(r[k]);
      (i_ < w_ ? before_ : after_) += c;
      if (i_ > 0) sum_d2_ += (c - previous_) * (c - previous_);
      previous_ = c;
      ring_[i_++ & mask_] = c;
    }
    // Steady state: call-free, on local copies of the state (kept in registers); hits and
    // spread samples go to local arrays and are appended after the loop.
    double before = before_, after = after_, sum_d2 = sum_d2_, previous = previous_;
    std::size_t i = i_, until_spread = until_spread_, n_hits = 0, n_spread = 0;
    double* ring = ring_.data();
    const double store_above = store_above_;
    std::size_t hit_j[kBlock];
    double hit_d[kBlock], spread[kBlock];
    for (; k < count; ++k, ++i) {
      const double c = clip(r[k]);
      const double diff = after - before;
      if (std::abs(diff) > store_above) [[unlikely]] {
        hit_j[n_hits] = i - w_;
        hit_d[n_hits++] = std::abs(diff);
      }
      if (--until_spread == 0) [[unlikely]] {
        spread[n_spread++] = diff;
        until_spread = spread_stride_;
      }
      // Slide by one: sample j = i - w moves from "after" to "before", j - w leaves, i enters.
      const double cj = ring[(i - w_) & mask_];
      before += cj - ring[(i - 2 * w_) & mask_];
      after += c - cj;
      sum_d2 += (c - previous) * (c - previous);
      previous = c;
      ring[i & mask_] = c;
    }
    before_ = before;
    after_ = after;
    sum_d2_ = sum_d2;
    previous_ = previous;
    i_ = i;
    until_spread_ = until_spread;
    for (std::size_t h = 0; h < n_hits; ++h) store_hit(hit_j[h], hit_d[h]);
    spread_.insert(spread_.end(), spread, spread + n_spread);
  }

  // After all n residuals. Positions of steps; `complete` false if the provisional threshold
  // was not below the final one or too many positions exceeded it (finish_scan then rescans).
  std::vector<std::size_t> finish(const SegmentView& v, const Line& line,
                                  std::vector<double>& buffer, bool& complete) {
    evaluate(n_ - w_, after_ - before_);
    std::vector<std::size_t> jumps;
    complete = true;
    const double wd = static_cast<double>(w_);
    double sigma_d = std::sqrt(sum_d2_ / (2.0 * static_cast<double>(n_ - 1))) * std::sqrt(2.0 / wd);
    if (n_ >= 16 * w_ && !spread_.empty()) {
      const double d_center = median_inplace(spread_);
      for (double& d : spread_) d = std::abs(d - d_center);
      sigma_d = std::max(sigma_d, kMadToSigma * median_inplace(spread_) / wd);
    }
    if (!(sigma_d > 0.0)) return jumps;
    const double threshold = threshold_sigma_ * sigma_d * wd;  // in units of window sums
    final_threshold_ = threshold;
    if (threshold < store_above_ || overflow_) {
      complete = false;
      return jumps;
    }
    // Each run of consecutive positions above threshold yields its peak.
    std::vector<std::size_t> peaks;
    std::size_t run_end = 0, peak_at = 0;
    double peak = -1.0;
    for (const auto& [j, d] : hits_) {
      if (d <= threshold) continue;
      if (peak >= 0.0 && j != run_end + 1) {
        peaks.push_back(peak_at);
        peak = -1.0;
      }
      if (d > peak) {
        peak = d;
        peak_at = j;
      }
      run_end = j;
    }
    if (peak >= 0.0) peaks.push_back(peak_at);

    // Refine each peak to the split minimising the two-level squared error within +-W.
    for (std::size_t p : peaks) {
      const std::size_t from = p - w_;
      const std::size_t to = std::min(n_, p + w_);
      buffer.clear();
      double total = 0.0, total2 = 0.0;
      for (std::size_t k = from; k < to; ++k) {
        buffer.push_back(clip(line.residual(v, k)));
        total += buffer.back();
        total2 += buffer.back() * buffer.back();
      }
      double left = 0.0, left2 = 0.0, best_cost = kInf;
      std::size_t best = p;
      for (std::size_t s = from + 1; s < to; ++s) {
        const double entering = buffer[s - 1 - from];
        left += entering;
        left2 += entering * entering;
        const double nl = static_cast<double>(s - from), nr = static_cast<double>(to - s);
        const double right = total - left, right2 = total2 - left2;
        const double cost = (left2 - left * left / nl) + (right2 - right * right / nr);
        if (cost < best_cost) {
          best_cost = cost;
          best = s;
        }
      }
      best = std::clamp(best, w_, n_ - w_);
      if (jumps.empty() || best >= jumps.back() + w_) jumps.push_back(best);
    }
    return jumps;
  }

  // The threshold (in window-sum units) finish() settled on; for a rescan.
  double final_threshold() const { return final_threshold_; }
  // For a rescan: keep positions above `level` (a previous final threshold), without limit.
  void rescan_storing_above(double level) {
    store_above_ = level;
    max_hits_ = n_;
  }

 private:
  double clip(double r) const { return std::clamp(r - center_, -half_range_, half_range_); }

  // D(j) * W = diff: keep it if above the storage level, and every spread_stride-th for the
  // spread estimate. Both are rare, so the bookkeeping stays off the fast path.
  void evaluate(std::size_t j, double diff) {
    if (std::abs(diff) > store_above_) [[unlikely]]
      store_hit(j, std::abs(diff));
    if (--until_spread_ == 0) [[unlikely]] {
      spread_.push_back(diff);
      until_spread_ = spread_stride_;
    }
  }
  [[gnu::noinline]] void store_hit(std::size_t j, double d) {
    if (hits_.size() < max_hits_) {
      hits_.emplace_back(j, d);
    } else {
      overflow_ = true;
    }
  }

  std::size_t n_, w_;
  double center_, half_range_, threshold_sigma_;
  double store_above_;  // in units of window sums (D * W)
  std::size_t max_hits_, spread_stride_;
  std::size_t mask_ = 0, i_ = 0, until_spread_ = 1;
  std::vector<double> ring_;
  double before_ = 0.0, after_ = 0.0, sum_d2_ = 0.0, previous_ = 0.0;
  std::vector<std::pair<std::size_t, double>> hits_;  // (position, |D| * W)
  std::vector<double> spread_;                        // D * W at strided positions
  bool overflow_ = false;
  double final_threshold_ = 0.0;
};

// The scanner's robust center and scale for residuals from `line`, from the subsample:
// the scale from first differences, which a step spoils once instead of inflating.
std::pair<double, double> jump_center_scale(const Subsample& sub, const Line& line,
                                            std::vector<double>& buffer) {
  const SegmentView sv = sub.view();
  buffer.clear();
  for (std::size_t k = 0; k < sv.n; ++k) {
    buffer.push_back(sub.y_next[k] - line.at(sub.x_next[k]) - line.residual(sv, k));
  }
  const double diff_center = median_inplace(buffer);
  for (double& d : buffer) d = std::abs(d - diff_center);
  const double scale = kMadToSigma * median_inplace(buffer) / std::numbers::sqrt2;
  const double center = residual_location_scale(sv, line, kQuickSubsample, buffer, kKeepAll).first;
  return {center, scale};
}

std::optional<JumpScanner> make_scanner(const SegmentView& v, const Subsample& sub,
                                        const Line& line, const ClockFitOptions& options,
                                        std::vector<double>& buffer) {
  if (!JumpScanner::worthwhile(v.n, options.step_window)) return std::nullopt;
  const auto [center, scale] = jump_center_scale(sub, line, buffer);
  if (!(scale > 0.0)) return std::nullopt;
  return JumpScanner(v.n, options.step_window, center, scale, options);
}

// Steps from a scanner that rode along a pass with residuals from scan_line. Rescans (one more
// pass) from final_line if that moved by more than moved_tolerance_s, or if the scanner's
// provisional threshold turned out too high.
std::vector<std::size_t> finish_scan(std::optional<JumpScanner>& scanner, const SegmentView& v,
                                     const Subsample& sub, const Line& scan_line,
                                     const Line& final_line, double moved_tolerance_s,
                                     const ClockFitOptions& options, std::vector<double>& buffer) {
  bool complete = false;
  std::vector<std::size_t> jumps;
  std::optional<double> store_above;  // a threshold already established, for the rescan
  if (scanner && max_line_gap(v, scan_line, final_line) <= moved_tolerance_s) {
    jumps = scanner->finish(v, scan_line, buffer, complete);
    if (complete) return jumps;
    if (scanner->final_threshold() > 0.0) store_above = scanner->final_threshold();
  }
  scanner = make_scanner(v, sub, final_line, options, buffer);
  if (!scanner) return {};
  if (store_above) scanner->rescan_storing_above(*store_above);
  double r_block[kBlock];
  for (std::size_t first = 0; first < v.n; first += kBlock) {
    const std::size_t count = std::min(kBlock, v.n - first);
    for (std::size_t k = 0; k < count; ++k) r_block[k] = final_line.residual(v, first + k);
    scanner->add_block(r_block, count);
  }
  jumps = scanner->finish(v, final_line, buffer, complete);
  return jumps;
}

struct SegmentFit {
  ClockLine line;
  Line local;                      // the same line in the SegmentView's coordinates
  std::vector<std::size_t> jumps;  // time jumps found (positions in the segment), if asked
};

void finish_line(const SegmentView& v, const Line& line, ClockLine& out) {
  out.index_ref = v.index_ref;
  out.t_origin_s = v.t_origin;
  out.offset_from_origin_s = line.a;
  out.offset_s = v.t_origin + line.a;
  out.period_s = line.b;
}

SegmentFit fit_symmetric(const SegmentView& v, const ClockFitOptions& options, bool want_jumps,
                         std::vector<double>& buffer) {
  const Subsample sub = gather(v);
  const SegmentView sv = sub.view();
  Line line;
  starting_line(sv, line, buffer);
  double sigma = 0.0;
  tukey_converge(sv, line, sigma, options.outlier_threshold_sigma, buffer);
  const double cutoff = options.outlier_threshold_sigma * sigma;
  // sigma == 0: the data are exact to rounding; plain least squares (all weights one).
  const double inv_c2 = cutoff > 0.0 ? 1.0 / (cutoff * cutoff) : 0.0;

  // Full data: Newton steps from the subsample's answer. Once a step is small against the
  // jitter the linearisation is exact to (step / sigma)^2, so the step lands on the optimum and
  // no further pass is needed; the statistics of that pass are reported (they differ from
  // those at the final line by far less than their own uncertainty). The sandwich covariance
  //   Cov = A^-1 B A^-1 * n/(n-2),  A = sum psi' [1 x; x x^2],  B = sum psi^2 [1 x; x x^2]
  // stays honest when the jitter is not Gaussian.
  // The first pass also carries the step search, on residuals from the start line (which
  // differs from the final one by far less than the jitter).
  std::optional<JumpScanner> scanner;
  if (want_jumps) scanner = make_scanner(v, sub, line, options, buffer);
  const Line scan_line = line;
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
  if (want_jumps) {
    fit.jumps = finish_scan(scanner, v, sub, scan_line, line, 0.25 * sigma, options, buffer);
  }
  return fit;
}

// --- one_sided -------------------------------------------------------------------------------

// A point near the scan line, copied out so the envelope work never touches the big arrays
// again (candidates are scattered: every re-read would be a cache miss).
struct Candidate {
  std::size_t position = 0;
  double x = 0.0;
  double r = 0.0;  // residual w.r.t. the scan line
};

// What one pass over the data w.r.t. a scan line collects.
struct EnvelopeScan {
  Line scan_line;
  std::vector<Candidate> candidates;  // residual <= band, in position order
  double sum_r = 0.0, sum_r2 = 0.0, sum_xr = 0.0, sum_x = 0.0, sum_x2 = 0.0;

  // Residual of candidate k w.r.t. `line`.
  double residual(std::size_t k, const Line& line) const {
    const Candidate& c = candidates[k];
    return c.r - (line.at(c.x) - scan_line.at(c.x));
  }
  // Sum of squared residuals w.r.t. `line` over all points, from the scan line's moments.
  double sum_squares(const Line& line, std::size_t n) const {
    const double da = line.a - scan_line.a, db = line.b - scan_line.b;
    return sum_r2 - 2.0 * da * sum_r - 2.0 * db * sum_xr + da * da * static_cast<double>(n) +
           2.0 * da * db * sum_x + db * db * sum_x2;
  }
};

// One pass: the moments, and the points with residual <= band.
template <typename Sink>
void envelope_scan(const SegmentView& v, const Line& line, double band, EnvelopeScan& out,
                   Sink& sink) {
  out.scan_line = line;
  out.candidates.clear();
  out.sum_r = out.sum_r2 = out.sum_xr = out.sum_x = out.sum_x2 = 0.0;
  double r_block[kBlock], x_block[kBlock];
  Candidate picked[kBlock];
  for (std::size_t first = 0; first < v.n; first += kBlock) {
    const std::size_t count = std::min(kBlock, v.n - first);
    double sr[2] = {}, sr2[2] = {}, sxr[2] = {}, sx[2] = {}, sx2[2] = {};
    auto accumulate = [&](std::size_t l, std::size_t k) {
      const double x = v.x(first + k);
      const double r = v.y(first + k) - line.at(x);
      r_block[k] = r;
      x_block[k] = x;
      sr[l] += r;
      sr2[l] += r * r;
      sxr[l] += x * r;
      sx[l] += x;
      sx2[l] += x * x;
    };
    std::size_t k = 0;
    for (; k + 2 <= count; k += 2) {
      accumulate(0, k);
      accumulate(1, k + 1);
    }
    if (k < count) accumulate(0, k);
    out.sum_r += sr[0] + sr[1];
    out.sum_r2 += sr2[0] + sr2[1];
    out.sum_xr += sxr[0] + sxr[1];
    out.sum_x += sx[0] + sx[1];
    out.sum_x2 += sx2[0] + sx2[1];
    // Branch-free: a data-dependent branch taken a few percent of the time costs more than
    // the stores.
    std::size_t n_picked = 0;
    for (k = 0; k < count; ++k) {
      picked[n_picked] = Candidate{first + k, x_block[k], r_block[k]};
      n_picked += r_block[k] <= band ? 1 : 0;
    }
    out.candidates.insert(out.candidates.end(), picked, picked + n_picked);
    sink.add_block(r_block, count);
  }
}

// Indices (into the candidates, ascending) of the m lowest residuals w.r.t. the scan line. The
// candidates hold every point with residual <= band, so with at least m of them these are the
// m lowest of all points.
std::vector<std::size_t> lowest_candidates(const EnvelopeScan& scan, std::size_t m) {
  std::vector<std::pair<double, std::size_t>> ranked;
  ranked.reserve(scan.candidates.size());
  for (std::size_t k = 0; k < scan.candidates.size(); ++k) {
    ranked.emplace_back(scan.candidates[k].r, k);
  }
  m = std::min(m, ranked.size());
  std::nth_element(ranked.begin(), ranked.begin() + static_cast<std::ptrdiff_t>(m), ranked.end());
  std::vector<std::size_t> out;
  out.reserve(m);
  for (std::size_t k = 0; k < m; ++k) out.push_back(ranked[k].second);
  std::sort(out.begin(), out.end());
  return out;
}

// Lower-convex-hull edge above x_mean of the candidates not in `excluded` (sorted candidate
// indices): the line maximising sum(line) subject to line <= every such point. Computed on
// residuals from the scan line, so the cross products see small numbers.
Line hull_line(const EnvelopeScan& scan, const std::vector<std::size_t>& excluded, double x_mean) {
  std::vector<double> hx, hz;
  hx.reserve(64);
  hz.reserve(64);
  auto skip = excluded.begin();
  for (std::size_t k = 0; k < scan.candidates.size(); ++k) {
    if (skip != excluded.end() && *skip == k) {
      ++skip;
      continue;
    }
    const double x = scan.candidates[k].x;
    const double z = scan.candidates[k].r;
    // Monotone chain: drop the last vertex while it does not make a strict left turn.
    while (hx.size() >= 2) {
      const std::size_t h = hx.size();
      const double cross =
          (hx[h - 1] - hx[h - 2]) * (z - hz[h - 2]) - (hz[h - 1] - hz[h - 2]) * (x - hx[h - 2]);
      if (cross > 0.0) break;
      hx.pop_back();
      hz.pop_back();
    }
    hx.push_back(x);
    hz.push_back(z);
  }
  const Line& base = scan.scan_line;
  if (hx.empty()) return base;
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
  // All points share one index: keep the scan slope, touch the lowest point.
  return Line{base.a + *std::min_element(hz.begin(), hz.end()), base.b};
}

// Mean gap between the lowest residuals (w.r.t. `line`) of the candidates not excluded:
// (k-th smallest) / k.
double envelope_gap(const EnvelopeScan& scan, const Line& line,
                    const std::vector<std::size_t>& excluded, std::vector<double>& buffer) {
  buffer.clear();
  auto skip = excluded.begin();
  for (std::size_t k = 0; k < scan.candidates.size(); ++k) {
    if (skip != excluded.end() && *skip == k) {
      ++skip;
      continue;
    }
    buffer.push_back(scan.residual(k, line));
  }
  if (buffer.empty()) return 0.0;
  const std::size_t k = std::clamp<std::size_t>(buffer.size() / 4, 1, kEnvelopeRank);
  std::nth_element(buffer.begin(), buffer.begin() + static_cast<std::ptrdiff_t>(k - 1),
                   buffer.end());
  return std::max(buffer[k - 1], 0.0) / static_cast<double>(k);
}

// Mean x of all points but the excluded candidates (x is centred: only they are missing).
double mean_x_without(const EnvelopeScan& scan, const std::vector<std::size_t>& excluded,
                      std::size_t n) {
  double sum = scan.sum_x;
  for (std::size_t k : excluded) sum -= scan.candidates[k].x;
  return sum / static_cast<double>(n - excluded.size());
}

SegmentFit fit_one_sided(const SegmentView& v, const ClockFitOptions& options, bool want_jumps,
                         std::vector<double>& buffer) {
  // A robust line first: it ranks points for trimming and for the hull candidates.
  const Subsample sub = gather(v);
  const SegmentView sv = sub.view();
  Line base;
  starting_line(sv, base, buffer);
  double sigma = 0.0;
  tukey_converge(sv, base, sigma, options.outlier_threshold_sigma, buffer);

  std::size_t n_trim = 0;
  if (options.one_sided_trim_fraction > 0.0 && v.n > 2) {
    n_trim = static_cast<std::size_t>(
        std::ceil(options.one_sided_trim_fraction * static_cast<double>(v.n)));
    n_trim = std::clamp<std::size_t>(n_trim, 1, v.n - 2);
  }
  // Candidate bands: generous while the scan line is the robust line (its slope is only as
  // good as the subsample), tight once it is an envelope; always holding the trimmed points.
  const double nd = static_cast<double>(v.n);
  const double trim_share = 4.0 * static_cast<double>(n_trim) / nd;
  const double first_fraction = std::max(static_cast<double>(kEnvelopeCandidates) / nd, trim_share);
  const double later_fraction =
      std::max(static_cast<double>(kEnvelopeCandidates / 8) / nd, trim_share);

  // Only points near the line can support the envelope: hull the candidates within `band` of
  // the scan line, and accept the result when it is within `band` of the scan line across the
  // whole segment, which proves every other point lies above it. The first scan trims relative
  // to the robust line (gross early points), the next relative to the first envelope (subtle
  // ones, which sit on it). The scan expected to be the last also carries the step search.
  EnvelopeScan scan;
  std::vector<std::size_t> excluded;  // candidate indices
  Line scan_line = base, line = base, jump_line = base;
  double band = kInf;
  std::optional<JumpScanner> scanner;
  NoSink no_sink;
  const int expected_last = n_trim == 0 ? 0 : 1;
  double fraction = first_fraction;
  for (int pass = 0; pass < 8; ++pass) {
    band = fraction >= 1.0 ? kInf : residual_quantile(sv, scan_line, fraction, buffer);
    if (want_jumps && pass == expected_last) {
      scanner = make_scanner(v, sub, scan_line, options, buffer);
      jump_line = scan_line;
    }
    if (pass == expected_last && scanner) {
      envelope_scan(v, scan_line, band, scan, *scanner);
    } else {
      envelope_scan(v, scan_line, band, scan, no_sink);
    }
    if (scan.candidates.size() <= n_trim) {  // the subsample's quantile fell short: widen
      fraction = std::min(1.0, 4.0 * fraction);
      continue;
    }
    excluded = lowest_candidates(scan, n_trim);
    line = hull_line(scan, excluded, mean_x_without(scan, excluded, v.n));
    if ((pass > 0 || n_trim == 0) && max_line_gap(v, line, scan_line) <= band) break;
    scan_line = line;
    fraction = later_fraction;
  }

  // Trimming a fixed count also drops genuine lowest points and lifts (and may tilt) the
  // envelope by about that many gaps. Put back trimmed points within (still excluded + 3) gaps
  // below the envelope and refit, until nothing changes: only points clearly earlier than the
  // envelope of the others stay out.
  double gap_s = envelope_gap(scan, line, excluded, buffer);
  for (int round = 0; round < 16 && !excluded.empty(); ++round) {
    const double keep_above = -(static_cast<double>(excluded.size()) + 3.0) * gap_s;
    std::vector<std::size_t> still;
    for (std::size_t k : excluded) {
      if (scan.residual(k, line) < keep_above) still.push_back(k);
    }
    if (still.size() == excluded.size()) break;
    const Line reinstated = hull_line(scan, still, mean_x_without(scan, still, v.n));
    if (max_line_gap(v, reinstated, scan_line) > band) break;  // would need a wider scan
    line = reinstated;
    excluded = std::move(still);
    gap_s = envelope_gap(scan, line, excluded, buffer);
  }

  SegmentFit fit;
  ClockLine& out = fit.line;
  finish_line(v, line, out);
  fit.local = line;
  out.n_used = v.n - excluded.size();
  out.n_outliers = excluded.size();
  double sum_r2 = scan.sum_squares(line, v.n);
  std::vector<std::size_t> excluded_positions;
  for (std::size_t k : excluded) {
    sum_r2 -= scan.residual(k, line) * scan.residual(k, line);
    excluded_positions.push_back(scan.candidates[k].position);
  }
  out.residual_rms_s = std::sqrt(std::max(0.0, sum_r2) / static_cast<double>(out.n_used));
  const auto [center, jitter] =
      residual_location_scale(sv, line, kSubsample, buffer, [&](std::size_t k, double) {
        const std::size_t position = k + 1 == sv.n ? v.n - 1 : k * sub.stride;
        return !std::binary_search(excluded_positions.begin(), excluded_positions.end(), position);
      });
  out.residual_median_s = center;
  out.jitter_s = jitter;
  if (out.n_used >= 3) {
    out.offset_uncertainty_s = kEnvelopeOffsetGaps * gap_s;
    out.period_uncertainty_s = kEnvelopePeriodGaps * gap_s / std::max(v.half_span(), 0.5);
  } else {
    out.offset_uncertainty_s = kInf;
    out.period_uncertainty_s = kInf;
  }
  if (want_jumps) {
    fit.jumps = finish_scan(scanner, v, sub, jump_line, line, 0.25 * jitter, options, buffer);
  }
  return fit;
}

bool has_two_distinct_indices(const SegmentView& v) {
  return v.x(v.n - 1) > v.x(0);
}

struct WorkSegment {
  std::size_t first = 0;
  std::size_t count = 0;
  bool reset_before = false;  // a counter reset separates it from the previous segment
  bool settled = false;
  ClockLine line;
  bool fitted = false;
};

// Checks arguments; returns the positions of counter resets (index decreases). One lean pass.
std::vector<std::size_t> validate(std::span<const double> index, std::span<const double> t_s,
                                  const ClockFitOptions& o) {
  if (index.size() != t_s.size()) {
    throw std::invalid_argument("fit_clock: index has " + std::to_string(index.size()) +
                                " values but t_s has " + std::to_string(t_s.size()));
  }
  if (index.size() < 2) {
    throw std::invalid_argument("fit_clock: need at least 2 samples, got " +
                                std::to_string(index.size()));
  }
  // (Finiteness is checked by make_view, in the pass that reads everything anyway. A NaN index
  // never compares as a reset, so it reaches that check.)
  std::vector<std::size_t> resets;
  for (std::size_t i = 1; i < index.size(); ++i) {
    if (index[i] < index[i - 1]) [[unlikely]]
      resets.push_back(i);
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
  return resets;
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
  // Counter resets split the stream before any fitting.
  const std::vector<std::size_t> resets = validate(index, t_s, options);
  const std::size_t n = index.size();
  std::vector<double> buffer;
  buffer.reserve(kSubsample + 1);
  std::vector<WorkSegment> work;
  work.push_back({0, 0, false, false, {}, false});
  for (std::size_t i : resets) {
    work.back().count = i - work.back().first;
    work.push_back({i, 0, true, false, {}, false});
  }
  work.back().count = n - work.back().first;

  auto view_of = [&](const WorkSegment& s) {
    return make_view(index.subspan(s.first, s.count), t_s.subspan(s.first, s.count), s.first);
  };
  auto fit_segment = [&](const SegmentView& v, bool want_jumps) {
    return options.delay_model == DelayModel::symmetric
               ? fit_symmetric(v, options, want_jumps, buffer)
               : fit_one_sided(v, options, want_jumps, buffer);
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
      SegmentFit fit = fit_segment(v, options.detect_steps && round + 1 < kMaxRounds);
      s.line = fit.line;
      s.fitted = true;
      std::vector<std::size_t>& jumps = fit.jumps;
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

  // A boundary found on residuals of a fit that straddled the step can be off by a few
  // samples, and for one_sided a few samples on the wrong side of a step down are
  // "impossible" early points that drag the envelope down. So refine each time-jump boundary
  // within +-W, using lines fitted away from it and the model's own loss, and refit both sides.
  if (options.detect_steps) {
    const std::size_t w = options.step_window;
    auto refit = [&](WorkSegment& s) {
      const SegmentView v = view_of(s);
      s.fitted = has_two_distinct_indices(v);
      if (s.fitted) s.line = fit_segment(v, false).line;
    };
    auto line_away = [&](std::size_t first, std::size_t count, const ClockLine& whole) {
      if (count < 2 * w + 3) return whole;
      const SegmentView v =
          make_view(index.subspan(first, count), t_s.subspan(first, count), first);
      return has_two_distinct_indices(v) ? fit_segment(v, false).line : whole;
    };
    auto loss = [&](const ClockLine& line, std::size_t i) {
      const double r = t_s[i] - line.time_s(index[i]);
      if (options.delay_model == DelayModel::symmetric) {
        const double c = options.outlier_threshold_sigma * line.jitter_s;
        return std::min(r * r, c * c);
      }
      return r >= 0.0 ? r : -1e3 * r;  // below the envelope: (nearly) impossible
    };
    // Splits made while a fit still straddled a real step can be spurious: merge neighbours
    // whose jump is below what the search could have detected at all.
    for (std::size_t k = 1; k < work.size();) {
      WorkSegment& a = work[k - 1];
      const WorkSegment& b = work[k];
      if (b.reset_before || !a.fitted || !b.fitted) {
        ++k;
        continue;
      }
      const double at = index[b.first];
      const double jump = std::abs(b.line.time_s(at) - a.line.time_s(at));
      const double detectable = options.step_threshold_sigma *
                                std::max(a.line.jitter_s, b.line.jitter_s) *
                                std::sqrt(2.0 / static_cast<double>(w));
      if (jump >= detectable) {
        ++k;
        continue;
      }
      a.count += b.count;
      work.erase(work.begin() + static_cast<std::ptrdiff_t>(k));
      refit(work[k - 1]);
    }
    for (std::size_t k = 1; k < work.size(); ++k) {
      WorkSegment& a = work[k - 1];
      WorkSegment& b = work[k];
      if (b.reset_before || !a.fitted || !b.fitted) continue;
      const std::size_t p = b.first, end = b.first + b.count;
      const std::size_t lo = p - std::min(w, a.count - 1);  // both sides keep a sample
      const std::size_t hi = p + std::min(w, b.count - 1);
      const ClockLine before = line_away(a.first, lo - a.first, a.line);
      const ClockLine after = line_away(hi, end - hi, b.line);
      // cost(s): samples [lo, s) on `before`, [s, hi) on `after`.
      double cost = 0.0;
      for (std::size_t i = lo; i < hi; ++i) cost += loss(after, i);
      double best_cost = cost;
      std::size_t best = lo;
      for (std::size_t split = lo + 1; split <= hi; ++split) {
        cost += loss(before, split - 1) - loss(after, split - 1);
        if (cost < best_cost) {
          best_cost = cost;
          best = split;
        }
      }
      if (best == p) continue;
      a.count = best - a.first;
      b.first = best;
      b.count = end - best;
      refit(a);
      refit(b);
    }
  }

  ClockFit result;
  result.n_samples = n;
  std::size_t primary = work.size();
  for (std::size_t k = 0; k < work.size(); ++k) {
    if (work[k].fitted &&
        (primary == work.size() || work[k].line.n_used > work[primary].line.n_used)) {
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
    segment.index_first = index[s.first];  // indices do not decrease within a segment
    segment.index_last = index[s.first + s.count - 1];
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
  double resultant = 0.0;     // |mean exp(2 pi i f tau)| at the peak, 1 = perfectly regular
  double second = 0.0;        // best resultant outside the peak's main lobe
  double phase_cycles = 0.0;  // samples sit at f * tau = k + phase_cycles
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

// Nearest integer (ties to even) for |x| < 2^51, which slot numbers always are: adding and
// subtracting 1.5 * 2^52 rounds in the FPU's default mode. std::round is a library call on
// baseline x86-64, and this runs once or twice per sample.
double nearest_integer(double x) {
  constexpr double kShifter = 6755399441055744.0;  // 1.5 * 2^52
  return (x + kShifter) - kShifter;
}

// Times relative to the first sample: 1e9 s timestamps would waste the mantissa.
struct Times {
  const double* t;
  double t0;
  double operator[](std::size_t i) const { return t[i] - t0; }
};

// Least-squares clock line over assigned samples [lo, hi): tau = tau_c + period * (k - k_c).
struct LocalLine {
  double k_c = 0.0;
  double tau_c = 0.0;
  double period = 0.0;
  double inv_period = 0.0;
  double slot(double tau) const { return k_c + (tau - tau_c) * inv_period; }
  double residual(double tau, double k) const { return tau - (tau_c + period * (k - k_c)); }
};

// One pass, sums shifted by the window's first sample (small numbers, no cancellation).
LocalLine fit_local(const Times& tau, const std::vector<double>& k, std::size_t lo, std::size_t hi,
                    double fallback_period) {
  const double k0 = k[lo], tau0 = tau[lo];
  double s[2][4] = {};  // two lanes of {k, tau, k^2, k tau} sums
  auto add = [&](std::size_t lane, std::size_t i) {
    const double dk = k[i] - k0, dt = tau[i] - tau0;
    s[lane][0] += dk;
    s[lane][1] += dt;
    s[lane][2] += dk * dk;
    s[lane][3] += dk * dt;
  };
  std::size_t i = lo;
  for (; i + 2 <= hi; i += 2) {
    add(0, i);
    add(1, i + 1);
  }
  if (i < hi) add(0, i);
  const double sk = s[0][0] + s[1][0], st = s[0][1] + s[1][1];
  const double skk = s[0][2] + s[1][2], skt = s[0][3] + s[1][3];
  const double count = static_cast<double>(hi - lo);
  LocalLine line;
  const double mk = sk / count, mt = st / count;
  const double vkk = skk - sk * mk, vkt = skt - sk * mt;
  line.k_c = k0 + mk;
  line.tau_c = tau0 + mt;
  line.period = vkk > 0.0 ? vkt / vkk : fallback_period;
  line.inv_period = 1.0 / line.period;
  return line;
}

// First chunk of `length` samples with few gaps (span close to length periods); else the
// chunk with the shortest span.
std::size_t pick_chunk(const Times& tau, std::size_t n, std::size_t length, double period) {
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

// Times of a chunk relative to its first sample.
std::vector<double> chunk_times(const Times& tau, std::size_t start, std::size_t length) {
  std::vector<double> out(length);
  for (std::size_t i = 0; i < length; ++i) out[i] = tau[start + i] - tau[start];
  return out;
}

}  // namespace

InferredIndex infer_sample_indices(std::span<const double> t_s, const InferIndexOptions& options) {
  const std::size_t n = t_s.size();
  if (n < 3) {
    throw std::invalid_argument(kNotUniform + "need at least 3 timestamps, got " +
                                std::to_string(n));
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(t_s[i])) [[unlikely]] {
      throw std::invalid_argument(kNotUniform + "non-finite time at sample " + std::to_string(i));
    }
    if (i > 0 && !(t_s[i] > t_s[i - 1])) [[unlikely]] {
      throw std::invalid_argument(kNotUniform + "time does not increase at sample " +
                                  std::to_string(i) + " (" + to_string_g(t_s[i]) + " s after " +
                                  to_string_g(t_s[i - 1]) + " s)");
    }
  }
  const Times tau{t_s.data(), t_s[0]};

  // Period, first guess: median difference (ignores gaps while they are fewer than half).
  std::vector<double> buffer;
  const std::size_t d_stride = stride_for(n - 1, 65536);
  for (std::size_t i = 1; i < n; i += d_stride) buffer.push_back(tau[i] - tau[i - 1]);
  const double period_guess = median_inplace(buffer);

  // Arrival-phase periodogram over a first chunk: gaps do not disturb it, and it averages the
  // jitter of many samples instead of trusting single differences. Too little coherence, or a
  // rival peak nearly as strong, means too few samples to tell: look at more, then give up.
  constexpr std::size_t kMaxChunk = 1024;
  std::size_t chunk_len = std::min<std::size_t>(n, 256);
  std::size_t chunk = 0;
  PhasePeak peak;
  double df = 0.0, coherence_needed = 0.0;
  for (;;) {
    chunk = pick_chunk(tau, n, chunk_len, period_guess);
    const double span = tau[chunk + chunk_len - 1] - tau[chunk];
    const double f_lo = 1.0 / (1.3 * period_guess);
    const double f_hi = 1.0 / (0.55 * period_guess);
    // Grid fine enough that the phase error across the chunk stays below 0.1 cycle.
    df = std::max(0.2 / span, (f_hi - f_lo) / 65536.0);
    const auto grid = static_cast<std::size_t>(std::ceil((f_hi - f_lo) / df)) + 1;
    const auto guard = static_cast<std::size_t>(std::ceil(1.5 / (span * df)));
    const std::vector<double> chunk_tau = chunk_times(tau, chunk, chunk_len);
    peak = phase_periodogram(chunk_tau.data(), chunk_len, f_lo, df, grid, guard);
    // Random phases reach ~sqrt(ln(grid) / n); 4 / sqrt(n) keeps well clear of that.
    coherence_needed = std::min(0.5, 4.0 / std::sqrt(static_cast<double>(chunk_len)));
    const bool clear = peak.second < 0.75 * peak.resultant && peak.resultant >= coherence_needed;
    if (clear || chunk_len >= std::min(n, kMaxChunk)) break;
    chunk_len = std::min(n, chunk_len * 4);
  }
  if (peak.resultant < coherence_needed) {
    throw std::invalid_argument(kNotUniform + "no dominant period (phase coherence " +
                                to_string_g(peak.resultant) + " at " +
                                to_string_g(1.0 / peak.f_hz) + " s, needed " +
                                to_string_g(coherence_needed) + ")");
  }

  // Refine on a longer chunk around the first one, within the first peak's bin.
  const std::size_t fine_len = std::min<std::size_t>(n, std::max<std::size_t>(chunk_len, 2048));
  const std::size_t fine_start =
      std::min(n - fine_len, chunk > (fine_len - chunk_len) / 2 ? chunk - (fine_len - chunk_len) / 2
                                                                : std::size_t{0});
  {
    const double span = tau[fine_start + fine_len - 1] - tau[fine_start];
    double df_fine = 0.05 / span;
    auto grid = static_cast<std::size_t>(std::ceil(4.0 * df / df_fine)) + 1;
    if (grid > 4097) {
      grid = 4097;
      df_fine = 4.0 * df / 4096.0;
    }
    const std::vector<double> fine_tau = chunk_times(tau, fine_start, fine_len);
    peak = phase_periodogram(fine_tau.data(), fine_len, peak.f_hz - 2.0 * df, df_fine, grid, 0);
  }

  // Slots for the fine chunk from the periodogram, then iterate: line fit, reassign. The slot
  // numbers live in the output vector (the only per-sample storage) and are shifted to start
  // at 0 at the end.
  InferredIndex out;
  std::vector<double>& k = out.index;
  k.assign(n, 0.0);
  for (std::size_t i = fine_start; i < fine_start + fine_len; ++i) {
    k[i] = nearest_integer(peak.f_hz * (tau[i] - tau[fine_start]) - peak.phase_cycles);
  }
  for (int iteration = 0; iteration < 10; ++iteration) {
    const LocalLine line = fit_local(tau, k, fine_start, fine_start + fine_len, 1.0 / peak.f_hz);
    bool changed = false;
    for (std::size_t i = fine_start; i < fine_start + fine_len; ++i) {
      const double slot = nearest_integer(line.slot(tau[i]));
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
  for (std::size_t j = fine_start + fine_len; j < n;) {
    const std::size_t lo = j - std::min(j - fine_start, kWindow);
    const LocalLine line = fit_local(tau, k, lo, j, period0);
    const std::size_t end = std::min(n, j + kBlock);
    for (; j < end; ++j) k[j] = nearest_integer(line.slot(tau[j]));  // collisions: see below
  }
  for (std::size_t j = fine_start; j > 0;) {
    const std::size_t hi = j + std::min(n - j, kWindow);
    const LocalLine line = fit_local(tau, k, j, hi, period0);
    const std::size_t end = j > kBlock ? j - kBlock : 0;
    while (j > end) {
      --j;
      k[j] = nearest_integer(line.slot(tau[j]));
    }
  }

  // Check every sample against a line centred on its block (two-sided, so better than the
  // extrapolation that assigned it, and good with longer blocks), reassigning in place, until a
  // pass changes nothing; that pass's residuals are the statistics. Two samples in one slot
  // (one of them about half a period off, e.g. a rare long arrival delay) are resolved by the
  // neighbours: whichever moves to the free adjacent slot with the smaller residual moves, and
  // counts as ambiguous. After the first pass the rounding window is centred on the middle of
  // the arrival spread (midpoint of its 0.1% and 99.9% quantiles) rather than on the mean:
  // the same for symmetric jitter, but one-sided delays (mostly short, rarely long) then may
  // reach nearly a period instead of half a period minus their mean.
  constexpr std::size_t kCheckBlock = 512;
  std::size_t ambiguous = 0, collisions = 0, first_collision = 0;
  double worst = 0.0;
  const std::size_t jitter_stride = stride_for(n, kSubsample);
  double center_s = 0.0;  // residual at the middle of the rounding window
  for (int pass = 0; pass < 4; ++pass) {
    bool changed = false;
    double previous_old = 0.0;  // k[i - 1] before this pass touched it
    ambiguous = collisions = 0;
    worst = 0.0;
    buffer.clear();
    for (std::size_t b = 0; b < n; b += kCheckBlock) {
      const std::size_t e = std::min(n, b + kCheckBlock);
      // A window of kWindow samples centred on the block, shifted inwards at the ends.
      const std::size_t mid = (b + e) / 2;
      std::size_t lo = mid > kWindow / 2 ? mid - kWindow / 2 : 0;
      const std::size_t hi = std::min(n, lo + kWindow);
      lo = hi > kWindow ? std::min(lo, hi - kWindow) : 0;
      const LocalLine line = fit_local(tau, k, lo, hi, period0);
      for (std::size_t i = b; i < e; ++i) {
        const double old = k[i];
        double slot = nearest_integer(line.slot(tau[i] - center_s));
        if (i > 0 && slot <= k[i - 1]) [[unlikely]] {
          const double up = std::abs(line.residual(tau[i], k[i - 1] + 1.0) - center_s);
          const bool can_move_down = i < 2 || slot - 1.0 > k[i - 2];
          const double down =
              can_move_down ? std::abs(line.residual(tau[i - 1], slot - 1.0) - center_s) : kInf;
          if (std::min(up, down) > 0.75 * line.period) {
            if (collisions++ == 0) first_collision = i;
          } else if (down < up) {
            changed |= slot - 1.0 != previous_old;
            k[i - 1] = slot - 1.0;
          } else {
            slot = k[i - 1] + 1.0;
          }
          ++ambiguous;
        }
        changed |= slot != old;
        k[i] = slot;
        previous_old = old;
        const double residual = line.residual(tau[i], slot);
        const double periods = std::abs(residual - center_s) * line.inv_period;
        worst = std::max(worst, periods);
        ambiguous += periods > 0.45 ? 1 : 0;
        if (i % jitter_stride == 0) buffer.push_back(residual);
      }
    }
    if (pass == 0 && !buffer.empty()) {
      std::vector<double> sorted = buffer;
      const auto tail = static_cast<std::ptrdiff_t>(sorted.size() / 1000);
      std::nth_element(sorted.begin(), sorted.begin() + tail, sorted.end());
      const double low = sorted[static_cast<std::size_t>(tail)];
      std::nth_element(sorted.begin(), sorted.end() - 1 - tail, sorted.end());
      const double high = *(sorted.end() - 1 - tail);
      center_s = 0.5 * (low + high);
      changed |= std::abs(center_s) > 0.02 * period0;
    }
    if (!changed) break;
  }
  for (std::size_t i = 1; i < n && collisions == 0; ++i) {
    if (k[i] <= k[i - 1]) {
      collisions = 1;
      first_collision = i;
    }
  }
  if (collisions > 0) {
    throw std::invalid_argument(kNotUniform + "samples " + std::to_string(first_collision - 1) +
                                " and " + std::to_string(first_collision) +
                                " fall into the same slot of period " + to_string_g(period0) +
                                " s (" + std::to_string(collisions) + " such collisions)");
  }
  const LocalLine global = fit_local(tau, k, 0, n, period0);
  out.period_s = global.period;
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
  // Sustained skipping (as opposed to a few dropouts, however long): within any kWindow
  // consecutive samples, the share of steps that skip slots.
  std::size_t skipping = 0;
  for (std::size_t i = 1; i < n; ++i) {
    skipping += k[i] - k[i - 1] > 1.0 ? 1 : 0;
    if (i > kWindow) skipping -= k[i - kWindow] - k[i - kWindow - 1] > 1.0 ? 1 : 0;
    const std::size_t steps = std::min(i, kWindow);
    if (steps >= std::min(n - 1, kWindow) &&
        static_cast<double>(skipping) >
            options.max_local_skip_fraction * static_cast<double>(steps)) [[unlikely]] {
      throw std::invalid_argument(
          kNotUniform + std::to_string(skipping) + " of the " + std::to_string(steps) +
          " steps before sample " + std::to_string(i) + " skip slots of period " +
          to_string_g(global.period) + " s; the rate changes or the stream is irregular");
    }
  }
  const double k_first = k[0];
  for (std::size_t i = 0; i < n; ++i) {
    out.n_gaps += i > 0 && k[i] - k[i - 1] > 1.0 ? 1 : 0;
    k[i] -= k_first;
  }
  out.jitter_s = buffer.empty() ? 0.0 : mad_sigma(buffer, median(buffer));
  return out;
}

}  // namespace sweepbench::dsp
