// Clock model: the host time of every sample of a nominally uniform stream, fitted from the
// stream's (sample index, host timestamp) pairs (DESIGN.md "Time": the analysis uses model
// times, never raw arrival times).
//
// Model, per segment (see Steps):
//   t_s(index) = offset_s + period_s * (index - index_ref)
// index_ref is the mean index of the segment's samples, so offset_s and period_s are
// uncorrelated estimates and offset_uncertainty_s is the smallest the model can give. Times may
// be large (CLOCK_MONOTONIC or Unix seconds ~1e9 s) or small: fits work on index - index_ref and
// t - t_origin_s (the segment's first timestamp); at 1e9 s a double resolves 0.12 us, which then
// limits the inputs and time_s() alike.
//
// Delay models (ClockFitOptions::delay_model):
//   symmetric  timestamp = true time + zero-mean jitter (strobe/interrupt stamps). Tukey
//              biweight M-estimate by iteratively reweighted least squares, scale
//              sigma = 1.4826 * MAD of the residuals; points beyond outlier_threshold_sigma *
//              sigma get weight zero and are counted as outliers. 1-sigma uncertainties use the
//              M-estimator sandwich formula, so they stay honest for non-Gaussian jitter.
//   one_sided  timestamp = true time + latency, latency >= its minimum (arrival over USB,
//              serial, network). The model is the lower envelope: the line minimising the sum
//              of residuals while lying below every kept point, i.e. the lower-convex-hull edge
//              above the mean index (O(N)). Its error shrinks like 1/N, not 1/sqrt(N). Rare
//              points earlier than the envelope would pull it down: the lowest
//              one_sided_trim_fraction of points (at least one when the fraction is > 0) are
//              excluded and counted as outliers, which lifts the envelope by about that
//              quantile of the delays (1e-4 * mean delay for exponential delays).
//              Uncertainties are empirical: g = (k-th smallest residual)/k (k = 32) estimates
//              the mean gap between the lowest delays, 1/(density at the minimum * N), and
//                offset_uncertainty_s = sqrt(1 + n_trimmed^2) * g
//                period_uncertainty_s = 2 * g / (index span / 2)
//              (constants from simulation with exponential delays: RMS error, bias included,
//              since envelope errors are one-signed: the envelope is never below the truth).
//
// Fixed latency: no fit can separate a constant latency from the offset. offset_s is the
// timestamp a sample would get with the mean (symmetric) or minimum (one_sided) delay; the
// bench's known transport/filter latency is subtracted outside this module.
//
// Steps: a stream can break: the device counter resets (index decreases), or host time jumps
// relative to the index (clock step, stream dropped and resumed with a host-side counter).
// A decrease of the index always starts a new segment (counter_reset). Time jumps are found
// as change points of the residuals of a first fit: the difference of the means of the W
// residuals before and after each sample (residuals clipped at the outlier threshold), compared
// with its own noise (step_threshold_sigma); the location is refined by least squares within
// the window. Segments are refitted and searched again until no step is found. A step needs W
// samples on both sides to be seen; runs shorter than that end up as outliers. The smallest
// step found reliably is about step_threshold_sigma * sqrt(2 / W) * jitter (1.5 jitter at the
// defaults). Wrap-around of a short hardware counter looks like a counter reset: unwrap first.
//
// Errors: std::invalid_argument for malformed input (sizes differ, non-finite values, fewer
// than two samples, bad options) naming what is wrong. Pure: no I/O, no threads, no globals.
#pragma once

#include <cstddef>
#include <optional>
#include <span>
#include <vector>

namespace sweepbench::dsp {

enum class DelayModel { symmetric, one_sided };

struct ClockFitOptions {
  DelayModel delay_model = DelayModel::symmetric;
  // Nominal sample period; drift_ppm is relative to it. Without it, drift_ppm is relative to
  // the primary segment's fitted period (so 0 for the primary segment itself).
  std::optional<double> nominal_period_s;
  // symmetric: Tukey cut-off and outlier flag, in units of the MAD-based sigma.
  double outlier_threshold_sigma = 5.0;
  // one_sided: fraction of the lowest points excluded as "earlier than possible" outliers.
  double one_sided_trim_fraction = 1e-4;
  bool detect_steps = true;
  // Samples averaged on each side of a candidate step (W), and the detection threshold in
  // units of the noise of the before/after difference.
  std::size_t step_window = 32;
  double step_threshold_sigma = 6.0;
};

// One straight-line clock fit.
struct ClockLine {
  double index_ref = 0.0;     // mean index of the samples fitted
  double t_origin_s = 0.0;    // first timestamp of the segment; fits are relative to it
  double offset_s = 0.0;      // model time at index_ref (= t_origin_s + offset_from_origin_s)
  double offset_from_origin_s = 0.0;
  double period_s = 0.0;      // host seconds per index step
  double drift_ppm = 0.0;     // (period_s / reference - 1) * 1e6, see ClockFitOptions
  double residual_rms_s = 0.0;     // RMS residual of the used points
  double residual_median_s = 0.0;  // ~0 symmetric; one_sided: typical delay above the minimum
  double jitter_s = 0.0;           // 1.4826 * MAD of the used points' residuals
  double offset_uncertainty_s = 0.0;  // 1 sigma, at index_ref
  double period_uncertainty_s = 0.0;  // 1 sigma; infinite if the period was not fitted
  std::size_t n_used = 0;
  std::size_t n_outliers = 0;
  // True when the segment had too few distinct indices and took its period from the nominal
  // period or the primary segment (only its offset was fitted).
  bool period_borrowed = false;

