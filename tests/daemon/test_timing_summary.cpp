// The timing facts a report states (docs/timing.md): each stream's clock-model sigma over time,
// and the phase sigma the two clock models leave at the bandwidth.
#include <gtest/gtest.h>

#include <cmath>

#include "daemon/analysis/offline_analysis.h"
#include "sim/recording.h"
#include "sim/scenario.h"
#include "tests/support/accuracy_check.h"

namespace sweepbench::daemon {
namespace {

TEST(StreamSummaryTiming, TimeSigmaGrowsWithDistanceFromTheLinesCentroid) {
  StreamSummary s;
  s.period_s = 0.0025;
  s.offset_uncertainty_s = 3e-6;
  s.period_uncertainty_s = 1e-10;
  s.t_ref_s = 10.0;
  EXPECT_DOUBLE_EQ(s.time_sigma_s(10.0), 3e-6);
  // 100 s away: 40000 periods x 1e-10 s = 4 us; with the offset's 3 us in quadrature, 5 us.
  EXPECT_NEAR(s.time_sigma_s(110.0), 5e-6, 1e-12);
  EXPECT_NEAR(s.time_sigma_s(-90.0), 5e-6, 1e-12);
  s.period_uncertainty_s = std::numeric_limits<double>::infinity();  // period not fitted
  EXPECT_DOUBLE_EQ(s.time_sigma_s(110.0), 3e-6);
}

TEST(StreamSummaryTiming, JitteredTimestampsGiveAPhaseSigmaAtTheBandwidth) {
  // +-100 us of uniform jitter on the response timestamps: the clock line's offset sigma is
  // about 58 us / sqrt(N) and the phase sigma at the bandwidth follows from it.
  const auto sc = sim::load_scenario(std::string(SWEEPBENCH_SOURCE_DIR) +
                                     "/sim/scenarios/accuracy-jitter.json");
  const sim::Recording rec = sim::simulate_recording(sc);
  dsp::BodeOptions o;
  o.f_min_hz = 1.2;
  o.f_max_hz = 171.0;
  o.reference = rec.reference_quantity == sim::ReferenceQuantity::angle
                    ? dsp::ReferenceQuantity::angle
                    : dsp::ReferenceQuantity::rate;
  const OfflineResult r =
      analyze_recordings(accuracy::to_stream(rec.reference, "reference.csv"),
                         accuracy::to_stream(rec.response, "response.csv"), o, {});
  ASSERT_TRUE(r.summary.bandwidth_hz.has_value());
  ASSERT_TRUE(r.timing_phase_sigma_at_bandwidth_deg.has_value());
  const double n = static_cast<double>(r.response.samples);
  const double expected_offset_sigma_s = 100e-6 / std::sqrt(3.0) / std::sqrt(n);
  EXPECT_NEAR(r.response.offset_uncertainty_s / expected_offset_sigma_s, 1.0, 0.5)
      << r.response.offset_uncertainty_s;
  EXPECT_GT(*r.timing_phase_sigma_at_bandwidth_deg,
            360.0 * *r.summary.bandwidth_hz * r.response.offset_uncertainty_s * 0.99);
  EXPECT_LT(*r.timing_phase_sigma_at_bandwidth_deg, 0.05);
  EXPECT_EQ(r.response.time_basis, "csv");
  const auto j = result_to_json(r);
  EXPECT_TRUE(j["timing_phase_sigma_at_bandwidth_deg"].is_number());
  EXPECT_TRUE(j["streams"]["response"]["clock_period_uncertainty_s"].is_number());
}

}  // namespace
}  // namespace sweepbench::daemon
