// `sweepbench plan`'s predictions against Monte Carlo (docs/plan.md "Validation"): for three
// sweep durations of the paper's case (config/tests/sim-paper.json with a phase-at-bandwidth
// limit added, the paper IMU and reference of sim/scenarios/paper-live.json), each limit's
// predicted sigma (one synthetic recording, the plan's seed) against the spread of its measured
// value over kSeeds other seeds, simulated and analysed as the daemon does. Then the plan's
// proposal on the paper's test, and recordings at the proposed duration meeting its limits.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include "daemon/plan/plan_command.h"
#include "daemon/plan/planner.h"

namespace plan = sweepbench::daemon::plan;
using sweepbench::daemon::load_test_config;
using sweepbench::daemon::parse_test_config;

namespace {

const std::string kSource = SWEEPBENCH_SOURCE_DIR;
constexpr int kSeeds = 20;
constexpr double kFactor = 1.5;

plan::PlanInputs paper_inputs(bool with_phase_limit) {
  auto test = load_test_config(kSource + "/config/tests/sim-paper.json");
  if (with_phase_limit) {
    nlohmann::json j = test.source;
    j["limits"]["phase_at_bandwidth_deg"] = {{"min", -90.0}};
    test = parse_test_config(j, "sim-paper with a phase limit");
  }
  const auto bench = plan::load_bench_for_plan(kSource + "/config/benches/sim-serial-strobe.json");
  const auto model = plan::load_unit_model(kSource + "/sim/scenarios/paper-live.json");
  return plan::make_inputs(test, bench, model);
}

double sample_sd(const std::vector<double>& v) {
  double mean = 0.0;
  for (double x : v) mean += x;
  mean /= static_cast<double>(v.size());
  double ss = 0.0;
  for (double x : v) ss += (x - mean) * (x - mean);
  return std::sqrt(ss / static_cast<double>(v.size() - 1));
}

// The limits whose sigma is the spread of their measured value (the polarity check's sigma is
// the low-frequency points' rms sigma, deliberately not divided by their number: docs/plan.md).
const std::vector<std::string> kValidated = {"gains[0]", "min_bandwidth_hz",
                                             "phase_at_bandwidth_deg"};

class PlanMonteCarlo : public ::testing::TestWithParam<double> {};

TEST_P(PlanMonteCarlo, PredictedSigmaWithinFactorOfMeasuredSpread) {
  const double duration_s = GetParam();
  const plan::PlanInputs in = paper_inputs(true);
  const plan::Candidate predicted =
      plan::predict_candidate(in, duration_s, in.model.seed, plan::PlanOptions{}.recordings);
  ASSERT_TRUE(predicted.analysed) << predicted.problem;
  std::map<std::string, std::vector<double>> measured, reported;
  for (int k = 0; k < kSeeds; ++k) {
    const plan::SyntheticRun run = plan::run_synthetic(in, duration_s, 1000 + k);
    for (const auto& v : run.verdicts) {
      ASSERT_TRUE(v.evaluated) << duration_s << " s, seed " << 1000 + k << ": " << v.text;
      measured[v.limit].push_back(v.measured);
      reported[v.limit].push_back(v.sigma);
    }
  }
  for (const auto& name : kValidated) {
    const plan::LimitPrediction* p = nullptr;
    for (const auto& l : predicted.limits)
      if (l.limit == name) p = &l;
    ASSERT_NE(p, nullptr) << name;
    ASSERT_EQ(measured[name].size(), static_cast<std::size_t>(kSeeds)) << name;
    const double sd = sample_sd(measured[name]);
    double rms_reported = 0.0;
    for (double s : reported[name]) rms_reported += s * s;
    rms_reported = std::sqrt(rms_reported / kSeeds);
    const double ratio = p->sigma / sd;
    const double ratio_reported = p->sigma / rms_reported;
    std::printf("| %g s | %s | %.3g %s | %.3g %s | %.2f | %.3g %s | %.2f |\n", duration_s,
                name.c_str(), p->sigma, p->unit.c_str(), sd, p->unit.c_str(), ratio, rms_reported,
                p->unit.c_str(), ratio_reported);
    EXPECT_GT(sd, 0.0) << name;
    // The plan predicts what the analyser reports on other recordings of that duration.
    EXPECT_LE(ratio_reported, kFactor) << name << " at " << duration_s << " s";
    EXPECT_GE(ratio_reported, 1.0 / kFactor) << name << " at " << duration_s << " s";
    // Never optimistic about the real spread ...
    EXPECT_GE(ratio, 1.0 / kFactor) << name << " at " << duration_s << " s";
    // ... and honest where the analyser's own sigma is (docs/plan.md "Validation": short sweeps'
    // low-frequency points are cut windows whose sigma is an upper bound, which the bandwidth
    // and its phase inherit through the low-frequency gain).
    if (name == "gains[0]" || duration_s >= 100.0) {
      EXPECT_LE(ratio, kFactor) << name << " at " << duration_s << " s";
    }
  }
}

INSTANTIATE_TEST_SUITE_P(PaperCase, PlanMonteCarlo, ::testing::Values(120.0, 30.0, 15.0),
                         [](const ::testing::TestParamInfo<double>& p) {
                           return std::to_string(static_cast<int>(p.param)) + "s";
                         });

// The plan on the paper's test proposes a duration shorter than the test's own, and recordings
// at that duration (other noise seeds than the plan's) pass every limit of the test with its
// guard band and every validity check of the bench.
TEST(PlanProposal, PaperTestAtTheProposedDurationMeetsItsLimits) {
  const plan::PlanInputs in = paper_inputs(false);
  const plan::PlanResult r = plan::plan_sweep(in, plan::PlanOptions{});
  ASSERT_TRUE(r.proposal.has_value());
  const plan::Candidate& c = r.candidates[*r.proposal];
  std::printf("proposal: %.3f s sweep, table %.3f s (test's own %.3f s)\n", c.duration_s, c.table_s,
              r.candidates.front().table_s);
  EXPECT_LT(c.duration_s, in.test.sweep.duration_s);
  for (const auto& cand : r.candidates) {
    if (cand.duration_s < c.duration_s) {
      EXPECT_FALSE(cand.meets) << cand.duration_s;
    }
  }
  for (std::uint64_t seed : {7u, 8u, 9u}) {
    const plan::SyntheticRun run = plan::run_synthetic(in, c.duration_s, seed);
    ASSERT_FALSE(run.verdicts.empty());
    for (const auto& v : run.verdicts) {
      std::printf("  seed %u: %s %s: %s\n", static_cast<unsigned>(seed), v.limit.c_str(),
                  sweepbench::daemon::to_string(v.outcome), v.text.c_str());
      EXPECT_TRUE(v.pass) << v.limit << ": " << v.text;
    }
    for (const auto& v : run.validity) EXPECT_TRUE(v.ok) << v.check << ": " << v.text;
  }
}

}  // namespace
