// A channel at rest: its bias and its noise density (docs/daemon.md "The unit at rest").
//
// The samples are one channel's output while nothing moves, uniformly spaced at rate_hz
// (missing samples as NaN are skipped for the bias and end a Welch segment). Bias is their
// mean; its sigma sd / sqrt(n) (white noise; correlated noise makes it optimistic).
//
// Noise density: Welch's estimate of the one-sided power spectral density (units^2 / Hz) with
// Hann-windowed segments of kSegment samples (fewer when the record is short: a quarter of it,
// at least kMinSegment), 50 % overlap, each segment's own linear trend removed (so a slow drift
// or random walk does not leak into the band), averaged over the bins whose centres lie in
// [f_lo_hz, f_hi_hz]; the density is its square root (units / sqrt(Hz)). Its sigma comes from
// the spread of the segments' band averages: sd / sqrt(segments) times sqrt(1 + 2 x 0.167)
// (adjacent Hann segments at 50 % overlap share that much of their variance), halved for the
// square root. A stuck channel (every sample the same value) has density 0 and stuck = true.
#pragma once

#include <cstddef>
#include <span>
#include <string>

namespace sweepbench::dsp {

struct RestNoise {
  std::size_t samples = 0;  // finite samples used
  double bias = 0.0;        // mean
  double bias_sigma = 0.0;
  double sd = 0.0;                 // standard deviation of the samples
  double noise_density = 0.0;      // sqrt of the mean one-sided PSD over the band
  double noise_density_sigma = 0.0;
  double band_f_lo_hz = 0.0;  // the bins actually averaged
  double band_f_hi_hz = 0.0;
  std::size_t bins = 0;
  std::size_t segments = 0;
  bool stuck = false;  // every sample equal
};

inline constexpr std::size_t kRestSegment = 256;
inline constexpr std::size_t kRestMinSegment = 16;

// Throws std::invalid_argument (naming what) for rate_hz <= 0, fewer than 2 * kRestMinSegment
// finite samples, or a band with no bin between the segment's first bin and Nyquist.
RestNoise rest_noise(std::span<const double> values, double rate_hz, double f_lo_hz,
                     double f_hi_hz);

}  // namespace sweepbench::dsp
