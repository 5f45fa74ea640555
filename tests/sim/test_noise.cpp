#include "sim/noise.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace sweepbench::sim {
namespace {

TEST(RandomSource, NormalHasUnitVarianceAndGaussianKurtosis) {
  RandomSource r(42);
  const int n = 400000;
  double s1 = 0, s2 = 0, s4 = 0;
  for (int i = 0; i < n; ++i) {
    const double x = r.normal();
    s1 += x;
    s2 += x * x;
    s4 += x * x * x * x;
  }
  const double mean = s1 / n;
  const double var = s2 / n - mean * mean;
  EXPECT_LT(std::abs(mean), 4.0 / std::sqrt(n));
  EXPECT_NEAR(var, 1.0, 0.01);
  EXPECT_NEAR(s4 / n / (var * var), 3.0, 0.05);
}

TEST(RandomSource, UniformIsInUnitIntervalWithMeanHalf) {
  RandomSource r(3);
  double s = 0;
  for (int i = 0; i < 100000; ++i) {
    const double u = r.uniform();
    ASSERT_GE(u, 0.0);
    ASSERT_LT(u, 1.0);
    s += u;
  }
  EXPECT_NEAR(s / 100000, 0.5, 0.005);
}

TEST(NoiseGenerator, IsDeterministicPerSeedAndStreamsAreIndependent) {
  NoiseGenerator a({1.0, 0.1, 0.0}, 5);
  NoiseGenerator b({1.0, 0.1, 0.0}, 5);
  NoiseGenerator c({1.0, 0.1, 0.0}, 6);
  int same = 0;
  for (int i = 0; i < 100; ++i) {
    const double va = a.next(i * 1e-3);
    EXPECT_EQ(va, b.next(i * 1e-3));
    same += va == c.next(i * 1e-3);
  }
  EXPECT_EQ(same, 0);
  EXPECT_NE(derive_seed(1, 0), derive_seed(1, 1));
  EXPECT_NE(derive_seed(1, 0), derive_seed(2, 0));
  EXPECT_EQ(derive_seed(9, 4), derive_seed(9, 4));
}

TEST(NoiseGenerator, WhiteNoiseHasTheGivenRms) {
  NoiseGenerator g({2e-4, 0.0, 0.0}, 11);
  const int n = 200000;
  double s1 = 0, s2 = 0;
  for (int i = 0; i < n; ++i) {
    const double v = g.next(i * 5e-4);
    s1 += v;
    s2 += v * v;
  }
  EXPECT_LT(std::abs(s1 / n), 4 * 2e-4 / std::sqrt(n));
  EXPECT_NEAR(std::sqrt(s2 / n), 2e-4, 2e-4 * 0.01);
}

TEST(NoiseGenerator, RandomWalkGrowsAsSqrtTime) {
  // Increments: rms = sigma * sqrt(dt).
  const double sigma = 3e-3;
  const double dt = 0.01;
  NoiseGenerator g({0.0, sigma, 0.0}, 21);
  double prev = g.next(0.0);
  EXPECT_EQ(prev, 0.0);  // starts at 0
  double s2 = 0;
  const int n = 100000;
  for (int i = 1; i <= n; ++i) {
    const double v = g.next(i * dt);
    s2 += (v - prev) * (v - prev);
    prev = v;
  }
  EXPECT_NEAR(std::sqrt(s2 / n), sigma * std::sqrt(dt), sigma * std::sqrt(dt) * 0.01);
  // Ensemble: variance at T = sigma^2 T.
  const double T = 4.0;
  double e2 = 0;
  const int runs = 4000;
  for (int r = 0; r < runs; ++r) {
    NoiseGenerator w({0.0, sigma, 0.0}, 1000 + static_cast<std::uint64_t>(r));
    double v = 0;
    for (int i = 0; i <= 40; ++i) v = w.next(i * T / 40);
    e2 += v * v;
  }
  EXPECT_NEAR(e2 / runs, sigma * sigma * T, sigma * sigma * T * 0.08);
}

TEST(NoiseGenerator, DriftIsLinearInTimeFromZero) {
  NoiseGenerator g({0.0, 0.0, 1e-5}, 1);
  for (double t : {0.0, 1.0, 10.0, 240.0}) EXPECT_DOUBLE_EQ(g.next(t), 1e-5 * t);
  EXPECT_THROW(NoiseGenerator({-1.0, 0.0, 0.0}, 1), std::invalid_argument);
  EXPECT_THROW(NoiseGenerator({0.0, -1.0, 0.0}, 1), std::invalid_argument);
}

}  // namespace
}  // namespace sweepbench::sim
