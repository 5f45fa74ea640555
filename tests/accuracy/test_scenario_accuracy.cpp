// More channels and test conditions than the paper's, each with its stated bounds, all against
// the simulator's exact truth through the offline analysis path (sim/scenarios/accuracy-*.json).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>

#include "sim/scenario.h"
#include "tests/support/accuracy_check.h"

using namespace sweepbench;

namespace {
struct ScenarioBounds {
  const char* file;
  double f_min_hz, f_max_hz;  // analysis range (the sweep's)
  double f_lo_hz, f_hi_hz;    // range the bounds apply to
  double mag_db, phase_deg;   // max |error|
  double bandwidth_percent;   // |error|, or < 0 when the channel does not reach -3 dB in range
  double phase_at_bandwidth_deg;
};

void PrintTo(const ScenarioBounds& b, std::ostream* os) { *os << b.file; }

class ScenarioAccuracy : public ::testing::TestWithParam<ScenarioBounds> {};

TEST_P(ScenarioAccuracy, WithinItsBounds) {
  const ScenarioBounds& b = GetParam();
  const sim::Scenario sc =
      sim::load_scenario(std::string(SWEEPBENCH_SOURCE_DIR) + "/sim/scenarios/" + b.file);
  const sim::Recording rec = sim::simulate_recording(sc);
  dsp::BodeOptions o{.f_min_hz = b.f_min_hz, .f_max_hz = b.f_max_hz};
  o.reference = sc.reference.quantity == sim::ReferenceQuantity::angle ? dsp::ReferenceQuantity::angle
                                                                        : dsp::ReferenceQuantity::rate;
  const auto result = accuracy::analyze_recording(rec, o);
  const auto r = accuracy::compare_with_truth(result.summary, rec.truth, b.f_lo_hz, b.f_hi_hz);
  std::printf("%s", accuracy::format_summary(b.file, r).c_str());
  EXPECT_GT(r.points.size(), 150u);
  EXPECT_LE(r.max_mag_error_db, b.mag_db);
  EXPECT_LE(r.max_phase_error_deg, b.phase_deg);
  if (b.bandwidth_percent >= 0.0) {
    ASSERT_TRUE(r.bandwidth_hz && r.true_bandwidth_hz);
    EXPECT_LE(std::abs(r.bandwidth_error_percent()), b.bandwidth_percent);
    EXPECT_LE(std::abs(r.phase_at_bandwidth_error_deg()), b.phase_at_bandwidth_deg);
  } else {
    EXPECT_FALSE(r.true_bandwidth_hz);
    EXPECT_FALSE(r.bandwidth_hz);
  }
}

INSTANTIATE_TEST_SUITE_P(
    Channels, ScenarioAccuracy,
    ::testing::Values(
        ScenarioBounds{"accuracy-mems-1khz.json", 1, 400, 1.2, 380, 0.01, 0.1, 0.05, 0.1},
        ScenarioBounds{"accuracy-wideband.json", 1, 180, 1.2, 171, 0.01, 0.1, -1, 0},
        ScenarioBounds{"accuracy-isolator.json", 1, 180, 1.2, 171, 0.01, 0.1, 0.05, 0.1},
        ScenarioBounds{"accuracy-linear.json", 5, 180, 8.0, 171, 0.01, 0.1, 0.05, 0.1},
        ScenarioBounds{"accuracy-angle-adc16.json", 1, 180, 1.2, 171, 0.01, 0.1, 0.05, 0.1},
        ScenarioBounds{"accuracy-jitter.json", 1, 180, 1.2, 171, 0.01, 0.1, 0.05, 0.1}));
}  // namespace
