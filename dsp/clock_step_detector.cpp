// The clock-step (time jump) detector: JumpScanner and the scan that finishes it. Interface:
// dsp/clock_step_detector.h; method and measured limits: dsp/clock_fit.h, "Steps".
#include "dsp/clock_step_detector.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <optional>
#include <utility>
#include <vector>

#include "dsp/robust_stats.h"

namespace sweepbench::dsp::clock_detail {

JumpScanner::JumpScanner(std::size_t n, std::size_t w, double center_s, double scale_s,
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

void JumpScanner::add_block(const double* r, std::size_t count) {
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

std::vector<std::size_t> JumpScanner::finish(const SegmentView& v, const Line& line,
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
  for (std::size_t p : peaks_above(threshold)) {
    const std::size_t best = refine(p, v, line, buffer);
    if (jumps.empty() || best >= jumps.back() + w_) jumps.push_back(best);
  }
  return jumps;
}

std::vector<std::size_t> JumpScanner::peaks_above(double threshold) const {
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
  return peaks;
}

std::size_t JumpScanner::refine(std::size_t peak, const SegmentView& v, const Line& line,
                                std::vector<double>& buffer) const {
  const std::size_t from = peak - w_;
  const std::size_t to = std::min(n_, peak + w_);
  buffer.clear();
  double total = 0.0, total2 = 0.0;
  for (std::size_t k = from; k < to; ++k) {
    buffer.push_back(clip(line.residual(v, k)));
    total += buffer.back();
    total2 += buffer.back() * buffer.back();
  }
  double left = 0.0, left2 = 0.0, best_cost = kInf;
  std::size_t best = peak;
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
  return std::clamp(best, w_, n_ - w_);
}

void JumpScanner::evaluate(std::size_t j, double diff) {
  if (std::abs(diff) > store_above_) [[unlikely]]
    store_hit(j, std::abs(diff));
  if (--until_spread_ == 0) [[unlikely]] {
    spread_.push_back(diff);
    until_spread_ = spread_stride_;
  }
}

void JumpScanner::store_hit(std::size_t j, double d) {
  if (hits_.size() < max_hits_) {
    hits_.emplace_back(j, d);
  } else {
    overflow_ = true;
  }
}

namespace {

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

}  // namespace

std::optional<JumpScanner> make_scanner(const SegmentView& v, const Subsample& sub,
                                        const Line& line, const ClockFitOptions& options,
                                        std::vector<double>& buffer) {
  if (!JumpScanner::worthwhile(v.n, options.step_window)) return std::nullopt;
  const auto [center, scale] = jump_center_scale(sub, line, buffer);
  if (!(scale > 0.0)) return std::nullopt;
  return JumpScanner(v.n, options.step_window, center, scale, options);
}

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

}  // namespace sweepbench::dsp::clock_detail
