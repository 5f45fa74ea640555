// Segmentation: fit_clock splits a stream at counter resets and detected time jumps, refines
// and merges the boundaries, fits every segment (dsp/clock_fit.h, "Steps") and picks the
// primary line; ClockFit::time_s evaluates the segmented model.
#include <algorithm>
#include <cmath>
#include <span>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "dsp/clock_fit.h"
#include "dsp/clock_fit_internal.h"
#include "dsp/robust_stats.h"

namespace sweepbench::dsp {
namespace {

using clock_detail::kInf;
using clock_detail::Line;
using clock_detail::SegmentFit;
using clock_detail::SegmentView;
using clock_detail::to_string_g;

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

// The input stream and options, and the per-segment fit they select; one scratch buffer is
// shared by all fits.
struct Stream {
  std::span<const double> index, t_s;
  const ClockFitOptions& options;
  std::vector<double> buffer;

  SegmentView view(std::size_t first, std::size_t count) const {
    return make_view(index.subspan(first, count), t_s.subspan(first, count), first);
  }
  SegmentView view(const WorkSegment& s) const { return view(s.first, s.count); }
  SegmentFit fit(const SegmentView& v, bool want_jumps) {
    return options.delay_model == DelayModel::symmetric
               ? clock_detail::fit_symmetric(v, options, want_jumps, buffer)
               : clock_detail::fit_one_sided(v, options, want_jumps, buffer);
  }
};

// Counter resets split the stream before any fitting.
std::vector<WorkSegment> split_at_resets(const std::vector<std::size_t>& resets, std::size_t n) {
  std::vector<WorkSegment> work;
  work.push_back({0, 0, false, false, {}, false});
  for (std::size_t i : resets) {
    work.back().count = i - work.back().first;
    work.push_back({i, 0, true, false, {}, false});
  }
  work.back().count = n - work.back().first;
  return work;
}

// Fit, look for time jumps in the residuals, split, refit the pieces; a few rounds suffice
// (a step hidden by a neighbouring one shows once they are apart). Segments with a single
// distinct index are left unfitted (they borrow a period later).
void split_at_time_jumps(std::vector<WorkSegment>& work, Stream& stream) {
  constexpr int kMaxRounds = 8;
  for (int round = 0; round < kMaxRounds; ++round) {
    bool split = false;
    std::vector<WorkSegment> next;
    for (WorkSegment& s : work) {
      if (s.settled) {
        next.push_back(std::move(s));
        continue;
      }
      const SegmentView v = stream.view(s);
      if (!has_two_distinct_indices(v)) {
        s.settled = true;  // fitted later with a borrowed period
        next.push_back(std::move(s));
        continue;
      }
      SegmentFit fit = stream.fit(v, stream.options.detect_steps && round + 1 < kMaxRounds);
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
}

void refit(WorkSegment& s, Stream& stream) {
  const SegmentView v = stream.view(s);
  s.fitted = has_two_distinct_indices(v);
  if (s.fitted) s.line = stream.fit(v, false).line;
}

// Splits made while a fit still straddled a real step can be spurious: merge neighbours
// whose jump is below what the search could have detected at all.
void merge_undetectable_splits(std::vector<WorkSegment>& work, Stream& stream) {
  const std::size_t w = stream.options.step_window;
  for (std::size_t k = 1; k < work.size();) {
    WorkSegment& a = work[k - 1];
    const WorkSegment& b = work[k];
    if (b.reset_before || !a.fitted || !b.fitted) {
      ++k;
      continue;
    }
    const double at = stream.index[b.first];
    const double jump = std::abs(b.line.time_s(at) - a.line.time_s(at));
    const double detectable = stream.options.step_threshold_sigma *
                              std::max(a.line.jitter_s, b.line.jitter_s) *
                              std::sqrt(2.0 / static_cast<double>(w));
    if (jump >= detectable) {
      ++k;
      continue;
    }
    a.count += b.count;
    work.erase(work.begin() + static_cast<std::ptrdiff_t>(k));
    refit(work[k - 1], stream);
  }
}

// The line of samples [first, first + count), away from a boundary; `whole` (the segment's
// line) when that is too short to fit.
ClockLine line_away(std::size_t first, std::size_t count, const ClockLine& whole, Stream& stream) {
  if (count < 2 * stream.options.step_window + 3) return whole;
  const SegmentView v = stream.view(first, count);
  return has_two_distinct_indices(v) ? stream.fit(v, false).line : whole;
}

// The model's own loss of sample i on `line`: clipped squares (symmetric), or the delay above
// the envelope with points below it (nearly) impossible (one_sided).
double boundary_loss(const ClockLine& line, std::size_t i, const Stream& stream) {
  const double r = stream.t_s[i] - line.time_s(stream.index[i]);
  if (stream.options.delay_model == DelayModel::symmetric) {
    const double c = stream.options.outlier_threshold_sigma * line.jitter_s;
    return std::min(r * r, c * c);
  }
  return r >= 0.0 ? r : -1e3 * r;  // below the envelope: (nearly) impossible
}

// A boundary found on residuals of a fit that straddled the step can be off by a few
// samples, and for one_sided a few samples on the wrong side of a step down are
// "impossible" early points that drag the envelope down. So refine each time-jump boundary
// within +-W, using lines fitted away from it and the model's own loss, and refit both sides.
void refine_boundaries(std::vector<WorkSegment>& work, Stream& stream) {
  const std::size_t w = stream.options.step_window;
  for (std::size_t k = 1; k < work.size(); ++k) {
    WorkSegment& a = work[k - 1];
    WorkSegment& b = work[k];
    if (b.reset_before || !a.fitted || !b.fitted) continue;
    const std::size_t p = b.first, end = b.first + b.count;
    const std::size_t lo = p - std::min(w, a.count - 1);  // both sides keep a sample
    const std::size_t hi = p + std::min(w, b.count - 1);
    const ClockLine before = line_away(a.first, lo - a.first, a.line, stream);
    const ClockLine after = line_away(hi, end - hi, b.line, stream);
    // cost(s): samples [lo, s) on `before`, [s, hi) on `after`.
    double cost = 0.0;
    for (std::size_t i = lo; i < hi; ++i) cost += boundary_loss(after, i, stream);
    double best_cost = cost;
    std::size_t best = lo;
    for (std::size_t split = lo + 1; split <= hi; ++split) {
      cost += boundary_loss(before, split - 1, stream) - boundary_loss(after, split - 1, stream);
      if (cost < best_cost) {
        best_cost = cost;
        best = split;
      }
    }
    if (best == p) continue;
    a.count = best - a.first;
    b.first = best;
    b.count = end - best;
    refit(a, stream);
    refit(b, stream);
  }
}

// The fitted segment using most samples (the first of equals); work.size() if none is fitted.
std::size_t primary_of(const std::vector<WorkSegment>& work) {
  std::size_t primary = work.size();
  for (std::size_t k = 0; k < work.size(); ++k) {
    if (work[k].fitted &&
        (primary == work.size() || work[k].line.n_used > work[primary].line.n_used)) {
      primary = k;
    }
  }
  return primary;
}

// Segments too short to fit a period take the nominal (else the primary) period and fit
// only their offset (the median), with the primary's jitter (0 without one).
void fit_borrowed_periods(std::vector<WorkSegment>& work, std::size_t primary, Stream& stream) {
  for (WorkSegment& s : work) {
    if (s.fitted) continue;
    const SegmentView v = stream.view(s);
    const double period = stream.options.nominal_period_s ? *stream.options.nominal_period_s
                                                          : work[primary].line.period_s;
    std::vector<double>& buffer = stream.buffer;
    buffer.clear();
    for (std::size_t i = 0; i < v.n; ++i) buffer.push_back(v.y(i) - period * v.x(i));
    clock_detail::finish_line(v, Line{median_inplace(buffer), period}, s.line);
    s.line.n_used = v.n;
    s.line.period_borrowed = true;
    const double jitter = primary < work.size() ? work[primary].line.jitter_s : 0.0;
    s.line.jitter_s = jitter;
    s.line.offset_uncertainty_s = jitter / std::sqrt(static_cast<double>(v.n));
    s.line.period_uncertainty_s = kInf;
    s.fitted = true;
  }
}

// The result from fitted segments: drift against the nominal (else primary) period, the
// segments, the steps between them, and the primary line.
ClockFit assemble(std::vector<WorkSegment>& work, std::size_t primary, const Stream& stream) {
  const std::span<const double> index = stream.index;
  ClockFit result;
  result.n_samples = index.size();
  const double reference_period_s = stream.options.nominal_period_s
                                        ? *stream.options.nominal_period_s
                                        : work[primary].line.period_s;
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
  const std::vector<std::size_t> resets = validate(index, t_s, options);
  Stream stream{index, t_s, options, {}};
  stream.buffer.reserve(clock_detail::kSubsample + 1);
  std::vector<WorkSegment> work = split_at_resets(resets, index.size());
  split_at_time_jumps(work, stream);
  if (options.detect_steps) {
    merge_undetectable_splits(work, stream);
    refine_boundaries(work, stream);
  }
  std::size_t primary = primary_of(work);
  if (primary == work.size() && !options.nominal_period_s) {
    throw std::invalid_argument(
        "fit_clock: no segment has two distinct indices and no nominal_period_s was given");
  }
  fit_borrowed_periods(work, primary, stream);
  if (primary == work.size()) primary = 0;
  return assemble(work, primary, stream);
}

}  // namespace sweepbench::dsp
