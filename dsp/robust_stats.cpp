#include "dsp/robust_stats.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace sweepbench::dsp {

double median_inplace(std::span<double> values) {
  if (values.empty()) throw std::invalid_argument("median of an empty set");
  const std::size_t mid = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(mid), values.end());
  const double upper = values[mid];
  if (values.size() % 2 == 1) return upper;
  // After nth_element everything before mid is <= upper; the lower middle is their maximum.
  const double lower =
      *std::max_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(mid));
  return 0.5 * (lower + upper);
}

double median(std::span<const double> values) {
  std::vector<double> copy(values.begin(), values.end());
  return median_inplace(copy);
}

double mad_sigma(std::span<const double> values, double center) {
  std::vector<double> deviation(values.size());
  std::transform(values.begin(), values.end(), deviation.begin(),
                 [center](double v) { return std::abs(v - center); });
  return kMadToSigma * median_inplace(deviation);
}

std::vector<double> strided_subsample(std::span<const double> values, std::size_t max_count) {
  if (max_count == 0 || values.size() <= max_count) {
    return std::vector<double>(values.begin(), values.end());
  }
  const std::size_t stride = (values.size() + max_count - 1) / max_count;
  std::vector<double> out;
  out.reserve(max_count);
  for (std::size_t i = 0; i < values.size(); i += stride) out.push_back(values[i]);
  return out;
}

}  // namespace sweepbench::dsp
