// The Monte Carlo check of the analysis' uncertainty at a size CI cannot afford: every noisy
// scenario of the accuracy suite (tests/support/uncertainty_check.h), N seeds each, and the
// fixed-window (w0 = 12) same-instant comparator on the same recordings.
//   build/tests/uncertainty_report --seeds 200
#include <CLI/CLI.hpp>
#include <algorithm>
#include <cstdio>
#include <string>

#include "tests/support/uncertainty_check.h"

int main(int argc, char** argv) {
  CLI::App app{"Monte Carlo check of the Bode points' own sigma against exact truth"};
  int seeds = 50;
  double w0 = 0.0;
  bool comparator = false;
  bool plain = false;
  std::string only;
  app.add_option("--seeds", seeds, "recordings per scenario")->check(CLI::Range(1, 100000));
  app.add_option("--w0", w0, "force a constant w0 (0: the analyser's own windows)");
  app.add_flag("--comparator", comparator, "also run the fixed w0 = 12 same-instant ratio");
  app.add_flag("--plain", plain, "no envelope correction (the plain same-instant ratio)");
  app.add_option("--only", only, "only the scenarios whose label contains this");
  std::string scenario_file;
  double min_coverage = 0.995;
  app.add_option("--min-coverage", min_coverage, "window weight a point needs inside the record");
  app.add_option("--scenario", scenario_file, "a file of sim/scenarios/ instead of the noisy set");
  double f_hi_hz = 0.0;
  app.add_option("--f-hi", f_hi_hz,
                 "judge points up to this frequency only (0: the scenario's band)");
  CLI11_PARSE(app, argc, argv);
  using namespace sweepbench;
  std::vector<accuracy::NoisyScenario> scenarios = accuracy::noisy_scenarios();
  if (!scenario_file.empty())
    scenarios = {{scenario_file, scenario_file, nlohmann::json::object()}};
  for (auto sc : scenarios) {
    if (f_hi_hz > 0.0) sc.f_hi_hz = f_hi_hz;
    if (!only.empty() && sc.label.find(only) == std::string::npos) continue;
    dsp::BodeOptions o;
    o.w0 = w0;
    o.envelope_correction = !plain;
    o.min_coverage = min_coverage;
    const auto ours = accuracy::monte_carlo(sc, o, seeds);
    std::printf("%s", accuracy::format_sigma_stats(sc.label, ours).c_str());
    if (comparator) {
      const auto fixed = accuracy::monte_carlo(sc, accuracy::fixed_window_comparator(), seeds);
      std::printf("%s", accuracy::format_sigma_stats("  (fixed w0 = 12)", fixed).c_str());
      // The largest errors on the band both cover (the test's comparison).
      const double f_common_hz = std::min(ours.valid_f_max_hz, fixed.valid_f_max_hz);
      const auto [mag, phase] = ours.maxima_up_to(f_common_hz);
      const auto [fixed_mag, fixed_phase] = fixed.maxima_up_to(f_common_hz);
      std::printf(
          "    up to %.1f Hz: largest %.4f dB, %.3f deg; fixed: %.4f dB, %.3f deg; ratio %.2f, "
          "%.2f\n",
          f_common_hz, mag, phase, fixed_mag, fixed_phase, mag / fixed_mag, phase / fixed_phase);
    }
    std::fflush(stdout);
  }
}
