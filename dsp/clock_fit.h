// Clock fit: the host time of every sample of a nominally uniform stream, fitted from the
// stream's (sample index, host timestamp) pairs (DESIGN.md "Time": the analysis uses model
// times, never raw arrival times).
//
// Model, per segment (see Steps):
//   t_s(index) = offset_s + period_s * (index - index_ref)
// index_ref is the mean index of the segment's samples, so offset_s and period_s are (nearly)
// uncorrelated and offset_uncertainty_s is the smallest the model can give. Times may be large
// (CLOCK_MONOTONIC, or Unix seconds ~1.7e9 s) or small: fits work on index - index_ref and
// t - t_origin_s (the segment's first timestamp); at 1.7e9 s a double resolves 0.24 us, which
// then limits the inputs and time_s() alike.
//
// Delay models (ClockFitOptions::delay_model):
//   symmetric  timestamp = true time + zero-mean jitter (strobe/interrupt stamps). Tukey
//              biweight M-estimate, scale sigma = 1.4826 * MAD of the residuals; points beyond
//              outlier_threshold_sigma * sigma get weight zero and count as outliers. Converged
//              by IRLS on an evenly spaced subsample of <= 8192 points, then Newton steps on all
//              points (usually one). 1-sigma uncertainties from the M-estimator sandwich
//              formula, so they stay honest for non-Gaussian jitter (tested: Gaussian, uniform).
//   one_sided  timestamp = true time + latency, latency >= its minimum (arrival over USB,
//              serial, network). The model is the lower envelope: the line minimising the sum
//              of residuals while lying below every kept point, i.e. the lower-convex-hull edge
//              above the mean index. Its error shrinks like 1/N, not 1/sqrt(N). O(N): the hull
//              is built only from points within a band of a robust line, and accepted when it
//              stays inside that band, which proves every other point lies above it.
//              Rare points earlier than possible would pull the envelope down: the lowest
//              one_sided_trim_fraction of points (at least one if the fraction is > 0) are
//              set aside; those that then lie within (count + 3) gaps (see below) of the
//              envelope of the others are put back, iterating, so without early points the
//              trim costs almost nothing. Points set aside for good count as outliers.
//              Uncertainties are empirical: g = (32nd smallest residual) / 32 estimates the
//              mean gap between the lowest delays, 1 / (delay density at the minimum * N), and
//                offset_uncertainty_s = 3 * g,  period_uncertainty_s = 5 * g / (index span / 2)
//              are RMS errors, bias included (envelope errors are one-signed: late), calibrated
//              by simulation with exponential delays and the default trim; conservative by
//              ~30% without trimming.
//
// Fixed latency: no fit can separate a constant latency from the offset. offset_s is the
// timestamp a sample would get with the mean (symmetric) or minimum (one_sided) delay; the
// bench's known transport/filter latency is subtracted outside this module.
//
// Steps: a stream can break: the device counter resets (index decreases), or host time jumps
// relative to the index (clock step, stream dropped and resumed with a host-side counter).
// A decrease of the index always starts a new segment (counter_reset). Time jumps are found
// as change points of the residuals of a first fit: the difference of the means of the W
// residuals after and before each sample (residuals clipped at the outlier threshold),
// compared with its own noise (step_threshold_sigma); the location is refined by least
// squares within the window. Segments are refitted and searched again until no step is
// found; splits whose jump is below the detectable size are merged back, and each boundary is
// then refined within +-W using lines fitted away from it (one_sided: a few samples on the
// wrong side of a step down would be "impossible" early points for the envelope). A step
// needs W samples on both sides to be seen; shorter runs end up as outliers. Detection limit
// (measured, 20k samples): 50% at ~1.6 x jitter, >95% from 2 x jitter at the defaults; it
// scales as 1/sqrt(step_window), so raise that to see smaller steps in long streams. None
// false in 4 x 12 streams of 500k samples (Gaussian, uniform, exponential, 5% wild points).
// Wrap-around of a short hardware counter looks like a counter reset: unwrap first. The search
// rides along the fitting pass, so it costs ~1 ns per sample.
//
// Cost: O(N), 2-3 passes over the data plus work on subsamples; 500k samples take ~5 ms of
// CPU on the 2-core development VM (tests/dsp/test_clock_model.cpp measures it).
//
// Errors: std::invalid_argument for malformed input (sizes differ, non-finite values, fewer
// than two samples, bad options) naming what is wrong. Pure: no I/O, no threads, no globals.
//
// Implementation, by subject: clock_fit_symmetric.cpp, clock_fit_one_sided.cpp (per-segment
// fits), clock_step_detector.cpp (time jumps), clock_segmentation.cpp (fit_clock: segments,
// steps, the primary line). Users include dsp/clock_model.h.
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
  // one_sided: fraction of the lowest points set aside as possibly "earlier than possible";
  // those that turn out to sit on the envelope of the others are put back. Must exceed the
  // fraction of early points to expect. 0 disables.
  double one_sided_trim_fraction = 1e-4;
  bool detect_steps = true;
  // Samples averaged on each side of a candidate step (W), and the detection threshold in
  // units of the noise of the before/after difference.
  std::size_t step_window = 32;
  double step_threshold_sigma = 6.0;
};

// One straight-line clock fit.
struct ClockLine {
  double index_ref = 0.0;   // mean index of the samples fitted
  double t_origin_s = 0.0;  // first timestamp of the segment; fits are relative to it
  double offset_s = 0.0;    // model time at index_ref (= t_origin_s + offset_from_origin_s)
  double offset_from_origin_s = 0.0;
  double period_s = 0.0;              // host seconds per index step
  double drift_ppm = 0.0;             // (period_s / reference - 1) * 1e6, see ClockFitOptions
  double residual_rms_s = 0.0;        // RMS residual of the used points
  double residual_median_s = 0.0;     // ~0 symmetric; one_sided: typical delay above the minimum
  double jitter_s = 0.0;              // 1.4826 * MAD of the used points' residuals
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

}  // namespace sweepbench::dsp
