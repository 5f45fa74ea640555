// Coverage at the ends of a record without pre-roll (issue 11): the table starts sweeping at the
// record's first sample (no dwell) and stops at f_end with its last one. The frequencies swept
// before the tracker's first knot and the points whose window the record's ends cut must still
// be analysed, within the same bounds as everywhere else, against the simulator's exact truth:
// at least 95 % of [1.2 f_start, f_end / 1.05] in log frequency.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "sim/scenario.h"
#include "tests/support/accuracy_check.h"

using namespace sweepbench;

namespace {
constexpr double kFStart_hz = 1.0;
constexpr double kFEnd_hz = 180.0;
constexpr double kBandLo_hz = 1.2 * kFStart_hz;
constexpr double kBandHi_hz = kFEnd_hz / 1.05;
constexpr int kPoints = 400;
constexpr double kMaxMagErrorDb = 0.01;
constexpr double kMaxPhaseErrorDeg = 0.1;

struct Sweep {
  dsp::SweepKind kind;
  double duration_s;
  double ramp_s;  // the table's raised-cosine ramp-in (and out) over the sweep itself
};

std::string Label(const Sweep& s) {
  char b[64];
  std::snprintf(b, sizeof b, "%s %g s, ramp %g s",
                s.kind == dsp::SweepKind::logarithmic ? "log" : "linear", s.duration_s, s.ramp_s);
  return b;
}

void PrintTo(const Sweep& s, std::ostream* os) {
  *os << Label(s);
}

// The paper's channel and noise (sim/scenarios/paper.json), swept 1->180 Hz from the first
// sample to the last.
sim::Scenario NoPrerollScenario(const Sweep& s) {
  sim::Scenario sc =
      sim::load_scenario(std::string(SWEEPBENCH_SOURCE_DIR) + "/sim/scenarios/paper.json");
  sc.sweep = s.kind == dsp::SweepKind::logarithmic
                 ? dsp::SweepLaw::logarithmic(kFStart_hz, kFEnd_hz, s.duration_s, 0.0, 0.0)
                 : dsp::SweepLaw::linear(kFStart_hz, kFEnd_hz, s.duration_s, 0.0, 0.0);
  sc.table.motion.ramp_s = s.ramp_s;
  return sc;
}

// Share of [lo, hi] in log frequency that the valid points cover: a stretch between two
// neighbouring valid points (or a band edge and the nearest point) counts when it is no wider
// than three steps of the analysis grid (one or two rejected points leave no hole).
double LogCoverage(const std::vector<dsp::BodePoint>& valid, double lo_hz, double hi_hz) {
  const double max_gap = 3.0 * std::log(kFEnd_hz / kFStart_hz) / (kPoints - 1);
  std::vector<double> x{std::log(lo_hz)};
  for (const auto& p : valid)
    if (p.f_hz > lo_hz && p.f_hz < hi_hz) x.push_back(std::log(p.f_hz));
  x.push_back(std::log(hi_hz));
  std::sort(x.begin(), x.end());
  double covered = 0.0;
  for (std::size_t i = 1; i < x.size(); ++i)
    if (x[i] - x[i - 1] <= max_gap) covered += x[i] - x[i - 1];
  return covered / (x.back() - x.front());
}

double Median(std::vector<double> v) {
  if (v.empty()) return std::nan("");
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

class CoverageWithoutPreroll : public ::testing::TestWithParam<Sweep> {};

TEST_P(CoverageWithoutPreroll, CoversTheBandWithinTheBounds) {
  const Sweep& s = GetParam();
  const sim::Recording rec = sim::simulate_recording(NoPrerollScenario(s));
  const dsp::BodeOptions o{.f_min_hz = kFStart_hz, .f_max_hz = kFEnd_hz, .n_points = kPoints};
  // BandCoverage::require (the daemon's rule): the tracker must see the sweep span the band.
  const auto result = accuracy::analyze_recording(rec, o);
  const auto& valid = result.summary.points;
  ASSERT_FALSE(valid.empty());
  const double coverage = LogCoverage(valid, kBandLo_hz, kBandHi_hz);
  const auto r = accuracy::compare_with_truth(result.summary, rec.truth, kBandLo_hz, kBandHi_hz);
  std::vector<double> cut_sigma_db, whole_sigma_db;
  for (const auto& p : valid)
    (p.coverage < o.min_coverage ? cut_sigma_db : whole_sigma_db).push_back(p.mag_sigma_db);
  std::printf(
      "%s: valid %.4g-%.4g Hz, %.1f %% of [%.3g, %.4g] Hz, %zu cut windows kept (median "
      "sigma %.1e dB, others %.1e dB), %zu rejected; max |error| %.2e dB, %.2e deg\n",
      Label(s).c_str(), valid.front().f_hz, valid.back().f_hz, 100.0 * coverage, kBandLo_hz,
      kBandHi_hz, cut_sigma_db.size(), Median(cut_sigma_db), Median(whole_sigma_db),
      result.summary.rejected.size(), r.max_mag_error_db, r.max_phase_error_deg);
  EXPECT_GE(coverage, 0.95);
  EXPECT_LE(r.max_mag_error_db, kMaxMagErrorDb);
  EXPECT_LE(r.max_phase_error_deg, kMaxPhaseErrorDeg);
}

constexpr auto kLog = dsp::SweepKind::logarithmic;
constexpr auto kLinear = dsp::SweepKind::linear;

// 50 ms: the abrupt start the table's ramp-in allows at most; 1 s: the shipped scenarios' ramp.
INSTANTIATE_TEST_SUITE_P(NoPreroll, CoverageWithoutPreroll,
                         ::testing::Values(Sweep{kLog, 240.0, 0.05}, Sweep{kLog, 60.0, 0.05},
                                           Sweep{kLog, 30.0, 0.05}, Sweep{kLog, 15.0, 0.05},
                                           Sweep{kLinear, 240.0, 0.05}, Sweep{kLinear, 60.0, 0.05},
                                           Sweep{kLinear, 30.0, 0.05}, Sweep{kLinear, 15.0, 0.05},
                                           Sweep{kLog, 15.0, 1.0}, Sweep{kLinear, 60.0, 1.0},
                                           Sweep{kLinear, 15.0, 1.0}),
                         [](const ::testing::TestParamInfo<Sweep>& p) {
                           return std::string(p.param.kind == kLog ? "Log" : "Linear") +
                                  std::to_string(static_cast<int>(p.param.duration_s)) + "sRamp" +
                                  std::to_string(static_cast<int>(p.param.ramp_s * 1000.0)) + "ms";
                         });

// The other side of the rule: a record that both channels start together but mid-motion (the
// first 5 s of a log sweep cut off, the table at 1.5 Hz and full amplitude at the first sample)
// is cut alike, yet the response's memory of the motion before the cut is missing. The points
// near the cut must go (their bound exceeds the accuracy bounds), and those kept stay within them.
TEST(CoverageWithoutPreroll, ARecordCutMidMotionKeepsOnlyWhatItsBoundAllows) {
  const sim::Recording full = sim::simulate_recording(NoPrerollScenario({kLog, 60.0, 0.05}));
  constexpr double kCut_s = 5.0;
  sim::Recording rec = full;
  auto drop_before = [](std::vector<sim::TimedValue>& v) {
    std::erase_if(v, [](const sim::TimedValue& x) { return x.t_s < kCut_s; });
  };
  drop_before(rec.reference);
  drop_before(rec.response);
  const dsp::BodeOptions o{.f_min_hz = kFStart_hz, .f_max_hz = kFEnd_hz, .n_points = kPoints};
  const auto result = daemon::analyze_recordings(accuracy::to_stream(rec.reference, "reference"),
                                                 accuracy::to_stream(rec.response, "response"), o,
                                                 {}, daemon::BandCoverage::overlap);
  std::size_t cut_rejected = 0;
  for (const auto& p : result.summary.rejected)
    cut_rejected += p.reason == "window cut by the start or end of the record" ? 1 : 0;
  const auto r = accuracy::compare_with_truth(result.summary, rec.truth, kBandLo_hz, kBandHi_hz);
  std::printf(
      "cut at %.0f s: valid from %.4g Hz, %zu rejected as cut; max |error| %.2e dB, "
      "%.2e deg\n",
      kCut_s, result.summary.points.front().f_hz, cut_rejected, r.max_mag_error_db,
      r.max_phase_error_deg);
  EXPECT_GT(cut_rejected, 3u) << "the bound let every cut point through";
  EXPECT_LE(r.max_mag_error_db, kMaxMagErrorDb);
  EXPECT_LE(r.max_phase_error_deg, kMaxPhaseErrorDeg);
}
}  // namespace
