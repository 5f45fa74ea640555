// Internal to dsp/clock_*.cpp: what the clock-fit subjects (symmetric fit, one-sided fit, step
// detector, segmentation, index inference) share. Not part of the dsp/ interface; users
// include dsp/clock_model.h.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "dsp/clock_fit.h"
#include "dsp/robust_stats.h"

namespace sweepbench::dsp::clock_detail {

inline constexpr double kInf = std::numeric_limits<double>::infinity();
// The robust start iterates on an evenly strided copy of at most this many points (it fits in
// cache); the reported median and jitter come from it too (~1% relative precision).
inline constexpr std::size_t kSubsample = 8192;
// Points behind internal scales (weights, clip ranges, candidate bands): 2% is plenty there.
inline constexpr std::size_t kQuickSubsample = 4096;
// Full-data passes run in blocks: a call-free loop computes residuals and block-local sums
// (which stay in registers, and add up pairwise-accurately), then the rarer bookkeeping runs
// over the block's residuals.
inline constexpr std::size_t kBlock = 512;

// %.9g: enough digits to tell seconds apart in error messages.
inline std::string to_string_g(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

// Stride that leaves at most max_points of n (max_points == 0: all of them).
inline std::size_t stride_for(std::size_t n, std::size_t max_points) {
  return max_points == 0 || n <= max_points ? 1 : (n + max_points - 1) / max_points;
}

// Calls add(lane, k) for k = 0 .. count - 1 with lane alternating 0, 1: two interleaved lanes
// of partial sums break the addition latency chain, and the compiler packs them into vector
// registers. The order of additions per lane is fixed, so results are reproducible.
template <typename Add>
inline void for_each_two_lanes(std::size_t count, Add&& add) {
  std::size_t k = 0;
  for (; k + 2 <= count; k += 2) {
    add(0, k);
    add(1, k + 1);
  }
  if (k < count) add(0, k);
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
  // The resolution of the stored times: residuals below a few of these are rounding, not
  // jitter (times exact to the nanosecond, as IIO timestamps are, leave ~1e-15 s at t ~ 10 s).
  double rounding_s() const {
    return 4.0 * std::numeric_limits<double>::epsilon() *
           std::max(std::abs(t[0]), std::abs(t[n - 1]));
  }
};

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

// At most kSubsample evenly spaced points of `v`, always including its last (so the subsample
// spans the segment). Defined in clock_fit_symmetric.cpp.
Subsample gather(const SegmentView& v);

// The robust line both fits start from, on a subsample view `sv`: median of long-baseline pair
// slopes and median intercept, then Tukey-biweight IRLS with cut-off threshold_sigma * sigma to
// convergence (change below 5% of the statistical uncertainty). `sigma` receives the MAD-based
// residual scale it settled on (0 when the line is exact: residuals at or below rounding_s,
// the resolution of the stored times). Defined in clock_fit_symmetric.cpp.
Line robust_line(const SegmentView& sv, double threshold_sigma, double rounding_s,
                 double& sigma, std::vector<double>& buffer);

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

inline constexpr auto kKeepAll = [](std::size_t, double) { return true; };

// The largest |a(x) - b(x)| over the segment (a line difference peaks at an end).
inline double max_line_gap(const SegmentView& v, const Line& a, const Line& b) {
  const double x0 = v.x(0), x1 = v.x(v.n - 1);
  return std::max(std::abs(a.at(x0) - b.at(x0)), std::abs(a.at(x1) - b.at(x1)));
}

// Receives each block of residuals of a full-data pass, in order (JumpScanner, or nothing).
struct NoSink {
  void add_block(const double*, std::size_t) {}
};

// One segment's fit, as fit_symmetric and fit_one_sided return it.
struct SegmentFit {
  ClockLine line;
  Line local;                      // the same line in the SegmentView's coordinates
  std::vector<std::size_t> jumps;  // time jumps found (positions in the segment), if asked
};

// The geometric part of a ClockLine: `line` (in v's coordinates) in absolute terms.
inline void finish_line(const SegmentView& v, const Line& line, ClockLine& out) {
  out.index_ref = v.index_ref;
  out.t_origin_s = v.t_origin;
  out.offset_from_origin_s = line.a;
  out.offset_s = v.t_origin + line.a;
  out.period_s = line.b;
}

// Per-segment fits (see dsp/clock_fit.h for the models, their uncertainties and costs). With
// want_jumps, SegmentFit::jumps holds the time jumps the step detector found in the segment's
// residuals. Need at least two distinct indices in `v`.
SegmentFit fit_symmetric(const SegmentView& v, const ClockFitOptions& options, bool want_jumps,
                         std::vector<double>& buffer);  // clock_fit_symmetric.cpp
SegmentFit fit_one_sided(const SegmentView& v, const ClockFitOptions& options, bool want_jumps,
                         std::vector<double>& buffer);  // clock_fit_one_sided.cpp

}  // namespace sweepbench::dsp::clock_detail
