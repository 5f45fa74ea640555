// The paper's experiment (sim/scenarios/paper.json: PAPER.md's parameters) simulated with exact
// truth and analysed through the offline path (clock fits, streaming analyser, metrics).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "sim/scenario.h"
#include "tests/support/accuracy_check.h"

using namespace sweepbench;

namespace {
const std::string kScenarios = std::string(SWEEPBENCH_SOURCE_DIR) + "/sim/scenarios/";

struct PaperRun {
  sim::Recording recording;
  daemon::OfflineResult ours;
  daemon::OfflineResult paper;
};

const PaperRun& Paper() {
  static const PaperRun run = [] {
    const sim::Scenario sc = sim::load_scenario(kScenarios + "paper.json");
    sim::Recording rec = sim::simulate_recording(sc);
    dsp::BodeOptions o{.f_min_hz = 1.0, .f_max_hz = 180.0};
    auto ours = accuracy::analyze_recording(rec, o);
    o.method = dsp::BodeMethod::paper;
    auto paper = accuracy::analyze_recording(rec, o);
    return PaperRun{std::move(rec), std::move(ours), std::move(paper)};
  }();
  return run;
}
}  // namespace

TEST(PaperAccuracy, DefaultMethodIsFarInsideTheBounds) {
  const auto& run = Paper();
  const auto r = accuracy::compare_with_truth(run.ours.summary, run.recording.truth, 1.2, 171.0);
  std::printf("%s", accuracy::format_summary("paper scenario, default method", r).c_str());
  std::printf("%s", accuracy::format_table1(run.ours.summary, &run.paper.summary, run.recording.truth).c_str());
  EXPECT_GT(r.points.size(), 380u);
  EXPECT_LE(r.max_mag_error_db, 0.01);
  EXPECT_LE(r.max_phase_error_deg, 0.1);
  ASSERT_TRUE(r.bandwidth_hz && r.true_bandwidth_hz);
  EXPECT_LE(std::abs(r.bandwidth_error_percent()), 0.05);
  EXPECT_LE(std::abs(r.phase_at_bandwidth_error_deg()), 0.1);
}

TEST(PaperAccuracy, PaperMethodShowsThePapersKindOfError) {
  // The paper: estimates too high where the response falls fast, growing towards Nyquist
  // (-13 % at 167.9 Hz), bandwidth 2.7 % too high. Ours must show the same signature.
  const auto& run = Paper();
  const auto r = accuracy::compare_with_truth(run.paper.summary, run.recording.truth, 1.2, 171.0);
  std::printf("%s", accuracy::format_summary("paper scenario, paper method", r).c_str());
  auto error_at = [&](double f) {
    const auto gp = dsp::interpolate_bode(run.paper.summary.points, f);
    EXPECT_TRUE(gp) << f;
    return gp ? gp->mag_db - 20.0 * std::log10(std::abs(run.recording.truth.response(f))) : 0.0;
  };
  EXPECT_LT(std::abs(error_at(10.5)), 0.01);  // fine where the response is flat
  EXPECT_GT(error_at(146.2), 0.02);           // too high where it falls
  EXPECT_GT(error_at(167.9), error_at(146.2));  // and more so towards Nyquist
  ASSERT_TRUE(r.bandwidth_hz && r.true_bandwidth_hz);
  EXPECT_GT(r.bandwidth_error_percent(), 0.2);  // bandwidth overestimated
}

TEST(PaperAccuracy, BandwidthAndPhaseOfTheWholeChain) {
  // The truth is the whole chain (model x 5-sample average x stamp at the newest sample): its
  // bandwidth is well below the model's 141.31 Hz, and the averaging adds 1 ms of lag.
  const auto& run = Paper();
  const auto r = accuracy::compare_with_truth(run.ours.summary, run.recording.truth, 1.2, 171.0);
  ASSERT_TRUE(r.true_bandwidth_hz);
  EXPECT_LT(*r.true_bandwidth_hz, 141.0);
  EXPECT_GT(*r.true_bandwidth_hz, 90.0);
}
