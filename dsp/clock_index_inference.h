// Sample-index inference: integer sample indices for a stream that comes with timestamps only
// (CSV files), so that it can be given to fit_clock (dsp/clock_fit.h). Users include
// dsp/clock_model.h. Errors: std::invalid_argument naming what is wrong. Pure: no I/O, no
// threads, no globals.
#pragma once

#include <cstddef>
#include <span>
#include <vector>

namespace sweepbench::dsp {

struct InferIndexOptions {
  // A sample whose residual from the local clock line exceeds 0.45 period is ambiguous
  // (it might belong to the neighbouring slot); more than this fraction rejects the stream.
  double max_ambiguous_fraction = 0.01;
  // More lost than this fraction of the slots: the stream is more likely slower than it looks.
  double max_lost_fraction = 0.5;
  // Within any 1024 consecutive samples, more than this fraction of the steps skipping slots is
  // sustained loss (a rate change, an irregular stream), not a dropout.
  double max_local_skip_fraction = 0.5;
};

struct InferredIndex {
  std::vector<double> index;            // integer-valued, index[0] = 0, strictly increasing
  double period_s = 0.0;                // least-squares period over the whole stream
  std::size_t n_lost = 0;               // empty slots between the first and the last sample
  std::size_t n_gaps = 0;               // runs of consecutive empty slots
  double jitter_s = 0.0;                // 1.4826 * MAD of residuals from the local clock lines
  double worst_residual_periods = 0.0;  // max |residual| / period: margin to 0.5 (ambiguity)
};

// Sample indices for a stream that comes with timestamps only (CSV files). Estimates the period
// (median of differences, then a periodogram of the arrival phases over a first chunk, which
// gaps do not disturb), then assigns each sample the slot nearest its time on a clock line
// fitted to the ~1000 samples already assigned next to it (cumulative, so single differences
// never decide), and re-checks every sample against a line centred on it until nothing
// changes. Tested: arrival jitter up to +-40% of the period (uniform) with gaps of 1000
// periods, +-4% with gaps of 20000; drift and slow wander (+-5 ppm) are tracked. The rounding
// window is centred on the middle of the arrival spread, so one-sided delays may approach a
// period; two samples in one slot are resolved by moving the worse one into a free neighbour
// slot (counted as ambiguous). O(N); only the output is per-sample storage.
// Throws std::invalid_argument("timestamps are not a uniform stream: ...") when times do not
// increase or are not finite, no period dominates, samples fall between slots or two into one,
// too many slots are empty, or slots are skipped persistently (a rate change).
InferredIndex infer_sample_indices(std::span<const double> t_s,
                                   const InferIndexOptions& options = {});

}  // namespace sweepbench::dsp