  // Model time of `index` (extrapolates outside the fitted range).
  double time_s(double index) const {
    return t_origin_s + (offset_from_origin_s + period_s * (index - index_ref));
  }
};

enum class ClockStepKind { counter_reset, time_jump };

struct ClockStep {
  ClockStepKind kind = ClockStepKind::time_jump;
  std::size_t position = 0;   // first sample (position in the input) after the step
  double index_before = 0.0;  // index of the last sample before the step
  double index_after = 0.0;   // index of the first sample after the step
  // Host time gained at the step beyond normal spacing: new model at index_after minus old
  // model at index_after (time_jump), or at index_before + 1 (counter_reset, whose loss of
  // samples is unknowable).
  double size_s = 0.0;
};

struct ClockSegment {
  std::size_t first = 0;  // position in the input of the segment's first sample
  std::size_t count = 0;
  double index_first = 0.0;  // smallest and largest index in the segment
  double index_last = 0.0;
  ClockLine line;
};

// The primary segment's line (the one using most samples; the whole stream when no step was
// found) plus the full segmentation.
struct ClockFit : ClockLine {
  std::vector<ClockSegment> segments;  // in stream order, covering every input sample
  std::vector<ClockStep> steps;        // steps[i] lies between segments[i] and segments[i + 1]
  std::size_t primary_segment = 0;
  std::size_t n_samples = 0;

  // Model time from the segment holding `index`; after a counter reset several segments may
  // hold it and the latest wins; between or beyond segments the nearest one extrapolates.
  // Hides ClockLine::time_s on purpose: on a ClockFit the segmentation decides.
  double time_s(double index) const;
};

// Fits the clock model to samples with index[i] taken at host time t_s[i], in stream order.
// Within a segment indices must not decrease (a decrease is a counter reset). O(N), a few
// passes; no O(N^2) path.
ClockFit fit_clock(std::span<const double> index, std::span<const double> t_s,
                   const ClockFitOptions& options = {});

struct InferIndexOptions {
  // A sample whose residual from the local clock line exceeds 0.45 period is ambiguous
  // (it might belong to the neighbouring slot); more than this fraction rejects the stream.
  double max_ambiguous_fraction = 0.01;
  // More lost than this fraction of the slots: the stream is more likely slower than it looks.
  double max_lost_fraction = 0.5;
};

struct InferredIndex {
  std::vector<double> index;  // integer-valued, index[0] = 0, strictly increasing
  double period_s = 0.0;      // least-squares period over the whole stream
  std::size_t n_lost = 0;     // empty slots between the first and the last sample
  std::size_t n_gaps = 0;     // runs of consecutive empty slots
  double jitter_s = 0.0;      // 1.4826 * MAD of residuals from the local clock lines
  double worst_residual_periods = 0.0;  // max |residual| / period: margin to 0.5 (ambiguity)
};

// Sample indices for a stream that comes with timestamps only (CSV files). Estimates the period
// (median of differences, refined by a periodogram of the arrival phases over the first
// samples), then assigns each sample the slot nearest its time on a clock line fitted to the
// preceding ~1000 samples (cumulative, so single differences never decide: arrival jitter up
// to +-40% of the period and gaps of thousands of periods are assigned correctly), and finally
// re-checks every sample against lines centred on it. Tracks drift and slow wander. O(N).
// Throws std::invalid_argument("timestamps are not a uniform stream: ...") when times do not
// increase, no period dominates, samples fall between or into the same slots, or too many
// slots are empty.
InferredIndex infer_sample_indices(std::span<const double> t_s,
                                   const InferIndexOptions& options = {});

}  // namespace sweepbench::dsp
