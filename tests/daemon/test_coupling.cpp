// Cross-axis coupling (daemon/analysis/offline_analysis.h analyze_coupling, daemon/report/report.h
// judge_coupling) on synthetic streams: a rate reference sweeping 2-40 Hz and a cross axis that
// is pure noise, 2 % of the table rate plus that noise, or exactly zero. Noise must not be
// reported as coupling; a real coupling must be measured, and bounded where noise hides it.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

#include "daemon/analysis/offline_analysis.h"
#include "daemon/report/report.h"

namespace sweepbench::daemon {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

// Table rate (deg/s, amplitude 20) of a 1 s dwell at 2 Hz, a 4 s log sweep to 40 Hz and a 0.5 s
// dwell at 40 Hz, sampled at 2 kHz.
std::vector<double> table_rate() {
  const double f0 = 2, f1 = 40, T = 4, fs = 2000;
  const double k = std::log(f1 / f0);
  std::vector<double> v;
  for (int i = 0; i < static_cast<int>(5.5 * fs); ++i) {
    const double t = i / fs;
    double phase;
    if (t < 1) {
      phase = kTwoPi * f0 * t;
    } else if (t < 1 + T) {
      phase = kTwoPi * f0 + kTwoPi * f0 * T / k * (std::exp(k * (t - 1) / T) - 1);
    } else {
      phase = kTwoPi * f0 + kTwoPi * f0 * T / k * (f1 / f0 - 1) + kTwoPi * f1 * (t - 1 - T);
    }
    v.push_back(20 * std::cos(phase));
  }
  return v;
}

GriddedStream gridded(std::vector<double> values, double dt_s, const std::string& name) {
  GriddedStream g;
  g.grid = {0.0, dt_s};
  g.summary.path = name;
  g.summary.samples = values.size();
  g.summary.t_first_s = 0.0;
  g.summary.t_last_s = dt_s * static_cast<double>(values.size() - 1);
  g.values = std::move(values);
  return g;
}

// The cross axis at 400 Hz: coupling * table rate + white noise of noise_rms deg/s.
GriddedStream cross_axis(const std::vector<double>& rate, double coupling, double noise_rms) {
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n(0.0, 1.0);
  std::vector<double> v;
  for (std::size_t i = 0; i < rate.size(); i += 5)
    v.push_back(coupling * rate[i] + noise_rms * n(rng));
  return gridded(std::move(v), 1.0 / 400, "cross.csv");
}

// The sensitive axis of the same step: the table rate itself at 400 Hz with its own noise.
dsp::BodeSummary sensitive_axis(const GriddedStream& ref, const std::vector<double>& rate);

dsp::BodeOptions options() {
  dsp::BodeOptions o;
  o.reference = dsp::ReferenceQuantity::rate;
  o.f_min_hz = 4;
  o.f_max_hz = 35;
  o.n_points = 100;
  return o;
}

dsp::BodeSummary sensitive_axis(const GriddedStream& ref, const std::vector<double>& rate) {
  return analyze_gridded(ref, cross_axis(rate, 1.0, 0.05), options()).summary;
}

TEST(Coupling, NoiseAloneIsNotReportedAsCouplingButBoundsIt) {
  const auto rate = table_rate();
  const GriddedStream ref = gridded(rate, 1.0 / 2000, "ref.csv");
  const CouplingResult c = analyze_coupling(ref, cross_axis(rate, 0.0, 0.05), options(), "y",
                                            sensitive_axis(ref, rate), {10, 30});
  ASSERT_GT(c.points.size(), 50u);
  EXPECT_EQ(c.resolved_points, 0u);
  EXPECT_FALSE(c.max.has_value());
  EXPECT_GT(c.noise_floor_median, 0.0);
  // The bound is a few floors, not zero and not the table rate.
  EXPECT_GT(c.bound_max, c.noise_floor_median);
  EXPECT_LT(c.bound_max, 0.01) << "0.05 deg/s of noise against 20 deg/s";
  const nlohmann::json j = coupling_to_json(c);
  EXPECT_TRUE(j["max"].is_null());
  EXPECT_NE(j["statement"].get<std::string>().find("below the noise floor"), std::string::npos)
      << j["statement"];
  ASSERT_EQ(j["at"].size(), 2u);
  EXPECT_FALSE(j["at"][0]["resolved"].get<bool>());
  std::printf("noise only: floor %.4f %%, bound %.4f %%: %s\n", 100 * c.noise_floor_median,
              100 * c.bound_max, j["statement"].get<std::string>().c_str());

  AcceptanceLimits limits;
  limits.max_cross_coupling_pct = 1.0;
  auto v = judge_coupling(limits, {c});
  ASSERT_EQ(v.size(), 1u);
  EXPECT_EQ(v[0].limit, "max_cross_coupling_pct.y");
  EXPECT_TRUE(v[0].pass) << v[0].text;
  limits.max_cross_coupling_pct = 0.5 * 100 * c.noise_floor_median;
  v = judge_coupling(limits, {c});
  EXPECT_FALSE(v[0].pass) << "a noise floor above the limit cannot show the limit is met";
}

TEST(Coupling, TwoPercentIsMeasuredThroughTheNoiseAndJudged) {
  const auto rate = table_rate();
  const GriddedStream ref = gridded(rate, 1.0 / 2000, "ref.csv");
  const CouplingResult c = analyze_coupling(ref, cross_axis(rate, 0.02, 0.05), options(), "z",
                                            sensitive_axis(ref, rate), {10, 30});
  ASSERT_GT(c.points.size(), 50u);
  EXPECT_EQ(c.resolved_points, c.points.size());
  ASSERT_TRUE(c.max.has_value());
  double max_err = 0;
  for (const auto& p : c.points) {
    max_err = std::max(max_err, std::abs(p.ratio - 0.02));
    EXPECT_LE(std::abs(p.ratio - 0.02), 4 * p.noise_floor) << p.f_hz;
  }
  EXPECT_NEAR(c.max->ratio, 0.02, 4 * c.max->noise_floor);
  for (const auto& a : c.at) {
    ASSERT_TRUE(a.in_band);
    EXPECT_TRUE(a.value.resolved);
    EXPECT_NEAR(a.value.ratio, 0.02, 4 * a.value.noise_floor);
  }
  const nlohmann::json j = coupling_to_json(c);
  EXPECT_NEAR(j["at"][0]["ratio_db"].get<double>(),
              20 * std::log10(j["at"][0]["ratio_pct"].get<double>() / 100), 1e-3);
  std::printf("2 %% + noise: max |ratio - 2 %%| %.4f %%, floor %.4f %%: %s\n", 100 * max_err,
              100 * c.noise_floor_median, j["statement"].get<std::string>().c_str());
  AcceptanceLimits limits;
  limits.max_cross_coupling_pct = 1.0;
  const auto v = judge_coupling(limits, {c});
  ASSERT_EQ(v.size(), 1u);
  EXPECT_FALSE(v[0].pass) << v[0].text;
  EXPECT_NEAR(v[0].measured, 100 * c.max->ratio, 1e-12);
}

TEST(Coupling, AnExactlySilentAxisIsZeroWithoutNoise) {
  const auto rate = table_rate();
  const GriddedStream ref = gridded(rate, 1.0 / 2000, "ref.csv");
  const CouplingResult c = analyze_coupling(ref, cross_axis(rate, 0.0, 0.0), options(), "x",
                                            sensitive_axis(ref, rate), {});
  ASSERT_GT(c.points.size(), 50u);
  EXPECT_EQ(c.bound_max, 0.0);
  const nlohmann::json j = coupling_to_json(c);
  EXPECT_TRUE(j["bound_db"].is_null()) << "20 log10(0) is not a number";
  EXPECT_NO_THROW((void)j.dump());
}

}  // namespace
}  // namespace sweepbench::daemon
