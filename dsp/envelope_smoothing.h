// The envelope correction smoothed across neighbouring points, where its noise matters.
//
// A same-instant point's envelope correction (bode_analyzer.h) is estimated inside the point's
// own window from the coefficients' b-derivatives, and derivatives are noisy: on a noisy
// recording the correction's noise is as large as the plain ratio's, so it doubles the point's
// variance for a term that is itself only 1e-4 dB to a few hundredths of a degree. But the
// correction q = ratio / raw_ratio - 1 is a smooth function of frequency (it follows the sweep's
// envelope and the channel's group delay and its derivative), so its neighbours measure almost
// the same thing: a local quadratic fit of q against ln f over the points around each one has
// the noise of q divided by about the number of independent windows it spans.
//
// How far to smooth is chosen per point from the noise the analyser measured, by the
// intersection-of-confidence-intervals rule (Goldenshluger and Nemirovski; Katkovnik): spans of
// 0, 1, 2, 4, ... window sigmas; each fit's interval is its value +- kIciGamma of its own sigma;
// the span taken is the widest whose interval still meets every narrower one's. Where the noise
// is negligible (a clean recording) the intervals are tiny and any real variation of q stops the
// widening at once: the correction stays the point's own. Where the noise dominates the spans
// grow until the fit's own bias would show. Points are correlated where their windows overlap
// in time (2.5 window sigmas apart count as independent, as for the low-frequency gain), and
// the fit's variance counts that.
//
// The point's ratio becomes raw_ratio * (1 + q_fit), with its sigma from the plain ratio's
// variance, the fit's and their covariance (through the point's own weight in the fit).
#pragma once

#include <span>
#include <vector>

#include "dsp/bode_analyzer.h"

namespace sweepbench::dsp {

inline constexpr double kIciGamma = 2.0;

// points: valid points sorted by f; densities: the pooled noise densities per point (the ones
// its sigma was computed from). Points without a correction's noise (the paper method, the
// plain ratio) and kept cut windows (BodePoint::window_cut) are left as they are.
void smooth_envelope_correction(std::vector<BodePoint>& points,
                                std::span<const double> reference_density,
                                std::span<const double> response_density);

}  // namespace sweepbench::dsp
