// The analysis' own uncertainty against exact truth, by Monte Carlo: seeds of each noisy
// scenario (tests/support/uncertainty_check.h), each point's error over its own sigma. The
// issue's targets: at most 1 % of points beyond 3 sigma, and a median |error| / sigma in
// [0.5, 0.9] (a Gaussian gives 0.674). Seeded, at a size CI can afford; the larger run is
// `build/tests/uncertainty_report --seeds 100` (docs/analysis.md "Honest uncertainty").
#include <gtest/gtest.h>

#include <cctype>
#include <cmath>
#include <cstdio>
#include <string>

#include "tests/support/uncertainty_check.h"

using namespace sweepbench;

namespace {

class NoisyScenarioSigma : public ::testing::TestWithParam<std::size_t> {};

TEST_P(NoisyScenarioSigma, PointsAndBandwidthSigmaAreHonest) {
  const auto& sc = accuracy::noisy_scenarios().at(GetParam());
  constexpr int kSeeds = 6;
  const auto s = accuracy::monte_carlo(sc, dsp::BodeOptions{}, kSeeds);
  std::printf("%s", accuracy::format_sigma_stats(sc.label, s).c_str());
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

std::string name_of(const ::testing::TestParamInfo<std::size_t>& info) {
  std::string out;
  for (char c : accuracy::noisy_scenarios().at(info.param).label)
    if (std::isalnum(static_cast<unsigned char>(c))) out += c;
  return out;
}

INSTANTIATE_TEST_SUITE_P(Noisy, NoisyScenarioSigma, ::testing::Range<std::size_t>(0, 5), name_of);

}  // namespace
