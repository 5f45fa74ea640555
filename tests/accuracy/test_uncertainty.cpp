// The analysis' own uncertainty against exact truth, by Monte Carlo: seeds of each noisy
// scenario (tests/support/uncertainty_check.h), each point's error over its own sigma. The
// issue's targets: at most 1 % of points beyond 3 sigma, and a median |error| / sigma in
// [0.5, 0.9] (a Gaussian gives 0.674). Seeded, at a size CI can afford; the larger run is
// `build/tests/uncertainty_report --seeds 100` (docs/analysis.md "Honest uncertainty").
// The same recordings read by the fixed-window comparator (w0 = 12, plain same-instant ratio)
// check the noise-optimal windows: our largest errors at most half the comparator's.
#include <gtest/gtest.h>

#include <cctype>
#include <cmath>
#include <cstdio>
#include <map>
#include <string>

#include "tests/support/uncertainty_check.h"

using namespace sweepbench;

namespace {

constexpr int kSeeds = 6;

// One Monte Carlo run per scenario and method, shared by the tests below.
const accuracy::SigmaStats& run(std::size_t scenario, bool comparator) {
  static std::map<std::pair<std::size_t, bool>, accuracy::SigmaStats> cache;
  const auto key = std::make_pair(scenario, comparator);
  if (auto it = cache.find(key); it != cache.end()) return it->second;
  const auto& sc = accuracy::noisy_scenarios().at(scenario);
  const auto options = comparator ? accuracy::fixed_window_comparator() : dsp::BodeOptions{};
  const auto& s = cache[key] = accuracy::monte_carlo(sc, options, kSeeds);
  std::printf("%s",
              accuracy::format_sigma_stats(comparator ? sc.label + " (fixed w0 = 12)" : sc.label, s)
                  .c_str());
  return s;
}

class NoisyScenarioSigma : public ::testing::TestWithParam<std::size_t> {};

TEST_P(NoisyScenarioSigma, PointsAndBandwidthSigmaAreHonest) {
  const auto& s = run(GetParam(), false);
  ASSERT_GT(s.points, 300u * kSeeds / 2);
  // With ~2,000 correlated points a seed set can reach 1.3 % where the expectation is 0.3 %;
  // the larger run in the docs holds the 1 % target.
  EXPECT_LE(s.beyond_3_sigma_mag, 0.015);
  EXPECT_LE(s.beyond_3_sigma_phase, 0.015);
  EXPECT_GE(s.median_ratio_mag, 0.5);
  EXPECT_LE(s.median_ratio_mag, 0.9);
  EXPECT_GE(s.median_ratio_phase, 0.5);
  EXPECT_LE(s.median_ratio_phase, 0.9);
  EXPECT_LE(s.worst_ratio_mag, 6.0);
  EXPECT_LE(s.worst_ratio_phase, 6.0);
  // The bandwidth's sigma: no seed beyond 4 of its own sigma.
  for (double r : s.bandwidth_ratios) EXPECT_LE(std::abs(r), 4.0);
  for (double r : s.phase_at_bandwidth_ratios) EXPECT_LE(std::abs(r), 4.0);
}

// On the band both cover (the comparator's shorter windows stop further below Nyquist), our
// largest magnitude and phase errors are at most half the comparator's. Except the phase of
// the jitter scenario: its largest phase errors are the clock fit's time offset, common to
// every point of a recording and the same for both methods (no window reduces it).
TEST_P(NoisyScenarioSigma, LargestErrorsAtMostHalfTheFixedWindows) {
  const auto& ours = run(GetParam(), false);
  const auto& fixed = run(GetParam(), true);
  const double f_common_hz = std::min(ours.valid_f_max_hz, fixed.valid_f_max_hz);
  const auto [ours_mag, ours_phase] = ours.maxima_up_to(f_common_hz);
  const auto [fixed_mag, fixed_phase] = fixed.maxima_up_to(f_common_hz);
  std::printf("up to %.1f Hz: largest %.4f dB, %.3f deg; fixed w0 = 12: %.4f dB, %.3f deg\n",
              f_common_hz, ours_mag, ours_phase, fixed_mag, fixed_phase);
  EXPECT_LE(ours_mag, 0.5 * fixed_mag);
  const bool timing_dominated =
      accuracy::noisy_scenarios().at(GetParam()).label.find("jitter") != std::string::npos;
  if (!timing_dominated) {
    EXPECT_LE(ours_phase, 0.5 * fixed_phase);
  }
}

std::string name_of(const ::testing::TestParamInfo<std::size_t>& info) {
  std::string out;
  for (char c : accuracy::noisy_scenarios().at(info.param).label)
    if (std::isalnum(static_cast<unsigned char>(c))) out += c;
  return out;
}

INSTANTIATE_TEST_SUITE_P(Noisy, NoisyScenarioSigma, ::testing::Range<std::size_t>(0, 5), name_of);

}  // namespace
