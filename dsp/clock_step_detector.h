// Internal to dsp/clock_*.cpp: the clock-step (time jump) detector that rides along the
// full-data passes of fit_symmetric and fit_one_sided. Method and measured detection limits:
// dsp/clock_fit.h, "Steps". Users include dsp/clock_model.h.
#pragma once

#include <algorithm>
#include <cstddef>
#include <optional>
#include <utility>
#include <vector>

#include "dsp/clock_fit.h"
#include "dsp/clock_fit_internal.h"

namespace sweepbench::dsp::clock_detail {

// Finds where residuals change level (the first sample after each step), fed one residual at a
// time in sample order so it can ride along the fitting pass (method: dsp/clock_fit.h, "Steps").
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
              const ClockFitOptions& options);
  static bool worthwhile(std::size_t n, std::size_t w) { return n >= 4 * w; }

  // The next `count` (<= kBlock) residuals, in sample order.
  void add_block(const double* r, std::size_t count);

  // After all n residuals. Positions of steps; `complete` false if the provisional threshold
  // was not below the final one or too many positions exceeded it (finish_scan then rescans).
  std::vector<std::size_t> finish(const SegmentView& v, const Line& line,
                                  std::vector<double>& buffer, bool& complete);

  // The threshold (in window-sum units) finish() settled on; for a rescan.
  double final_threshold() const { return final_threshold_; }
  // For a rescan: keep positions above `level` (a previous final threshold), without limit.
  void rescan_storing_above(double level) {
    store_above_ = level;
    max_hits_ = n_;
  }

 private:
  double clip(double r) const { return std::clamp(r - center_, -half_range_, half_range_); }

  // Positions of the peaks of the runs of consecutive stored positions above `threshold`.
  std::vector<std::size_t> peaks_above(double threshold) const;
  // The split within +-W of `peak` minimising the two-level squared error of the clipped
  // residuals, kept at least W from either end.
  std::size_t refine(std::size_t peak, const SegmentView& v, const Line& line,
                     std::vector<double>& buffer) const;
  // D(j) * W = diff: keep it if above the storage level, and every spread_stride-th for the
  // spread estimate. Both are rare, so the bookkeeping stays off the fast path.
  void evaluate(std::size_t j, double diff);
  [[gnu::noinline]] void store_hit(std::size_t j, double d);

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

// A scanner for residuals of `v` from `line`, its center and scale taken from the subsample;
// nullopt when the segment is too short (< 4 W samples) or the residuals have no scale.
std::optional<JumpScanner> make_scanner(const SegmentView& v, const Subsample& sub,
                                        const Line& line, const ClockFitOptions& options,
                                        std::vector<double>& buffer);

// Steps from a scanner that rode along a pass with residuals from scan_line. Rescans (one more
// pass) from final_line if that moved by more than moved_tolerance_s, or if the scanner's
// provisional threshold turned out too high.
std::vector<std::size_t> finish_scan(std::optional<JumpScanner>& scanner, const SegmentView& v,
                                     const Subsample& sub, const Line& scan_line,
                                     const Line& final_line, double moved_tolerance_s,
                                     const ClockFitOptions& options, std::vector<double>& buffer);

}  // namespace sweepbench::dsp::clock_detail
