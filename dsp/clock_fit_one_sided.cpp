// The one-sided (lower-envelope) clock fit: the line below every kept point that minimises the
// sum of residuals, with trimming of "earlier than possible" points and empirical
// uncertainties (see dsp/clock_fit.h, "Delay models").
#include <algorithm>
#include <cmath>
#include <optional>
#include <utility>
#include <vector>

#include "dsp/clock_fit_internal.h"
#include "dsp/clock_step_detector.h"
#include "dsp/robust_stats.h"

namespace sweepbench::dsp::clock_detail {
namespace {

// About this many points nearest the line go into the hull (see find_envelope).
constexpr std::size_t kEnvelopeCandidates = 16384;
// Rank of the residual that estimates the delay density at the minimum.
constexpr std::size_t kEnvelopeRank = 32;
// 1-sigma (RMS) errors in units of that gap, from simulation (see dsp/clock_fit.h).
constexpr double kEnvelopeOffsetGaps = 3.0;
constexpr double kEnvelopePeriodGaps = 5.0;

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
    for_each_two_lanes(count, [&](std::size_t l, std::size_t k) {
      const double x = v.x(first + k);
      const double r = v.y(first + k) - line.at(x);
      r_block[k] = r;
      x_block[k] = x;
      sr[l] += r;
      sr2[l] += r * r;
      sxr[l] += x * r;
      sx[l] += x;
      sx2[l] += x * x;
    });
    out.sum_r += sr[0] + sr[1];
    out.sum_r2 += sr2[0] + sr2[1];
    out.sum_xr += sxr[0] + sxr[1];
    out.sum_x += sx[0] + sx[1];
    out.sum_x2 += sx2[0] + sx2[1];
    // Branch-free: a data-dependent branch taken a few percent of the time costs more than
    // the stores.
    std::size_t n_picked = 0;
    for (std::size_t k = 0; k < count; ++k) {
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

// How many of the lowest points to set aside: one_sided_trim_fraction of n, at least one if
// the fraction is > 0, and never so many that fewer than two remain.
std::size_t trim_count(const ClockFitOptions& options, std::size_t n) {
  std::size_t n_trim = 0;
  if (options.one_sided_trim_fraction > 0.0 && n > 2) {
    n_trim = static_cast<std::size_t>(
        std::ceil(options.one_sided_trim_fraction * static_cast<double>(n)));
    n_trim = std::clamp<std::size_t>(n_trim, 1, n - 2);
  }
  return n_trim;
}

// The envelope of a segment and the scan that proves it: the last scan (its line, band and
// candidates), the trimmed candidates and, if asked, the step scanner with the line it ran on.
struct Envelope {
  EnvelopeScan scan;
  std::vector<std::size_t> excluded;  // candidate indices
  Line scan_line, line, jump_line;
  double band = kInf;
  std::optional<JumpScanner> scanner;
};

// Only points near the line can support the envelope: hull the candidates within `band` of
// the scan line, and accept the result when it is within `band` of the scan line across the
// whole segment, which proves every other point lies above it. The first scan trims relative
// to the robust line `base` (gross early points), the next relative to the first envelope
// (subtle ones, which sit on it). The scan expected to be the last also carries the step
// search. At most 8 passes.
Envelope find_envelope(const SegmentView& v, const Subsample& sub, const Line& base,
                       std::size_t n_trim, const ClockFitOptions& options, bool want_jumps,
                       std::vector<double>& buffer) {
  const SegmentView sv = sub.view();
  // Candidate bands: generous while the scan line is the robust line (its slope is only as
  // good as the subsample), tight once it is an envelope; always holding the trimmed points.
  const double nd = static_cast<double>(v.n);
  const double trim_share = 4.0 * static_cast<double>(n_trim) / nd;
  const double first_fraction = std::max(static_cast<double>(kEnvelopeCandidates) / nd, trim_share);
  const double later_fraction =
      std::max(static_cast<double>(kEnvelopeCandidates / 8) / nd, trim_share);

  Envelope e;
  e.scan_line = e.line = e.jump_line = base;
  NoSink no_sink;
  const int expected_last = n_trim == 0 ? 0 : 1;
  double fraction = first_fraction;
  for (int pass = 0; pass < 8; ++pass) {
    e.band = fraction >= 1.0 ? kInf : residual_quantile(sv, e.scan_line, fraction, buffer);
    if (want_jumps && pass == expected_last) {
      e.scanner = make_scanner(v, sub, e.scan_line, options, buffer);
      e.jump_line = e.scan_line;
    }
    if (pass == expected_last && e.scanner) {
      envelope_scan(v, e.scan_line, e.band, e.scan, *e.scanner);
    } else {
      envelope_scan(v, e.scan_line, e.band, e.scan, no_sink);
    }
    if (e.scan.candidates.size() <= n_trim) {  // the subsample's quantile fell short: widen
      fraction = std::min(1.0, 4.0 * fraction);
      continue;
    }
    e.excluded = lowest_candidates(e.scan, n_trim);
    e.line = hull_line(e.scan, e.excluded, mean_x_without(e.scan, e.excluded, v.n));
    if ((pass > 0 || n_trim == 0) && max_line_gap(v, e.line, e.scan_line) <= e.band) break;
    e.scan_line = e.line;
    fraction = later_fraction;
  }
  return e;
}

// Trimming a fixed count also drops genuine lowest points and lifts (and may tilt) the
// envelope by about that many gaps. Put back trimmed points within (still excluded + 3) gaps
// below the envelope and refit, until nothing changes (at most 16 rounds): only points clearly
// earlier than the envelope of the others stay out. Returns the final envelope gap (s).
double reinstate_trimmed(Envelope& e, const SegmentView& v, std::vector<double>& buffer) {
  double gap_s = envelope_gap(e.scan, e.line, e.excluded, buffer);
  for (int round = 0; round < 16 && !e.excluded.empty(); ++round) {
    const double keep_above = -(static_cast<double>(e.excluded.size()) + 3.0) * gap_s;
    std::vector<std::size_t> still;
    for (std::size_t k : e.excluded) {
      if (e.scan.residual(k, e.line) < keep_above) still.push_back(k);
    }
    if (still.size() == e.excluded.size()) break;
    const Line reinstated = hull_line(e.scan, still, mean_x_without(e.scan, still, v.n));
    if (max_line_gap(v, reinstated, e.scan_line) > e.band) break;  // would need a wider scan
    e.line = reinstated;
    e.excluded = std::move(still);
    gap_s = envelope_gap(e.scan, e.line, e.excluded, buffer);
  }
  return gap_s;
}

// The ClockLine of envelope `e` with gap gap_s: counts, RMS residual, median and jitter (from
// the subsample, trimmed points left out) and the empirical uncertainties.
void envelope_statistics(const Envelope& e, const SegmentView& v, const Subsample& sub,
                         double gap_s, std::vector<double>& buffer, ClockLine& out) {
  const SegmentView sv = sub.view();
  finish_line(v, e.line, out);
  out.n_used = v.n - e.excluded.size();
  out.n_outliers = e.excluded.size();
  double sum_r2 = e.scan.sum_squares(e.line, v.n);
  std::vector<std::size_t> excluded_positions;
  for (std::size_t k : e.excluded) {
    sum_r2 -= e.scan.residual(k, e.line) * e.scan.residual(k, e.line);
    excluded_positions.push_back(e.scan.candidates[k].position);
  }
  out.residual_rms_s = std::sqrt(std::max(0.0, sum_r2) / static_cast<double>(out.n_used));
  const auto [center, jitter] =
      residual_location_scale(sv, e.line, kSubsample, buffer, [&](std::size_t k, double) {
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
}

}  // namespace

SegmentFit fit_one_sided(const SegmentView& v, const ClockFitOptions& options, bool want_jumps,
                         std::vector<double>& buffer) {
  // A robust line first: it ranks points for trimming and for the hull candidates.
  const Subsample sub = gather(v);
  double sigma = 0.0;
  const Line base = robust_line(sub.view(), options.outlier_threshold_sigma, v.rounding_s(), sigma, buffer);

  Envelope e = find_envelope(v, sub, base, trim_count(options, v.n), options, want_jumps, buffer);
  const double gap_s = reinstate_trimmed(e, v, buffer);

  SegmentFit fit;
  envelope_statistics(e, v, sub, gap_s, buffer, fit.line);
  fit.local = e.line;
  if (want_jumps) {
    fit.jumps = finish_scan(e.scanner, v, sub, e.jump_line, e.line, 0.25 * fit.line.jitter_s,
                            options, buffer);
  }
  return fit;
}

}  // namespace sweepbench::dsp::clock_detail
