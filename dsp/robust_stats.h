// Robust location and scale: medians and the median absolute deviation (MAD).
//
// All functions are O(n) on average (std::nth_element). "Subsample" variants look at a
// deterministic, evenly strided subset of at most max_count values: the estimate of a median
// or MAD from m values has a relative standard error of about 1/sqrt(m) (1% at m = 16384),
// which is plenty for a scale used to weight or flag points, and keeps the cost of a scale
// estimate independent of n.
#pragma once

#include <cstddef>
#include <span>
#include <vector>

namespace sweepbench::dsp {

// sigma = kMadToSigma * MAD for Gaussian data.
inline constexpr double kMadToSigma = 1.482602218505602;

// Median; for an even count the mean of the two middle values. Reorders `values`.
// Throws std::invalid_argument if `values` is empty.
double median_inplace(std::span<double> values);

// Median of a copy of `values`. Throws std::invalid_argument if empty.
double median(std::span<const double> values);

// kMadToSigma * median(|v - center|): a consistent estimate of sigma for Gaussian data that
// ignores up to half of the values being wild. Throws std::invalid_argument if empty.
double mad_sigma(std::span<const double> values, double center);

// At most max_count values of `values`, taken at an even stride starting at the first.
// max_count == 0 means all values.
std::vector<double> strided_subsample(std::span<const double> values, std::size_t max_count);

}  // namespace sweepbench::dsp
